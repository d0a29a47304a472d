//! The optimiser of Sec. 3.1: independent epochs from spread base rotations, Adam on the loss,
//! the best epoch kept, then the refinement when it is on.

use super::adam::Adam;
use super::config::{LayoutConfig, RotationInit, ScaleParam};
use super::loss::{LossParts, ParamGrad, Params, Prepared, Scratch};
use super::problem::{EpochReport, LayoutControl, LayoutError, LayoutProblem, LayoutProgress, LayoutResult, Occlusion};
use super::refinement::apply_refinement;
use glam::{Quat, Vec3};
use std::sync::atomic::{AtomicBool, Ordering};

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

/// Shared progress state (callback behind a mutex so parallel epochs can report).
struct Reporter<'a, 'b> {
    callback: std::sync::Mutex<Option<&'b mut (dyn FnMut(LayoutProgress) + Send + 'a)>>,
    cancel: Option<&'b AtomicBool>,
    epochs_done: std::sync::atomic::AtomicUsize,
}

impl Reporter<'_, '_> {
    fn report(&self, p: LayoutProgress) {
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
            reporter.report(LayoutProgress {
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
    reporter.report(LayoutProgress {
        epoch,
        epochs: config.epochs,
        iteration: iterations_run,
        iterations_per_epoch: iters,
        loss: parts.loss,
        epochs_done: done,
    });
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
    use crate::geom::camera::PinholeCamera;
    use crate::geom::pointcloud::PointSet;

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
        assert_eq!(
            optimize_layout(&p2, &LayoutConfig::paper(), LayoutControl::default()).unwrap_err(),
            LayoutError::TargetBehindCamera
        );
        let empty = PointSet::default();
        let p3 = LayoutProblem { model: &empty, ..p };
        assert!(matches!(
            optimize_layout(&p3, &LayoutConfig::paper(), LayoutControl::default()),
            Err(LayoutError::Model(_))
        ));
    }
}
