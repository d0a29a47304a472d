//! Helpers shared by the `stages_*` integration tests: eval-data paths and PNG loading.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use zeroscene_core::geom::image2d::{GrayF32Image, Mask};
use zeroscene_core::geom::mesh::Rgba8Image;

/// `$ZEROSCENE_EVAL_DATA`, else `<workspace root>/../shared/eval-data`.
pub fn eval_data() -> PathBuf {
    std::env::var_os("ZEROSCENE_EVAL_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/eval-data"))
}

pub fn load_rgba(rel: &str) -> Rgba8Image {
    let path = eval_data().join(rel);
    let img = image::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgba8();
    let (w, h) = img.dimensions();
    Rgba8Image { width: w, height: h, pixels: img.pixels().map(|p| p.0).collect() }
}

/// A 16-bit depth PNG as metres.
pub fn load_depth_m(rel: &str, meters_per_unit: f32) -> GrayF32Image {
    let path = eval_data().join(rel);
    let img = image::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_luma16();
    let (w, h) = img.dimensions();
    GrayF32Image::from_vec(w, h, img.pixels().map(|p| p.0[0] as f32 * meters_per_unit).collect()).unwrap()
}

/// An 8-bit label PNG.
pub fn load_labels(rel: &str) -> (u32, u32, Vec<u8>) {
    let path = eval_data().join(rel);
    let img = image::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_luma8();
    let (w, h) = img.dimensions();
    (w, h, img.pixels().map(|p| p.0[0]).collect())
}

pub fn label_mask(w: u32, h: u32, labels: &[u8], pred: impl Fn(u8) -> bool) -> Mask {
    Mask::from_vec(w, h, labels.iter().map(|&l| pred(l)).collect()).unwrap()
}

/// The YCB-Video frame's intrinsics (from 000001-gt.json).
pub fn ycbv_camera() -> zeroscene_core::geom::camera::PinholeCamera {
    let path = eval_data().join("ycbv/000001-gt.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let k = &v["camera"]["K"];
    let f = |r: usize, c: usize| k[r][c].as_f64().unwrap() as f32;
    zeroscene_core::geom::camera::PinholeCamera::new(f(0, 0), f(1, 1), f(0, 2), f(1, 2), 640, 480)
}

pub fn ycbv_meters_per_unit() -> f32 {
    let text = std::fs::read_to_string(eval_data().join("ycbv/000001-gt.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["depth"]["meters_per_unit"].as_f64().unwrap() as f32
}

/// Filled disc mask.
pub fn disc(w: u32, h: u32, cx: f32, cy: f32, r: f32) -> Mask {
    let mut m = Mask::new(w, h);
    for y in 0..h {
        for x in 0..w {
            if (x as f32 - cx).powi(2) + (y as f32 - cy).powi(2) <= r * r {
                m.set(x, y, true);
            }
        }
    }
    m
}

/// Filled rectangle mask `[x0, x1) x [y0, y1)`.
pub fn rect(w: u32, h: u32, x0: u32, y0: u32, x1: u32, y1: u32) -> Mask {
    let mut m = Mask::new(w, h);
    for y in y0..y1.min(h) {
        for x in x0..x1.min(w) {
            m.set(x, y, true);
        }
    }
    m
}

/// Ground-truth object points of the YCB-Video frame in the camera frame.
pub fn ycbv_objects_in_camera() -> Vec<(u8, String, Vec<glam::Vec3>)> {
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(eval_data().join("ycbv/000001-gt.json")).unwrap()).unwrap();
    gt["objects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| {
            let r: Vec<f32> = o["R_cam_from_model"]
                .as_array()
                .unwrap()
                .iter()
                .flat_map(|row| row.as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32))
                .collect();
            let t: Vec<f32> =
                o["t_cam_from_model_m"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
            let text = std::fs::read_to_string(eval_data().join("ycbv").join(o["model"].as_str().unwrap())).unwrap();
            let pts = text
                .lines()
                .filter_map(|l| {
                    let v: Vec<f32> = l.split_whitespace().filter_map(|s| s.parse().ok()).collect();
                    (v.len() >= 3).then(|| {
                        let p = glam::Vec3::new(v[0], v[1], v[2]);
                        glam::Vec3::new(
                            r[0] * p.x + r[1] * p.y + r[2] * p.z + t[0],
                            r[3] * p.x + r[4] * p.y + r[5] * p.z + t[1],
                            r[6] * p.x + r[7] * p.y + r[8] * p.z + t[2],
                        )
                    })
                })
                .collect();
            (o["label_value"].as_u64().unwrap() as u8, o["name"].as_str().unwrap().to_owned(), pts)
        })
        .collect()
}
