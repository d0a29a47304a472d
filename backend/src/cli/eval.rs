//! `zeroscene eval DATASET_DIR`: runs the layout optimisation on an evaluation data set with
//! ground truth and prints per-object and summary metrics, with the paper's loss and with the
//! visibility-aware option.
//!
//! Data sets (see `eval-data/README.md`):
//! - YCB-Video frame (`000001-gt.json`): real depth, real labels, point models in metres.
//! - LM-O (`scene_gt.json`): real RGB only; depth and labels are RENDERED from the ground-truth
//!   models and poses with the core rasteriser (flagged `depth: rendered-from-gt` in the output).
//!
//! Metrics (`zeroscene_core::eval::metrics`): ADD-S and ADD-S / diameter (diameter of the model points
//! under the GT scale), recall of ADD-S < 10 % of the diameter, centroid error (m), scale error
//! `|S/S_gt - 1|`, rotation error (deg), object and scene Chamfer distance (plain, metres, sum of
//! both mean terms) and F-score at 1 cm, and wall time per object.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use glam::Vec3;
use serde::Serialize;
use zeroscene_core::eval::metrics::{
    diameter, pose_metrics, scene_metrics, symmetric_rotation_error_deg, symmetry_rotations, PoseMetrics,
};
use zeroscene_core::eval::synthetic::{render_frame, SyntheticConfig, SyntheticModel};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::depth::{DepthImage, LabelImage};
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::raster::{render_depth, RasterObject};

use super::layout::{
    load_model, read_integer_png, run_frame, FrameInput, LayoutFileConfig, LayoutOverrides, ModelAsset,
};

/// F-score threshold (metres).
pub const F_SCORE_THRESHOLD_M: f32 = 0.01;
/// ADD-S recall threshold as a fraction of the diameter.
pub const ADDS_RECALL_FRACTION: f32 = 0.1;
/// LM-O objects with fewer rendered visible pixels are skipped.
pub const MIN_VISIBLE_PIXELS: usize = 200;

#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// A data set folder: `eval-data/ycbv` or `eval-data/lmo`.
    pub dataset_dir: PathBuf,
    /// Which configurations to run, comma-separated: `paper`, `visibility`, `user` (the users'
    /// default), `both` (paper,visibility) or `all`.
    #[arg(long, default_value = "paper,user")]
    pub mode: String,
    /// Instead of the data set's own frames, this many synthetic frames made from its models
    /// (`zeroscene_core::eval::synthetic`: a table, sensor noise, occlusion; seeds 0..N).
    #[arg(long)]
    pub synthetic: Option<u64>,
    /// Write all numbers as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Config file as for `zeroscene layout`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Also score each object after the physics-aware correction (issue 16): the objects as
    /// known models (moved, never cut) resting on the table plane fitted to the frame's
    /// unlabelled depth points, no interpenetration.
    #[arg(long)]
    pub physics: bool,
    #[command(flatten)]
    pub overrides: LayoutOverrides,
}

/// One frame with ground truth.
struct EvalFrame {
    id: String,
    depth_source: &'static str,
    frame: FrameInput,
    gt: Vec<Similarity>,
}

#[derive(Debug, Clone, Serialize)]
pub struct ObjectEval {
    pub frame: String,
    pub label: u32,
    pub name: String,
    pub metrics: PoseMetrics,
    pub scale: f32,
    /// Translation error: distance between the posed model centroids (mm).
    pub translation_error_mm: f32,
    /// Rotation error up to the model's geometric symmetries (degrees;
    /// `metrics::symmetry_rotations` at 4 % of the diameter: scanned models are not exactly symmetric).
    pub rotation_error_sym_deg: f32,
    pub symmetries: usize,
    pub seconds: f64,
    /// After the physics-aware correction (`--physics`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub settled: Option<SettledEval>,
}

