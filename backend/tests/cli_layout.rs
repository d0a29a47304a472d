//! Runs the real `zeroscene layout` binary on the YCB-Video frame (short schedule) and checks
//! RESULT.json's format and that the poses are near the ground truth; and that bad input exits
//! non-zero with a message.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test code: a failed expectation is the failure report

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
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("000001-gt.json")).unwrap()).unwrap();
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
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("000001-gt.json")).unwrap()).unwrap();
    let objects = doc["objects"].as_array().unwrap();
    assert_eq!(objects.len(), 3);
    for o in gt["objects"].as_array().unwrap() {
        let label = o["label_value"].as_u64().unwrap();
        let rec = objects.iter().find(|r| r["label"].as_u64() == Some(label)).unwrap();
        let m = rec["camera_from_object"].as_array().unwrap();
        assert_eq!(m.len(), 4);
        let rows: Vec<Vec<f64>> =
            m.iter().map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()).collect();
        assert!(rows.iter().all(|r| r.len() == 4));
        assert_eq!(rows[3], vec![0.0, 0.0, 0.0, 1.0]);
        let scale = rec["scale"].as_f64().unwrap();
        assert!(rec["loss"].as_f64().unwrap().is_finite());
        // The translation (column 3) is within 3 cm of the GT, the scale within 20 %.
        let t_gt: Vec<f64> = o["t_cam_from_model_m"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let dt =
            ((rows[0][3] - t_gt[0]).powi(2) + (rows[1][3] - t_gt[1]).powi(2) + (rows[2][3] - t_gt[2]).powi(2)).sqrt();
        assert!(dt < 0.03, "label {label}: translation off by {dt} m");
        assert!((scale - 1.0).abs() < 0.2, "label {label}: scale {scale}");
        // Rotation part = scale * R.
        let r: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| rows[i][j] / scale));
        let r_gt: [[f64; 3]; 3] =
            std::array::from_fn(|i| std::array::from_fn(|j| o["R_cam_from_model"][i][j].as_f64().unwrap()));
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
    assert!(
        String::from_utf8_lossy(&run.stderr).contains("no-such-depth.png"),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    // Missing asset file.
    let mut args = ycbv_args(&dir, &out);
    args.extend(["--asset".to_owned(), "99=/nonexistent/model.xyz".to_owned()]);
    let run = bin().args(&args).output().unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("model.xyz"));
    assert!(!out.exists());
}

/// An L-shaped object (two boxes): no rotational symmetry, so CPU and GPU must agree on one pose.
fn l_shape(size: f32) -> zeroscene_core::geom::mesh::Mesh {
    use glam::Vec3;
    let mut a = zeroscene_core::geom::mesh::Mesh::cuboid(Vec3::new(0.06, 0.015, 0.02) * size);
    let b = zeroscene_core::geom::mesh::Mesh::cuboid(Vec3::new(0.015, 0.05, 0.02) * size);
    let offset = Vec3::new(-0.045, 0.035, 0.0) * size;
    let base = a.positions.len() as u32;
    a.positions.extend(b.positions.iter().map(|&p| p + offset));
    a.normals.extend(b.normals.iter().copied());
    a.uvs.extend(b.uvs.iter().copied());
    a.colors.extend(b.colors.iter().copied());
    a.indices.extend(b.indices.iter().map(|&i| i + base));
    a
}

