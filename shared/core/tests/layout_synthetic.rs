//! Layout optimiser on synthetic scenes built here: known meshes at known poses, depth rendered
//! by the core rasteriser, with and without noise and partial visibility.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure report

use glam::{Quat, Vec3};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use std::sync::atomic::{AtomicBool, Ordering};
use zeroscene_core::eval::metrics::{diameter, pose_metrics};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::depth::{backproject_mask, BackprojectConfig, DepthImage};
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pointcloud::PointSet;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::raster::{render_depth, RasterObject};
use zeroscene_core::geom::sampling::sample_surface;
use zeroscene_core::layout::{
    loss_and_gradient, optimize_layout, LayoutConfig, LayoutControl, LayoutProblem, LayoutProgress, Params,
    RotationInit,
};

fn camera() -> PinholeCamera {
    PinholeCamera::new(600.0, 600.0, 320.0, 240.0, 640, 480)
}

/// An asymmetric "L" made of two boxes (no rotational symmetry), about 16 x 10 x 6 cm.
fn l_shape() -> Mesh {
    let mut a = Mesh::cuboid(Vec3::new(0.08, 0.02, 0.03));
    let b = Mesh::cuboid(Vec3::new(0.02, 0.04, 0.03));
    let offset_b = Vec3::new(-0.06, 0.06, 0.0);
    let base = a.positions.len() as u32;
    a.positions.extend(b.positions.iter().map(|&p| p + offset_b));
    a.normals.extend(b.normals.iter().copied());
    a.uvs.extend(b.uvs.iter().copied());
    a.indices.extend(b.indices.iter().map(|&i| i + base));
    a
}

fn gt_pose() -> Similarity {
    Similarity::new(Quat::from_euler(glam::EulerRot::XYZ, 0.6, -0.5, 0.3).normalize(), Vec3::new(0.04, -0.03, 0.7), 1.0)
}

/// Renders the mesh at `pose` and back-projects its depth (optionally noisy).
fn target_points(mesh: &Mesh, pose: Similarity, noise_m: f32, seed: u64) -> (Vec<Vec3>, DepthImage, Vec<bool>) {
    let cam = camera();
    let out = render_depth(&cam, &[RasterObject { mesh, camera_from_object: pose, label: 1 }]);
    let mut depth = out.depth;
    if noise_m > 0.0 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        for d in depth.depth_m.iter_mut().filter(|d| **d > 0.0) {
            // Sum of 4 uniforms: roughly Gaussian with std = noise_m.
            let s: f32 = (0..4).map(|_| rng.next_u32() as f32 / u32::MAX as f32 - 0.5).sum();
            *d += s * noise_m * (12.0f32 / 4.0).sqrt();
        }
    }
    let mask = out.labels.mask(1);
    let cfg = if noise_m > 0.0 { BackprojectConfig::default() } else { BackprojectConfig::unfiltered() };
    (backproject_mask(&depth, &cam, &mask, &cfg).unwrap(), depth, mask)
}

fn check_recovery(result_pose: &Similarity, model: &PointSet, gt: &Similarity, max_adds_frac: f32, max_scale_err: f32) {
    let m = pose_metrics(&model.points, result_pose, gt, 0.005).unwrap();
    let d = diameter(&model.points);
    eprintln!(
        "scale {:.3}, ADD-S {:.4} m = {:.2}% of diameter, scale err {:.3}, rot err {:.2} deg, centroid err {:.4} m",
        result_pose.scale,
        m.add_s,
        100.0 * m.add_s / d,
        m.scale_error,
        m.rotation_error_deg,
        m.centroid_error
    );
    assert!(m.add_s < max_adds_frac * d, "ADD-S {} >= {} x diameter {}", m.add_s, max_adds_frac, d);
    assert!(m.scale_error < max_scale_err, "scale error {}", m.scale_error);
}