/// An object after the physics-aware correction.
#[derive(Debug, Clone, Serialize)]
pub struct SettledEval {
    pub add_s_over_diameter: f32,
    pub translation_error_mm: f32,
    /// How far the correction moved it (mm).
    pub moved_mm: f32,
    pub rests_on: Option<String>,
    pub before: zeroscene_core::physics::ContactMetrics,
    pub after: zeroscene_core::physics::ContactMetrics,
}

#[derive(Debug, Clone, Serialize)]
pub struct RunEval {
    pub mode: String,
    pub depth_source: String,
    pub objects: Vec<ObjectEval>,
    pub mean_add_s_over_diameter: f32,
    pub adds_recall: f32,
    pub mean_centroid_error_m: f32,
    pub mean_scale_error: f32,
    pub max_centroid_error_m: f32,
    pub mean_rotation_error_sym_deg: f32,
    pub scene_chamfer_m: f32,
    pub scene_f_score: f32,
    pub total_seconds: f64,
    /// Mean ADD-S / diameter after the physics-aware correction (`--physics`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub settled_mean_add_s_over_diameter: Option<f32>,
}

/// The table under a frame's objects: the largest plane (RANSAC, 1 cm) of its unlabelled depth
/// points (every 4th pixel), as a background quad over their extent, or `None` without one.
fn table_asset(frame: &FrameInput) -> Option<zeroscene_core::scene::Asset> {
    let (w, h) = (frame.depth.width, frame.depth.height);
    let mut pts = Vec::new();
    for y in (0..h).step_by(4) {
        for x in (0..w).step_by(4) {
            let k = (y * w + x) as usize;
            let z = frame.depth.depth_m[k];
            if z > 0.0 && frame.labels.labels.get(k) == Some(&0) {
                pts.push(frame.camera.unproject(glam::Vec2::new(x as f32, y as f32), z));
            }
        }
    }
    if pts.len() < 500 {
        return None;
    }
    let plane = zeroscene_core::geom::plane::ransac_plane(&pts, 0.01)?;
    let inliers: Vec<Vec3> = pts.into_iter().filter(|p| plane.signed_distance(*p).abs() <= 0.01).collect();
    if inliers.len() < 300 {
        return None;
    }
    let n = plane.normal;
    let (u, v) = (n.any_orthonormal_vector(), n.cross(n.any_orthonormal_vector()));
    let on = |p: Vec3| p - n * plane.signed_distance(p);
    let (mut lo, mut hi) = (glam::Vec2::splat(f32::INFINITY), glam::Vec2::splat(f32::NEG_INFINITY));
    for p in &inliers {
        let q = glam::Vec2::new(u.dot(*p), v.dot(*p));
        lo = lo.min(q);
        hi = hi.max(q);
    }
    let origin = on(Vec3::ZERO);
    let corner = |a: f32, b: f32| on(origin + u * a + v * b);
    let mesh = zeroscene_core::geom::mesh::Mesh {
        positions: vec![corner(lo.x, lo.y), corner(hi.x, lo.y), corner(hi.x, hi.y), corner(lo.x, hi.y)],
        indices: vec![0, 1, 2, 0, 2, 3],
        ..Default::default()
    };
    Some(zeroscene_core::scene::Asset {
        id: "plane-0".into(),
        name: "background_table_0".into(),
        kind: zeroscene_core::scene::AssetKind::Background,
        label: None,
        mesh,
        camera_from_object: Similarity::IDENTITY,
    })
}

