//! `zeroscene generate` runs the server's pipeline headless and writes the scene files; bad input
//! is a clear error with a non-zero exit, not a panic.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

mod common;

use std::process::Command;

#[test]
fn generate_writes_document_assets_and_glb() {
    let dir = common::temp_dir("cli-generate");
    let data = dir.join("data"); // empty: embedded models only
    std::fs::write(dir.join("photo.png"), common::scene_png(48, 32)).unwrap();
    std::fs::write(dir.join("depth.png"), common::depth_png(48, 32, 2000)).unwrap();
    // As a user types it: relative paths, a bare output name (its folder is the current one).
    let out = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .current_dir(&dir)
        .arg("generate")
        .arg("photo.png")
        .args(["--depth", "depth.png"])
        .args(["--depth-scale", "0.001", "--intrinsics", "50,50,24,16", "-o", "scene.glb"])
        .arg("--data-dir")
        .arg(&data)
        .env_remove("ORT_DYLIB_PATH")
        .env_remove("ZEROSCENE_DATA_DIR")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let glb = std::fs::read(dir.join("scene.glb")).unwrap();
    assert_eq!(&glb[..4], b"glTF");
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("scene.json")).unwrap()).unwrap();
    assert_eq!(doc["depth_source"], "user");
    assert_eq!(doc["point_count"], 48 * 32);
    let seg = doc["stages"].as_array().unwrap().iter().find(|s| s["stage"] == "segment").unwrap().clone();
    assert_eq!(seg["implementation"], "embedded:border-contrast");
    for f in ["scene.photo.png", "scene.mask.png", "scene.depth.png", "scene.points.ply"] {
        assert!(dir.join(f).is_file(), "{f}");
    }

    // A PDF named .png and bad intrinsics are refused with a message.
    std::fs::write(dir.join("fake.png"), b"%PDF-1.5 not an image").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .arg("generate")
        .arg(dir.join("fake.png"))
        .arg("-o")
        .arg(dir.join("x.glb"))
        .arg("--data-dir")
        .arg(&data)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unsupported file type: PDF"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let out = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .arg("generate")
        .arg(dir.join("photo.png"))
        .args(["--intrinsics", "1,2", "-o"])
        .arg(dir.join("x.glb"))
        .arg("--data-dir")
        .arg(&data)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad intrinsics"));
    let _ = std::fs::remove_dir_all(dir);
}

/// `zeroscene eval-geometry` on the shared RGB frames (issue 15): the camera from the photo's
/// lines against the data sets' intrinsics and the table / objects' up direction. Gravity must
/// beat the fixed prior on every frame and reach 5 degrees at the median; the focal length used
/// must never be worse than the 60 degree prior's, and on the YCB-Video frame (a Manhattan scene
/// with a vertical and two horizontal vanishing points) within 10 %.
#[test]
fn eval_geometry_reports_camera_errors_against_ground_truth() {
    let data = common::eval_data();
    let dir = common::temp_dir("cli-eval-geometry");
    let report = dir.join("geometry.json");
    let out = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .arg("eval-geometry")
        .arg(data.join("ycbv"))
        .arg(data.join("lmo"))
        .arg("--json")
        .arg(&report)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8_lossy(&out.stdout).to_string();
    println!("{table}");
    assert!(table.contains("| median |"), "{table}");
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    let rows = r["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3, "one YCB-Video frame and two LM-O images");
    for row in rows {
        let f = |k: &str| row[k].as_f64().unwrap();
        assert!(f("gravity_error_used_deg") < f("gravity_error_prior_deg"), "{row}");
        assert!(f("focal_error_used") <= f("focal_error_prior") + 1e-6, "{row}");
        if row["image"].as_str().unwrap().contains("ycbv") {
            assert_eq!(row["focal_source"], "vanishing_points", "{row}");
            assert!(f("focal_error_used") < 0.10, "{row}");
        }
    }
    assert!(r["median_gravity_error_used_deg"].as_f64().unwrap() <= 5.0, "{r}");
    // Not a data set: a clear error.
    let out = Command::new(env!("CARGO_BIN_EXE_zeroscene")).arg("eval-geometry").arg(&dir).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a known data set"));
}

/// `eval-geometry --shapes`: each YCB-Video object's mesh against its ground-truth model. With
/// the real depth the relief meshes reach F-score >= 0.5 at 1 cm as placed (the baseline that
/// issue 15's shapes must keep); without depth the scale-aligned shape is scored (the prior's
/// metric scale is arbitrary, so the placed F-score is not asked for).
#[test]
fn eval_geometry_scores_shapes_against_the_ground_truth_models() {
    let data = common::eval_data();
    let dir = common::temp_dir("cli-eval-shapes");
    let report = dir.join("shapes.json");
    let out = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .arg("eval-geometry")
        .arg(data.join("ycbv"))
        .args(["--shapes", "--layout-epochs", "1", "--layout-iterations", "50", "--json"])
        .arg(&report)
        .arg("--data-dir")
        .arg(common::installed_data_dir())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    println!("{}", String::from_utf8_lossy(&out.stdout));
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    let rows = r["shapes"].as_array().unwrap();
    let f = |row: &serde_json::Value, k: &str| row[k].as_f64().unwrap();
    let with_depth: Vec<&serde_json::Value> = rows.iter().filter(|r| r["with_depth"] == true).collect();
    assert_eq!(with_depth.len(), 3, "every object scored with depth: {rows:#?}");
    for row in &with_depth {
        assert!(f(row, "f_1cm_placed") >= 0.5, "{row}");
        assert!(f(row, "f_5pct_icp") >= 0.4, "{row}");
        assert!(f(row, "chamfer_over_diameter_icp") < 0.1, "{row}");
    }
    let rgb: Vec<&serde_json::Value> = rows.iter().filter(|r| r["with_depth"] == false).collect();
    assert!(!rgb.is_empty(), "no object matched without depth: {rows:#?}");
    for row in rgb {
        assert!(f(row, "f_5pct_depth_aligned") >= 0.25, "{row}");
    }
}
