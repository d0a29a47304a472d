//! `zeroscene eval-geometry DATASET... [--json REPORT.json]`: the camera estimated from a
//! photo's lines (core `single_view::vanishing`, what the pipeline uses without depth) against
//! ground truth, RGB only, next to the old fixed prior (60 degree vertical field of view, 30
//! degrees pitch, no roll).
//!
//! Ground truth:
//! - focal length: the data set's intrinsics (`fy`);
//! - gravity on the YCB-Video frame: the normal of the table, a RANSAC plane (5 mm) fitted to
//!   the real depth outside the object labels, refit in least squares;
//! - gravity on a BOP (LM-O) image: the mean of the annotated objects' model z-axes in the
//!   camera frame (the LINEMOD models stand on their z = 0 plane; the 8 objects' axes agree
//!   within a few degrees).
//!
//! Errors: focal `|f / f_true - 1|`; gravity, the angle between the up directions. Both for
//! the raw estimate (whatever its confidence) and for what the pipeline uses (the estimate
//! above its confidence threshold, else the prior).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use glam::Vec3;
use serde::Serialize;
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::plane::fit_plane_least_squares;
use zeroscene_core::scene::depth_prior::{DepthPriorConfig, DEFAULT_FOV_Y_DEG};
use zeroscene_core::single_view::vanishing::{
    estimate_camera, pitch_roll_deg, up_from_pitch_roll, CameraEstimateConfig,
};

#[derive(Debug, Clone, clap::Args)]
pub struct EvalGeometryArgs {
    /// Data set folders: a YCB-Video frame folder (`000001-gt.json`) or a BOP scene
    /// (`scene_gt.json`, `scene_camera.json`, `rgb/`).
    #[arg(required = true)]
    pub datasets: Vec<PathBuf>,
    /// Write the report as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// One image's numbers.
#[derive(Debug, Clone, Serialize)]
pub struct GeometryRow {
    pub image: String,
    pub focal_true_px: f32,
    pub focal_estimate_px: Option<f32>,
    pub focal_confidence: f32,
    pub focal_used_px: f32,
    pub focal_source: String,
    /// |f / f_true - 1| of the estimate, of what is used, and of the 60 degree prior.
    pub focal_error_estimate: Option<f32>,
    pub focal_error_used: f32,
    pub focal_error_prior: f32,
    pub up_true: [f32; 3],
    pub pitch_true_deg: f32,
    pub roll_true_deg: f32,
    pub up_estimate: Option<[f32; 3]>,
    pub gravity_confidence: f32,
    pub gravity_source: String,
    /// Degrees between up directions: the estimate, what is used, the prior (30 deg, level).
    pub gravity_error_estimate_deg: Option<f32>,
    pub gravity_error_used_deg: f32,
    pub gravity_error_prior_deg: f32,
    pub segments: usize,
    pub vanishing_points: usize,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct GeometryReport {
    pub rows: Vec<GeometryRow>,
    pub median_focal_error_used: f32,
    pub median_focal_error_prior: f32,
    pub median_gravity_error_used_deg: f32,
    pub median_gravity_error_prior_deg: f32,
}

struct Truth {
    name: String,
    photo: Vec<u8>,
    camera: PinholeCamera,
    up: Vec3,
}

fn read_json(path: &Path) -> anyhow::Result<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?)
        .with_context(|| format!("parsing {}", path.display()))
}

fn floats(v: &serde_json::Value) -> Vec<f32> {
    v.as_array()
        .map(|a| {
            a.iter()
                .flat_map(|x| x.as_array().cloned().unwrap_or_else(|| vec![x.clone()]))
                .filter_map(|x| x.as_f64())
                .map(|x| x as f32)
                .collect()
        })
        .unwrap_or_default()
}

/// The table's up direction from a depth map: RANSAC plane over the background pixels.
pub fn table_up(points: &[Vec3], inlier_m: f32) -> Option<Vec3> {
    if points.len() < 3 {
        return None;
    }
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = |n: usize| {
        state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        ((state >> 33) as usize) % n
    };
    let mut best: Option<(usize, Vec3, Vec3)> = None;
    for _ in 0..1000 {
        let (a, b, c) = (points[next(points.len())], points[next(points.len())], points[next(points.len())]);
        let n = (b - a).cross(c - a);
        if n.length() < 1e-9 {
            continue;
        }
        let n = n.normalize();
        let count = points.iter().filter(|p| (**p - a).dot(n).abs() < inlier_m).count();
        if best.is_none_or(|(bc, _, _)| count > bc) {
            best = Some((count, n, a));
        }
    }
    let (_, n, a) = best?;
    let inliers: Vec<Vec3> = points.iter().copied().filter(|p| (*p - a).dot(n).abs() < inlier_m).collect();
    let plane = fit_plane_least_squares(&inliers)?;
    // Up points towards the camera side (the camera looks down at the table).
    let up = if plane.normal.dot(-a) > 0.0 { plane.normal } else { -plane.normal };
    Some(up.normalize())
}

