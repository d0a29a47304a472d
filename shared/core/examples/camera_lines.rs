//! Camera from the photo's lines, with an overlay: `cargo run --release -p zeroscene-core
//! --example camera_lines -- PHOTO [OVERLAY.png]`. Prints the estimate as JSON (without the
//! segments) and draws the segments coloured by vanishing point and the horizon.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use zeroscene_core::geom::mesh::Rgba8Image;
use zeroscene_core::single_view::vanishing::{estimate_camera, CameraEstimateConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let img = image::open(&args[1]).expect("photo").to_rgba8();
    let (w, h) = img.dimensions();
    let photo = Rgba8Image { width: w, height: h, pixels: img.pixels().map(|p| p.0).collect() };
    let t = std::time::Instant::now();
    let mut cfg = CameraEstimateConfig::default();
    if let Ok(v) = std::env::var("MIN_SEG") {
        cfg.min_segment_frac = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("INLIER_DEG") {
        cfg.inlier_angle_deg = v.parse().unwrap();
    }
    let est = estimate_camera(&photo, None, &cfg);
    let ms = t.elapsed().as_millis();
    println!(
        "{{\"photo\":\"{}\",\"ms\":{ms},\"segments\":{},\"vps\":{:?},\"focal_px\":{:?},\"focal_conf\":{:.3},\"up\":{:?},\"gravity_conf\":{:.3},\"pitch\":{:?},\"roll\":{:?},\"vertical\":{:?},\"horizontal\":{:?}}}",
        args[1],
        est.segments.len(),
        est.vanishing_points.iter().map(|v| (v.pixel().map(|p| (p.x as i32, p.y as i32)), v.inliers.len(), v.support_px as i32)).collect::<Vec<_>>(),
        est.focal_px,
        est.focal_confidence,
        est.up_in_camera,
        est.gravity_confidence,
        est.pitch_down_deg,
        est.roll_deg,
        est.vertical,
        est.horizontal
    );
    if let Some(out) = args.get(2) {
        let mut canvas = image::RgbaImage::from_fn(w, h, |x, y| {
            let p = img.get_pixel(x, y).0;
            image::Rgba([p[0] / 3, p[1] / 3, p[2] / 3, 255])
        });
        let colours = [[255, 60, 60], [60, 255, 60], [80, 140, 255], [255, 220, 40], [255, 60, 255], [60, 255, 255]];
        let mut line = |a: glam::Vec2, b: glam::Vec2, c: [u8; 3]| {
            let n = a.distance(b).ceil() as usize + 1;
            for i in 0..=n {
                let p = a.lerp(b, i as f32 / n as f32);
                for (dx, dy) in [(0, 0), (1, 0), (0, 1)] {
                    let (x, y) = (p.x as i64 + dx, p.y as i64 + dy);
                    if x >= 0 && y >= 0 && (x as u32) < w && (y as u32) < h {
                        canvas.put_pixel(x as u32, y as u32, image::Rgba([c[0], c[1], c[2], 255]));
                    }
                }
            }
        };
        let mut owner = vec![None; est.segments.len()];
        for (k, v) in est.vanishing_points.iter().enumerate() {
            for &i in &v.inliers {
                owner[i] = Some(k);
            }
        }
        for (i, s) in est.segments.iter().enumerate() {
            let c = owner[i].map_or([140, 140, 140], |k| colours[k % colours.len()]);
            line(s.p0, s.p1, c);
        }
        if let Some((a, b)) = est.horizon_in_image() {
            line(a, b, [255, 255, 255]);
        }
        canvas.save(out).unwrap();
    }
}
