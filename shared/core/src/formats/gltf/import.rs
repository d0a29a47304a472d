//! glTF / GLB import (see the module docs of [`crate::formats::gltf`]).

use super::schema::EXTRAS_KEY;
use crate::formats::asset::{
    append_mesh, decode_image, resolve_relative, AssetGeometry, FormatError, GltfError, PointAsset, Resolver,
};
use crate::geom::camera::PinholeCamera;
use crate::geom::mesh::{Mesh, PbrMaterial, Rgba8Image};
use crate::geom::pose::Similarity;
use crate::scene::{Asset, AssetKind, Scene};
use base64::Engine as _;
use glam::{Mat3, Mat4, Quat, Vec2, Vec3};
use serde_json::Value;

const MAX_NODE_DEPTH: usize = 64;

/// The geometry of a glTF file; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportedGltf {
    pub geometry: AssetGeometry,
}

pub(super) struct Context<'a> {
    buffers: Vec<Vec<u8>>,
    images: Vec<Option<Rgba8Image>>,
    materials: Vec<Option<PbrMaterial>>,
    resolver: &'a Resolver<'a>,
}

fn invalid(message: impl Into<String>) -> FormatError {
    FormatError::Gltf(GltfError::Invalid(message.into()))
}

fn decode_data_uri(uri: &str) -> Option<Result<Vec<u8>, FormatError>> {
    let rest = uri.strip_prefix("data:")?;
    let Some((meta, data)) = rest.split_once(',') else { return Some(Err(invalid("data: URI without a comma"))) };
    if !meta.ends_with(";base64") {
        return Some(Err(invalid("data: URI is not base64")));
    }
    Some(
        base64::engine::general_purpose::STANDARD
            .decode(data.trim())
            .map_err(|e| invalid(format!("bad base64 in data: URI: {e}"))),
    )
}

fn load_uri(uri: &str, resolver: &Resolver<'_>) -> Result<Vec<u8>, FormatError> {
    match decode_data_uri(uri) {
        Some(r) => r,
        None => resolve_relative(uri, resolver),
    }
}

impl<'a> Context<'a> {
    pub(super) fn new(gltf: &'a gltf::Gltf, resolver: &'a Resolver<'a>) -> Result<Self, FormatError> {
        let document = &gltf.document;
        let mut buffers = Vec::new();
        for buffer in document.buffers() {
            let data = match buffer.source() {
                gltf::buffer::Source::Bin => {
                    gltf.blob.clone().ok_or_else(|| invalid("buffer refers to a missing GLB BIN chunk"))?
                }
                gltf::buffer::Source::Uri(uri) => load_uri(uri, resolver)?,
            };
            if data.len() < buffer.length() {
                return Err(invalid(format!(
                    "buffer {} has {} bytes, needs {}",
                    buffer.index(),
                    data.len(),
                    buffer.length()
                )));
            }
            buffers.push(data);
        }
        for view in document.views() {
            let end = view.offset().checked_add(view.length());
            if end.is_none_or(|end| end > view.buffer().length()) {
                return Err(invalid(format!("bufferView {} runs past its buffer", view.index())));
            }
        }
        for accessor in document.accessors() {
            if accessor.count() == 0 {
                return Err(invalid(format!("accessor {} has count 0", accessor.index())));
            }
        }
        Ok(Self {
            buffers,
            images: vec![None; document.images().len()],
            materials: vec![None; document.materials().len()],
            resolver,
        })
    }

    fn image(&mut self, image: gltf::Image<'_>) -> Result<Rgba8Image, FormatError> {
        let i = image.index();
        if let Some(img) = &self.images[i] {
            return Ok(img.clone());
        }
        let name = image.name().map_or_else(|| format!("image {i}"), str::to_owned);
        let decoded = match image.source() {
            gltf::image::Source::View { view, .. } => {
                let data = &self.buffers[view.buffer().index()];
                let bytes = data
                    .get(view.offset()..view.offset() + view.length())
                    .ok_or_else(|| invalid("image view out of range"))?;
                decode_image(bytes, &name)?
            }
            gltf::image::Source::Uri { uri, .. } => decode_image(&load_uri(uri, self.resolver)?, uri)?,
        };
        self.images[i] = Some(decoded.clone());
        Ok(decoded)
    }

    fn material(&mut self, material: gltf::Material<'_>) -> Result<PbrMaterial, FormatError> {
        let Some(i) = material.index() else {
            // glTF's default material: white, fully metallic, fully rough.
            return Ok(PbrMaterial {
                base_color_factor: [1.0; 4],
                metallic_factor: 1.0,
                roughness_factor: 1.0,
                ..Default::default()
            });
        };
        if let Some(m) = &self.materials[i] {
            return Ok(m.clone());
        }
        let pbr = material.pbr_metallic_roughness();
        let base_color_texture = pbr.base_color_texture().map(|t| self.image(t.texture().source())).transpose()?;
        let metallic_roughness_texture =
            pbr.metallic_roughness_texture().map(|t| self.image(t.texture().source())).transpose()?;
        let normal_texture = material.normal_texture().map(|t| self.image(t.texture().source())).transpose()?;
        let normal_scale = material.normal_texture().map_or(1.0, |t| t.scale());
        let out = PbrMaterial {
            name: material.name().map_or_else(|| format!("material-{i}"), str::to_owned),
            base_color_factor: pbr.base_color_factor(),
            metallic_factor: pbr.metallic_factor(),
            roughness_factor: pbr.roughness_factor(),
            base_color_texture,
            metallic_roughness_texture,
            normal_texture,
            normal_scale: if normal_scale.is_finite() { normal_scale } else { 1.0 },
            double_sided: material.double_sided(),
        };
        self.materials[i] = Some(out.clone());
        Ok(out)
    }

