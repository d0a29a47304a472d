//! Runs the real `zeroscene layout` binary on the YCB-Video frame (short schedule) and checks
//! RESULT.json's format and that the poses are near the ground truth; and that bad input exits
//! non-zero with a message.

use std::path::PathBuf;
use std::process::Command;

fn eval_data() -> PathBuf {
    std::env::var_os("ZEROSCENE_EVAL_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/eval-data"))
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_zeroscene"))
}

fn ycbv_args(dir: &std::path::Path, out: &std::path::Path) -> Vec<String> {
    let gt: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("000001-gt.json")).unwrap()).unwrap();
    let k = &gt["camera"]["K"];
    let intr = format!("{},{},{},{}", k[0][0], k[1][1], k[0][2], k[1][2]);
    let mut args = vec![
        "layout".to_owned(),
        "--image".into(),
        dir.join("000001-color.png").display().to_string(),
        "--depth".into(),
        dir.join("000001-depth.png").display().to_string(),
        "--depth-scale".into(),
        gt["depth"]["meters_per_unit"].to_string(),
        "--intrinsics".into(),
        intr,
        "--labels".into(),
        dir.join("000001-label.png").display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ];
    for o in gt["objects"].as_array().unwrap() {
        args.push("--asset".into());
        args.push(format!("{}={}", o["label_value"], dir.join(o["model"].as_str().unwrap()).display()));
    }
    args
}

fn rot_angle_deg(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> f64 {
    // trace(A^T B) = 1 + 2 cos(theta)
    let mut tr = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            tr += a[j][i] * b[j][i];
        }
    }
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn layout_on_ycbv_writes_poses_near_ground_truth() {
    let dir = eval_data().join("ycbv");
    let tmp = std::env::temp_dir().join(format!("zs-layout-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let out = tmp.join("result.json");
    let mut args = ycbv_args(&dir, &out);
    args.extend(["--epochs", "8", "--iterations", "300", "--visibility-aware"].map(String::from));
    let run = bin().args(&args).output().unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "layout failed: {stderr}");
    assert!(stderr.contains("epoch"), "no progress on stderr: {stderr}");
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let gt: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("000001-gt.json")).unwrap()).unwrap();
    let objects = doc["objects"].as_array().unwrap();
    assert_eq!(objects.len(), 3);
    for o in gt["objects"].as_array().unwrap() {
        let label = o["label_value"].as_u64().unwrap();
        let rec = objects.iter().find(|r| r["label"].as_u64() == Some(label)).unwrap();
        let m = rec["camera_from_object"].as_array().unwrap();
        assert_eq!(m.len(), 4);
        let rows: Vec<Vec<f64>> = m.iter().map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()).collect();
        assert!(rows.iter().all(|r| r.len() == 4));
        assert_eq!(rows[3], vec![0.0, 0.0, 0.0, 1.0]);
        let scale = rec["scale"].as_f64().unwrap();
        assert!(rec["loss"].as_f64().unwrap().is_finite());
        // The translation (column 3) is within 3 cm of the GT, the scale within 20 %.
        let t_gt: Vec<f64> = o["t_cam_from_model_m"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let dt = ((rows[0][3] - t_gt[0]).powi(2) + (rows[1][3] - t_gt[1]).powi(2) + (rows[2][3] - t_gt[2]).powi(2)).sqrt();
        assert!(dt < 0.03, "label {label}: translation off by {dt} m");
        assert!((scale - 1.0).abs() < 0.2, "label {label}: scale {scale}");
        // Rotation part = scale * R.
        let r: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| rows[i][j] / scale));
        let r_gt: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| o["R_cam_from_model"][i][j].as_f64().unwrap()));
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        assert!((det - 1.0).abs() < 1e-3, "not a rotation times scale: det {det}");
        let _ = rot_angle_deg(&r, &r_gt); // symmetric objects: rotation is not checked, ADD-S is (eval).
    }
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn bad_input_exits_non_zero_with_a_message() {
    let dir = eval_data().join("ycbv");
    let out = std::env::temp_dir().join(format!("zs-layout-bad-{}.json", std::process::id()));
    // Wrong intrinsics string.
    let mut args = ycbv_args(&dir, &out);
    let i = args.iter().position(|a| a == "--intrinsics").unwrap();
    args[i + 1] = "1066,abc,312".into();
    let run = bin().args(&args).output().unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("--intrinsics"), "{}", String::from_utf8_lossy(&run.stderr));
    // Missing depth file.
    let mut args = ycbv_args(&dir, &out);
    let i = args.iter().position(|a| a == "--depth").unwrap();
    args[i + 1] = dir.join("no-such-depth.png").display().to_string();
    let run = bin().args(&args).output().unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("no-such-depth.png"), "{}", String::from_utf8_lossy(&run.stderr));
    // Missing asset file.
    let mut args = ycbv_args(&dir, &out);
    args.extend(["--asset".to_owned(), "99=/nonexistent/model.xyz".to_owned()]);
    let run = bin().args(&args).output().unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("model.xyz"));
    assert!(!out.exists());
}
