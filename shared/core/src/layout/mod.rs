//! Layout optimisation (paper Sec. 3.1 "Layout Optimization", schedule in Sec. 4.1).
//!
//! For one instance: fit the similarity {T, R, S} that maps the asset's surface points `M`
//! (object frame, asset units) onto the instance's target point cloud `PC` (camera frame,
//! metres) by minimising
//! `L = l1 * CD3D(M, PC) + l2 * CD2D(Proj_C(M), Proj_C(PC))` with Adam.
//!
//! # Choices the paper leaves open (all are [`LayoutConfig`] fields)
//!
//! - **Parameterisation.** `p_cam = T + S * R * (p_obj - c_obj)` where `c_obj` is the centroid of
//!   the model points (so R and S act about the object's centre and do not move it). `T` is a
//!   camera-frame translation in metres. `R = exp([w]x) * R0`: `w` is an axis-angle (so(3))
//!   increment, initialised to 0, on top of a per-epoch base rotation `R0`; its gradient uses the
//!   closed-form left Jacobian of SO(3). `S = S0 * exp(rho)` ([`ScaleParam::Log`], default: an
//!   Adam step of 0.01 then changes the scale by about 1 %, whatever the asset's units) or
//!   `S = S0 * rho` ([`ScaleParam::Linear`]). Adam's learning rate is 0.01 for every group, as in
//!   the paper.
//! - **Initialisation.** `T` = centroid of the target points ([`LayoutConfig::init_push_back`]
//!   can move it back along the viewing ray by a fraction of the estimated object radius, off by
//!   default). `S0` = ratio of the target's and the model's bounding-box diagonals
//!   ([`ScaleInit::BoundingBoxDiagonal`], default) or of their RMS radii ([`ScaleInit::Pca`]), or
//!   a fixed value (e.g. 1 when the asset is known to be metric).
//! - **Epochs.** The paper's 20 epochs are 20 independent restarts that differ only by their base
//!   rotation `R0` ([`RotationInit::SuperFibonacci`]: `epochs` rotations spread uniformly over
//!   SO(3) by a super-Fibonacci spiral (Alexa, CVPR 2022), deterministic; or
//!   [`RotationInit::AroundAxis`]: yaws about an axis, e.g. the camera's up axis for upright
//!   assets; or given quaternions). Every epoch runs the full 2,000-iteration schedule from the
//!   same `T` and `S0`; the epoch whose loss at its final parameters is lowest is kept.
//!   Restarts run in parallel on a rayon pool under the `parallel` feature.
//! - **Distances.** Squared Euclidean distances inside both Chamfer means
//!   ([`DistanceKind::Squared`], PyTorch3D's convention), each direction averaged and the two
//!   summed (see [`crate::geom::chamfer`]).
//! - **2D units.** Projected points are in NDC-like units: `(u - W/2) / (min(W, H)/2)` for pixel
//!   `u` (same for `v`), so the shorter image side spans [-1, 1] (PyTorch3D's NDC scaling)
//!   ([`Units2d`]). The 2D term starts at iteration 1,200 of each epoch.
//! - **Point counts.** 2,048 model points (area-weighted surface samples, made by the caller) and
//!   at most 4,096 target points (seeded random subset), [`LayoutConfig::model_points`] and
//!   [`LayoutConfig::target_points`].
//! - **Outlier filter.** The target cloud is filtered when it is made (mask erosion, robust depth
//!   band, statistical outlier removal: [`crate::geom::depth::BackprojectConfig`]).
//! - **Nearest neighbours.** Exact. All indices over fixed sets are built once: the target in
//!   the camera frame (queried with the posed model points), the model in the object frame
//!   (queried with the target points mapped by the inverse similarity; a similarity keeps
//!   nearest neighbours, distances scale by S) and the projected target; only the projected
//!   model is re-indexed, in the 2D phase. [`NnSearch::Batched`] (default) queries
//!   [`ExactIndex3`] / [`ExactIndex2`] in batches of 32 spatially close query points (runs of
//!   the query set's own leaf order), each seeded with its neighbour of the previous iteration;
//!   [`NnSearch::Kiddo`] asks kiddo's k-d tree one query at a time (the reference). Both return
//!   the same neighbours and distances; only exact f32 distance ties may resolve to different
//!   (equally near) points. Results are gathered per query and summed in the query order, so
//!   the loss and gradient sums are the same whatever the search.
//!
//! # Beyond the paper: visibility-aware Chamfer ([`VisibilityConfig`], off in the paper config)
//!
//! With a partial view, the model-to-target half of the Chamfer loss pulls the model's hidden
//! back side onto the visible surface and shrinks the scale. With `visibility.enabled`, only the
//! model points that are visible under the current pose count in the model-to-target halves (3D
//! and 2D): front-facing (normal towards the camera; normals from the mesh samples, else PCA
//! estimates), not self-occluded (a coarse z-buffer over the projected points: a point is kept
//! when its depth is within a tolerance of the nearest depth in its cell), inside the image, and,
//! when the scene depth map and the instance mask are given in [`Occlusion`]: not behind another
//! surface's depth outside the mask, and not on an unobserved pixel of the mask (depth holes, the
//! rim removed by mask erosion), where the target cannot have a counterpart. A point projecting
//! outside the mask in front of the scene depth is kept: it is a real free-space violation. The
//! mask is recomputed every `every_n_iterations` iterations and at the final evaluation. The
//! target-to-model halves always use all model points.
//!
//! # Beyond the paper: the users' default removes the scale bias ([`RefineConfig`], issue 19)
//!
//! Measured one cause at a time (`examples/layout_bias.rs`, BENCHMARKS.md "Layout scale bias"):
//! on a partial view the paper's loss makes objects 10-20 % too small because (1) its
//! model-to-target half pulls the model's hidden back side onto the visible surface, (2) the
//! target is the eroded mask's depth, so the model's visible rim has no counterpart and is
//! pulled inward, in 3D and in the 2D term (whose target is the eroded target's projection),
//! and (3) the lowest paper loss prefers the shrunken fits, so the best epoch is picked by a
//! biased loss. [`LayoutConfig::user`] keeps the paper's schedule and then refines the
//! [`RefineConfig::candidates`] lowest-loss epochs with visible-only model-to-target halves
//! (observed pixels not dilated) and the whole instance mask as the 2D target, and keeps the
//! candidate whose refined loss is lowest. [`LayoutConfig::paper`] (the `--paper` flag) is the
//! paper's configuration exactly.
//!
//! # Early stopping ([`EarlyStopping`], off in the paper config)
//!
//! When enabled, a phase (3D-only, then 3D+2D) ends once the loss has not improved by a relative
//! `min_relative_improvement` for `patience` iterations.

use crate::geom::camera::{PinholeCamera, MIN_DEPTH_M};
use crate::geom::chamfer::{ChamferTerms, DistanceKind};
use crate::geom::depth::DepthImage;
use crate::geom::mesh::bounds_of;
use crate::geom::nn::{ExactIndex, ExactIndex2, ExactIndex3, KdTree2, KdTree3, Neighbour, NnError, MAX_BATCH};
use crate::geom::pointcloud::{centroid, covariance, estimate_normals, median_spacing, PointSet, PointSetError};
use crate::geom::pose::Similarity;
use crate::geom::sampling::subsample;
use glam::{Mat3, Quat, Vec2, Vec3};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};

/// Adam hyper-parameters (paper Sec. 4.1: lr 0.01 for translation, rotation and scale).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AdamConfig {
    pub lr_translation: f32,
    pub lr_rotation: f32,
    pub lr_scale: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self { lr_translation: 0.01, lr_rotation: 0.01, lr_scale: 0.01, beta1: 0.9, beta2: 0.999, eps: 1e-8 }
    }
}

/// How each epoch's base rotation `R0` is chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum RotationInit {
    /// `epochs` rotations spread over SO(3) (super-Fibonacci spiral), deterministic.
    SuperFibonacci,
    /// `epochs` rotations about `axis` (camera frame), evenly spaced, applied after `base`
    /// (`[x, y, z, w]`).
    AroundAxis { axis: [f32; 3], base: [f32; 4] },
    /// The identity for every epoch.
    Identity,
    /// Explicit quaternions `[x, y, z, w]`, used cyclically.
    Given { rotations: Vec<[f32; 4]> },
}

/// Initial scale `S0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "value")]
pub enum ScaleInit {
    /// Ratio of the bounding-box diagonals (target / model).
    BoundingBoxDiagonal,
    /// Ratio of the RMS radii about the centroids (sqrt of the covariance traces).
    Pca,
    /// A fixed value.
    Fixed(f32),
}

/// Initial translation `T0`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TranslationInit {
    /// The centroid of the target points (the paper's instances: the asset's own frame is
    /// unrelated to the camera's).
    #[default]
    TargetCentroid,
    /// The asset's points are already in the camera frame (e.g. a background plane mesh built
    /// from the scene's own points, paper Sec. 3.2): with `RotationInit::Identity` and
    /// `ScaleInit::Fixed(1.0)` the optimisation starts from the identity pose.
    AssetFrame,
}

