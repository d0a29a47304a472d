//! The drop test (`zeroscene eval-physics`, issue 16 item 3) on a scene built in code: a cube
//! resting exactly on the floor stays put, a cube 5 cm above it falls 5 cm and stops, one 30 cm
//! up is reported as unsupported; the same with the whole scene tilted (gravity no longer along
//! the camera's axes); the CLI prints the table and the JSON; a corrupt file is an error.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

mod common;

use std::process::Command;

use glam::{Quat, Vec3};
use zeroscene::physics_sim::{drop_test, DropConfig, DropReport};
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::physics::Provenance;
use zeroscene_core::scene::{Asset, AssetKind, Scene};

const HALF: f32 = 0.05;
const FLOOR_Y: f32 = 0.5;

/// A floor 0.5 m below the camera (OpenCV: y down), 1 m x 1 m in front of it, and three cubes
/// of 10 cm: on it, 5 cm above it and 30 cm above it; everything moved by `tilt` about the
/// camera centre.
fn scene(tilt: Quat) -> Scene {
    let mut floor = Mesh::default();
    let n = 10;
    for i in 0..=n {
        for k in 0..=n {
            floor.positions.push(Vec3::new(-0.5 + i as f32 / n as f32, FLOOR_Y, 0.5 + k as f32 / n as f32));
        }
    }
    for i in 0..n {
        for k in 0..n {
            let a = (i * (n + 1) + k) as u32;
            let (b, c, d) = (a + 1, a + n as u32 + 1, a + n as u32 + 2);
            floor.indices.extend([a, b, c, b, d, c]);
        }
    }
    let tilt = Similarity::new(tilt, Vec3::ZERO, 1.0);
    let at = |p: Vec3| tilt.compose(&Similarity::new(Quat::IDENTITY, p, 1.0));
    let cube = |id: &str, name: &str, centre: Vec3| Asset {
        id: id.to_owned(),
        name: name.to_owned(),
        kind: AssetKind::Foreground,
        label: None,
        mesh: Mesh::cuboid(Vec3::splat(HALF)),
        camera_from_object: at(centre),
    };
    Scene {
        camera: None,
        assets: vec![
            Asset {
                id: "plane-0".to_owned(),
                name: "background_floor_0".to_owned(),
                kind: AssetKind::Background,
                label: None,
                mesh: floor,
                camera_from_object: at(Vec3::ZERO),
            },
            cube("object-1", "foreground_cube_1", Vec3::new(-0.2, FLOOR_Y - HALF, 1.0)),
            cube("object-2", "foreground_cube_2", Vec3::new(0.0, FLOOR_Y - HALF - 0.05, 1.0)),
            cube("object-3", "foreground_cube_3", Vec3::new(0.2, FLOOR_Y - HALF - 0.30, 1.0)),
        ],
    }
}

fn check(report: &DropReport, down: Vec3) {
    assert!((Vec3::from(report.gravity_down) - down).length() < 1e-3, "{:?} vs {down}", report.gravity_down);
    assert_eq!(report.objects.len(), 3);
    let [rest, float, high] = [&report.objects[0], &report.objects[1], &report.objects[2]];
    // Resting exactly: stays put.
    assert!(rest.supported && rest.simulated);
    assert_eq!(rest.rests_on.as_deref(), Some("plane-0"));
    assert!(rest.floating_gap_m < 1e-4 && rest.support_penetration_m < 1e-4, "{rest:?}");
    assert!(rest.drift_m.unwrap() < 0.001, "{rest:?}");
    assert!(rest.drift_deg.unwrap() < 0.5, "{rest:?}");
    assert!(rest.at_rest && rest.ok, "{rest:?}");
    // Mass from the hull: 1 dm^3 at the default density.
    assert!((rest.mass_kg - 0.7).abs() < 0.01, "{}", rest.mass_kg);
    // 5 cm above: supported with a 5 cm gap, falls by it and stops.
    assert!(float.supported, "{float:?}");
    assert!((float.floating_gap_m - 0.05).abs() < 1e-3, "{float:?}");
    assert!((float.drift_m.unwrap() - float.floating_gap_m).abs() < 0.005, "{float:?}");
    assert!((float.drop_m.unwrap() - 0.05).abs() < 0.005, "{float:?}");
    assert!(float.drift_deg.unwrap() < 2.0, "{float:?}");
    assert!(float.at_rest && !float.ok, "{float:?}");
    // 30 cm above: nothing under it within the thresholds, reported (and falls to the floor).
    assert!(!high.supported && high.rests_on.is_none() && !high.ok, "{high:?}");
    assert!((high.drop_m.unwrap() - 0.30).abs() < 0.01, "{high:?}");
    assert!(!report.all_ok);
}

#[test]
fn cubes_rest_fall_and_are_reported_level_and_tilted() {
    let model = |_: &Asset| Provenance::Model;
    let config = DropConfig::default();
    let level = drop_test(&scene(Quat::IDENTITY), &model, &config).unwrap();
    check(&level, Vec3::Y);
    assert_eq!(level.steps, 480);
    let tilt = Quat::from_rotation_x(25f32.to_radians()) * Quat::from_rotation_z(-10f32.to_radians());
    let tilted = drop_test(&scene(tilt), &model, &config).unwrap();
    check(&tilted, tilt * Vec3::Y);

    // No foreground objects: an error, not an empty report.
    let mut empty = scene(Quat::IDENTITY);
    empty.assets.truncate(1);
    assert!(drop_test(&empty, &model, &config).is_err());
}

