//! The GPU layout optimiser against the CPU reference (`zeroscene_core::layout`), run with the
//! SAME config on random and synthetic inputs (shortened schedule and small point counts: on
//! lavapipe the brute-force nearest neighbours are slow).
//!
//! Tolerances (f32 on the GPU, f32 with f64 loss sums on the CPU, different reduction orders):
//! - loss at the first iteration of every epoch (same parameters on both sides): relative 1e-4;
//! - loss histories over the first 10 iterations: relative 1e-3 (trajectories separate slowly
//!   as rounding differences change nearest neighbours);
//! - final loss of every epoch: relative 5 %, and the best epoch's loss relative 2 %;
//! - the best pose: rotation within 1 deg, translation within 1 % of the target's extent,
//!   scale within 1 % (relative).

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure report

use glam::{Quat, Vec3};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pointcloud::PointSet;
use zeroscene_core::geom::pose::{rotation_error_deg, Similarity};
use zeroscene_core::geom::sampling::sample_surface;
use zeroscene_core::layout::{optimize_layout, LayoutConfig, LayoutControl, LayoutProblem, LayoutResult};
use zeroscene_gpu::context::GpuContext;
use zeroscene_gpu::layout::{optimize_layouts_gpu, GpuLayoutOptions};

fn gpu() -> GpuContext {
    pollster::block_on(GpuContext::new_headless())
        .expect("a wgpu adapter (lavapipe: apt-get install mesa-vulkan-drivers libvulkan1)")
}

fn camera() -> PinholeCamera {
    PinholeCamera::new(600.0, 600.0, 320.0, 240.0, 640, 480)
}

/// A deterministic pseudo-random generator (xorshift) for the random inputs.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
    fn vec(&mut self) -> Vec3 {
        Vec3::new(self.next() - 0.5, self.next() - 0.5, self.next() - 0.5)
    }
}

struct Case {
    name: &'static str,
    model: PointSet,
    target: Vec<Vec3>,
}

fn cases() -> Vec<Case> {
    let mut cases = Vec::new();
    // Synthetic: a box seen at a known pose; target = other surface samples of the posed box.
    let mesh = Mesh::cuboid(Vec3::new(0.12, 0.06, 0.04));
    let model = sample_surface(&mesh, 256, 1).expect("samples");
    let gt = Similarity::new(Quat::from_euler(glam::EulerRot::YXZ, 0.4, -0.2, 0.1), Vec3::new(0.05, -0.02, 0.9), 1.3);
    let other = sample_surface(&mesh, 300, 2).expect("samples");
    cases.push(Case {
        name: "synthetic box",
        model,
        target: other.points.iter().map(|&p| gt.transform_point(p)).collect(),
    });
    // Random: a random blob and an unrelated random target cloud in front of the camera.
    let mut rng = Rng(0x2545_f491_4f6c_dd1d);
    let model = PointSet::new((0..200).map(|_| rng.vec() * Vec3::new(0.3, 0.2, 0.1)).collect());
    let target: Vec<Vec3> =
        (0..260).map(|_| Vec3::new(0.1, 0.0, 1.2) + rng.vec() * Vec3::new(0.25, 0.3, 0.15)).collect();
    cases.push(Case { name: "random clouds", model, target });
    cases
}

fn config() -> LayoutConfig {
    let mut c = LayoutConfig::paper().with_schedule(3, 150);
    c.model_points = 192;
    c.target_points = 256;
    c
}

fn extent(points: &[Vec3]) -> f32 {
    let (lo, hi) = zeroscene_core::geom::mesh::bounds_of(points).expect("points");
    (hi - lo).length()
}

fn rel(a: f32, b: f32) -> f32 {
    (a - b).abs() / b.abs().max(1e-12)
}

fn run_both(config: &LayoutConfig) -> Vec<(&'static str, f32, LayoutResult, LayoutResult)> {
    let gpu = gpu();
    eprintln!("adapter: {}", gpu.adapter_summary());
    let cases = cases();
    let problems: Vec<LayoutProblem<'_>> = cases
        .iter()
        .map(|c| LayoutProblem { model: &c.model, target: &c.target, camera: camera(), occlusion: None })
        .collect();
    let gpu_results = pollster::block_on(optimize_layouts_gpu(
        &gpu.device,
        &gpu.queue,
        &problems,
        config,
        &GpuLayoutOptions::default(),
        |_, _| {},
    ))
    .expect("gpu layout");
    cases
        .iter()
        .zip(&problems)
        .zip(gpu_results)
        .map(|((case, problem), g)| {
            let cpu = optimize_layout(problem, config, LayoutControl::default()).expect("cpu layout");
            (case.name, extent(&case.target), cpu, g)
        })
        .collect()
}

