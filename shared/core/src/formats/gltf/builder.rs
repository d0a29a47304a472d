//! The glTF document under construction: buffers, accessors, meshes, materials, textures and
//! nodes, shared by the scene export and the physics extensions (`super::physics`).

use super::schema::EXTRAS_KEY;
use crate::formats::asset::GltfError;
use crate::geom::mesh::{compute_tangents, PbrMaterial, Rgba8Image};
use crate::geom::pose::Similarity;
use crate::scene::Asset;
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
    pub(super) fn push_asset_node(&mut self, asset: &Asset, local: &Similarity) -> Result<usize, GltfError> {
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

    pub(super) fn finish(mut self, scene: Value, cameras: Vec<Value>) -> Result<Vec<u8>, GltfError> {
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
