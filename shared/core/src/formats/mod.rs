//! Asset file formats: one entry point, [`load_asset`], for glTF 2.0 (`.glb`, `.gltf`), Wavefront
//! OBJ (+ MTL), PLY (ASCII, binary little/big endian) and `.xyz` point sets.
//!
//! This module does no IO: the caller passes the file's bytes and, for files that refer to other
//! files (a `.gltf` with an external `.bin`/`.png`, an OBJ with its `.mtl` and `map_Kd` image), a
//! [`Resolver`] that returns the bytes of a relative URI. The resolver is where the caller decides
//! which files may be read (the backend maps URIs into the upload's own folder only); this module
//! already refuses absolute paths, `..` segments and URL schemes before calling it.
//!
//! The format is sniffed from the content (GLB magic `glTF`, JSON `{`, `ply` header, OBJ keywords,
//! lines of numbers), not trusted from the file name; the name only names the asset and breaks
//! no ties.
//!
//! Output conventions (those of [`crate::geom::mesh::Mesh`]): counter-clockwise triangles, UVs with v down
//! (glTF; OBJ/PLY `v` is flipped on import), vertex colours in linear RGB 0..1 (8-bit PLY/OBJ colours
//! are taken as sRGB and linearised, glTF `COLOR_0` is already linear). Positions keep the file's
//! units (LM-O PLY models are in millimetres): scaling is the caller's decision.
//!
//! Meshes: primitives / groups that share a material are merged into one [`Mesh`] per material, in
//! order of first appearance; [`LoadedAsset::merged_mesh`] merges everything into one mesh when only
//! the geometry matters.
//!
//! ```
//! use zeroscene_core::formats::{load_asset, no_external_files, AssetGeometry, FormatKind};
//! let obj = b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
//! let asset = load_asset(obj, "quad.txt", &no_external_files).unwrap();
//! assert_eq!(asset.format, FormatKind::Obj);
//! let AssetGeometry::Meshes(meshes) = &asset.geometry else { panic!() };
//! assert_eq!(meshes[0].triangle_count(), 2);
//! ```

pub mod gltf;
pub mod obj;
pub mod ply;
pub mod xyz;

use crate::formats::gltf::GltfError;
use crate::geom::mesh::{Mesh, Rgba8Image};
use glam::{Vec2, Vec3};

/// Returns the bytes of a URI relative to the file being loaded, or a message saying why not.
pub type Resolver<'a> = dyn Fn(&str) -> Result<Vec<u8>, String> + 'a;

/// A [`Resolver`] for self-contained files (GLB, `.gltf` with `data:` URIs, OBJ without MTL).
pub fn no_external_files(uri: &str) -> Result<Vec<u8>, String> {
    Err(format!("no external files are available (asked for {uri:?})"))
}

/// The file formats that [`load_asset`] reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FormatKind {
    /// Binary glTF 2.0.
    Glb,
    /// JSON glTF 2.0 (buffers and images embedded as `data:` URIs or resolved externally).
    Gltf,
    Obj,
    Ply,
    /// Text point set, one `x y z [...]` per line.
    Xyz,
}

/// A point set (no connectivity), in the file's units.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointSet {
    pub positions: Vec<Vec3>,
    /// Unit normals, one per point, or empty.
    pub normals: Vec<Vec3>,
    /// Linear RGB 0..1, one per point, or empty.
    pub colors: Vec<[f32; 3]>,
}

/// What a file holds.
#[derive(Debug, Clone, PartialEq)]
pub enum AssetGeometry {
    /// One mesh per material, in order of first appearance; never empty.
    Meshes(Vec<Mesh>),
    /// A point set: `.xyz` files, PLY files without faces, OBJ files without faces.
    Points(PointSet),
}

/// A loaded asset file.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedAsset {
    /// The format found by sniffing the content.
    pub format: FormatKind,
    /// A name for the asset: the file stem (a glTF file's single named node or mesh when it has one).
    pub name: String,
    pub geometry: AssetGeometry,
}