/// The frame's objects at their layout poses on the frame's table, settled as known models;
/// per object its new pose and its report.
fn settle_frame(
    frame: &FrameInput,
    poses: &[Similarity],
) -> Vec<(Similarity, zeroscene_core::physics::settle::BodyReport)> {
    use zeroscene_core::physics::{settle, Provenance, SettleConfig};
    use zeroscene_core::scene::{Asset, AssetKind, Scene};
    let mut scene = Scene { camera: Some(frame.camera), assets: table_asset(frame).into_iter().collect() };
    for (k, (asset, pose)) in frame.assets.iter().zip(poses).enumerate() {
        let mesh = zeroscene_core::geom::mesh::Mesh { positions: asset.points.points.clone(), ..Default::default() };
        scene.assets.push(Asset {
            id: format!("object-{k}"),
            name: asset.name.clone(),
            kind: AssetKind::Foreground,
            label: Some(asset.label),
            mesh,
            camera_from_object: *pose,
        });
    }
    let report = settle(&mut scene, &|_| Provenance::Model, None, &SettleConfig::default());
    (0..frame.assets.len())
        .filter_map(|k| {
            let id = format!("object-{k}");
            let a = scene.assets.iter().find(|a| a.id == id)?;
            let b = report.bodies.iter().find(|b| b.id == id)?;
            Some((a.camera_from_object, b.clone()))
        })
        .collect()
}

fn mat3_rows(v: &serde_json::Value) -> Option<[f32; 9]> {
    let flat: Vec<f32> = match v.as_array()? {
        rows if rows.first().is_some_and(|r| r.is_array()) => rows
            .iter()
            .flat_map(|r| r.as_array().into_iter().flatten())
            .filter_map(|x| x.as_f64())
            .map(|x| x as f32)
            .collect(),
        flat => flat.iter().filter_map(|x| x.as_f64()).map(|x| x as f32).collect(),
    };
    flat.try_into().ok()
}

fn vec3(v: &serde_json::Value) -> Option<Vec3> {
    let a: Vec<f32> = v.as_array()?.iter().filter_map(|x| x.as_f64()).map(|x| x as f32).collect();
    (a.len() == 3).then(|| Vec3::new(a[0], a[1], a[2]))
}

pub(super) fn read_json(path: &Path) -> anyhow::Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

fn load_ycbv(dir: &Path, cfg: &LayoutFileConfig) -> anyhow::Result<Vec<EvalFrame>> {
    let gt = read_json(&dir.join("000001-gt.json"))?;
    let k = mat3_rows(&gt["camera"]["K"]).context("gt: camera.K")?;
    let (w, h) =
        (gt["camera"]["width"].as_u64().unwrap_or(640) as u32, gt["camera"]["height"].as_u64().unwrap_or(480) as u32);
    let camera = PinholeCamera::new(k[0], k[4], k[2], k[5], w, h);
    let mpu = gt["depth"]["meters_per_unit"].as_f64().context("gt: depth.meters_per_unit")? as f32;
    let depth_file = gt["depth"]["file"].as_str().unwrap_or("000001-depth.png");
    let label_file = gt["label"]["file"].as_str().unwrap_or("000001-label.png");
    let (dw, dh, draw) = read_integer_png(&dir.join(depth_file))?;
    let (lw, lh, labels) = read_integer_png(&dir.join(label_file))?;
    if (dw, dh) != (w, h) || (lw, lh) != (w, h) {
        bail!("ycbv: image sizes do not match the camera");
    }
    let depth = DepthImage { width: w, height: h, depth_m: draw.iter().map(|&d| d as f32 * mpu).collect() };
    let mut assets = Vec::new();
    let mut poses = Vec::new();
    for o in gt["objects"].as_array().context("gt: objects")? {
        let label = o["label_value"].as_u64().context("gt: label_value")? as u32;
        let model = o["model"].as_str().context("gt: model")?;
        let mut a = load_model(label, &dir.join(model), cfg.layout.model_points, cfg.layout.seed)?;
        a.name = o["name"].as_str().unwrap_or(&a.name).to_owned();
        let r = mat3_rows(&o["R_cam_from_model"]).context("gt: R_cam_from_model")?;
        let t = vec3(&o["t_cam_from_model_m"]).context("gt: t_cam_from_model_m")?;
        poses.push(Similarity::from_rotation_rows(r, t, 1.0));
        assets.push(a);
    }
    Ok(vec![EvalFrame {
        id: "ycbv/000001".to_owned(),
        depth_source: "real",
        frame: FrameInput { camera, depth, labels: LabelImage { width: w, height: h, labels }, assets },
        gt: poses,
    }])
}

