//! Wall-clock timing of the layout optimiser on the bench's synthetic instance (2,048 model
//! points, 4,096 target points, rendered partial depth of a box). Run:
//! `cargo build --release -p zeroscene-core --features parallel --example layout_timing && ./target/release/examples/layout_timing [epochs] [iterations] [--kiddo]`
//! (default: the paper's 20 x 2,000; `--kiddo`: the reference nearest-neighbour search,
//! [`NnSearch::Kiddo`], instead of the default batched one). Restarts run on rayon's pool: set
//! `RAYON_NUM_THREADS` to pin the thread count. Prints the time, the final loss, pose and
//! accuracy against the ground-truth pose, and each epoch's loss, so runs before and after a
//! change (or of the two searches) can be compared.

use glam::{Quat, Vec3};
use std::time::Instant;
use zeroscene_core::eval::metrics::pose_metrics;
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::depth::{backproject_mask, BackprojectConfig};
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::raster::{render_depth, RasterObject};
use zeroscene_core::geom::sampling::sample_surface;
use zeroscene_core::layout::{optimize_layout, LayoutConfig, LayoutControl, LayoutProblem, NnSearch};

fn main() {
    let raw: Vec<String> = std::env::args().skip(1).collect();
    let kiddo = raw.iter().any(|a| a == "--kiddo");
    let args: Vec<usize> = raw.iter().filter_map(|a| a.parse().ok()).collect();
    let epochs = args.first().copied().unwrap_or(20);
    let iters = args.get(1).copied().unwrap_or(2000);
    let cam = PinholeCamera::new(600.0, 600.0, 320.0, 240.0, 640, 480);
    let mesh = Mesh::cuboid(Vec3::new(0.08, 0.05, 0.03));
    let gt = Similarity::new(Quat::from_euler(glam::EulerRot::XYZ, 0.5, -0.4, 0.3), Vec3::new(0.05, -0.02, 0.8), 1.0);
    let rendered = render_depth(&cam, &[RasterObject { mesh: &mesh, camera_from_object: gt, label: 1 }]);
    let Ok(target) =
        backproject_mask(&rendered.depth, &cam, &rendered.labels.mask(1), &BackprojectConfig::unfiltered())
    else {
        eprintln!("rendered object is not visible");
        return;
    };
    let Ok(model) = sample_surface(&mesh, 2048, 3) else {
        eprintln!("box has no area");
        return;
    };
    let mut config = LayoutConfig::paper();
    if epochs != 20 || iters != 2000 {
        // Same proportions as the paper (2D term from 60 % of each epoch).
        config = config.with_schedule(epochs, iters);
    }
    if kiddo {
        config.nn_search = NnSearch::Kiddo;
    }
    let problem = LayoutProblem { model: &model, target: &target, camera: cam, occlusion: None };
    let start = Instant::now();
    match optimize_layout(&problem, &config, LayoutControl::default()) {
        Ok(r) => {
            let secs = start.elapsed().as_secs_f64();
            println!(
                "{epochs} epochs x {iters} iterations, {:?} search: {secs:.2} s wall, {} target points",
                config.nn_search, r.target_points_used
            );
            println!("loss {:.9e}, best epoch {}", r.loss, r.best_epoch);
            println!("pose {:?}", r.camera_from_object);
            if let Ok(m) = pose_metrics(&model.points, &r.camera_from_object, &gt, 0.005) {
                println!(
                    "ADD-S {:.2} % of diameter, scale error {:.1} %, rotation error {:.2} deg, centroid error {:.1} mm",
                    100.0 * m.add_s_over_diameter,
                    100.0 * m.scale_error,
                    m.rotation_error_deg,
                    1000.0 * m.centroid_error
                );
            }
            for (i, e) in r.epochs.iter().enumerate() {
                println!("epoch {i}: final loss {:.9e}", e.final_loss);
            }
        }
        Err(e) => eprintln!("layout failed: {e}"),
    }
}
