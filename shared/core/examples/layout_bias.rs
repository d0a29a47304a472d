//! Where does the layout's scale bias come from (issue 19)? Runs layout variants on the real
//! YCB-Video frame and on synthetic frames (`zeroscene_core::eval::synthetic`) and prints mean
//! ADD-S / d, scale error and centroid error per variant.
//!
//! ```text
//! cargo run --release -p zeroscene-core --features parallel --example layout_bias -- \
//!   [--data ../shared/eval-data] [--epochs 20] [--iterations 2000] [--seeds 3] [--clean] \
//!   [--sets real,ycbv,lmo] VARIANT...
//! ```
//! Variants: see `apply_variant` (e.g. `paper`, `vis`, `paper-noerode`, `user`).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // a measurement tool: a failed read is its report

mod common;

use std::path::{Path, PathBuf};

use glam::Vec3;
use zeroscene_core::eval::metrics::{pose_metrics, symmetric_rotation_error_deg, symmetry_rotations};
use zeroscene_core::eval::synthetic::{render_frame, SensorNoise, SyntheticConfig, SyntheticModel};
use zeroscene_core::formats::{load_asset, AssetGeometry};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::depth::{backproject_mask, BackprojectConfig, DepthImage, LabelImage};
use zeroscene_core::geom::pointcloud::PointSet;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::sampling::sample_surface;
use zeroscene_core::layout::{
    optimize_layout, refine_from, support_plane, LayoutConfig, LayoutControl, LayoutProblem, Occlusion,
};

struct Frame {
    id: String,
    camera: PinholeCamera,
    depth: DepthImage,
    labels: LabelImage,
    /// (label, model index, gt)
    objects: Vec<(u32, usize, Similarity)>,
}

struct Model {
    name: String,
    /// Asset points for the layout (object units), and the model's for metrics.
    points: PointSet,
    synth: SyntheticModel,
    symmetries: Vec<glam::Quat>,
}

fn apply_variant(name: &str, base: &LayoutConfig) -> Option<(LayoutConfig, BackprojectConfig)> {
    let mut c = base.clone();
    let mut b = BackprojectConfig::default();
    for part in name.split('+') {
        match part {
            "paper" => {}
            "user" => c = LayoutConfig::user().with_schedule(base.epochs, base.iterations_per_epoch),
            "vis" => c.visibility.enabled = true,
            "noerode" => b.erode_px = 0,
            "nofilter" => {
                b.depth_mad_k = None;
                b.sor_k = None;
            }
            "no2d" => c.lambda_2d = 0.0,
            "refine" => c.refine.enabled = true,
            "up" => {
                c.refine.scale_starts = 2;
                c.refine.max_scale_start = 1.25;
            }
            "ss3" => c.refine.scale_starts = 3,
            "ss5" => {
                c.refine.scale_starts = 5;
                c.refine.max_scale_start = 2.2;
            }
            "c10" => c.refine.candidates = 10,
            "call" => c.refine.candidates = usize::MAX,
            "probe" => c.refine.probe_iterations = c.refine.iterations / 4,
            "nosil" => c.refine.silhouette = false,
            "r800" => c.refine.iterations = 800,
            "rlr5" => c.refine.lr = 0.005,
            "rl2x" => c.refine.lambda_2d *= 4.0,
            "rl2half" => c.refine.lambda_2d *= 0.25,
            "r2d0" => c.refine.lambda_2d = 0.0,
            "r3d0" => c.refine.lambda_3d = 0.0,
            "full" => c.refine.full_mask_target = true,
            "ff" => c.refine.filter_full_target = true,
            "bh10" => c.refine.behind_m = Some(0.01),
            "bh20" => c.refine.behind_m = Some(0.02),
            "gm5" => c.refine.robust_m = Some(0.005),
            "gm10" => c.refine.robust_m = Some(0.01),
            "gm3" => c.refine.robust_m = Some(0.003),
            "sup0" => c.refine.support_weight = 0.0,
            "sup1" => c.refine.support_weight = 1.0,
            "sup4" => c.refine.support_weight = 4.0,
            "sup16" => c.refine.support_weight = 16.0,
            "sf2" => c.refine.support_faces = 2,
            "sf4" => c.refine.support_faces = 4,
            "sy12" => c.refine.support_yaws = 12,
            "nosnap" => c.refine.support_snap = false,
            "con1" => c.refine.support_contact_m = 0.01,
            "con4" => c.refine.support_contact_m = 0.04,
            "mp8k" => c.model_points = 8192,
            "nonorm" => c.visibility.use_normals = false,
            "occ3" => c.visibility.occlusion_tolerance_m = 0.003,
            "occ30" => c.visibility.occlusion_tolerance_m = 0.03,
            "fs0" => c.visibility.free_space_margin_m = Some(0.0),
            "fs5" => c.visibility.free_space_margin_m = Some(0.005),
            "fs10" => c.visibility.free_space_margin_m = Some(0.01),
            "noz" => c.visibility.zbuffer = false,
            "fc2" => c.visibility.min_facing_cos = 0.2,
            "tol1" => c.visibility.depth_tolerance_factor = 1.0,
            _ => return None,
        }
    }
    Some((c, b))
}