fn load_lmo(dir: &Path, cfg: &LayoutFileConfig) -> anyhow::Result<Vec<EvalFrame>> {
    let scene_gt = read_json(&dir.join("scene_gt.json"))?;
    let scene_cam = read_json(&dir.join("scene_camera.json"))?;
    let mut ids: Vec<String> = scene_gt.as_object().context("scene_gt.json: object")?.keys().cloned().collect();
    ids.sort_by_key(|k| k.parse::<u64>().unwrap_or(u64::MAX));
    let mut frames = Vec::new();
    let mut cache: Vec<(u32, ModelAsset)> = Vec::new();
    for id in ids {
        let k = mat3_rows(&scene_cam[&id]["cam_K"]).with_context(|| format!("scene_camera.json: {id}.cam_K"))?;
        let rgb_path = dir.join("rgb").join(format!("{:06}.png", id.parse::<u64>().unwrap_or(0)));
        let (w, h) = image::image_dimensions(&rgb_path).with_context(|| format!("reading {}", rgb_path.display()))?;
        let camera = PinholeCamera::new(k[0], k[4], k[2], k[5], w, h);
        let mut assets = Vec::new();
        let mut poses = Vec::new();
        for o in scene_gt[&id].as_array().context("scene_gt.json: list")? {
            let obj_id = o["obj_id"].as_u64().context("obj_id")? as u32;
            if !cache.iter().any(|(i, _)| *i == obj_id) {
                let path = dir.join("models").join(format!("obj_{obj_id:06}.ply"));
                let mut a = load_model(obj_id, &path, cfg.layout.model_points, cfg.layout.seed)?;
                a.name = format!("obj_{obj_id:06}");
                cache.push((obj_id, a));
            }
            let asset = cache.iter().find(|(i, _)| *i == obj_id).map(|(_, a)| a.clone()).context("model cache")?;
            let r = mat3_rows(&o["cam_R_m2c"]).context("cam_R_m2c")?;
            let t = vec3(&o["cam_t_m2c"]).context("cam_t_m2c")? * 0.001;
            // Models are in millimetres: camera metres = R * (0.001 p) + t.
            poses.push(Similarity::from_rotation_rows(r, t, 0.001));
            assets.push(asset);
        }
        let objects: Vec<RasterObject<'_>> = assets
            .iter()
            .zip(&poses)
            .filter_map(|(a, p)| {
                a.mesh.as_ref().map(|m| RasterObject { mesh: m, camera_from_object: *p, label: a.label })
            })
            .collect();
        let rendered = render_depth(&camera, &objects);
        // Keep objects that are visible enough.
        let mut keep_assets = Vec::new();
        let mut keep_poses = Vec::new();
        for (a, p) in assets.into_iter().zip(poses) {
            let px = rendered.labels.labels.iter().filter(|&&l| l == a.label).count();
            if px >= MIN_VISIBLE_PIXELS {
                keep_assets.push(a);
                keep_poses.push(p);
            } else {
                eprintln!("[eval] lmo/{id}: skipping {} ({px} visible pixels)", a.name);
            }
        }
        frames.push(EvalFrame {
            id: format!("lmo/{id}"),
            depth_source: "rendered-from-gt",
            frame: FrameInput { camera, depth: rendered.depth, labels: rendered.labels, assets: keep_assets },
            gt: keep_poses,
        });
    }
    Ok(frames)
}