#[test]
fn gradient_matches_finite_differences() {
    let mesh = l_shape();
    let model = sample_surface(&mesh, 300, 1).unwrap();
    let (target, _, _) = target_points(&mesh, gt_pose(), 0.0, 0);
    let problem = LayoutProblem { model: &model, target: &target, camera: camera(), occlusion: None };
    let base = Quat::from_rotation_x(0.4);
    let params =
        Params { translation: Vec3::new(0.05, -0.02, 0.75), rotation_increment: Vec3::new(0.2, -0.3, 0.1), rho: 0.15 };
    let mut config = LayoutConfig::paper();
    config.target_points = 800;
    for (use_2d, kind) in [
        (false, zeroscene_core::geom::chamfer::DistanceKind::Squared),
        (true, zeroscene_core::geom::chamfer::DistanceKind::Squared),
        (true, zeroscene_core::geom::chamfer::DistanceKind::Plain),
    ] {
        config.distance = kind;
        let (_, g) = loss_and_gradient(&problem, &config, base, &params, use_2d).unwrap();
        let analytic = [
            g.translation.x,
            g.translation.y,
            g.translation.z,
            g.rotation_increment.x,
            g.rotation_increment.y,
            g.rotation_increment.z,
            g.rho,
        ];
        let h = 2e-4f32;
        #[allow(clippy::needless_range_loop)] // k also picks the parameter to shift
        for k in 0..7 {
            let shift = |sgn: f32| {
                let mut p = params;
                match k {
                    0..=2 => p.translation[k] += sgn * h,
                    3..=5 => p.rotation_increment[k - 3] += sgn * h,
                    _ => p.rho += sgn * h,
                }
                loss_and_gradient(&problem, &config, base, &p, use_2d).unwrap().0.loss
            };
            let fd = (shift(1.0) - shift(-1.0)) / (2.0 * h);
            let tol = 0.03 * fd.abs().max(analytic[k].abs()) + 2e-4;
            assert!(
                (fd - analytic[k]).abs() < tol,
                "2D={use_2d} {kind:?} param {k}: fd {fd} vs analytic {}",
                analytic[k]
            );
        }
    }
}

#[test]
fn paper_schedule_is_really_run() {
    let mesh = l_shape();
    let model = sample_surface(&mesh, 128, 2).unwrap();
    let (target, _, _) = target_points(&mesh, gt_pose(), 0.0, 0);
    let mut config = LayoutConfig::paper();
    config.target_points = 256;
    let problem = LayoutProblem { model: &model, target: &target, camera: camera(), occlusion: None };
    let mut reports = 0usize;
    let mut last_done = 0usize;
    let mut cb = |p: LayoutProgress| {
        reports += 1;
        last_done = last_done.max(p.epochs_done);
    };
    let control = LayoutControl { progress: Some(&mut cb), cancel: None };
    let r = optimize_layout(&problem, &config, control).unwrap();
    assert_eq!(r.epochs.len(), 20);
    assert_eq!(r.total_iterations(), 40_000);
    for e in &r.epochs {
        assert_eq!(e.iterations_run, 2000);
        assert_eq!(e.iterations_2d, 800);
        assert_eq!(e.loss_history.len(), 2000);
        // The 2D term switches on at iteration 1200: the loss jumps up there.
        assert!(e.loss_history[1200] > e.loss_history[1199]);
    }
    // Best epoch = lowest final loss.
    let min = r.epochs.iter().map(|e| e.final_loss).fold(f32::INFINITY, f32::min);
    assert_eq!(r.loss, min);
    assert_eq!(r.epochs[r.best_epoch].final_loss, min);
    // 20 epochs x 20 progress reports + one per epoch end.
    assert_eq!(reports, 20 * 21);
    assert_eq!(last_done, 20);
    // Distinct initial rotations.
    assert!(
        zeroscene_core::geom::pose::rotation_error_deg(r.epochs[0].initial_rotation, r.epochs[1].initial_rotation)
            > 1.0
    );
}