fn read_png_u32(path: &Path) -> (u32, u32, Vec<u32>) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (w, h) = (img.width(), img.height());
    let v = match img {
        image::DynamicImage::ImageLuma8(b) => b.into_raw().into_iter().map(u32::from).collect(),
        image::DynamicImage::ImageLuma16(b) => b.into_raw().into_iter().map(u32::from).collect(),
        _ => panic!("{}: not single-channel", path.display()),
    };
    (w, h, v)
}

/// Surface samples of mesh models (`LAYOUT_BIAS_SAMPLES`, default 2,621 as YCB-Video's points).
fn mesh_samples() -> usize {
    std::env::var("LAYOUT_BIAS_SAMPLES").ok().and_then(|v| v.parse().ok()).unwrap_or(2621)
}

fn load_model(path: &Path, units_to_m: f32) -> Model {
    let bytes = std::fs::read(path).unwrap();
    let a = load_asset(&bytes, &path.to_string_lossy(), &|_: &str| Err("no".to_owned())).unwrap();
    let name = path
        .parent()
        .and_then(|p| p.file_name())
        .map(|s| s.to_string_lossy().to_string())
        .filter(|s| s != "models")
        .unwrap_or(a.name.clone());
    let (points, mesh) = match &a.geometry {
        AssetGeometry::Meshes(_) => {
            let m = a.merged_mesh().unwrap();
            (sample_surface(&m, mesh_samples(), 0).unwrap(), Some(m))
        }
        AssetGeometry::Points(p) => (
            PointSet::with_normals(
                p.positions.clone(),
                if p.normals.len() == p.positions.len() { p.normals.clone() } else { Vec::new() },
            ),
            None,
        ),
    };
    let d = zeroscene_core::eval::metrics::diameter(&points.points);
    let symmetries = symmetry_rotations(&points.points, 0.04 * d);

    Model {
        name,
        synth: SyntheticModel { name: String::new(), points: points.points.clone(), mesh, units_to_m },
        points,
        symmetries,
    }
}

