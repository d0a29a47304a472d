//! GLB export checked by real clients: the Khronos glTF validator (npm `gltf-validator`) must
//! report zero errors (and zero warnings), and three.js `GLTFLoader` in headless Chromium
//! (`tests/js/three_load.mjs`, playwright-core with `/usr/bin/chromium`) must load every node.
//!
//! Requires `npm ci --prefix tests/js` (`cargo xtask setup` runs it) and Chromium
//! (`CHROMIUM` overrides the path). Without the node modules these tests
//! fail with that message; they never pass silently.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use glam::{Quat, Vec2, Vec3};
use serde_json::Value;
use std::path::Path;
use zeroscene_core::formats::gltf::{
    export_asset_glb, export_glb, export_glb_with_physics, import_scene_physics, CAMERA_NODE_NAME, ROOT_NODE_NAME,
};
use zeroscene_core::formats::{load_asset, AssetGeometry};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::mesh::{Mesh, PbrMaterial, Rgba8Image};
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::scene::{Asset, AssetKind, Scene};
use zeroscene_tests::{eval_data_dir, node_script, TempDir};

const JS_DIR: &str = "tests/js";

/// Runs the Khronos validator on a file; returns its JSON summary after asserting no errors and
/// no warnings.
fn validate(path: &Path) -> Value {
    let out = node_script(JS_DIR, &["gltf-validator"], "validate.mjs", &[path]).unwrap_or_else(|e| panic!("{e}"));
    let report = out.json().unwrap_or_else(|e| panic!("{e}"));
    let messages = serde_json::to_string_pretty(&report["messages"]).unwrap_or_default();
    assert_eq!(report["numErrors"], 0, "{}: validator errors:\n{messages}", path.display());
    assert_eq!(out.code, Some(0), "{}: validate.mjs failed: {}", path.display(), out.stderr);
    assert_eq!(report["numWarnings"], 0, "{}: validator warnings:\n{messages}", path.display());
    eprintln!(
        "{}: numErrors {} numWarnings {} numInfos {} numHints {}",
        path.display(),
        report["numErrors"],
        report["numWarnings"],
        report["numInfos"],
        report["numHints"]
    );
    report
}

/// Loads a file with three.js GLTFLoader in headless Chromium; returns the loader's report.
fn three_load(path: &Path) -> Value {
    let out =
        node_script(JS_DIR, &["three", "playwright-core"], "three_load.mjs", &[path]).unwrap_or_else(|e| panic!("{e}"));
    let report = out.json().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(report["ok"], true, "{}: three.js failed: {report:#}", path.display());
    assert_eq!(out.code, Some(0), "{}: three_load.mjs failed: {report:#}\n{}", path.display(), out.stderr);
    report
}

fn names(report: &Value) -> Vec<String> {
    report["nodeNames"]
        .as_array()
        .map(|a| a.iter().filter_map(|v| v.as_str().map(str::to_owned)).collect())
        .unwrap_or_default()
}

fn mesh_report<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["meshes"]
        .as_array()
        .and_then(|m| m.iter().find(|m| m["name"] == name))
        .unwrap_or_else(|| panic!("three.js has no mesh {name:?}: {report:#}"))
}

/// A checker texture (sRGB colour), a metallic-roughness map and a bumpy normal map.
fn textured_material() -> PbrMaterial {
    let (w, h) = (64, 32);
    let mut base = Rgba8Image::new(w, h, [0, 0, 0, 255]);
    let mut mr = Rgba8Image::new(w, h, [0, 0, 0, 255]);
    let mut normal = Rgba8Image::new(w, h, [128, 128, 255, 255]);
    for y in 0..h {
        for x in 0..w {
            let odd = (x / 8 + y / 8) % 2 == 1;
            base.set(x, y, if odd { [220, 40, 30, 255] } else { [240, 230, 210, 255] });
            // glTF packing: G = roughness, B = metallic.
            mr.set(x, y, [0, (x * 4) as u8, if odd { 255 } else { 0 }, 255]);
            let nx = ((x as f32 / w as f32 * std::f32::consts::TAU).sin() * 0.3 + 1.0) * 0.5;
            let n = Vec3::new(nx * 2.0 - 1.0, 0.0, 1.0).normalize();
            normal.set(x, y, [((n.x + 1.0) * 127.5) as u8, 128, ((n.z + 1.0) * 127.5) as u8, 255]);
        }
    }
    PbrMaterial {
        name: "checker".into(),
        base_color_factor: [1.0, 1.0, 1.0, 1.0],
        metallic_factor: 1.0,
        roughness_factor: 1.0,
        base_color_texture: Some(base),
        metallic_roughness_texture: Some(mr),
        normal_texture: Some(normal),
        normal_scale: 1.0,
        double_sided: false,
    }
}