#[test]
fn recovers_pose_from_clean_partial_depth() {
    let mesh = l_shape();
    let gt = gt_pose();
    let model = sample_surface(&mesh, 1024, 3).unwrap();
    let (target, _, _) = target_points(&mesh, gt, 0.0, 0);
    let problem = LayoutProblem { model: &model, target: &target, camera: camera(), occlusion: None };
    let mut config = LayoutConfig::paper_visibility_aware().with_schedule(20, 500);
    config.target_points = 2048;
    let r = optimize_layout(&problem, &config, LayoutControl::default()).unwrap();
    check_recovery(&r.camera_from_object, &model, &gt, 0.03, 0.05);
}

#[test]
fn recovers_pose_from_noisy_occluded_depth_with_visibility() {
    let (noise, occ_dx, erode) = (0.002f32, 0.05f32, 2u32);
    let mesh = l_shape();
    let gt = gt_pose();
    let model = sample_surface(&mesh, 1024, 4).unwrap();
    let cam = camera();
    // An occluding box in front of part of the object.
    let occluder = Mesh::cuboid(Vec3::new(0.03, 0.2, 0.01));
    let occ_pose = Similarity::new(Quat::IDENTITY, gt.translation + Vec3::new(occ_dx, 0.0, -0.15), 1.0);
    let out = render_depth(
        &cam,
        &[
            RasterObject { mesh: &mesh, camera_from_object: gt, label: 1 },
            RasterObject { mesh: &occluder, camera_from_object: occ_pose, label: 2 },
        ],
    );
    let mut depth = out.depth.clone();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    for d in depth.depth_m.iter_mut().filter(|d| **d > 0.0) {
        let s: f32 = (0..4).map(|_| rng.next_u32() as f32 / u32::MAX as f32 - 0.5).sum();
        *d += s * noise * 3.0f32.sqrt();
    }
    let mask = out.labels.mask(1);
    let visible_px = mask.iter().filter(|&&m| m).count();
    let full_px = render_depth(&cam, &[RasterObject { mesh: &mesh, camera_from_object: gt, label: 1 }])
        .labels
        .mask(1)
        .iter()
        .filter(|&&m| m)
        .count();
    assert!(visible_px * 10 < full_px * 9, "the occluder must hide > 10 % ({visible_px} of {full_px})");
    let bp = BackprojectConfig { erode_px: erode, ..BackprojectConfig::default() };
    let target = backproject_mask(&depth, &cam, &mask, &bp).unwrap();
    let occlusion = zeroscene_core::layout::Occlusion { depth: &depth, instance_mask: &mask, support: None };
    let problem = LayoutProblem { model: &model, target: &target, camera: cam, occlusion: Some(occlusion) };
    let mut config = LayoutConfig::paper_visibility_aware().with_schedule(20, 500);
    config.target_points = 2048;
    let r = optimize_layout(&problem, &config, LayoutControl::default()).unwrap();
    // Occlusion by another object plus noise: looser bounds (the ADD-S < 10 % target).
    check_recovery(&r.camera_from_object, &model, &gt, 0.06, 0.15);
}

/// With a partial view the paper's loss shrinks the scale; the visibility-aware half does not.
#[test]
fn visibility_aware_reduces_partial_view_scale_bias() {
    let mesh = l_shape();
    let gt = gt_pose();
    let model = sample_surface(&mesh, 1024, 6).unwrap();
    let (target, _, _) = target_points(&mesh, gt, 0.001, 11);
    let problem = LayoutProblem { model: &model, target: &target, camera: camera(), occlusion: None };
    let mut errs = Vec::new();
    for visibility in [false, true] {
        let mut config = LayoutConfig::paper().with_schedule(20, 500);
        config.target_points = 2048;
        config.visibility.enabled = visibility;
        let r = optimize_layout(&problem, &config, LayoutControl::default()).unwrap();
        eprintln!("visibility-aware = {visibility}: scale {:.3}", r.camera_from_object.scale);
        errs.push((r.camera_from_object.scale - 1.0).abs());
    }
    // Part of the remaining bias is the 2 px mask erosion of the target (its rim is removed).
    assert!(errs[1] < 0.10, "visibility-aware scale error {}", errs[1]);
    assert!(errs[1] < errs[0], "visibility-aware {} vs paper loss {}", errs[1], errs[0]);
}