/// How the scale is parameterised for Adam.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScaleParam {
    /// `S = S0 * exp(rho)`.
    Log,
    /// `S = S0 * rho`.
    Linear,
}

/// Which exact nearest-neighbour search the optimiser uses (both give the same neighbours;
/// only exact distance ties may resolve differently).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NnSearch {
    /// [`ExactIndex3`] / [`ExactIndex2`]: batched leaf-box search seeded by the previous
    /// iteration's neighbours (default; ~4x faster on the paper schedule, see BENCHMARKS.md).
    #[default]
    Batched,
    /// kiddo's k-d tree ([`crate::geom::nn::KdTree3`]), one query at a time: the reference.
    Kiddo,
}

/// Units of the projected points in the 2D Chamfer term.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Units2d {
    /// `(u - W/2) / (min(W, H) / 2)`: the shorter side spans [-1, 1].
    Ndc,
    /// Pixels.
    Pixels,
    /// Normalised image coordinates `x / z`, `y / z`.
    NormalizedImage,
}

/// Visibility-aware model-to-target Chamfer (see the module docs). Not in the paper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct VisibilityConfig {
    pub enabled: bool,
    /// Recompute the visible set every this many iterations.
    pub every_n_iterations: u32,
    /// Drop back-facing points (normal . view ray >= `-min_facing_cos`).
    pub use_normals: bool,
    pub min_facing_cos: f32,
    /// Drop self-occluded points with a z-buffer over the projected points.
    pub zbuffer: bool,
    /// z-buffer cell size in units of the projected model point spacing.
    pub cell_size_factor: f32,
    /// Depth tolerance in units of the (scaled) model point spacing.
    pub depth_tolerance_factor: f32,
    /// With [`Occlusion`]: a point is occluded when the scene depth at its pixel (outside this
    /// instance's mask) is closer than its depth minus this (metres).
    pub occlusion_tolerance_m: f32,
    /// When fewer points than this fraction are visible, all points are used.
    pub min_visible_fraction: f32,
}

impl Default for VisibilityConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            every_n_iterations: 20,
            use_normals: true,
            min_facing_cos: 0.0,
            zbuffer: true,
            cell_size_factor: 2.0,
            depth_tolerance_factor: 3.0,
            occlusion_tolerance_m: 0.01,
            min_visible_fraction: 0.05,
        }
    }
}

/// Optional early stopping per phase (off in the paper config).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EarlyStopping {
    pub enabled: bool,
    pub patience: u32,
    pub min_relative_improvement: f32,
}

impl Default for EarlyStopping {
    fn default() -> Self {
        Self { enabled: false, patience: 200, min_relative_improvement: 1e-4 }
    }
}

/// Beyond the paper (issue 19): a final refinement of the best epoch's pose that removes the
/// paper loss's scale bias on partial views. Off in the paper config, on in
/// [`LayoutConfig::user`].
///
/// From the best epoch's parameters, `iterations` more Adam steps (learning rate `lr` for every
/// group, falling linearly to a tenth) on
/// `lambda_3d * (CD3D_visible(M, PC)) + lambda_2d * CD2D(Proj(M), Silhouette)` where
/// - the model-to-target 3D half counts only the model points visible under the current pose
///   whose pixel produced a target point (the [`VisibilityConfig`] tests, with the observed
///   pixels not dilated: model points on the rim removed by mask erosion or on depth holes have
///   no counterpart and would pull the model inward); the target-to-model half counts all
///   target points against all model points;
/// - the 2D target is the instance's whole mask (`silhouette`: every mask pixel, not only those
///   that survived erosion and depth filtering), its model-to-mask half counts every projected
///   model point in the image that is not behind another surface (back-facing and
///   self-occluded points too: they project inside the object's own silhouette).
///
/// Needs [`Occlusion`] (scene depth and mask) for the silhouette and the occlusion tests;
/// without it the 2D target is the projected target points, as in the paper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RefineConfig {
    pub enabled: bool,
    pub iterations: usize,
    pub lr: f32,
    pub lambda_3d: f32,
    pub lambda_2d: f32,
    /// The 2D target is the instance mask's pixels (else the projected target points).
    pub silhouette: bool,
    /// Recompute the visible set every this many iterations.
    pub every_n_iterations: u32,
    /// Refine the epochs with the lowest paper loss, this many, and keep the one with the lowest
    /// refined loss (the paper loss prefers shrunken fits, so its best epoch can be the wrong
    /// one; the refined loss does not).
    pub candidates: usize,
    /// Also refine each candidate from its scale times this factor (a partly occluded
    /// instance's target underestimates its size, and so the initial scale). Off by default.
    pub extra_scale_start: Option<f32>,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self { enabled: false, iterations: 400, lr: 0.002, lambda_3d: 1.0, lambda_2d: 0.05, silhouette: true, every_n_iterations: 10, candidates: 5, extra_scale_start: None }
    }
}

/// Configuration of the layout optimiser. `Default` is the paper's (Sec. 3.1, Sec. 4.1): Adam
/// lr 0.01, l1 = 1, l2 = 0.05, 20 epochs x 2,000 iterations, 2D term from iteration 1,200, best
/// epoch kept. The other fields are our documented choices (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LayoutConfig {
    pub adam: AdamConfig,
    /// Weight of the 3D Chamfer term (paper: 1).
    pub lambda_3d: f32,
    /// Weight of the 2D projected Chamfer term (paper: 0.05).
    pub lambda_2d: f32,
    /// Independent restarts (paper: 20).
    pub epochs: usize,
    /// Iterations per epoch (paper: 2,000).
    pub iterations_per_epoch: usize,
    /// First iteration that adds the 2D term (paper: 1,200).
    pub start_2d_iteration: usize,
    pub distance: DistanceKind,
    pub units_2d: Units2d,
    pub rotation_init: RotationInit,
    pub scale_init: ScaleInit,
    pub scale_param: ScaleParam,
    /// Where the initial translation `T` comes from (default: the target centroid).
    pub translation_init: TranslationInit,
    /// Move the initial translation back along the viewing ray by this fraction of the estimated
    /// object radius (0 = target centroid; [`TranslationInit::TargetCentroid`] only).
    pub init_push_back: f32,
    /// Model points used (a seeded subset when the given set is larger).
    pub model_points: usize,
    /// Target points used (a seeded subset when the given set is larger).
    pub target_points: usize,
    pub seed: u64,
    pub visibility: VisibilityConfig,
    pub early_stopping: EarlyStopping,
    /// Final refinement (beyond the paper, off in [`LayoutConfig::paper`]).
    pub refine: RefineConfig,
    /// Nearest-neighbour search (exact either way; not a choice of the paper).
    pub nn_search: NnSearch,
    /// Keep every n-th iteration's loss in the history (1 = all).
    pub history_stride: usize,
    /// Call the progress callback every this many iterations.
    pub progress_every: usize,
}

impl Default for LayoutConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl LayoutConfig {
    /// The paper's schedule (Sec. 4.1) with our documented defaults for the rest.
    pub fn paper() -> Self {
        Self {
            adam: AdamConfig::default(),
            lambda_3d: 1.0,
            lambda_2d: 0.05,
            epochs: 20,
            iterations_per_epoch: 2000,
            start_2d_iteration: 1200,
            distance: DistanceKind::Squared,
            units_2d: Units2d::Ndc,
            rotation_init: RotationInit::SuperFibonacci,
            scale_init: ScaleInit::BoundingBoxDiagonal,
            scale_param: ScaleParam::Log,
            translation_init: TranslationInit::TargetCentroid,
            init_push_back: 0.0,
            model_points: 2048,
            target_points: 4096,
            seed: 0,
            visibility: VisibilityConfig::default(),
            early_stopping: EarlyStopping::default(),
            refine: RefineConfig::default(),
            nn_search: NnSearch::Batched,
            history_stride: 1,
            progress_every: 100,
        }
    }

    /// The paper config with the visibility-aware model-to-target half switched on.
    pub fn paper_visibility_aware() -> Self {
        let mut c = Self::paper();
        c.visibility.enabled = true;
        c
    }

    /// The users' default (server, page, `layout` and `eval` without `--paper`): the paper's
    /// schedule and loss, then the unbiased refinement of [`RefineConfig`] (issue 19). The paper
    /// configuration is [`LayoutConfig::paper`].
    pub fn user() -> Self {
        let mut c = Self::paper();
        c.refine.enabled = true;
        c
    }

