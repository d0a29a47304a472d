//! Wavefront OBJ + MTL reader.
//!
//! Reads `v` (with optional `r g b` vertex colours, taken as sRGB), `vt` (v flipped to glTF's v
//! down), `vn`, `f` (any polygon, fan-triangulated; `v`, `v/vt`, `v//vn`, `v/vt/vn`, negative
//! relative indices), `usemtl`, `mtllib`. Lines and points (`l`, `p`), free-form geometry and
//! smoothing groups are ignored. One [`Mesh`] per material used by faces; OBJ corners are
//! de-duplicated on their `(v, vt, vn)` triple.
//!
//! MTL: `newmtl`, `Kd` (base colour factor, linear), `d` / `Tr` (alpha), `map_Kd` (base colour
//! texture, PNG or JPEG, path relative to the MTL file), `Pr` / `Pm` (PBR extension: roughness,
//! metallic), else roughness from the Phong exponent `Ns` as `sqrt(2 / (Ns + 2))`. A missing MTL or
//! texture file is an error (the resolver says why), not a silently untextured mesh.

use super::asset::{
    decode_image, fan, resolve_relative, srgb_u8_to_linear, AssetGeometry, FormatError, PointAsset, Resolver,
};
use crate::geom::mesh::{Mesh, PbrMaterial};
use glam::{Vec2, Vec3};
use std::collections::HashMap;

/// True for the keywords that start OBJ statements (used by format sniffing).
pub(crate) fn is_obj_keyword(word: &str) -> bool {
    matches!(word, "v" | "vt" | "vn" | "vp" | "f" | "o" | "g" | "s" | "l" | "p" | "mtllib" | "usemtl")
}

#[derive(Default)]
struct Group {
    material: String,
    /// (v, vt, vn) with -1 for "absent" -> output vertex.
    corner_index: HashMap<(i64, i64, i64), u32>,
    corners: Vec<(i64, i64, i64)>,
    indices: Vec<u32>,
}

