//! The pipeline orchestrator: the one code path used by the server's workers and by
//! `zeroscene generate`.
//!
//! Stages run in the order of [`Stage::ALL`]. Each reports progress ([`Progress`]: stage, overall
//! fraction, message, which implementation ran) to a [`ProgressSink`] and checks the
//! [`CancelToken`] between steps. Stages whose implementation does not exist in this build are
//! not faked: they appear in the scene document with status `not_available` and a reason.

pub mod gpu_stages;
pub mod photo_meta;
pub mod pointcloud;
pub mod scene_stages;
pub mod texture_edit;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use image::{DynamicImage, GrayImage, RgbImage};
use serde::{Deserialize, Serialize};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::scene::{Asset, AssetKind, Scene};

use crate::input::{self, DepthMap, InputError, InputLimits, Intrinsics};
use crate::models::{ModelError, Models};

/// Vertical field of view assumed when the user gives no intrinsics (degrees).
pub const ASSUMED_FOV_Y_DEG: f32 = 60.0;
/// Most points written to the scene point cloud (pixels are subsampled on a regular grid).
pub const MAX_POINT_CLOUD_POINTS: usize = 400_000;

/// Pipeline stages, in order. Names are the API's `stage` strings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Validate and decode the photo and the optional depth map (EXIF orientation applied).
    Decode,
    /// Foreground mask (ISNet, or the embedded fallback).
    Segment,
    /// Depth: the user's depth map, else the configured depth model, else the geometric prior.
    Depth,
    /// Back-project depth into a coloured point cloud (core camera) and split it by the mask.
    PointCloud,
    /// Split into instances, complete occluded ones (paper 3.1).
    Instances,
    /// Image-to-3D per instance (paper 3.1).
    Meshes,
    /// Layout optimisation of every instance (paper 3.1).
    Layout,
    /// Background planes (paper 3.2).
    Background,
    /// Scene GLB.
    Export,
}

impl Stage {
    pub const ALL: [Stage; 9] =
        [Stage::Decode, Stage::Segment, Stage::Depth, Stage::PointCloud, Stage::Instances, Stage::Meshes, Stage::Layout, Stage::Background, Stage::Export];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Decode => "decode",
            Stage::Segment => "segment",
            Stage::Depth => "depth",
            Stage::PointCloud => "point_cloud",
            Stage::Instances => "instances",
            Stage::Meshes => "meshes",
            Stage::Layout => "layout",
            Stage::Background => "background",
            Stage::Export => "export",
        }
    }

    pub fn parse(name: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Overall fraction at which the stage starts (stages are weighted by typical cost).
    fn span(self) -> (f32, f32) {
        match self {
            Stage::Decode => (0.0, 0.05),
            Stage::Segment => (0.05, 0.6),
            Stage::Depth => (0.6, 0.7),
            Stage::PointCloud => (0.7, 0.72),
            Stage::Instances => (0.72, 0.76),
            Stage::Meshes => (0.76, 0.8),
            Stage::Layout => (0.8, 0.9),
            Stage::Background => (0.9, 0.97),
            Stage::Export => (0.97, 1.0),
        }
    }

    /// Why a stage is not run by this build, or `None` when it is.
    pub fn unavailable_reason(self) -> Option<&'static str> {
        // Every stage runs in this build; a stage that finds nothing to do (no instances, no
        // plane) reports `skipped` in the scene document with its reason.
        let _ = self;
        None
    }
}

