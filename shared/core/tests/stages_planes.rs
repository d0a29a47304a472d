//! Background planes (paper Sec. 3.2): synthetic rooms with known planes, and the real YCB-Video
//! tabletop's background.
//!
//! Run: `cargo test -p zeroscene-core --test stages_planes -- --nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod stages_common;

use glam::{Vec2, Vec3};
use stages_common::*;
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::plane::Plane;
use zeroscene_core::scene::planes::{
    apply_background_scale, calibrate_background_scale, fit_background_planes, ContactObservation, PlaneFitConfig,
    PlaneLabel,
};

/// Deterministic uniform / normal samples.
struct Lcg(u64);
impl Lcg {
    fn uniform(&mut self) -> f32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 + 0.5) / (1u64 << 24) as f32
    }
    fn normal(&mut self) -> f32 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
    }
}

struct Room {
    camera: PinholeCamera,
    planes: Vec<(Plane, PlaneLabel)>,
    points: Vec<Vec3>,
    colors: Vec<[f32; 3]>,
}

/// Camera 1.5 m above a floor, pitched 20 deg down; a back wall 4 m ahead and a left wall 2 m
/// to the side. Points: one per 2x2 pixels, ray-cast, with 3 mm Gaussian noise along the
/// normal, plus 5 % uniform outliers in the room.
fn room() -> Room {
    let camera = PinholeCamera::from_fov_y(60f32.to_radians(), 640, 480);
    let pitch = 20f32.to_radians();
    let up = -Vec3::new(0.0, pitch.cos(), pitch.sin());
    let forward_h = (Vec3::Z - up * up.dot(Vec3::Z)).normalize();
    let planes = vec![
        (Plane { normal: up, offset: 1.5 }, PlaneLabel::Floor),
        (Plane { normal: -forward_h, offset: 4.0 }, PlaneLabel::Wall),
        (Plane { normal: Vec3::X, offset: 2.0 }, PlaneLabel::Wall),
    ];
    let mut rng = Lcg(7);
    let (mut points, mut colors) = (Vec::new(), Vec::new());
    for y in (0..480).step_by(2) {
        for x in (0..640).step_by(2) {
            let dir = camera.unproject(Vec2::new(x as f32, y as f32), 1.0);
            let hit = planes
                .iter()
                .enumerate()
                .filter_map(|(k, (p, _))| p.intersect_ray(dir).map(|t| (t, k)))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            if let Some((t, k)) = hit {
                if t * dir.length() > 12.0 {
                    continue;
                }
                let p = t * dir + planes[k].0.normal * 0.003 * rng.normal();
                points.push(p);
                colors.push([k as f32 / 3.0, 0.5, 0.5]);
            }
        }
    }
    let n_out = points.len() / 20;
    for _ in 0..n_out {
        points.push(Vec3::new(-2.0 + 6.0 * rng.uniform(), -1.0 + 2.5 * rng.uniform(), 0.5 + 4.0 * rng.uniform()));
        colors.push([1.0, 0.0, 0.0]);
    }
    Room { camera, planes, points, colors }
}

#[test]
fn synthetic_room_planes_recovered() {
    let room = room();
    let photo = zeroscene_core::geom::mesh::Rgba8Image::new(640, 480, [90, 90, 90, 255]);
    let t0 = std::time::Instant::now();
    let result =
        fit_background_planes(&room.points, Some(&room.colors), &room.camera, Some(&photo), &PlaneFitConfig::default())
            .unwrap();
    println!(
        "{} points ({} used) -> {} planes in {:.2} s; up {:?}",
        room.points.len(),
        result.points_used,
        result.planes.len(),
        t0.elapsed().as_secs_f32(),
        result.up_in_camera
    );
    assert_eq!(
        result.planes.len(),
        3,
        "{:?}",
        result.planes.iter().map(|p| (p.plane, p.label, p.points.len())).collect::<Vec<_>>()
    );
    for (gt, label) in &room.planes {
        let found = result
            .planes
            .iter()
            .max_by(|a, b| a.plane.normal.dot(gt.normal).total_cmp(&b.plane.normal.dot(gt.normal)))
            .unwrap();
        let angle_deg = found.plane.normal.dot(gt.normal).clamp(-1.0, 1.0).acos().to_degrees();
        let offset_err = (found.plane.offset - gt.offset).abs();
        println!(
            "{label:?}: normal error {angle_deg:.3} deg, offset error {:.2} mm, rms {:.2} mm, {} inliers",
            offset_err * 1e3,
            found.rms_m * 1e3,
            found.points.len()
        );
        assert!(angle_deg < 1.0, "{label:?}: normal off by {angle_deg} deg");
        assert!(offset_err < 0.01, "{label:?}: offset off by {offset_err} m");
        assert_eq!(found.label, *label);
        // Denoised points lie on the plane; the mesh is planar, faces the camera, is textured
        // through the input camera.
        assert!(found.points.iter().all(|p| found.plane.signed_distance(*p).abs() < 1e-4));
        let mesh = &found.mesh;
        mesh.validate().unwrap();
        assert!(mesh.triangle_count() > 10);
        assert!(mesh.positions.iter().all(|p| found.plane.signed_distance(*p).abs() < 1e-4));
        for t in 0..mesh.triangle_count() {
            let [a, b, c] = mesh.triangle(t);
            assert!((b - a).cross(c - a).dot(found.plane.normal) > 0.0, "triangle {t} faces away");
        }
        for (p, uv) in mesh.positions.iter().zip(&mesh.uvs) {
            let px = room.camera.project(*p).unwrap();
            assert!((uv.x * 640.0 - 0.5 - px.x).abs() < 1e-2 && (uv.y * 480.0 - 0.5 - px.y).abs() < 1e-2);
        }
        // Inliers are mostly true plane points (outliers are red).
        let red = found.colors.iter().filter(|c| c[0] == 1.0).count();
        assert!(red * 50 < found.points.len(), "{red} outliers of {}", found.points.len());
        let asset = found.to_asset("plane");
        assert_eq!(asset.kind, zeroscene_core::scene::AssetKind::Background);
    }
    // Outline area: the floor region seen by the camera is large, the mesh covers it.
    let floor = result.planes.iter().find(|p| p.label == PlaneLabel::Floor).unwrap();
    assert!(floor.mesh.area() > 5.0, "floor mesh area {}", floor.mesh.area());
}

