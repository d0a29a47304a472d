//! `zeroscene eval-pipeline DATASET`: the whole photo -> scene pipeline on a data set frame with
//! ground truth, given only the photo, the depth and the intrinsics (no labels), and scored:
//!
//! - instance recall: a ground-truth object is found when some instance's visible mask has
//!   IoU >= [`RECALL_IOU`] with its label mask;
//! - object level: for each found object, its generated asset (surface samples posed by the
//!   pipeline) against the ground-truth model points posed by the GT pose: Chamfer distance
//!   (plain, not squared, metres; mean of both directions, core `metrics`) and F-score at
//!   [`F_THRESHOLD_M`];
//! - scene level: the union of every foreground asset against the union of the GT objects;
//! - time per stage (from the scene document).
//!
//! Only the YCB-Video frame layout (`000001-gt.json`) is supported: it is the one data set here
//! with real depth.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use glam::Vec3;
use serde::Serialize;
use zeroscene_core::eval::metrics::{chamfer_distance, f_score};
use zeroscene_core::geom::chamfer::DistanceKind;
use zeroscene_core::geom::image2d::Mask;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::sampling::sample_surface;
use zeroscene_core::scene::AssetKind;

use crate::input::{InputLimits, Intrinsics};
use crate::pipeline::{self, CancelToken, PipelineInput, PipelineOptions, Progress};

/// IoU at which a ground-truth object counts as recalled.
pub const RECALL_IOU: f32 = 0.5;
/// F-score distance threshold (metres).
pub const F_THRESHOLD_M: f32 = 0.01;
/// Surface samples per generated asset.
pub const ASSET_SAMPLES: usize = 4096;

#[derive(Debug, Clone, clap::Args)]
pub struct EvalPipelineArgs {
    /// The data set folder (`eval-data/ycbv`).
    pub dataset: PathBuf,
    #[command(flatten)]
    pub schedule: super::args::ScheduleArgs,
    #[command(flatten)]
    pub model_args: super::args::ModelArgs,
    /// Write the report as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Clone, Serialize)]
pub struct ObjectScore {
    pub name: String,
    pub gt_label: u32,
    /// Best IoU of any instance with the object's label mask.
    pub best_iou: f32,
    pub instance: Option<u32>,
    /// Chamfer (plain, metres) and F-score at [`F_THRESHOLD_M`]; `None` when not found or the
    /// instance got no asset.
    pub chamfer_m: Option<f32>,
    pub f_score: Option<f32>,
}

#[derive(Debug, Clone, Serialize)]
pub struct PipelineEval {
    pub frame: String,
    pub f_threshold_m: f32,
    pub instances_found: usize,
    pub instance_recall: f32,
    pub objects: Vec<ObjectScore>,
    pub scene_chamfer_m: Option<f32>,
    pub scene_f_score: Option<f32>,
    /// (stage, status, implementation, milliseconds).
    pub stages: Vec<(String, String, String, u64)>,
    pub total_ms: u64,
}

fn mat3_rows(v: &serde_json::Value) -> Option<[f32; 9]> {
    let rows = v.as_array()?;
    let flat: Vec<f32> = if rows.len() == 3 && rows.iter().all(|r| r.is_array()) {
        rows.iter()
            .flat_map(|r| r.as_array().into_iter().flatten())
            .filter_map(|x| x.as_f64())
            .map(|x| x as f32)
            .collect()
    } else {
        rows.iter().filter_map(|x| x.as_f64()).map(|x| x as f32).collect()
    };
    flat.try_into().ok()
}

fn read_xyz(path: &Path) -> anyhow::Result<Vec<Vec3>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut pts = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let v: Vec<f32> = line
            .split_whitespace()
            .take(3)
            .map(str::parse)
            .collect::<Result<_, _>>()
            .with_context(|| format!("{}:{}", path.display(), n + 1))?;
        if v.len() == 3 {
            pts.push(Vec3::new(v[0], v[1], v[2]));
        }
    }
    Ok(pts)
}

