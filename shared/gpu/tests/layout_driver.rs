//! `optimize_layouts_gpu_driven` (the browser's frame-paced runs): chunk sizes chosen by the
//! driver do not change the result, snapshots carry live poses and losses, and a stop ends the run
//! early with the parameters reached (`cancelled`).

#![allow(clippy::expect_used, clippy::unwrap_used)] // test code

use glam::{Quat, Vec3};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::sampling::sample_surface;
use zeroscene_core::layout::{LayoutConfig, LayoutProblem};
use zeroscene_gpu::context::GpuContext;
use zeroscene_gpu::layout::{
    optimize_layouts_gpu, optimize_layouts_gpu_driven, GpuLayoutDriver, GpuLayoutOptions, LayoutSnapshot,
};

struct Driver {
    chunk: usize,
    stop_after: usize,
    snapshots: Vec<LayoutSnapshot>,
    chunks: Vec<usize>,
}

impl GpuLayoutDriver for Driver {
    fn next_chunk(&mut self, _suggested: usize) -> usize {
        self.chunk
    }
    fn wants_snapshot(&mut self, _done: usize) -> bool {
        true
    }
    fn after_chunk(
        &mut self,
        done: usize,
        _total: usize,
        snapshot: Option<LayoutSnapshot>,
    ) -> impl std::future::Future<Output = bool> {
        self.chunks.push(done);
        self.snapshots.extend(snapshot);
        std::future::ready(done < self.stop_after)
    }
}

#[test]
fn driven_runs_match_and_stop() {
    let gpu = pollster::block_on(GpuContext::new_headless()).expect("a wgpu adapter (lavapipe)");
    let camera = PinholeCamera::new(600.0, 600.0, 320.0, 240.0, 640, 480);
    let mesh = Mesh::cuboid(Vec3::new(0.12, 0.06, 0.04));
    let model = sample_surface(&mesh, 160, 1).unwrap();
    let gt = Similarity::new(Quat::from_euler(glam::EulerRot::YXZ, 0.4, -0.2, 0.1), Vec3::new(0.05, -0.02, 0.9), 1.3);
    let target: Vec<Vec3> =
        sample_surface(&mesh, 200, 2).unwrap().points.iter().map(|&p| gt.transform_point(p)).collect();
    let problems = [LayoutProblem { model: &model, target: &target, camera, occlusion: None }];
    let mut config = LayoutConfig::paper().with_schedule(2, 60);
    config.model_points = 128;
    config.target_points = 160;

    let plain = pollster::block_on(optimize_layouts_gpu(
        &gpu.device,
        &gpu.queue,
        &problems,
        &config,
        &GpuLayoutOptions::default(),
        |_, _| {},
    ))
    .unwrap();
    let mut d = Driver { chunk: 7, stop_after: usize::MAX, snapshots: Vec::new(), chunks: Vec::new() };
    let driven = pollster::block_on(optimize_layouts_gpu_driven(
        &gpu.device,
        &gpu.queue,
        &problems,
        &config,
        &GpuLayoutOptions::default(),
        &mut d,
    ))
    .unwrap();
    assert_eq!(d.chunks, vec![7, 14, 21, 28, 35, 42, 49, 56, 60]);
    assert!(!driven[0].cancelled);
    for (a, b) in plain[0].epochs.iter().zip(&driven[0].epochs) {
        assert_eq!(a.loss_history.len(), b.loss_history.len());
        assert!(
            (a.final_loss - b.final_loss).abs() <= 1e-6 * a.final_loss.abs(),
            "{} vs {}",
            a.final_loss,
            b.final_loss
        );
    }
    assert!((plain[0].camera_from_object.translation - driven[0].camera_from_object.translation).length() < 1e-6);
    // Snapshots: one per chunk, the last one at the final parameters' iteration, losses falling.
    assert_eq!(d.snapshots.len(), d.chunks.len());
    let (first, last) = (d.snapshots[0].losses[0], d.snapshots.last().unwrap().losses[0]);
    assert!(last < first, "snapshot losses {first} -> {last}");
    assert!(d.snapshots.iter().all(|s| s.poses.len() == 1 && s.poses[0].translation.is_finite()));

    // Stop after 20 iterations.
    let mut d = Driver { chunk: 10, stop_after: 20, snapshots: Vec::new(), chunks: Vec::new() };
    let stopped = pollster::block_on(optimize_layouts_gpu_driven(
        &gpu.device,
        &gpu.queue,
        &problems,
        &config,
        &GpuLayoutOptions::default(),
        &mut d,
    ))
    .unwrap();
    assert_eq!(d.chunks, vec![10, 20]);
    assert!(stopped[0].cancelled);
    assert!(stopped[0].epochs.iter().all(|e| e.iterations_run == 20 && e.loss_history.len() == 20));
    // The stopped pose is the one of the last snapshot's best epoch (same parameters).
    let snap = d.snapshots.last().unwrap();
    let e = snap.best_epochs[0];
    assert!((stopped[0].epochs[e].camera_from_object.translation - snap.poses[0].translation).length() < 1e-6);
}