/// What actually runs for each model role (the health and models report): the role's
/// implementation, except where the pipeline substitutes its embedded default because the role
/// has none: the core relief mesh for `image_to_3d`, the core geometric depth prior for `depth`
/// and the procedural prompt materials for `text_to_image` (texture edits). `configured` stays
/// the role's (false for embedded defaults); `role_implementation` keeps the role's own string.
pub fn effective_models_json(models: &Models) -> serde_json::Value {
    let mut out = serde_json::Map::new();
    for (role, report) in models.report() {
        let runs = match (role, report.implementation.as_str()) {
            ("image_to_3d", "embedded:unavailable") => "core:relief".to_owned(),
            ("text_to_image", "embedded:unavailable") => "embedded:procedural-materials".to_owned(),
            ("depth", imp) if imp.starts_with("embedded:") => "core:depth_prior".to_owned(),
            (_, imp) => imp.to_owned(),
        };
        out.insert(role.to_owned(), serde_json::json!({ "implementation": runs, "configured": report.configured, "role_implementation": report.implementation }));
    }
    serde_json::Value::Object(out)
}

/// One progress event.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub stage: Stage,
    /// Overall fraction of the job, 0..1, non-decreasing.
    pub fraction: f32,
    pub message: String,
    /// Which implementation ran (e.g. `onnx:isnet`), when the stage uses a model role.
    pub implementation: Option<String>,
}

/// Receives progress events (the server stores them and streams them; the CLI draws a bar).
pub trait ProgressSink: Send + Sync {
    fn report(&self, progress: Progress);
}

impl<F: Fn(Progress) + Send + Sync> ProgressSink for F {
    fn report(&self, progress: Progress) {
        self(progress)
    }
}

/// Shared cancellation flag, checked between pipeline steps.
#[derive(Debug, Clone, Default)]
pub struct CancelToken(Arc<AtomicBool>);

impl CancelToken {
    pub fn cancel(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
    /// The shared flag (for cancel hooks that need to own it, e.g. ONNX runs).
    pub fn shared(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.0)
    }
    /// The flag itself (for the layout optimiser's cancel hook).
    pub fn flag(&self) -> &AtomicBool {
        &self.0
    }
    fn check(&self) -> Result<(), PipelineError> {
        if self.is_cancelled() { Err(PipelineError::Cancelled) } else { Ok(()) }
    }
}

/// What a job starts from (the bytes as uploaded; they are validated by the decode stage).
#[derive(Debug, Clone)]
pub struct PipelineInput {
    pub photo: Vec<u8>,
    pub depth: Option<Vec<u8>>,
    /// Metres per depth unit; required with `depth`.
    pub depth_scale: Option<f32>,
    pub intrinsics: Option<Intrinsics>,
}

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Input(#[from] InputError),
    #[error("a depth map needs a depth scale (metres per unit)")]
    MissingDepthScale,
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("encoding an output failed: {0}")]
    Encode(String),
    #[error("cancelled")]
    Cancelled,
    #[error(transparent)]
    Stage(#[from] scene_stages::StageError),
    /// The photo's embedded depth metadata is malformed (a client error).
    #[error(transparent)]
    EmbeddedDepth(#[from] photo_meta::PhotoMetaError),
}

/// Status of one stage in the scene document.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StageStatus {
    Done,
    NotAvailable,
    /// The stage ran but found nothing to do or failed softly (message says why).
    Skipped,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageReport {
    pub stage: Stage,
    pub status: StageStatus,
    pub implementation: Option<String>,
    pub message: String,
    pub duration_ms: u64,
}

/// Names of the files a finished job has. The API serves exactly these (a fixed list: no
/// client-controlled path reaches the filesystem).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum AssetFile {
    /// The decoded photo (orientation applied), PNG.
    Photo,
    /// Foreground mask, grey PNG (255 = foreground).
    Mask,
    /// Depth used, 16-bit PNG in millimetres.
    Depth,
    /// Point cloud, binary little-endian PLY (x y z in metres, OpenCV camera frame; r g b; label).
    PointCloud,
    /// The scene as one GLB.
    SceneGlb,
    /// The photo with every foreground instance removed (paper Sec. 3.2), PNG.
    ObjectFreePhoto,
}

impl AssetFile {
    pub const ALL: [AssetFile; 6] = [AssetFile::Photo, AssetFile::Mask, AssetFile::Depth, AssetFile::PointCloud, AssetFile::SceneGlb, AssetFile::ObjectFreePhoto];