    /// A shortened schedule with the same proportions (2D term from 60 % of each epoch; the
    /// refinement, when on, a fifth of an epoch's iterations for at most a quarter of the epochs,
    /// as 400 for 5 of the paper's 20 x 2,000).
    pub fn with_schedule(mut self, epochs: usize, iterations_per_epoch: usize) -> Self {
        self.epochs = epochs;
        self.iterations_per_epoch = iterations_per_epoch;
        self.start_2d_iteration = iterations_per_epoch * 3 / 5;
        self.refine.iterations = (iterations_per_epoch / 5).max(1);
        self.refine.candidates = epochs.div_ceil(4).max(1);
        self
    }

    fn validate(&self) -> Result<(), LayoutError> {
        let bad = |m: &str| Err(LayoutError::InvalidConfig(m.to_owned()));
        if self.epochs == 0 || self.iterations_per_epoch == 0 {
            return bad("epochs and iterations_per_epoch must be positive");
        }
        let a = &self.adam;
        if !(a.lr_translation >= 0.0 && a.lr_rotation >= 0.0 && a.lr_scale >= 0.0 && a.eps > 0.0) {
            return bad("learning rates must be >= 0 and eps > 0");
        }
        if !(0.0..1.0).contains(&a.beta1) || !(0.0..1.0).contains(&a.beta2) {
            return bad("Adam betas must be in [0, 1)");
        }
        if !(self.lambda_3d >= 0.0 && self.lambda_2d >= 0.0) {
            return bad("loss weights must be >= 0");
        }
        if self.model_points == 0 || self.target_points == 0 {
            return bad("point counts must be positive");
        }
        if let ScaleInit::Fixed(s) = self.scale_init {
            if !(s.is_finite() && s > 0.0) {
                return bad("a fixed initial scale must be positive");
            }
        }
        if let RotationInit::Given { rotations } = &self.rotation_init {
            if rotations.is_empty() {
                return bad("rotation_init.given needs at least one rotation");
            }
        }
        if self.visibility.every_n_iterations == 0 {
            return bad("visibility.every_n_iterations must be positive");
        }
        let r = &self.refine;
        let non_negative = |v: f32| v >= 0.0;
        if r.enabled && (r.every_n_iterations == 0 || r.candidates == 0 || ![r.lr, r.lambda_3d, r.lambda_2d].into_iter().all(non_negative)) {
            return bad("refine: every_n_iterations and candidates must be positive, lr and weights >= 0");
        }
        Ok(())
    }
}

/// Scene depth and this instance's mask, for occlusion by other objects (visibility-aware mode).
#[derive(Debug, Clone, Copy)]
pub struct Occlusion<'a> {
    /// The full scene depth map (metres, camera frame of [`LayoutProblem::camera`]).
    pub depth: &'a DepthImage,
    /// This instance's mask, one flag per pixel.
    pub instance_mask: &'a [bool],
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
pub struct Progress {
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
    pub progress: Option<&'a mut (dyn FnMut(Progress) + Send)>,
    /// When set to true, every epoch stops at its next iteration; the result is still returned
    /// (best of what ran) with `cancelled = true`.
    pub cancel: Option<&'a AtomicBool>,
}

impl std::fmt::Debug for LayoutControl<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LayoutControl").field("progress", &self.progress.is_some()).field("cancel", &self.cancel).finish()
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

/// Result of [`optimize_layout`].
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
    /// With [`RefineConfig::enabled`]: the best epoch's pose before the refinement.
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

/// Maps camera points to the configured 2D units: `u = kx * x / z + ox`, `v = ky * y / z + oy`.
#[derive(Debug, Clone, Copy)]
struct Projector {
    kx: f32,
    ky: f32,
    ox: f32,
    oy: f32,
}

impl Projector {
    fn new(camera: &PinholeCamera, units: Units2d) -> Self {
        match units {
            Units2d::Pixels => Self { kx: camera.fx, ky: camera.fy, ox: camera.cx, oy: camera.cy },
            Units2d::NormalizedImage => Self { kx: 1.0, ky: 1.0, ox: 0.0, oy: 0.0 },
            Units2d::Ndc => {
                let half = 0.5 * camera.width.min(camera.height) as f32;
                let (w2, h2) = (0.5 * camera.width as f32, 0.5 * camera.height as f32);
                Self { kx: camera.fx / half, ky: camera.fy / half, ox: (camera.cx - w2) / half, oy: (camera.cy - h2) / half }
            }
        }
    }

    #[inline]
    fn project(&self, p: Vec3) -> Vec2 {
        Vec2::new(self.kx * p.x / p.z + self.ox, self.ky * p.y / p.z + self.oy)
    }

    /// `J^T g` for `J = d project / d p`.
    #[inline]
    fn pull_back(&self, p: Vec3, g: Vec2) -> Vec3 {
        let iz = 1.0 / p.z;
        Vec3::new(self.kx * iz * g.x, self.ky * iz * g.y, -(self.kx * p.x * g.x + self.ky * p.y * g.y) * iz * iz)
    }
}

/// Everything fixed over a run.
struct Prepared {
    /// Model points minus their centroid (object frame).
    x: Vec<Vec3>,
    /// Object-frame unit normals (empty when unavailable).
    normals: Vec<Vec3>,
    /// Fixed index over `x` (object frame).
    model_index: ExactIndex3,
    model_centroid: Vec3,
    /// Median model point spacing (object units).
    spacing: f32,
    target: Vec<Vec3>,
    /// Fixed index over `target` (camera frame).
    target_index: ExactIndex3,
    target_2d: Vec<Vec2>,
    target_2d_index: Option<ExactIndex2>,
    /// kiddo trees over the same sets, with [`NnSearch::Kiddo`].
    kiddo: Option<KiddoTrees>,
    /// Pixels that produced a target point (dilated by 1 px), when [`Occlusion`] is given.
    observed: Option<Vec<bool>>,
    /// The same, not dilated (the refinement's visibility).
    observed_strict: Option<Vec<bool>>,
    /// The instance mask's pixels in 2D units and their index (refinement silhouette), when
    /// [`Occlusion`] is given and the refinement is on.
    silhouette: Option<(Vec<Vec2>, ExactIndex2)>,
    proj: Projector,
    camera: PinholeCamera,
    t0: Vec3,
    s0: f32,
}

/// Parameters optimised by Adam.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    pub translation: Vec3,
    pub rotation_increment: Vec3,
    pub rho: f32,
}

/// Loss parts at one evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LossParts {
    pub loss: f32,
    pub cd3d: ChamferTerms,
    pub cd2d: ChamferTerms,
}

/// Gradient of the loss with respect to [`Params`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ParamGrad {
    pub translation: Vec3,
    pub rotation_increment: Vec3,
    pub rho: f32,
}

/// Reusable buffers of one epoch.
struct Scratch {
    p: Vec<Vec3>,
    g: Vec<Vec3>,
    u: Vec<Vec2>,
    u_valid_idx: Vec<u32>,
    u_valid: Vec<Vec2>,
    /// Each query's neighbour at the previous iteration: the search hint (speed only, the
    /// answers are exact whatever the hint; see [`ExactIndex3`]).
    nn_model_to_target: Vec<Neighbour>,
    nn_target_to_model: Vec<Neighbour>,
    nn_model_to_target_2d: Vec<Neighbour>,
    /// Indices into the valid projected model points (`u_valid`).
    nn_target_to_model_2d: Vec<Neighbour>,
    /// Index over the projected model points, rebuilt at every 2D iteration.
    model_2d_index: Option<ExactIndex2>,
    raw_2d: Vec<[f32; 2]>,
}

impl Scratch {
    fn new(n: usize, n_target: usize) -> Self {
        Self {
            p: vec![Vec3::ZERO; n],
            g: vec![Vec3::ZERO; n],
            u: vec![Vec2::ZERO; n],
            u_valid_idx: Vec::new(),
            u_valid: Vec::new(),
            nn_model_to_target: vec![NO_NEIGHBOUR; n],
            nn_target_to_model: vec![NO_NEIGHBOUR; n_target],
            nn_model_to_target_2d: vec![NO_NEIGHBOUR; n],
            nn_target_to_model_2d: vec![NO_NEIGHBOUR; n_target],
            model_2d_index: None,
            raw_2d: Vec::with_capacity(n),
        }
    }
}

/// Not yet resolved (no hint).
const NO_NEIGHBOUR: Neighbour = Neighbour { index: usize::MAX, distance_sq: f32::INFINITY };

/// Queries per [`ExactIndex::nearest_batch`] call.
const BATCH: usize = 32;

/// kiddo's trees over the fixed sets ([`NnSearch::Kiddo`]).
struct KiddoTrees {
    model: KdTree3,
    target: KdTree3,
    target_2d: Option<KdTree2>,
}

/// One query at a time against a kiddo tree (the reference search).
trait ReferenceSearch<const K: usize> {
    fn nearest_one(&self, q: &[f32; K]) -> Neighbour;
}

impl ReferenceSearch<3> for KdTree3 {
    fn nearest_one(&self, q: &[f32; 3]) -> Neighbour {
        self.nearest(Vec3::from_array(*q))
    }
}

