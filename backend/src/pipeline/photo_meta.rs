//! Metadata embedded in an uploaded JPEG that the depth and camera stages use:
//!
//! - EXIF `FocalLengthIn35mmFilm` (tag 0xA405 in the Exif IFD) -> intrinsics through core
//!   `depth_prior::intrinsics_from_35mm`;
//! - Google depth-map metadata (XMP namespace `http://ns.google.com/photos/1.0/depthmap/`,
//!   prefix `GDepth`): `GDepth:Data` (base64 PNG or JPEG), `GDepth:Format` (`RangeInverse` or
//!   `RangeLinear`), `GDepth:Near`, `GDepth:Far`. The packet is read from the standard XMP APP1
//!   segment and, when the data is large, from the extended XMP segments
//!   (`http://ns.adobe.com/xmp/extension/`, reassembled by offset).
//!
//! Decoding a normalised depth value `d` in 0..1 (Google depth-map spec):
//! `RangeLinear`: `z = near + d (far - near)`; `RangeInverse`: `z = far near / (far - d (far - near))`.

use base64::Engine;

use crate::input::DepthMap;

const XMP_ID: &[u8] = b"http://ns.adobe.com/xap/1.0/\0";
const XMP_EXT_ID: &[u8] = b"http://ns.adobe.com/xmp/extension/\0";
const EXIF_ID: &[u8] = b"Exif\0\0";

/// Errors reading embedded depth.
#[derive(Debug, thiserror::Error)]
pub enum PhotoMetaError {
    #[error("GDepth: {0}")]
    GDepth(String),
}

/// The APP1 payloads of a JPEG (empty for anything else), in file order.
fn app1_segments(bytes: &[u8]) -> Vec<&[u8]> {
    let mut out = Vec::new();
    if bytes.len() < 4 || bytes[0] != 0xFF || bytes[1] != 0xD8 {
        return out;
    }
    let mut i = 2;
    while i + 4 <= bytes.len() {
        if bytes[i] != 0xFF {
            break;
        }
        let marker = bytes[i + 1];
        if marker == 0xD8 || (0xD0..=0xD7).contains(&marker) || marker == 0x01 || marker == 0xFF {
            i += if marker == 0xFF { 1 } else { 2 };
            continue;
        }
        if marker == 0xDA || marker == 0xD9 {
            break; // start of scan: no more metadata segments
        }
        let len = usize::from(u16::from_be_bytes([bytes[i + 2], bytes[i + 3]]));
        if len < 2 || i + 2 + len > bytes.len() {
            break;
        }
        if marker == 0xE1 {
            out.push(&bytes[i + 4..i + 2 + len]);
        }
        i += 2 + len;
    }
    out
}

/// EXIF `FocalLengthIn35mmFilm` in millimetres, when present and non-zero.
pub fn focal_length_35mm(bytes: &[u8]) -> Option<f32> {
    let seg = app1_segments(bytes).into_iter().find(|s| s.starts_with(EXIF_ID))?;
    let tiff = &seg[EXIF_ID.len()..];
    let le = match tiff.get(0..2)? {
        b"II" => true,
        b"MM" => false,
        _ => return None,
    };
    let u16_at = |o: usize| -> Option<u16> {
        let b = tiff.get(o..o + 2)?;
        Some(if le { u16::from_le_bytes([b[0], b[1]]) } else { u16::from_be_bytes([b[0], b[1]]) })
    };
    let u32_at = |o: usize| -> Option<u32> {
        let b = tiff.get(o..o + 4)?;
        Some(if le {
            u32::from_le_bytes([b[0], b[1], b[2], b[3]])
        } else {
            u32::from_be_bytes([b[0], b[1], b[2], b[3]])
        })
    };
    // Finds `tag` in the IFD at `ifd`; returns the entry offset.
    let find = |ifd: usize, tag: u16| -> Option<usize> {
        let n = usize::from(u16_at(ifd)?);
        (0..n.min(512)).map(|k| ifd + 2 + 12 * k).find(|&e| u16_at(e) == Some(tag))
    };
    let ifd0 = u32_at(4)? as usize;
    let exif_ifd = u32_at(find(ifd0, 0x8769)? + 8)? as usize;
    let e = find(exif_ifd, 0xA405)?;
    let v = match u16_at(e + 2)? {
        3 => u32::from(u16_at(e + 8)?),
        4 => u32_at(e + 8)?,
        _ => return None,
    };
    (v > 0).then_some(v as f32)
}

