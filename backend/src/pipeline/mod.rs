//! The pipeline orchestrator: the one code path used by the server's workers and by
//! `zeroscene generate`.
//!
//! Stages run in the order of [`Stage::ALL`]. Each reports progress ([`Progress`]: stage, overall
//! fraction, message, which implementation ran) to a [`ProgressSink`] and checks the
//! [`CancelToken`] between steps. Stages whose implementation does not exist in this build are
//! not faked: they appear in the scene document with status `not_available` and a reason.

pub mod pointcloud;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use image::{DynamicImage, GrayImage, RgbImage};
use serde::{Deserialize, Serialize};
use zeroscene_core::camera::PinholeCamera;
use zeroscene_core::scene::Scene;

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
            Stage::PointCloud => (0.7, 0.8),
            Stage::Instances => (0.8, 0.84),
            Stage::Meshes => (0.84, 0.88),
            Stage::Layout => (0.88, 0.92),
            Stage::Background => (0.92, 0.96),
            Stage::Export => (0.96, 1.0),
        }
    }

    /// Why a stage is not run by this build, or `None` when it is.
    pub fn unavailable_reason(self) -> Option<&'static str> {
        match self {
            Stage::Instances => Some("instance splitting and amodal completion are not available in this build"),
            Stage::Meshes => Some("per-instance image-to-3D is not available in this build (needs the instances stage)"),
            Stage::Layout => Some("layout optimisation is not available in this build (needs meshes)"),
            Stage::Background => Some("background plane fitting is not available in this build"),
            _ => None,
        }
    }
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
}

/// Status of one stage in the scene document.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StageStatus {
    Done,
    NotAvailable,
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
}

impl AssetFile {
    pub const ALL: [AssetFile; 5] = [AssetFile::Photo, AssetFile::Mask, AssetFile::Depth, AssetFile::PointCloud, AssetFile::SceneGlb];

    pub fn file_name(self) -> &'static str {
        match self {
            AssetFile::Photo => "photo.png",
            AssetFile::Mask => "mask.png",
            AssetFile::Depth => "depth.png",
            AssetFile::PointCloud => "points.ply",
            AssetFile::SceneGlb => "scene.glb",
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
    /// `user` when the intrinsics were uploaded, else `assumed_fov_60`.
    pub camera_source: String,
    /// `user` when a depth map was uploaded, else the implementation that estimated it.
    pub depth_source: String,
    /// Fraction of pixels in the foreground mask.
    pub foreground_fraction: f32,
    pub point_count: usize,
    pub foreground_point_count: usize,
    pub stages: Vec<StageReport>,
    /// Asset file names (fetch them at `/api/scenes/{id}/assets/{name}`).
    pub assets: Vec<String>,
    pub scene: Scene,
}

/// Everything a run produces.
#[derive(Debug, Clone)]
pub struct PipelineOutput {
    pub document: SceneDocument,
    pub files: Vec<(AssetFile, Vec<u8>)>,
}

/// Runs every stage on `input`.
///
/// # Errors
/// [`PipelineError`] for bad input (a client error), a failing model, or cancellation.
pub fn run(input: &PipelineInput, models: &Models, limits: &InputLimits, sink: &dyn ProgressSink, cancel: &CancelToken) -> Result<PipelineOutput, PipelineError> {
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
    let (camera, camera_source) = match input.intrinsics {
        Some(k) => (k.camera(w, h), "user".to_owned()),
        None => (PinholeCamera::from_fov_y(ASSUMED_FOV_Y_DEG.to_radians(), w, h), format!("assumed_fov_{}", ASSUMED_FOV_Y_DEG as u32)),
    };
    done(Stage::Decode, t, None, format!("{w}x{h} photo{}", if user_depth.is_some() { " with depth" } else { "" }), &mut stages);

    // Segment.
    cancel.check()?;
    let t = Instant::now();
    let seg_impl = models.segment.implementation();
    report(Stage::Segment, 0.0, "segmenting the foreground".to_owned(), Some(seg_impl.clone()));
    let mask: GrayImage = models.segment.segment(&photo)?;
    let fg_pixels = mask.pixels().filter(|p| p.0[0] > 127).count();
    let foreground_fraction = fg_pixels as f32 / (w as f32 * h as f32);
    done(Stage::Segment, t, Some(seg_impl), format!("{:.1}% of the pixels are foreground", 100.0 * foreground_fraction), &mut stages);

    // Depth.
    cancel.check()?;
    let t = Instant::now();
    let (depth, depth_source) = match user_depth {
        Some(d) => (d, "user".to_owned()),
        None => {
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
    let cloud = pointcloud::from_depth(&photo, &depth, &mask, &camera, MAX_POINT_CLOUD_POINTS);
    let fg_points = cloud.labels.iter().filter(|l| **l == 1).count();
    let ply = pointcloud::to_ply(&cloud);
    done(Stage::PointCloud, t, Some("core:pinhole-unproject".to_owned()), format!("{} points, {fg_points} in the foreground", cloud.points.len()), &mut stages);

    for stage in [Stage::Instances, Stage::Meshes, Stage::Layout, Stage::Background] {
        if let Some(reason) = stage.unavailable_reason() {
            report(stage, 1.0, format!("not available: {reason}"), None);
            stages.push(StageReport { stage, status: StageStatus::NotAvailable, implementation: None, message: reason.to_owned(), duration_ms: 0 });
        }
    }

    // Export.
    cancel.check()?;
    let t = Instant::now();
    let scene = Scene { camera: Some(camera), assets: Vec::new() };
    let glb = crate::export::export_glb(&scene).map_err(PipelineError::Encode)?;
    done(Stage::Export, t, Some("core:gltf_io".to_owned()), format!("{} assets, {} bytes", scene.assets.len(), glb.len()), &mut stages);

    let enc = |e: image::ImageError| PipelineError::Encode(e.to_string());
    let files = vec![
        (AssetFile::Photo, input::to_png(&DynamicImage::ImageRgb8(photo)).map_err(enc)?),
        (AssetFile::Mask, input::to_png(&DynamicImage::ImageLuma8(mask)).map_err(enc)?),
        (AssetFile::Depth, input::depth_to_png16(&depth, STORED_DEPTH_SCALE_M).map_err(enc)?),
        (AssetFile::PointCloud, ply),
        (AssetFile::SceneGlb, glb),
    ];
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
        assets: files.iter().map(|(a, _)| a.file_name().to_owned()).collect(),
        scene,
    };
    Ok(PipelineOutput { document, files })
}
