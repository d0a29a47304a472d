//! Export for simulators (issue 16 item 4), over real HTTP and in MuJoCo: the scene GLB carries
//! its rigid bodies (`KHR_physics_rigid_bodies`), `GET /api/scenes/{id}/export?format=` answers
//! a zip of the MJCF or URDF folder (400 / 404 / 409 otherwise), `zeroscene export` writes the
//! same folder, and MuJoCo (the PyPI package, in the venv `scripts/setup.sh` makes) loads the
//! MJCF and simulates it for 2 s. The HTTP scene (two rectangles before a wall, no floor) has no
//! support under its objects, so MuJoCo rightly lets them fall: there the test checks that the
//! model loads and stays finite with the scene's gravity, and holds the drift threshold only for
//! bodies that rest on something. The drift threshold itself is checked on a scene whose objects
//! stand on a table (`table_scene`), exported through the same `zeroscene export`.
//!
//! The Python interpreter: env `ZEROSCENE_PYTHON`, else `<workspace>/target/py/bin/python`
//! (`scripts/setup.sh` creates it). Without `mujoco` there the test fails with that message.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use common::*;
use serde_json::Value;
use zeroscene::cli::serve;
use zeroscene::models::Models;

/// Largest drift MuJoCo may show over 2 s (the stability threshold).
const MAX_DRIFT_M: f64 = 0.01;
const MAX_DRIFT_DEG: f64 = 3.0;

fn python() -> PathBuf {
    std::env::var_os("ZEROSCENE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/py/bin/python"))
}

/// Runs `mujoco_drift.py` on an exported folder; its JSON report.
fn mujoco_drift(dir: &Path) -> Value {
    let py = python();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/mujoco_drift.py");
    let mut cmd = std::process::Command::new(&py);
    cmd.arg(&script).arg(dir.join("scene.xml")).arg("2.0");
    if dir.join("scene.urdf").is_file() {
        cmd.arg("--urdf").arg(dir.join("scene.urdf"));
    }
    let out = cmd.output().unwrap_or_else(|e| {
        panic!(
            "cannot run {} ({e}): run scripts/setup.sh (it makes the venv with mujoco) or set ZEROSCENE_PYTHON",
            py.display()
        )
    });
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("No module named 'mujoco'"),
        "{} has no mujoco: run scripts/setup.sh or set ZEROSCENE_PYTHON",
        py.display()
    );
    assert!(out.status.success(), "mujoco_drift.py failed:\n{stderr}");
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)))
}