#[test]
fn early_stopping_and_cancellation() {
    let mesh = l_shape();
    let gt = gt_pose();
    let model = sample_surface(&mesh, 256, 5).unwrap();
    let (target, _, _) = target_points(&mesh, gt, 0.0, 0);
    let problem = LayoutProblem { model: &model, target: &target, camera: camera(), occlusion: None };
    let mut config = LayoutConfig::paper();
    config.epochs = 2;
    config.target_points = 512;
    config.rotation_init = RotationInit::Given { rotations: vec![gt.rotation.to_array()] };
    config.early_stopping.enabled = true;
    let r = optimize_layout(&problem, &config, LayoutControl::default()).unwrap();
    for e in &r.epochs {
        assert!(e.iterations_run < 2000, "early stopping did not trigger: {}", e.iterations_run);
        assert!(e.iterations_2d > 0, "the 2D phase still runs");
    }
    let cancel = AtomicBool::new(false);
    let mut cb = |p: LayoutProgress| {
        if p.iteration >= 100 {
            cancel.store(true, Ordering::Relaxed);
        }
    };
    config.early_stopping.enabled = false;
    let control = LayoutControl { progress: Some(&mut cb), cancel: Some(&cancel) };
    // The callback sets the flag that the optimiser polls: use a separate flag reference.
    let r = optimize_layout(&problem, &config, control).unwrap();
    assert!(r.cancelled);
    assert!(r.total_iterations() < 2 * 2000);
}

/// The batched nearest-neighbour search (default) and kiddo's tree (the reference) give the
/// same loss and gradient bit for bit at given parameters (no exact distance ties there), in the
/// 3D and the 3D + 2D phases, with and without the visibility-aware half. Over a whole run, a few
/// queries meet exact f32 distance ties (equally near points; the batched search takes the
/// smaller index, kiddo whichever its traversal meets first), after which the runs drift apart
/// by rounding only: their losses and poses stay close.
#[test]
fn batched_search_equals_kiddo_reference() {
    use zeroscene_core::layout::NnSearch;
    let mesh = l_shape();
    let model = sample_surface(&mesh, 1500, 4).unwrap();
    let (target, depth, mask) = target_points(&mesh, gt_pose(), 0.002, 5);
    let occlusion = zeroscene_core::layout::Occlusion { depth: &depth, instance_mask: &mask, support: None };
    for occ in [None, Some(occlusion)] {
        let problem = LayoutProblem { model: &model, target: &target, camera: camera(), occlusion: occ };
        for visibility in [false, true] {
            let mut fast = LayoutConfig::paper();
            fast.visibility.enabled = visibility;
            let mut reference = fast.clone();
            reference.nn_search = NnSearch::Kiddo;
            assert_eq!(fast.nn_search, NnSearch::Batched, "the paper config uses the batched search");
            for (e, base) in
                [Quat::IDENTITY, Quat::from_rotation_x(0.4), Quat::from_euler(glam::EulerRot::XYZ, 2.0, -1.0, 0.5)]
                    .into_iter()
                    .enumerate()
            {
                let params = Params {
                    translation: Vec3::new(0.05, -0.02, 0.72),
                    rotation_increment: Vec3::new(0.1, -0.2, 0.05 * e as f32),
                    rho: -0.1,
                };
                for use_2d in [false, true] {
                    let a = loss_and_gradient(&problem, &fast, base, &params, use_2d).unwrap();
                    let b = loss_and_gradient(&problem, &reference, base, &params, use_2d).unwrap();
                    assert_eq!(a, b, "visibility {visibility}, occlusion {}, base {e}, 2D {use_2d}", occ.is_some());
                }
            }
            let short_fast = fast.clone().with_schedule(2, 120);
            let short_reference = reference.clone().with_schedule(2, 120);
            let ra = optimize_layout(&problem, &short_fast, LayoutControl::default()).unwrap();
            let rb = optimize_layout(&problem, &short_reference, LayoutControl::default()).unwrap();
            assert!(
                (ra.loss - rb.loss).abs() <= 1e-3 * rb.loss,
                "visibility {visibility}: losses {} vs {}",
                ra.loss,
                rb.loss
            );
            assert_eq!(ra.best_epoch, rb.best_epoch);
            let (pa, pb) = (ra.camera_from_object, rb.camera_from_object);
            assert!(pa.translation.distance(pb.translation) < 1e-3, "{pa:?} vs {pb:?}");
            assert!((pa.scale / pb.scale - 1.0).abs() < 1e-3, "{pa:?} vs {pb:?}");
            assert!(zeroscene_core::geom::pose::rotation_error_deg(pa.rotation, pb.rotation) < 0.2, "{pa:?} vs {pb:?}");
        }
    }
}

