//! `zeroscene eval-geometry DATASET... [--json REPORT.json]`: the camera estimated from a
//! photo's lines (core `single_view::vanishing`, what the pipeline uses without depth) against
//! ground truth, RGB only, next to the old fixed prior (60 degree vertical field of view, 30
//! degrees pitch, no roll).
//!
//! Ground truth:
//! - focal length: the data set's intrinsics (`fy`);
//! - gravity on the YCB-Video frame: the normal of the table, a RANSAC plane (5 mm) fitted to
//!   the real depth outside the object labels, refit in least squares (core's
//!   `geom::plane::ransac_plane`);
//! - gravity on a BOP (LM-O) image: the mean of the annotated objects' model z-axes in the
//!   camera frame (the LINEMOD models stand on their z = 0 plane; the 8 objects' axes agree
//!   within a few degrees).
//!
//! Errors: focal `|f / f_true - 1|`; gravity, the angle between the up directions. Both for
//! the raw estimate (whatever its confidence) and for what the pipeline uses (the estimate
//! above its confidence threshold, else the prior).
//!
//! `--shapes` also runs the whole pipeline on each frame (RGB only; the YCB-Video frame also with
//! its depth) and scores each annotated object's mesh (more than 2,000 visible pixels, matched
//! to the instance whose mask overlaps its ground-truth mask most, IoU >= 0.5) against its
//! ground-truth model posed in the camera: 5,000 surface samples against the model's points,
//! F-score at 1 cm as placed (meaningful with depth), and at 5 % of the model's diameter after
//! scale alignment, as MIDI and SceneGen report: (a) the object scaled about the camera so its
//! centroid depth is the model's (the image is unchanged), (b) then similarity ICP (30 rounds);
//! Chamfer distance (mean of both directions) over the diameter after (b).

use std::path::{Path, PathBuf};

use super::eval::read_json;
use super::eval_instances::floats;
use anyhow::{bail, Context};
use glam::Vec3;
use serde::Serialize;
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::plane::ransac_plane;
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
    /// Also run the pipeline and score each object's shape against its ground-truth model.
    #[arg(long)]
    pub shapes: bool,
    /// The objects' volume for `--shapes`: `auto` (chosen per silhouette, as `generate
    /// --object-shape`) or `slab`.
    #[arg(long, default_value = "auto", value_parser = crate::input::parse_object_shape)]
    pub object_shape: crate::input::ObjectShape,
    #[command(flatten)]
    pub schedule: super::args::ScheduleArgs,
    #[command(flatten)]
    pub model_args: super::args::ModelArgs,
}

/// One object's shape scores (`--shapes`).
#[derive(Debug, Clone, Serialize)]
pub struct ShapeRow {
    pub image: String,
    pub with_depth: bool,
    pub object: String,
    pub mesh: String,
    pub mask_iou: f32,
    pub diameter_m: f32,
    pub f_1cm_placed: f32,
    /// Precision and recall of `f_1cm_placed`: the share of the mesh's samples within 1 cm of
    /// the model, and of the model's points within 1 cm of the mesh.
    #[serde(default)]
    pub precision_1cm_placed: f32,
    #[serde(default)]
    pub recall_1cm_placed: f32,
    pub f_5pct_depth_aligned: f32,
    pub f_5pct_icp: f32,
    pub chamfer_over_diameter_icp: f32,
    pub icp_scale: f32,
}

/// A ground-truth object: its visible mask and its model's points in the camera frame (m).
struct GtObject {
    name: String,
    mask: zeroscene_core::geom::image2d::Mask,
    points: Vec<Vec3>,
}

