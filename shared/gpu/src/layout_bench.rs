//! The layout benchmark problem of issue 4, built the same way by the native benchmark
//! (`examples/bench_gpu.rs`) and the page's `?bench=layout` mode (`frontend/src/layout_modes.rs`),
//! so their timings are of the same work: a synthetic scene of boxes and spheres at known poses
//! in front of a 640 x 480 camera, every instance with its own model and target samples.

use glam::{Quat, Vec3};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pointcloud::PointSet;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::sampling::{sample_surface, SamplingError};
use zeroscene_core::layout::LayoutConfig;

/// The benchmark scene: the camera, and per instance its model points (object frame) and its
/// target points (camera frame, at the instance's ground-truth pose).
#[derive(Debug, Clone)]
pub struct BenchScene {
    pub camera: PinholeCamera,
    pub models: Vec<PointSet>,
    pub targets: Vec<Vec<Vec3>>,
}

/// `instances` shapes (cycling through 5) with `model_points` model and `target_points` target
/// samples each.
///
/// # Errors
/// None for these meshes in practice; sampling errors are passed on.
pub fn bench_scene(instances: usize, model_points: usize, target_points: usize) -> Result<BenchScene, SamplingError> {
    let camera = PinholeCamera::new(600.0, 600.0, 320.0, 240.0, 640, 480);
    let shapes = [
        Mesh::cuboid(Vec3::new(0.12, 0.06, 0.04)),
        Mesh::uv_sphere(0.08, 32, 16),
        Mesh::cuboid(Vec3::new(0.05, 0.15, 0.05)),
        Mesh::cuboid(Vec3::new(0.2, 0.02, 0.1)),
        Mesh::uv_sphere(0.05, 24, 12),
    ];
    let mut models = Vec::new();
    let mut targets = Vec::new();
    for k in 0..instances {
        let mesh = &shapes[k % shapes.len()];
        models.push(sample_surface(mesh, model_points, 10 + k as u64)?);
        let gt = Similarity::new(
            Quat::from_euler(glam::EulerRot::YXZ, 0.3 * k as f32, 0.2, -0.1 * k as f32),
            Vec3::new(-0.3 + 0.15 * k as f32, 0.05 * (k as f32 - 2.0), 1.0 + 0.1 * k as f32),
            1.0 + 0.1 * k as f32,
        );
        targets.push(
            sample_surface(mesh, target_points, 100 + k as u64)?
                .points
                .iter()
                .map(|&p| gt.transform_point(p))
                .collect(),
        );
    }
    Ok(BenchScene { camera, models, targets })
}

/// The paper's layout config (Sec. 4.1) with `epochs` x `iterations` (the 2D term from 60 % of
/// each epoch unless it is the paper's 20 x 2,000) and the given point counts.
pub fn bench_config(epochs: usize, iterations: usize, model_points: usize, target_points: usize) -> LayoutConfig {
    let mut config = LayoutConfig::paper();
    if epochs != 20 || iterations != 2000 {
        config = config.with_schedule(epochs, iterations);
    }
    config.model_points = model_points;
    config.target_points = target_points;
    config
}
