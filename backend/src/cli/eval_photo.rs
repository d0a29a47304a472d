//! `zeroscene eval-photo PHOTO... --out REPORT.json`: photo fidelity of the scene the pipeline
//! makes (or of a given `--glb`), measured by core's [`zeroscene_core::eval::fidelity`]: the scene
//! rendered from its input camera with unlit base colour against the photo (PSNR, SSIM,
//! coverage), per-instance silhouette IoU and centroid offset, empty pixels of orbited views
//! (yaw -30, -15, +15, +30 degrees, pitch +15), and a contact sheet PNG per photo
//! (`<report stem>-<photo stem>.png` beside the report, or in `--sheets DIR`): photo, input
//! view, |difference|, asset ids (false colour), then the five orbits; empty pixels are magenta (in the orbits: inside the
//! input-view region; outside it they are dark grey). A one-row summary (photo, input view,
//! orbits at -30 and +30 degrees) goes beside it as `...-summary.png`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde::Serialize;
use zeroscene_core::eval::fidelity::{evaluate, FidelityConfig, FidelityReport};
use zeroscene_core::geom::image2d::Mask;

use crate::input::{self, InputLimits};
use crate::pipeline::{self, CancelToken, PipelineInput, PipelineOptions, Progress};

#[derive(Debug, Clone, clap::Args)]
pub struct EvalPhotoArgs {
    /// Photos (PNG or JPEG). With `--depth`, `--intrinsics` or `--glb`, exactly one.
    #[arg(required = true)]
    pub photos: Vec<PathBuf>,
    #[command(flatten)]
    pub input: super::args::PhotoInputArgs,
    /// Score this scene instead of generating one (instances are then not scored: the GLB
    /// carries no masks).
    #[arg(long)]
    pub glb: Option<PathBuf>,
    /// The JSON report.
    #[arg(long)]
    pub out: PathBuf,
    /// Folder for the contact sheets (default: beside the report).
    #[arg(long)]
    pub sheets: Option<PathBuf>,
    /// Also write the generated scene GLB beside each contact sheet, with its scene document
    /// (`<sheet>.json`, which `eval-physics` reads for which meshes are generated).
    #[arg(long)]
    pub keep_glb: bool,
    #[command(flatten)]
    pub schedule: super::args::ScheduleArgs,
    #[command(flatten)]
    pub model_args: super::args::ModelArgs,
}

/// One photo's result.
#[derive(Debug, Clone, Serialize)]
pub struct PhotoFidelity {
    pub photo: String,
    pub with_depth: bool,
    pub camera_source: Option<String>,
    /// Where the depth prior's gravity came from (no depth only): `vanishing_points` or the
    /// assumed pitch.
    pub gravity_source: Option<String>,
    pub depth_source: Option<String>,
    pub instances: usize,
    /// Pipeline wall time (seconds; 0 with `--glb`).
    pub pipeline_s: f32,
    /// Stage times (name, milliseconds).
    pub stages: Vec<(String, u64)>,
    pub contact_sheet: String,
    pub fidelity: FidelityReport,
}

#[derive(Debug, Clone, Serialize)]
pub struct EvalPhotoReport {
    pub photos: Vec<PhotoFidelity>,
}

/// A scene with its instance masks, its document and GLB (the last two when generated).
type Generated = (zeroscene_core::scene::Scene, Vec<(u32, Mask)>, Option<pipeline::SceneDocument>, Option<Vec<u8>>);

/// A generated scene's GLB and its document (JSON).
pub type KeptScene = (Vec<u8>, Vec<u8>);

/// Generates (or loads) the scene of one photo and measures it.
///
/// # Errors
/// Unreadable inputs, a failing pipeline or a scene without a camera.
pub fn evaluate_photo(
    input: &PipelineInput,
    glb: Option<&[u8]>,
    options: &PipelineOptions,
    models: &crate::models::Models,
    sink: &dyn pipeline::ProgressSink,
) -> anyhow::Result<(PhotoFidelity, zeroscene_core::eval::fidelity::FidelityImages, Option<KeptScene>)> {
    let limits = InputLimits::default();
    let photo = input::decode_photo(&input.photo, &limits)?;
    let rgba = pipeline::scene_stages::to_rgba(&photo);
    let started = std::time::Instant::now();
    let (scene, masks, doc, glb_out): Generated = match glb {
        Some(bytes) => (
            zeroscene_core::formats::gltf::import_scene_glb(bytes).context("reading the scene GLB")?,
            Vec::new(),
            None,
            None,
        ),
        None => {
            let out = pipeline::run_with_options(input, options, models, &limits, sink, &CancelToken::default())?;
            let glb = out.files.iter().find(|(a, _)| *a == pipeline::AssetFile::SceneGlb).map(|(_, b)| b.clone());
            (out.document.scene.clone(), out.instance_masks, Some(out.document), glb)
        }
    };
    let pipeline_s = if glb.is_some() { 0.0 } else { started.elapsed().as_secs_f32() };
    let mask_refs: Vec<(u32, &Mask)> = masks.iter().map(|(i, m)| (*i, m)).collect();
    let (fidelity, images) =
        evaluate(&rgba, &scene, &mask_refs, &FidelityConfig::default()).map_err(anyhow::Error::msg)?;
    let result = PhotoFidelity {
        photo: String::new(),
        with_depth: input.depth.is_some(),
        camera_source: doc.as_ref().map(|d| d.camera_source.clone()),
        gravity_source: doc.as_ref().and_then(|d| d.camera_estimate.as_ref()).map(|e| e.gravity_source.clone()),
        depth_source: doc.as_ref().map(|d| d.depth_source.clone()),
        instances: masks.len(),
        pipeline_s,
        stages: doc
            .as_ref()
            .map(|d| d.stages.iter().map(|s| (s.stage.name().to_owned(), s.duration_ms)).collect())
            .unwrap_or_default(),
        contact_sheet: String::new(),
        fidelity,
    };
    let kept = match (glb_out, &doc) {
        (Some(glb), Some(d)) => Some((glb, serde_json::to_vec_pretty(d)?)),
        _ => None,
    };
    Ok((result, images, kept))
}

fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "photo".to_owned())
}

/// # Errors
/// Bad arguments, unreadable files, pipeline failures.
pub fn run(args: EvalPhotoArgs) -> anyhow::Result<()> {
    if args.photos.len() > 1 && (args.input.depth.is_some() || args.input.intrinsics.is_some() || args.glb.is_some()) {
        bail!("--depth, --intrinsics and --glb describe one photo: give exactly one");
    }
    let models = args.model_args.load()?;
    let mut options =
        PipelineOptions::default().with_layout_schedule(args.schedule.layout_epochs, args.schedule.layout_iterations);
    args.input.apply(&mut options);
    let sheets = args.sheets.clone().unwrap_or_else(|| args.out.parent().map(Path::to_path_buf).unwrap_or_default());
    std::fs::create_dir_all(&sheets).with_context(|| format!("creating {}", sheets.display()))?;
    let glb =
        args.glb.as_ref().map(|p| std::fs::read(p).with_context(|| format!("reading {}", p.display()))).transpose()?;
    let report_stem = stem(&args.out);
    let mut photos = Vec::new();
    for path in &args.photos {
        let input = args.input.read(path)?;
        eprintln!("eval-photo: {}", path.display());
        let sink = |p: Progress| {
            if p.message.starts_with("object-") && !p.message.contains("epoch 1/") {
                return;
            }
            eprintln!("  {:>5.1}% {}: {}", 100.0 * p.fraction, p.stage.name(), p.message);
        };
        let (mut result, images, scene_glb) = evaluate_photo(&input, glb.as_deref(), &options, &models, &sink)?;
        let sheet_path = sheets.join(format!("{report_stem}-{}.png", stem(path)));
        std::fs::write(&sheet_path, images.contact_sheet.to_png().map_err(anyhow::Error::msg)?)
            .with_context(|| format!("writing {}", sheet_path.display()))?;
        let summary_path = sheets.join(format!("{report_stem}-{}-summary.png", stem(path)));
        std::fs::write(&summary_path, images.summary.to_png().map_err(anyhow::Error::msg)?)
            .with_context(|| format!("writing {}", summary_path.display()))?;
        if args.keep_glb {
            if let Some((glb, doc)) = scene_glb {
                std::fs::write(sheets.join(format!("{report_stem}-{}.glb", stem(path))), glb)?;
                std::fs::write(sheets.join(format!("{report_stem}-{}.json", stem(path))), doc)?;
            }
        }
        result.photo = path.display().to_string();
        result.contact_sheet = sheet_path.display().to_string();
        let f = &result.fidelity;
        eprintln!(
            "  PSNR {:.2} dB, SSIM {:.3}, coverage {:.4}, {} instances (min IoU {:.3}, max offset {:.4} diag), orbit empty-in-region {}",
            f.psnr_db,
            f.ssim,
            f.coverage,
            f.instances.len(),
            f.min_instance_iou,
            f.max_centroid_offset_diag,
            f.orbits.iter().map(|o| format!("{:+}/{:+}: {:.3}", o.yaw_deg, o.pitch_deg, o.empty_in_region)).collect::<Vec<_>>().join(", ")
        );
        photos.push(result);
    }
    let report = EvalPhotoReport { photos };
    std::fs::write(&args.out, serde_json::to_vec_pretty(&report)?)
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!("{}", serde_json::to_string(&report.photos.iter().map(|p| serde_json::json!({"photo": p.photo, "psnr_db": p.fidelity.psnr_db, "ssim": p.fidelity.ssim, "coverage": p.fidelity.coverage, "min_instance_iou": p.fidelity.min_instance_iou, "orbits": p.fidelity.orbits.iter().map(|o| o.empty_in_region).collect::<Vec<_>>(), "pipeline_s": p.pipeline_s})).collect::<Vec<_>>())?);
    Ok(())
}
