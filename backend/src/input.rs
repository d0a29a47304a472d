//! Validation and decoding of uploads: photo, depth map, depth scale and intrinsics.
//!
//! Safety rules (issue 5, item 3): the byte size is limited before anything is parsed; the type is
//! sniffed from the content (magic bytes), never taken from a file name or a client header; the
//! pixel count is read from the header and checked *before* decoding (decompression bombs), and
//! the decoder runs under `image::Limits`; EXIF orientation is applied; 8/16-bit grey/RGB/RGBA
//! and CMYK JPEG are converted to RGB8; anything else is refused with an [`InputError`].

use std::io::Cursor;

use image::{DynamicImage, ImageDecoder, ImageFormat, ImageReader, RgbImage};
use zeroscene_core::geom::camera::PinholeCamera;

/// Default largest upload (one file) in bytes: 40 MiB.
pub const DEFAULT_MAX_UPLOAD_BYTES: usize = 40 * 1024 * 1024;
/// Default largest decoded image in pixels: 40 megapixels.
pub const DEFAULT_MAX_PIXELS: u64 = 40_000_000;
/// Largest accepted side length in pixels.
pub const DEFAULT_MAX_SIDE: u32 = 16_384;

/// Limits applied to every uploaded image.
#[derive(Debug, Clone, Copy)]
pub struct InputLimits {
    pub max_upload_bytes: usize,
    pub max_pixels: u64,
    pub max_side: u32,
}

impl Default for InputLimits {
    fn default() -> Self {
        Self { max_upload_bytes: DEFAULT_MAX_UPLOAD_BYTES, max_pixels: DEFAULT_MAX_PIXELS, max_side: DEFAULT_MAX_SIDE }
    }
}

/// Why an upload was refused. Each variant is a client error (4xx, see `error.rs`).
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("upload of {got} bytes exceeds the limit of {limit} bytes")]
    TooLarge { got: usize, limit: usize },
    #[error("image of {width}x{height} pixels exceeds the limit of {limit} pixels (or {max_side} per side)")]
    TooManyPixels { width: u32, height: u32, limit: u64, max_side: u32 },
    #[error("unsupported file type: {0} (expected a PNG or JPEG image)")]
    UnsupportedType(String),
    #[error("corrupt or unreadable image: {0}")]
    Corrupt(String),
    #[error("bad intrinsics `{0}`: expected four numbers `fx,fy,cx,cy` with fx, fy > 0")]
    BadIntrinsics(String),
    #[error("bad depth scale `{0}`: expected a positive number of metres per depth unit")]
    BadDepthScale(String),
    #[error("bad known length `{0}`: expected `x0,y0,x1,y1,metres` (two distinct photo pixels and a length > 0)")]
    BadKnownLength(String),
    #[error("bad object shape `{0}`: expected `auto` (volume from each silhouette) or `slab`")]
    BadObjectShape(String),
    #[error("depth map is {depth_w}x{depth_h} but the photo is {photo_w}x{photo_h}")]
    DepthMismatch { depth_w: u32, depth_h: u32, photo_w: u32, photo_h: u32 },
    #[error("bad depth map: {0}")]
    BadDepth(String),
}

/// Pinhole intrinsics given by the user (pixels).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intrinsics {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

impl Intrinsics {
    pub fn camera(&self, width: u32, height: u32) -> PinholeCamera {
        PinholeCamera::new(self.fx, self.fy, self.cx, self.cy, width, height)
    }
}

/// A length the user knows in the photo: the distance between the surfaces seen at two pixels
/// (issue 15: metric scale without depth).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct KnownLength {
    pub a: [f32; 2],
    pub b: [f32; 2],
    pub metres: f32,
}