impl ReferenceSearch<2> for KdTree2 {
    fn nearest_one(&self, q: &[f32; 2]) -> Neighbour {
        self.nearest(Vec2::from_array(*q))
    }
}

/// Exact nearest neighbours in `index` of the queries `query(i)` (`None`: skipped), in batches
/// of consecutive entries of `order` (a spatially compact order of the query slots). `out[i]`
/// holds the previous answer of slot `i` on input (the search hint) and the answer on output.
/// With `reference` (kiddo), each query goes to it instead, one at a time.
fn nearest_in_batches<const K: usize>(
    index: &ExactIndex<K>,
    reference: Option<&dyn ReferenceSearch<K>>,
    order: &[u32],
    mut query: impl FnMut(usize) -> Option<[f32; K]>,
    out: &mut [Neighbour],
) {
    let mut qs = [[0.0f32; K]; MAX_BATCH];
    let mut res = [NO_NEIGHBOUR; MAX_BATCH];
    let mut slots = [0usize; MAX_BATCH];
    if let Some(tree) = reference {
        for (i, o) in out.iter_mut().enumerate() {
            if let Some(q) = query(i) {
                *o = tree.nearest_one(&q);
            }
        }
        return;
    }
    for chunk in order.chunks(BATCH) {
        let mut nb = 0;
        for &i in chunk {
            let i = i as usize;
            if let Some(q) = query(i) {
                qs[nb] = q;
                res[nb] = out[i];
                slots[nb] = i;
                nb += 1;
            }
        }
        index.nearest_batch(&qs[..nb], &mut res[..nb]);
        for b in 0..nb {
            out[slots[b]] = res[b];
        }
    }
}

/// Left Jacobian of SO(3) at `w`.
fn so3_left_jacobian(w: Vec3) -> Mat3 {
    let theta = w.length();
    let k = Mat3::from_cols(Vec3::new(0.0, w.z, -w.y), Vec3::new(-w.z, 0.0, w.x), Vec3::new(w.y, -w.x, 0.0));
    let (a, b) = if theta < 1e-4 {
        (0.5 - theta * theta / 24.0, 1.0 / 6.0 - theta * theta / 120.0)
    } else {
        ((1.0 - theta.cos()) / (theta * theta), (theta - theta.sin()) / (theta * theta * theta))
    };
    Mat3::IDENTITY + k * a + k * k * b
}

/// Which terms an evaluation counts (the paper's, or the refinement's).
#[derive(Clone, Copy)]
struct Terms<'a> {
    /// Model points counted in the 3D model-to-target half (`None`: all).
    visible: Option<&'a [bool]>,
    /// Model points counted in the 2D model-to-target half (`None`: as `visible`).
    visible_2d: Option<&'a [bool]>,
    use_2d: bool,
    l1: f32,
    l2: f32,
    /// The 2D target and its index, instead of the projected target points.
    target_2d: Option<(&'a [Vec2], &'a ExactIndex2)>,
}

impl Prepared {
    fn new(problem: &LayoutProblem<'_>, config: &LayoutConfig) -> Result<Self, LayoutError> {
        problem.model.validate().map_err(LayoutError::Model)?;
        PointSet::new(problem.target.to_vec()).validate().map_err(LayoutError::Target)?;
        let model = subsample(problem.model, config.model_points, config.seed ^ 0x6d6f_6465_6c00);
        let target_set = subsample(&PointSet::new(problem.target.to_vec()), config.target_points, config.seed ^ 0x7461_7267_6574);
        let target = target_set.points;
        if target.iter().any(|p| p.z <= MIN_DEPTH_M) {
            return Err(LayoutError::TargetBehindCamera);
        }
        if let Some(occ) = problem.occlusion {
            let n = (problem.camera.width as usize) * (problem.camera.height as usize);
            if occ.depth.width != problem.camera.width || occ.depth.height != problem.camera.height || occ.instance_mask.len() != n {
                return Err(LayoutError::OcclusionSize);
            }
        }
        let model_centroid = centroid(&model.points).unwrap_or(Vec3::ZERO);
        let x: Vec<Vec3> = model.points.iter().map(|&p| p - model_centroid).collect();
        let normals = if model.has_normals() {
            model.normals.clone()
        } else if (config.visibility.enabled || config.refine.enabled) && config.visibility.use_normals && x.len() >= 4 {
            estimate_normals(&x, 12)?
        } else {
            Vec::new()
        };
        let model_index = ExactIndex3::from_vec3(&x)?;
        let spacing = median_spacing(&x)?;
        let target_index = ExactIndex3::from_vec3(&target)?;
        let proj = Projector::new(&problem.camera, config.units_2d);
        let target_2d: Vec<Vec2> = target.iter().map(|&p| proj.project(p)).collect();
        let target_2d_index = if config.lambda_2d > 0.0 { Some(ExactIndex2::from_vec2(&target_2d)?) } else { None };
        let kiddo = match config.nn_search {
            NnSearch::Batched => None,
            NnSearch::Kiddo => Some(KiddoTrees {
                model: KdTree3::new(&x)?,
                target: KdTree3::new(&target)?,
                target_2d: if config.lambda_2d > 0.0 { Some(KdTree2::new(&target_2d)?) } else { None },
            }),
        };

        let t_centroid = centroid(&target).unwrap_or(Vec3::Z);
        let s0 = match config.scale_init {
            ScaleInit::Fixed(s) => s,
            ScaleInit::BoundingBoxDiagonal => {
                let d = |pts: &[Vec3]| bounds_of(pts).map_or(0.0, |(lo, hi)| (hi - lo).length());
                ratio(d(&target), d(&x))
            }
            ScaleInit::Pca => {
                let r = |pts: &[Vec3]| covariance(pts).map_or(0.0, |c| (c.x_axis.x + c.y_axis.y + c.z_axis.z).max(0.0).sqrt());
                ratio(r(&target), r(&x))
            }
        };
        let observed_pixels = |dilate: i64| {
            problem.occlusion.map(|_| {
                let cam = &problem.camera;
                let (w, h) = (i64::from(cam.width), i64::from(cam.height));
                let mut obs = vec![false; (cam.width as usize) * (cam.height as usize)];
                for &q in problem.target {
                    if let Some(px) = cam.project(q) {
                        let (xi, yi) = (px.x.round() as i64, px.y.round() as i64);
                        for dy in -dilate..=dilate {
                            for dx in -dilate..=dilate {
                                let (xx, yy) = (xi + dx, yi + dy);
                                if xx >= 0 && yy >= 0 && xx < w && yy < h {
                                    obs[(yy * w + xx) as usize] = true;
                                }
                            }
                        }
                    }
                }
                obs
            })
        };
        let observed = observed_pixels(1);
        let observed_strict = if config.refine.enabled { observed_pixels(0) } else { None };
        let silhouette = match (problem.occlusion, config.refine.enabled && config.refine.silhouette) {
            (Some(occ), true) => {
                let cam = &problem.camera;
                let w = cam.width as usize;
                let mut px: Vec<Vec2> = occ
                    .instance_mask
                    .iter()
                    .enumerate()
                    .filter(|(_, &m)| m)
                    .map(|(i, _)| proj.project(cam.unproject(Vec2::new((i % w) as f32, (i / w) as f32), 1.0)))
                    .collect();
                if px.len() > config.target_points {
                    // A seeded subset, as for the target points.
                    let subset = subsample(&PointSet::new(px.iter().map(|u| u.extend(0.0)).collect()), config.target_points, config.seed ^ 0x7369_6c68);
                    px = subset.points.iter().map(|p| p.truncate()).collect();
                }
                if px.is_empty() {
                    None
                } else {
                    let index = ExactIndex2::from_vec2(&px)?;
                    Some((px, index))
                }
            }
            _ => None,
        };
        let radius = x.iter().map(|p| p.length()).fold(0.0f32, f32::max) * s0;
        let t0 = match config.translation_init {
            TranslationInit::TargetCentroid => t_centroid + t_centroid.normalize_or(Vec3::Z) * (config.init_push_back * radius),
            TranslationInit::AssetFrame => model_centroid,
        };
        Ok(Self {
            x,
            normals,
            model_index,
            model_centroid,
            spacing,
            target,
            target_index,
            target_2d,
            target_2d_index,
            kiddo,
            observed,
            observed_strict,
            silhouette,
            proj,
            camera: problem.camera,
            t0,
            s0,
        })
    }

    fn scale(&self, rho: f32, param: ScaleParam) -> f32 {
        match param {
            ScaleParam::Log => self.s0 * rho.exp(),
            ScaleParam::Linear => self.s0 * rho,
        }
    }

    fn rotation(params: &Params, base: Quat) -> Quat {
        (Quat::from_scaled_axis(params.rotation_increment) * base).normalize()
    }

    /// `camera_from_object` for parameters.
    fn similarity(&self, params: &Params, base: Quat, config: &LayoutConfig) -> Similarity {
        let r = Self::rotation(params, base);
        let s = self.scale(params.rho, config.scale_param);
        Similarity::new(r, params.translation - s * (r * self.model_centroid), s)
    }

