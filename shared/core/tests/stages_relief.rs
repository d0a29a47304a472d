//! Relief meshes (embedded image-to-3D default): closed, manifold, outward-oriented, textured,
//! on synthetic masks and on a real YCB-Video instance with its real (holey) depth.
//!
//! Run: `cargo test -p zeroscene-core --test stages_relief -- --nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod stages_common;

use stages_common::*;
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::image2d::{GrayF32Image, Mask};
use zeroscene_core::geom::mesh::Rgba8Image;
use zeroscene_core::scene::relief::{mesh_topology, relief_mesh, ReliefConfig, ReliefError};

fn check_closed(name: &str, mesh: &zeroscene_core::geom::mesh::Mesh, expected_euler: i64) {
    mesh.validate().unwrap();
    let topo = mesh_topology(mesh);
    println!("{name}: {} vertices, {} triangles, {topo:?}", mesh.positions.len(), mesh.triangle_count());
    assert!(topo.closed, "{name}: not closed");
    assert!(topo.consistently_oriented, "{name}: inconsistent winding");
    assert!(topo.vertex_manifold, "{name}: non-manifold vertex");
    assert!(topo.signed_volume > 0.0, "{name}: volume {}", topo.signed_volume);
    assert_eq!(topo.euler_characteristic, expected_euler, "{name}: genus");
    assert_eq!(mesh.uvs.len(), mesh.positions.len());
    assert!(
        mesh.uvs.iter().all(|uv| (0.0..=1.0).contains(&uv.x) && (0.0..=1.0).contains(&uv.y)),
        "{name}: UV out of range"
    );
    assert!(mesh.material.base_color_texture.is_some());
}

fn synthetic(mask: &Mask, z: f32) -> (Rgba8Image, GrayF32Image, PinholeCamera) {
    let (w, h) = mask.size();
    let cam = PinholeCamera::from_fov_y(60f32.to_radians(), w, h);
    let mut photo = Rgba8Image::new(w, h, [20, 20, 20, 255]);
    for y in 0..h {
        for x in 0..w {
            photo.set(x, y, [(x * 255 / w) as u8, (y * 255 / h) as u8, 128, 255]);
        }
    }
    // A dome: nearer in the middle.
    let dist = mask.distance_to_boundary();
    let mut depth = GrayF32Image::new(w, h, 0.0);
    for i in 0..depth.data.len() {
        if mask.data[i] {
            depth.data[i] = z - 0.002 * dist.data[i].min(20.0);
        }
    }
    (photo, depth, cam)
}

#[test]
fn disc_is_closed_sphere_topology() {
    let mask = disc(160, 120, 80.0, 60.0, 40.0);
    let (photo, depth, cam) = synthetic(&mask, 1.0);
    let r = relief_mesh(&photo, &depth, &mask, &cam, &ReliefConfig::default()).unwrap();
    check_closed("disc", &r.mesh, 2);
    // Silhouette: the mesh projects inside the (slightly grown) mask and its centre is at depth.
    let c = r.camera_from_object.translation;
    // The nearest vertex is at the nearest measured depth (the dome top, 1 - 0.002 * 20 m), the
    // centre half a thickness behind the median front depth.
    let z_near = r.mesh.positions.iter().map(|p| p.z + c.z).fold(f32::INFINITY, f32::min);
    assert!((z_near - 0.96).abs() < 0.01, "nearest vertex z {z_near}");
    assert!(c.z > 1.0 && c.z < 1.0 + r.thickness_m, "centre z {}", c.z);
    // Thickness ~ width in metres (80 px at 1 m with fy = 104 px): ~0.77 m.
    let width_m = 80.0 / cam.fx;
    assert!((r.thickness_m - width_m).abs() < 0.15 * width_m, "{} vs {width_m}", r.thickness_m);
    for p in &r.mesh.positions {
        let px = cam.project(*p + c).unwrap();
        assert!(
            mask.dilate(5).get_or_false(px.x.round() as i64, px.y.round() as i64),
            "vertex projects outside at {px}"
        );
    }
}

#[test]
fn l_shape_and_diagonal_touch() {
    let mut mask = rect(120, 120, 20, 20, 50, 100).union(&rect(120, 120, 20, 70, 100, 100));
    // Two blocks touching only at a corner: made manifold by the repair.
    mask = mask.union(&rect(120, 120, 100, 100, 116, 116));
    let (photo, depth, cam) = synthetic(&mask, 0.8);
    let cfg = ReliefConfig { cell_px: 4, ..Default::default() };
    let r = relief_mesh(&photo, &depth, &mask, &cam, &cfg).unwrap();
    check_closed("L-shape", &r.mesh, 2);
}