#[test]
fn convex_hull_outline_and_scale_calibration() {
    let room = room();
    let cfg = PlaneFitConfig { outline: zeroscene_core::scene::planes::PlaneOutline::ConvexHull, ..Default::default() };
    let mut result = fit_background_planes(&room.points, None, &room.camera, None, &cfg).unwrap();
    for p in &result.planes {
        assert!(p.mesh.triangle_count() >= 1);
        assert!(p.mesh.positions.iter().all(|q| p.plane.signed_distance(*q).abs() < 1e-4));
    }
    // An object whose contact pixels (rows 400-410 around the centre column) are at twice the
    // background's depth there: the background must be scaled by 2.
    let floor = result.planes.iter().find(|p| p.label == PlaneLabel::Floor).unwrap().plane;
    let pixels: Vec<Vec2> = (300..340).map(|x| Vec2::new(x as f32, 405.0)).collect();
    let z_bg = floor.intersect_ray(room.camera.unproject(pixels[20], 1.0)).unwrap();
    let other = ContactObservation {
        pixels: vec![Vec2::new(320.0, 470.0)],
        depth_m: 2.0 * floor.intersect_ray(room.camera.unproject(Vec2::new(320.0, 470.0), 1.0)).unwrap(),
    };
    let cal =
        calibrate_background_scale(&result, &room.camera, &[ContactObservation { pixels, depth_m: 2.0 * z_bg }, other])
            .unwrap();
    assert!((cal.scale - 2.0).abs() < 1e-3, "{cal:?}");
    let before = result.planes[0].mesh.uvs.clone();
    apply_background_scale(&mut result, cal.scale).unwrap();
    let floor_after = result.planes.iter().find(|p| p.label == PlaneLabel::Floor).unwrap().plane;
    assert!((floor_after.offset - 2.0 * floor.offset).abs() < 1e-4);
    // Scaling about the camera keeps the projection, so the UVs stay valid.
    for (p, uv) in result.planes[0].mesh.positions.iter().zip(&before) {
        let px = room.camera.project(*p).unwrap();
        assert!((uv.x * 640.0 - 0.5 - px.x).abs() < 1e-2);
    }
    assert!(apply_background_scale(&mut result, -1.0).is_err());
}

#[test]
fn too_few_points_is_an_error() {
    let cam = PinholeCamera::from_fov_y(1.0, 64, 48);
    assert!(fit_background_planes(&[Vec3::Z; 5], None, &cam, None, &PlaneFitConfig::default()).is_err());
    assert!(
        fit_background_planes(&[Vec3::Z; 500], Some(&[[0.0; 3]; 3]), &cam, None, &PlaneFitConfig::default()).is_err()
    );
}

