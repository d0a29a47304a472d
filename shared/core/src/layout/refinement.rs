//! The refinement of the users' default ([`RefineConfig`], issue 19): the lowest-loss epochs
//! refined with visible-only terms and the instance mask as the 2D target.

use super::adam::Adam;
use super::config::{AdamConfig, LayoutConfig, RefineConfig, ScaleParam};
use super::loss::{Params, Prepared, Scratch, Terms};
use super::problem::{EpochReport, LayoutError, LayoutProblem, LayoutResult, Occlusion};
use crate::geom::pose::Similarity;
use glam::Vec3;
use std::sync::atomic::{AtomicBool, Ordering};

/// The refinement's terms: visible-only 3D model-to-target half against the refinement's
/// target, the silhouette (when there is one) as the 2D target with its own visible set.
fn refine_terms<'a>(prep: &'a Prepared, rc: &RefineConfig, visible: &'a [bool], visible_2d: &'a [bool]) -> Terms<'a> {
    let silhouette = prep.silhouette.as_ref().map(|(t, i)| (t.as_slice(), i));
    Terms {
        target_3d: prep.refine_target.as_ref().map(|(t, i)| (t.as_slice(), i)),
        robust_3d: rc.robust_m,
        behind_3d: rc.behind_m,
        support: prep.support.as_ref().map(|s| (s, rc.support_weight)),
        visible: Some(visible),
        visible_2d: silhouette.map(|_| visible_2d),
        use_2d: true,
        l1: rc.lambda_3d,
        l2: rc.lambda_2d,
        target_2d: silhouette,
    }
}

/// The refinement phase of [`RefineConfig`] from `start`; returns the refined pose and its loss.
fn run_refinement(
    prep: &Prepared,
    config: &LayoutConfig,
    occ: Option<&Occlusion<'_>>,
    start: Similarity,
    iterations: usize,
    cancel: Option<&AtomicBool>,
) -> Result<(Similarity, f32), LayoutError> {
    let rc = &config.refine;
    let base = start.rotation;
    let ratio = start.scale / prep.s0;
    let rho = match config.scale_param {
        ScaleParam::Log => ratio.max(1e-12).ln(),
        ScaleParam::Linear => ratio,
    };
    let mut params =
        Params { translation: start.transform_point(prep.model_centroid), rotation_increment: Vec3::ZERO, rho };
    let mut adam = Adam::default();
    let mut scratch = Scratch::new(prep.x.len(), prep.refine_points().len());
    let mut visible: Vec<bool> = Vec::new();
    let mut visible_2d: Vec<bool> = Vec::new();
    let update_visibility =
        |params: &Params, p: &mut Vec<Vec3>, visible: &mut Vec<bool>, visible_2d: &mut Vec<bool>| {
            let rot = Prepared::rotation(params, base);
            let s = prep.scale(params.rho, config.scale_param);
            for (pi, &xi) in p.iter_mut().zip(&prep.x) {
                *pi = params.translation + s * (rot * xi);
            }
            *visible = prep.visibility_with(p, rot, s, &config.visibility, occ, prep.observed_strict.as_ref());
            if prep.silhouette.is_some() {
                *visible_2d = prep.silhouette_visibility(p, &config.visibility, occ);
            }
        };
    let mut p = vec![Vec3::ZERO; prep.x.len()];
    for it in 0..iterations {
        if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            break;
        }
        if (it as u32).is_multiple_of(rc.every_n_iterations) {
            update_visibility(&params, &mut p, &mut visible, &mut visible_2d);
        }
        let (_, grad) =
            prep.evaluate_terms(&params, base, config, &refine_terms(prep, rc, &visible, &visible_2d), &mut scratch)?;
        let lr = rc.lr * (1.0 - 0.9 * it as f32 / iterations.max(1) as f32);
        let adam_cfg = AdamConfig { lr_translation: lr, lr_rotation: lr, lr_scale: lr, ..config.adam };
        adam.step(&mut params, &grad, &adam_cfg);
    }
    update_visibility(&params, &mut p, &mut visible, &mut visible_2d);
    let (parts, _) =
        prep.evaluate_terms(&params, base, config, &refine_terms(prep, rc, &visible, &visible_2d), &mut scratch)?;
    Ok((prep.similarity(&params, base, config), parts.loss))
}

/// Runs only the refinement of [`RefineConfig`] on a finished result (e.g. the GPU kernel's,
/// which runs the paper schedule): the result's pose becomes the refined one and the earlier
/// pose is kept in [`LayoutResult::unrefined_camera_from_object`]. Does nothing when the
/// refinement is off.
///
/// # Errors
/// As [`optimize_layout`](crate::layout::optimize_layout).
pub fn refine_layout(
    problem: &LayoutProblem<'_>,
    config: &LayoutConfig,
    result: LayoutResult,
    cancel: Option<&AtomicBool>,
) -> Result<LayoutResult, LayoutError> {
    if !config.refine.enabled || result.unrefined_camera_from_object.is_some() {
        return Ok(result);
    }
    config.validate()?;
    let prep = Prepared::new(problem, config)?;
    apply_refinement(&prep, config, problem.occlusion.as_ref(), result, cancel)
}