/// Runs and scores the pipeline on a YCB-Video-style frame.
///
/// # Errors
/// Missing or malformed data set files, or a pipeline failure.
pub fn evaluate(
    dir: &Path,
    options: &PipelineOptions,
    models: &crate::models::Models,
    sink: &dyn pipeline::ProgressSink,
) -> anyhow::Result<PipelineEval> {
    let gt_path = dir.join("000001-gt.json");
    if !gt_path.is_file() {
        bail!("{}: expected 000001-gt.json (YCB-Video frame)", dir.display());
    }
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&gt_path)?).context("parsing 000001-gt.json")?;
    let k = mat3_rows(&gt["camera"]["K"]).context("gt: camera.K")?;
    let mpu = gt["depth"]["meters_per_unit"].as_f64().context("gt: depth.meters_per_unit")? as f32;
    let color = gt["color"].as_str().unwrap_or("000001-color.png");
    let depth_file = gt["depth"]["file"].as_str().unwrap_or("000001-depth.png");
    let label_file = gt["label"]["file"].as_str().unwrap_or("000001-label.png");
    let input = PipelineInput {
        photo: std::fs::read(dir.join(color)).context("reading the photo")?,
        depth: Some(std::fs::read(dir.join(depth_file)).context("reading the depth")?),
        depth_scale: Some(mpu),
        intrinsics: Some(Intrinsics { fx: k[0], fy: k[4], cx: k[2], cy: k[5] }),
        known_length: None,
    };
    let started = std::time::Instant::now();
    let out =
        pipeline::run_with_options(&input, options, models, &InputLimits::default(), sink, &CancelToken::default())?;
    let total_ms = started.elapsed().as_millis() as u64;
    let (lw, lh, labels) = super::layout::read_integer_png(&dir.join(label_file))?;
    if (lw, lh) != (out.document.width, out.document.height) {
        bail!("label image is {lw}x{lh}, the photo {}x{}", out.document.width, out.document.height);
    }
    let assets = &out.document.scene.assets;
    let sample = |a: &zeroscene_core::scene::Asset| -> anyhow::Result<Vec<Vec3>> {
        let s = sample_surface(&a.mesh, ASSET_SAMPLES, 0).map_err(|e| anyhow::anyhow!("sampling {}: {e}", a.id))?;
        Ok(s.points.iter().map(|&p| a.camera_from_object.transform_point(p)).collect())
    };
    let mut objects = Vec::new();
    let mut scene_gt = Vec::new();
    for o in gt["objects"].as_array().context("gt: objects")? {
        let label = o["label_value"].as_u64().context("gt: label_value")? as u32;
        let name = o["name"].as_str().unwrap_or("object").to_owned();
        let model = o["model"].as_str().context("gt: model")?;
        let r = mat3_rows(&o["R_cam_from_model"]).context("gt: R_cam_from_model")?;
        let t = o["t_cam_from_model_m"].as_array().context("gt: t_cam_from_model_m")?;
        let t = Vec3::new(
            t[0].as_f64().unwrap_or(0.0) as f32,
            t[1].as_f64().unwrap_or(0.0) as f32,
            t[2].as_f64().unwrap_or(0.0) as f32,
        );
        let pose = Similarity::from_rotation_rows(r, t, 1.0);
        let gt_pts: Vec<Vec3> = read_xyz(&dir.join(model))?.into_iter().map(|p| pose.transform_point(p)).collect();
        scene_gt.extend_from_slice(&gt_pts);
        let gt_mask = Mask { width: lw, height: lh, data: labels.iter().map(|&l| l == label).collect() };
        let best = out.instance_masks.iter().map(|(id, m)| (*id, m.iou(&gt_mask))).max_by(|a, b| a.1.total_cmp(&b.1));
        let (instance, best_iou) = best.map_or((None, 0.0), |(id, iou)| (Some(id), iou));
        let asset = instance
            .filter(|_| best_iou >= RECALL_IOU)
            .and_then(|id| assets.iter().find(|a| a.label == Some(id) && a.kind == AssetKind::Foreground));
        let (chamfer_m, f) = match asset {
            Some(a) => {
                let pred = sample(a)?;
                (
                    Some(chamfer_distance(&pred, &gt_pts, DistanceKind::Plain)?),
                    Some(f_score(&pred, &gt_pts, F_THRESHOLD_M)?.f_score),
                )
            }
            None => (None, None),
        };
        objects.push(ObjectScore { name, gt_label: label, best_iou, instance, chamfer_m, f_score: f });
    }
    let mut scene_pred = Vec::new();
    for a in assets.iter().filter(|a| a.kind == AssetKind::Foreground) {
        scene_pred.extend(sample(a)?);
    }
    let (scene_chamfer_m, scene_f_score) = if scene_pred.is_empty() || scene_gt.is_empty() {
        (None, None)
    } else {
        (
            Some(chamfer_distance(&scene_pred, &scene_gt, DistanceKind::Plain)?),
            Some(f_score(&scene_pred, &scene_gt, F_THRESHOLD_M)?.f_score),
        )
    };
    let found = objects.iter().filter(|o| o.best_iou >= RECALL_IOU).count();
    Ok(PipelineEval {
        frame: dir.display().to_string(),
        f_threshold_m: F_THRESHOLD_M,
        instances_found: out.instance_masks.len(),
        instance_recall: found as f32 / objects.len().max(1) as f32,
        objects,
        scene_chamfer_m,
        scene_f_score,
        stages: out
            .document
            .stages
            .iter()
            .map(|s| {
                (
                    s.stage.name().to_owned(),
                    format!("{:?}", s.status),
                    s.implementation.clone().unwrap_or_default(),
                    s.duration_ms,
                )
            })
            .collect(),
        total_ms,
    })
}

