//! glTF 2.0 import and GLB export.
//!
//! **Import** ([`import_gltf`], used by [`crate::formats::load_asset`]): GLB or JSON glTF; buffers
//! from the GLB `BIN` chunk, `data:` URIs (base64) or the caller's [`Resolver`]. Every triangle
//! primitive (triangles, strips, fans) of every mesh instance in the default scene (else the first
//! scene, else every root node) is read with its node transform baked in (normals by the inverse
//! transpose; winding flipped under mirroring transforms): `POSITION`, `NORMAL`, `TEXCOORD_0`,
//! `COLOR_0` (linear RGB), indices. Primitives that share a material are merged into one
//! [`Mesh`]; materials keep base colour / metallic / roughness factors, the base colour,
//! metallic-roughness and normal textures (decoded to RGBA8) and `normalTexture.scale` (the texture's `texCoord` set,
//! samplers, `KHR_texture_transform`, occlusion and emissive maps are not kept), `doubleSided`.
//! Point primitives become a point set when the file has no triangles; line primitives are skipped.
//!
//! **Export** ([`export_glb`], [`export_asset_glb`]): glTF 2.0 binary, one node per asset (node
//! name = asset name; `extras.zeroscene` = `{id, kind, label, camera_from_object}`), one PBR
//! metallic-roughness material per asset with embedded PNG textures (base colour sRGB,
//! metallic-roughness and normal linear), f32 `POSITION` (with min/max) / `NORMAL` /
//! `TEXCOORD_0` / `COLOR_0` / `TANGENT` (computed by [`crate::geom::mesh::compute_tangents`] when there is a normal
//! map, so that viewers do not generate their own and agree with the viewport; `TANGENT` is
//! not read back: the viewport computes the same tangents), u32 indices; a mesh without UVs is written without textures, one 4-byte-aligned bufferView per accessor with its
//! target. Scene frame: the assets' nodes sit under one root node `ZeroScene` that rotates the
//! OpenCV camera frame (x right, y down, z forward) into glTF axes (x right, y up, camera looking
//! down -z): `gltf_from_camera = diag(1, -1, -1)`, so a point `p_in_camera` appears at
//! `(x, -y, -z)`. When the scene has a camera, a node `input_camera` holds a glTF perspective
//! camera at the origin (`yfov` from `fy`, `aspectRatio` from the image size) so viewers can look
//! through the input camera; glTF cannot express a principal point off the image centre, so the
//! node's `extras.zeroscene` carries the full `intrinsics` and the `projection_matrix` they give
//! (column-major OpenGL, see [`opengl_projection`]), which a viewer sets to match exactly.
//! [`import_scene_glb`] reads such a file back into a [`Scene`].

use crate::geom::camera::PinholeCamera;
use crate::formats::{append_mesh, decode_image, resolve_relative, AssetGeometry, FormatError, PointSet, Resolver};
use crate::geom::mesh::{Mesh, PbrMaterial, Rgba8Image};
use crate::geom::pose::Similarity;
use crate::scene::{Asset, AssetKind, Scene};
use base64::Engine as _;
use glam::{Mat3, Mat4, Quat, Vec2, Vec3};
use serde_json::{json, Value};

/// Name of the root node that turns the OpenCV camera frame into glTF axes.
pub const ROOT_NODE_NAME: &str = "ZeroScene";
/// Name of the node that carries the input camera.
pub const CAMERA_NODE_NAME: &str = "input_camera";
/// Name of the glTF scene (not an asset or node name: three.js makes names unique across both).
pub const SCENE_NAME: &str = "scene";
/// Key under a node's / scene's `extras` that holds ZeroScene data.
pub const EXTRAS_KEY: &str = "zeroscene";
/// Near plane written into the exported perspective camera (metres).
pub const EXPORT_ZNEAR_M: f32 = 0.01;
const GENERATOR: &str = concat!("zeroscene-core ", env!("CARGO_PKG_VERSION"));

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;
const MAX_NODE_DEPTH: usize = 64;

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

/// The geometry of a glTF file; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportedGltf {
    pub geometry: AssetGeometry,
}

struct Context<'a> {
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
    Some(base64::engine::general_purpose::STANDARD.decode(data.trim()).map_err(|e| invalid(format!("bad base64 in data: URI: {e}"))))
}