/// MuJoCo on an exported folder: `bodies` free bodies, gravity 9.81 m/s^2, the URDF loads, every
/// body finite, and the bodies named in `must_stand` drift at most
/// [`MAX_DRIFT_M`] and [`MAX_DRIFT_DEG`] over 2 s. Prints the report.
fn check_mujoco(dir: &Path, bodies: usize, must_stand: &[String], what: &str) -> Value {
    let report = mujoco_drift(dir);
    eprintln!("MuJoCo drift (2 s), {what}: {report:#}");
    let simulated = report["bodies"].as_array().unwrap();
    assert_eq!(simulated.len(), bodies, "{report}");
    let g: Vec<f64> = report["gravity"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert!((g.iter().map(|x| x * x).sum::<f64>().sqrt() - 9.81).abs() < 1e-3, "{g:?}");
    assert_eq!(report["urdf"]["loaded"], true, "{report}");
    for n in must_stand {
        assert!(simulated.iter().any(|b| b["name"] == n.as_str()), "{what}: no MuJoCo body {n}: {report}");
    }
    for b in simulated {
        assert_eq!(b["finite"], true, "{b}");
        if !must_stand.iter().any(|n| b["name"] == n.as_str()) {
            continue;
        }
        let (t, r) = (b["translation_m"].as_f64().unwrap(), b["rotation_deg"].as_f64().unwrap());
        assert!(t <= MAX_DRIFT_M && r <= MAX_DRIFT_DEG, "{what}: {} drifts {t:.4} m, {r:.2} deg in 2 s", b["name"]);
    }
    report
}

/// A table (OpenCV frame, y = 0.2, up is -y) with a box and a turned, scaled box standing on it.
fn table_scene() -> zeroscene_core::scene::Scene {
    use glam::{Quat, Vec3};
    use zeroscene_core::geom::mesh::Mesh;
    use zeroscene_core::geom::pose::Similarity;
    use zeroscene_core::scene::{Asset, AssetKind, Scene};
    Scene {
        camera: None,
        assets: vec![
            Asset::new(
                "plane-0",
                "background_table_0",
                AssetKind::Background,
                None,
                Mesh::cuboid(Vec3::new(0.4, 0.0, 0.3)),
                Similarity::new(Quat::IDENTITY, Vec3::new(0.0, 0.2, 1.0), 1.0),
            ),
            Asset::new(
                "object-1",
                "box",
                AssetKind::Foreground,
                Some(1),
                Mesh::cuboid(Vec3::new(0.05, 0.08, 0.03)),
                Similarity::new(Quat::IDENTITY, Vec3::new(-0.1, 0.12, 1.0), 1.0),
            ),
            Asset::new(
                "object-2",
                "turned_box",
                AssetKind::Foreground,
                Some(2),
                Mesh::cuboid(Vec3::new(0.1, 0.1, 0.1)),
                Similarity::new(Quat::from_rotation_y(0.6), Vec3::new(0.15, 0.15, 1.1), 0.5),
            ),
        ],
    }
}

/// Objects standing on a table stay put in MuJoCo: the GLB with its measured physics, through
/// `zeroscene export --format mjcf` and `--format urdf`, simulated 2 s.
#[test]
fn objects_on_a_table_stand_in_mujoco() {
    use zeroscene_core::physics::{measure, Provenance, ScenePhysics, SettleConfig};
    let dir = temp_dir("sim-table");
    let scene = table_scene();
    let report = measure(&scene, &|_| Provenance::Model, &SettleConfig::default());
    let physics = ScenePhysics::from_report(&scene, &report, &|_| None);
    assert_eq!(physics.bodies.len(), 2);
    for b in &physics.bodies {
        assert!(b.rests_on.is_some(), "{} rests on nothing", b.name);
    }
    let glb_path = dir.join("table.glb");
    let glb = zeroscene_core::formats::gltf::export_glb_with_physics(&scene, Some(&physics)).unwrap();
    std::fs::write(&glb_path, glb).unwrap();
    let out = dir.join("sim");
    for format in ["mjcf", "urdf"] {
        let args = zeroscene::cli::export::ExportArgs {
            scene: glb_path.clone(),
            format: format.to_owned(),
            output: out.clone(),
        };
        zeroscene::cli::export::run(args).unwrap();
    }
    let names: Vec<String> = physics.bodies.iter().map(|b| b.name.clone()).collect();
    check_mujoco(&out, 2, &names, "table scene");
    let _ = std::fs::remove_dir_all(&dir);
}

fn unzip(bytes: &[u8]) -> Vec<(String, Vec<u8>)> {
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
    (0..archive.len())
        .map(|i| {
            let mut f = archive.by_index(i).unwrap();
            let mut data = Vec::new();
            f.read_to_end(&mut data).unwrap();
            (f.name().unwrap().into_owned(), data)
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scene_exports_for_simulators_and_stands_in_mujoco() {
    let dir = temp_dir("sim-export");
    let server = serve::start(&serve_args(dir.clone(), 1), Some(Models::embedded())).await.unwrap();
    let base = format!("http://{}", server.addr);
    let client = client();
    let (id, _) = create_two_object_scene(&client, &base, Duration::from_secs(180)).await;
    let scenes = format!("{base}/api/scenes/{id}");

    // The scene GLB carries its rigid bodies.
    let glb = client.get(format!("{scenes}/scene.glb")).send().await.unwrap().bytes().await.unwrap();
    let physics = zeroscene_core::formats::gltf::import_scene_physics(&glb).unwrap().expect("GLB physics");
    assert!(!physics.bodies.is_empty(), "no bodies");
    assert!(!physics.supports.is_empty(), "no support planes");
    for b in &physics.bodies {
        assert!(b.mass.mass > 0.0 && b.mass.mass.is_finite(), "{}: mass {}", b.name, b.mass.mass);
    }

    // Bad requests.
    let bad = client.get(format!("{scenes}/export?format=obj")).send().await.unwrap();
    expect_error(bad, 400, "bad_format").await;
    let none = client.get(format!("{scenes}/export")).send().await.unwrap();
    expect_error(none, 400, "bad_format").await;
    let unknown = client.get(format!("{base}/api/scenes/{}/export?format=mjcf", "0".repeat(32))).send().await.unwrap();
    assert_eq!(unknown.status(), 404);

    // The zips.
    let mut mjcf_dir = None;
    for format in ["mjcf", "urdf"] {
        let r = client.get(format!("{scenes}/export?format={format}")).send().await.unwrap();
        assert_eq!(r.status(), 200, "{format}");
        assert_eq!(r.headers()["content-type"], "application/zip");
        let disposition = r.headers()["content-disposition"].to_str().unwrap().to_owned();
        assert!(disposition.starts_with("attachment") && disposition.contains(".zip"), "{disposition}");
        let files = unzip(&r.bytes().await.unwrap());
        let folder = format!("scene_{format}");
        let model = if format == "mjcf" { "scene.xml" } else { "scene.urdf" };
        let names: Vec<&str> = files.iter().map(|(n, _)| n.as_str()).collect();
        assert!(names.contains(&format!("{folder}/{model}").as_str()), "{names:?}");
        let collisions = names.iter().filter(|n| n.ends_with("_collision.obj")).count();
        assert_eq!(collisions, physics.bodies.len(), "{names:?}");
        let out = dir.join(format!("zip-{format}"));
        for (name, data) in &files {
            let path = out.join(name);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(path, data).unwrap();
        }
        if format == "mjcf" {
            mjcf_dir = Some(out.join(folder));
        }
    }

    // `zeroscene export` writes the same MJCF (and a URDF next to it for MuJoCo's URDF reader).
    let glb_path = dir.join("scene.glb");
    std::fs::write(&glb_path, &glb).unwrap();
    let cli_dir = dir.join("cli");
    for format in ["mjcf", "urdf"] {
        zeroscene::cli::export::run(zeroscene::cli::export::ExportArgs {
            scene: glb_path.clone(),
            format: format.to_owned(),
            output: cli_dir.clone(),
        })
        .unwrap();
    }
    let from_zip = std::fs::read(mjcf_dir.unwrap().join("scene.xml")).unwrap();
    assert_eq!(std::fs::read(cli_dir.join("scene.xml")).unwrap(), from_zip);

    // MuJoCo loads it; objects that rest on something stay where they were.
    let supported: Vec<String> =
        physics.bodies.iter().filter(|b| b.rests_on.is_some()).map(|b| b.name.clone()).collect();
    check_mujoco(&cli_dir, physics.bodies.len(), &supported, "HTTP two-object scene");

    // Not ready: a scene still in the queue or running answers 409.
    use reqwest::multipart::{Form, Part};
    let form = Form::new().part("photo", Part::bytes(two_objects_png(96, 64)).file_name("p.png"));
    let r = client.post(format!("{base}/api/scenes")).multipart(form).send().await.unwrap();
    let pending = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
    let r = client.get(format!("{base}/api/scenes/{pending}/export?format=mjcf")).send().await.unwrap();
    let status = get_json(&client, format!("{base}/api/scenes/{pending}")).await["status"].clone();
    if status != "done" {
        expect_error(r, 409, "not_ready").await;
    }
    server.stop().await;
    let _ = std::fs::remove_dir_all(&dir);
}
