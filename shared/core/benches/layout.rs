//! Benchmarks of the layout core (run: `cargo bench -p zeroscene-core --features parallel`).
//!
//! - `chamfer_3d_2048x4096`: Chamfer 3D (both trees built + both directions) for 2,048 x 4,096
//!   random points.
//! - `paper_schedule_one_instance`: the full paper schedule (20 epochs x 2,000 iterations, 2D term
//!   from 1,200) for one synthetic instance (2,048 model points, 4,096 target points, rendered
//!   partial depth), epochs in parallel with the `parallel` feature.

#![allow(clippy::expect_used)] // benchmark set-up: a failure is the report

use criterion::{criterion_group, criterion_main, Criterion};
use glam::{Quat, Vec3};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use std::hint::black_box;
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::chamfer::{chamfer_3d, DistanceKind};
use zeroscene_core::geom::depth::{backproject_mask, BackprojectConfig};
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::raster::{render_depth, RasterObject};
use zeroscene_core::geom::sampling::sample_surface;
use zeroscene_core::layout::{optimize_layout, LayoutConfig, LayoutControl, LayoutProblem};

fn random_points(n: usize, seed: u64) -> Vec<Vec3> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut u = || rng.next_u32() as f32 / u32::MAX as f32;
    (0..n).map(|_| Vec3::new(u(), u(), u())).collect()
}

fn bench_chamfer(c: &mut Criterion) {
    let a = random_points(2048, 1);
    let b = random_points(4096, 2);
    c.bench_function("chamfer_3d_2048x4096", |bench| {
        bench.iter(|| chamfer_3d(black_box(&a), black_box(&b), DistanceKind::Squared))
    });
}

fn bench_schedule(c: &mut Criterion) {
    let cam = PinholeCamera::new(600.0, 600.0, 320.0, 240.0, 640, 480);
    let mesh = Mesh::cuboid(Vec3::new(0.08, 0.05, 0.03));
    let gt = Similarity::new(Quat::from_euler(glam::EulerRot::XYZ, 0.5, -0.4, 0.3), Vec3::new(0.05, -0.02, 0.8), 1.0);
    let rendered = render_depth(&cam, &[RasterObject { mesh: &mesh, camera_from_object: gt, label: 1 }]);
    let target = backproject_mask(&rendered.depth, &cam, &rendered.labels.mask(1), &BackprojectConfig::unfiltered())
        .expect("rendered object is visible");
    let model = sample_surface(&mesh, 2048, 3).expect("box has area");
    let config = LayoutConfig::paper();
    let mut group = c.benchmark_group("layout");
    group.sample_size(10);
    group.bench_function("paper_schedule_one_instance", |bench| {
        bench.iter(|| {
            let problem = LayoutProblem { model: &model, target: &target, camera: cam, occlusion: None };
            optimize_layout(&problem, &config, LayoutControl::default()).expect("layout runs")
        })
    });
    group.finish();
}

criterion_group!(benches, bench_chamfer, bench_schedule);
criterion_main!(benches);