/// `n` synthetic frames (seeds 0..n) made from the data set's models: three per frame, taken
/// in turn from the distinct models of `frames`.
fn synthetic_frames(frames: &[EvalFrame], n: u64) -> anyhow::Result<Vec<EvalFrame>> {
    let mut models: Vec<ModelAsset> = Vec::new();
    let mut units: Vec<f32> = Vec::new();
    for f in frames {
        for (a, gt) in f.frame.assets.iter().zip(&f.gt) {
            if !models.iter().any(|m| m.name == a.name) {
                models.push(a.clone());
                units.push(gt.scale);
            }
        }
    }
    if models.is_empty() {
        bail!("--synthetic: the data set has no models");
    }
    let config = SyntheticConfig::default();
    let per_frame = models.len().min(3);
    let mut out = Vec::new();
    for seed in 0..n {
        let first = (seed as usize * per_frame) % models.len();
        let pick: Vec<usize> = (0..per_frame).map(|k| (first + k) % models.len()).collect();
        let synth: Vec<SyntheticModel> = pick
            .iter()
            .map(|&i| SyntheticModel {
                name: models[i].name.clone(),
                points: models[i].points.points.clone(),
                mesh: models[i].mesh.clone(),
                units_to_m: units[i],
            })
            .collect();
        let f = render_frame(&synth, &config, seed);
        let mut assets = Vec::new();
        let mut gt = Vec::new();
        for (k, &i) in pick.iter().enumerate() {
            if f.visible_pixels[k] < MIN_VISIBLE_PIXELS {
                eprintln!(
                    "[eval] synthetic/{seed}: skipping {} ({} visible pixels)",
                    models[i].name, f.visible_pixels[k]
                );
                continue;
            }
            let mut a = models[i].clone();
            a.label = k as u32 + 1;
            assets.push(a);
            gt.push(f.ground_truth[k]);
        }
        out.push(EvalFrame {
            id: format!("synthetic/{seed}"),
            depth_source: "synthetic",
            frame: FrameInput { camera: f.camera, depth: f.depth, labels: f.labels, assets },
            gt,
        });
    }
    Ok(out)
}

