//! What the optimiser is given (one instance's problem, progress and cancellation) and what it
//! returns.

use crate::geom::camera::PinholeCamera;
use crate::geom::chamfer::ChamferTerms;
use crate::geom::depth::DepthImage;
use crate::geom::nn::NnError;
use crate::geom::plane::Plane;
use crate::geom::pointcloud::{PointSet, PointSetError};
use crate::geom::pose::Similarity;
use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};
use std::sync::atomic::AtomicBool;

/// Scene depth and this instance's mask, for occlusion by other objects (visibility-aware mode).
#[derive(Debug, Clone, Copy)]
pub struct Occlusion<'a> {
    /// The full scene depth map (metres, camera frame of [`LayoutProblem::camera`]).
    pub depth: &'a DepthImage,
    /// This instance's mask, one flag per pixel.
    pub instance_mask: &'a [bool],
    /// The plane the instance stands on ([`support_plane`](crate::layout::support_plane)), for
    /// the refinement's contact term ([`RefineConfig::support_weight`](crate::layout::RefineConfig::support_weight)).
    pub support: Option<Plane>,
}

/// One instance to place.
#[derive(Debug, Clone, Copy)]
pub struct LayoutProblem<'a> {
    /// Asset surface points in the object frame and the asset's units (normals optional).
    pub model: &'a PointSet,
    /// Target points in the camera frame (metres).
    pub target: &'a [Vec3],
    pub camera: PinholeCamera,
    pub occlusion: Option<Occlusion<'a>>,
}

/// Progress of a run, reported through the callback.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LayoutProgress {
    pub epoch: usize,
    pub epochs: usize,
    pub iteration: usize,
    pub iterations_per_epoch: usize,
    pub loss: f32,
    /// Epochs finished so far (over all workers).
    pub epochs_done: usize,
}

/// Progress callback and cancellation flag.
#[derive(Default)]
pub struct LayoutControl<'a> {
    pub progress: Option<&'a mut (dyn FnMut(LayoutProgress) + Send)>,
    /// When set to true, every epoch stops at its next iteration; the result is still returned
    /// (best of what ran) with `cancelled = true`.
    pub cancel: Option<&'a AtomicBool>,
}

impl std::fmt::Debug for LayoutControl<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LayoutControl")
            .field("progress", &self.progress.is_some())
            .field("cancel", &self.cancel)
            .finish()
    }
}

/// What one epoch (restart) did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochReport {
    pub initial_rotation: Quat,
    /// The epoch's final pose.
    pub camera_from_object: Similarity,
    /// Loss at the final parameters (3D + 2D when the schedule has a 2D phase).
    pub final_loss: f32,
    pub final_cd3d: ChamferTerms,
    pub final_cd2d: ChamferTerms,
    /// Optimiser steps taken (= iterations_per_epoch unless stopped early or cancelled).
    pub iterations_run: usize,
    /// Of which with the 2D term.
    pub iterations_2d: usize,
    /// Loss per iteration (every `history_stride`-th).
    pub loss_history: Vec<f32>,
    /// Number of model points counted in the model-to-target half at the end.
    pub visible_points: usize,
}

/// Result of [`optimize_layout`](crate::layout::optimize_layout).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LayoutResult {
    /// The best epoch's pose: asset points (own units) to camera-frame metres.
    pub camera_from_object: Similarity,
    pub loss: f32,
    pub best_epoch: usize,
    pub epochs: Vec<EpochReport>,
    pub cancelled: bool,
    pub model_points_used: usize,
    pub target_points_used: usize,
    /// With [`RefineConfig::enabled`](crate::layout::RefineConfig::enabled): the best epoch's pose before the refinement.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unrefined_camera_from_object: Option<Similarity>,
}

impl LayoutResult {
    /// Total optimiser steps over all epochs.
    pub fn total_iterations(&self) -> usize {
        self.epochs.iter().map(|e| e.iterations_run).sum()
    }
}

/// Errors of the layout optimiser.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LayoutError {
    #[error("invalid layout config: {0}")]
    InvalidConfig(String),
    #[error("model points: {0}")]
    Model(PointSetError),
    #[error("target points: {0}")]
    Target(PointSetError),
    #[error("target points lie behind the camera")]
    TargetBehindCamera,
    #[error("nearest-neighbour index: {0}")]
    Nn(#[from] NnError),
    #[error("occlusion depth/mask does not match the camera size")]
    OcclusionSize,
}