/// Parses `x0,y0,x1,y1,metres` (photo pixels, then the length in metres).
///
/// # Errors
/// [`InputError::BadKnownLength`] unless there are five finite numbers, the pixels differ and
/// the length is > 0.
pub fn parse_known_length(text: &str) -> Result<KnownLength, InputError> {
    let bad = || InputError::BadKnownLength(text.chars().take(64).collect());
    let v: Vec<f32> = text.split(',').map(|s| s.trim().parse::<f32>()).collect::<Result<_, _>>().map_err(|_| bad())?;
    let [x0, y0, x1, y1, m] = v[..] else { return Err(bad()) };
    if !(v.iter().all(|x| x.is_finite()) && m > 0.0 && ((x1 - x0).powi(2) + (y1 - y0).powi(2)) >= 1.0) {
        return Err(bad());
    }
    Ok(KnownLength { a: [x0, y0], b: [x1, y1], metres: m })
}

/// How objects meshed from the photo get their volume (`--object-shape`, the API's
/// `object_shape`): from each silhouette (the default) or the flat relief slab.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectShape {
    #[default]
    Auto,
    Slab,
}

/// Parses `auto` or `slab`.
///
/// # Errors
/// [`InputError::BadObjectShape`] for anything else.
pub fn parse_object_shape(text: &str) -> Result<ObjectShape, InputError> {
    match text.trim() {
        "auto" => Ok(ObjectShape::Auto),
        "slab" => Ok(ObjectShape::Slab),
        other => Err(InputError::BadObjectShape(other.chars().take(64).collect())),
    }
}

/// Parses `fx,fy,cx,cy` (whitespace around numbers allowed).
///
/// # Errors
/// [`InputError::BadIntrinsics`] unless there are exactly four finite numbers with `fx, fy > 0`.
pub fn parse_intrinsics(text: &str) -> Result<Intrinsics, InputError> {
    let bad = || InputError::BadIntrinsics(text.chars().take(64).collect());
    let values: Vec<f32> =
        text.split(',').map(|s| s.trim().parse::<f32>()).collect::<Result<_, _>>().map_err(|_| bad())?;
    let [fx, fy, cx, cy] = values[..] else { return Err(bad()) };
    if !(values.iter().all(|v| v.is_finite()) && fx > 0.0 && fy > 0.0) {
        return Err(bad());
    }
    Ok(Intrinsics { fx, fy, cx, cy })
}

/// Parses the depth scale in metres per depth unit (e.g. `0.001` for millimetre PNGs).
///
/// # Errors
/// [`InputError::BadDepthScale`] unless it is a finite number > 0.
pub fn parse_depth_scale(text: &str) -> Result<f32, InputError> {
    match text.trim().parse::<f32>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(InputError::BadDepthScale(text.chars().take(64).collect())),
    }
}

/// Names what the first bytes look like, for error messages.
fn describe_unknown(bytes: &[u8]) -> String {
    if bytes.starts_with(b"%PDF") {
        return "PDF document".to_owned();
    }
    match image::guess_format(bytes) {
        Ok(f) => format!("{f:?} image"),
        Err(_) if bytes.iter().take(512).all(|b| b.is_ascii() && (*b >= 0x20 || b"\n\r\t".contains(b))) => {
            "text".to_owned()
        }
        Err(_) => "unknown binary data".to_owned(),
    }
}