/// Parses an OBJ file; see the module docs.
///
/// # Errors
/// [`FormatError::Obj`] with the line number for malformed statements and out-of-range indices,
/// [`FormatError::Mtl`], [`FormatError::Resolve`] / [`FormatError::Image`] for the MTL and textures.
pub fn parse_obj(bytes: &[u8], resolver: &Resolver<'_>) -> Result<AssetGeometry, FormatError> {
    let text = String::from_utf8_lossy(bytes);
    let mut positions: Vec<Vec3> = Vec::new();
    let mut vertex_colors: Vec<Option<[f32; 3]>> = Vec::new();
    let mut texcoords: Vec<Vec2> = Vec::new();
    let mut normals: Vec<Vec3> = Vec::new();
    let mut materials: HashMap<String, PbrMaterial> = HashMap::new();
    let mut groups: Vec<Group> = Vec::new();
    let mut current: Option<usize> = None;
    let mut current_material = String::new();
    let mut corners = Vec::new();

    for (line_no, raw) in logical_lines(&text) {
        let err = |message: String| FormatError::Obj { line: line_no, message };
        let line = raw.split('#').next().unwrap_or("").trim();
        let mut tokens = line.split_whitespace();
        let Some(keyword) = tokens.next() else { continue };
        match keyword {
            "v" => {
                let values = parse_floats(tokens).map_err(|t| err(format!("bad number {t:?} in vertex")))?;
                if values.len() < 3 {
                    return Err(err("vertex needs 3 coordinates".into()));
                }
                positions.push(Vec3::new(values[0], values[1], values[2]));
                // `v x y z r g b` (colour 0..1) or `v x y z w` (homogeneous, ignored).
                vertex_colors.push(if values.len() >= 6 {
                    let c = |x: f32| srgb_u8_to_linear((x.clamp(0.0, 1.0) * 255.0).round() as u8);
                    Some([c(values[3]), c(values[4]), c(values[5])])
                } else {
                    None
                });
            }
            "vt" => {
                let values =
                    parse_floats(tokens).map_err(|t| err(format!("bad number {t:?} in texture coordinate")))?;
                let u = *values.first().ok_or_else(|| err("texture coordinate needs u".into()))?;
                let v = values.get(1).copied().unwrap_or(0.0);
                texcoords.push(Vec2::new(u, 1.0 - v));
            }
            "vn" => {
                let values = parse_floats(tokens).map_err(|t| err(format!("bad number {t:?} in normal")))?;
                if values.len() < 3 {
                    return Err(err("normal needs 3 coordinates".into()));
                }
                normals.push(Vec3::new(values[0], values[1], values[2]).normalize_or(Vec3::Z));
            }
            "f" => {
                corners.clear();
                for tok in tokens {
                    corners.push(parse_corner(tok, positions.len(), texcoords.len(), normals.len()).map_err(err)?);
                }
                if corners.len() < 3 {
                    return Err(err(format!("face has {} corners, needs at least 3", corners.len())));
                }
                let g = match current {
                    Some(g) => g,
                    None => {
                        groups.push(Group { material: current_material.clone(), ..Default::default() });
                        let g = groups.len() - 1;
                        current = Some(g);
                        g
                    }
                };
                let group = &mut groups[g];
                let mut poly = Vec::with_capacity(corners.len());
                for &c in &corners {
                    let next = group.corners.len() as u32;
                    let idx = *group.corner_index.entry(c).or_insert(next);
                    if idx == next {
                        group.corners.push(c);
                    }
                    poly.push(idx);
                }
                fan(&poly, &mut group.indices);
            }
            "usemtl" => {
                current_material = line["usemtl".len()..].trim().to_owned();
                current = groups.iter().position(|g| g.material == current_material);
            }
            "mtllib" => {
                for uri in line["mtllib".len()..].split_whitespace() {
                    let mtl = resolve_relative(uri, resolver)?;
                    parse_mtl(&mtl, uri, resolver, &mut materials)?;
                }
            }
            _ => {}
        }
    }

    if groups.iter().all(|g| g.indices.is_empty()) {
        if positions.is_empty() {
            return Err(FormatError::NoGeometry("OBJ"));
        }
        let colors = if vertex_colors.iter().all(Option::is_some) {
            vertex_colors.iter().flatten().copied().collect()
        } else {
            Vec::new()
        };
        return Ok(AssetGeometry::Points(PointAsset { positions, normals: Vec::new(), colors }));
    }

    let all_colored = !vertex_colors.is_empty() && vertex_colors.iter().all(Option::is_some);
    let mut meshes = Vec::new();
    for g in groups.into_iter().filter(|g| !g.indices.is_empty()) {
        let mut mesh = Mesh { indices: g.indices, ..Default::default() };
        let has_uv = g.corners.iter().any(|c| c.1 >= 0);
        let all_normals = g.corners.iter().all(|c| c.2 >= 0);
        for &(v, vt, vn) in &g.corners {
            mesh.positions.push(positions[v as usize]);
            if has_uv {
                mesh.uvs.push(if vt >= 0 { texcoords[vt as usize] } else { Vec2::ZERO });
            }
            if all_normals {
                mesh.normals.push(normals[vn as usize]);
            }
            if all_colored {
                mesh.colors.push(vertex_colors[v as usize].unwrap_or([1.0; 3]));
            }
        }
        if !all_normals && g.corners.iter().any(|c| c.2 >= 0) {
            mesh.compute_normals();
        }
        mesh.material = match materials.get(&g.material) {
            Some(m) => m.clone(),
            None if g.material.is_empty() => PbrMaterial::default(),
            None => PbrMaterial { name: g.material.clone(), ..Default::default() },
        };
        meshes.push(mesh);
    }
    Ok(AssetGeometry::Meshes(meshes))
}

/// Lines with `\` continuations joined, numbered from 1.
fn logical_lines(text: &str) -> impl Iterator<Item = (usize, String)> + '_ {
    let mut lines = text.lines().enumerate();
    std::iter::from_fn(move || {
        let (i, first) = lines.next()?;
        let mut line = first.to_owned();
        while line.ends_with('\\') {
            line.pop();
            match lines.next() {
                Some((_, next)) => {
                    line.push(' ');
                    line.push_str(next);
                }
                None => break,
            }
        }
        Some((i + 1, line))
    })
}

fn parse_floats<'a>(tokens: impl Iterator<Item = &'a str>) -> Result<Vec<f32>, String> {
    tokens
        .map(|t| match t.parse::<f32>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(t.to_owned()),
        })
        .collect()
}