    pub fn file_name(self) -> &'static str {
        match self {
            AssetFile::Photo => "photo.png",
            AssetFile::Mask => "mask.png",
            AssetFile::Depth => "depth.png",
            AssetFile::PointCloud => "points.ply",
            AssetFile::SceneGlb => "scene.glb",
            AssetFile::ObjectFreePhoto => "background.png",
        }
    }

    pub fn content_type(self) -> &'static str {
        match self {
            AssetFile::PointCloud => "application/octet-stream",
            AssetFile::SceneGlb => "model/gltf-binary",
            _ => "image/png",
        }
    }

    pub fn parse(name: &str) -> Option<AssetFile> {
        AssetFile::ALL.into_iter().find(|a| a.file_name() == name)
    }
}

/// Millimetres per unit of the stored depth PNG.
pub const STORED_DEPTH_SCALE_M: f32 = 0.001;

/// The scene document returned by `GET /api/scenes/{id}` once the job is done.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneDocument {
    pub width: u32,
    pub height: u32,
    pub camera: PinholeCamera,
    /// `user` when the intrinsics were uploaded, `exif_35mm_<f>` from the EXIF 35 mm focal
    /// length, else `assumed_fov_60`.
    pub camera_source: String,
    /// `user` when a depth map was uploaded, `photo:gdepth` when it was embedded in the JPEG,
    /// `core:depth_prior` for the geometric prior, else the depth model's implementation.
    pub depth_source: String,
    /// Fraction of pixels in the foreground mask.
    pub foreground_fraction: f32,
    pub point_count: usize,
    pub foreground_point_count: usize,
    pub stages: Vec<StageReport>,
    /// Instances found (paper Sec. 3.1), one per foreground asset.
    #[serde(default)]
    pub instances: Vec<InstanceDoc>,
    /// Scale applied to the background planes (Sec. 3.2 calibration), when planes were found.
    #[serde(default)]
    pub background_scale: Option<f32>,
    /// Asset file names (fetch them at `/api/scenes/{id}/assets/{name}`).
    pub assets: Vec<String>,
    pub scene: Scene,
}

/// Everything a run produces.
#[derive(Debug, Clone)]
pub struct PipelineOutput {
    pub document: SceneDocument,
    pub files: Vec<(AssetFile, Vec<u8>)>,
    /// Visible mask of every instance (id, mask), in the order of `document.instances`.
    pub instance_masks: Vec<(u32, zeroscene_core::geom::image2d::Mask)>,
    /// The instances (visible masks, labels, scores): what per-object edits start from.
    pub instances: Vec<zeroscene_core::scene::instances::Instance>,
    /// The depth used (metres, row-major, 0 = none), at full precision.
    pub depth_m: Vec<f32>,
}

/// Runs every stage on `input`.
///
/// # Errors
/// [`PipelineError`] for bad input (a client error), a failing model, or cancellation.
pub fn run(input: &PipelineInput, models: &Models, limits: &InputLimits, sink: &dyn ProgressSink, cancel: &CancelToken) -> Result<PipelineOutput, PipelineError> {
    run_with_options(input, &PipelineOptions::default(), models, limits, sink, cancel)
}

/// Options of a run beyond the uploaded bytes (defaults: the paper's).
#[derive(Debug, Clone, Default)]
pub struct PipelineOptions {
    pub scene: scene_stages::SceneOptions,
    /// The GPU of `--device` ([`crate::compute`]): the layout and the background planes' placement
    /// run there in batches ([`gpu_stages`]), texture edits' condition maps and back-projection
    /// too. `None`: the CPU references.
    pub gpu: Option<Arc<zeroscene_gpu::context::GpuContext>>,
}

