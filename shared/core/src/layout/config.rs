//! The layout configuration: every choice the paper leaves open is a field (see the module docs
//! of [`crate::layout`]); [`LayoutConfig::paper`] and [`LayoutConfig::user`].

use super::problem::LayoutError;
use crate::geom::chamfer::DistanceKind;
use serde::{Deserialize, Serialize};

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
    /// [`ExactIndex3`](crate::geom::nn::ExactIndex3) / [`ExactIndex2`](crate::geom::nn::ExactIndex2): batched leaf-box search seeded by the previous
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
    /// With [`Occlusion`](crate::layout::Occlusion): a point is occluded when the scene depth at its pixel (outside this
    /// instance's mask) is closer than its depth minus this (metres).
    pub occlusion_tolerance_m: f32,
    /// With [`Occlusion`](crate::layout::Occlusion), a point outside the mask counts (as a free-space violation) only when it is
    /// more than this in front of the scene depth there; nearer to it, touching or behind, it is
    /// taken as occluded. `None`: counted unless `occlusion_tolerance_m` behind it (points of an
    /// object resting on a table, at the table's depth below its silhouette, then pull the
    /// object inward: issue 19).
    pub free_space_margin_m: Option<f32>,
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
            free_space_margin_m: None,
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
/// Needs [`Occlusion`](crate::layout::Occlusion) (scene depth and mask) for the silhouette and the occlusion tests;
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
    /// Refine each candidate from this many scales: its own times `max_scale_start^(k / (n-1))`,
    /// `k = 0..n`, about the target's centroid (so the fitted visible surface stays put and the
    /// hidden side grows). The paper's schedule ends in shrunken fits that a local refinement
    /// cannot leave, and its loss does not tell them apart; the refined loss does (issue 19).
    /// 1: the candidates as they are. Only for problems with an
    /// [`Occlusion`](crate::layout::Occlusion) (else 1).
    pub scale_starts: u32,
    /// The largest factor of [`Self::scale_starts`].
    pub max_scale_start: f32,
    /// With more starts (`candidates x scale_starts`) than `finalists`: every start is first
    /// refined for this many iterations, and only the `finalists` of lowest refined loss are
    /// then refined fully (0: every start fully).
    pub probe_iterations: usize,
    pub finalists: usize,
    /// The 3D target is every pixel of the instance mask with depth, neither eroded nor
    /// filtered (needs [`Occlusion`](crate::layout::Occlusion)); else the layout's target. The
    /// eroded, filtered target is smaller than the object, and the loss has slack towards
    /// smaller scales only (issue 19, measured in BENCHMARKS.md "Layout scale bias").
    pub full_mask_target: bool,
    /// With `full_mask_target`: drop the depth outliers of that target as the layout's target
    /// does (robust depth band, statistical outliers: flying pixels), but erode nothing.
    pub filter_full_target: bool,
    /// Geman-McClure scale (metres) of the 3D target-to-model half, which stands in for the
    /// outlier filter on the unfiltered target (flying and mixed pixels, depth at the mask's
    /// edge from the background); `None`: squared distances.
    pub robust_m: Option<f32>,
    /// Target points more than this (metres) behind their nearest model point along the
    /// viewing ray cost a constant in the 3D target-to-model half (no pull): a surface the
    /// model would hide cannot be the model's (label spill onto the background, flying
    /// pixels). `None` (default): all points pull. An experiment, measured in BENCHMARKS.md.
    pub behind_m: Option<f32>,
    /// Weight of the support contact term ([`crate::layout::support_plane`], module
    /// `support.rs`): the posed model's lowest point is pulled onto the support plane of
    /// [`Occlusion::support`](crate::layout::Occlusion::support) when the object rests on it, and
    /// kept from sinking into it otherwise. 0: off (the paper has no such term).
    pub support_weight: f32,
    /// An object rests on its support when its lowest observed points (2nd percentile of the
    /// refinement target's heights) are within this (metres) of the plane, or when its mask's
    /// lower boundary does not show it standing on another object (module `support.rs`).
    pub support_contact_m: f32,
    /// With the contact term: an object resting on its support is also refined from every start
    /// turned onto its nearest stable face (a face of its hull that holds its centre of mass).
    pub support_snap: bool,
    /// With the contact term: an object resting on its support is also refined from its stable
    /// poses: its this many largest stable faces down, each at [`Self::support_yaws`] turns
    /// about the support's normal, at the best epoch's scale times each factor of
    /// [`Self::scale_starts`] (0: none).
    pub support_faces: usize,
    pub support_yaws: usize,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            iterations: 400,
            lr: 0.002,
            lambda_3d: 1.0,
            lambda_2d: 0.05,
            silhouette: true,
            every_n_iterations: 10,
            candidates: 5,
            scale_starts: 1,
            max_scale_start: 1.6,
            probe_iterations: 0,
            finalists: 3,
            full_mask_target: false,
            filter_full_target: false,
            robust_m: None,
            behind_m: None,
            support_weight: 0.0,
            support_contact_m: 0.02,
            support_snap: true,
            support_faces: 0,
            support_yaws: 8,
        }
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
        c.refine.full_mask_target = true;
        c.visibility.free_space_margin_m = Some(0.005);
        // Every epoch, from 3 scales, probed for a quarter of the refinement; the 3 best refined
        // fully (the refined loss, unlike the paper's, picks the right basin).
        c.refine.candidates = c.epochs;
        c.refine.scale_starts = 3;
        c.refine.max_scale_start = 1.6;
        c.refine.probe_iterations = c.refine.iterations / 4;
        c.refine.finalists = 3;
        // The object stands on its support (module `support.rs`): contact term, and starts set on
        // its nearest stable face and in its 4 largest stable poses x 8 yaws (2 faces: one
        // synthetic mug of 9 YCB-Video objects left half-turned, for 5 % less time).
        c.refine.support_weight = 1.0;
        c.refine.support_faces = 4;
        c.refine.support_yaws = 8;
        c
    }

    /// A shortened schedule with the same proportions (2D term from 60 % of each epoch; the
    /// refinement's iterations a fifth of an epoch's, as 400 of 2,000; its candidates and probe
    /// scaled with the epochs and iterations).
    pub fn with_schedule(mut self, epochs: usize, iterations_per_epoch: usize) -> Self {
        let r = &mut self.refine;
        let (old_epochs, old_iterations) = (self.epochs.max(1), r.iterations.max(1));
        r.iterations = (iterations_per_epoch / 5).max(1);
        r.candidates = (r.candidates.min(old_epochs) * epochs).div_ceil(old_epochs).max(1);
        r.probe_iterations = r.probe_iterations * r.iterations / old_iterations;
        // The stable poses in proportion to the restarts (4 faces for the paper's 20 epochs).
        r.support_faces = r.support_faces.min(epochs.div_ceil(5));
        self.epochs = epochs;
        self.iterations_per_epoch = iterations_per_epoch;
        self.start_2d_iteration = iterations_per_epoch * 3 / 5;
        self
    }

    pub(super) fn validate(&self) -> Result<(), LayoutError> {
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
        if r.enabled
            && (r.every_n_iterations == 0
                || r.candidates == 0
                || ![r.lr, r.lambda_3d, r.lambda_2d].into_iter().all(non_negative))
        {
            return bad("refine: every_n_iterations and candidates must be positive, lr and weights >= 0");
        }
        Ok(())
    }
}
