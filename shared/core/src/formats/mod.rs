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
//! Meshes: primitives / groups that share a material are merged into one [`Mesh`](crate::geom::mesh::Mesh) per material, in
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

mod asset;
pub mod gltf;
pub mod obj;
pub mod ply;
pub mod xyz;

pub use asset::{
    file_stem, linear_to_srgb_u8, no_external_files, srgb_u8_to_linear, AssetGeometry, FormatError, FormatKind,
    GltfError, LoadedAsset, PointAsset, Resolver,
};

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
}
