//! The pipeline orchestrator: the one code path used by the server's workers and by
//! `zeroscene generate`.
//!
//! The stages are data ([`stages::STAGES`]: name, model role, what each reads and writes in the
//! [`state::PipelineState`]) run by one runner ([`run_stages`]) that owns cancellation, timing,
//! progress ([`Progress`]: stage, overall fraction, message, which implementation ran, sent to a
//! [`ProgressSink`]), the stage reports of the scene document and, for the server's jobs, a
//! checkpoint after each stage so that a restarted job resumes after its last completed stage.

pub mod gpu_stages;
pub mod photo_meta;
pub mod pointcloud;
pub mod scene_stages;
pub mod stages;
pub mod state;
pub mod texture_edit;
pub mod texturing;
pub mod types;

use std::time::Instant;

use image::DynamicImage;
use zeroscene_core::scene::Scene;

use crate::input::{self, InputLimits};
use crate::models::Models;

pub use zeroscene_api::pipeline::{AssetFile, InstanceDoc, Progress, SceneDocument, Stage, StageReport, StageStatus};

pub use types::*;

/// What actually runs for each model role (the health and models report): the role's
/// implementation, except where the pipeline substitutes its embedded default because the role
/// has none: the core relief mesh for `image_to_3d`, the core geometric depth prior for `depth`
/// and the procedural prompt materials for `text_to_image` (texture edits). `configured` stays
/// the role's (false for embedded defaults); `role_implementation` keeps the role's own string.
pub fn effective_models(models: &Models) -> zeroscene_api::jobs::ModelRoles {
    models
        .report()
        .into_iter()
        .map(|(role, report)| {
            let runs = match (role, report.implementation.as_str()) {
                ("image_to_3d", "embedded:unavailable") => "core:relief".to_owned(),
                ("text_to_image", "embedded:unavailable") => "embedded:procedural-materials".to_owned(),
                ("depth", imp) if imp.starts_with("embedded:") => "core:depth_prior".to_owned(),
                (_, imp) => imp.to_owned(),
            };
            (
                role.to_owned(),
                zeroscene_api::RoleReport {
                    implementation: runs,
                    configured: report.configured,
                    role_implementation: report.implementation,
                },
            )
        })
        .collect()
}

/// Runs every stage on `input`.
///
/// # Errors
/// [`PipelineError`] for bad input (a client error), a failing model, or cancellation.
pub fn run(
    input: &PipelineInput,
    models: &Models,
    limits: &InputLimits,
    sink: &dyn ProgressSink,
    cancel: &CancelToken,
) -> Result<PipelineOutput, PipelineError> {
    run_with_options(input, &PipelineOptions::default(), models, limits, sink, cancel)
}

/// [`run`] with explicit options.
///
/// # Errors
/// See [`run`].
pub fn run_with_options(
    input: &PipelineInput,
    options: &PipelineOptions,
    models: &Models,
    limits: &InputLimits,
    sink: &dyn ProgressSink,
    cancel: &CancelToken,
) -> Result<PipelineOutput, PipelineError> {
    run_stages(input, options, models, limits, sink, cancel, None)
}

/// The key of a checkpoint: the job's input bytes and the options that change its result.
fn checkpoint_key(input: &PipelineInput, options: &PipelineOptions) -> u64 {
    let params =
        format!("{:?}|{:?}|{:?}|{:?}", input.depth_scale, input.intrinsics, options.scene, options.gpu.is_some());
    state::input_key(&[&input.photo, input.depth.as_deref().unwrap_or_default(), params.as_bytes()])
}