impl LoadedAsset {
    /// All meshes merged into one; the material of the first mesh is kept (with its textures, so the
    /// UVs of the other meshes no longer match a texture: use this for geometry). `None` for points.
    pub fn merged_mesh(&self) -> Option<Mesh> {
        let AssetGeometry::Meshes(meshes) = &self.geometry else { return None };
        let mut iter = meshes.iter();
        let mut out = iter.next()?.clone();
        for m in iter {
            append_mesh(&mut out, m);
        }
        Some(out)
    }

    /// Every vertex position (meshes) or point.
    pub fn positions(&self) -> Vec<Vec3> {
        match &self.geometry {
            AssetGeometry::Meshes(meshes) => meshes.iter().flat_map(|m| m.positions.iter().copied()).collect(),
            AssetGeometry::Points(p) => p.positions.clone(),
        }
    }
}

/// Errors of [`load_asset`] and the format readers.
#[derive(Debug, thiserror::Error)]
pub enum FormatError {
    #[error("{file_name:?}: not a recognised asset format (expected GLB, glTF, OBJ, PLY or XYZ)")]
    UnknownFormat { file_name: String },
    #[error("{file_name:?}: the file is empty")]
    EmptyFile { file_name: String },
    #[error("glTF: {0}")]
    Gltf(#[from] GltfError),
    #[error("OBJ line {line}: {message}")]
    Obj { line: usize, message: String },
    #[error("MTL {file:?} line {line}: {message}")]
    Mtl { file: String, line: usize, message: String },
    #[error("PLY: {0}")]
    Ply(String),
    #[error("XYZ line {line}: {message}")]
    Xyz { line: usize, message: String },
    #[error("{0}: the file has no geometry")]
    NoGeometry(&'static str),
    #[error("refused external reference {uri:?}: {reason}")]
    UnsafeUri { uri: String, reason: &'static str },
    #[error("cannot read {uri:?}: {message}")]
    Resolve { uri: String, message: String },
    #[error("image {name:?}: {message}")]
    Image { name: String, message: String },
    #[error("mesh is invalid: {0}")]
    Mesh(#[from] crate::geom::mesh::MeshError),
}

/// Sniffs the format from the content. The file name is used only in the error message.
///
/// # Errors
/// [`FormatError::EmptyFile`] or [`FormatError::UnknownFormat`].
pub fn sniff(bytes: &[u8], file_name: &str) -> Result<FormatKind, FormatError> {
    if bytes.starts_with(b"glTF") {
        return Ok(FormatKind::Glb);
    }
    let text = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let start = text.iter().position(|b| !b.is_ascii_whitespace());
    let Some(start) = start else { return Err(FormatError::EmptyFile { file_name: file_name.to_owned() }) };
    let text = &text[start..];
    if text.starts_with(b"{") {
        return Ok(FormatKind::Gltf);
    }
    if start == 0 && (text.starts_with(b"ply\n") || text.starts_with(b"ply\r\n")) {
        return Ok(FormatKind::Ply);
    }
    // Text formats: look at the first meaningful lines.
    let head = &text[..text.len().min(64 * 1024)];
    let head = String::from_utf8_lossy(head);
    for line in head.lines().take(10_000) {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with("//") {
            continue;
        }
        let first = line.split_whitespace().next().unwrap_or("");
        if obj::is_obj_keyword(first) {
            return Ok(FormatKind::Obj);
        }
        let numbers = line.split(|c: char| c.is_whitespace() || c == ',' || c == ';').filter(|s| !s.is_empty());
        let mut n = 0;
        let mut all = true;
        for tok in numbers.take(3) {
            n += 1;
            all &= tok.parse::<f64>().is_ok();
        }
        if all && n == 3 {
            return Ok(FormatKind::Xyz);
        }
        break;
    }
    Err(FormatError::UnknownFormat { file_name: file_name.to_owned() })
}

/// Loads an asset file of any supported format (sniffed from the content).
///
/// `file_name` names the asset (its stem); `resolver` returns the bytes of files the asset refers
/// to, by URI relative to the asset (see the module docs for what is refused before it is called).
///
/// # Errors
/// A [`FormatError`] naming the format and, for text formats, the line.
pub fn load_asset(bytes: &[u8], file_name: &str, resolver: &Resolver<'_>) -> Result<LoadedAsset, FormatError> {
    let format = sniff(bytes, file_name)?;
    let stem = file_stem(file_name);
    let (name, geometry) = match format {
        FormatKind::Glb | FormatKind::Gltf => {
            let imported = crate::formats::gltf::import_gltf(bytes, resolver)?;
            (stem, imported.geometry)
        }
        FormatKind::Obj => (stem, obj::parse_obj(bytes, resolver)?),
        FormatKind::Ply => (stem, ply::parse_ply(bytes)?),
        FormatKind::Xyz => (stem, AssetGeometry::Points(xyz::parse_xyz(bytes)?)),
    };
    if let AssetGeometry::Meshes(meshes) = &geometry {
        for m in meshes {
            m.validate()?;
        }
    }
    Ok(LoadedAsset { format, name, geometry })
}

/// The file name without folders and extension ("asset" when nothing is left).
pub fn file_stem(file_name: &str) -> String {
    let base = file_name.rsplit(['/', '\\']).next().unwrap_or(file_name);
    let stem = match base.rfind('.') {
        Some(i) if i > 0 => &base[..i],
        _ => base,
    };
    if stem.is_empty() { "asset".to_owned() } else { stem.to_owned() }
}

/// Checks a relative URI from inside an asset file, percent-decodes it and asks the resolver.
pub(crate) fn resolve_relative(uri: &str, resolver: &Resolver<'_>) -> Result<Vec<u8>, FormatError> {
    let decoded = percent_decode(uri);
    let refuse = |reason| Err(FormatError::UnsafeUri { uri: uri.to_owned(), reason });
    if decoded.is_empty() {
        return refuse("empty");
    }
    if decoded.starts_with('/') || decoded.starts_with('\\') {
        return refuse("absolute path");
    }
    if let Some(colon) = decoded.find(':') {
        // A scheme ("http:", "file:") or a drive letter ("C:").
        if !decoded[..colon].contains(['/', '\\']) {
            return refuse("URL scheme or drive letter");
        }
    }
    if decoded.split(['/', '\\']).any(|seg| seg == "..") {
        return refuse("parent directory segment");
    }
    if decoded.contains('\0') {
        return refuse("NUL byte");
    }
    resolver(&decoded).map_err(|message| FormatError::Resolve { uri: decoded.clone(), message })
}

fn percent_decode(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            let hex = std::str::from_utf8(&bytes[i + 1..i + 3]).ok().and_then(|h| u8::from_str_radix(h, 16).ok());
            if let Some(b) = hex {
                out.push(b);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Decodes a PNG or JPEG into RGBA8.
pub(crate) fn decode_image(bytes: &[u8], name: &str) -> Result<Rgba8Image, FormatError> {
    let err = |message: String| FormatError::Image { name: name.to_owned(), message };
    let img = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| err(e.to_string()))?
        .decode()
        .map_err(|e| err(e.to_string()))?
        .into_rgba8();
    let (width, height) = img.dimensions();
    let pixels = img.into_raw().chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect();
    Ok(Rgba8Image { width, height, pixels })
}

/// sRGB-encoded 8-bit value to linear 0..1.
pub fn srgb_u8_to_linear(v: u8) -> f32 {
    let c = v as f32 / 255.0;
    if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
}

/// Linear 0..1 to an sRGB-encoded 8-bit value.
pub fn linear_to_srgb_u8(c: f32) -> u8 {
    let c = c.clamp(0.0, 1.0);
    let s = if c <= 0.003_130_8 { 12.92 * c } else { 1.055 * c.powf(1.0 / 2.4) - 0.055 };
    (s * 255.0 + 0.5) as u8
}

/// Appends `src` to `dst`, filling attributes that only one of them has (normals are recomputed
/// for the part without them, UVs default to 0, colours to white).
pub(crate) fn append_mesh(dst: &mut Mesh, src: &Mesh) {
    let base = dst.positions.len() as u32;
    let (n_dst, n_src) = (dst.positions.len(), src.positions.len());
    if !dst.normals.is_empty() || !src.normals.is_empty() {
        if dst.normals.is_empty() {
            dst.compute_normals();
        }
        if src.normals.is_empty() {
            let mut s = src.clone();
            s.compute_normals();
            dst.normals.extend_from_slice(&s.normals);
        } else {
            dst.normals.extend_from_slice(&src.normals);
        }
    }
    merge_attr(&mut dst.uvs, n_dst, &src.uvs, n_src, Vec2::ZERO);
    merge_attr(&mut dst.colors, n_dst, &src.colors, n_src, [1.0; 3]);
    dst.positions.extend_from_slice(&src.positions);
    dst.indices.extend(src.indices.iter().map(|&i| i + base));
}

fn merge_attr<T: Clone>(dst: &mut Vec<T>, n_dst: usize, src: &[T], n_src: usize, fill: T) {
    if dst.is_empty() && src.is_empty() {
        return;
    }
    if dst.is_empty() {
        dst.resize(n_dst, fill.clone());
    }
    if src.is_empty() {
        dst.extend(std::iter::repeat_n(fill, n_src));
    } else {
        dst.extend_from_slice(src);
    }
}

/// Fan-triangulates a polygon given by corner indices (convex polygons come out exact; concave
/// ones as the fan, like most OBJ/PLY readers).
pub(crate) fn fan(corners: &[u32], out: &mut Vec<u32>) {
    for k in 1..corners.len().saturating_sub(1) {
        out.extend_from_slice(&[corners[0], corners[k], corners[k + 1]]);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn sniffs_by_content_not_name() {
        assert_eq!(sniff(b"glTF\x02\0\0\0", "a.obj").unwrap(), FormatKind::Glb);
        assert_eq!(sniff(b"  {\"asset\":{}}", "a.ply").unwrap(), FormatKind::Gltf);
        assert_eq!(sniff(b"ply\nformat ascii 1.0\n", "a.glb").unwrap(), FormatKind::Ply);
        assert_eq!(sniff(b"# comment\nmtllib a.mtl\nv 1 2 3\n", "a.xyz").unwrap(), FormatKind::Obj);
        assert_eq!(sniff(b"0.1 0.2 0.3\n1 2 3\n", "a.obj").unwrap(), FormatKind::Xyz);
        assert!(matches!(sniff(b"hello world\n", "a.txt"), Err(FormatError::UnknownFormat { .. })));
        assert!(matches!(sniff(b"  \n", "a.txt"), Err(FormatError::EmptyFile { .. })));
        assert!(matches!(sniff(b"\x89PNG\r\n", "a.glb"), Err(FormatError::UnknownFormat { .. })));
    }

    #[test]
    fn refuses_escaping_uris() {
        let ok = |uri: &str| -> Result<Vec<u8>, String> { Ok(uri.as_bytes().to_vec()) };
        assert_eq!(resolve_relative("tex/a%20b.png", &ok).unwrap(), b"tex/a b.png");
        for bad in ["/etc/passwd", "../x.bin", "a/../../x", "http://x/y", "file:///x", "C:\\x", "%2e%2e/x", ""] {
            assert!(matches!(resolve_relative(bad, &ok), Err(FormatError::UnsafeUri { .. })), "{bad}");
        }
    }

    #[test]
    fn srgb_round_trip() {
        for v in 0..=255u8 {
            assert_eq!(linear_to_srgb_u8(srgb_u8_to_linear(v)), v);
        }
    }

    #[test]
    fn stems() {
        assert_eq!(file_stem("a/b/Duck.glb"), "Duck");
        assert_eq!(file_stem("C:\\x\\cow.obj"), "cow");
        assert_eq!(file_stem(".hidden"), ".hidden");
        assert_eq!(file_stem(""), "asset");
    }
}