    /// The visible mask under the current pose (see [`VisibilityConfig`]).
    fn visibility(&self, p: &[Vec3], rot: Quat, scale: f32, cfg: &VisibilityConfig, occ: Option<&Occlusion<'_>>) -> Vec<bool> {
        self.visibility_with(p, rot, scale, cfg, occ, self.observed.as_ref())
    }

    /// A camera-frame point's pixel, when it is in front of the camera and inside the image.
    fn image_pixel(&self, q: Vec3) -> Option<Vec2> {
        let cam = &self.camera;
        if q.z <= MIN_DEPTH_M {
            return None;
        }
        let px = Vec2::new(cam.fx * q.x / q.z + cam.cx, cam.fy * q.y / q.z + cam.cy);
        cam.contains(px).then_some(px)
    }

    /// The nearest pixel `(x, y)` of `px` and its index in the image (clamped to the image).
    fn pixel_index(&self, px: Vec2) -> (i64, i64, usize) {
        let cam = &self.camera;
        let (xi, yi) = (px.x.round() as i64, px.y.round() as i64);
        let idx = (yi.clamp(0, i64::from(cam.height) - 1) as usize) * (cam.width as usize) + xi.clamp(0, i64::from(cam.width) - 1) as usize;
        (xi, yi, idx)
    }

    /// Model points that can appear in the silhouette: in the image, in front of the camera and
    /// not behind another surface outside the instance mask.
    fn silhouette_visibility(&self, p: &[Vec3], cfg: &VisibilityConfig, occ: Option<&Occlusion<'_>>) -> Vec<bool> {
        p.iter()
            .map(|&q| {
                let Some(px) = self.image_pixel(q) else { return false };
                occ.is_none_or(|o| {
                    let (xi, yi, idx) = self.pixel_index(px);
                    o.instance_mask[idx] || !behind_other_surface(o, xi, yi, q.z, cfg.occlusion_tolerance_m)
                })
            })
            .collect()
    }

    fn visibility_with(
        &self,
        p: &[Vec3],
        rot: Quat,
        scale: f32,
        cfg: &VisibilityConfig,
        occ: Option<&Occlusion<'_>>,
        observed: Option<&Vec<bool>>,
    ) -> Vec<bool> {
        let cam = &self.camera;
        let n = p.len();
        let mut vis: Vec<bool> = (0..n)
            .map(|i| {
                let q = p[i];
                let Some(px) = self.image_pixel(q) else { return false };
                if cfg.use_normals && !self.normals.is_empty() {
                    let nrm = rot * self.normals[i];
                    if nrm.dot(q.normalize()) >= -cfg.min_facing_cos {
                        return false;
                    }
                }
                if let (Some(o), Some(observed)) = (occ, observed) {
                    let (xi, yi, idx) = self.pixel_index(px);
                    if o.instance_mask[idx] {
                        // On this instance: counted only where the sensor gave a target point
                        // (not in depth holes or the eroded rim).
                        if !observed[idx] {
                            return false;
                        }
                    } else if behind_other_surface(o, xi, yi, q.z, cfg.occlusion_tolerance_m) {
                        // Occluded. In front of the other surface it is a real error, kept.
                        return false;
                    }
                }
                true
            })
            .collect();
        if cfg.zbuffer {
            let z_mean = p.iter().map(|q| q.z).sum::<f32>() / n.max(1) as f32;
            let footprint_px = cam.fx * scale * self.spacing / z_mean.max(MIN_DEPTH_M);
            let cell = (cfg.cell_size_factor * footprint_px).max(1.0);
            let gw = ((cam.width as f32 / cell).ceil() as usize).max(1);
            let gh = ((cam.height as f32 / cell).ceil() as usize).max(1);
            let mut zmin = vec![f32::INFINITY; gw * gh];
            let cell_of = |q: Vec3| -> usize {
                let u = (cam.fx * q.x / q.z + cam.cx) / cell;
                let v = (cam.fy * q.y / q.z + cam.cy) / cell;
                (v.max(0.0) as usize).min(gh - 1) * gw + (u.max(0.0) as usize).min(gw - 1)
            };
            // All in-front points occlude (also back-facing ones: they are real surface).
            for q in p.iter().filter(|q| q.z > MIN_DEPTH_M) {
                let c = cell_of(*q);
                zmin[c] = zmin[c].min(q.z);
            }
            let tol = cfg.depth_tolerance_factor * scale * self.spacing;
            for i in 0..n {
                if vis[i] && p[i].z > zmin[cell_of(p[i])] + tol {
                    vis[i] = false;
                }
            }
        }
        let count = vis.iter().filter(|&&v| v).count();
        if (count as f32) < cfg.min_visible_fraction * n as f32 || count == 0 {
            vis.fill(true);
        }
        vis
    }

    /// Loss and gradient at `params` with the paper's terms; `visible` restricts the
    /// model-to-target halves.
    fn evaluate(
        &self,
        params: &Params,
        base: Quat,
        config: &LayoutConfig,
        visible: Option<&[bool]>,
        use_2d: bool,
        s: &mut Scratch,
    ) -> Result<(LossParts, ParamGrad), LayoutError> {
        let terms = Terms { visible, visible_2d: None, use_2d, l1: config.lambda_3d, l2: config.lambda_2d, target_2d: None };
        self.evaluate_terms(params, base, config, &terms, s)
    }