impl PipelineOptions {
    /// The paper's options with the layout schedule overridden where given (the 2D term keeps
    /// starting at 60 % of each epoch, as in the paper's 1,200 / 2,000).
    pub fn with_layout_schedule(mut self, epochs: Option<usize>, iterations_per_epoch: Option<usize>) -> Self {
        if epochs.is_some() || iterations_per_epoch.is_some() {
            let l = &self.scene.layout;
            self.scene.layout = l.clone().with_schedule(epochs.unwrap_or(l.epochs), iterations_per_epoch.unwrap_or(l.iterations_per_epoch));
            // The background's single epoch follows the per-epoch iteration count.
            if let Some(it) = iterations_per_epoch {
                let b = &self.scene.background_layout;
                self.scene.background_layout = b.clone().with_schedule(b.epochs, it);
            }
        }
        self
    }
}

/// What the scene document says about one instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstanceDoc {
    pub id: u32,
    /// The scene asset id of its object.
    pub object: String,
    pub label: String,
    pub area_px: usize,
    /// `[x0, y0, x1, y1]`, max exclusive.
    pub bbox: [u32; 4],
    /// Occluded pixels filled by occlusion completion.
    pub completed_px: usize,
    /// Why occlusion completion was not possible, when it was not.
    pub completion_error: Option<String>,
    /// Implementation of its mesh.
    pub mesh: String,
    /// Final layout loss (squared Chamfer terms, paper Sec. 3.1).
    pub layout_loss: Option<f32>,
    /// IoU of the object's silhouette from the input camera with its mask, after the layout.
    #[serde(default)]
    pub input_view_iou: Option<f32>,
    /// Whether the layout's pose was kept (false: it would have made the input view worse, so
    /// the mesh's own pose stayed).
    #[serde(default)]
    pub layout_pose_kept: Option<bool>,
}