fn evaluate(frames: &[EvalFrame], cfg: &LayoutFileConfig, mode: &str, physics: bool) -> anyhow::Result<RunEval> {
    let mut objects = Vec::new();
    let mut scene_parts: Vec<(Vec<Vec3>, Similarity, Similarity)> = Vec::new();
    let mut total_seconds = 0.0;
    let mut symmetry_cache: Vec<(String, Vec<glam::Quat>)> = Vec::new();
    for f in frames {
        let outcomes = run_frame(&f.frame, cfg, true)?;
        let settled = if physics {
            let poses: Vec<Similarity> = outcomes.iter().map(|o| o.result.camera_from_object).collect();
            settle_frame(&f.frame, &poses)
        } else {
            Vec::new()
        };
        for (k, ((o, asset), gt)) in outcomes.iter().zip(&f.frame.assets).zip(&f.gt).enumerate() {
            let m = pose_metrics(&asset.points.points, &o.result.camera_from_object, gt, F_SCORE_THRESHOLD_M)?;
            let settled = match settled.get(k) {
                Some((pose, body)) => {
                    let sm = pose_metrics(&asset.points.points, pose, gt, F_SCORE_THRESHOLD_M)?;
                    Some(SettledEval {
                        add_s_over_diameter: sm.add_s_over_diameter,
                        translation_error_mm: sm.centroid_error * 1000.0,
                        moved_mm: body.moved_m * 1000.0,
                        rests_on: body.rests_on.clone(),
                        before: body.before,
                        after: body.after,
                    })
                }
                None => None,
            };
            if !symmetry_cache.iter().any(|(n, _)| *n == asset.name) {
                let d = diameter(&asset.points.points);
                symmetry_cache.push((asset.name.clone(), symmetry_rotations(&asset.points.points, 0.04 * d)));
            }
            let sym =
                symmetry_cache.iter().find(|(n, _)| *n == asset.name).map(|(_, s)| s.as_slice()).unwrap_or_default();
            total_seconds += o.seconds;
            objects.push(ObjectEval {
                frame: f.id.clone(),
                label: o.label,
                name: o.name.clone(),
                metrics: m,
                scale: o.result.camera_from_object.scale,
                translation_error_mm: m.centroid_error * 1000.0,
                rotation_error_sym_deg: symmetric_rotation_error_deg(
                    o.result.camera_from_object.rotation,
                    gt.rotation,
                    sym,
                ),
                symmetries: sym.len(),
                seconds: o.seconds,
                settled,
            });
            scene_parts.push((asset.points.points.clone(), o.result.camera_from_object, *gt));
        }
    }
    let n = objects.len().max(1) as f32;
    let parts: Vec<(&[Vec3], Similarity, Similarity)> =
        scene_parts.iter().map(|(p, a, b)| (p.as_slice(), *a, *b)).collect();
    let (scene_cd, scene_f) = scene_metrics(&parts, F_SCORE_THRESHOLD_M)?;
    let depth_source = frames.first().map_or("none", |f| f.depth_source).to_owned();
    Ok(RunEval {
        mode: mode.to_owned(),
        depth_source,
        mean_add_s_over_diameter: objects.iter().map(|o| o.metrics.add_s_over_diameter).sum::<f32>() / n,
        adds_recall: objects.iter().filter(|o| o.metrics.add_s_over_diameter < ADDS_RECALL_FRACTION).count() as f32 / n,
        mean_centroid_error_m: objects.iter().map(|o| o.metrics.centroid_error).sum::<f32>() / n,
        mean_scale_error: objects.iter().map(|o| o.metrics.scale_error).sum::<f32>() / n,
        max_centroid_error_m: objects.iter().map(|o| o.metrics.centroid_error).fold(0.0, f32::max),
        mean_rotation_error_sym_deg: objects.iter().map(|o| o.rotation_error_sym_deg).sum::<f32>() / n,
        scene_chamfer_m: scene_cd,
        scene_f_score: scene_f.f_score,
        total_seconds,
        settled_mean_add_s_over_diameter: physics
            .then(|| objects.iter().filter_map(|o| o.settled.as_ref().map(|s| s.add_s_over_diameter)).sum::<f32>() / n),
        objects,
    })
}

fn print_run(r: &RunEval) {
    println!("== mode: {} (depth: {}) ==", r.mode, r.depth_source);
    println!(
        "{:<14} {:<22} {:>8} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7}",
        "frame", "object", "ADD-S mm", "ADD-S/d", "centr mm", "scale", "s.err", "rot deg", "rot sym", "F@1cm", "time s"
    );
    for o in &r.objects {
        let m = &o.metrics;
        println!(
            "{:<14} {:<22} {:>8.2} {:>8.2}% {:>9.2} {:>8.4} {:>7.2}% {:>8.2} {:>8.2} {:>7.3} {:>7.1}",
            o.frame,
            o.name,
            m.add_s * 1000.0,
            m.add_s_over_diameter * 100.0,
            o.translation_error_mm,
            o.scale,
            m.scale_error * 100.0,
            m.rotation_error_deg,
            o.rotation_error_sym_deg,
            m.f_score.f_score,
            o.seconds
        );
    }
    println!(
        "summary: mean ADD-S/d {:.2}%, ADD-S<10%d recall {:.1}%, mean centroid err {:.2} mm (max {:.2}), mean scale err {:.2}%, mean rot err (sym) {:.1} deg, scene CD {:.2} mm, scene F@1cm {:.3}, total {:.1} s",
        r.mean_add_s_over_diameter * 100.0,
        r.adds_recall * 100.0,
        r.mean_centroid_error_m * 1000.0,
        r.max_centroid_error_m * 1000.0,
        r.mean_scale_error * 100.0,
        r.mean_rotation_error_sym_deg,
        r.scene_chamfer_m * 1000.0,
        r.scene_f_score,
        r.total_seconds
    );
    if let Some(mean) = r.settled_mean_add_s_over_diameter {
        println!("after the physics-aware correction:");
        for o in &r.objects {
            let Some(s) = &o.settled else { continue };
            println!(
                "  {:<22} ADD-S/d {:>6.2}% (was {:.2}%), centroid {:>6.2} mm, moved {:>6.2} mm, on {:<20} gap {:.1} -> {:.1} mm, penetration {:.1} -> {:.1} mm, overlap {:.1} -> {:.1} mm",
                o.name,
                s.add_s_over_diameter * 100.0,
                o.metrics.add_s_over_diameter * 100.0,
                s.translation_error_mm,
                s.moved_mm,
                s.rests_on.as_deref().unwrap_or("nothing"),
                s.before.floating_gap_m * 1e3,
                s.after.floating_gap_m * 1e3,
                s.before.support_penetration_m * 1e3,
                s.after.support_penetration_m * 1e3,
                s.before.max_pair_penetration_m * 1e3,
                s.after.max_pair_penetration_m * 1e3,
            );
        }
        println!(
            "summary after the correction: mean ADD-S/d {:.2}% (was {:.2}%)",
            mean * 100.0,
            r.mean_add_s_over_diameter * 100.0
        );
    }
}

