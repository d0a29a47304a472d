//! What every format reader and writer shares: the resolver of external files, the loaded
//! asset types, the errors, and helpers (safe relative URIs, image decoding, sRGB, mesh merging).

use crate::geom::mesh::{Mesh, Rgba8Image};
use glam::{Vec2, Vec3};

/// Returns the bytes of a URI relative to the file being loaded, or a message saying why not.
pub type Resolver<'a> = dyn Fn(&str) -> Result<Vec<u8>, String> + 'a;

/// A [`Resolver`] for self-contained files (GLB, `.gltf` with `data:` URIs, OBJ without MTL).
pub fn no_external_files(uri: &str) -> Result<Vec<u8>, String> {
    Err(format!("no external files are available (asked for {uri:?})"))
}

/// The file formats that [`load_asset`](crate::formats::load_asset) reads.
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

/// A point cloud read from a file (no connectivity), in the file's units: positions with optional
/// per-point normals and colours. Not [`crate::geom::pointcloud::PointSet`], the working set of
/// the geometry code (positions and normals only, validated): callers convert explicitly.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointAsset {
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
    Points(PointAsset),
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

/// Errors of [`load_asset`](crate::formats::load_asset) and the format readers.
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

/// Errors of glTF import and GLB export.
#[derive(Debug, thiserror::Error)]
pub enum GltfError {
    #[error("cannot parse: {0}")]
    Parse(String),
    #[error("invalid document: {0}")]
    Invalid(String),
    #[error("cannot export asset {asset:?}: {message}")]
    Export { asset: String, message: String },
    #[error("cannot encode texture: {0}")]
    Encode(String),
}

/// The file name without folders and extension ("asset" when nothing is left).
pub fn file_stem(file_name: &str) -> String {
    let base = file_name.rsplit(['/', '\\']).next().unwrap_or(file_name);
    let stem = match base.rfind('.') {
        Some(i) if i > 0 => &base[..i],
        _ => base,
    };
    if stem.is_empty() {
        "asset".to_owned()
    } else {
        stem.to_owned()
    }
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
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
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