/// # Errors
/// See [`evaluate`].
pub fn run(args: EvalPipelineArgs) -> anyhow::Result<()> {
    let models = args.model_args.load()?;
    let gen = super::generate::GenerateArgs {
        photo: PathBuf::new(),
        input: super::args::PhotoInputArgs::default(),
        output: PathBuf::new(),
        schedule: args.schedule,
        meshes: Vec::new(),
        device: "cpu".to_owned(),
        paper: false,
        model_args: super::args::ModelArgs::default(),
    };
    let options = super::generate::options_from_args(&gen)?;
    let quiet = |_p: Progress| {};
    let r = evaluate(&args.dataset, &options, &models, &quiet)?;
    println!(
        "frame {}  (F-score threshold {} m; Chamfer = plain distance, mean of both directions, metres)",
        r.frame, r.f_threshold_m
    );
    println!("instances found: {}, instance recall (IoU >= {RECALL_IOU}): {:.2}", r.instances_found, r.instance_recall);
    for o in &r.objects {
        let f = |v: Option<f32>| v.map_or("-".to_owned(), |x| format!("{x:.4}"));
        println!("  {:<20} best IoU {:.3}  chamfer {} m  F@1cm {}", o.name, o.best_iou, f(o.chamfer_m), f(o.f_score));
    }
    let f = |v: Option<f32>| v.map_or("-".to_owned(), |x| format!("{x:.4}"));
    println!("scene: chamfer {} m  F@1cm {}", f(r.scene_chamfer_m), f(r.scene_f_score));
    for (stage, status, imp, ms) in &r.stages {
        println!("  {stage:<12} {status:<12} {ms:>8} ms  {imp}");
    }
    println!("total {} ms", r.total_ms);
    if let Some(p) = &args.json {
        crate::jobs::store::write_atomic(p, serde_json::to_string_pretty(&r)?.as_bytes())?;
    }
    Ok(())
}