#[test]
fn mask_with_hole_is_a_torus_or_filled() {
    let ring = disc(200, 200, 100.0, 100.0, 70.0).intersection(&Mask {
        width: 200,
        height: 200,
        data: disc(200, 200, 100.0, 100.0, 30.0).data.iter().map(|b| !b).collect(),
    });
    let (photo, depth, cam) = synthetic(&ring, 1.5);
    let kept = relief_mesh(&photo, &depth, &ring, &cam, &ReliefConfig::default()).unwrap();
    check_closed("ring (hole kept)", &kept.mesh, 0);
    let filled = relief_mesh(&photo, &depth, &ring, &cam, &ReliefConfig { fill_holes: true, ..Default::default() });
    // The filled hole has no depth of its own; it is filled from the surrounding ring.
    check_closed("ring (hole filled)", &filled.unwrap().mesh, 2);
}

#[test]
fn bad_inputs_are_errors() {
    let mask = Mask::new(32, 32);
    let (photo, depth, cam) = synthetic(&mask, 1.0);
    assert!(matches!(
        relief_mesh(&photo, &depth, &mask, &cam, &ReliefConfig::default()),
        Err(ReliefError::EmptyMask(_))
    ));
    let m = rect(32, 32, 4, 4, 20, 20);
    let zero = GrayF32Image::new(32, 32, 0.0);
    assert!(matches!(relief_mesh(&photo, &zero, &m, &cam, &ReliefConfig::default()), Err(ReliefError::NoDepth)));
    assert!(relief_mesh(&photo, &GrayF32Image::new(31, 32, 1.0), &m, &cam, &ReliefConfig::default()).is_err());
}

#[test]
fn real_ycbv_instances() {
    let photo = load_rgba("ycbv/000001-color.png");
    let depth = load_depth_m("ycbv/000001-depth.png", ycbv_meters_per_unit());
    let (w, h, labels) = load_labels("ycbv/000001-label.png");
    let cam = ycbv_camera();
    let mut ids: Vec<u8> = labels.iter().copied().filter(|&l| l > 0).collect();
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 3);
    for id in ids {
        let mask = label_mask(w, h, &labels, |l| l == id);
        let holes =
            (0..mask.data.len()).filter(|&i| mask.data[i] && (depth.data[i].is_nan() || depth.data[i] <= 0.0)).count();
        let r = relief_mesh(&photo, &depth, &mask, &cam, &ReliefConfig::default()).unwrap();
        println!("label {id}: {} mask px, {holes} without depth, thickness {:.3} m", mask.area(), r.thickness_m);
        check_closed(&format!("ycbv label {id}"), &r.mesh, expected_euler(&mask));
        // The front surface lies at the measured depth: the mesh centre is within the object's
        // depth range plus half its thickness.
        let mut zs: Vec<f32> =
            (0..mask.data.len()).filter(|&i| mask.data[i] && depth.data[i] > 0.0).map(|i| depth.data[i]).collect();
        zs.sort_by(|a, b| a.total_cmp(b));
        let c = r.camera_from_object.translation;
        assert!(
            c.z > zs[0] && c.z < zs[zs.len() - 1] + r.thickness_m,
            "centre z {} vs depth {}..{}",
            c.z,
            zs[0],
            zs[zs.len() - 1]
        );
        // The front surface is the object's real surface: front vertices (the first half) lie
        // near the ground-truth model points.
        let gt_pts = &ycbv_objects_in_camera().into_iter().find(|o| o.0 == id).unwrap().2;
        let front = &r.mesh.positions[..r.mesh.positions.len() / 2];
        let mut d: Vec<f32> =
            front.iter().map(|p| gt_pts.iter().map(|q| (*p + c - *q).length()).fold(f32::INFINITY, f32::min)).collect();
        d.sort_by(|a, b| a.total_cmp(b));
        let (median, p90) = (d[d.len() / 2], d[d.len() * 9 / 10]);
        println!("  front surface to GT model: median {:.1} mm, 90% {:.1} mm", median * 1e3, p90 * 1e3);
        assert!(median < 0.006 && p90 < 0.015, "median {median} p90 {p90}");
        // Objects are 5-15 cm across.
        assert!(r.thickness_m > 0.03 && r.thickness_m < 0.25, "thickness {}", r.thickness_m);
    }
}