/// The XMP text: the standard packet followed by the reassembled extended packet.
fn xmp_text(bytes: &[u8]) -> String {
    let mut main = String::new();
    let mut ext: Vec<(u32, &[u8])> = Vec::new();
    let mut full_len = 0usize;
    for s in app1_segments(bytes) {
        if let Some(p) = s.strip_prefix(XMP_ID) {
            main.push_str(&String::from_utf8_lossy(p));
        } else if let Some(p) = s.strip_prefix(XMP_EXT_ID) {
            // 32-byte GUID, 4-byte full length, 4-byte offset, data.
            if p.len() >= 40 {
                full_len = u32::from_be_bytes([p[32], p[33], p[34], p[35]]) as usize;
                ext.push((u32::from_be_bytes([p[36], p[37], p[38], p[39]]), &p[40..]));
            }
        }
    }
    if !ext.is_empty() {
        ext.sort_by_key(|(o, _)| *o);
        let mut buf = Vec::with_capacity(full_len);
        for (_, d) in ext {
            buf.extend_from_slice(d);
        }
        main.push_str(&String::from_utf8_lossy(&buf));
    }
    main
}

/// Value of an XMP property written as an attribute (`name="v"`) or an element (`<name>v</name>`).
fn xmp_value<'a>(xmp: &'a str, name: &str) -> Option<&'a str> {
    let attr = format!("{name}=\"");
    if let Some(i) = xmp.find(&attr) {
        let rest = &xmp[i + attr.len()..];
        return rest.find('"').map(|j| &rest[..j]);
    }
    let open = format!("<{name}>");
    let i = xmp.find(&open)?;
    let rest = &xmp[i + open.len()..];
    rest.find("</").map(|j| rest[..j].trim())
}

/// The EXIF orientation of a photo (no transform when it has none or cannot be read).
pub fn exif_orientation(bytes: &[u8]) -> image::metadata::Orientation {
    use image::ImageDecoder;
    let none = image::metadata::Orientation::NoTransforms;
    match image::ImageReader::new(std::io::Cursor::new(bytes)).with_guessed_format() {
        Ok(reader) => match reader.into_decoder() {
            Ok(mut decoder) => decoder.orientation().unwrap_or(none),
            Err(_) => none,
        },
        Err(_) => none,
    }
}