/// The one runner of the scene pipeline: every stage of [`stages::STAGES`] in order, each
/// checked for cancellation, timed, reported (progress events and a [`StageReport`]) and, with
/// `checkpoints`, persisted; a job with a checkpoint of the same input resumes after its last
/// completed stage.
///
/// # Errors
/// See [`run`].
pub fn run_stages(
    input: &PipelineInput,
    options: &PipelineOptions,
    models: &Models,
    limits: &InputLimits,
    sink: &dyn ProgressSink,
    cancel: &CancelToken,
    checkpoints: Option<&dyn state::Checkpoints>,
) -> Result<PipelineOutput, PipelineError> {
    let key = checkpoint_key(input, options);
    let mut st = checkpoints
        .and_then(|c| c.load())
        .filter(|s| s.input_key == key)
        .unwrap_or_else(|| state::PipelineState::new(key));
    for spec in &stages::STAGES {
        if st.has_run(spec.stage) {
            continue;
        }
        cancel.check()?;
        let started = Instant::now();
        let ctx = stages::StageCtx { input, options, models, limits, sink, cancel, stage: spec.stage };
        let outcome = (spec.run)(&ctx, &mut st)?;
        let shown = if outcome.status == StageStatus::Skipped {
            format!("skipped: {}", outcome.message)
        } else {
            outcome.message.clone()
        };
        ctx.report(1.0, shown, outcome.implementation.clone());
        st.stages.push(StageReport {
            stage: spec.stage,
            status: outcome.status,
            implementation: outcome.implementation,
            message: outcome.message,
            duration_ms: started.elapsed().as_millis() as u64,
        });
        if let Some(c) = checkpoints {
            c.save(&st)?;
        }
    }
    finish(st)
}

/// The files and the scene document of a state whose every stage has run.
fn finish(st: state::PipelineState) -> Result<PipelineOutput, PipelineError> {
    use state::PipelineState;
    let photo = PipelineState::need(&st.photo, "photo")?.0.clone();
    let (w, h) = photo.dimensions();
    let mask = PipelineState::need(&st.mask, "mask")?.0.clone();
    let depth = PipelineState::need(&st.depth, "depth")?;
    let cloud = PipelineState::need(&st.cloud, "point cloud")?;
    let camera = *PipelineState::need(&st.camera, "camera")?;
    let glb = PipelineState::need(&st.glb, "scene GLB")?.clone();
    let enc = |e: image::ImageError| PipelineError::Encode(e.to_string());
    let mut files = vec![
        (AssetFile::Photo, input::to_png(&DynamicImage::ImageRgb8(photo)).map_err(enc)?),
        (AssetFile::Mask, input::to_png(&DynamicImage::ImageLuma8(mask)).map_err(enc)?),
        (AssetFile::Depth, input::depth_to_png16(depth, STORED_DEPTH_SCALE_M).map_err(enc)?),
        (AssetFile::PointCloud, pointcloud::to_ply(cloud)),
        (AssetFile::SceneGlb, glb),
    ];
    if let Some(bg) = &st.object_free {
        files.push((
            AssetFile::ObjectFreePhoto,
            input::to_png(&DynamicImage::ImageRgb8(scene_stages::from_rgba(bg))).map_err(enc)?,
        ));
    }
    let instance_masks: Vec<(u32, zeroscene_core::geom::image2d::Mask)> =
        st.instances.iter().map(|i| (i.id, i.mask.clone())).collect();
    let document = SceneDocument {
        width: w,
        height: h,
        camera,
        camera_source: st.camera_source,
        camera_estimate: st.camera_estimate,
        scale_source: st.scale_source,
        depth_source: st.depth_source,
        foreground_fraction: st.foreground_fraction,
        point_count: cloud.points.len(),
        foreground_point_count: st.foreground_points,
        stages: st.stages,
        instances: st.instance_docs,
        background_scale: st.background_scale,
        physics: st.physics,
        assets: files.iter().map(|(a, _)| a.file_name().to_owned()).collect(),
        scene: Scene { camera: Some(camera), assets: st.assets },
    };
    Ok(PipelineOutput { document, files, instance_masks, instances: st.instances, depth_m: depth.depth_m.clone() })
}