/// The objects of the synthetic tabletop tests: an L and two boxes, the frames' models (1,024
/// samples each) and the layout's assets (another 1,024 samples of the same meshes).
struct Tabletop {
    meshes: [Mesh; 3],
    models: Vec<zeroscene_core::eval::synthetic::SyntheticModel>,
    assets: Vec<PointSet>,
}

fn tabletop() -> Tabletop {
    let meshes = [l_shape(), Mesh::cuboid(Vec3::new(0.045, 0.03, 0.02)), Mesh::cuboid(Vec3::new(0.03, 0.03, 0.05))];
    let models = meshes
        .iter()
        .enumerate()
        .map(|(i, m)| zeroscene_core::eval::synthetic::SyntheticModel {
            name: format!("m{i}"),
            points: sample_surface(m, 1024, i as u64).unwrap().points,
            mesh: Some(m.clone()),
            units_to_m: 1.0,
        })
        .collect();
    let assets = meshes.iter().enumerate().map(|(i, m)| sample_surface(m, 1024, 50 + i as u64).unwrap()).collect();
    Tabletop { meshes, models, assets }
}

/// Object `k`'s instance mask in a synthetic frame and its layout target (the default
/// back-projection: eroded, filtered).
fn instance_target(f: &zeroscene_core::eval::synthetic::SyntheticFrame, k: usize) -> (Vec<bool>, Vec<Vec3>) {
    let mask = f.labels.mask(k as u32 + 1);
    let target = backproject_mask(&f.depth, &f.camera, &mask, &BackprojectConfig::default()).unwrap();
    (mask, target)
}