    /// Reads one primitive in its mesh's own frame; `None` for line primitives.
    pub(super) fn primitive(&self, primitive: &gltf::Primitive<'_>) -> Result<Option<(Mesh, bool)>, FormatError> {
        use gltf::mesh::Mode;
        let buffers = &self.buffers;
        let reader = primitive.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
        let positions: Vec<Vec3> =
            reader.read_positions().ok_or_else(|| invalid("primitive without POSITION"))?.map(Vec3::from).collect();
        let n = positions.len();
        let check = |len: usize, what: &str| {
            if len == n {
                Ok(())
            } else {
                Err(invalid(format!("{what} has {len} entries for {n} positions")))
            }
        };
        let normals: Vec<Vec3> =
            reader.read_normals().map(|r| r.map(|v| Vec3::from(v).normalize_or(Vec3::Z)).collect()).unwrap_or_default();
        let uvs: Vec<Vec2> =
            reader.read_tex_coords(0).map(|r| r.into_f32().map(Vec2::from).collect()).unwrap_or_default();
        let colors: Vec<[f32; 3]> = reader.read_colors(0).map(|r| r.into_rgb_f32().collect()).unwrap_or_default();
        for (len, what) in [(normals.len(), "NORMAL"), (uvs.len(), "TEXCOORD_0"), (colors.len(), "COLOR_0")] {
            if len != 0 {
                check(len, what)?;
            }
        }
        let raw: Vec<u32> = match reader.read_indices() {
            Some(r) => r.into_u32().collect(),
            None => (0..n as u32).collect(),
        };
        if primitive.indices().is_some() && raw.len() != primitive.indices().map_or(0, |a| a.count()) {
            return Err(invalid("index accessor is truncated"));
        }
        let (indices, is_points) = match primitive.mode() {
            Mode::Triangles => (raw[..raw.len() - raw.len() % 3].to_vec(), false),
            Mode::TriangleStrip => {
                let mut out = Vec::with_capacity(3 * raw.len().saturating_sub(2));
                for k in 0..raw.len().saturating_sub(2) {
                    if k % 2 == 0 {
                        out.extend_from_slice(&[raw[k], raw[k + 1], raw[k + 2]]);
                    } else {
                        out.extend_from_slice(&[raw[k + 1], raw[k], raw[k + 2]]);
                    }
                }
                (out, false)
            }
            Mode::TriangleFan => {
                let mut out = Vec::new();
                crate::formats::asset::fan(&raw, &mut out);
                (out, false)
            }
            Mode::Points => (raw, true),
            Mode::Lines | Mode::LineLoop | Mode::LineStrip => return Ok(None),
        };
        if let Some(&bad) = indices.iter().find(|&&i| i as usize >= n) {
            return Err(invalid(format!("index {bad} out of range for {n} vertices")));
        }
        Ok(Some((Mesh { positions, normals, uvs, colors, indices, material: PbrMaterial::default() }, is_points)))
    }
}

fn bake(mesh: &mut Mesh, world: Mat4) {
    if world == Mat4::IDENTITY {
        return;
    }
    for p in &mut mesh.positions {
        *p = world.transform_point3(*p);
    }
    let linear = Mat3::from_mat4(world);
    let det = linear.determinant();
    let normal_matrix = if det.abs() > f32::MIN_POSITIVE { linear.inverse().transpose() } else { linear };
    for n in &mut mesh.normals {
        *n = (normal_matrix * *n).normalize_or(Vec3::Z);
    }
    if det < 0.0 {
        for tri in mesh.indices.chunks_exact_mut(3) {
            tri.swap(1, 2);
        }
    }
}