/// Depth embedded in a Google depth-map JPEG, in the photo's EXIF orientation, resampled
/// (nearest) to `width` x `height` (the oriented photo's size), or
/// `Ok(None)` when the photo has no `GDepth:Data`.
///
/// # Errors
/// [`PhotoMetaError::GDepth`] when the metadata is present but malformed.
pub fn gdepth(bytes: &[u8], width: u32, height: u32) -> Result<Option<DepthMap>, PhotoMetaError> {
    let xmp = xmp_text(bytes);
    let Some(data) = xmp_value(&xmp, "GDepth:Data") else { return Ok(None) };
    let bad = |m: String| PhotoMetaError::GDepth(m);
    let num = |name: &str| -> Result<f32, PhotoMetaError> {
        let v = xmp_value(&xmp, name).ok_or_else(|| bad(format!("{name} is missing")))?;
        v.trim().parse::<f32>().map_err(|_| bad(format!("{name} = `{v}` is not a number")))
    };
    let (near, far) = (num("GDepth:Near")?, num("GDepth:Far")?);
    if !(near.is_finite() && far.is_finite() && near > 0.0 && far > near) {
        return Err(bad(format!("need 0 < Near < Far, got Near {near}, Far {far}")));
    }
    let inverse = match xmp_value(&xmp, "GDepth:Format").unwrap_or("RangeInverse") {
        "RangeInverse" => true,
        "RangeLinear" => false,
        other => return Err(bad(format!("unknown GDepth:Format `{other}`"))),
    };
    let clean: String = data.chars().filter(|c| !c.is_whitespace()).collect();
    let raw = base64::engine::general_purpose::STANDARD
        .decode(clean.as_bytes())
        .map_err(|e| bad(format!("GDepth:Data is not base64: {e}")))?;
    let mut img = image::load_from_memory(&raw).map_err(|e| bad(format!("GDepth:Data is not an image: {e}")))?;
    // The depth map is stored in the sensor's orientation, like the JPEG's pixels: it gets the
    // photo's EXIF orientation too, so that it lines up with the oriented photo.
    img.apply_orientation(exif_orientation(bytes));
    let (dw, dh) = (img.width(), img.height());
    if dw == 0 || dh == 0 || width == 0 || height == 0 {
        return Err(bad("empty depth image".to_owned()));
    }
    let norm: Vec<f32> = match img {
        image::DynamicImage::ImageLuma16(b) => b.into_raw().into_iter().map(|v| f32::from(v) / 65535.0).collect(),
        other => other.to_luma8().into_raw().into_iter().map(|v| f32::from(v) / 255.0).collect(),
    };
    let z = |d: f32| if inverse { far * near / (far - d * (far - near)) } else { near + d * (far - near) };
    let depth_m = (0..height)
        .flat_map(|y| (0..width).map(move |x| (x, y)))
        .map(|(x, y)| {
            let sx = ((x as u64 * u64::from(dw)) / u64::from(width)) as usize;
            let sy = ((y as u64 * u64::from(dh)) / u64::from(height)) as usize;
            z(norm[sy * dw as usize + sx])
        })
        .collect();
    Ok(Some(DepthMap { width, height, depth_m }))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn segment(marker: u8, payload: &[u8]) -> Vec<u8> {
        let mut s = vec![0xFF, marker];
        s.extend_from_slice(&((payload.len() + 2) as u16).to_be_bytes());
        s.extend_from_slice(payload);
        s
    }

    /// A JPEG with an EXIF focal length and a GDepth depth map (8-bit PNG, `format`), the depth
    /// data split over the main and extended XMP packets when `extended`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn depth_jpeg(
        w: u32,
        h: u32,
        depth_png: &[u8],
        format: &str,
        near: f32,
        far: f32,
        focal35: u16,
        extended: bool,
    ) -> Vec<u8> {
        let photo = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x * 7) as u8, (y * 5) as u8, 90]));
        let mut jpeg = Vec::new();
        image::DynamicImage::ImageRgb8(photo)
            .write_to(&mut std::io::Cursor::new(&mut jpeg), image::ImageFormat::Jpeg)
            .unwrap();
        let b64 = base64::engine::general_purpose::STANDARD.encode(depth_png);
        let head = format!("<x:xmpmeta xmlns:x=\"adobe:ns:meta/\"><rdf:RDF xmlns:rdf=\"http://www.w3.org/1999/02/22-rdf-syntax-ns#\"><rdf:Description xmlns:GDepth=\"http://ns.google.com/photos/1.0/depthmap/\" GDepth:Format=\"{format}\" GDepth:Near=\"{near}\" GDepth:Far=\"{far}\" GDepth:Mime=\"image/png\"");
        let mut segs = Vec::new();
        // EXIF: little-endian TIFF, IFD0 with the Exif IFD pointer, Exif IFD with 0xA405.
        let mut tiff = b"II*\0".to_vec();
        tiff.extend_from_slice(&8u32.to_le_bytes());
        tiff.extend_from_slice(&1u16.to_le_bytes());
        tiff.extend_from_slice(&0x8769u16.to_le_bytes());
        tiff.extend_from_slice(&4u16.to_le_bytes());
        tiff.extend_from_slice(&1u32.to_le_bytes());
        tiff.extend_from_slice(&26u32.to_le_bytes());
        tiff.extend_from_slice(&0u32.to_le_bytes());
        tiff.extend_from_slice(&1u16.to_le_bytes());
        tiff.extend_from_slice(&0xA405u16.to_le_bytes());
        tiff.extend_from_slice(&3u16.to_le_bytes());
        tiff.extend_from_slice(&1u32.to_le_bytes());
        tiff.extend_from_slice(&u32::from(focal35).to_le_bytes());
        tiff.extend_from_slice(&0u32.to_le_bytes());
        segs.extend(segment(0xE1, &[EXIF_ID, &tiff].concat()));
        if extended {
            segs.extend(segment(0xE1, &[XMP_ID, format!("{head}/></rdf:RDF></x:xmpmeta>").as_bytes()].concat()));
            let ext = format!("<x:xmpmeta xmlns:x=\"adobe:ns:meta/\"><rdf:RDF xmlns:rdf=\"http://www.w3.org/1999/02/22-rdf-syntax-ns#\"><rdf:Description xmlns:GDepth=\"http://ns.google.com/photos/1.0/depthmap/\" GDepth:Data=\"{b64}\"/></rdf:RDF></x:xmpmeta>");
            let bytes = ext.as_bytes();
            let chunk = 1000;
            // Out of order on purpose: reassembly goes by offset.
            let mut parts: Vec<(usize, &[u8])> = bytes.chunks(chunk).enumerate().map(|(k, c)| (k * chunk, c)).collect();
            parts.reverse();
            for (off, c) in parts {
                let mut p = XMP_EXT_ID.to_vec();
                p.extend_from_slice(&[b'0'; 32]);
                p.extend_from_slice(&(bytes.len() as u32).to_be_bytes());
                p.extend_from_slice(&(off as u32).to_be_bytes());
                p.extend_from_slice(c);
                segs.extend(segment(0xE1, &p));
            }
        } else {
            segs.extend(segment(
                0xE1,
                &[XMP_ID, format!("{head} GDepth:Data=\"{b64}\"/></rdf:RDF></x:xmpmeta>").as_bytes()].concat(),
            ));
        }
        let mut out = jpeg[..2].to_vec();
        out.extend(segs);
        out.extend_from_slice(&jpeg[2..]);
        out
    }

    fn ramp_png(w: u32, h: u32) -> Vec<u8> {
        let img = image::GrayImage::from_fn(w, h, |x, _| image::Luma([(x * 255 / (w - 1)) as u8]));
        let mut v = Vec::new();
        image::DynamicImage::ImageLuma8(img)
            .write_to(&mut std::io::Cursor::new(&mut v), image::ImageFormat::Png)
            .unwrap();
        v
    }

    #[test]
    fn reads_gdepth_and_focal_length() {
        for (format, extended) in [("RangeLinear", false), ("RangeInverse", true)] {
            let jpeg = depth_jpeg(32, 16, &ramp_png(16, 8), format, 0.5, 4.5, 28, extended);
            assert_eq!(focal_length_35mm(&jpeg), Some(28.0));
            // The photo still decodes.
            assert_eq!(image::load_from_memory(&jpeg).unwrap().width(), 32);
            let d = gdepth(&jpeg, 32, 16).unwrap().unwrap();
            assert_eq!((d.width, d.height), (32, 16));
            // d = 0 at the left edge -> near, d = 1 at the right -> far, either format.
            assert!((d.get(0, 5) - 0.5).abs() < 1e-5, "{format}: {}", d.get(0, 5));
            assert!((d.get(31, 5) - 4.5).abs() < 1e-4, "{format}: {}", d.get(31, 5));
            // Middle: source column 8 of 16 -> d = 8 * 17 / 255.
            let dn = (8 * 255 / 15) as f32 / 255.0;
            let expect = if format == "RangeLinear" { 0.5 + dn * 4.0 } else { 4.5 * 0.5 / (4.5 - dn * 4.0) };
            assert!((d.get(16, 3) - expect).abs() < 1e-4, "{format}: {} vs {expect}", d.get(16, 3));
        }
    }

    /// `jpeg` with an EXIF APP1 holding only IFD0 Orientation = `orientation` (inserted first).
    fn with_orientation(jpeg: &[u8], orientation: u16) -> Vec<u8> {
        let mut tiff = b"II*\0".to_vec();
        tiff.extend_from_slice(&8u32.to_le_bytes());
        tiff.extend_from_slice(&1u16.to_le_bytes());
        tiff.extend_from_slice(&0x0112u16.to_le_bytes());
        tiff.extend_from_slice(&3u16.to_le_bytes());
        tiff.extend_from_slice(&1u32.to_le_bytes());
        tiff.extend_from_slice(&u32::from(orientation).to_le_bytes());
        tiff.extend_from_slice(&0u32.to_le_bytes());
        // Replace any EXIF segment (a decoder reads one).
        let mut out = jpeg[..2].to_vec();
        out.extend(segment(0xE1, &[EXIF_ID, &tiff].concat()));
        let mut i = 2;
        while i + 4 <= jpeg.len() && jpeg[i] == 0xFF && (0xE0..=0xEF).contains(&jpeg[i + 1]) {
            let len = usize::from(u16::from_be_bytes([jpeg[i + 2], jpeg[i + 3]]));
            let seg = &jpeg[i..i + 2 + len];
            if !(jpeg[i + 1] == 0xE1 && seg[4..].starts_with(EXIF_ID)) {
                out.extend_from_slice(seg);
            }
            i += 2 + len;
        }
        out.extend_from_slice(&jpeg[i..]);
        out
    }

    #[test]
    fn gdepth_gets_the_photos_exif_orientation() {
        // Sensor frame 32x16, depth ramp along the sensor's x (near at the left).
        let plain = depth_jpeg(32, 16, &ramp_png(16, 8), "RangeLinear", 0.5, 4.5, 0, false);
        for (orientation, rotated) in [(1u16, false), (6, true), (8, true), (3, false)] {
            let jpeg = with_orientation(&plain, orientation);
            assert_eq!(exif_orientation(&jpeg), image::metadata::Orientation::from_exif(orientation as u8).unwrap());
            // The photo decodes oriented (input::decode_photo applies EXIF orientation).
            let photo = crate::input::decode_photo(&jpeg, &crate::input::InputLimits::default()).unwrap();
            let (w, h) = photo.dimensions();
            assert_eq!((w, h), if rotated { (16, 32) } else { (32, 16) }, "orientation {orientation}");
            let d = gdepth(&jpeg, w, h).unwrap().unwrap();
            let (near, far) = (0.5, 4.5);
            let at = |x: u32, y: u32| d.get(x, y);
            let (first, last) = match orientation {
                1 => (at(0, 5), at(w - 1, 5)),
                // 180 degrees: the ramp runs right to left.
                3 => (at(w - 1, 5), at(0, 5)),
                // 90 degrees clockwise: the sensor's left column becomes the top row.
                6 => (at(5, 0), at(5, h - 1)),
                // 90 degrees counter-clockwise: the sensor's left column becomes the bottom row.
                _ => (at(5, h - 1), at(5, 0)),
            };
            assert!(
                (first - near).abs() < 1e-4 && (last - far).abs() < 1e-3,
                "orientation {orientation}: {first} .. {last}"
            );
            // Constant across the ramp.
            if rotated {
                assert!((at(0, 9) - at(w - 1, 9)).abs() < 1e-5, "orientation {orientation}");
            } else {
                assert!((at(9, 0) - at(9, h - 1)).abs() < 1e-5, "orientation {orientation}");
            }
        }
    }

    #[test]
    fn no_metadata_and_bad_metadata() {
        let png = ramp_png(8, 8);
        assert!(gdepth(&png, 8, 8).unwrap().is_none());
        assert_eq!(focal_length_35mm(&png), None);
        let bad = depth_jpeg(16, 16, b"not an image", "RangeLinear", 0.5, 4.5, 0, false);
        assert!(matches!(gdepth(&bad, 16, 16), Err(PhotoMetaError::GDepth(m)) if m.contains("not an image")));
        assert_eq!(focal_length_35mm(&bad), None);
        let inverted = depth_jpeg(16, 16, &png, "RangeLinear", 3.0, 1.0, 24, false);
        assert!(gdepth(&inverted, 16, 16).is_err());
    }

    #[test]
    fn the_pipeline_uses_embedded_depth_and_exif_focal_length_then_the_prior() {
        use crate::pipeline::{run, CancelToken, PipelineInput};
        let jpeg = depth_jpeg(64, 48, &ramp_png(32, 24), "RangeLinear", 1.0, 3.0, 35, true);
        let models = crate::models::Models::embedded();
        let sink = |_p: crate::pipeline::Progress| {};
        let input =
            PipelineInput { photo: jpeg.clone(), depth: None, depth_scale: None, intrinsics: None, known_length: None };
        let out = run(&input, &models, &crate::input::InputLimits::default(), &sink, &CancelToken::default()).unwrap();
        assert_eq!(out.document.depth_source, "photo:gdepth");
        assert_eq!(out.document.camera_source, "exif_35mm_35");
        // 35 mm on a 64x48 image: f = 35 / 43.27 * 80 px.
        assert!((out.document.camera.fx - 35.0 / 43.266_615 * 80.0).abs() < 1e-3);
        // Without embedded depth (a PNG) and no depth model: the core geometric prior.
        let mut png = Vec::new();
        image::load_from_memory(&jpeg)
            .unwrap()
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .unwrap();
        let out = run(
            &PipelineInput { photo: png.clone(), ..input.clone() },
            &models,
            &crate::input::InputLimits::default(),
            &sink,
            &CancelToken::default(),
        )
        .unwrap();
        assert_eq!(out.document.depth_source, "core:depth_prior");
        assert!(out.document.camera_source.starts_with("assumed_fov"));
        assert_eq!(out.document.scale_source, "camera_height_prior");
        // A known length sets the metric scale: the surfaces at its two pixels end up that far
        // apart (within a pixel's rounding), and the document says so.
        let (a, b) = ([8.0f32, 40.0], [56.0f32, 40.0]);
        let at = |o: &crate::pipeline::PipelineOutput, p: [f32; 2]| {
            let z = o.depth_m[(p[1] as usize) * 64 + p[0] as usize];
            o.document.camera.unproject(glam::Vec2::from(p), z)
        };
        let before = at(&out, a).distance(at(&out, b));
        let known = crate::input::KnownLength { a, b, metres: 0.25 };
        let scaled = run(
            &PipelineInput { photo: png, known_length: Some(known), ..input },
            &models,
            &crate::input::InputLimits::default(),
            &sink,
            &CancelToken::default(),
        )
        .unwrap();
        assert_eq!(scaled.document.scale_source, "known_length");
        let after = at(&scaled, a).distance(at(&scaled, b));
        assert!((after - 0.25).abs() < 0.01 * 0.25, "known 0.25 m, got {after} m (before {before} m)");
        assert!((before - 0.25).abs() > 0.05, "the test must change the scale: {before}");
    }
}
