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
//!   ([`DistanceKind::Squared`](crate::geom::chamfer::DistanceKind::Squared), PyTorch3D's convention), each direction averaged and the two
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
//!   [`ExactIndex3`](crate::geom::nn::ExactIndex3) / [`ExactIndex2`](crate::geom::nn::ExactIndex2) in batches of 32 spatially close query points (runs of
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
//! target is the eroded, depth-filtered mask's depth, so the model's visible rim has no
//! counterpart and the loss has slack towards smaller scales only, in 3D and in the 2D term
//! (whose target is the eroded target's projection), (3) model points just outside the mask at
//! the depth of the table or of a neighbour (an object's bottom edge, a contact) count as
//! free-space violations and push the object inward, and (4) the lowest paper loss prefers the
//! shrunken fits, so the best epoch is picked by a biased loss and every epoch ends in a
//! shrunken basin that a local refinement cannot leave. [`LayoutConfig::user`] keeps the
//! paper's schedule, then refines with: visible-only model-to-target halves; as 3D target every
//! mask pixel with depth, neither eroded nor filtered ([`RefineConfig::full_mask_target`]; the
//! observed pixels are exactly those); points outside the mask counted only when more than
//! [`VisibilityConfig::free_space_margin_m`] in front of the scene; the whole instance mask as
//! the 2D target; and every epoch as a candidate, each from 3 scales (x1, x1.26, x1.6 about the
//! target's centroid), probed for a quarter of the refinement, the 3 of lowest refined loss
//! refined fully, the lowest kept. With the plane an object stands on
//! ([`Occlusion::support`], from [`support_plane`]), the refinement also holds the object on it:
//! a contact term on the posed model's lowest point ([`RefineConfig::support_weight`]: onto the
//! plane when the object rests on it, out of it otherwise), and more starts, each start turned
//! onto its nearest stable face and the object's 4 largest stable poses at 8 yaws about the
//! plane's normal (`support.rs`). Started at the true pose this refined loss stays there
//! (`refine_from`, test `users_refinement_started_at_the_truth_stays_there`); the paper's did
//! not. [`LayoutConfig::paper`] (the `--paper` flag) is the paper's configuration exactly.
//!
//! # Early stopping ([`EarlyStopping`], off in the paper config)
//!
//! When enabled, a phase (3D-only, then 3D+2D) ends once the loss has not improved by a relative
//! `min_relative_improvement` for `patience` iterations.
//!
//! # Files
//! `config.rs` the configuration, `problem.rs` inputs and results, `prepare.rs` what is fixed
//! over a run, `loss.rs` the loss and its gradient, `visibility.rs` which model points count,
//! `adam.rs` the step, `optimiser.rs` the epochs and [`optimize_layout`], `refinement.rs` the
//! users' refinement, `support.rs` the plane under an object, the contact term and the stable
//! poses. This file is the public face: every public item is re-exported here.

mod adam;
mod config;
mod loss;
mod optimiser;
mod prepare;
mod problem;
mod refinement;
mod support;
mod visibility;

pub use config::{
    AdamConfig, EarlyStopping, LayoutConfig, NnSearch, RefineConfig, RotationInit, ScaleInit, ScaleParam,
    TranslationInit, Units2d, VisibilityConfig,
};
pub use loss::{LossParts, ParamGrad, Params};
pub use optimiser::{epoch_rotations, initial_params, loss_and_gradient, optimize_layout, super_fibonacci};
pub use problem::{EpochReport, LayoutControl, LayoutError, LayoutProblem, LayoutProgress, LayoutResult, Occlusion};
pub use refinement::{refine_from, refine_layout};
pub use support::support_plane;