/// Imports the triangle geometry and materials of a glTF file (see the module docs).
///
/// # Errors
/// [`FormatError::Gltf`] for unparsable or inconsistent documents, [`FormatError::Resolve`] /
/// [`FormatError::UnsafeUri`] for external files, [`FormatError::Image`] for undecodable textures.
pub fn import_gltf(bytes: &[u8], resolver: &Resolver<'_>) -> Result<ImportedGltf, FormatError> {
    let gltf = gltf::Gltf::from_slice(bytes).map_err(|e| FormatError::Gltf(GltfError::Parse(e.to_string())))?;
    let mut ctx = Context::new(&gltf, resolver)?;
    let document = &gltf.document;
    let roots: Vec<gltf::Node<'_>> = match document.default_scene().or_else(|| document.scenes().next()) {
        Some(scene) => scene.nodes().collect(),
        None => {
            let mut is_child = vec![false; document.nodes().len()];
            for node in document.nodes() {
                for c in node.children() {
                    is_child[c.index()] = true;
                }
            }
            document.nodes().filter(|n| !is_child[n.index()]).collect()
        }
    };
    // Material index (None = default material) -> merged mesh, in order of first appearance.
    let mut buckets: Vec<(Option<usize>, Mesh)> = Vec::new();
    let mut points = PointAsset::default();
    let mut stack: Vec<(gltf::Node<'_>, Mat4, usize)> =
        roots.into_iter().rev().map(|n| (n, Mat4::IDENTITY, 0)).collect();
    while let Some((node, parent, depth)) = stack.pop() {
        if depth > MAX_NODE_DEPTH {
            return Err(invalid("node hierarchy is deeper than 64 levels (or has a cycle)"));
        }
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        if let Some(mesh) = node.mesh() {
            for primitive in mesh.primitives() {
                let Some((mut part, is_points)) = ctx.primitive(&primitive)? else { continue };
                bake(&mut part, world);
                if is_points {
                    for &i in &part.indices {
                        points.positions.push(part.positions[i as usize]);
                    }
                    continue;
                }
                if part.indices.is_empty() {
                    continue;
                }
                let key = primitive.material().index();
                match buckets.iter_mut().find(|(k, _)| *k == key) {
                    Some((_, dst)) => append_mesh(dst, &part),
                    None => {
                        part.material = ctx.material(primitive.material())?;
                        buckets.push((key, part));
                    }
                }
            }
        }
        for child in node.children().collect::<Vec<_>>().into_iter().rev() {
            stack.push((child, world, depth + 1));
        }
    }
    if !buckets.is_empty() {
        return Ok(ImportedGltf { geometry: AssetGeometry::Meshes(buckets.into_iter().map(|(_, m)| m).collect()) });
    }
    if !points.positions.is_empty() {
        return Ok(ImportedGltf { geometry: AssetGeometry::Points(points) });
    }
    Err(FormatError::NoGeometry("glTF"))
}

/// Reads a GLB written by [`export_glb`](super::export_glb) back into a [`Scene`]: every node with
/// `extras.zeroscene` becomes an asset (mesh in its own frame, pose from the node's TRS), the
/// camera comes from the scene's extras.
///
/// # Errors
/// As [`import_gltf`]; [`GltfError::Invalid`] when a ZeroScene node is malformed.
pub fn import_scene_glb(bytes: &[u8]) -> Result<Scene, FormatError> {
    let gltf = gltf::Gltf::from_slice(bytes).map_err(|e| FormatError::Gltf(GltfError::Parse(e.to_string())))?;
    let mut ctx = Context::new(&gltf, &crate::formats::asset::no_external_files)?;
    let document = &gltf.document;
    let extras_of = |raw: &gltf::json::Extras| -> Option<Value> {
        let v: Value = serde_json::from_str(raw.as_ref()?.get()).ok()?;
        v.get(EXTRAS_KEY).cloned()
    };
    let camera = document
        .scenes()
        .next()
        .and_then(|s| extras_of(s.extras()))
        .and_then(|z| z.get("camera").cloned())
        .and_then(|c| serde_json::from_value::<PinholeCamera>(c).ok());
    let mut assets = Vec::new();
    for node in document.nodes() {
        let Some(z) = extras_of(node.extras()) else { continue };
        let Some(id) = z.get("id").and_then(Value::as_str) else { continue };
        let kind: AssetKind = serde_json::from_value(z.get("kind").cloned().unwrap_or(Value::Null))
            .map_err(|e| invalid(format!("node {id:?}: bad kind: {e}")))?;
        let label = z.get("label").and_then(Value::as_u64).and_then(|l| u32::try_from(l).ok());
        let (t, r, s) = node.transform().decomposed();
        let camera_from_object =
            Similarity::new(Quat::from_array(r).normalize(), Vec3::from(t), (s[0] + s[1] + s[2]) / 3.0);
        let mut mesh = Mesh::default();
        if let Some(m) = node.mesh() {
            let mut first = true;
            for primitive in m.primitives() {
                let Some((part, false)) = ctx.primitive(&primitive)? else { continue };
                if first {
                    mesh = part;
                    mesh.material = ctx.material(primitive.material())?;
                    first = false;
                } else {
                    append_mesh(&mut mesh, &part);
                }
            }
        }
        assets.push(Asset {
            id: id.to_owned(),
            name: node.name().unwrap_or(id).to_owned(),
            kind,
            label,
            mesh,
            camera_from_object,
        });
    }
    Ok(Scene { camera, assets })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn mirrored_node_flips_winding() {
        let mut m = Mesh::cuboid(Vec3::ONE);
        bake(&mut m, Mat4::from_scale(Vec3::new(-1.0, 1.0, 1.0)));
        for t in 0..m.triangle_count() {
            let [a, b, c] = m.triangle(t);
            assert!((b - a).cross(c - a).dot(a + b + c) > 0.0);
        }
    }
}