/// Checks the size, sniffs the type (PNG or JPEG only) and the header dimensions, then decodes
/// under `image::Limits`. Returns the image before EXIF orientation and the orientation.
fn decode_checked(bytes: &[u8], limits: &InputLimits) -> Result<DynamicImage, InputError> {
    if bytes.len() > limits.max_upload_bytes {
        return Err(InputError::TooLarge { got: bytes.len(), limit: limits.max_upload_bytes });
    }
    let format = match image::guess_format(bytes) {
        Ok(f @ (ImageFormat::Png | ImageFormat::Jpeg)) => f,
        _ => return Err(InputError::UnsupportedType(describe_unknown(bytes))),
    };
    let corrupt = |e: image::ImageError| InputError::Corrupt(e.to_string());
    // Dimensions from the header only: nothing is allocated for the pixels yet.
    let (width, height) = ImageReader::with_format(Cursor::new(bytes), format).into_dimensions().map_err(corrupt)?;
    let too_many = || InputError::TooManyPixels { width, height, limit: limits.max_pixels, max_side: limits.max_side };
    if u64::from(width) * u64::from(height) > limits.max_pixels || width > limits.max_side || height > limits.max_side {
        return Err(too_many());
    }
    if width == 0 || height == 0 {
        return Err(InputError::Corrupt("image has zero width or height".to_owned()));
    }
    let mut reader = ImageReader::with_format(Cursor::new(bytes), format);
    let mut decoder_limits = image::Limits::default();
    decoder_limits.max_image_width = Some(limits.max_side);
    decoder_limits.max_image_height = Some(limits.max_side);
    // 16-bit RGBA is the largest buffer we accept, plus headroom for the decoder.
    decoder_limits.max_alloc = Some(limits.max_pixels * 8 + 64 * 1024 * 1024);
    reader.limits(decoder_limits);
    let mut decoder = reader.into_decoder().map_err(|e| match e {
        image::ImageError::Limits(_) => too_many(),
        e => corrupt(e),
    })?;
    let orientation = decoder.orientation().unwrap_or(image::metadata::Orientation::NoTransforms);
    let mut img = DynamicImage::from_decoder(decoder).map_err(|e| match e {
        image::ImageError::Limits(_) => too_many(),
        e => corrupt(e),
    })?;
    img.apply_orientation(orientation);
    Ok(img)
}

/// Decodes an uploaded photo to RGB8 (EXIF orientation applied).
///
/// Grey and RGBA inputs are converted (alpha is dropped), 16-bit channels are scaled to 8 bit,
/// CMYK JPEGs are converted to RGB by the JPEG decoder.
///
/// # Errors
/// Any [`InputError`] about size, type, pixel count or corrupt data.
pub fn decode_photo(bytes: &[u8], limits: &InputLimits) -> Result<RgbImage, InputError> {
    let img = decode_checked(bytes, limits)?;
    use image::ColorType as C;
    match img.color() {
        C::L8 | C::La8 | C::Rgb8 | C::Rgba8 | C::L16 | C::La16 | C::Rgb16 | C::Rgba16 => Ok(img.to_rgb8()),
        other => Err(InputError::UnsupportedType(format!("image with colour type {other:?}"))),
    }
}

/// A depth map in metres; 0 marks pixels without a measurement.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DepthMap {
    pub width: u32,
    pub height: u32,
    pub depth_m: Vec<f32>,
}

impl DepthMap {
    pub fn get(&self, x: u32, y: u32) -> f32 {
        self.depth_m[(y as usize) * (self.width as usize) + x as usize]
    }
}

/// Decodes a depth PNG (8- or 16-bit grey; 16-bit is the norm) and scales it to metres.
///
/// # Errors
/// [`InputError`] on size/type/pixel problems, a colour depth map, or a size unlike the photo's.
pub fn decode_depth(
    bytes: &[u8],
    scale_m: f32,
    photo_w: u32,
    photo_h: u32,
    limits: &InputLimits,
) -> Result<DepthMap, InputError> {
    let img = decode_checked(bytes, limits)?;
    let (width, height) = (img.width(), img.height());
    if (width, height) != (photo_w, photo_h) {
        return Err(InputError::DepthMismatch { depth_w: width, depth_h: height, photo_w, photo_h });
    }
    let depth_m: Vec<f32> = match img {
        DynamicImage::ImageLuma16(g) => g.into_raw().into_iter().map(|v| f32::from(v) * scale_m).collect(),
        DynamicImage::ImageLuma8(g) => g.into_raw().into_iter().map(|v| f32::from(v) * scale_m).collect(),
        other => {
            return Err(InputError::BadDepth(format!("expected a single-channel (grey) PNG, got {:?}", other.color())))
        }
    };
    Ok(DepthMap { width, height, depth_m })
}