/// [`run`] with explicit options.
///
/// # Errors
/// See [`run`].
pub fn run_with_options(input: &PipelineInput, options: &PipelineOptions, models: &Models, limits: &InputLimits, sink: &dyn ProgressSink, cancel: &CancelToken) -> Result<PipelineOutput, PipelineError> {
    let mut stages = Vec::new();
    let report = |stage: Stage, local: f32, message: String, implementation: Option<String>| {
        let (a, b) = stage.span();
        sink.report(Progress { stage, fraction: a + (b - a) * local.clamp(0.0, 1.0), message, implementation });
    };
    let done = |stage: Stage, started: Instant, implementation: Option<String>, message: String, stages: &mut Vec<StageReport>| {
        report(stage, 1.0, message.clone(), implementation.clone());
        stages.push(StageReport { stage, status: StageStatus::Done, implementation, message, duration_ms: started.elapsed().as_millis() as u64 });
    };

    // Decode.
    cancel.check()?;
    let t = Instant::now();
    report(Stage::Decode, 0.0, "decoding the photo".to_owned(), None);
    let photo: RgbImage = input::decode_photo(&input.photo, limits)?;
    let (w, h) = photo.dimensions();
    let user_depth: Option<DepthMap> = match &input.depth {
        Some(bytes) => {
            let scale = input.depth_scale.ok_or(PipelineError::MissingDepthScale)?;
            Some(input::decode_depth(bytes, scale, w, h, limits)?)
        }
        None => None,
    };
    // Depth embedded in the photo (Google depth-map XMP), used when none was uploaded.
    let embedded_depth = if user_depth.is_none() { photo_meta::gdepth(&input.photo, w, h)? } else { None };
    let (camera, camera_source) = match (input.intrinsics, photo_meta::focal_length_35mm(&input.photo)) {
        (Some(k), _) => (k.camera(w, h), "user".to_owned()),
        (None, Some(f35)) => match zeroscene_core::scene::depth_prior::intrinsics_from_35mm(f35, w, h) {
            Ok(c) => (c, format!("exif_35mm_{f35}")),
            Err(_) => (PinholeCamera::from_fov_y(ASSUMED_FOV_Y_DEG.to_radians(), w, h), format!("assumed_fov_{}", ASSUMED_FOV_Y_DEG as u32)),
        },
        (None, None) => (PinholeCamera::from_fov_y(ASSUMED_FOV_Y_DEG.to_radians(), w, h), format!("assumed_fov_{}", ASSUMED_FOV_Y_DEG as u32)),
    };
    done(Stage::Decode, t, Some(format!("image-rs; camera: {camera_source}")), format!("{w}x{h} photo{}", if user_depth.is_some() { " with depth" } else { "" }), &mut stages);

    // Segment.
    cancel.check()?;
    let t = Instant::now();
    let seg_impl = models.segment.implementation();
    report(Stage::Segment, 0.0, "segmenting the foreground".to_owned(), Some(seg_impl.clone()));
    // A cancel stops an ONNX inference in progress (RunOptions::terminate).
    let mask: GrayImage = crate::models::onnx::with_cancel(cancel.shared(), || models.segment.segment(&photo)).map_err(|e| if cancel.is_cancelled() { PipelineError::Cancelled } else { e.into() })?;
    let fg_pixels = mask.pixels().filter(|p| p.0[0] > 127).count();
    let foreground_fraction = fg_pixels as f32 / (w as f32 * h as f32);
    done(Stage::Segment, t, Some(seg_impl), format!("{:.1}% of the pixels are foreground", 100.0 * foreground_fraction), &mut stages);

    // Depth.
    cancel.check()?;
    let t = Instant::now();
    let (depth, depth_source) = match (user_depth, embedded_depth) {
        (Some(d), _) => (d, "user".to_owned()),
        (None, Some(d)) => (d, "photo:gdepth".to_owned()),
        (None, None) if models.depth.implementation().starts_with("embedded:") => {
            // No depth model installed: core's geometric prior, which places each instance on
            // the support plane at its contact pixels (instances split without depth first).
            report(Stage::Depth, 0.0, "no depth: geometric prior from the instances' contact points".to_owned(), Some("core:depth_prior".to_owned()));
            let prelim = scene_stages::instances(&mask, &scene_stages::to_rgba(&photo), None, &options.scene.instances)?;
            let masks: Vec<zeroscene_core::geom::image2d::Mask> = prelim.into_iter().map(|i| i.mask).collect();
            let prior = zeroscene_core::scene::depth_prior::depth_prior(&camera, &masks, &options.scene.depth_prior).map_err(scene_stages::StageError::from)?;
            (DepthMap { width: w, height: h, depth_m: prior.depth.data }, "core:depth_prior".to_owned())
        }
        (None, None) => {
            let imp = models.depth.implementation();
            report(Stage::Depth, 0.0, "estimating depth".to_owned(), Some(imp.clone()));
            (models.depth.estimate(&photo, &camera)?, imp)
        }
    };
    let valid = depth.depth_m.iter().filter(|d| **d > 0.0 && d.is_finite()).count();
    done(Stage::Depth, t, Some(depth_source.clone()), format!("{valid} pixels with depth"), &mut stages);

    // Point cloud.
    cancel.check()?;
    let t = Instant::now();
    let mut cloud = pointcloud::from_depth(&photo, &depth, &mask, &camera, MAX_POINT_CLOUD_POINTS);
    let fg_points = cloud.labels.iter().filter(|l| **l == 1).count();
    done(Stage::PointCloud, t, Some("core:pinhole-unproject".to_owned()), format!("{} points, {fg_points} in the foreground", cloud.points.len()), &mut stages);

    // Instances (paper Sec. 3.1): split the segment mask into instances.
    cancel.check()?;
    let t = Instant::now();
    report(Stage::Instances, 0.0, "splitting the foreground into instances".to_owned(), Some("core:instances".to_owned()));
    let rgba = scene_stages::to_rgba(&photo);
    let depth_f = scene_stages::depth_to_gray_f32(&depth);
    let instances = scene_stages::instances(&mask, &rgba, Some(&depth_f), &options.scene.instances)?;
    // points.ply carries each point's instance id (the asset's `label`): the browser's layout targets.
    cloud.set_instances(&instances.iter().map(|i| (i.id, &i.mask)).collect::<Vec<_>>());
    let ply = pointcloud::to_ply(&cloud);
    let inst_impl = format!("core:instances+{}", models.inpaint.implementation());
    let mut completed = Vec::with_capacity(instances.len());
    for i in 0..instances.len() {
        cancel.check()?;
        report(Stage::Instances, 0.2 + 0.8 * i as f32 / instances.len() as f32, format!("completing occlusions of {} ({}/{})", instances[i].label, i + 1, instances.len()), Some(models.inpaint.implementation()));
        completed.push(scene_stages::complete_instance(i, &instances, &rgba, &depth_f, models)?);
    }
    let completed_px: usize = completed.iter().map(|c| c.completed_px).sum();
    let instance_docs: Vec<InstanceDoc> = instances
        .iter()
        .zip(&completed)
        .map(|(inst, c)| InstanceDoc { id: inst.id, object: format!("object-{}", inst.id), label: inst.label.clone(), area_px: inst.area(), bbox: [inst.bbox.x0, inst.bbox.y0, inst.bbox.x1, inst.bbox.y1], completed_px: c.completed_px, completion_error: c.error.clone(), mesh: String::new(), layout_loss: None, input_view_iou: None, layout_pose_kept: None })
        .collect();
    let mut instance_docs = instance_docs;
    done(Stage::Instances, t, Some(inst_impl), format!("{} instances, {completed_px} occluded pixels completed", instances.len()), &mut stages);

    // Meshes: uploaded mesh, image-to-3D role, or the relief mesh.
    cancel.check()?;
    let t = Instant::now();
    let mut meshes = Vec::with_capacity(instances.len());
    for (i, (inst, c)) in instances.iter().zip(&completed).enumerate() {
        cancel.check()?;
        report(Stage::Meshes, i as f32 / instances.len().max(1) as f32, format!("meshing {} ({}/{})", inst.label, i + 1, instances.len()), Some(models.image_to_3d.implementation()));
        match scene_stages::object_mesh(inst, c, &camera, models, &options.scene) {
            Ok(m) => {
                instance_docs[i].mesh = m.implementation.clone();
                meshes.push(Some(m));
            }
            // An instance without any depth cannot be lifted by the relief mesh: it is kept in
            // the document (and the mask) but gets no asset.
            Err(e @ scene_stages::StageError::Relief { .. }) => {
                instance_docs[i].mesh = format!("skipped: {e}");
                meshes.push(None);
            }
            Err(e) => return Err(e.into()),
        }
    }
    let skipped = meshes.iter().filter(|m| m.is_none()).count();
    let mut mesh_impls: Vec<String> = meshes.iter().flatten().map(|m| m.implementation.clone()).collect();
    mesh_impls.sort();
    mesh_impls.dedup();
    let mesh_impl = if mesh_impls.is_empty() { None } else { Some(mesh_impls.join(",")) };
    done(Stage::Meshes, t, mesh_impl, format!("{} meshes, {skipped} instances without depth skipped", meshes.len() - skipped), &mut stages);

    // Layout: place every object mesh against its instance's points.
    cancel.check()?;
    let t = Instant::now();
    let scene_depth = zeroscene_core::geom::depth::DepthImage { width: w, height: h, depth_m: depth.depth_m.clone() };
    let mut assets: Vec<Asset> = Vec::new();
    let lc = &options.scene.layout;
    // A relief mesh runs one epoch from its own pose; a generated mesh the configured restarts.
    let mut layout_impl = format!("core:layout({} it/epoch; relief 1 epoch, generated {} epochs)", lc.iterations_per_epoch, lc.epochs);
    let n_inst = instances.len();
    let targets: Vec<Vec<zeroscene_core::glam::Vec3>> = instances.iter().zip(&meshes).map(|(inst, m)| if m.is_some() { scene_stages::instance_points(&inst.mask, &depth_f, &camera) } else { Vec::new() }).collect();
    // With a GPU, every object in one batch per layout config; `gpu_poses[i]` is instance i's
    // (pose, loss). A config the GPU cannot run falls back to the CPU loop below.
    let mut gpu_poses: Vec<Option<(zeroscene_core::geom::pose::Similarity, f32)>> = vec![None; n_inst];
    if let Some(gpu) = &options.gpu {
        let laid: Vec<usize> = (0..n_inst).filter(|&i| meshes[i].is_some() && targets[i].len() >= 8).collect();
        let items: Vec<gpu_stages::GpuLayoutItem<'_>> = laid.iter().filter_map(|&i| meshes[i].as_ref().map(|m| gpu_stages::GpuLayoutItem { object: format!("object-{}", instances[i].id), mesh: m, target: &targets[i] })).collect();
        if !items.is_empty() {
            let gpu_impl = format!("gpu:layout on {} ({} it/epoch; relief 1 epoch, generated {} epochs)", gpu.adapter_summary(), lc.iterations_per_epoch, lc.epochs);
            report(Stage::Layout, 0.0, format!("{} objects in one GPU batch per layout config", items.len()), Some(gpu_impl.clone()));
            let mut on_chunk = |c: gpu_stages::GpuChunk| {
                report(
                    Stage::Layout,
                    c.fraction(),
                    format!("GPU batch {}/{} ({} objects x {} epochs): iteration {}/{}", c.batch + 1, c.batches, c.objects, c.epochs, c.iterations_done, c.iterations_per_epoch),
                    Some(gpu_impl.clone()),
                );
            };
            match gpu_stages::layout_objects_gpu(gpu, &items, &camera, lc, &mut on_chunk, cancel.flag())? {
                gpu_stages::GpuRun::Done(poses) => {
                    for (&i, p) in laid.iter().zip(poses) {
                        gpu_poses[i] = Some(p);
                    }
                    layout_impl = gpu_impl;
                }
                gpu_stages::GpuRun::Cancelled => return Err(PipelineError::Cancelled),
                gpu_stages::GpuRun::Fallback(why) => {
                    eprintln!("zeroscene: layout: {why}; running it on the CPU");
                    report(Stage::Layout, 0.0, format!("{why}; running the layout on the CPU"), Some(layout_impl.clone()));
                    layout_impl = format!("{layout_impl}; GPU fallback: {why}");
                }
            }
        }
    }
    for (i, ((inst, c), m)) in instances.iter().zip(&completed).zip(&meshes).enumerate() {
        cancel.check()?;
        let Some(m) = m else { continue };
        let object = format!("object-{}", inst.id);
        let target = &targets[i];
        let pose = if target.len() < 8 {
            report(Stage::Layout, i as f32 / n_inst as f32, format!("{object}: too few depth points, keeping the mesh's own pose"), Some(layout_impl.clone()));
            m.camera_from_object
        } else {
            let (pose, loss) = match gpu_poses[i] {
                Some(done) => done,
                None => {
                    let mut last = Instant::now();
                    let mut cb = |p: zeroscene_core::layout::Progress| {
                        if last.elapsed().as_millis() >= 200 {
                            last = Instant::now();
                            let local = (p.epochs_done as f32 + p.iteration as f32 / p.iterations_per_epoch.max(1) as f32) / p.epochs.max(1) as f32;
                            report(Stage::Layout, (i as f32 + local.min(1.0)) / n_inst as f32, format!("{object}: epoch {}/{}, loss {:.3e}", p.epoch + 1, p.epochs, p.loss), Some(layout_impl.clone()));
                        }
                    };
                    let (pose, loss, cancelled) = scene_stages::layout_object(&object, m, target, &camera, &scene_depth, &c.amodal_mask.data, lc, &mut cb, cancel.flag())?;
                    if cancelled {
                        return Err(PipelineError::Cancelled);
                    }
                    (pose, loss)
                }
            };
            let (pose, iou, kept) = scene_stages::gate_layout(m, pose, &camera, &c.amodal_mask, scene_stages::GateMode::Pipeline);
            instance_docs[i].layout_loss = Some(loss);
            instance_docs[i].input_view_iou = Some(iou);
            instance_docs[i].layout_pose_kept = Some(kept);
            pose
        };
        assets.push(Asset { id: object, name: format!("foreground_{}_{}", inst.label, inst.id), kind: AssetKind::Foreground, label: Some(inst.id), mesh: m.mesh.clone(), camera_from_object: pose });
    }
    done(Stage::Layout, t, Some(layout_impl), format!("{} objects placed", assets.len()), &mut stages);

    // Background planes (paper Sec. 3.2).
    cancel.check()?;
    let t = Instant::now();
    let bg_impl = format!("core:planes+{}", models.inpaint.implementation());
    report(Stage::Background, 0.0, "removing the objects and fitting background planes".to_owned(), Some(bg_impl.clone()));
    let mut background_scale = None;
    let mut object_free = None;
    match scene_stages::background(&rgba, &depth_f, &instances, &camera, models, &options.scene.planes, &options.scene.background_layout, &assets, Some(cancel.flag()), options.gpu.as_deref()) {
        Ok(bg) => {
            let moved = bg.placements.iter().filter(|p| p.moved).count();
            let msg = format!(
                "{} planes ({}), scale {:.3}, {} points, {moved} moved by the layout loss (placement: {})",
                bg.assets.len(),
                bg.assets.iter().map(|a| a.name.as_str()).collect::<Vec<_>>().join(", "),
                bg.scale,
                bg.points_used,
                bg.placement_device
            );
            background_scale = Some(bg.scale);
            object_free = Some(bg.object_free);
            assets.extend(bg.assets);
            done(Stage::Background, t, Some(bg_impl), msg, &mut stages);
        }
        Err(scene_stages::StageError::Background(reason)) => {
            report(Stage::Background, 1.0, format!("skipped: {reason}"), Some(bg_impl.clone()));
            stages.push(StageReport { stage: Stage::Background, status: StageStatus::Skipped, implementation: Some(bg_impl), message: reason, duration_ms: t.elapsed().as_millis() as u64 });
        }
        Err(e) => return Err(e.into()),
    }

    let instance_masks: Vec<(u32, zeroscene_core::geom::image2d::Mask)> = instances.iter().map(|i| (i.id, i.mask.clone())).collect();

    // Export.
    cancel.check()?;
    let t = Instant::now();
    let scene = Scene { camera: Some(camera), assets };
    let glb = crate::export::export_glb(&scene).map_err(PipelineError::Encode)?;
    done(Stage::Export, t, Some("core:gltf_io".to_owned()), format!("{} assets, {} bytes", scene.assets.len(), glb.len()), &mut stages);

    let enc = |e: image::ImageError| PipelineError::Encode(e.to_string());
    let mut files = vec![
        (AssetFile::Photo, input::to_png(&DynamicImage::ImageRgb8(photo)).map_err(enc)?),
        (AssetFile::Mask, input::to_png(&DynamicImage::ImageLuma8(mask)).map_err(enc)?),
        (AssetFile::Depth, input::depth_to_png16(&depth, STORED_DEPTH_SCALE_M).map_err(enc)?),
        (AssetFile::PointCloud, ply),
        (AssetFile::SceneGlb, glb),
    ];
    if let Some(bg) = object_free {
        files.push((AssetFile::ObjectFreePhoto, input::to_png(&DynamicImage::ImageRgb8(scene_stages::from_rgba(&bg))).map_err(enc)?));
    }
    let document = SceneDocument {
        width: w,
        height: h,
        camera,
        camera_source,
        depth_source,
        foreground_fraction,
        point_count: cloud.points.len(),
        foreground_point_count: fg_points,
        stages,
        instances: instance_docs,
        background_scale,
        assets: files.iter().map(|(a, _)| a.file_name().to_owned()).collect(),
        scene,
    };
    Ok(PipelineOutput { document, files, instance_masks, instances, depth_m: depth_f.data })
}