    /// Loss and gradient at `params` for the given [`Terms`].
    fn evaluate_terms(
        &self,
        params: &Params,
        base: Quat,
        config: &LayoutConfig,
        terms: &Terms<'_>,
        s: &mut Scratch,
    ) -> Result<(LossParts, ParamGrad), LayoutError> {
        let (visible, use_2d) = (terms.visible, terms.use_2d);
        let rot = Self::rotation(params, base);
        let r = Mat3::from_quat(rot);
        let scale = self.scale(params.rho, config.scale_param);
        let t = params.translation;
        let kind = config.distance;
        let (l1, l2) = (terms.l1, terms.l2);
        for (pi, &xi) in s.p.iter_mut().zip(&self.x) {
            *pi = t + scale * (r * xi);
        }
        s.g.fill(Vec3::ZERO);
        let is_vis = |i: usize| visible.is_none_or(|v| v[i]);
        let n_vis = (0..self.x.len()).filter(|&i| is_vis(i)).count().max(1) as f32;
        let nt = self.target.len() as f32;

        // 3D, model -> target (target tree fixed in the camera frame).
        let mut mt = 0.0f64;
        {
            let p = &s.p;
            nearest_in_batches(&self.target_index, self.kiddo.as_ref().map(|k| &k.target as _), self.model_index.leaf_order(), |i| is_vis(i).then(|| p[i].to_array()), &mut s.nn_model_to_target);
        }
        for i in 0..s.p.len() {
            if !is_vis(i) {
                continue;
            }
            let nn = s.nn_model_to_target[i];
            mt += f64::from(kind.value(nn.distance_sq));
            let v = s.p[i] - self.target[nn.index];
            s.g[i] += (l1 * kind.grad_factor(nn.distance_sq) / n_vis) * v;
        }
        // 3D, target -> model (model tree fixed in the object frame).
        let rt = r.transpose();
        let inv_s = 1.0 / scale;
        let mut tm = 0.0f64;
        {
            let target = &self.target;
            nearest_in_batches(&self.model_index, self.kiddo.as_ref().map(|k| &k.model as _), self.target_index.leaf_order(), |j| Some((inv_s * (rt * (target[j] - t))).to_array()), &mut s.nn_target_to_model);
        }
        for (j, &q) in self.target.iter().enumerate() {
            let nn = s.nn_target_to_model[j];
            let d2 = scale * scale * nn.distance_sq;
            tm += f64::from(kind.value(d2));
            let v = s.p[nn.index] - q;
            s.g[nn.index] += (l1 * kind.grad_factor(d2) / nt) * v;
        }
        let cd3d = ChamferTerms { a_to_b: (mt / f64::from(n_vis)) as f32, b_to_a: (tm / f64::from(nt)) as f32 };
        let mut cd2d = ChamferTerms::default();

        let (target_2d, target_2d_index, target_2d_kiddo): (&[Vec2], Option<&ExactIndex2>, Option<&KdTree2>) = match terms.target_2d {
            Some((t2, index)) => (t2, Some(index), None),
            None => (&self.target_2d, self.target_2d_index.as_ref(), self.kiddo.as_ref().and_then(|k| k.target_2d.as_ref())),
        };
        let is_vis_2d = |i: usize| terms.visible_2d.map_or_else(|| is_vis(i), |v| v[i]);
        if use_2d && l2 > 0.0 {
            if let Some(t2_index) = target_2d_index {
                if s.nn_target_to_model_2d.len() != target_2d.len() {
                    s.nn_target_to_model_2d = vec![NO_NEIGHBOUR; target_2d.len()];
                }
                s.u_valid.clear();
                s.u_valid_idx.clear();
                for i in 0..s.p.len() {
                    if s.p[i].z > MIN_DEPTH_M {
                        s.u[i] = self.proj.project(s.p[i]);
                        s.u_valid.push(s.u[i]);
                        s.u_valid_idx.push(i as u32);
                    }
                }
                if !s.u_valid.is_empty() {
                    let n2 = s.u_valid_idx.iter().filter(|&&i| is_vis_2d(i as usize)).count().max(1) as f32;
                    let mut mt2 = 0.0f64;
                    {
                        let (p, u) = (&s.p, &s.u);
                        let order = self.model_index.leaf_order();
                        nearest_in_batches(t2_index, target_2d_kiddo.map(|t| t as _), order, |i| (p[i].z > MIN_DEPTH_M && is_vis_2d(i)).then(|| u[i].to_array()), &mut s.nn_model_to_target_2d);
                    }
                    for &i in &s.u_valid_idx {
                        let i = i as usize;
                        if !is_vis_2d(i) {
                            continue;
                        }
                        let nn = s.nn_model_to_target_2d[i];
                        mt2 += f64::from(kind.value(nn.distance_sq));
                        let gu = (l2 * kind.grad_factor(nn.distance_sq) / n2) * (s.u[i] - target_2d[nn.index]);
                        s.g[i] += self.proj.pull_back(s.p[i], gu);
                    }
                    s.raw_2d.clear();
                    s.raw_2d.extend(s.u_valid.iter().map(|u| u.to_array()));
                    let model_2d_index = match s.model_2d_index.take() {
                        Some(mut index) => {
                            index.rebuild(&s.raw_2d)?;
                            index
                        }
                        None => ExactIndex2::new(&s.raw_2d)?,
                    };
                    let model_2d_kiddo = if target_2d_kiddo.is_some() { Some(KdTree2::new(&s.u_valid)?) } else { None };
                    nearest_in_batches(&model_2d_index, model_2d_kiddo.as_ref().map(|t| t as _), t2_index.leaf_order(), |j| Some(target_2d[j].to_array()), &mut s.nn_target_to_model_2d);
                    s.model_2d_index = Some(model_2d_index);
                    let nt2 = target_2d.len() as f32;
                    let mut tm2 = 0.0f64;
                    for (j, &q) in target_2d.iter().enumerate() {
                        let nn = s.nn_target_to_model_2d[j];
                        let i = s.u_valid_idx[nn.index] as usize;
                        tm2 += f64::from(kind.value(nn.distance_sq));
                        let gu = (l2 * kind.grad_factor(nn.distance_sq) / nt2) * (s.u[i] - q);
                        s.g[i] += self.proj.pull_back(s.p[i], gu);
                    }
                    cd2d = ChamferTerms { a_to_b: (mt2 / f64::from(n2)) as f32, b_to_a: (tm2 / f64::from(nt2)) as f32 };
                }
            }
        }

        let mut g_t = Vec3::ZERO;
        let mut torque = Vec3::ZERO;
        let mut g_s = 0.0f32;
        for (pi, gi) in s.p.iter().zip(&s.g) {
            let a = *pi - t;
            g_t += *gi;
            torque += a.cross(*gi);
            g_s += gi.dot(a);
        }
        g_s *= inv_s;
        let g_rho = match config.scale_param {
            ScaleParam::Log => scale * g_s,
            ScaleParam::Linear => self.s0 * g_s,
        };
        let g_w = so3_left_jacobian(params.rotation_increment).transpose() * torque;
        let loss = l1 * cd3d.total() + if use_2d { l2 * cd2d.total() } else { 0.0 };
        Ok((LossParts { loss, cd3d, cd2d }, ParamGrad { translation: g_t, rotation_increment: g_w, rho: g_rho }))
    }
}

/// Whether the scene depth at pixel `(x, y)` (outside the instance) is more than `tolerance`
/// closer than `z`: the point is behind another surface there.
fn behind_other_surface(o: &Occlusion<'_>, x: i64, y: i64, z: f32, tolerance: f32) -> bool {
    o.depth.valid_at(x, y).is_some_and(|d| d < z - tolerance)
}

fn ratio(a: f32, b: f32) -> f32 {
    if a > 0.0 && b > 0.0 && (a / b).is_finite() {
        a / b
    } else {
        1.0
    }
}

/// The base rotations of the epochs.
pub fn epoch_rotations(init: &RotationInit, epochs: usize) -> Vec<Quat> {
    match init {
        RotationInit::Identity => vec![Quat::IDENTITY; epochs],
        RotationInit::Given { rotations } => {
            (0..epochs).map(|e| Quat::from_array(rotations[e % rotations.len().max(1)]).normalize()).collect()
        }
        RotationInit::AroundAxis { axis, base } => {
            let axis = Vec3::from_array(*axis).normalize_or(Vec3::NEG_Y);
            let base = Quat::from_array(*base).normalize();
            (0..epochs)
                .map(|e| Quat::from_axis_angle(axis, std::f32::consts::TAU * e as f32 / epochs as f32) * base)
                .collect()
        }
        RotationInit::SuperFibonacci => super_fibonacci(epochs),
    }
}

/// `n` unit quaternions spread uniformly over SO(3) (Alexa, "Super-Fibonacci Spirals", 2022).
pub fn super_fibonacci(n: usize) -> Vec<Quat> {
    let phi = std::f64::consts::SQRT_2;
    let psi = 1.533_751_168_755_204_3_f64;
    (0..n)
        .map(|i| {
            let s = i as f64 + 0.5;
            let r = (s / n as f64).sqrt();
            let big_r = (1.0 - s / n as f64).sqrt();
            let alpha = std::f64::consts::TAU * s / phi;
            let beta = std::f64::consts::TAU * s / psi;
            Quat::from_xyzw(
                (r * alpha.sin()) as f32,
                (r * alpha.cos()) as f32,
                (big_r * beta.sin()) as f32,
                (big_r * beta.cos()) as f32,
            )
            .normalize()
        })
        .collect()
}

/// Adam state for the 7 parameters.
#[derive(Debug, Clone, Copy, Default)]
struct Adam {
    m: [f32; 7],
    v: [f32; 7],
    t: i32,
}

impl Adam {
    fn step(&mut self, params: &mut Params, grad: &ParamGrad, cfg: &AdamConfig) {
        self.t += 1;
        let g = [
            grad.translation.x,
            grad.translation.y,
            grad.translation.z,
            grad.rotation_increment.x,
            grad.rotation_increment.y,
            grad.rotation_increment.z,
            grad.rho,
        ];
        let lr = [cfg.lr_translation, cfg.lr_translation, cfg.lr_translation, cfg.lr_rotation, cfg.lr_rotation, cfg.lr_rotation, cfg.lr_scale];
        let bc1 = 1.0 - cfg.beta1.powi(self.t);
        let bc2 = 1.0 - cfg.beta2.powi(self.t);
        let mut delta = [0.0f32; 7];
        for k in 0..7 {
            let gk = if g[k].is_finite() { g[k] } else { 0.0 };
            self.m[k] = cfg.beta1 * self.m[k] + (1.0 - cfg.beta1) * gk;
            self.v[k] = cfg.beta2 * self.v[k] + (1.0 - cfg.beta2) * gk * gk;
            let m_hat = self.m[k] / bc1;
            let v_hat = self.v[k] / bc2;
            delta[k] = lr[k] * m_hat / (v_hat.sqrt() + cfg.eps);
        }
        params.translation -= Vec3::new(delta[0], delta[1], delta[2]);
        params.rotation_increment -= Vec3::new(delta[3], delta[4], delta[5]);
        params.rho -= delta[6];
    }
}

/// Shared progress state (callback behind a mutex so parallel epochs can report).
struct Reporter<'a, 'b> {
    callback: std::sync::Mutex<Option<&'b mut (dyn FnMut(Progress) + Send + 'a)>>,
    cancel: Option<&'b AtomicBool>,
    epochs_done: std::sync::atomic::AtomicUsize,
}

impl Reporter<'_, '_> {
    fn report(&self, p: Progress) {
        if let Ok(mut guard) = self.callback.lock() {
            if let Some(cb) = guard.as_mut() {
                cb(p);
            }
        }
    }

    fn cancelled(&self) -> bool {
        self.cancel.is_some_and(|c| c.load(Ordering::Relaxed))
    }
}