fn main() {
    let mut args = common::Args::from_env();
    let data = PathBuf::from(args.value("--data").unwrap_or_else(|| "../shared/eval-data".into()));
    let epochs: usize = args.value("--epochs").map_or(20, |v| v.parse().unwrap());
    let iters: usize = args.value("--iterations").map_or(2000, |v| v.parse().unwrap());
    let seeds: u64 = args.value("--seeds").map_or(3, |v| v.parse().unwrap());
    let sets = args.value("--sets").unwrap_or_else(|| "real,ycbv,lmo".into());
    let clean = args.switch("--clean");
    // Diagnostic: only the refinement, started at the truth (times --start-scale about the
    // centroid): an unbiased loss stays at scale 1.
    let from_truth = args.switch("--from-truth");
    // Diagnostic: also print the refined loss at the result and when refined from the truth.
    let compare_truth = args.switch("--compare-truth");
    let start_scale: f32 = args.value("--start-scale").map_or(1.0, |v| v.parse().unwrap());
    // Diagnostic: print each object's lowest point above the table plane (fitted to the frame's
    // background depth), at the truth and at the result.
    let support = args.switch("--support");
    let variants = args.0;

    let ycbv_dir = data.join("ycbv");
    let mut models: Vec<Model> = ["009_gelatin_box", "025_mug", "061_foam_brick"]
        .iter()
        .map(|n| load_model(&ycbv_dir.join("models").join(n).join("points.xyz"), 1.0))
        .collect();
    let lmo_ids = [1u32, 5, 6, 8, 9, 10, 11, 12];
    let lmo_first = models.len();
    if sets.contains("lmo") {
        for id in lmo_ids {
            let mut m = load_model(&data.join("lmo/models").join(format!("obj_{id:06}.ply")), 0.001);
            m.name = format!("lmo_{id:02}");
            models.push(m);
        }
    }
    for m in &models {
        let c = zeroscene_core::geom::pointcloud::centroid(&m.points.points).unwrap_or(Vec3::ZERO);
        let out = m.points.points.iter().zip(&m.points.normals).filter(|(p, n)| n.dot(**p - c) > 0.0).count();
        eprintln!(
            "{}: {} symmetries, normals {} of {} outward",
            m.name,
            m.symmetries.len(),
            out,
            m.points.normals.len()
        );
    }

    let mut frames = Vec::new();
    if sets.contains("real") {
        let gt: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(ycbv_dir.join("000001-gt.json")).unwrap()).unwrap();
        let camera = PinholeCamera::new(1066.778, 1067.487, 312.9869, 241.3109, 640, 480);
        let (w, h, d) = read_png_u32(&ycbv_dir.join("000001-depth.png"));
        let (_, _, l) = read_png_u32(&ycbv_dir.join("000001-label.png"));
        let depth = DepthImage { width: w, height: h, depth_m: d.iter().map(|&v| v as f32 * 1e-4).collect() };
        let labels = LabelImage { width: w, height: h, labels: l };
        let mut objects = Vec::new();
        for (k, o) in gt["objects"].as_array().unwrap().iter().enumerate() {
            let r: Vec<f32> = o["R_cam_from_model"]
                .as_array()
                .unwrap()
                .iter()
                .flat_map(|row| row.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32))
                .collect();
            let t: Vec<f32> =
                o["t_cam_from_model_m"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect();
            let pose = Similarity::from_rotation_rows(r.try_into().unwrap(), Vec3::new(t[0], t[1], t[2]), 1.0);
            objects.push((o["label_value"].as_u64().unwrap() as u32, k, pose));
        }
        frames.push(Frame { id: "real".into(), camera, depth, labels, objects });
    }
    let mut cfg = SyntheticConfig::default();
    if clean {
        cfg.noise = SensorNoise::none();
    }
    for seed in 0..seeds {
        if sets.contains("ycbv") {
            let idx = vec![0usize, 1, 2];
            frames.push(synth_frame(&format!("ycbv-s{seed}"), &models, &idx, &cfg, seed));
        }
        if sets.contains("lmo") {
            let k = lmo_first + (seed as usize * 3) % lmo_ids.len();
            let idx = vec![
                k,
                lmo_first + (k - lmo_first + 1) % lmo_ids.len(),
                lmo_first + (k - lmo_first + 2) % lmo_ids.len(),
            ];
            frames.push(synth_frame(&format!("lmo-s{seed}"), &models, &idx, &cfg, 100 + seed));
        }
    }

    let base = LayoutConfig::paper().with_schedule(epochs, iters);
    println!("schedule {epochs} x {iters}, {} frames, noise: {}", frames.len(), if clean { "none" } else { "sensor" });
    println!(
        "{:<28} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7}",
        "variant", "ADD-S/d", "|s-1|", "s mean", "cent mm", "max mm", "rot deg"
    );
    for v in &variants {
        let Some((lc, bc)) = apply_variant(v, &base) else {
            eprintln!("unknown variant {v}");
            continue;
        };
        let (mut adds, mut serr, mut sm, mut cent, mut cmax, mut rot, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0f32, 0.0, 0.0);
        let mut per = Vec::new();
        for f in &frames {
            let table = support.then(|| table_plane(f)).flatten();
            for &(label, mi, gt) in &f.objects {
                let m = &models[mi];
                let mask = f.labels.mask(label);
                let target = match backproject_mask(&f.depth, &f.camera, &mask, &bc) {
                    Ok(t) => t,
                    Err(e) => {
                        eprintln!("{} {}: {e}", f.id, m.name);
                        continue;
                    }
                };
                if target.len() < 50 {
                    eprintln!("{} {}: {} target points", f.id, m.name, target.len());
                    continue;
                }
                let background: Vec<bool> = f.labels.labels.iter().map(|&l| l == 0).collect();
                let support = support_plane(&f.depth, &f.camera, &mask, &background);
                let problem = LayoutProblem {
                    model: &m.points,
                    target: &target,
                    camera: f.camera,
                    occlusion: Some(Occlusion { depth: &f.depth, instance_mask: &mask, support }),
                };
                let pose = if from_truth {
                    let mut start = gt;
                    let c = zeroscene_core::geom::pointcloud::centroid(&m.points.points).unwrap_or(Vec3::ZERO);
                    let cc = start.transform_point(c);
                    start.scale *= start_scale;
                    start.translation = cc - start.scale * (start.rotation * c);
                    refine_from(&problem, &lc, start).unwrap().0
                } else {
                    optimize_layout(&problem, &lc, LayoutControl::default()).unwrap().camera_from_object
                };
                if compare_truth {
                    let (_, at_result) = refine_from(&problem, &lc, pose).unwrap();
                    let (tp, at_truth) = refine_from(&problem, &lc, gt).unwrap();
                    eprintln!(
                        "{} {}: refined loss at the result {at_result:.3e} (s {:.3}), from the truth {at_truth:.3e} (s {:.3}){}",
                        f.id,
                        m.name,
                        pose.scale / gt.scale,
                        tp.scale / gt.scale,
                        if at_truth < at_result { "  <- search" } else { "  <- loss" }
                    );
                }
                if let Some(t) = table {
                    let low = |p: &Similarity| {
                        m.points
                            .points
                            .iter()
                            .map(|&x| t.signed_distance(p.transform_point(x)))
                            .fold(f32::MAX, f32::min)
                    };
                    let ray = |p: &Similarity| {
                        let c = zeroscene_core::geom::pointcloud::centroid(&m.points.points).unwrap_or(Vec3::ZERO);
                        let (a, b) = (p.transform_point(c), gt.transform_point(c));
                        let along = (a - b).dot(b.normalize());
                        (along * 1000.0, ((a - b) - along * b.normalize()).length() * 1000.0)
                    };
                    let (along, across) = ray(&pose);
                    // The sensor against the truth: each target point's offset along its ray
                    // from the nearest point of the model at the true pose (median).
                    let posed: Vec<Vec3> = m.points.points.iter().map(|&x| gt.transform_point(x)).collect();
                    let mut offs: Vec<f32> = target
                        .iter()
                        .map(|&q| {
                            let nn = posed
                                .iter()
                                .min_by(|a, b| a.distance_squared(q).total_cmp(&b.distance_squared(q)))
                                .copied()
                                .unwrap_or(q);
                            (q - nn).dot(q.normalize()) * 1000.0
                        })
                        .collect();
                    offs.sort_by(f32::total_cmp);
                    let mut hs: Vec<f32> = target.iter().map(|&q| t.signed_distance(q) * 1000.0).collect();
                    hs.sort_by(f32::total_cmp);
                    eprintln!(
                        "{} {}: observed heights over the table: 2nd percentile {:.1} mm, 98th {:.1} mm",
                        f.id,
                        m.name,
                        hs[hs.len() / 50],
                        hs[hs.len() * 49 / 50]
                    );
                    eprintln!(
                        "{} {}: target behind the true surface along the ray: median {:.1} mm",
                        f.id,
                        m.name,
                        offs[offs.len() / 2]
                    );
                    eprintln!(
                        "{} {}: lowest point above the table: truth {:.1} mm, result {:.1} mm; s {:.3}; centroid off {along:.1} mm along the ray, {across:.1} across",
                        f.id,
                        m.name,
                        low(&gt) * 1000.0,
                        low(&pose) * 1000.0,
                        pose.scale / gt.scale
                    );
                }
                let pm = pose_metrics(&m.points.points, &pose, &gt, 0.01).unwrap();
                let re = symmetric_rotation_error_deg(pose.rotation, gt.rotation, &m.symmetries);
                let s = pose.scale / gt.scale;
                adds += pm.add_s_over_diameter;
                serr += pm.scale_error;
                sm += s;
                cent += pm.centroid_error * 1000.0;
                cmax = cmax.max(pm.centroid_error * 1000.0);
                rot += re;
                n += 1.0;
                per.push(format!(
                    "{}:{}:{:.1}%/s{:.3}/{:.1}mm",
                    f.id,
                    m.name,
                    pm.add_s_over_diameter * 100.0,
                    s,
                    pm.centroid_error * 1000.0
                ));
            }
        }
        println!(
            "{:<28} {:>7.2}% {:>7.2}% {:>8.3} {:>8.2} {:>8.2} {:>7.1}",
            v,
            100.0 * adds / n,
            100.0 * serr / n,
            sm / n,
            cent / n,
            cmax,
            rot / n
        );
        eprintln!("  {}", per.join("  "));
    }
}