/// The refinement of [`RefineConfig`] (enabled or not) from a given pose: the refined pose and
/// its refined loss. A diagnostic: started at the true pose of a clean frame, an unbiased loss
/// stays there (issue 19, `examples/layout_bias.rs --from-truth`).
///
/// # Errors
/// As [`optimize_layout`](crate::layout::optimize_layout).
pub fn refine_from(
    problem: &LayoutProblem<'_>,
    config: &LayoutConfig,
    start: Similarity,
) -> Result<(Similarity, f32), LayoutError> {
    let mut config = config.clone();
    config.refine.enabled = true;
    config.validate()?;
    let prep = Prepared::new(problem, &config)?;
    run_refinement(&prep, &config, problem.occlusion.as_ref(), start, config.refine.iterations, None)
}

/// The refinement of a result: its pose becomes the best refined candidate's, `best_epoch` and
/// `loss` that candidate's epoch, and the epoch's own pose is kept as the unrefined one.
pub(super) fn apply_refinement(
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
    // Only with the silhouette and the observed pixels does the refined loss tell scales apart
    // (without them it is the eroded target's, which prefers the smaller).
    let n = if occ.is_some() { config.refine.scale_starts.max(1) } else { 1 };
    let factors: Vec<f32> = (0..n)
        .map(|k| if n == 1 { 1.0 } else { config.refine.max_scale_start.powf(k as f32 / (n - 1) as f32) })
        .collect();
    let anchor = crate::geom::pointcloud::centroid(prep.refine_points()).unwrap_or(Vec3::ZERO);
    let scaled = |e: usize, f: f32| {
        let mut start = epochs[e].camera_from_object;
        if f != 1.0 {
            // Scale about the target's centroid: the fitted visible surface stays near it.
            start.scale *= f;
            start.translation = anchor + f * (start.translation - anchor);
        }
        start
    };
    let rc = &config.refine;
    let mut starts: Vec<(Similarity, usize)> =
        order.iter().flat_map(|&e| factors.iter().map(move |&f| (scaled(e, f), e))).collect();
    if let (Some(support), Some(&best)) = (prep.support.as_ref(), order.first()) {
        // An object resting on its support also starts from each start set on its nearest
        // stable face (the paper's restarts leave near-symmetric objects tilted, into the
        // table), and from its stable poses at the best epoch's scales.
        let model: Vec<Vec3> = prep.x.iter().map(|&p| p + prep.model_centroid).collect();
        if rc.support_snap {
            let snapped: Vec<(Similarity, usize)> = starts
                .iter()
                .filter_map(|&(start, e)| support.snapped(start, prep.model_centroid, &model).map(|s| (s, e)))
                .collect();
            starts.extend(snapped);
        }
        let scale = epochs[best].camera_from_object.scale;
        for &f in &factors {
            let poses = support.stable_starts(
                rc.support_faces,
                rc.support_yaws,
                scale * f,
                anchor,
                prep.model_centroid,
                &model,
            );
            starts.extend(poses.into_iter().map(|p| (p, best)));
        }
    }
    if rc.probe_iterations > 0 && starts.len() > rc.finalists.max(1) {
        let mut probed = refine_all(prep, config, occ, &starts, rc.probe_iterations, cancel)?;
        probed.sort_by(|a, b| a.1.total_cmp(&b.1));
        probed.truncate(rc.finalists.max(1));
        starts = probed.into_iter().map(|(pose, _, e)| (pose, e)).collect();
    }
    refine_all(prep, config, occ, &starts, rc.iterations, cancel)?
        .into_iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(pose, _, e)| (pose, e))
        .ok_or_else(|| LayoutError::InvalidConfig("no epoch to refine".to_owned()))
}

/// Refines every start (pose, epoch) for `iterations`: (refined pose, refined loss, epoch).
fn refine_all(
    prep: &Prepared,
    config: &LayoutConfig,
    occ: Option<&Occlusion<'_>>,
    starts: &[(Similarity, usize)],
    iterations: usize,
    cancel: Option<&AtomicBool>,
) -> Result<Vec<(Similarity, f32, usize)>, LayoutError> {
    let run = |&(start, e): &(Similarity, usize)| {
        run_refinement(prep, config, occ, start, iterations, cancel).map(|(pose, loss)| (pose, loss, e))
    };
    #[cfg(feature = "parallel")]
    let refined: Vec<Result<(Similarity, f32, usize), LayoutError>> = {
        use rayon::prelude::*;
        starts.par_iter().map(run).collect()
    };
    #[cfg(not(feature = "parallel"))]
    let refined: Vec<Result<(Similarity, f32, usize), LayoutError>> = starts.iter().map(run).collect();
    refined.into_iter().collect()
}