/// Encodes a depth map back to a 16-bit PNG at the given scale (for storage; lossless for inputs).
pub fn depth_to_png16(depth: &DepthMap, scale_m: f32) -> Result<Vec<u8>, image::ImageError> {
    let raw: Vec<u16> = depth.depth_m.iter().map(|d| (d / scale_m).round().clamp(0.0, 65535.0) as u16).collect();
    let buf = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(depth.width, depth.height, raw).ok_or_else(
        || {
            image::ImageError::Parameter(image::error::ParameterError::from_kind(
                image::error::ParameterErrorKind::DimensionMismatch,
            ))
        },
    )?;
    let mut out = Vec::new();
    DynamicImage::ImageLuma16(buf).write_to(&mut Cursor::new(&mut out), ImageFormat::Png)?;
    Ok(out)
}

/// Encodes any image to PNG bytes.
pub fn to_png(img: &DynamicImage) -> Result<Vec<u8>, image::ImageError> {
    let mut out = Vec::new();
    img.write_to(&mut Cursor::new(&mut out), ImageFormat::Png)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(img: DynamicImage) -> Vec<u8> {
        to_png(&img).unwrap()
    }

    /// A PNG whose IHDR declares `w` x `h` and whose IDAT holds almost nothing.
    pub(crate) fn bomb_png(w: u32, h: u32) -> Vec<u8> {
        fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
            out.extend_from_slice(&(data.len() as u32).to_be_bytes());
            let mut crc_input = kind.to_vec();
            crc_input.extend_from_slice(data);
            out.extend_from_slice(&crc_input);
            out.extend_from_slice(&crc32(&crc_input).to_be_bytes());
        }
        let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
        let mut ihdr = Vec::new();
        ihdr.extend_from_slice(&w.to_be_bytes());
        ihdr.extend_from_slice(&h.to_be_bytes());
        ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
        chunk(&mut out, b"IHDR", &ihdr);
        chunk(&mut out, b"IDAT", &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]);
        chunk(&mut out, b"IEND", &[]);
        out
    }

    pub(crate) fn crc32(data: &[u8]) -> u32 {
        let mut crc = 0xffff_ffffu32;
        for &b in data {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 { 0xedb8_8320 ^ (crc >> 1) } else { crc >> 1 };
            }
        }
        !crc
    }

    #[test]
    fn intrinsics_parse_and_refuse() {
        let k = parse_intrinsics("500, 510.5,320,240").unwrap();
        assert_eq!(k, Intrinsics { fx: 500.0, fy: 510.5, cx: 320.0, cy: 240.0 });
        for bad in ["", "1,2,3", "1,2,3,4,5", "a,b,c,d", "0,1,2,3", "-1,1,1,1", "nan,1,1,1", "inf,1,1,1"] {
            assert!(matches!(parse_intrinsics(bad), Err(InputError::BadIntrinsics(_))), "{bad}");
        }
    }

    #[test]
    fn depth_scale_parse() {
        assert_eq!(parse_depth_scale("0.001").unwrap(), 0.001);
        for bad in ["0", "-1", "x", "NaN"] {
            assert!(parse_depth_scale(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn decodes_grey16_rgba_and_refuses_others() {
        let limits = InputLimits::default();
        let g16 = image::ImageBuffer::<image::Luma<u16>, _>::from_fn(4, 3, |x, _| image::Luma([(x * 20000) as u16]));
        let rgb = decode_photo(&png(DynamicImage::ImageLuma16(g16)), &limits).unwrap();
        assert_eq!(rgb.dimensions(), (4, 3));
        assert_eq!(rgb.get_pixel(1, 0).0, [78, 78, 78]); // 20000/65535*255 = 77.8
        let rgba = image::RgbaImage::from_pixel(2, 2, image::Rgba([10, 20, 30, 0]));
        assert_eq!(
            decode_photo(&png(DynamicImage::ImageRgba8(rgba)), &limits).unwrap().get_pixel(0, 0).0,
            [10, 20, 30]
        );
        assert!(
            matches!(decode_photo(b"%PDF-1.4 hello", &limits), Err(InputError::UnsupportedType(t)) if t.contains("PDF"))
        );
        assert!(
            matches!(decode_photo(b"just some text\n", &limits), Err(InputError::UnsupportedType(t)) if t == "text")
        );
        let mut broken = png(DynamicImage::ImageRgb8(RgbImage::new(8, 8)));
        broken.truncate(40);
        assert!(matches!(decode_photo(&broken, &limits), Err(InputError::Corrupt(_))));
        assert!(matches!(decode_photo(&bomb_png(100_000, 100_000), &limits), Err(InputError::TooManyPixels { .. })));
        let small = InputLimits { max_upload_bytes: 10, ..limits };
        assert!(matches!(decode_photo(&bomb_png(1, 1), &small), Err(InputError::TooLarge { .. })));
    }

    #[test]
    fn exif_orientation_is_applied() {
        // A 2x1 JPEG with an EXIF APP1 segment saying "rotate 90 CW" (orientation 6) must come out 1x2.
        let img =
            RgbImage::from_fn(16, 8, |x, _| if x < 8 { image::Rgb([255, 0, 0]) } else { image::Rgb([0, 0, 255]) });
        let mut jpeg = Vec::new();
        DynamicImage::ImageRgb8(img).write_to(&mut Cursor::new(&mut jpeg), ImageFormat::Jpeg).unwrap();
        // TIFF header (big endian), one IFD entry: tag 0x0112 SHORT count 1 value 6.
        let tiff: [u8; 26] =
            [b'M', b'M', 0, 42, 0, 0, 0, 8, 0, 1, 0x01, 0x12, 0, 3, 0, 0, 0, 1, 0, 6, 0, 0, 0, 0, 0, 0];
        let mut app1 = b"Exif\0\0".to_vec();
        app1.extend_from_slice(&tiff);
        let mut with_exif = jpeg[..2].to_vec();
        with_exif.extend_from_slice(&[0xff, 0xe1]);
        with_exif.extend_from_slice(&((app1.len() + 2) as u16).to_be_bytes());
        with_exif.extend_from_slice(&app1);
        with_exif.extend_from_slice(&jpeg[2..]);
        let out = decode_photo(&with_exif, &InputLimits::default()).unwrap();
        assert_eq!(out.dimensions(), (8, 16));
        // Rotating 90 degrees clockwise puts the left (red) half on top.
        assert!(
            out.get_pixel(4, 2).0[0] > 200 && out.get_pixel(4, 13).0[2] > 200,
            "{:?} {:?}",
            out.get_pixel(4, 2),
            out.get_pixel(4, 13)
        );
    }

    #[test]
    fn depth_roundtrip_and_mismatch() {
        let g16 =
            image::ImageBuffer::<image::Luma<u16>, _>::from_fn(3, 2, |x, y| image::Luma([(1000 + x + 10 * y) as u16]));
        let bytes = png(DynamicImage::ImageLuma16(g16));
        let d = decode_depth(&bytes, 0.001, 3, 2, &InputLimits::default()).unwrap();
        assert!((d.get(2, 1) - 1.012).abs() < 1e-6);
        assert_eq!(decode_depth(&depth_to_png16(&d, 0.001).unwrap(), 0.001, 3, 2, &InputLimits::default()).unwrap(), d);
        assert!(matches!(
            decode_depth(&bytes, 0.001, 4, 2, &InputLimits::default()),
            Err(InputError::DepthMismatch { .. })
        ));
    }
}
