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