fn load_uri(uri: &str, resolver: &Resolver<'_>) -> Result<Vec<u8>, FormatError> {
    match decode_data_uri(uri) {
        Some(r) => r,
        None => resolve_relative(uri, resolver),
    }
}

impl<'a> Context<'a> {
    fn new(gltf: &'a gltf::Gltf, resolver: &'a Resolver<'a>) -> Result<Self, FormatError> {
        let document = &gltf.document;
        let mut buffers = Vec::new();
        for buffer in document.buffers() {
            let data = match buffer.source() {
                gltf::buffer::Source::Bin => gltf.blob.clone().ok_or_else(|| invalid("buffer refers to a missing GLB BIN chunk"))?,
                gltf::buffer::Source::Uri(uri) => load_uri(uri, resolver)?,
            };
            if data.len() < buffer.length() {
                return Err(invalid(format!("buffer {} has {} bytes, needs {}", buffer.index(), data.len(), buffer.length())));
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
                let bytes = data.get(view.offset()..view.offset() + view.length()).ok_or_else(|| invalid("image view out of range"))?;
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
            return Ok(PbrMaterial { base_color_factor: [1.0; 4], metallic_factor: 1.0, roughness_factor: 1.0, ..Default::default() });
        };
        if let Some(m) = &self.materials[i] {
            return Ok(m.clone());
        }
        let pbr = material.pbr_metallic_roughness();
        let base_color_texture = pbr.base_color_texture().map(|t| self.image(t.texture().source())).transpose()?;
        let metallic_roughness_texture = pbr.metallic_roughness_texture().map(|t| self.image(t.texture().source())).transpose()?;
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
    fn primitive(&self, primitive: &gltf::Primitive<'_>) -> Result<Option<(Mesh, bool)>, FormatError> {
        use gltf::mesh::Mode;
        let buffers = &self.buffers;
        let reader = primitive.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
        let positions: Vec<Vec3> =
            reader.read_positions().ok_or_else(|| invalid("primitive without POSITION"))?.map(Vec3::from).collect();
        let n = positions.len();
        let check = |len: usize, what: &str| {
            if len == n { Ok(()) } else { Err(invalid(format!("{what} has {len} entries for {n} positions"))) }
        };
        let normals: Vec<Vec3> = reader.read_normals().map(|r| r.map(|v| Vec3::from(v).normalize_or(Vec3::Z)).collect()).unwrap_or_default();
        let uvs: Vec<Vec2> = reader.read_tex_coords(0).map(|r| r.into_f32().map(Vec2::from).collect()).unwrap_or_default();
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
                crate::formats::fan(&raw, &mut out);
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
    let mut points = PointSet::default();
    let mut stack: Vec<(gltf::Node<'_>, Mat4, usize)> = roots.into_iter().rev().map(|n| (n, Mat4::IDENTITY, 0)).collect();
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

/// Reads a GLB written by [`export_glb`] back into a [`Scene`]: every node with
/// `extras.zeroscene` becomes an asset (mesh in its own frame, pose from the node's TRS), the
/// camera comes from the scene's extras.
///
/// # Errors
/// As [`import_gltf`]; [`GltfError::Invalid`] when a ZeroScene node is malformed.
pub fn import_scene_glb(bytes: &[u8]) -> Result<Scene, FormatError> {
    let gltf = gltf::Gltf::from_slice(bytes).map_err(|e| FormatError::Gltf(GltfError::Parse(e.to_string())))?;
    let mut ctx = Context::new(&gltf, &crate::formats::no_external_files)?;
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
        let camera_from_object = Similarity::new(Quat::from_array(r).normalize(), Vec3::from(t), (s[0] + s[1] + s[2]) / 3.0);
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

// ---------------------------------------------------------------------------------------------
// Export

/// Builds the JSON arrays and the BIN chunk.
#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    buffer_views: Vec<Value>,
    accessors: Vec<Value>,
    images: Vec<Value>,
    textures: Vec<Value>,
    materials: Vec<Value>,
    meshes: Vec<Value>,
    nodes: Vec<Value>,
}

impl Builder {
    fn push_view(&mut self, bytes: &[u8], target: Option<u32>, stride: Option<usize>) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let mut view = json!({ "buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len() });
        if let Some(t) = target {
            view["target"] = json!(t);
        }
        if let Some(s) = stride {
            view["byteStride"] = json!(s);
        }
        self.bin.extend_from_slice(bytes);
        self.buffer_views.push(view);
        self.buffer_views.len() - 1
    }

    fn push_accessor(&mut self, bytes: &[u8], count: usize, ty: &str, component: u32, target: u32, stride: Option<usize>) -> usize {
        let view = self.push_view(bytes, Some(target), stride);
        self.accessors.push(json!({ "bufferView": view, "componentType": component, "count": count, "type": ty }));
        self.accessors.len() - 1
    }

    fn push_vec3(&mut self, data: &[Vec3], min_max: bool) -> usize {
        let i = self.push_accessor(bytemuck::cast_slice(data), data.len(), "VEC3", FLOAT, ARRAY_BUFFER, Some(12));
        if min_max {
            let (lo, hi) = crate::geom::mesh::bounds_of(data).unwrap_or((Vec3::ZERO, Vec3::ZERO));
            self.accessors[i]["min"] = json!([lo.x, lo.y, lo.z]);
            self.accessors[i]["max"] = json!([hi.x, hi.y, hi.z]);
        }
        i
    }

    fn push_png(&mut self, image: &Rgba8Image, keep_alpha: bool, asset: &str, what: &str) -> Result<usize, GltfError> {
        let png = encode_png(image, keep_alpha).map_err(|message| GltfError::Export { asset: asset.to_owned(), message: format!("{what}: {message}") })?;
        let view = self.push_view(&png, None, None);
        self.images.push(json!({ "bufferView": view, "mimeType": "image/png", "name": format!("{asset}_{what}") }));
        self.textures.push(json!({ "sampler": 0, "source": self.images.len() - 1 }));
        Ok(self.textures.len() - 1)
    }

    fn push_material(&mut self, m: &PbrMaterial, asset: &str) -> Result<usize, GltfError> {
        let finite = |v: f32, what: &str| {
            if v.is_finite() {
                Ok(v.clamp(0.0, 1.0))
            } else {
                Err(GltfError::Export { asset: asset.to_owned(), message: format!("material {what} is not finite") })
            }
        };
        let f = &m.base_color_factor;
        let factor = [finite(f[0], "base colour")?, finite(f[1], "base colour")?, finite(f[2], "base colour")?, finite(f[3], "alpha")?];
        let mut pbr = json!({
            "baseColorFactor": factor,
            "metallicFactor": finite(m.metallic_factor, "metallic")?,
            "roughnessFactor": finite(m.roughness_factor, "roughness")?,
        });
        let finite_scale = |v: f32| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(GltfError::Export { asset: asset.to_owned(), message: "material normal scale is not finite".to_owned() })
            }
        };
        let mut material = json!({ "name": m.name, "doubleSided": m.double_sided });
        let mut blend = factor[3] < 1.0;
        if let Some(t) = &m.base_color_texture {
            let alpha = t.pixels.iter().any(|p| p[3] != 255);
            blend |= alpha;
            pbr["baseColorTexture"] = json!({ "index": self.push_png(t, alpha, asset, "baseColor")? });
        }
        if let Some(t) = &m.metallic_roughness_texture {
            pbr["metallicRoughnessTexture"] = json!({ "index": self.push_png(t, false, asset, "metallicRoughness")? });
        }
        if let Some(t) = &m.normal_texture {
            material["normalTexture"] = json!({ "index": self.push_png(t, false, asset, "normal")? });
            if m.normal_scale != 1.0 {
                material["normalTexture"]["scale"] = json!(finite_scale(m.normal_scale)?);
            }
        }
        material["pbrMetallicRoughness"] = pbr;
        if blend {
            material["alphaMode"] = json!("BLEND");
        }
        self.materials.push(material);
        Ok(self.materials.len() - 1)
    }

    /// Adds the asset's mesh; `None` for an empty mesh.
    fn push_mesh(&mut self, asset: &Asset) -> Result<Option<usize>, GltfError> {
        let err = |message: String| GltfError::Export { asset: asset.name.clone(), message };
        let mesh = &asset.mesh;
        mesh.validate().map_err(|e| err(e.to_string()))?;
        if mesh.indices.is_empty() {
            return Ok(None);
        }
        let mut normals = if mesh.normals.is_empty() {
            let mut m = mesh.clone();
            m.compute_normals();
            m.normals
        } else {
            mesh.normals.clone()
        };
        for n in &mut normals {
            *n = n.normalize_or(Vec3::Z);
        }
        let mut attributes = serde_json::Map::new();
        attributes.insert("POSITION".into(), json!(self.push_vec3(&mesh.positions, true)));
        attributes.insert("NORMAL".into(), json!(self.push_vec3(&normals, false)));
        if !mesh.uvs.is_empty() {
            if mesh.uvs.iter().any(|uv| !uv.is_finite()) {
                return Err(err("non-finite texture coordinate".into()));
            }
            let uv = self.push_accessor(bytemuck::cast_slice(&mesh.uvs), mesh.uvs.len(), "VEC2", FLOAT, ARRAY_BUFFER, Some(8));
            attributes.insert("TEXCOORD_0".into(), json!(uv));
        }
        if mesh.material.normal_texture.is_some() && !mesh.uvs.is_empty() {
            let tangents = compute_tangents(&mesh.positions, &normals, &mesh.uvs, &mesh.indices);
            let t = self.push_accessor(bytemuck::cast_slice(&tangents), tangents.len(), "VEC4", FLOAT, ARRAY_BUFFER, Some(16));
            attributes.insert("TANGENT".into(), json!(t));
        }
        if !mesh.colors.is_empty() {
            let colors: Vec<Vec3> = mesh.colors.iter().map(|c| Vec3::from(*c).clamp(Vec3::ZERO, Vec3::ONE)).collect();
            if colors.iter().any(|c| !c.is_finite()) {
                return Err(err("non-finite vertex colour".into()));
            }
            attributes.insert("COLOR_0".into(), json!(self.push_vec3(&colors, false)));
        }
        let indices = self.push_accessor(bytemuck::cast_slice(&mesh.indices), mesh.indices.len(), "SCALAR", UNSIGNED_INT, ELEMENT_ARRAY_BUFFER, None);
        // Textures need TEXCOORD_0: a mesh without UVs is exported with its factors only.
        let material = if mesh.uvs.is_empty() {
            let m = &mesh.material;
            let untextured = PbrMaterial { base_color_texture: None, metallic_roughness_texture: None, normal_texture: None, ..m.clone() };
            self.push_material(&untextured, &asset.name)?
        } else {
            self.push_material(&mesh.material, &asset.name)?
        };
        self.meshes.push(json!({
            "name": asset.name,
            "primitives": [{ "attributes": attributes, "indices": indices, "material": material, "mode": 4 }],
        }));
        Ok(Some(self.meshes.len() - 1))
    }

    /// Adds a node for the asset with the given local transform.
    fn push_asset_node(&mut self, asset: &Asset, local: &Similarity) -> Result<usize, GltfError> {
        let mesh = self.push_mesh(asset)?;
        let p = &asset.camera_from_object;
        if !(p.translation.is_finite() && p.rotation.is_finite() && p.scale.is_finite() && p.scale > 0.0) {
            return Err(GltfError::Export { asset: asset.name.clone(), message: "pose is not a finite similarity with positive scale".into() });
        }
        let mut extras = json!({ "id": asset.id, "kind": asset.kind, "camera_from_object": p.to_rows() });
        if let Some(label) = asset.label {
            extras["label"] = json!(label);
        }
        let q = local.rotation.normalize();
        let mut node = json!({ "name": asset.name, "extras": { EXTRAS_KEY: extras } });
        if local.translation != Vec3::ZERO {
            node["translation"] = json!(local.translation.to_array());
        }
        if q != Quat::IDENTITY {
            node["rotation"] = json!(q.to_array());
        }
        if local.scale != 1.0 {
            node["scale"] = json!([local.scale, local.scale, local.scale]);
        }
        if let Some(m) = mesh {
            node["mesh"] = json!(m);
        }
        self.nodes.push(node);
        Ok(self.nodes.len() - 1)
    }

    fn finish(mut self, scene: Value, cameras: Vec<Value>) -> Result<Vec<u8>, GltfError> {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let mut root = json!({
            "asset": { "version": "2.0", "generator": GENERATOR },
            "scene": 0,
            "scenes": [scene],
            "nodes": self.nodes,
        });
        let mut put = |key: &str, v: Vec<Value>| {
            if !v.is_empty() {
                root[key] = Value::Array(v);
            }
        };
        put("meshes", self.meshes);
        put("materials", self.materials);
        put("accessors", self.accessors);
        put("bufferViews", self.buffer_views);
        put("cameras", cameras);
        if !self.textures.is_empty() {
            root["textures"] = Value::Array(self.textures);
            root["images"] = Value::Array(self.images);
            // Linear magnification, trilinear minification, repeat.
            root["samplers"] = json!([{ "magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497 }]);
        }
        if !self.bin.is_empty() {
            root["buffers"] = json!([{ "byteLength": self.bin.len() }]);
        }
        let mut json_bytes = serde_json::to_vec(&root).map_err(|e| GltfError::Encode(e.to_string()))?;
        while !json_bytes.len().is_multiple_of(4) {
            json_bytes.push(b' ');
        }
        let bin_chunk = if self.bin.is_empty() { 0 } else { 8 + self.bin.len() };
        let total = 12 + 8 + json_bytes.len() + bin_chunk;
        let total32 = u32::try_from(total).map_err(|_| GltfError::Encode(format!("GLB of {total} bytes exceeds 4 GiB")))?;
        let mut out = Vec::with_capacity(total);
        out.extend_from_slice(b"glTF");
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&total32.to_le_bytes());
        out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&json_bytes);
        if !self.bin.is_empty() {
            out.extend_from_slice(&(self.bin.len() as u32).to_le_bytes());
            out.extend_from_slice(b"BIN\0");
            out.extend_from_slice(&self.bin);
        }
        Ok(out)
    }
}

/// Per-vertex glTF `TANGENT`s; see [`crate::geom::mesh::compute_tangents`] (which holds the
/// handedness convention).
pub use crate::geom::mesh::compute_tangents;

fn encode_png(image: &Rgba8Image, keep_alpha: bool) -> Result<Vec<u8>, String> {
    use image::ImageEncoder as _;
    let n = (image.width as usize) * (image.height as usize);
    if image.width == 0 || image.height == 0 || image.pixels.len() != n {
        return Err(format!("image is {}x{} with {} pixels", image.width, image.height, image.pixels.len()));
    }
    let (raw, color): (Vec<u8>, _) = if keep_alpha {
        (image.pixels.iter().flatten().copied().collect(), image::ExtendedColorType::Rgba8)
    } else {
        (image.pixels.iter().flat_map(|p| [p[0], p[1], p[2]]).collect(), image::ExtendedColorType::Rgb8)
    };
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out).write_image(&raw, image.width, image.height, color).map_err(|e| e.to_string())?;
    Ok(out)
}

/// Exports a whole scene as GLB (see the module docs for the layout and the frame).
///
/// # Errors
/// [`GltfError::Export`] for an invalid mesh, pose or material of an asset (named in the error).
pub fn export_glb(scene: &Scene) -> Result<Vec<u8>, GltfError> {
    let mut b = Builder::default();
    b.nodes.push(json!({
        "name": ROOT_NODE_NAME,
        // 180 degrees about x: (x, y, z) in OpenCV camera axes -> (x, -y, -z) in glTF axes.
        "rotation": [1.0, 0.0, 0.0, 0.0],
    }));
    let mut children = Vec::new();
    for asset in &scene.assets {
        children.push(b.push_asset_node(asset, &asset.camera_from_object)?);
    }
    if !children.is_empty() {
        b.nodes[0]["children"] = json!(children);
    }
    let mut scene_nodes = vec![0];
    let mut cameras = Vec::new();
    let mut extras = json!({ "frame": "root node ZeroScene maps the OpenCV input-camera frame (metres) to glTF axes" });
    if let Some(cam) = &scene.camera {
        let yfov = cam.fov_y_rad();
        let aspect = cam.width as f32 / cam.height.max(1) as f32;
        if yfov.is_finite() && yfov > 0.0 && aspect.is_finite() && aspect > 0.0 {
            cameras.push(json!({
                "name": CAMERA_NODE_NAME, "type": "perspective",
                "perspective": { "yfov": yfov, "aspectRatio": aspect, "znear": EXPORT_ZNEAR_M },
            }));
            // glTF's perspective camera has no principal point: the full intrinsics and the
            // OpenGL projection they give go in the node's extras (three.js:
            // `camera.projectionMatrix.fromArray(extras.zeroscene.projection_matrix)`).
            b.nodes.push(json!({ "name": CAMERA_NODE_NAME, "camera": 0, "extras": { EXTRAS_KEY: {
                "intrinsics": { "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "width": cam.width, "height": cam.height },
                "projection_matrix": opengl_projection(cam, EXPORT_ZNEAR_M, EXPORT_ZFAR_M),
                "projection_matrix_layout": "column-major, OpenGL clip space (z in -1..1), glTF camera axes",
            } } }));
            scene_nodes.push(b.nodes.len() - 1);
        }
        extras["camera"] = json!(cam);
    }
    let scene_json = json!({ "name": SCENE_NAME, "nodes": scene_nodes, "extras": { EXTRAS_KEY: extras } });
    b.finish(scene_json, cameras)
}

/// Far plane of the projection written into the camera node's extras (metres).
pub const EXPORT_ZFAR_M: f32 = 1000.0;

/// The OpenGL projection (column-major, clip z in -1..1) of `cam` for a camera with glTF axes
/// (x right, y up, looking down -z), principal point included. OpenCV puts pixel i's centre at
/// u = i, OpenGL at window x = i + 0.5: pixel `(u, v)` maps to NDC `(2(u + 0.5)/w - 1,
/// 1 - 2(v + 0.5)/h)`, so both sample the same ray for every pixel.
pub fn opengl_projection(cam: &PinholeCamera, near: f32, far: f32) -> [f32; 16] {
    let (w, h) = (cam.width as f32, cam.height.max(1) as f32);
    let (a, b) = (-(far + near) / (far - near), -2.0 * far * near / (far - near));
    [
        2.0 * cam.fx / w, 0.0, 0.0, 0.0,
        0.0, 2.0 * cam.fy / h, 0.0, 0.0,
        1.0 - 2.0 * (cam.cx + 0.5) / w, 2.0 * (cam.cy + 0.5) / h - 1.0, a, -1.0,
        0.0, 0.0, b, 0.0,
    ]
}

/// Exports one asset as GLB in its own frame (the node has no transform; its pose in the scene
/// is kept in `extras.zeroscene.camera_from_object`, row-major).
///
/// # Errors
/// As [`export_glb`].
pub fn export_asset_glb(asset: &Asset) -> Result<Vec<u8>, GltfError> {
    let mut b = Builder::default();
    let node = b.push_asset_node(asset, &Similarity::IDENTITY)?;
    b.finish(json!({ "name": SCENE_NAME, "nodes": [node] }), Vec::new())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::formats::no_external_files;

    fn textured_asset() -> Asset {
        let mut mesh = Mesh::cuboid(Vec3::new(0.1, 0.2, 0.3));
        let mut tex = Rgba8Image::new(4, 2, [0, 0, 0, 255]);
        tex.set(1, 0, [200, 10, 20, 255]);
        mesh.material.base_color_texture = Some(tex);
        mesh.material.metallic_roughness_texture = Some(Rgba8Image::new(2, 2, [0, 128, 255, 255]));
        mesh.material.normal_texture = Some(Rgba8Image::new(2, 2, [128, 128, 255, 255]));
        mesh.material.normal_scale = 0.75;
        mesh.colors = vec![[0.5, 0.25, 1.0]; mesh.positions.len()];
        Asset {
            id: "object-1".into(),
            name: "box".into(),
            kind: AssetKind::Foreground,
            label: Some(3),
            mesh,
            camera_from_object: Similarity::new(Quat::from_rotation_y(0.4), Vec3::new(0.1, -0.2, 1.5), 0.5),
        }
    }

    #[test]
    fn glb_structure_is_aligned() {
        let scene = Scene { camera: Some(PinholeCamera::from_fov_y(1.0, 640, 480)), assets: vec![textured_asset()] };
        let glb = export_glb(&scene).unwrap();
        assert_eq!(&glb[..4], b"glTF");
        assert_eq!(u32::from_le_bytes(glb[8..12].try_into().unwrap()) as usize, glb.len());
        let json_len = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
        assert_eq!(json_len % 4, 0);
        assert_eq!(&glb[16..20], b"JSON");
        let root: Value = serde_json::from_slice(&glb[20..20 + json_len]).unwrap();
        assert_eq!(&glb[24 + json_len..28 + json_len], b"BIN\0");
        for v in root["bufferViews"].as_array().unwrap() {
            assert_eq!(v["byteOffset"].as_u64().unwrap() % 4, 0);
        }
        assert_eq!(root["nodes"][1]["name"], "box");
        assert_eq!(root["nodes"][1]["extras"]["zeroscene"]["kind"], "foreground");
        assert_eq!(root["images"].as_array().unwrap().len(), 3);
        let pos = &root["accessors"][root["meshes"][0]["primitives"][0]["attributes"]["POSITION"].as_u64().unwrap() as usize];
        assert_eq!(pos["min"], json!([-0.1f32, -0.2f32, -0.3f32]));
    }

    #[test]
    fn scene_round_trip() {
        let mut plane = Asset { id: "plane-0".into(), name: "floor".into(), kind: AssetKind::Background, label: None, ..textured_asset() };
        plane.mesh = Mesh::cuboid(Vec3::new(1.0, 0.01, 1.0));
        let scene = Scene { camera: Some(PinholeCamera::new(500.0, 510.0, 320.0, 240.0, 640, 480)), assets: vec![textured_asset(), plane] };
        let back = import_scene_glb(&export_glb(&scene).unwrap()).unwrap();
        assert_eq!(back.camera, scene.camera);
        assert_eq!(back.assets.len(), 2);
        for (a, b) in scene.assets.iter().zip(&back.assets) {
            assert_eq!((&a.id, &a.name, a.kind, a.label), (&b.id, &b.name, b.kind, b.label));
            assert_eq!(a.mesh.positions, b.mesh.positions);
            assert_eq!(a.mesh.indices, b.mesh.indices);
            assert_eq!(a.mesh.uvs, b.mesh.uvs);
            assert_eq!(a.mesh.material.base_color_texture, b.mesh.material.base_color_texture);
            assert_eq!(a.mesh.material.metallic_roughness_texture, b.mesh.material.metallic_roughness_texture);
            assert_eq!(a.mesh.material.normal_texture, b.mesh.material.normal_texture);
            assert_eq!(a.mesh.material.normal_scale, b.mesh.material.normal_scale);
            let p = Vec3::new(0.3, -0.1, 0.2);
            assert!((a.camera_from_object.transform_point(p) - b.camera_from_object.transform_point(p)).length() < 1e-6);
        }
    }

    #[test]
    fn scene_import_bakes_the_camera_flip() {
        let asset = textured_asset();
        let glb = export_glb(&Scene { camera: None, assets: vec![asset.clone()] }).unwrap();
        let AssetGeometry::Meshes(meshes) = import_gltf(&glb, &no_external_files).unwrap().geometry else { panic!() };
        assert_eq!(meshes.len(), 1);
        for (p, q) in asset.mesh.positions.iter().zip(&meshes[0].positions) {
            let c = asset.camera_from_object.transform_point(*p);
            assert!((Vec3::new(c.x, -c.y, -c.z) - *q).length() < 1e-5);
        }
        // A rotation keeps the winding: every face still points away from the centre.
        let centre = asset.camera_from_object.translation * Vec3::new(1.0, -1.0, -1.0);
        for t in 0..meshes[0].triangle_count() {
            let [a, b, c] = meshes[0].triangle(t);
            assert!((b - a).cross(c - a).dot((a + b + c) / 3.0 - centre) > 0.0);
        }
    }

    #[test]
    fn json_gltf_with_data_uris() {
        // Turn an exported GLB into a .gltf whose buffer is a base64 data: URI.
        let asset = textured_asset();
        let glb = export_asset_glb(&asset).unwrap();
        let json_len = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
        let mut root: Value = serde_json::from_slice(&glb[20..20 + json_len]).unwrap();
        let bin = &glb[28 + json_len..];
        let uri = format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(bin));
        root["buffers"][0]["uri"] = json!(uri);
        let text = serde_json::to_vec(&root).unwrap();
        let loaded = crate::formats::load_asset(&text, "box.gltf", &no_external_files).unwrap();
        assert_eq!(loaded.format, crate::formats::FormatKind::Gltf);
        let AssetGeometry::Meshes(m) = loaded.geometry else { panic!() };
        assert_eq!(m[0].positions, asset.mesh.positions);
        assert_eq!(m[0].material.normal_texture, asset.mesh.material.normal_texture);
        // A relative URI goes to the resolver; an escaping one never does.
        root["buffers"][0]["uri"] = json!("../secret.bin");
        let e = crate::formats::load_asset(&serde_json::to_vec(&root).unwrap(), "box.gltf", &|_: &str| -> Result<Vec<u8>, String> {
            panic!("resolver must not be called")
        });
        assert!(matches!(e, Err(FormatError::UnsafeUri { .. })));
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(import_gltf(b"glTF\x02\0\0\0\x0c\0\0\0", &no_external_files).is_err());
        assert!(import_gltf(b"{\"asset\":{\"version\":\"2.0\"}}", &no_external_files).is_err());
        let mut a = textured_asset();
        a.mesh.indices.push(999);
        assert!(matches!(export_asset_glb(&a), Err(GltfError::Export { .. })));
        let mut a = textured_asset();
        a.camera_from_object.scale = f32::NAN;
        assert!(export_glb(&Scene { camera: None, assets: vec![a] }).is_err());
    }

    #[test]
    fn tangents_follow_u_and_handedness() {
        let m = Mesh::cuboid(Vec3::ONE);
        let t = compute_tangents(&m.positions, &m.normals, &m.uvs, &m.indices);
        for (v, t) in t.iter().enumerate() {
            let tv = Vec3::new(t[0], t[1], t[2]);
            assert!((tv.length() - 1.0).abs() < 1e-5 && tv.dot(m.normals[v]).abs() < 1e-5);
            assert!(t[3] == 1.0 || t[3] == -1.0);
        }
        // A quad in the xy plane with u along +x and v (down) along -y: tangent +x.
        let pos = [Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.0), Vec3::new(1.0, 1.0, 0.0)];
        let uv = [Vec2::new(0.0, 1.0), Vec2::new(1.0, 1.0), Vec2::new(1.0, 0.0)];
        let t = compute_tangents(&pos, &[Vec3::Z; 3], &uv, &[0, 1, 2]);
        assert!((Vec3::new(t[0][0], t[0][1], t[0][2]) - Vec3::X).length() < 1e-6);
        // Mirrored u flips the tangent and keeps it unit.
        let uv_m = [Vec2::new(1.0, 1.0), Vec2::new(0.0, 1.0), Vec2::new(0.0, 0.0)];
        let t = compute_tangents(&pos, &[Vec3::Z; 3], &uv_m, &[0, 1, 2]);
        assert!((Vec3::new(t[0][0], t[0][1], t[0][2]) + Vec3::X).length() < 1e-6);
        assert_ne!(t[0][3], 0.0);
    }

    #[test]
    fn mirrored_node_flips_winding() {
        let mut m = Mesh::cuboid(Vec3::ONE);
        bake(&mut m, Mat4::from_scale(Vec3::new(-1.0, 1.0, 1.0)));
        for t in 0..m.triangle_count() {
            let [a, b, c] = m.triangle(t);
            assert!((b - a).cross(c - a).dot(a + b + c) > 0.0);
        }
    }

    #[test]
    fn camera_node_extras_carry_the_projection_with_the_principal_point() {
        let cam = PinholeCamera::new(500.0, 510.0, 300.0, 250.0, 640, 480);
        let glb = export_glb(&Scene { camera: Some(cam), assets: vec![textured_asset()] }).unwrap();
        let doc = gltf::Gltf::from_slice(&glb).unwrap();
        let node = doc.nodes().find(|n| n.name() == Some(CAMERA_NODE_NAME)).unwrap();
        let extras: Value = serde_json::from_str(node.extras().as_ref().unwrap().get()).unwrap();
        let m: Vec<f32> = serde_json::from_value(extras[EXTRAS_KEY]["projection_matrix"].clone()).unwrap();
        let m = Mat4::from_cols_slice(&m);
        // An OpenCV point seen at pixel (u, v) lands at NDC (2(u + 0.5)/w - 1, 1 - 2(v + 0.5)/h):
        // OpenGL's pixel centres are at half-integer window coordinates.
        let p_cv = Vec3::new(0.2, -0.1, 2.0);
        let px = cam.project(p_cv).unwrap();
        let clip = m * crate::geom::camera::gltf_from_opencv(p_cv).extend(1.0);
        let ndc = clip.truncate() / clip.w;
        assert!((ndc.x - (2.0 * (px.x + 0.5) / 640.0 - 1.0)).abs() < 1e-5 && (ndc.y - (1.0 - 2.0 * (px.y + 0.5) / 480.0)).abs() < 1e-5, "{ndc}");
        assert!(ndc.z > -1.0 && ndc.z < 1.0);
        assert_eq!(extras[EXTRAS_KEY]["intrinsics"]["cx"], 300.0);
    }
}