/// Resolves a 1-based (or negative, relative) OBJ index into 0-based; -1 for an empty field.
fn obj_index(field: &str, count: usize, what: &str) -> Result<i64, String> {
    if field.is_empty() {
        return Ok(-1);
    }
    let i: i64 = field.parse().map_err(|_| format!("bad {what} index {field:?}"))?;
    let resolved = if i > 0 { i - 1 } else { count as i64 + i };
    if i == 0 || resolved < 0 || resolved >= count as i64 {
        return Err(format!("{what} index {i} out of range (have {count})"));
    }
    Ok(resolved)
}

fn parse_corner(tok: &str, nv: usize, nvt: usize, nvn: usize) -> Result<(i64, i64, i64), String> {
    let mut parts = tok.split('/');
    let v = obj_index(parts.next().unwrap_or(""), nv, "vertex")?;
    if v < 0 {
        return Err(format!("face corner {tok:?} has no vertex index"));
    }
    let vt = obj_index(parts.next().unwrap_or(""), nvt, "texture coordinate")?;
    let vn = obj_index(parts.next().unwrap_or(""), nvn, "normal")?;
    if parts.next().is_some() {
        return Err(format!("face corner {tok:?} has more than 3 fields"));
    }
    Ok((v, vt, vn))
}

/// The folder part of a relative URI, with a trailing `/` (empty for a bare name).
fn uri_dir(uri: &str) -> &str {
    match uri.rfind(['/', '\\']) {
        Some(i) => &uri[..=i],
        None => "",
    }
}