/// The table: the plane of most background (label 0) depth points within 5 mm.
fn table_plane(f: &Frame) -> Option<zeroscene_core::geom::plane::Plane> {
    let pts: Vec<Vec3> = (0..f.depth.depth_m.len())
        .filter(|&i| f.labels.labels[i] == 0 && f.depth.depth_m[i] > 0.0)
        .step_by(7)
        .map(|i| {
            let (x, y) = ((i as u32 % f.depth.width) as f32, (i as u32 / f.depth.width) as f32);
            f.camera.unproject(glam::Vec2::new(x, y), f.depth.depth_m[i])
        })
        .collect();
    zeroscene_core::geom::plane::ransac_plane(&pts, 0.005).map(|p| p.oriented_to_camera())
}

fn synth_frame(id: &str, models: &[Model], idx: &[usize], cfg: &SyntheticConfig, seed: u64) -> Frame {
    let ms: Vec<SyntheticModel> = idx.iter().map(|&i| models[i].synth.clone()).collect();
    let f = render_frame(&ms, cfg, seed);
    eprintln!("{id}: visible {:?}", f.visible_pixels);
    dump(id, &f.labels, &f.depth);
    let objects = idx
        .iter()
        .enumerate()
        .filter(|(k, _)| f.visible_pixels[*k] >= 300)
        .map(|(k, &mi)| (k as u32 + 1, mi, f.ground_truth[k]))
        .collect();
    Frame { id: id.into(), camera: f.camera, depth: f.depth, labels: f.labels, objects }
}

/// Debug: writes the synthetic frame's labels as a colour PNG (`LAYOUT_BIAS_DUMP=dir`).
#[allow(dead_code)]
fn dump(id: &str, labels: &LabelImage, depth: &DepthImage) {
    let Ok(dir) = std::env::var("LAYOUT_BIAS_DUMP") else { return };
    let mut img = image::RgbImage::new(labels.width, labels.height * 2);
    for (i, &l) in labels.labels.iter().enumerate() {
        let (x, y) = (i as u32 % labels.width, i as u32 / labels.width);
        let c = [(l * 80 % 256) as u8, (l * 150 % 256) as u8, (l * 40 % 256) as u8];
        img.put_pixel(x, y, image::Rgb(c));
        let d = depth.depth_m[i];
        let g = if d > 0.0 { (255.0 * (1.5 - d).clamp(0.0, 1.0)) as u8 } else { 0 };
        img.put_pixel(x, y + labels.height, image::Rgb([g, g, if d > 0.0 { g } else { 255 }]));
    }
    img.save(format!("{dir}/{id}.png")).unwrap();
}