fn ycbv(dir: &Path) -> anyhow::Result<Vec<Truth>> {
    let gt = read_json(&dir.join("000001-gt.json"))?;
    let k = floats(&gt["camera"]["K"]);
    if k.len() != 9 {
        bail!("gt: camera.K is not 3x3");
    }
    let photo = std::fs::read(dir.join(gt["color"].as_str().unwrap_or("000001-color.png")))?;
    let mpu = gt["depth"]["meters_per_unit"].as_f64().context("gt: depth.meters_per_unit")? as f32;
    let (w, h, depth) =
        super::layout::read_integer_png(&dir.join(gt["depth"]["file"].as_str().unwrap_or("000001-depth.png")))?;
    let (_, _, labels) =
        super::layout::read_integer_png(&dir.join(gt["label"]["file"].as_str().unwrap_or("000001-label.png")))?;
    let camera = PinholeCamera::new(k[0], k[4], k[2], k[5], w, h);
    let mut pts = Vec::new();
    for y in (0..h).step_by(2) {
        for x in (0..w).step_by(2) {
            let i = (y * w + x) as usize;
            if depth[i] > 0 && labels[i] == 0 {
                pts.push(camera.unproject(glam::Vec2::new(x as f32, y as f32), depth[i] as f32 * mpu));
            }
        }
    }
    let up = table_up(&pts, 0.005).context("no table plane in the depth")?;
    Ok(vec![Truth { name: format!("{}/000001", dir.display()), photo, camera, up }])
}

fn bop(dir: &Path) -> anyhow::Result<Vec<Truth>> {
    let gt = read_json(&dir.join("scene_gt.json"))?;
    let cams = read_json(&dir.join("scene_camera.json"))?;
    let mut keys: Vec<&String> = gt.as_object().context("scene_gt.json: not an object")?.keys().collect();
    keys.sort_by_key(|k| k.parse::<u32>().unwrap_or(u32::MAX));
    let mut out = Vec::new();
    for key in keys {
        let rgb = dir.join("rgb").join(format!("{:06}.png", key.parse::<u32>().unwrap_or(0)));
        if !rgb.is_file() {
            continue;
        }
        let photo = std::fs::read(&rgb)?;
        let (w, h) = image::load_from_memory(&photo).map(|i| (i.width(), i.height()))?;
        let k = floats(&cams[key.as_str()]["cam_K"]);
        if k.len() != 9 {
            bail!("scene_camera.json: image {key} has no 3x3 cam_K");
        }
        let mut sum = Vec3::ZERO;
        for o in gt[key.as_str()].as_array().context("scene_gt: image entry")? {
            let r = floats(&o["cam_R_m2c"]);
            if r.len() == 9 {
                sum += Vec3::new(r[2], r[5], r[8]).normalize_or_zero();
            }
        }
        if sum.length() < 1e-6 {
            continue;
        }
        out.push(Truth {
            name: format!("{}/{key}", dir.display()),
            photo,
            camera: PinholeCamera::new(k[0], k[4], k[2], k[5], w, h),
            up: sum.normalize(),
        });
    }
    Ok(out)
}