/// `--mode`: a comma-separated list of `paper` (the paper's configuration), `visibility` (the
/// paper's plus the visibility-aware half), `user` (the users' default: the paper's plus the
/// unbiased refinement, issue 19); `both` = `paper,visibility`, `all` = all three.
/// Returns (name, visibility-aware, refinement).
fn parse_modes(s: &str) -> anyhow::Result<Vec<(&'static str, bool, bool)>> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim) {
        let add: &[(&'static str, bool, bool)] = match part {
            "paper" => &[("paper", false, false)],
            "visibility" => &[("visibility-aware", true, false)],
            "user" => &[("user-default", false, true)],
            "both" => &[("paper", false, false), ("visibility-aware", true, false)],
            "all" => &[("paper", false, false), ("visibility-aware", true, false), ("user-default", false, true)],
            other => bail!("--mode {other:?}: expected paper, visibility, user, both or all (comma-separated)"),
        };
        for m in add {
            if !out.contains(m) {
                out.push(*m);
            }
        }
    }
    Ok(out)
}

/// # Errors
/// Unknown or malformed data sets, optimiser failures.
pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let mut cfg = match &args.config {
        Some(p) => LayoutFileConfig::load(p)?,
        None => LayoutFileConfig::default(),
    };
    cfg.apply(&args.overrides);
    let dir = &args.dataset_dir;
    let frames = if dir.join("000001-gt.json").is_file() {
        load_ycbv(dir, &cfg)?
    } else if dir.join("scene_gt.json").is_file() {
        eprintln!("[eval] LM-O has no depth maps: depth and labels are rendered from the GT models and poses");
        load_lmo(dir, &cfg)?
    } else {
        bail!("{}: not a known data set (expected 000001-gt.json or scene_gt.json)", dir.display());
    };
    let frames = match args.synthetic {
        Some(n) => synthetic_frames(&frames, n)?,
        None => frames,
    };
    let modes = parse_modes(&args.mode)?;
    println!(
        "schedule: {} epochs x {} iterations (2D from {}), {} model / {} target points",
        cfg.layout.epochs,
        cfg.layout.iterations_per_epoch,
        cfg.layout.start_2d_iteration,
        cfg.layout.model_points,
        cfg.layout.target_points
    );
    let mut runs = Vec::new();
    for (name, vis, refine) in modes {
        let mut c = cfg.clone();
        c.layout.visibility.enabled = vis || args.overrides.visibility_aware && name != "paper";
        c.layout.refine.enabled = refine && !args.overrides.paper;
        eprintln!("[eval] running {name} ...");
        let r = evaluate(&frames, &c, name, args.physics)?;
        print_run(&r);
        runs.push(r);
    }
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_vec_pretty(&runs)?).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}
