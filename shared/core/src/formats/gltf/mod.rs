//! glTF 2.0 import and GLB export.
//!
//! Files: `schema.rs` the ZeroScene names and camera conventions inside glTF (both directions),
//! `import.rs` the reader, `export.rs` the GLB writer, `physics.rs` the rigid bodies and colliders
//! (both directions); this file is their public face.
//!
//! **Import** ([`import_gltf`], used by [`crate::formats::load_asset`]): GLB or JSON glTF; buffers
//! from the GLB `BIN` chunk, `data:` URIs (base64) or the caller's [`Resolver`](crate::formats::Resolver). Every triangle
//! primitive (triangles, strips, fans) of every mesh instance in the default scene (else the first
//! scene, else every root node) is read with its node transform baked in (normals by the inverse
//! transpose; winding flipped under mirroring transforms): `POSITION`, `NORMAL`, `TEXCOORD_0`,
//! `COLOR_0` (linear RGB), indices. Primitives that share a material are merged into one
//! [`Mesh`](crate::geom::mesh::Mesh); materials keep base colour / metallic / roughness factors, the base colour,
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
//! [`import_scene_glb`] reads such a file back into a [`Scene`](crate::scene::Scene).
//!
//! **Physics** ([`export_glb_with_physics`], [`import_scene_physics`]; `physics.rs`): rigid
//! bodies, convex-hull colliders and static support boxes through `KHR_physics_rigid_bodies` and
//! `KHR_implicit_shapes` (listed in `extensionsUsed`, not required: viewers ignore them), the
//! scene's gravity in the scene's `extras.zeroscene.physics` (see [`physics`]).

mod builder;
mod export;
mod import;
pub mod physics;
mod schema;

pub use export::{export_asset_glb, export_glb, export_glb_with_physics};
pub use import::{import_gltf, import_scene_glb, ImportedGltf};
pub use physics::import_scene_physics;
pub use schema::{
    opengl_projection, CAMERA_NODE_NAME, EXPORT_ZFAR_M, EXPORT_ZNEAR_M, EXTRAS_KEY, ROOT_NODE_NAME, SCENE_NAME,
};

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::formats::{no_external_files, AssetGeometry, FormatError, GltfError};
    use crate::geom::camera::PinholeCamera;
    use crate::geom::mesh::{compute_tangents, Mesh, Rgba8Image};
    use crate::geom::pose::Similarity;
    use crate::scene::{Asset, AssetKind, Scene};
    use base64::Engine as _;
    use glam::{Mat4, Quat, Vec2, Vec3};
    use serde_json::{json, Value};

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
        let pos =
            &root["accessors"][root["meshes"][0]["primitives"][0]["attributes"]["POSITION"].as_u64().unwrap() as usize];
        assert_eq!(pos["min"], json!([-0.1f32, -0.2f32, -0.3f32]));
    }

    #[test]
    fn scene_round_trip() {
        let mut plane = Asset {
            id: "plane-0".into(),
            name: "floor".into(),
            kind: AssetKind::Background,
            label: None,
            ..textured_asset()
        };
        plane.mesh = Mesh::cuboid(Vec3::new(1.0, 0.01, 1.0));
        let scene = Scene {
            camera: Some(PinholeCamera::new(500.0, 510.0, 320.0, 240.0, 640, 480)),
            assets: vec![textured_asset(), plane],
        };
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
            assert!(
                (a.camera_from_object.transform_point(p) - b.camera_from_object.transform_point(p)).length() < 1e-6
            );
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
        let uri =
            format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(bin));
        root["buffers"][0]["uri"] = json!(uri);
        let text = serde_json::to_vec(&root).unwrap();
        let loaded = crate::formats::load_asset(&text, "box.gltf", &no_external_files).unwrap();
        assert_eq!(loaded.format, crate::formats::FormatKind::Gltf);
        let AssetGeometry::Meshes(m) = loaded.geometry else { panic!() };
        assert_eq!(m[0].positions, asset.mesh.positions);
        assert_eq!(m[0].material.normal_texture, asset.mesh.material.normal_texture);
        // A relative URI goes to the resolver; an escaping one never does.
        root["buffers"][0]["uri"] = json!("../secret.bin");
        let e = crate::formats::load_asset(&serde_json::to_vec(&root).unwrap(), "box.gltf", &|_: &str| -> Result<
            Vec<u8>,
            String,
        > {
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
        assert!(
            (ndc.x - (2.0 * (px.x + 0.5) / 640.0 - 1.0)).abs() < 1e-5
                && (ndc.y - (1.0 - 2.0 * (px.y + 0.5) / 480.0)).abs() < 1e-5,
            "{ndc}"
        );
        assert!(ndc.z > -1.0 && ndc.z < 1.0);
        assert_eq!(extras[EXTRAS_KEY]["intrinsics"]["cx"], 300.0);
    }
}
