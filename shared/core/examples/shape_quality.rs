//! How good are the relief meshes' volumes (issue 15)? Synthetic tabletop frames
//! (`zeroscene_core::eval::synthetic`: YCB-Video and LM-O models at rest, occluding each other,
//! Kinect-like depth noise) with exact masks and poses; every visible object is meshed from its
//! mask with `relief_mesh`, once with the old slab and once with the volume from its silhouette,
//! with the frame's depth and without it (the depth prior, given the true gravity and camera
//! height so that only the shape differs), and scored against its posed model: F-score at 1 cm
//! as placed and at 5 % of the diameter after scaling about the camera to the model's mean depth
//! and after two-way similarity ICP (as `zeroscene eval-geometry --shapes` does on real frames).
//!
//! ```text
//! cargo run --release -p zeroscene-core --example shape_quality -- [--data ../shared/eval-data] [--seeds 3] [--clean]
//! ```

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // a measurement tool: a failed read is its report

mod common;

use std::path::{Path, PathBuf};

use glam::Vec3;
use zeroscene_core::eval::metrics::{diameter, f_score, similarity_icp};
use zeroscene_core::eval::synthetic::{render_frame, SensorNoise, SyntheticConfig, SyntheticModel};
use zeroscene_core::formats::{load_asset, AssetGeometry};
use zeroscene_core::geom::image2d::{GrayF32Image, Mask};
use zeroscene_core::geom::mesh::Rgba8Image;
use zeroscene_core::geom::plane::Plane;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::sampling::sample_surface;
use zeroscene_core::scene::depth_prior::{depth_prior_with_up, DepthPriorConfig};
use zeroscene_core::scene::relief::{relief_mesh, ReliefConfig};
use zeroscene_core::scene::shapes::ShapeConfig;

fn load_model(path: &Path, units_to_m: f32, name: String) -> SyntheticModel {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let a = load_asset(&bytes, &path.to_string_lossy(), &|_: &str| Err("no".to_owned())).unwrap();
    let (points, mesh) = match &a.geometry {
        AssetGeometry::Meshes(_) => {
            let m = a.merged_mesh().unwrap();
            (sample_surface(&m, 4000, 0).unwrap().points, Some(m))
        }
        AssetGeometry::Points(p) => (p.positions.clone(), None),
    };
    SyntheticModel { name, points, mesh, units_to_m }
}

#[derive(Default, Clone, Copy)]
struct Score {
    f1: f32,
    f5_aligned: f32,
    f5_icp: f32,
}

fn score(mesh: &zeroscene_core::geom::mesh::Mesh, pose: &Similarity, gt: &[Vec3]) -> Score {
    let s = sample_surface(mesh, 5000, 7).unwrap();
    let pred: Vec<Vec3> = s.points.iter().map(|p| pose.transform_point(*p)).collect();
    let d = diameter(gt);
    let mean_z = |v: &[Vec3]| v.iter().map(|p| p.z).sum::<f32>() / v.len().max(1) as f32;
    let k = mean_z(gt) / mean_z(&pred).max(1e-6);
    let aligned: Vec<Vec3> = pred.iter().map(|p| *p * k).collect();
    let icp = similarity_icp(&aligned, gt, Similarity::default(), 30).unwrap();
    let fitted: Vec<Vec3> = aligned.iter().map(|p| icp.transform_point(*p)).collect();
    Score {
        f1: f_score(&pred, gt, 0.01).unwrap().f_score,
        f5_aligned: f_score(&aligned, gt, 0.05 * d).unwrap().f_score,
        f5_icp: f_score(&fitted, gt, 0.05 * d).unwrap().f_score,
    }
}