/// Issue 19: on synthetic tabletop frames (`zeroscene_core::eval::synthetic`: sensor noise, depth-edge
/// holes and flying pixels, label noise, objects occluding each other) the paper's loss makes
/// objects too small; the users' default (the same schedule, then the unbiased refinement of
/// `RefineConfig`) removes most of it. Short schedule and few points to keep the test small; the
/// full measurement is `zeroscene eval --synthetic` (BENCHMARKS.md).
#[test]
fn users_default_refinement_removes_the_scale_bias_on_synthetic_frames() {
    use zeroscene_core::eval::synthetic::{render_frame, SyntheticConfig};
    use zeroscene_core::layout::{support_plane, Occlusion};
    let Tabletop { models, assets, .. } = tabletop();
    let mut paper = LayoutConfig::paper().with_schedule(8, 500);
    paper.model_points = 1024;
    paper.target_points = 2048;
    let mut user = paper.clone();
    // The users' refinement as it runs after the paper's full schedule (400 iterations, every
    // epoch from 3 scales), and its visibility rule.
    let full = LayoutConfig::user();
    user.refine = zeroscene_core::layout::RefineConfig { candidates: paper.epochs, ..full.refine };
    user.visibility = full.visibility;
    let (mut err_paper, mut err_user) = (Vec::new(), Vec::new());
    for seed in 0..2u64 {
        let f = render_frame(&models, &SyntheticConfig::default(), seed);
        for (k, asset) in assets.iter().enumerate() {
            if f.visible_pixels[k] < 300 {
                continue;
            }
            let (mask, target) = instance_target(&f, k);
            let support = support_plane(&f.depth, &f.camera, &mask, &f.labels.mask(0));
            let problem = LayoutProblem {
                model: asset,
                target: &target,
                camera: f.camera,
                occlusion: Some(Occlusion { depth: &f.depth, instance_mask: &mask, support }),
            };
            let a = optimize_layout(&problem, &paper, LayoutControl::default()).unwrap();
            let b = optimize_layout(&problem, &user, LayoutControl::default()).unwrap();
            assert!(a.unrefined_camera_from_object.is_none());
            assert!(b.unrefined_camera_from_object.is_some());
            let (sa, sb) = (
                a.camera_from_object.scale / f.ground_truth[k].scale,
                b.camera_from_object.scale / f.ground_truth[k].scale,
            );
            eprintln!("seed {seed} object {k}: paper scale {sa:.3}, users' default {sb:.3}");
            err_paper.push((sa - 1.0).abs());
            err_user.push((sb - 1.0).abs());
        }
    }
    assert!(err_paper.len() >= 4, "too few visible objects: {}", err_paper.len());
    // Medians: a restart schedule this short sometimes lands in a wrong basin, which no local
    // refinement can leave; the bias shows in the typical object.
    let median = |v: &mut Vec<f32>| {
        v.sort_by(f32::total_cmp);
        v[v.len() / 2]
    };
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    let (mean_paper, mean_user) = (mean(&err_paper), mean(&err_user));
    let (med_paper, med_user) = (median(&mut err_paper), median(&mut err_user));
    eprintln!("|scale - 1|: paper median {med_paper:.3} mean {mean_paper:.3}; users' default median {med_user:.3} mean {mean_user:.3}");
    assert!(med_paper > 0.08, "the paper loss's bias should show here: {med_paper}");
    assert!(med_user < 0.5 * med_paper, "users' default {med_user} vs paper {med_paper} (medians)");
    assert!(med_user < 0.06, "users' default median |scale - 1| {med_user}");
    assert!(mean_user < mean_paper, "users' default {mean_user} vs paper {mean_paper} (means)");
}