fn run_epoch(
    prep: &Prepared,
    config: &LayoutConfig,
    occ: Option<&Occlusion<'_>>,
    epoch: usize,
    base: Quat,
    reporter: &Reporter<'_, '_>,
) -> Result<EpochReport, LayoutError> {
    let iters = config.iterations_per_epoch;
    let start_2d = config.start_2d_iteration;
    let has_2d = config.lambda_2d > 0.0 && start_2d < iters;
    let initial_rho = match config.scale_param {
        ScaleParam::Log => 0.0,
        ScaleParam::Linear => 1.0,
    };
    let mut params = Params { translation: prep.t0, rotation_increment: Vec3::ZERO, rho: initial_rho };
    let mut adam = Adam::default();
    let mut scratch = Scratch::new(prep.x.len(), prep.target.len());
    let mut visible: Option<Vec<bool>> = None;
    let mut history = Vec::with_capacity(iters / config.history_stride.max(1) + 1);
    let (mut iterations_run, mut iterations_2d) = (0usize, 0usize);
    let mut best_phase_loss = f32::INFINITY;
    let mut since_best = 0u32;
    let mut it = 0usize;
    while it < iters {
        if reporter.cancelled() {
            break;
        }
        let use_2d = has_2d && it >= start_2d;
        if config.visibility.enabled && (it as u32).is_multiple_of(config.visibility.every_n_iterations) {
            let rot = Prepared::rotation(&params, base);
            let s = prep.scale(params.rho, config.scale_param);
            for (pi, &xi) in scratch.p.iter_mut().zip(&prep.x) {
                *pi = params.translation + s * (rot * xi);
            }
            visible = Some(prep.visibility(&scratch.p, rot, s, &config.visibility, occ));
        }
        let (parts, grad) = prep.evaluate(&params, base, config, visible.as_deref(), use_2d, &mut scratch)?;
        if it.is_multiple_of(config.history_stride.max(1)) {
            history.push(parts.loss);
        }
        adam.step(&mut params, &grad, &config.adam);
        iterations_run += 1;
        if use_2d {
            iterations_2d += 1;
        }
        if config.progress_every > 0 && it.is_multiple_of(config.progress_every) {
            reporter.report(Progress {
                epoch,
                epochs: config.epochs,
                iteration: it,
                iterations_per_epoch: iters,
                loss: parts.loss,
                epochs_done: reporter.epochs_done.load(Ordering::Relaxed),
            });
        }
        it += 1;
        if config.early_stopping.enabled {
            if parts.loss < best_phase_loss * (1.0 - config.early_stopping.min_relative_improvement) {
                best_phase_loss = parts.loss;
                since_best = 0;
            } else {
                since_best += 1;
            }
            if since_best >= config.early_stopping.patience {
                since_best = 0;
                best_phase_loss = f32::INFINITY;
                if has_2d && it < start_2d {
                    it = start_2d;
                } else {
                    break;
                }
            }
        }
        if has_2d && it == start_2d {
            // The loss changes definition at the phase boundary.
            best_phase_loss = f32::INFINITY;
            since_best = 0;
        }
    }
    // Final evaluation at the final parameters, with the full loss of the schedule.
    let rot = Prepared::rotation(&params, base);
    let s = prep.scale(params.rho, config.scale_param);
    if config.visibility.enabled {
        for (pi, &xi) in scratch.p.iter_mut().zip(&prep.x) {
            *pi = params.translation + s * (rot * xi);
        }
        visible = Some(prep.visibility(&scratch.p, rot, s, &config.visibility, occ));
    }
    let (parts, _) = prep.evaluate(&params, base, config, visible.as_deref(), has_2d, &mut scratch)?;
    let done = reporter.epochs_done.fetch_add(1, Ordering::Relaxed) + 1;
    reporter.report(Progress { epoch, epochs: config.epochs, iteration: iterations_run, iterations_per_epoch: iters, loss: parts.loss, epochs_done: done });
    Ok(EpochReport {
        initial_rotation: base,
        camera_from_object: prep.similarity(&params, base, config),
        final_loss: parts.loss,
        final_cd3d: parts.cd3d,
        final_cd2d: parts.cd2d,
        iterations_run,
        iterations_2d,
        loss_history: history,
        visible_points: visible.as_ref().map_or(prep.x.len(), |v| v.iter().filter(|&&b| b).count()),
    })
}

/// The refinement's terms: visible-only 3D model-to-target half, the silhouette (when there is
/// one) as the 2D target with its own visible set.
fn refine_terms<'a>(rc: &RefineConfig, silhouette: Option<(&'a [Vec2], &'a ExactIndex2)>, visible: &'a [bool], visible_2d: &'a [bool]) -> Terms<'a> {
    Terms { visible: Some(visible), visible_2d: silhouette.map(|_| visible_2d), use_2d: true, l1: rc.lambda_3d, l2: rc.lambda_2d, target_2d: silhouette }
}

/// The refinement phase of [`RefineConfig`] from `start`; returns the refined pose and its loss.
fn run_refinement(
    prep: &Prepared,
    config: &LayoutConfig,
    occ: Option<&Occlusion<'_>>,
    start: Similarity,
    cancel: Option<&AtomicBool>,
) -> Result<(Similarity, f32), LayoutError> {
    let rc = &config.refine;
    let base = start.rotation;
    let ratio = start.scale / prep.s0;
    let rho = match config.scale_param {
        ScaleParam::Log => ratio.max(1e-12).ln(),
        ScaleParam::Linear => ratio,
    };
    let mut params = Params { translation: start.transform_point(prep.model_centroid), rotation_increment: Vec3::ZERO, rho };
    let mut adam = Adam::default();
    let mut scratch = Scratch::new(prep.x.len(), prep.target.len());
    let silhouette = prep.silhouette.as_ref().map(|(t, i)| (t.as_slice(), i));
    let mut visible: Vec<bool> = Vec::new();
    let mut visible_2d: Vec<bool> = Vec::new();
    let update_visibility = |params: &Params, p: &mut Vec<Vec3>, visible: &mut Vec<bool>, visible_2d: &mut Vec<bool>| {
        let rot = Prepared::rotation(params, base);
        let s = prep.scale(params.rho, config.scale_param);
        for (pi, &xi) in p.iter_mut().zip(&prep.x) {
            *pi = params.translation + s * (rot * xi);
        }
        *visible = prep.visibility_with(p, rot, s, &config.visibility, occ, prep.observed_strict.as_ref());
        if silhouette.is_some() {
            *visible_2d = prep.silhouette_visibility(p, &config.visibility, occ);
        }
    };
    let mut p = vec![Vec3::ZERO; prep.x.len()];
    let iterations = rc.iterations;
    for it in 0..iterations {
        if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            break;
        }
        if (it as u32).is_multiple_of(rc.every_n_iterations) {
            update_visibility(&params, &mut p, &mut visible, &mut visible_2d);
        }
        let (_, grad) = prep.evaluate_terms(&params, base, config, &refine_terms(rc, silhouette, &visible, &visible_2d), &mut scratch)?;
        let lr = rc.lr * (1.0 - 0.9 * it as f32 / iterations.max(1) as f32);
        let adam_cfg = AdamConfig { lr_translation: lr, lr_rotation: lr, lr_scale: lr, ..config.adam };
        adam.step(&mut params, &grad, &adam_cfg);
    }
    update_visibility(&params, &mut p, &mut visible, &mut visible_2d);
    let (parts, _) = prep.evaluate_terms(&params, base, config, &refine_terms(rc, silhouette, &visible, &visible_2d), &mut scratch)?;
    Ok((prep.similarity(&params, base, config), parts.loss))
}

/// Runs only the refinement of [`RefineConfig`] on a finished result (e.g. the GPU kernel's,
/// which runs the paper schedule): the result's pose becomes the refined one and the earlier
/// pose is kept in [`LayoutResult::unrefined_camera_from_object`]. Does nothing when the
/// refinement is off.
///
/// # Errors
/// As [`optimize_layout`].
pub fn refine_layout(problem: &LayoutProblem<'_>, config: &LayoutConfig, result: LayoutResult, cancel: Option<&AtomicBool>) -> Result<LayoutResult, LayoutError> {
    if !config.refine.enabled || result.unrefined_camera_from_object.is_some() {
        return Ok(result);
    }
    config.validate()?;
    let prep = Prepared::new(problem, config)?;
    apply_refinement(&prep, config, problem.occlusion.as_ref(), result, cancel)
}

/// The refinement of a result: its pose becomes the best refined candidate's, `best_epoch` and
/// `loss` that candidate's epoch, and the epoch's own pose is kept as the unrefined one.
fn apply_refinement(
    prep: &Prepared,
    config: &LayoutConfig,
    occ: Option<&Occlusion<'_>>,
    mut result: LayoutResult,
    cancel: Option<&AtomicBool>,
) -> Result<LayoutResult, LayoutError> {
    let (pose, best_epoch) = refine_candidates(prep, config, occ, &result.epochs, cancel)?;
    result.unrefined_camera_from_object = Some(result.epochs[best_epoch].camera_from_object);
    result.camera_from_object = pose;
    result.best_epoch = best_epoch;
    result.loss = result.epochs[best_epoch].final_loss;
    Ok(result)
}

