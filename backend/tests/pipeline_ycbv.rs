//! The real YCB-Video frame end to end through the `zeroscene generate` binary (photo + real
//! depth + intrinsics only, no labels; short layout schedule): every stage runs, the three GT
//! objects each get a foreground asset placed near them, the background has a plane, and the
//! GLB carries every asset as its own node.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

use std::path::PathBuf;
use std::process::Command;

use glam::Vec3;
use zeroscene_core::geom::pose::Similarity;

fn eval_data() -> PathBuf {
    std::env::var_os("ZEROSCENE_EVAL_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/eval-data"))
}

fn rows(v: &serde_json::Value) -> [f32; 9] {
    let f: Vec<f32> = v
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32))
        .collect();
    f.try_into().unwrap()
}

#[test]
fn ycbv_frame_through_generate() {
    let dir = eval_data().join("ycbv");
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("000001-gt.json")).unwrap()).unwrap();
    let k = &gt["camera"]["K"];
    let out_dir = std::env::temp_dir().join(format!("zs-pipeline-ycbv-{}", std::process::id()));
    std::fs::create_dir_all(&out_dir).unwrap();
    let glb = out_dir.join("scene.glb");
    let status = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .args([
            "generate",
            dir.join("000001-color.png").to_str().unwrap(),
            "--depth",
            dir.join("000001-depth.png").to_str().unwrap(),
        ])
        .args(["--depth-scale", &gt["depth"]["meters_per_unit"].to_string()])
        .args(["--intrinsics", &format!("{},{},{},{}", k[0][0], k[1][1], k[0][2], k[1][2])])
        .args(["--layout-epochs", "1", "--layout-iterations", "100", "-o", glb.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("scene.json")).unwrap()).unwrap();
    for st in doc["stages"].as_array().unwrap() {
        assert_eq!(st["status"], "done", "{st}");
        assert!(st["implementation"].is_string(), "{st}");
    }
    let assets = doc["scene"]["assets"].as_array().unwrap();
    let fg: Vec<&serde_json::Value> = assets.iter().filter(|a| a["kind"] == "foreground").collect();
    assert!(fg.len() >= 3, "{} foreground assets", fg.len());
    assert!(assets.iter().any(|a| a["kind"] == "background"));
    // Posed asset centroids (mesh vertices through camera_from_object).
    let centroids: Vec<Vec3> = fg
        .iter()
        .map(|a| {
            let pose: Similarity = serde_json::from_value(a["camera_from_object"].clone()).unwrap();
            let pos: Vec<Vec3> = serde_json::from_value(a["mesh"]["positions"].clone()).unwrap();
            pos.iter().map(|&p| pose.transform_point(p)).sum::<Vec3>() / pos.len() as f32
        })
        .collect();
    for o in gt["objects"].as_array().unwrap() {
        let t = &o["t_cam_from_model_m"];
        let r = rows(&o["R_cam_from_model"]);
        let pose = Similarity::from_rotation_rows(
            r,
            Vec3::new(t[0].as_f64().unwrap() as f32, t[1].as_f64().unwrap() as f32, t[2].as_f64().unwrap() as f32),
            1.0,
        );
        let text = std::fs::read_to_string(dir.join(o["model"].as_str().unwrap())).unwrap();
        let pts: Vec<Vec3> = text
            .lines()
            .filter_map(|l| {
                let v: Vec<f32> = l.split_whitespace().filter_map(|x| x.parse().ok()).collect();
                (v.len() == 3).then(|| pose.transform_point(Vec3::new(v[0], v[1], v[2])))
            })
            .collect();
        let c = pts.iter().sum::<Vec3>() / pts.len() as f32;
        let d = centroids.iter().map(|m| (*m - c).length()).fold(f32::INFINITY, f32::min);
        // The relief mesh covers the visible side only: its centroid sits in front of the model's.
        assert!(d < 0.03, "{}: nearest asset centroid {d} m from the GT centroid", o["name"]);
    }
    // The GLB holds every asset as its own node.
    let scene = zeroscene_core::formats::gltf::import_scene_glb(&std::fs::read(&glb).unwrap()).unwrap();
    assert_eq!(scene.assets.len(), assets.len());
    assert!(
        scene.assets.iter().any(|a| a.name.starts_with("foreground_"))
            && scene.assets.iter().any(|a| a.name.starts_with("background_"))
    );
    std::fs::remove_dir_all(&out_dir).ok();
}