struct ShapeFrame {
    name: String,
    input: crate::pipeline::PipelineInput,
    objects: Vec<GtObject>,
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

/// The table's up direction from a depth map: the RANSAC plane of core's physics supports
/// (`inlier_m` tolerance, refit in least squares) over the background pixels, pointing to the
/// camera's side (the camera looks down at the table).
pub fn table_up(points: &[Vec3], inlier_m: f32) -> Option<Vec3> {
    let plane = ransac_plane(points, inlier_m)?;
    Some(if plane.offset > 0.0 { plane.normal } else { -plane.normal }.normalize())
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

fn rotation_rows(v: &serde_json::Value) -> Option<[f32; 9]> {
    floats(v).try_into().ok()
}

fn ycbv_shapes(dir: &Path, rgb_only: bool) -> anyhow::Result<ShapeFrame> {
    let gi = super::eval_instances::ycbv_frame(dir, rgb_only)?;
    let gt = read_json(&dir.join("000001-gt.json"))?;
    let mut objects = Vec::new();
    for o in gt["objects"].as_array().context("gt: objects")? {
        let label = o["label_value"].as_u64().context("gt: label_value")? as u32;
        let Some((_, mask)) = gi.masks.iter().find(|(id, _)| *id == label) else { continue };
        let r = rotation_rows(&o["R_cam_from_model"]).context("gt: R_cam_from_model")?;
        let t = floats(&o["t_cam_from_model_m"]);
        if t.len() != 3 {
            bail!("gt: t_cam_from_model_m is not a 3-vector");
        }
        let pose = zeroscene_core::geom::pose::Similarity::from_rotation_rows(r, Vec3::new(t[0], t[1], t[2]), 1.0);
        let text = std::fs::read_to_string(dir.join(o["model"].as_str().context("gt: model")?))?;
        let points = text
            .lines()
            .filter_map(|l| {
                let v: Vec<f32> = l.split_whitespace().filter_map(|x| x.parse().ok()).collect();
                (v.len() >= 3).then(|| pose.transform_point(Vec3::new(v[0], v[1], v[2])))
            })
            .collect();
        objects.push(GtObject { name: o["name"].as_str().unwrap_or("?").to_owned(), mask: mask.clone(), points });
    }
    Ok(ShapeFrame { name: gi.name, input: gi.input, objects })
}

fn bop_shapes(dir: &Path) -> anyhow::Result<Vec<ShapeFrame>> {
    let gt = read_json(&dir.join("scene_gt.json"))?;
    let mut out = Vec::new();
    for gi in super::eval_instances::bop_scene(dir)? {
        let key = gi.name.rsplit('/').next().unwrap_or_default().to_owned();
        let mut objects = Vec::new();
        for o in gt[key.as_str()].as_array().context("scene_gt: image entry")? {
            let id = o["obj_id"].as_u64().context("scene_gt: obj_id")? as u32;
            let Some((_, mask)) = gi.masks.iter().find(|(i, _)| *i == id) else { continue };
            let r = rotation_rows(&o["cam_R_m2c"]).context("cam_R_m2c")?;
            let t = floats(&o["cam_t_m2c"]);
            if t.len() != 3 {
                bail!("cam_t_m2c is not a 3-vector");
            }
            let pose = zeroscene_core::geom::pose::Similarity::from_rotation_rows(
                r,
                Vec3::new(t[0], t[1], t[2]) * 0.001,
                0.001,
            );
            let path = dir.join("models").join(format!("obj_{id:06}.ply"));
            let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
            let asset = zeroscene_core::formats::load_asset(
                &bytes,
                &path.to_string_lossy(),
                &zeroscene_core::formats::no_external_files,
            )?;
            let mesh = asset.merged_mesh().context("model without triangles")?;
            let points = mesh.positions.iter().map(|p| pose.transform_point(*p)).collect();
            objects.push(GtObject { name: format!("obj_{id:06}"), mask: mask.clone(), points });
        }
        out.push(ShapeFrame { name: gi.name, input: gi.input, objects });
    }
    Ok(out)
}

/// Runs the pipeline on a frame and scores each matched object's shape (module docs).
fn score_shapes(
    frame: &ShapeFrame,
    options: &crate::pipeline::PipelineOptions,
    models: &crate::models::Models,
) -> anyhow::Result<Vec<ShapeRow>> {
    use zeroscene_core::eval::metrics::{chamfer_distance, diameter, f_score, similarity_icp};
    use zeroscene_core::geom::chamfer::DistanceKind;
    let out = crate::pipeline::run_with_options(
        &frame.input,
        options,
        models,
        &crate::input::InputLimits::default(),
        &|_: crate::pipeline::Progress| {},
        &crate::pipeline::CancelToken::default(),
    )?;
    let mut rows = Vec::new();
    for gt in &frame.objects {
        if gt.mask.area() <= super::eval_instances::MIN_VISIBLE_PX || gt.points.len() < 10 {
            continue;
        }
        let best = out
            .instance_masks
            .iter()
            .map(|(id, m)| (*id, m.iou(&gt.mask)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .filter(|(_, iou)| *iou >= super::eval_instances::RECALL_IOU);
        let Some((id, iou)) = best else { continue };
        let Some(asset) = out
            .document
            .scene
            .assets
            .iter()
            .find(|a| a.kind == zeroscene_core::scene::AssetKind::Foreground && a.label == Some(id))
        else {
            continue;
        };
        let samples = zeroscene_core::geom::sampling::sample_surface(&asset.mesh, 5000, 7)?;
        let pred: Vec<Vec3> = samples.points.iter().map(|p| asset.camera_from_object.transform_point(*p)).collect();
        let d = diameter(&gt.points);
        let mean_z = |v: &[Vec3]| v.iter().map(|p| p.z).sum::<f32>() / v.len().max(1) as f32;
        let s = mean_z(&gt.points) / mean_z(&pred).max(1e-6);
        let aligned: Vec<Vec3> = pred.iter().map(|p| *p * s).collect();
        let icp = similarity_icp(&aligned, &gt.points, zeroscene_core::geom::pose::Similarity::default(), 30)?;
        let fitted: Vec<Vec3> = aligned.iter().map(|p| icp.transform_point(*p)).collect();
        let mesh = out.document.instances.iter().find(|i| i.id == id).map_or_else(
            || "?".to_owned(),
            |i| match &i.shape {
                Some(shape) => format!("{} ({shape})", i.mesh),
                None => i.mesh.clone(),
            },
        );
        let placed = f_score(&pred, &gt.points, 0.01)?;
        rows.push(ShapeRow {
            image: frame.name.clone(),
            with_depth: frame.input.depth.is_some(),
            object: gt.name.clone(),
            mesh,
            mask_iou: iou,
            diameter_m: d,
            f_1cm_placed: placed.f_score,
            precision_1cm_placed: placed.precision,
            recall_1cm_placed: placed.recall,
            f_5pct_depth_aligned: f_score(&aligned, &gt.points, 0.05 * d)?.f_score,
            f_5pct_icp: f_score(&fitted, &gt.points, 0.05 * d)?.f_score,
            chamfer_over_diameter_icp: 0.5 * chamfer_distance(&fitted, &gt.points, DistanceKind::Plain)? / d,
            icp_scale: icp.scale * s,
        });
    }
    Ok(rows)
}

/// `--shapes` on every data set: the YCB-Video frame RGB only and with depth, each BOP image.
///
/// # Errors
/// Unreadable data sets or pipeline failures.
pub fn evaluate_shapes(datasets: &[PathBuf], args: &EvalGeometryArgs) -> anyhow::Result<Vec<ShapeRow>> {
    let models = args.model_args.load()?;
    let mut options = crate::pipeline::PipelineOptions::default()
        .with_layout_schedule(args.schedule.layout_epochs, args.schedule.layout_iterations);
    options.set_object_shape(args.object_shape);
    let mut rows = Vec::new();
    for dir in datasets {
        let frames = if dir.join("000001-gt.json").is_file() {
            vec![ycbv_shapes(dir, true)?, ycbv_shapes(dir, false)?]
        } else if dir.join("scene_gt.json").is_file() {
            bop_shapes(dir)?
        } else {
            bail!("{}: not a known data set (expected 000001-gt.json or scene_gt.json)", dir.display());
        };
        for f in &frames {
            rows.extend(score_shapes(f, &options, &models)?);
        }
    }
    Ok(rows)
}

/// The shape rows as a Markdown table.
pub fn format_shapes(rows: &[ShapeRow]) -> String {
    let mut s = String::from(
        "| image | depth | object | mesh | mask IoU | F@1cm placed (P / R) | F@5%d depth-aligned | F@5%d scale+ICP | Chamfer/d ICP | scale |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for r in rows {
        s += &format!(
            "| {} | {} | {} | {} | {:.2} | {:.3} ({:.2} / {:.2}) | {:.3} | {:.3} | {:.3} | {:.2} |\n",
            r.image,
            if r.with_depth { "yes" } else { "no" },
            r.object,
            r.mesh,
            r.mask_iou,
            r.f_1cm_placed,
            r.precision_1cm_placed,
            r.recall_1cm_placed,
            r.f_5pct_depth_aligned,
            r.f_5pct_icp,
            r.chamfer_over_diameter_icp,
            r.icp_scale
        );
    }
    s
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
    let shapes = if args.shapes { Some(evaluate_shapes(&args.datasets, &args)?) } else { None };
    if let Some(rows) = &shapes {
        println!();
        print!("{}", format_shapes(rows));
    }
    if let Some(path) = &args.json {
        let mut v = serde_json::to_value(&report)?;
        if let Some(rows) = &shapes {
            v["shapes"] = serde_json::to_value(rows)?;
        }
        std::fs::write(path, serde_json::to_vec_pretty(&v)?)?;
    }
    Ok(())
}