/// Refines the [`RefineConfig::candidates`] epochs of lowest loss; returns the refined pose of
/// lowest refined loss and its epoch.
fn refine_candidates(
    prep: &Prepared,
    config: &LayoutConfig,
    occ: Option<&Occlusion<'_>>,
    epochs: &[EpochReport],
    cancel: Option<&AtomicBool>,
) -> Result<(Similarity, usize), LayoutError> {
    let mut order: Vec<usize> = (0..epochs.len()).collect();
    order.sort_by(|&a, &b| epochs[a].final_loss.total_cmp(&epochs[b].final_loss));
    order.truncate(config.refine.candidates.max(1));
    let mut starts: Vec<(usize, f32)> = order.iter().map(|&e| (e, 1.0)).collect();
    if let Some(f) = config.refine.extra_scale_start {
        starts.extend(order.iter().map(|&e| (e, f)));
    }
    let run = |&(e, f): &(usize, f32)| {
        let mut start = epochs[e].camera_from_object;
        if f != 1.0 {
            // Scale about the model centroid: keep its camera-frame position.
            let c = start.transform_point(prep.model_centroid);
            start.scale *= f;
            start.translation = c - start.scale * (start.rotation * prep.model_centroid);
        }
        run_refinement(prep, config, occ, start, cancel).map(|(pose, loss)| (pose, loss, e))
    };
    #[cfg(feature = "parallel")]
    let refined: Vec<Result<(Similarity, f32, usize), LayoutError>> = {
        use rayon::prelude::*;
        starts.par_iter().map(run).collect()
    };
    #[cfg(not(feature = "parallel"))]
    let refined: Vec<Result<(Similarity, f32, usize), LayoutError>> = starts.iter().map(run).collect();
    let refined: Vec<(Similarity, f32, usize)> = refined.into_iter().collect::<Result<_, _>>()?;
    refined
        .into_iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(pose, _, e)| (pose, e))
        .ok_or_else(|| LayoutError::InvalidConfig("no epoch to refine".to_owned()))
}

/// Runs the layout optimisation of one instance (see the module docs).
///
/// # Errors
/// [`LayoutError`] on an invalid config, empty or non-finite inputs, or a target behind the camera.
///
/// ```
/// use zeroscene_core::layout::{optimize_layout, LayoutConfig, LayoutControl, LayoutProblem};
/// use zeroscene_core::{geom::camera::PinholeCamera, geom::mesh::Mesh, geom::pose::Similarity, geom::sampling::sample_surface};
/// use glam::{Quat, Vec3};
/// let cam = PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480);
/// let model = sample_surface(&Mesh::cuboid(Vec3::new(0.1, 0.05, 0.03)), 256, 1).unwrap();
/// let gt = Similarity::new(Quat::from_rotation_y(0.2), Vec3::new(0.0, 0.0, 1.0), 1.0);
/// let target: Vec<Vec3> = model.points.iter().map(|&p| gt.transform_point(p)).collect();
/// let config = LayoutConfig::paper().with_schedule(2, 200);
/// let result = optimize_layout(&LayoutProblem { model: &model, target: &target, camera: cam, occlusion: None },
///                              &config, LayoutControl::default()).unwrap();
/// assert_eq!(result.epochs.len(), 2);
/// ```
pub fn optimize_layout(
    problem: &LayoutProblem<'_>,
    config: &LayoutConfig,
    control: LayoutControl<'_>,
) -> Result<LayoutResult, LayoutError> {
    config.validate()?;
    let prep = Prepared::new(problem, config)?;
    let bases = epoch_rotations(&config.rotation_init, config.epochs);
    let reporter = Reporter {
        callback: std::sync::Mutex::new(control.progress),
        cancel: control.cancel,
        epochs_done: std::sync::atomic::AtomicUsize::new(0),
    };
    let occ = problem.occlusion.as_ref();
    let run = |(e, base): (usize, &Quat)| run_epoch(&prep, config, occ, e, *base, &reporter);
    #[cfg(feature = "parallel")]
    let reports: Vec<Result<EpochReport, LayoutError>> = {
        use rayon::prelude::*;
        bases.par_iter().enumerate().map(run).collect()
    };
    #[cfg(not(feature = "parallel"))]
    let reports: Vec<Result<EpochReport, LayoutError>> = bases.iter().enumerate().map(run).collect();
    let epochs: Vec<EpochReport> = reports.into_iter().collect::<Result<_, _>>()?;
    let (best_epoch, best) = epochs
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.final_loss.total_cmp(&b.1.final_loss))
        .ok_or_else(|| LayoutError::InvalidConfig("no epoch ran".to_owned()))?;
    let result = LayoutResult {
        camera_from_object: best.camera_from_object,
        loss: best.final_loss,
        best_epoch,
        cancelled: reporter.cancelled(),
        model_points_used: prep.x.len(),
        target_points_used: prep.target.len(),
        unrefined_camera_from_object: None,
        epochs,
    };
    if config.refine.enabled && !result.cancelled {
        apply_refinement(&prep, config, occ, result, control.cancel)
    } else {
        Ok(result)
    }
}

/// Loss and gradient of the layout objective at given parameters (for tests and tools: the
/// same code path as the optimiser, with a fixed base rotation).
///
/// # Errors
/// As [`optimize_layout`].
pub fn loss_and_gradient(
    problem: &LayoutProblem<'_>,
    config: &LayoutConfig,
    base: Quat,
    params: &Params,
    use_2d: bool,
) -> Result<(LossParts, ParamGrad), LayoutError> {
    config.validate()?;
    let prep = Prepared::new(problem, config)?;
    let mut scratch = Scratch::new(prep.x.len(), prep.target.len());
    let visible = if config.visibility.enabled {
        let rot = Prepared::rotation(params, base);
        let s = prep.scale(params.rho, config.scale_param);
        let p: Vec<Vec3> = prep.x.iter().map(|&x| params.translation + s * (rot * x)).collect();
        Some(prep.visibility(&p, rot, s, &config.visibility, problem.occlusion.as_ref()))
    } else {
        None
    };
    prep.evaluate(params, base, config, visible.as_deref(), use_2d, &mut scratch)
}

/// The initial translation and scale the optimiser would start from.
///
/// # Errors
/// As [`optimize_layout`].
pub fn initial_params(problem: &LayoutProblem<'_>, config: &LayoutConfig) -> Result<(Params, f32), LayoutError> {
    let prep = Prepared::new(problem, config)?;
    let rho = match config.scale_param {
        ScaleParam::Log => 0.0,
        ScaleParam::Linear => 1.0,
    };
    Ok((Params { translation: prep.t0, rotation_increment: Vec3::ZERO, rho }, prep.s0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn super_fibonacci_is_spread() {
        let q = super_fibonacci(20);
        let mut min_angle = f32::INFINITY;
        for i in 0..q.len() {
            for j in i + 1..q.len() {
                min_angle = min_angle.min(crate::geom::pose::rotation_error_deg(q[i], q[j]));
            }
        }
        assert!(min_angle > 30.0, "min pairwise angle {min_angle}");
    }

    #[test]
    fn left_jacobian_matches_finite_differences() {
        let w = Vec3::new(0.4, -0.9, 1.3);
        let v = Vec3::new(0.2, 0.5, -0.7);
        let j = so3_left_jacobian(w);
        let rv = Quat::from_scaled_axis(w) * v;
        let h = 1e-3;
        for k in 0..3 {
            let mut d = Vec3::ZERO;
            d[k] = h;
            let fd = (Quat::from_scaled_axis(w + d) * v - Quat::from_scaled_axis(w - d) * v) / (2.0 * h);
            // d(exp(w) v)/dw_k = -[Rv]x J e_k = J e_k x Rv
            let expected = j.col(k).cross(rv);
            assert!((fd - expected).length() < 1e-3, "k={k}: {fd} vs {expected}");
        }
    }

    #[test]
    fn invalid_config_is_rejected() {
        let model = PointSet::new(vec![Vec3::ZERO, Vec3::X]);
        let target = [Vec3::Z];
        let cam = PinholeCamera::new(100.0, 100.0, 50.0, 50.0, 100, 100);
        let p = LayoutProblem { model: &model, target: &target, camera: cam, occlusion: None };
        let mut c = LayoutConfig::paper();
        c.epochs = 0;
        assert!(matches!(optimize_layout(&p, &c, LayoutControl::default()), Err(LayoutError::InvalidConfig(_))));
        let behind = [Vec3::new(0.0, 0.0, -1.0)];
        let p2 = LayoutProblem { target: &behind, ..p };
        assert_eq!(optimize_layout(&p2, &LayoutConfig::paper(), LayoutControl::default()).unwrap_err(), LayoutError::TargetBehindCamera);
        let empty = PointSet::default();
        let p3 = LayoutProblem { model: &empty, ..p };
        assert!(matches!(optimize_layout(&p3, &LayoutConfig::paper(), LayoutControl::default()), Err(LayoutError::Model(_))));
    }
}
