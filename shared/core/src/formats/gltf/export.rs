//! GLB export (see the module docs of [`crate::formats::gltf`]).

use super::schema::{
    opengl_projection, CAMERA_NODE_NAME, EXPORT_ZFAR_M, EXPORT_ZNEAR_M, EXTRAS_KEY, ROOT_NODE_NAME, SCENE_NAME,
};
use crate::formats::asset::GltfError;
use crate::geom::mesh::{compute_tangents, PbrMaterial, Rgba8Image};
use crate::geom::pose::Similarity;
use crate::physics::ScenePhysics;
use crate::scene::{Asset, Scene};
use glam::{Quat, Vec3};
use serde_json::{json, Value};

const GENERATOR: &str = concat!("zeroscene-core ", env!("CARGO_PKG_VERSION"));

const ARRAY_BUFFER: u32 = 34962;
pub(super) const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
pub(super) const UNSIGNED_INT: u32 = 5125;

/// Builds the JSON arrays and the BIN chunk.
#[derive(Default)]
pub(super) struct Builder {
    bin: Vec<u8>,
    buffer_views: Vec<Value>,
    pub(super) accessors: Vec<Value>,
    images: Vec<Value>,
    textures: Vec<Value>,
    materials: Vec<Value>,
    pub(super) meshes: Vec<Value>,
    pub(super) nodes: Vec<Value>,
    /// Root `extensions` (e.g. `KHR_physics_rigid_bodies`), each listed in `extensionsUsed`.
    pub(super) extensions: serde_json::Map<String, Value>,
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

    pub(super) fn push_accessor(
        &mut self,
        bytes: &[u8],
        count: usize,
        ty: &str,
        component: u32,
        target: u32,
        stride: Option<usize>,
    ) -> usize {
        let view = self.push_view(bytes, Some(target), stride);
        self.accessors.push(json!({ "bufferView": view, "componentType": component, "count": count, "type": ty }));
        self.accessors.len() - 1
    }

    pub(super) fn push_vec3(&mut self, data: &[Vec3], min_max: bool) -> usize {
        let i = self.push_accessor(bytemuck::cast_slice(data), data.len(), "VEC3", FLOAT, ARRAY_BUFFER, Some(12));
        if min_max {
            let (lo, hi) = crate::geom::mesh::bounds_of(data).unwrap_or((Vec3::ZERO, Vec3::ZERO));
            self.accessors[i]["min"] = json!([lo.x, lo.y, lo.z]);
            self.accessors[i]["max"] = json!([hi.x, hi.y, hi.z]);
        }
        i
    }

    fn push_png(&mut self, image: &Rgba8Image, keep_alpha: bool, asset: &str, what: &str) -> Result<usize, GltfError> {
        let png = encode_png(image, keep_alpha)
            .map_err(|message| GltfError::Export { asset: asset.to_owned(), message: format!("{what}: {message}") })?;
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
        let factor = [
            finite(f[0], "base colour")?,
            finite(f[1], "base colour")?,
            finite(f[2], "base colour")?,
            finite(f[3], "alpha")?,
        ];
        let mut pbr = json!({
            "baseColorFactor": factor,
            "metallicFactor": finite(m.metallic_factor, "metallic")?,
            "roughnessFactor": finite(m.roughness_factor, "roughness")?,
        });
        let finite_scale = |v: f32| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(GltfError::Export {
                    asset: asset.to_owned(),
                    message: "material normal scale is not finite".to_owned(),
                })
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
            let uv = self.push_accessor(
                bytemuck::cast_slice(&mesh.uvs),
                mesh.uvs.len(),
                "VEC2",
                FLOAT,
                ARRAY_BUFFER,
                Some(8),
            );
            attributes.insert("TEXCOORD_0".into(), json!(uv));
        }
        if mesh.material.normal_texture.is_some() && !mesh.uvs.is_empty() {
            let tangents = compute_tangents(&mesh.positions, &normals, &mesh.uvs, &mesh.indices);
            let t = self.push_accessor(
                bytemuck::cast_slice(&tangents),
                tangents.len(),
                "VEC4",
                FLOAT,
                ARRAY_BUFFER,
                Some(16),
            );
            attributes.insert("TANGENT".into(), json!(t));
        }
        if !mesh.colors.is_empty() {
            let colors: Vec<Vec3> = mesh.colors.iter().map(|c| Vec3::from(*c).clamp(Vec3::ZERO, Vec3::ONE)).collect();
            if colors.iter().any(|c| !c.is_finite()) {
                return Err(err("non-finite vertex colour".into()));
            }
            attributes.insert("COLOR_0".into(), json!(self.push_vec3(&colors, false)));
        }
        let indices = self.push_accessor(
            bytemuck::cast_slice(&mesh.indices),
            mesh.indices.len(),
            "SCALAR",
            UNSIGNED_INT,
            ELEMENT_ARRAY_BUFFER,
            None,
        );
        // Textures need TEXCOORD_0: a mesh without UVs is exported with its factors only.
        let material = if mesh.uvs.is_empty() {
            let m = &mesh.material;
            let untextured = PbrMaterial {
                base_color_texture: None,
                metallic_roughness_texture: None,
                normal_texture: None,
                ..m.clone()
            };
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
            return Err(GltfError::Export {
                asset: asset.name.clone(),
                message: "pose is not a finite similarity with positive scale".into(),
            });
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
        if !self.extensions.is_empty() {
            root["extensionsUsed"] = json!(self.extensions.keys().collect::<Vec<_>>());
            root["extensions"] = Value::Object(self.extensions);
        }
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
        let total32 =
            u32::try_from(total).map_err(|_| GltfError::Encode(format!("GLB of {total} bytes exceeds 4 GiB")))?;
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
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(&raw, image.width, image.height, color)
        .map_err(|e| e.to_string())?;
    Ok(out)
}

/// Exports a whole scene as GLB (see the module docs for the layout and the frame), without
/// physics ([`export_glb_with_physics`] adds it).
///
/// # Errors
/// [`GltfError::Export`] for an invalid mesh, pose or material of an asset (named in the error).
pub fn export_glb(scene: &Scene) -> Result<Vec<u8>, GltfError> {
    export_glb_with_physics(scene, None)
}

/// [`export_glb`] plus, when `physics` is given, rigid bodies and colliders through
/// `KHR_physics_rigid_bodies` and `KHR_implicit_shapes` and the scene's gravity in the scene's
/// extras (see [`super::physics`]).
///
/// # Errors
/// As [`export_glb`]; [`GltfError::Export`] for a body whose mass properties are not finite.
pub fn export_glb_with_physics(scene: &Scene, physics: Option<&ScenePhysics>) -> Result<Vec<u8>, GltfError> {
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
    // Node i + 1 is asset i (node 0 is the root).
    let physics_extras = match physics {
        Some(p) => {
            let (support_nodes, extras) = super::physics::write(&mut b, scene, p)?;
            children.extend(support_nodes);
            Some(extras)
        }
        None => None,
    };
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
    if let Some(p) = physics_extras {
        extras["physics"] = p;
    }
    let scene_json = json!({ "name": SCENE_NAME, "nodes": scene_nodes, "extras": { EXTRAS_KEY: extras } });
    b.finish(scene_json, cameras)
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