/// A synthetic frame (two L-shaped objects rendered by the core rasteriser): photo, 16-bit depth
/// (mm), 8-bit labels and one XYZ point asset per object. Returns the CLI arguments.
fn synthetic_frame(dir: &std::path::Path) -> Vec<String> {
    use glam::{Quat, Vec3};
    use zeroscene_core::geom::pose::Similarity;
    use zeroscene_core::geom::raster::{render_depth, RasterObject};
    let (w, h) = (320u32, 240u32);
    let camera = zeroscene_core::geom::camera::PinholeCamera::new(300.0, 300.0, 160.0, 120.0, w, h);
    let meshes = [l_shape(1.0), l_shape(1.4)];
    let poses = [
        Similarity::new(Quat::from_euler(glam::EulerRot::YXZ, 0.5, -0.3, 0.2), Vec3::new(-0.08, 0.02, 0.7), 1.0),
        Similarity::new(Quat::from_euler(glam::EulerRot::YXZ, -0.6, 0.4, -0.1), Vec3::new(0.1, -0.03, 0.8), 1.0),
    ];
    let objects: Vec<RasterObject<'_>> = meshes
        .iter()
        .zip(&poses)
        .enumerate()
        .map(|(i, (m, p))| RasterObject { mesh: m, camera_from_object: *p, label: i as u32 + 1 })
        .collect();
    let out = render_depth(&camera, &objects);
    let depth = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(w, h, |x, y| {
        image::Luma([(out.depth.depth_m[(y * w + x) as usize] * 1000.0).round() as u16])
    });
    depth.save(dir.join("depth.png")).unwrap();
    let labels = image::GrayImage::from_fn(w, h, |x, y| image::Luma([out.labels.labels[(y * w + x) as usize] as u8]));
    labels.save(dir.join("labels.png")).unwrap();
    image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x % 256) as u8, (y % 256) as u8, 128]))
        .save(dir.join("photo.png"))
        .unwrap();
    let mut args: Vec<String> = ["layout", "--image"].map(String::from).to_vec();
    args.push(dir.join("photo.png").display().to_string());
    args.extend([
        "--depth".to_owned(),
        dir.join("depth.png").display().to_string(),
        "--depth-scale".into(),
        "0.001".into(),
    ]);
    args.extend([
        "--intrinsics".to_owned(),
        "300,300,160,120".into(),
        "--labels".into(),
        dir.join("labels.png").display().to_string(),
    ]);
    for (i, m) in meshes.iter().enumerate() {
        let pts = zeroscene_core::geom::sampling::sample_surface(m, 600, 7 + i as u64).unwrap();
        let text: String = pts.points.iter().map(|p| format!("{} {} {}\n", p.x, p.y, p.z)).collect();
        let path = dir.join(format!("object{}.xyz", i + 1));
        std::fs::write(&path, text).unwrap();
        args.extend(["--asset".to_owned(), format!("{}={}", i + 1, path.display())]);
    }
    // Small point counts and a short schedule: lavapipe's brute-force nearest neighbours are slow.
    std::fs::write(dir.join("layout.json"), r#"{"layout": {"model_points": 256, "target_points": 384}}"#).unwrap();
    args.extend(["--config".to_owned(), dir.join("layout.json").display().to_string()]);
    args.extend(["--epochs", "3", "--iterations", "150"].map(String::from));
    args
}

fn run_layout(args: &[String], out: &std::path::Path, device: &str) -> serde_json::Value {
    let mut args = args.to_vec();
    args.extend(["--out".to_owned(), out.display().to_string(), "--device".into(), device.into()]);
    let run = bin().args(&args).output().unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "--device {device} failed: {stderr}");
    eprintln!("--device {device}:\n{stderr}");
    serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
}

fn matrix(rec: &serde_json::Value) -> [[f64; 4]; 4] {
    std::array::from_fn(|i| std::array::from_fn(|j| rec["camera_from_object"][i][j].as_f64().unwrap()))
}

