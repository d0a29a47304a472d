//! The pipeline's shared types: its input, options, errors, cancellation and progress sink
//! (used by the runner, the stages and the callers alike; this module uses none of them).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use zeroscene_api::pipeline::{AssetFile, Progress, SceneDocument, Stage};

use super::{photo_meta, scene_stages};
use crate::input::{InputError, Intrinsics};
use crate::models::ModelError;

/// Vertical field of view assumed when the user gives no intrinsics (degrees).
pub const ASSUMED_FOV_Y_DEG: f32 = zeroscene_core::geom::camera::DEFAULT_FOV_Y_DEG;
/// Most points written to the scene point cloud (pixels are subsampled on a regular grid).
pub const MAX_POINT_CLOUD_POINTS: usize = 400_000;

/// The overall fraction span of a stage (stages are weighted by typical cost).
pub fn stage_span(stage: Stage) -> (f32, f32) {
    match stage {
        Stage::Decode => (0.0, 0.05),
        Stage::Segment => (0.05, 0.6),
        Stage::Depth => (0.6, 0.7),
        Stage::PointCloud => (0.7, 0.72),
        Stage::Instances => (0.72, 0.76),
        Stage::Meshes => (0.76, 0.8),
        Stage::Layout => (0.8, 0.9),
        Stage::Background => (0.9, 0.96),
        Stage::Physics => (0.96, 0.97),
        Stage::Export => (0.97, 1.0),
    }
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
    /// `Err(Cancelled)` once cancelled.
    ///
    /// # Errors
    /// [`PipelineError::Cancelled`].
    pub fn check(&self) -> Result<(), PipelineError> {
        if self.is_cancelled() {
            Err(PipelineError::Cancelled)
        } else {
            Ok(())
        }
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
    /// A length the user knows in the photo: the metric scale without depth.
    pub known_length: Option<crate::input::KnownLength>,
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

/// Millimetres per unit of the stored depth PNG.
pub const STORED_DEPTH_SCALE_M: f32 = 0.001;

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
            self.scene.layout = l
                .clone()
                .with_schedule(epochs.unwrap_or(l.epochs), iterations_per_epoch.unwrap_or(l.iterations_per_epoch));
            // The background's single epoch follows the per-epoch iteration count.
            if let Some(it) = iterations_per_epoch {
                let b = &self.scene.background_layout;
                self.scene.background_layout = b.clone().with_schedule(b.epochs, it);
            }
        }
        self
    }

    /// Objects' volume from their silhouettes (`Auto`, the default: revolution, box, point
    /// reflection or inflation) or the previous slab (the relief's mirrored back, the depth
    /// prior's rounded card).
    pub fn set_object_shape(&mut self, shape: crate::input::ObjectShape) {
        let enabled = shape == crate::input::ObjectShape::Auto;
        self.scene.relief.shapes.enabled = enabled;
        self.scene.depth_prior.shapes.enabled = enabled;
    }
}