/// Issue 19, the loss itself: the users' refinement started at the true pose must stay there
/// (an unbiased loss has its minimum at the truth). The earlier refinement (eroded, filtered
/// target; points at a neighbour's or the table's depth counted as free-space violations)
/// drifts to smaller scales from the truth, which no search can undo.
#[test]
fn users_refinement_started_at_the_truth_stays_there() {
    use zeroscene_core::eval::synthetic::{render_frame, SensorNoise, SyntheticConfig};
    use zeroscene_core::layout::{refine_from, support_plane, Occlusion, RefineConfig};
    let Tabletop { meshes, models, assets } = tabletop();
    let mut user = LayoutConfig::user();
    user.model_points = 1024;
    user.target_points = 2048;
    let mut earlier = user.clone();
    earlier.refine = RefineConfig { enabled: true, ..RefineConfig::default() };
    earlier.visibility.free_space_margin_m = None;
    let (mut err_user, mut err_earlier, mut centroid_user) = (Vec::new(), Vec::new(), Vec::new());
    let (mut err_unsupported, mut lowest_user, mut lowest_unsupported) = (Vec::new(), Vec::new(), Vec::new());
    for (seed, noise) in [
        (0u64, SensorNoise::none()),
        (1, SensorNoise::default()),
        (2, SensorNoise::default()),
        (3, SensorNoise::default()),
    ] {
        let f = render_frame(&models, &SyntheticConfig { noise, ..SyntheticConfig::default() }, seed);
        for (k, asset) in assets.iter().enumerate() {
            // A view constrains the pose only where enough of the object is seen: an object 90 %
            // hidden fits anywhere behind its occluders.
            let alone = render_depth(
                &f.camera,
                &[RasterObject { mesh: &meshes[k], camera_from_object: f.ground_truth[k], label: 1 }],
            )
            .labels
            .mask(1)
            .iter()
            .filter(|&&b| b)
            .count();
            if f.visible_pixels[k] < 300 || f.visible_pixels[k] * 10 < alone * 3 {
                continue;
            }
            let (mask, target) = instance_target(&f, k);
            let support = support_plane(&f.depth, &f.camera, &mask, &f.labels.mask(0));
            assert!(support.is_some(), "seed {seed} object {k}: the table under it");
            let problem = LayoutProblem {
                model: asset,
                target: &target,
                camera: f.camera,
                occlusion: Some(Occlusion { depth: &f.depth, instance_mask: &mask, support }),
            };
            let unsupported = LayoutProblem {
                occlusion: Some(Occlusion { depth: &f.depth, instance_mask: &mask, support: None }),
                ..problem
            };
            let gt = f.ground_truth[k];
            let (a, _) = refine_from(&problem, &user, gt).unwrap();
            let (b, _) = refine_from(&problem, &earlier, gt).unwrap();
            let (c, _) = refine_from(&unsupported, &user, gt).unwrap();
            // The object's lowest point over the table, against the truth's (which touches it).
            let table = support.unwrap();
            let lowest = |pose: &Similarity| {
                asset.points.iter().map(|&p| table.signed_distance(pose.transform_point(p))).fold(f32::MAX, f32::min)
            };
            lowest_user.push((lowest(&a) - lowest(&gt)).abs());
            lowest_unsupported.push((lowest(&c) - lowest(&gt)).abs());
            err_unsupported.push((c.scale / gt.scale - 1.0).abs());
            let m = pose_metrics(&asset.points, &a, &gt, 0.005).unwrap();
            eprintln!(
                "seed {seed} object {k}: users' default scale {:.3} (centroid {:.1} mm), earlier {:.3}",
                a.scale / gt.scale,
                1000.0 * m.centroid_error,
                b.scale / gt.scale
            );
            err_user.push((a.scale / gt.scale - 1.0).abs());
            err_earlier.push((b.scale / gt.scale - 1.0).abs());
            centroid_user.push(m.centroid_error);
        }
    }
    assert!(err_user.len() >= 6, "too few visible objects: {}", err_user.len());
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    let (mu, me, mc) = (mean(&err_user), mean(&err_earlier), mean(&centroid_user));
    eprintln!("from the truth, mean |scale - 1|: users' default {mu:.3}, earlier {me:.3}; mean centroid {mc:.4} m");
    assert!(mu < 0.04, "the users' refinement drifts from the truth: mean |scale - 1| = {mu}");
    assert!(mc < 0.005, "the users' refinement drifts from the truth: mean centroid error {mc} m");
    assert!(mu < me, "users' default {mu} vs the earlier refinement {me}");
    // The support term (module `layout::support`): the refined objects touch the table, and
    // their size is no worse for it.
    let (mn, lu, ln) = (mean(&err_unsupported), mean(&lowest_user), mean(&lowest_unsupported));
    eprintln!(
        "without the support: mean |scale - 1| {mn:.3}; mean |lowest point - table| {lu:.4} m with, {ln:.4} m without"
    );
    assert!(lu < 0.002, "the users' refinement leaves objects off the table: {lu} m");
    assert!(lu < ln, "the support term does not bring objects onto the table: {lu} vs {ln} m");
    assert!(mu <= mn + 0.002, "the support term makes the size worse: {mu} vs {mn}");
}