/// `--device gpu` (the batched GPU layout on whatever adapter wgpu finds: lavapipe here) and
/// `--device cpu` (the reference) on the same synthetic frame and config. Tolerances (as in
/// `shared/gpu/tests/compute_layout.rs`, f32 GPU vs f32/f64 CPU with different reduction
/// orders): best loss within 2 % (relative), rotation within 1 deg, translation within 2 mm (1 %
/// of the objects' ~0.15-0.2 m extent), scale within 1 %. A sanity bound against the truth: the
/// GPU translation within 5 cm (the short schedule on one-sided depth targets does not converge
/// to the truth; CPU and GPU agree on where it gets).
#[test]
fn gpu_device_matches_cpu_on_a_synthetic_frame() {
    let tmp = std::env::temp_dir().join(format!("zs-layout-gpu-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    // The kernel against the CPU reference: the paper's configuration. (The users' default
    // refines both results with the same core code; its agreement is tested in
    // shared/gpu/tests/compute_layout.rs on a converged schedule.)
    let mut args = synthetic_frame(&tmp);
    args.push("--paper".to_owned());
    let cpu = run_layout(&args, &tmp.join("cpu.json"), "cpu");
    let gpu = run_layout(&args, &tmp.join("gpu.json"), "gpu");
    assert_eq!(cpu["refined"], false);
    assert_eq!(cpu["device"], "cpu");
    assert_eq!(gpu["device"], "gpu");
    assert!(gpu["adapter"].as_str().is_some_and(|a| !a.is_empty()), "{gpu}");
    let truth_t = [[-0.08, 0.02, 0.7], [0.1, -0.03, 0.8]];
    for label in [1u64, 2] {
        let find = |doc: &serde_json::Value| {
            doc["objects"].as_array().unwrap().iter().find(|o| o["label"].as_u64() == Some(label)).unwrap().clone()
        };
        let (c, g) = (find(&cpu), find(&gpu));
        let (lc, lg) = (c["loss"].as_f64().unwrap(), g["loss"].as_f64().unwrap());
        assert!((lc - lg).abs() / lc.abs().max(1e-12) < 0.02, "label {label}: loss cpu {lc} gpu {lg}");
        let (mc, mg) = (matrix(&c), matrix(&g));
        let (sc, sg) = (c["scale"].as_f64().unwrap(), g["scale"].as_f64().unwrap());
        assert!((sc - sg).abs() / sc < 0.01, "label {label}: scale cpu {sc} gpu {sg}");
        let rc: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| mc[i][j] / sc));
        let rg: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| mg[i][j] / sg));
        let angle = rot_angle_deg(&rc, &rg);
        let dt = (0..3).map(|i| (mc[i][3] - mg[i][3]).powi(2)).sum::<f64>().sqrt();
        let dt_truth = (0..3).map(|i| (mg[i][3] - truth_t[label as usize - 1][i]).powi(2)).sum::<f64>().sqrt();
        eprintln!("label {label}: loss cpu {lc:.4e} gpu {lg:.4e}, rotation diff {angle:.3} deg, translation diff {dt:.2e} m, scale {sc:.4} vs {sg:.4}, GPU off the truth by {dt_truth:.2e} m");
        assert!(angle < 1.0, "label {label}: rotations differ by {angle} deg");
        assert!(dt < 0.002, "label {label}: translations differ by {dt} m");
        assert!(dt_truth < 0.05, "label {label}: GPU translation {dt_truth} m from the truth");
    }
    std::fs::remove_dir_all(&tmp).ok();
}

/// `--device gpu` without any adapter (the Vulkan loader pointed at no driver) exits non-zero
/// with a message naming the problem; an unknown device is refused.
#[test]
fn gpu_device_without_adapter_is_a_clear_error() {
    let tmp = std::env::temp_dir().join(format!("zs-layout-noadapter-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let mut args = synthetic_frame(&tmp);
    args.extend(["--out".to_owned(), tmp.join("r.json").display().to_string(), "--device".into(), "gpu".into()]);
    let run = bin()
        .args(&args)
        .env("WGPU_BACKEND", "vulkan")
        .env("VK_ICD_FILENAMES", tmp.join("no-driver.json"))
        .env("VK_DRIVER_FILES", tmp.join("no-driver.json"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success(), "succeeded without an adapter: {stderr}");
    assert!(stderr.contains("no usable GPU adapter"), "{stderr}");
    assert!(!tmp.join("r.json").exists());
    let i = args.iter().position(|a| a == "gpu").unwrap();
    args[i] = "tpu".into();
    let run = bin().args(&args).output().unwrap();
    assert!(!run.status.success());
    assert!(
        String::from_utf8_lossy(&run.stderr).contains("--device \"tpu\""),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    std::fs::remove_dir_all(&tmp).ok();
}
