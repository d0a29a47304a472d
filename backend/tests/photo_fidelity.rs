//! Photo fidelity held in CI (issue "Photo fidelity"): `zeroscene eval-photo` on real photos,
//! with the embedded defaults and a short layout schedule, must give a scene that, seen from
//! the photo's camera, is the photo, and that stays whole from nearby views:
//!
//! - input view: PSNR of at least 25 dB over the whole image (empty pixels count as errors),
//!   coverage of at least 0.99, every instance's silhouette IoU at least 0.9 with its mask and
//!   its centroid within 2 % of the image diagonal;
//! - orbits: empty pixels inside the input-view region at most 2 % at +-15 degrees, 8 % at +-30;
//! - and the scene stands (issue 16): `zeroscene eval-physics` passes every object (supported,
//!   penetration and overlap <= 2 mm, gap <= 5 mm, rapier drift <= 1 cm and 3 degrees).
//!
//! Cases: the YCB-Video frame with its depth and intrinsics, the same frame RGB only, one LM-O
//! image RGB only, and one of the shared ordinary photos (pottery.jpg, downscaled to 1024 px
//! wide to keep CI short: the measures are resolution independent). Each writes its contact
//! sheet PNG under the temp dir (path printed) for a person to look at.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::eval_data;

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("zs-fidelity-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs eval-photo on `photo` with `extra` arguments, checks every threshold and returns the
/// photo's report.
fn check(name: &str, photo: &Path, extra: &[String]) -> serde_json::Value {
    let dir = out_dir(name);
    let report = dir.join("report.json");
    let out = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .arg("eval-photo")
        .arg(photo)
        .args(extra)
        .args(["--layout-epochs", "1", "--layout-iterations", "200", "--keep-glb", "--out"])
        .arg(&report)
        .output()
        .unwrap();
    assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let p = &r["photos"][0];
    let f = &p["fidelity"];
    let sheet = p["contact_sheet"].as_str().unwrap();
    assert!(Path::new(sheet).is_file());
    eprintln!("{name}: contact sheet {sheet}");
    let num = |v: &serde_json::Value| v.as_f64().unwrap() as f32;
    assert!(num(&f["psnr_db"]) >= 25.0, "{name}: PSNR {} dB", f["psnr_db"]);
    assert!(num(&f["coverage"]) >= 0.99, "{name}: coverage {}", f["coverage"]);
    let instances = f["instances"].as_array().unwrap();
    assert!(!instances.is_empty(), "{name}: no instance");
    for i in instances {
        assert!(num(&i["iou"]) >= 0.9, "{name}: instance {i}");
        assert!(num(&i["centroid_offset_diag"]) <= 0.02, "{name}: instance {i}");
    }
    for o in f["orbits"].as_array().unwrap() {
        let angle = num(&o["yaw_deg"]).abs().max(num(&o["pitch_deg"]).abs());
        let limit = if angle <= 15.0 { 0.02 } else { 0.08 };
        assert!(num(&o["empty_in_region"]) <= limit, "{name}: orbit {o}");
    }
    // The same scene stands (issue 16): the drop test of the kept GLB (with its document, so
    // generated colliders are filled down) passes for every object.
    let stem = Path::new(p["photo"].as_str().unwrap()).file_stem().unwrap().to_string_lossy().into_owned();
    let glb = dir.join(format!("report-{stem}.glb"));
    let out =
        Command::new(env!("CARGO_BIN_EXE_zeroscene")).arg("eval-physics").arg(&glb).arg("--json").output().unwrap();
    assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
    let drop: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for o in drop["objects"].as_array().unwrap() {
        assert_eq!(o["ok"], true, "{name}: drop test {o}");
    }
    p.clone()
}

fn ycbv_args(dir: &Path) -> Vec<String> {
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("000001-gt.json")).unwrap()).unwrap();
    let k = &gt["camera"]["K"];
    vec![
        "--depth".into(),
        dir.join("000001-depth.png").display().to_string(),
        "--depth-scale".into(),
        gt["depth"]["meters_per_unit"].to_string(),
        "--intrinsics".into(),
        format!("{},{},{},{}", k[0][0], k[1][1], k[0][2], k[1][2]),
    ]
}

#[test]
fn ycbv_frame_with_depth_reproduces_the_photo() {
    let dir = eval_data().join("ycbv");
    let p = check("ycbv-depth", &dir.join("000001-color.png"), &ycbv_args(&dir));
    assert_eq!(p["camera_source"], "user");
    assert!(p["gravity_source"].is_null(), "with depth the lines are not used: {p}");
}

#[test]
fn ycbv_frame_rgb_only_reproduces_the_photo() {
    // The camera comes from the photo's lines (issue 15): focal length and gravity.
    let p = check("ycbv-rgb", &eval_data().join("ycbv/000001-color.png"), &[]);
    assert_eq!(p["camera_source"], "vanishing_points", "{p}");
    assert_eq!(p["gravity_source"], "vanishing_points", "{p}");
}

#[test]
fn lmo_image_rgb_only_reproduces_the_photo() {
    check("lmo-rgb", &eval_data().join("lmo/rgb/000003.png"), &[]);
}

#[test]
fn an_ordinary_photo_reproduces_the_photo() {
    let src = image::open(eval_data().join("photos/pottery.jpg")).unwrap();
    let small = src.resize(1024, 1024, image::imageops::FilterType::Triangle);
    let dir = out_dir("pottery-src");
    let path = dir.join("pottery-1024.png");
    small.save(&path).unwrap();
    check("pottery", &path, &[]);
}

#[test]
fn a_given_glb_is_scored_and_an_empty_scene_fails_clearly() {
    // --glb reads the scene instead of generating it; a GLB with no camera is a clear error.
    let dir = out_dir("glb");
    let glb = dir.join("empty.glb");
    std::fs::write(&glb, zeroscene_core::formats::gltf::export_glb(&zeroscene_core::scene::Scene::default()).unwrap())
        .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .arg("eval-photo")
        .arg(eval_data().join("ycbv/000001-color.png"))
        .arg("--glb")
        .arg(&glb)
        .arg("--out")
        .arg(dir.join("r.json"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("no input camera"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