/// A prism of `sides` sides (radius `r`, height `h`) standing on the floor at `x`: the shape of a
/// revolved or filled-down generated object, whose base is one face of many vertices.
fn prism(id: &str, sides: usize, r: f32, h: f32, x: f32) -> Asset {
    let mut mesh = Mesh::default();
    for k in 0..sides {
        let a = std::f32::consts::TAU * k as f32 / sides as f32;
        // Not quite round, so the hull's faces are not all alike.
        let rr = r * (1.0 + 0.1 * (2.0 * a).cos());
        mesh.positions.push(Vec3::new(rr * a.cos(), 0.0, rr * a.sin()));
        mesh.positions.push(Vec3::new(0.8 * rr * a.cos(), -h, 0.8 * rr * a.sin()));
    }
    Asset {
        id: id.to_owned(),
        name: format!("foreground_vase_{}", &id[id.len() - 1..]),
        kind: AssetKind::Foreground,
        label: None,
        mesh,
        camera_from_object: Similarity::new(Quat::IDENTITY, Vec3::new(x, FLOOR_Y, 1.5), 1.0),
    }
}

#[test]
fn objects_on_a_base_of_many_vertices_stand_still() {
    // parry's polyhedron contact takes the first 4 vertices of a face: a hull whose base is one
    // 57-gon rested on a sliver of its rim, rocked and walked 3 cm in 2 s (the pottery photo's
    // vase). Columns of the hull give the contact its whole base.
    let mut s = scene(Quat::IDENTITY);
    s.assets.truncate(1);
    // The floor 4 m x 4 m (x -2..2, z -1..3).
    for p in &mut s.assets[0].mesh.positions {
        *p = Vec3::new(4.0 * p.x, p.y, 1.0 + 4.0 * (p.z - 1.0));
    }
    s.assets.push(prism("object-1", 57, 0.4, 0.45, -0.1));
    s.assets.push(prism("object-2", 96, 0.08, 0.3, 0.9));
    s.assets.push(prism("object-3", 12, 0.2, 0.6, -1.2));
    let model = |_: &Asset| Provenance::Model;
    let report = drop_test(&s, &model, &DropConfig::default()).unwrap();
    for o in &report.objects {
        assert!(o.supported && o.simulated, "{o:?}");
        assert!(o.drift_m.unwrap() < 0.001 && o.drift_deg.unwrap() < 0.1 && o.at_rest, "{o:?}");
    }
}

#[test]
fn cli_prints_table_and_json_and_refuses_corrupt_files() {
    let dir = common::temp_dir("eval-physics");
    let glb = dir.join("scene.glb");
    std::fs::write(&glb, zeroscene_core::formats::gltf::export_glb(&scene(Quat::IDENTITY)).unwrap()).unwrap();
    let run = |args: &[&str]| Command::new(env!("CARGO_BIN_EXE_zeroscene")).arg("eval-physics").args(args).output();

    let out = run(&[glb.to_str().unwrap()]).unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.lines().next().unwrap().starts_with("object"), "{table}");
    for needle in ["foreground_cube_1", "background_floor_0", "unsupported", "drift mm", "NO", "yes"] {
        assert!(table.contains(needle), "{needle} in\n{table}");
    }

    let report_path = dir.join("report.json");
    let out =
        run(&[glb.to_str().unwrap(), "--json", "--seconds", "1", "--out", report_path.to_str().unwrap()]).unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["steps"], 240);
    let objects = json["objects"].as_array().unwrap();
    assert_eq!(objects.len(), 3);
    assert_eq!(objects[0]["supported"], true);
    assert_eq!(objects[2]["supported"], false);
    assert!(objects[0]["drift_m"].as_f64().unwrap() < 0.001);
    let from_file: serde_json::Value = serde_json::from_slice(&std::fs::read(&report_path).unwrap()).unwrap();
    assert_eq!(from_file, json);

    // Missing, corrupt and truncated files: a message and a non-zero exit, no panic.
    std::fs::write(dir.join("bad.glb"), b"not a glb at all").unwrap();
    let bytes = std::fs::read(&glb).unwrap();
    std::fs::write(dir.join("cut.glb"), &bytes[..bytes.len() / 2]).unwrap();
    for f in ["missing.glb", "bad.glb", "cut.glb"] {
        let out = run(&[dir.join(f).to_str().unwrap()]).unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{f}");
        assert!(err.contains(f) && !err.contains("panicked"), "{f}: {err}");
    }
    // A scene with no objects.
    let mut empty = scene(Quat::IDENTITY);
    empty.assets.truncate(1);
    std::fs::write(dir.join("empty.glb"), zeroscene_core::formats::gltf::export_glb(&empty).unwrap()).unwrap();
    let out = run(&[dir.join("empty.glb").to_str().unwrap()]).unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no foreground objects"), "{err}");
}