#[test]
fn gpu_layout_matches_the_cpu_reference() {
    let config = config();
    for (name, size, cpu, g) in run_both(&config) {
        assert_eq!(cpu.epochs.len(), g.epochs.len());
        for (e, (ce, ge)) in cpu.epochs.iter().zip(&g.epochs).enumerate() {
            assert!(
                rel(ge.loss_history[0], ce.loss_history[0]) < 1e-4,
                "{name} epoch {e}: first loss {} vs {}",
                ge.loss_history[0],
                ce.loss_history[0]
            );
            let worst =
                (0..ce.loss_history.len()).map(|i| rel(ge.loss_history[i], ce.loss_history[i])).fold(0.0f32, f32::max);
            eprintln!("{name} epoch {e}: rel diff at it 1 {:.1e}, 5 {:.1e}, 10 {:.1e}, 20 {:.1e}, 50 {:.1e}; worst over the run {worst:.1e}",
                rel(ge.loss_history[1], ce.loss_history[1]), rel(ge.loss_history[5], ce.loss_history[5]), rel(ge.loss_history[10], ce.loss_history[10]),
                rel(ge.loss_history[20], ce.loss_history[20]), rel(ge.loss_history[50], ce.loss_history[50]));
            for i in 0..10 {
                assert!(
                    rel(ge.loss_history[i], ce.loss_history[i]) < 1e-3,
                    "{name} epoch {e} iteration {i}: {} vs {}",
                    ge.loss_history[i],
                    ce.loss_history[i]
                );
            }
            eprintln!("{name} epoch {e}: final loss cpu {:.6e} gpu {:.6e}", ce.final_loss, ge.final_loss);
            assert!(
                rel(ge.final_loss, ce.final_loss) < 0.05,
                "{name} epoch {e}: final loss {} vs {}",
                ge.final_loss,
                ce.final_loss
            );
            assert_eq!(ge.iterations_run, ce.iterations_run);
            assert_eq!(ge.iterations_2d, ce.iterations_2d);
        }
        assert!(rel(g.loss, cpu.loss) < 0.02, "{name}: best loss {} vs {}", g.loss, cpu.loss);
        let (a, b) = (g.camera_from_object, cpu.camera_from_object);
        let rot = rotation_error_deg(a.rotation, b.rotation);
        let dt = (a.translation - b.translation).length();
        eprintln!(
            "{name}: best epoch cpu {} gpu {}, rotation diff {rot:.3} deg, translation diff {dt:.2e}, scale {} vs {}",
            cpu.best_epoch, g.best_epoch, a.scale, b.scale
        );
        assert!(rot < 1.0, "{name}: rotation differs by {rot} deg");
        assert!(dt < 0.01 * size, "{name}: translation differs by {dt}");
        assert!(rel(a.scale, b.scale) < 0.01, "{name}: scale {} vs {}", a.scale, b.scale);
    }
}

/// The users' default (issue 19): the kernel runs the paper schedule and core refines each
/// result on the CPU, so the GPU and CPU paths still agree.
#[test]
fn users_default_refinement_agrees_between_gpu_and_cpu() {
    let mut config = config();
    config.refine.enabled = true;
    config.refine.iterations = 60;
    for (name, size, cpu, g) in run_both(&config) {
        let (a, b) = (g.camera_from_object, cpu.camera_from_object);
        assert!(
            g.unrefined_camera_from_object.is_some() && cpu.unrefined_camera_from_object.is_some(),
            "{name}: not refined"
        );
        let rot = rotation_error_deg(a.rotation, b.rotation);
        let dt = (a.translation - b.translation).length();
        eprintln!("{name}: refined, epoch cpu {} gpu {}, rotation diff {rot:.3} deg, translation diff {dt:.2e}, scale {} vs {}", cpu.best_epoch, g.best_epoch, a.scale, b.scale);
        assert!(rot < 1.0, "{name}: rotation differs by {rot} deg");
        assert!(dt < 0.01 * size, "{name}: translation differs by {dt}");
        assert!(rel(a.scale, b.scale) < 0.01, "{name}: scale {} vs {}", a.scale, b.scale);
    }
}

#[test]
fn unsupported_options_are_errors_not_silent_differences() {
    let gpu = gpu();
    let case = &cases()[0];
    let problem = LayoutProblem { model: &case.model, target: &case.target, camera: camera(), occlusion: None };
    let config = LayoutConfig::paper_visibility_aware().with_schedule(1, 10);
    let r = pollster::block_on(optimize_layouts_gpu(
        &gpu.device,
        &gpu.queue,
        &[problem],
        &config,
        &GpuLayoutOptions::default(),
        |_, _| {},
    ));
    assert!(matches!(r, Err(zeroscene_gpu::layout::GpuLayoutError::Unsupported(_))));
    let r = pollster::block_on(optimize_layouts_gpu(
        &gpu.device,
        &gpu.queue,
        &[],
        &LayoutConfig::paper(),
        &GpuLayoutOptions::default(),
        |_, _| {},
    ));
    assert!(r.is_err());
}
