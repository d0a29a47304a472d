//! The background planes placed "as the foreground instances" by the layout optimiser (paper
//! Sec. 3.2, last step), on the CPU or as GPU batches.

use super::fit::{BackgroundPlane, BackgroundResult, PlanesError};
use crate::geom::camera::PinholeCamera;
use crate::layout::{optimize_layout, LayoutConfig, LayoutProblem, RotationInit, ScaleInit, TranslationInit};
use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

/// The layout settings for background planes: the paper's loss and per-epoch schedule (Sec. 3.1,
/// 4.1: Adam lr 0.01, l1 = 1, l2 = 0.05, 2,000 iterations, 2D term from 1,200) with one epoch
/// started from the fitted pose (a plane's orientation is known, so the rotation restarts of the
/// foreground do not apply: our choice, the paper does not say).
pub fn background_layout_config() -> LayoutConfig {
    let mut c = LayoutConfig::paper();
    c.epochs = 1;
    c.rotation_init = RotationInit::Identity;
    c.scale_init = ScaleInit::Fixed(1.0);
    c.translation_init = TranslationInit::AssetFrame;
    c
}

/// What [`place_background_planes`] did to one plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanePlacement {
    /// Layout loss at the fitted pose (identity) and at the optimised one.
    pub loss_before: f32,
    pub loss_after: f32,
    /// Whether the optimised pose was kept (only when it lowers the loss).
    pub moved: bool,
    pub scale: f32,
    pub translation_m: f32,
    pub iterations: usize,
}

/// Places every background plane "as the foreground instances" (paper Sec. 3.2, last step):
/// the plane's mesh is a set of learnable {T, R, S} optimised with the loss of Eq. 1 against its
/// target points in the scene's point cloud (`scene_points[inliers]`: the very points the scene
/// depth gives, in the foreground's frame and scale, before denoising). The mesh samples start
/// at the fitted (and scale-calibrated) pose, see [`background_layout_config`]. The optimised
/// pose is stored in [`BackgroundPlane::camera_from_object`] when it has a lower loss than the
/// start; `progress` gets `(plane index, progress)`, `cancel` stops the optimisation (the best
/// pose so far is still compared and kept).
///
/// # Errors
/// [`PlanesError::Layout`] when the optimiser rejects a problem (e.g. all targets behind the
/// camera), [`PlanesError::TooFewPoints`] when a plane has fewer than 3 target points.
pub fn place_background_planes(
    result: &mut BackgroundResult,
    scene_points: &[Vec3],
    camera: &PinholeCamera,
    config: &LayoutConfig,
    mut progress: Option<&mut (dyn FnMut(usize, crate::layout::LayoutProgress) + Send)>,
    cancel: Option<&std::sync::atomic::AtomicBool>,
) -> Result<Vec<PlanePlacement>, PlanesError> {
    let mut out = Vec::with_capacity(result.planes.len());
    for (k, plane) in result.planes.iter_mut().enumerate() {
        let setup = plane_placement_problem(plane, k, scene_points, config)?;
        let problem = LayoutProblem { model: &setup.model, target: &setup.target, camera: *camera, occlusion: None };
        let loss_before = setup.loss_before(camera, config)?;
        let mut report = |p: crate::layout::LayoutProgress| {
            if let Some(f) = progress.as_deref_mut() {
                f(k, p);
            }
        };
        let ctl = crate::layout::LayoutControl { progress: Some(&mut report), cancel };
        let r = optimize_layout(&problem, config, ctl).map_err(|e| PlanesError::Layout(e.to_string()))?;
        out.push(apply_plane_placement(plane, &r, loss_before));
    }
    Ok(out)
}

/// The layout problem of one background plane in [`place_background_planes`]: the plane's mesh
/// samples at its current pose (camera frame) and its inlier points. A GPU optimiser runs the
/// same problems in one batch and applies its results with [`apply_plane_placement`].
#[derive(Debug, Clone)]
pub struct PlanePlacementProblem {
    pub model: crate::geom::pointcloud::PointSet,
    pub target: Vec<Vec3>,
}

impl PlanePlacementProblem {
    /// The layout loss at the start (the identity of [`background_layout_config`]'s asset frame).
    ///
    /// # Errors
    /// [`PlanesError::Layout`] when the loss cannot be evaluated.
    pub fn loss_before(&self, camera: &PinholeCamera, config: &LayoutConfig) -> Result<f32, PlanesError> {
        let problem = LayoutProblem { model: &self.model, target: &self.target, camera: *camera, occlusion: None };
        let (start, _) =
            crate::layout::initial_params(&problem, config).map_err(|e| PlanesError::Layout(e.to_string()))?;
        let use_2d = config.iterations_per_epoch > config.start_2d_iteration;
        Ok(crate::layout::loss_and_gradient(&problem, config, Quat::IDENTITY, &start, use_2d)
            .map_err(|e| PlanesError::Layout(e.to_string()))?
            .0
            .loss)
    }
}

/// The problem of plane `k` (its index seeds the sampling).
///
/// # Errors
/// [`PlanesError::TooFewPoints`] under 3 finite inliers, [`PlanesError::Layout`] when the mesh
/// cannot be sampled.
pub fn plane_placement_problem(
    plane: &BackgroundPlane,
    k: usize,
    scene_points: &[Vec3],
    config: &LayoutConfig,
) -> Result<PlanePlacementProblem, PlanesError> {
    let target: Vec<Vec3> =
        plane.inliers.iter().filter_map(|&i| scene_points.get(i).copied()).filter(|p| p.is_finite()).collect();
    if target.len() < 3 {
        return Err(PlanesError::TooFewPoints { needed: 3, got: target.len() });
    }
    let model =
        crate::geom::sampling::sample_surface(&plane.mesh, config.model_points, config.seed.wrapping_add(k as u64))
            .map_err(|e| PlanesError::Layout(e.to_string()))?;
    // The model frame is the mesh's, which is the camera frame after the current pose.
    let model = crate::geom::pointcloud::PointSet::new(
        model.points.iter().map(|&p| plane.camera_from_object.transform_point(p)).collect(),
    );
    Ok(PlanePlacementProblem { model, target })
}

/// Keeps an optimised plane pose when it lowers the loss (see [`place_background_planes`]).
pub fn apply_plane_placement(
    plane: &mut BackgroundPlane,
    r: &crate::layout::LayoutResult,
    loss_before: f32,
) -> PlanePlacement {
    let moved = r.loss < loss_before;
    if moved {
        plane.camera_from_object = r.camera_from_object.compose(&plane.camera_from_object);
    }
    PlanePlacement {
        loss_before,
        loss_after: r.loss,
        moved,
        scale: r.camera_from_object.scale,
        translation_m: r.camera_from_object.translation.length(),
        iterations: r.total_iterations(),
    }
}