/// Euler characteristic expected for the meshed mask: 2 - 2 * (number of holes in the largest
/// component), estimated from the mask itself (holes larger than a few cells survive meshing).
fn expected_euler(mask: &Mask) -> i64 {
    let main = mask.largest_component();
    let holes = main.fill_holes().intersection(&Mask {
        width: main.width,
        height: main.height,
        data: main.data.iter().map(|b| !b).collect(),
    });
    let big_holes = holes.connected_components(false).areas.iter().filter(|&&a| a >= 64).count() as i64;
    2 - 2 * big_holes
}

#[test]
fn texture_holds_only_object_colours_and_the_silhouette_is_the_mask() {
    // A red disc on a blue background, with a ring of far background depth bleeding into the
    // mask's edge: the mesh must take no blue texel, no sheet towards the far depth, and seen
    // from the camera it must cover the mask.
    let mask = disc(160, 120, 80.0, 60.0, 30.0);
    let (w, h) = mask.size();
    let cam = PinholeCamera::from_fov_y(60f32.to_radians(), w, h);
    let mut photo = Rgba8Image::new(w, h, [0, 0, 255, 255]);
    let mut depth = GrayF32Image::new(w, h, 0.0);
    let inner = mask.erode(2);
    for i in 0..mask.data.len() {
        if mask.data[i] {
            photo.pixels[i] = [220, 30, 30, 255];
            depth.data[i] = if inner.data[i] { 1.0 } else { 3.0 };
        }
    }
    let r = relief_mesh(&photo, &depth, &mask, &cam, &ReliefConfig::default()).unwrap();
    let tex = r.mesh.material.base_color_texture.as_ref().unwrap();
    assert!(tex.pixels.iter().all(|p| p[2] < 100), "a background texel reached the texture");
    let c = r.camera_from_object.translation;
    let z_max_front =
        r.mesh.positions.iter().take(r.mesh.positions.len() / 2).map(|p| p.z + c.z).fold(0.0f32, f32::max);
    assert!(z_max_front < 1.2, "the front reaches the bled depth: {z_max_front}");
    let iou = zeroscene_core::eval::fidelity::silhouette_iou(&r.mesh, r.camera_from_object, &cam, &mask);
    assert!(iou >= 0.95, "silhouette IoU {iou}");
    // The back is the front mirrored left-right: UVs of back vertices are mirrored in u.
    let n = r.mesh.positions.len() / 2;
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for k in 0..n {
        let (f, b) = (r.mesh.uvs[k], r.mesh.uvs[n + k]);
        assert!((f.y - b.y).abs() < 1e-6);
        lo = lo.min(f.x + b.x);
        hi = hi.max(f.x + b.x);
    }
    assert!(hi - lo < 1e-3, "front u + back u is constant (a mirror): {lo}..{hi}");
}

#[test]
fn the_back_stops_at_a_known_support() {
    // A disc seen from straight above a table 5 cm behind its nearest point: without the support
    // the back reaches as deep as the disc is wide (through the table); with it, no vertex lies
    // beyond the table but by a thin minimum thickness, and the mesh stays closed.
    let mask = disc(160, 120, 80.0, 60.0, 40.0);
    let (photo, depth, cam) = synthetic(&mask, 1.0);
    let table = zeroscene_core::geom::plane::Plane { normal: glam::Vec3::NEG_Z, offset: 1.05 };
    let free = relief_mesh(&photo, &depth, &mask, &cam, &ReliefConfig::default()).unwrap();
    let cfg = ReliefConfig { backstops: vec![table], ..Default::default() };
    let r = relief_mesh(&photo, &depth, &mask, &cam, &cfg).unwrap();
    check_closed("disc on a table", &r.mesh, 2);
    let deepest = |m: &zeroscene_core::scene::relief::ReliefResult| {
        m.mesh.positions.iter().map(|p| m.camera_from_object.transform_point(*p).z).fold(f32::MIN, f32::max)
    };
    println!("deepest: free {:.3} m, on the table {:.3} m", deepest(&free), deepest(&r));
    assert!(deepest(&free) > 1.2, "the free back goes through the table: {}", deepest(&free));
    // At most the thin minimum (2 % of the thickness) past the table where the front touches it.
    assert!(deepest(&r) <= 1.05 + 0.02 * r.thickness_m + 1e-4, "{}", deepest(&r));
    assert!(deepest(&r) > 1.0, "the object keeps a volume");
}