fn test_scene() -> Scene {
    let mut crate_mesh = Mesh::cuboid(Vec3::new(0.05, 0.04, 0.06));
    crate_mesh.material = textured_material();
    let mut ball = Mesh::uv_sphere(0.08, 24, 12);
    ball.colors = ball.positions.iter().map(|p| [0.5 + p.x * 5.0, 0.5 + p.y * 5.0, 0.5]).collect();
    ball.material = PbrMaterial { name: "vertex-coloured".into(), ..Default::default() };
    ball.normals.clear(); // the exporter computes them
    let mut floor = Mesh {
        positions: vec![
            Vec3::new(-0.5, 0.0, -0.5),
            Vec3::new(0.5, 0.0, -0.5),
            Vec3::new(0.5, 0.0, 0.5),
            Vec3::new(-0.5, 0.0, 0.5),
        ],
        uvs: vec![Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(1.0, 1.0), Vec2::new(0.0, 1.0)],
        // Normal -y: up in the OpenCV camera frame (y down).
        indices: vec![0, 1, 2, 0, 2, 3],
        material: PbrMaterial {
            name: "floor".into(),
            base_color_factor: [0.4, 0.35, 0.3, 1.0],
            double_sided: true,
            ..Default::default()
        },
        ..Default::default()
    };
    floor.compute_normals();
    Scene {
        camera: Some(PinholeCamera::new(525.0, 525.0, 319.5, 239.5, 640, 480)),
        assets: vec![
            Asset::new(
                "object-1",
                "crate_textured",
                AssetKind::Foreground,
                Some(1),
                crate_mesh,
                Similarity::new(Quat::from_rotation_y(0.5), Vec3::new(0.1, 0.02, 1.2), 1.0),
            ),
            Asset::new(
                "object-2",
                "ball",
                AssetKind::Foreground,
                Some(2),
                ball,
                Similarity::new(Quat::IDENTITY, Vec3::new(-0.15, 0.0, 1.4), 0.9),
            ),
            Asset::new(
                "plane-0",
                "floor",
                AssetKind::Background,
                None,
                floor,
                Similarity::new(Quat::IDENTITY, Vec3::new(0.0, 0.1, 1.6), 1.0),
            ),
        ],
    }
}

#[test]
fn exported_scene_passes_the_khronos_validator_and_loads_in_three() {
    let scene = test_scene();
    let tmp = TempDir::new("glb").unwrap();
    let path = tmp.path().join("scene.glb");
    std::fs::write(&path, export_glb(&scene).unwrap()).unwrap();

    let report = validate(&path);
    assert_eq!(report["info"]["drawCallCount"], 3);
    assert_eq!(report["info"]["materialCount"], 3);
    let expected_tris: usize = scene.assets.iter().map(|a| a.mesh.triangle_count()).sum();
    assert_eq!(report["info"]["totalTriangleCount"].as_u64(), Some(expected_tris as u64));

    let three = three_load(&path);
    let names = names(&three);
    for expected in [ROOT_NODE_NAME, CAMERA_NODE_NAME, "crate_textured", "ball", "floor"] {
        assert!(names.iter().any(|n| n == expected), "node {expected:?} missing in three.js: {names:?}");
    }
    assert_eq!(three["meshCount"], 3);
    assert_eq!(three["cameraCount"], 1);
    let crate_report = mesh_report(&three, "crate_textured");
    assert_eq!(crate_report["vertices"], 24);
    assert_eq!(crate_report["triangles"], 12);
    for map in ["map", "metalnessMap", "roughnessMap", "normalMap"] {
        assert_eq!(crate_report["maps"][map], serde_json::json!([64, 32]), "{map}: {crate_report:#}");
    }
    assert_eq!(crate_report["colorSpace"], "srgb");
    let ball_attributes = &mesh_report(&three, "ball")["attributes"];
    assert!(ball_attributes.as_array().is_some_and(|a| a.iter().any(|v| v == "color")), "{ball_attributes}");
    // Everything is in front of the camera (positive OpenCV depth), i.e. at negative glTF z.
    let max_z = three["box"]["max"][2].as_f64().unwrap_or(f64::NAN);
    assert!(max_z < 0.0, "scene box {:#}", three["box"]);
}

/// The scene with its rigid bodies (`KHR_physics_rigid_bodies`, `KHR_implicit_shapes`): still
/// no errors or warnings (the validator does not know the drafts: an info each), three.js draws
/// the same meshes (the collider nodes are outside the scene), and the physics reads back. The
/// validator's `drawCallCount` sums the primitives of every mesh in the file, scene or not, so
/// it counts one hull mesh per body on top of the three visual meshes.
#[test]
fn exported_scene_with_physics_passes_the_validator_and_loads_in_three() {
    use zeroscene_core::physics::{measure, Provenance, ScenePhysics, SettleConfig};
    let scene = test_scene();
    let report = measure(&scene, &|_| Provenance::Model, &SettleConfig::default());
    let physics = ScenePhysics::from_report(&scene, &report, &|_| None);
    assert_eq!((physics.bodies.len(), physics.supports.len()), (2, 1));
    let tmp = TempDir::new("glb-physics").unwrap();
    let path = tmp.path().join("scene.glb");
    let glb = export_glb_with_physics(&scene, Some(&physics)).unwrap();
    std::fs::write(&path, &glb).unwrap();
    let report = validate(&path);
    assert_eq!(report["info"]["drawCallCount"], 3 + physics.bodies.len(), "{report:#}");
    let used = report["info"]["extensionsUsed"].to_string();
    assert!(used.contains("KHR_physics_rigid_bodies") && used.contains("KHR_implicit_shapes"), "{used}");
    let three = three_load(&path);
    assert_eq!(three["meshCount"], 3, "{three:#}");
    let back = import_scene_physics(&glb).unwrap().unwrap();
    assert_eq!(back.bodies.len(), 2);
}