fn parse_mtl(
    bytes: &[u8],
    mtl_uri: &str,
    resolver: &Resolver<'_>,
    materials: &mut HashMap<String, PbrMaterial>,
) -> Result<(), FormatError> {
    let text = String::from_utf8_lossy(bytes);
    let mut current: Option<(PbrMaterial, Option<f32>, Option<f32>)> = None;
    let finish = |m: Option<(PbrMaterial, Option<f32>, Option<f32>)>, out: &mut HashMap<String, PbrMaterial>| {
        if let Some((mut mat, pr, ns)) = m {
            mat.roughness_factor =
                pr.or_else(|| ns.map(|ns| (2.0 / (ns.max(0.0) + 2.0)).sqrt())).unwrap_or(mat.roughness_factor);
            out.insert(mat.name.clone(), mat);
        }
    };
    for (i, raw) in text.lines().enumerate() {
        let err = |message: String| FormatError::Mtl { file: mtl_uri.to_owned(), line: i + 1, message };
        let line = raw.split('#').next().unwrap_or("").trim();
        let mut tokens = line.split_whitespace();
        let Some(keyword) = tokens.next() else { continue };
        if keyword == "newmtl" {
            finish(current.take(), materials);
            let name = line["newmtl".len()..].trim().to_owned();
            let mat = PbrMaterial { name, base_color_factor: [1.0; 4], metallic_factor: 0.0, ..Default::default() };
            current = Some((mat, None, None));
            continue;
        }
        let Some((mat, pr, ns)) = current.as_mut() else { continue };
        let number = |t: Option<&str>| -> Result<f32, FormatError> {
            t.and_then(|t| t.parse::<f32>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| err(format!("{keyword} needs a number")))
        };
        match keyword {
            "Kd" => {
                let r = number(tokens.next())?;
                let g = tokens.next().map_or(Ok(r), |t| number(Some(t)))?;
                let b = tokens.next().map_or(Ok(r), |t| number(Some(t)))?;
                mat.base_color_factor[..3].copy_from_slice(&[r.clamp(0.0, 1.0), g.clamp(0.0, 1.0), b.clamp(0.0, 1.0)]);
            }
            "d" => mat.base_color_factor[3] = number(tokens.next())?.clamp(0.0, 1.0),
            "Tr" => mat.base_color_factor[3] = 1.0 - number(tokens.next())?.clamp(0.0, 1.0),
            "Pr" => *pr = Some(number(tokens.next())?.clamp(0.0, 1.0)),
            "Pm" => mat.metallic_factor = number(tokens.next())?.clamp(0.0, 1.0),
            "Ns" => *ns = Some(number(tokens.next())?),
            "map_Kd" => {
                // Options (-s u v w, -o ..., -bm x, -clamp on) come before the file name, which is last.
                let file = line.split_whitespace().last().ok_or_else(|| err("map_Kd needs a file".into()))?;
                let uri = format!("{}{}", uri_dir(mtl_uri), file);
                let bytes = resolve_relative(&uri, resolver)?;
                mat.base_color_texture = Some(decode_image(&bytes, &uri)?);
            }
            _ => {}
        }
    }
    finish(current, materials);
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::formats::asset::no_external_files;

    fn meshes(g: AssetGeometry) -> Vec<Mesh> {
        match g {
            AssetGeometry::Meshes(m) => m,
            AssetGeometry::Points(_) => panic!("expected meshes"),
        }
    }

    #[test]
    fn quad_with_uvs_normals_and_negative_indices() {
        let obj = b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 2\n\
                    f -4/-4/1 -3/-3/1 -2/-2/1 -1/-1/1\n";
        let m = meshes(parse_obj(obj, &no_external_files).unwrap());
        assert_eq!(m.len(), 1);
        let m = &m[0];
        assert_eq!((m.positions.len(), m.triangle_count()), (4, 2));
        assert_eq!(m.indices, vec![0, 1, 2, 0, 2, 3]);
        assert_eq!(m.uvs[0], Vec2::new(0.0, 1.0), "v is flipped to glTF's v down");
        assert!((m.normals[0] - Vec3::Z).length() < 1e-6, "normals are normalised");
    }

    #[test]
    fn splits_corners_on_uv_seams_and_groups_by_material() {
        let mtl = b"newmtl red\nKd 1 0 0\nNs 0\nnewmtl blue\nKd 0 0 1\nPr 0.3\nPm 1\nd 0.5\n";
        let obj = b"mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 1\n\
                    usemtl red\nf 1/1 2/1 3/1\nusemtl blue\nf 2/1 4/1 3/2\nusemtl red\nf 1/2 3/2 2/2\n";
        let resolver = |uri: &str| if uri == "m.mtl" { Ok(mtl.to_vec()) } else { Err("missing".to_owned()) };
        let m = meshes(parse_obj(obj, &resolver).unwrap());
        assert_eq!(m.len(), 2);
        assert_eq!(m[0].material.name, "red");
        assert_eq!(m[0].triangle_count(), 2);
        assert_eq!(m[0].positions.len(), 6, "same v with different vt are different vertices");
        assert_eq!(m[0].material.base_color_factor, [1.0, 0.0, 0.0, 1.0]);
        assert!((m[0].material.roughness_factor - 1.0).abs() < 1e-6);
        assert_eq!(m[1].material.name, "blue");
        assert_eq!((m[1].material.metallic_factor, m[1].material.roughness_factor), (1.0, 0.3));
        assert_eq!(m[1].material.base_color_factor[3], 0.5);
    }

    #[test]
    fn errors_name_the_line() {
        let e = parse_obj(b"v 0 0 0\nv 1 0 0\nf 1 2 3\n", &no_external_files).unwrap_err();
        assert!(matches!(e, FormatError::Obj { line: 3, .. }), "{e}");
        let e = parse_obj(b"v 0 0 x\n", &no_external_files).unwrap_err();
        assert!(matches!(e, FormatError::Obj { line: 1, .. }), "{e}");
        let e = parse_obj(b"mtllib a.mtl\n", &no_external_files).unwrap_err();
        assert!(matches!(e, FormatError::Resolve { .. }), "{e}");
        let e = parse_obj(b"mtllib ../a.mtl\n", &no_external_files).unwrap_err();
        assert!(matches!(e, FormatError::UnsafeUri { .. }), "{e}");
        assert!(matches!(parse_obj(b"# nothing\n", &no_external_files), Err(FormatError::NoGeometry(_))));
    }

    #[test]
    fn faceless_obj_is_a_point_set_with_colours() {
        let g = parse_obj(b"v 0 0 0 1 0 0\nv 1 2 3 0 1 0\n", &no_external_files).unwrap();
        let AssetGeometry::Points(p) = g else { panic!("expected points") };
        assert_eq!(p.positions.len(), 2);
        assert_eq!(p.colors[0], [1.0, 0.0, 0.0]);
    }
}