fn main() {
    let mut args = common::Args::from_env();
    let data = PathBuf::from(args.value("--data").unwrap_or_else(|| "../shared/eval-data".into()));
    let seeds: u64 = args.value("--seeds").map_or(3, |v| v.parse().unwrap());
    let clean = args.switch("--clean");

    let ycbv: Vec<SyntheticModel> = ["009_gelatin_box", "025_mug", "061_foam_brick"]
        .iter()
        .map(|n| load_model(&data.join("ycbv/models").join(n).join("points.xyz"), 1.0, (*n).to_owned()))
        .collect();
    let lmo_ids = [1u32, 5, 6, 8, 9, 10, 11, 12];
    let lmo: Vec<SyntheticModel> = lmo_ids
        .iter()
        .map(|id| load_model(&data.join(format!("lmo/models/obj_{id:06}.ply")), 0.001, format!("lmo_{id:02}")))
        .collect();
    let mut cfg = SyntheticConfig::default();
    if clean {
        cfg.noise = SensorNoise::none();
    }
    let mut sets: Vec<(String, Vec<SyntheticModel>, u64)> = Vec::new();
    for seed in 0..seeds {
        sets.push((format!("ycbv-s{seed}"), ycbv.clone(), seed));
        let k = (seed as usize * 3) % lmo.len();
        let pick = (0..3).map(|j| lmo[(k + j) % lmo.len()].clone()).collect();
        sets.push((format!("lmo-s{seed}"), pick, 100 + seed));
    }

    println!("| frame | object | depth | slab: F@1cm / F@5%d aligned / F@5%d ICP | shape | shape: F@1cm / F@5%d aligned / F@5%d ICP |");
    println!("| --- | --- | --- | --- | --- | --- |");
    // (depth?, shapes?) -> sums
    let mut sums = [[Score::default(); 2]; 2];
    let mut worse = [0usize; 2];
    let mut counts = [0usize; 2];
    for (id, models, seed) in &sets {
        let f = render_frame(models, &cfg, *seed);
        let (w, h) = (f.camera.width, f.camera.height);
        let photo = Rgba8Image::new(w, h, [128, 128, 128, 255]);
        let depth = GrayF32Image::from_vec(w, h, f.depth.depth_m.clone()).unwrap();
        // The table: RANSAC over the background's depth points; up towards the camera.
        let table_pts: Vec<Vec3> = (0..(w * h) as usize)
            .filter(|&i| f.labels.labels[i] == 0 && f.depth.depth_m[i] > 0.0)
            .step_by(7)
            .map(|i| {
                f.camera.unproject(glam::Vec2::new((i as u32 % w) as f32, (i as u32 / w) as f32), f.depth.depth_m[i])
            })
            .collect();
        let table = zeroscene_core::geom::plane::ransac_plane(&table_pts, 0.005).expect("table plane");
        let table = table.oriented_to_camera();
        let up = table.normal;
        let objects: Vec<usize> = (0..models.len()).filter(|&k| f.visible_pixels[k] >= 300).collect();
        let masks: Vec<Mask> =
            objects.iter().map(|&k| Mask::from_vec(w, h, f.labels.mask(k as u32 + 1)).unwrap()).collect();
        for with_depth in [true, false] {
            // [slab, shapes] -> per object: score and the shape chosen.
            let runs: Vec<Vec<Option<(Score, String)>>> = [false, true]
                .into_iter()
                .map(|shapes_on| {
                    let mut prior_cfg =
                        DepthPriorConfig { camera_height_m: table.offset, ..DepthPriorConfig::default() };
                    prior_cfg.shapes.enabled = shapes_on;
                    let (z, backstops, support) = if with_depth {
                        (depth.clone(), Vec::new(), None)
                    } else {
                        let p = depth_prior_with_up(&f.camera, &masks, &prior_cfg, Some(up)).unwrap();
                        (p.depth, vec![p.support, Plane { normal: Vec3::NEG_Z, offset: p.far_wall_m }], Some(p.support))
                    };
                    let shapes = ShapeConfig { enabled: shapes_on, ..ShapeConfig::default() };
                    let rc = ReliefConfig {
                        shapes,
                        up: Some(up),
                        backstops,
                        front_is_measured: with_depth,
                        support,
                        ..ReliefConfig::default()
                    };
                    objects
                        .iter()
                        .enumerate()
                        .map(|(j, &k)| {
                            let gt: Vec<Vec3> =
                                models[k].points.iter().map(|p| f.ground_truth[k].transform_point(*p)).collect();
                            match relief_mesh(&photo, &z, &masks[j], &f.camera, &rc) {
                                Ok(r) => Some((
                                    score(&r.mesh, &r.camera_from_object, &gt),
                                    r.shape.map_or("slab".to_owned(), |(kind, sym)| format!("{kind:?} ({sym:.2})")),
                                )),
                                Err(e) => {
                                    eprintln!("{id} {}: {e}", models[k].name);
                                    None
                                }
                            }
                        })
                        .collect()
                })
                .collect();
            let di = usize::from(!with_depth);
            for (j, &k) in objects.iter().enumerate() {
                let (Some((slab, _)), Some((shaped, kind))) = (&runs[0][j], &runs[1][j]) else { continue };
                for (t, sc) in [slab, shaped].into_iter().enumerate() {
                    sums[di][t].f1 += sc.f1;
                    sums[di][t].f5_aligned += sc.f5_aligned;
                    sums[di][t].f5_icp += sc.f5_icp;
                }
                counts[di] += 1;
                let (a, b) = if with_depth { (slab.f1, shaped.f1) } else { (slab.f5_icp, shaped.f5_icp) };
                if b < a {
                    worse[di] += 1;
                }
                println!(
                    "| {id} | {} | {} | {:.3} / {:.3} / {:.3} | {kind} | {:.3} / {:.3} / {:.3} |",
                    models[k].name,
                    if with_depth { "yes" } else { "no" },
                    slab.f1,
                    slab.f5_aligned,
                    slab.f5_icp,
                    shaped.f1,
                    shaped.f5_aligned,
                    shaped.f5_icp
                );
            }
        }
    }
    for (di, name) in ["with depth", "without depth (prior, true gravity and camera height)"].iter().enumerate() {
        let n = counts[di].max(1) as f32;
        let m = |s: &Score| format!("{:.3} / {:.3} / {:.3}", s.f1 / n, s.f5_aligned / n, s.f5_icp / n);
        println!(
            "mean {name} over {} objects: slab {} -> shapes {}; worse than the slab ({}): {}",
            counts[di],
            m(&sums[di][0]),
            m(&sums[di][1]),
            if di == 0 { "F@1cm" } else { "F@5%d ICP" },
            worse[di]
        );
    }
}