#[test]
fn reexported_damaged_helmet_passes_the_validator_and_loads_in_three() {
    let path = eval_data_dir().join("assets/DamagedHelmet/DamagedHelmet.glb");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{} (set ZEROSCENE_EVAL_DATA): {e}", path.display()));
    let loaded = load_asset(&bytes, "DamagedHelmet.glb", &zeroscene_core::formats::no_external_files).unwrap();
    let AssetGeometry::Meshes(meshes) = loaded.geometry else { panic!("helmet has meshes") };
    let helmet = Asset {
        id: "object-1".into(),
        name: "DamagedHelmet".into(),
        kind: AssetKind::Foreground,
        label: Some(1),
        mesh: meshes[0].clone(),
        camera_from_object: Similarity::new(Quat::from_rotation_y(0.3), Vec3::new(0.0, 0.0, 3.0), 0.5),
    };
    let tmp = TempDir::new("helmet").unwrap();
    let scene_path = tmp.path().join("helmet_scene.glb");
    let asset_path = tmp.path().join("helmet_asset.glb");
    std::fs::write(&scene_path, export_glb(&Scene { camera: None, assets: vec![helmet.clone()] }).unwrap()).unwrap();
    std::fs::write(&asset_path, export_asset_glb(&helmet).unwrap()).unwrap();

    for path in [&scene_path, &asset_path] {
        let report = validate(path);
        assert_eq!(report["info"]["totalVertexCount"], 14_556);
        assert_eq!(report["info"]["totalTriangleCount"], 15_452);
        let three = three_load(path);
        assert!(names(&three).iter().any(|n| n == "DamagedHelmet"), "{:?}", names(&three));
        let m = mesh_report(&three, "DamagedHelmet");
        assert_eq!((m["vertices"].as_u64(), m["triangles"].as_u64()), (Some(14_556), Some(15_452)));
        for map in ["map", "metalnessMap", "roughnessMap", "normalMap"] {
            assert_eq!(m["maps"][map], serde_json::json!([2048, 2048]), "{map}");
        }
    }
}

#[test]
fn reexported_obj_ply_and_gltf_assets_pass_the_validator_and_load_in_three() {
    let dir = eval_data_dir();
    let load = |rel: &str| {
        let path = dir.join(rel);
        let folder = path.parent().map(Path::to_owned).unwrap_or_default();
        let bytes =
            std::fs::read(&path).unwrap_or_else(|e| panic!("{} (set ZEROSCENE_EVAL_DATA): {e}", path.display()));
        let resolver = move |uri: &str| std::fs::read(folder.join(uri)).map_err(|e| e.to_string());
        let loaded = load_asset(&bytes, rel, &resolver).unwrap();
        loaded.merged_mesh().unwrap()
    };
    let pose = |x: f32, scale: f32| Similarity::new(Quat::from_rotation_x(0.2), Vec3::new(x, 0.0, 1.0), scale);
    let asset = |id: &str, name: &str, mesh: Mesh, pose| Asset {
        id: id.into(),
        name: name.into(),
        kind: AssetKind::Foreground,
        label: None,
        mesh,
        camera_from_object: pose,
    };
    let scene = Scene {
        camera: Some(PinholeCamera::from_fov_y(1.0, 640, 480)),
        assets: vec![
            asset("object-1", "avocado", load("assets/Avocado/Avocado.gltf"), pose(-0.2, 2.0)),
            asset("object-2", "cow", load("assets/cow/cow.obj"), pose(0.0, 0.1)),
            // LM-O models are in millimetres: scale 0.001 to metres.
            asset("object-3", "ape", load("lmo/models/obj_000001.ply"), pose(0.2, 0.001)),
        ],
    };
    let tmp = TempDir::new("eval-assets").unwrap();
    let path = tmp.path().join("eval_assets.glb");
    std::fs::write(&path, export_glb(&scene).unwrap()).unwrap();
    let report = validate(&path);
    assert_eq!(report["info"]["totalTriangleCount"], 682 + 5_856 + 11_678);
    let three = three_load(&path);
    let avocado = mesh_report(&three, "avocado");
    for map in ["map", "metalnessMap", "roughnessMap", "normalMap"] {
        assert_eq!(avocado["maps"][map], serde_json::json!([2048, 2048]), "{map}");
    }
    assert!(avocado["attributes"].as_array().is_some_and(|a| a.iter().any(|v| v == "tangent")));
    assert_eq!(mesh_report(&three, "cow")["maps"]["map"], serde_json::json!([1024, 1024]));
    let ape = mesh_report(&three, "ape");
    assert_eq!(ape["vertices"], 5_841);
    assert!(ape["attributes"].as_array().is_some_and(|a| a.iter().any(|v| v == "color")), "{ape}");
}