fn median(mut v: Vec<f32>) -> f32 {
    if v.is_empty() {
        return f32::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Evaluates the estimator on every image of the data sets.
///
/// # Errors
/// Unreadable data sets.
pub fn evaluate(datasets: &[PathBuf]) -> anyhow::Result<GeometryReport> {
    let cfg = CameraEstimateConfig::default();
    let prior_pitch = DepthPriorConfig::default().pitch_down_deg;
    let prior_up = up_from_pitch_roll(prior_pitch, 0.0);
    let mut rows = Vec::new();
    for dir in datasets {
        let truths = if dir.join("000001-gt.json").is_file() {
            ycbv(dir)?
        } else if dir.join("scene_gt.json").is_file() {
            bop(dir)?
        } else {
            bail!("{}: not a known data set (expected 000001-gt.json or scene_gt.json)", dir.display());
        };
        for t in truths {
            let img = image::load_from_memory(&t.photo)?.to_rgb8();
            let est = estimate_camera(&crate::pipeline::scene_stages::to_rgba(&img), None, &cfg);
            let f_true = t.camera.fy;
            let f_prior = PinholeCamera::from_fov_y(DEFAULT_FOV_Y_DEG.to_radians(), img.width(), img.height()).fy;
            let (f_used, f_source) = match est.confident_focal(&cfg) {
                Some(f) => (f, "vanishing_points"),
                None => (f_prior, "assumed_fov_60"),
            };
            let ferr = |f: f32| (f / f_true - 1.0).abs();
            let up_est = est.up_in_camera.map(Vec3::from);
            let (up_used, g_source) = match est.confident_up(&cfg) {
                Some(u) => (u, "vanishing_points".to_owned()),
                None => (prior_up, format!("assumed_pitch_{}", prior_pitch.round() as i32)),
            };
            let gerr = |u: Vec3| u.angle_between(t.up).to_degrees();
            let (pt, rt) = pitch_roll_deg(t.up);
            rows.push(GeometryRow {
                image: t.name,
                focal_true_px: f_true,
                focal_estimate_px: est.focal_px,
                focal_confidence: est.focal_confidence,
                focal_used_px: f_used,
                focal_source: f_source.to_owned(),
                focal_error_estimate: est.focal_px.map(ferr),
                focal_error_used: ferr(f_used),
                focal_error_prior: ferr(f_prior),
                up_true: t.up.to_array(),
                pitch_true_deg: pt,
                roll_true_deg: rt,
                up_estimate: est.up_in_camera,
                gravity_confidence: est.gravity_confidence,
                gravity_source: g_source,
                gravity_error_estimate_deg: up_est.map(gerr),
                gravity_error_used_deg: gerr(up_used),
                gravity_error_prior_deg: gerr(prior_up),
                segments: est.segments.len(),
                vanishing_points: est.vanishing_points.len(),
            });
        }
    }
    Ok(GeometryReport {
        median_focal_error_used: median(rows.iter().map(|r| r.focal_error_used).collect()),
        median_focal_error_prior: median(rows.iter().map(|r| r.focal_error_prior).collect()),
        median_gravity_error_used_deg: median(rows.iter().map(|r| r.gravity_error_used_deg).collect()),
        median_gravity_error_prior_deg: median(rows.iter().map(|r| r.gravity_error_prior_deg).collect()),
        rows,
    })
}

/// The report as a Markdown table.
pub fn format_table(r: &GeometryReport) -> String {
    let mut s = String::from(
        "| image | focal true | estimate (conf) | used | error used / prior | pitch, roll true | gravity conf | gravity error est / used / prior |\n| --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for row in &r.rows {
        s += &format!(
            "| {} | {:.0} px | {} ({:.2}) | {:.0} px ({}) | {:.1} % / {:.1} % | {:.1}, {:.1} deg | {:.2} | {} / {:.1} / {:.1} deg |\n",
            row.image,
            row.focal_true_px,
            row.focal_estimate_px.map_or("none".to_owned(), |f| format!("{f:.0} px")),
            row.focal_confidence,
            row.focal_used_px,
            row.focal_source,
            100.0 * row.focal_error_used,
            100.0 * row.focal_error_prior,
            row.pitch_true_deg,
            row.roll_true_deg,
            row.gravity_confidence,
            row.gravity_error_estimate_deg.map_or("none".to_owned(), |e| format!("{e:.1}")),
            row.gravity_error_used_deg,
            row.gravity_error_prior_deg,
        );
    }
    s += &format!(
        "| median | | | | {:.1} % / {:.1} % | | | - / {:.1} / {:.1} deg |\n",
        100.0 * r.median_focal_error_used,
        100.0 * r.median_focal_error_prior,
        r.median_gravity_error_used_deg,
        r.median_gravity_error_prior_deg
    );
    s
}

pub fn run(args: EvalGeometryArgs) -> anyhow::Result<()> {
    let report = evaluate(&args.datasets)?;
    print!("{}", format_table(&report));
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_vec_pretty(&report)?)?;
    }
    Ok(())
}