#[test]
fn an_upright_cylinder_gets_a_round_back() {
    // A can seen from the side, level: its silhouette a rectangle, its measured front a circle's
    // near half. With volume from the silhouette the mesh is a solid of revolution: the back
    // lies a radius behind the axis on the centre line and meets the front at the sides (the
    // slab's mirrored back is as deep there as in the middle).
    let (w, h) = (160u32, 160u32);
    let cam = PinholeCamera::new(400.0, 400.0, 80.0, 80.0, w, h);
    let (z_axis, radius_m) = (1.0f32, 0.075f32);
    let r_px = radius_m * cam.fx / z_axis; // 30 px
    let mut mask = Mask::new(w, h);
    let mut depth = GrayF32Image::new(w, h, 0.0);
    let photo = Rgba8Image::new(w, h, [200, 40, 40, 255]);
    for y in 30..140u32 {
        for x in 0..w {
            let t = (x as f32 + 0.5 - 80.0) / r_px;
            if t.abs() < 1.0 {
                mask.set(x, y, true);
                depth.set(x, y, z_axis - radius_m * (1.0 - t * t).sqrt());
            }
        }
    }
    use zeroscene_core::scene::shapes::ShapeKind;
    // A measured front of a centrally symmetric mask is reflected through the centre; the
    // depth prior's front (not measured) gets the solid of revolution. Both give the can's back.
    for (measured, kind) in [(true, ShapeKind::PointReflection), (false, ShapeKind::Revolution)] {
        let cfg = ReliefConfig { front_is_measured: measured, ..ReliefConfig::default() };
        let r = relief_mesh(&photo, &depth, &mask, &cam, &cfg).unwrap();
        check_closed("cylinder", &r.mesh, 2);
        assert_eq!(r.shape.map(|s| s.0), Some(kind), "{:?}", r.shape);
        let n = r.mesh.positions.len() / 2;
        let world: Vec<glam::Vec3> =
            r.mesh.positions.iter().map(|p| r.camera_from_object.transform_point(*p)).collect();
        // Back vertices near the centre column and near a side (|x| = 0.8 r), mid-height.
        let pick = |x_m: f32| {
            (n..2 * n)
                .filter(|&k| (world[k].y).abs() < 0.03 && (world[k].x - x_m).abs() < 0.006)
                .map(|k| world[k].z)
                .fold(f32::NAN, f32::max)
        };
        let (centre, side) = (pick(0.0), pick(0.8 * radius_m));
        println!(
            "back depth: centre {centre:.4} m (true {:.4}), side {side:.4} m (true {:.4})",
            z_axis + radius_m,
            z_axis + 0.6 * radius_m
        );
        assert!((centre - (z_axis + radius_m)).abs() < 0.2 * radius_m, "{centre}");
        assert!((side - (z_axis + 0.6 * radius_m)).abs() < 0.2 * radius_m, "{side}");
        let iou = zeroscene_core::eval::fidelity::silhouette_iou(&r.mesh, r.camera_from_object, &cam, &mask);
        assert!(iou >= 0.95, "silhouette IoU {iou}");
    }
    // With volume from the silhouette off, the back is the slab's: as deep at the side as in the
    // middle, give or take the front's own curvature.
    let slab_cfg = ReliefConfig {
        shapes: zeroscene_core::scene::shapes::ShapeConfig { enabled: false, ..Default::default() },
        ..Default::default()
    };
    let slab = relief_mesh(&photo, &depth, &mask, &cam, &slab_cfg).unwrap();
    assert!(slab.shape.is_none());
}

#[test]
fn a_hollow_front_does_not_push_the_back_through_the_object() {
    // A bowl seen from above shows its inner bottom in the middle: the front there is deep.
    // The back stops a half-depth behind the shape's axis (fitted over the whole front), not
    // twice the half-depth behind the inner bottom.
    let mask = disc(160, 120, 80.0, 60.0, 40.0);
    let (photo, mut depth, cam) = synthetic(&mask, 1.0);
    let inner = disc(160, 120, 80.0, 60.0, 20.0);
    for i in 0..depth.data.len() {
        if inner.data[i] {
            depth.data[i] += 0.1;
        }
    }
    let r = relief_mesh(&photo, &depth, &mask, &cam, &ReliefConfig::default()).unwrap();
    check_closed("bowl", &r.mesh, 2);
    let n = r.mesh.positions.len() / 2;
    let z = |k: usize| r.camera_from_object.transform_point(r.mesh.positions[k]).z;
    let deepest_back = (n..2 * n).map(z).fold(0.0f32, f32::max);
    let deepest_front = (0..n).map(z).fold(0.0f32, f32::max);
    // Twice the largest half-depth behind the inner bottom.
    let through_hollow = deepest_front + r.thickness_m;
    println!("deepest front {deepest_front:.3}, back {deepest_back:.3}, front + depth {through_hollow:.3}");
    assert!(deepest_back < through_hollow - 0.05, "{deepest_back} vs {through_hollow}");
    assert!(deepest_back > deepest_front, "the back stays behind the front");
}