#[test]
fn real_ycbv_table_plane() {
    let depth = load_depth_m("ycbv/000001-depth.png", ycbv_meters_per_unit());
    let (w, h, labels) = load_labels("ycbv/000001-label.png");
    let photo = load_rgba("ycbv/000001-color.png");
    let cam = ycbv_camera();
    let (mut points, mut colors) = (Vec::new(), Vec::new());
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let z = depth.data[i];
            if labels[i] == 0 && z > 0.0 {
                points.push(cam.unproject(Vec2::new(x as f32, y as f32), z));
                let p = photo.pixels[i];
                colors.push([p[0] as f32 / 255.0, p[1] as f32 / 255.0, p[2] as f32 / 255.0]);
            }
        }
    }
    let t0 = std::time::Instant::now();
    let result = fit_background_planes(&points, Some(&colors), &cam, Some(&photo), &PlaneFitConfig::default()).unwrap();
    println!(
        "ycbv background: {} points, {} planes in {:.2} s, up {:?}",
        points.len(),
        result.planes.len(),
        t0.elapsed().as_secs_f32(),
        result.up_in_camera
    );
    for p in &result.planes {
        println!(
            "  {:?} n {:?} d {:.3} m, {} inliers, rms {:.1} mm, mesh {} tris",
            p.label,
            p.plane.normal,
            p.plane.offset,
            p.points.len(),
            p.rms_m * 1e3,
            p.mesh.triangle_count()
        );
    }
    let table = result.planes.iter().find(|p| p.label == PlaneLabel::Table).expect("a table plane");
    // The table is the largest plane, and the ground-truth objects stand on it: their lowest
    // points (along the table normal) are within 2 cm of the plane, and no object is below it.
    assert!(std::ptr::eq(table, &result.planes[0]), "the largest plane should be the table");
    for (_, name, pts) in ycbv_objects_in_camera() {
        let lowest = pts.iter().map(|p| table.plane.signed_distance(*p)).fold(f32::INFINITY, f32::min);
        println!("  {name}: lowest point {:.1} mm above the table", lowest * 1e3);
        assert!(lowest.abs() < 0.02, "{name}: lowest point {lowest} m from the table plane");
    }
}

/// Paper Sec. 3.2, last step: each plane is placed with the layout loss of Eq. 1. The fitted
/// planes are displaced (4 cm along the normal, 3 deg about an in-plane axis, scale 0.95 about
/// the camera, as a background re-estimated from another depth map would be) and the
/// optimisation against the scene's own points must bring each back within 1 cm and 1 deg.
#[test]
fn background_planes_placed_with_the_layout_loss() {
    use zeroscene_core::geom::pose::Similarity;
    use zeroscene_core::scene::planes::{background_layout_config, place_background_planes};
    let room = room();
    let cfg = PlaneFitConfig { outline: zeroscene_core::scene::planes::PlaneOutline::ConvexHull, ..Default::default() };
    let mut result = fit_background_planes(&room.points, None, &room.camera, None, &cfg).unwrap();
    let rms_to = |plane: &zeroscene_core::scene::planes::BackgroundPlane, gt: &Plane| {
        let d: Vec<f32> = plane
            .mesh
            .positions
            .iter()
            .map(|&p| gt.signed_distance(plane.camera_from_object.transform_point(p)))
            .collect();
        (d.iter().map(|x| x * x).sum::<f32>() / d.len() as f32).sqrt()
    };
    let gt_of = |p: &zeroscene_core::scene::planes::BackgroundPlane| {
        room.planes
            .iter()
            .max_by(|a, b| a.0.normal.dot(p.plane.normal).total_cmp(&b.0.normal.dot(p.plane.normal)))
            .unwrap()
            .0
    };
    let mut before = Vec::new();
    for p in &mut result.planes {
        let e1 = p.plane.normal.any_orthonormal_vector();
        let centre = p.points.iter().copied().sum::<Vec3>() / p.points.len() as f32;
        let rot = glam::Quat::from_axis_angle(e1, 3f32.to_radians());
        // About the plane's centre: rotate, then shift along the normal; then scale about the camera.
        let about = Similarity::new(rot, centre - rot * centre + p.plane.normal * 0.04, 1.0);
        p.camera_from_object = Similarity::new(glam::Quat::IDENTITY, Vec3::ZERO, 0.95).compose(&about);
        before.push(rms_to(p, &gt_of(p)));
    }
    let mut layout = background_layout_config();
    // Short schedule for test time, same proportions (2D term from 60 %).
    layout = layout.with_schedule(1, 400);
    let placements = place_background_planes(&mut result, &room.points, &room.camera, &layout, None, None).unwrap();
    assert_eq!(placements.len(), result.planes.len());
    for ((p, pl), b) in result.planes.iter().zip(&placements).zip(&before) {
        let gt = gt_of(p);
        let after = rms_to(p, &gt);
        let n_after = p.camera_from_object.transform_normal(p.plane.normal).normalize();
        let angle = n_after.dot(gt.normal).clamp(-1.0, 1.0).acos().to_degrees();
        println!(
            "{:?}: rms to truth {:.1} -> {:.1} mm, normal error {angle:.2} deg, loss {:.3e} -> {:.3e}, {} iterations",
            p.label,
            b * 1e3,
            after * 1e3,
            pl.loss_before,
            pl.loss_after,
            pl.iterations
        );
        assert!(pl.moved && pl.loss_after < pl.loss_before);
        assert_eq!(pl.iterations, 400);
        assert!(*b > 0.03, "the perturbation should be visible: {b}");
        assert!(after < 0.01, "{:?}: {after} m from the true plane after placement", p.label);
        assert!(angle < 1.0, "{:?}: normal {angle} deg off", p.label);
    }
}