#[test]
fn a_box_without_depth_becomes_a_box_on_its_support() {
    // Without depth, a box-like silhouette standing on the prior's support is fitted with a box
    // (issue 15's cuboid): the prior's front is the box's near faces, the relief's back its far
    // faces, and the silhouette from the input camera is still the mask.
    use glam::{Vec2, Vec3};
    use zeroscene_core::geom::plane::Plane;
    use zeroscene_core::scene::depth_prior::{depth_prior_with_up, DepthPriorConfig};
    use zeroscene_core::scene::shapes::cuboid::Cuboid;
    use zeroscene_core::scene::shapes::ShapeKind;
    let (w, h) = (320u32, 240u32);
    let cam = PinholeCamera::new(500.0, 500.0, 160.0, 120.0, w, h);
    let pitch = 40f32.to_radians();
    let up = Vec3::new(0.0, -pitch.cos(), -pitch.sin());
    let height = 0.6;
    let support = Plane { normal: up, offset: height };
    let ray = cam.unproject(Vec2::new(160.0, 150.0), 1.0);
    let ground = ray * support.intersect_ray(ray).unwrap();
    // Turned 30 degrees: its silhouette is no mirror image of itself (a symmetric one
    // would stay a solid of revolution).
    let turn = Vec3::new(30f32.to_radians().cos(), 0.0, 30f32.to_radians().sin());
    let a1 = (turn - turn.dot(up) * up).normalize();
    let truth = Cuboid {
        centre: ground + 0.075 * up,
        axes: [a1, up.cross(a1).normalize(), up],
        half: Vec3::new(0.06, 0.04, 0.075),
        iou: 1.0,
    };
    let mut mask = Mask::new(w, h);
    for y in 0..h {
        for x in 0..w {
            if truth.ray_depths(&cam, Vec2::new(x as f32, y as f32)).is_some() {
                mask.set(x, y, true);
            }
        }
    }
    let fit = zeroscene_core::scene::shapes::cuboid::fit_cuboid(&mask, &cam, &support).unwrap();
    println!("fit: centre {} half {} (truth {} {}), iou {}", fit.centre, fit.half, truth.centre, truth.half, fit.iou);
    let cfg = DepthPriorConfig { camera_height_m: height, ..DepthPriorConfig::default() };
    let prior = depth_prior_with_up(&cam, std::slice::from_ref(&mask), &cfg, Some(up)).unwrap();
    assert_eq!(prior.shapes, vec![Some(ShapeKind::Cuboid)]);
    let photo = Rgba8Image::new(w, h, [90, 60, 200, 255]);
    let rc = ReliefConfig {
        backstops: vec![prior.support, Plane { normal: glam::Vec3::NEG_Z, offset: prior.far_wall_m }],
        up: Some(up),
        front_is_measured: false,
        support: Some(prior.support),
        ..ReliefConfig::default()
    };
    let r = relief_mesh(&photo, &prior.depth, &mask, &cam, &rc).unwrap();
    check_closed("box", &r.mesh, 2);
    assert_eq!(r.shape.map(|s| s.0), Some(ShapeKind::Cuboid), "{:?}", r.shape);
    // Front and back vertices against the true box's entry and exit depths along their rays.
    let n = r.mesh.positions.len() / 2;
    let (mut front_err, mut back_err) = (Vec::new(), Vec::new());
    for k in 0..n {
        let (f, b) = (
            r.camera_from_object.transform_point(r.mesh.positions[k]),
            r.camera_from_object.transform_point(r.mesh.positions[n + k]),
        );
        if let Some((z_in, z_out)) = cam.project(f).and_then(|px| truth.ray_depths(&cam, px)) {
            front_err.push((f.z - z_in).abs());
            back_err.push((b.z - z_out).abs());
        }
    }
    let med = |v: &mut Vec<f32>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    let (fe, be) = (med(&mut front_err), med(&mut back_err));
    println!("box: median front error {:.1} mm, back {:.1} mm over {} rays", fe * 1e3, be * 1e3, front_err.len());
    assert!(fe < 0.01 && be < 0.015, "front {fe} back {be}");
    let iou = zeroscene_core::eval::fidelity::silhouette_iou(&r.mesh, r.camera_from_object, &cam, &mask);
    assert!(iou >= 0.95, "silhouette IoU {iou}");
}
