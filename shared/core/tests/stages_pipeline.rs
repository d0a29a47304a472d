//! The photo -> scene stages chained on the real YCB-Video frame: instances from the salient
//! foreground (+ depth), object removal, relief meshes, background planes and their scale
//! calibration against the objects' contact depths; and the same without depth (geometric
//! prior).
//!
//! Run: `cargo test -p zeroscene-core --test stages_pipeline -- --nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod stages_common;

use glam::Vec2;
use stages_common::*;
use zeroscene_core::geom::image2d::{fill_invalid_depth_within, GrayF32Image};
use zeroscene_core::scene::depth_prior::{contact_pixels, depth_prior, DepthPriorConfig};
use zeroscene_core::scene::inpaint::{remove_objects, ObjectRemovalConfig};
use zeroscene_core::scene::instances::{extract_instances, union_mask, InstanceConfig};
use zeroscene_core::scene::planes::{
    calibrate_background_scale, fit_background_planes, ContactObservation, PlaneFitConfig, PlaneLabel,
};
use zeroscene_core::scene::relief::{mesh_topology, relief_mesh, ReliefConfig};

#[test]
fn ycbv_with_depth() {
    let photo = load_rgba("ycbv/000001-color.png");
    let depth = load_depth_m("ycbv/000001-depth.png", ycbv_meters_per_unit());
    let (w, h, labels) = load_labels("ycbv/000001-label.png");
    let cam = ycbv_camera();
    let fg = label_mask(w, h, &labels, |l| l > 0);
    let saliency = GrayF32Image::from_vec(w, h, fg.data.iter().map(|&b| if b { 0.9 } else { 0.05 }).collect()).unwrap();

    let instances = extract_instances(&saliency, &photo, Some(&depth), &InstanceConfig::default()).unwrap().instances;
    assert_eq!(instances.len(), 3);
    let objects = union_mask(&instances, w, h);
    let removal = remove_objects(&photo, &objects, &ObjectRemovalConfig::default()).unwrap();

    let mut contacts = Vec::new();
    for inst in &instances {
        let r = relief_mesh(&photo, &depth, &inst.mask, &cam, &ReliefConfig::default()).unwrap();
        let topo = mesh_topology(&r.mesh);
        assert!(topo.closed && topo.consistently_oriented && topo.signed_volume > 0.0, "{topo:?}");
        // Contact depth = the object's own (hole-filled) depth at its lowest pixels.
        let filled = fill_invalid_depth_within(&depth, &inst.mask);
        let px = contact_pixels(&inst.mask, 0.1);
        let mut z: Vec<f32> = px.iter().map(|p| filled.get(p.x as u32, p.y as u32)).filter(|z| *z > 0.0).collect();
        z.sort_by(|a, b| a.total_cmp(b));
        contacts.push(ContactObservation { pixels: px, depth_m: z[z.len() / 2] });
    }

    // Background: the depth outside the (dilated) objects, textured with the object-free photo.
    let (mut points, mut colors) = (Vec::new(), Vec::new());
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            if !removal.filled_mask.data[i] && depth.data[i] > 0.0 {
                points.push(cam.unproject(Vec2::new(x as f32, y as f32), depth.data[i]));
                let p = removal.image.pixels[i];
                colors.push([p[0] as f32 / 255.0, p[1] as f32 / 255.0, p[2] as f32 / 255.0]);
            }
        }
    }
    let bg =
        fit_background_planes(&points, Some(&colors), &cam, Some(&removal.image), &PlaneFitConfig::default()).unwrap();
    assert_eq!(bg.planes[0].label, PlaneLabel::Table);
    let cal = calibrate_background_scale(&bg, &cam, &contacts).unwrap();
    println!("scale calibration with metric depth: {cal:?}");
    // Same sensor for both: the scale is 1 up to where the contact pixels sit on the table
    // (objects' bottom edges are a few mm above / in front of the table plane). Measured 0.997.
    assert!((cal.scale - 1.0).abs() < 0.02, "{cal:?}");
}

#[test]
fn ycbv_without_depth_uses_the_prior() {
    let photo = load_rgba("ycbv/000001-color.png");
    let (w, h, labels) = load_labels("ycbv/000001-label.png");
    let cam = ycbv_camera();
    let masks: Vec<_> = [8u8, 14, 21].iter().map(|&l| label_mask(w, h, &labels, |x| x == l)).collect();
    let prior = depth_prior(&cam, &masks, &DepthPriorConfig::default()).unwrap();
    println!("prior: pitch {:.1} deg, instance depths {:?}", prior.pitch_down_deg, prior.instance_depth_m);
    // The real objects are at 0.55-0.75 m with the camera ~0.4 m above the table; the prior
    // (1 m height) puts them farther but keeps their order: the brick (label 21) is nearest,
    // as its lowest pixels are the lowest in the image.
    assert!(prior.instance_depth_m.iter().all(|d| d.is_finite() && *d > 0.0));
    assert!(prior.instance_depth_m[2] < prior.instance_depth_m[1]);
    for m in &masks {
        let r = relief_mesh(&photo, &prior.depth, m, &cam, &ReliefConfig::default()).unwrap();
        let topo = mesh_topology(&r.mesh);
        assert!(
            topo.closed && topo.consistently_oriented && topo.vertex_manifold && topo.signed_volume > 0.0,
            "{topo:?}"
        );
    }
    // The prior's background is a plane: the plane fit finds it exactly, with the prior's up.
    let (mut points, mut n) = (Vec::new(), 0);
    let fg = masks.iter().fold(zeroscene_core::geom::image2d::Mask::new(w, h), |a, m| a.union(m));
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            if !fg.data[i] && prior.depth.data[i] < prior.far_wall_m - 1e-3 {
                points.push(cam.unproject(Vec2::new(x as f32, y as f32), prior.depth.data[i]));
                n += 1;
            }
        }
    }
    assert!(n > 1000);
    let bg = fit_background_planes(
        &points,
        None,
        &cam,
        None,
        &PlaneFitConfig { up_hint: Some(prior.up_in_camera), ..Default::default() },
    )
    .unwrap();
    let p = &bg.planes[0];
    assert!(p.plane.normal.dot(prior.support.normal) > 0.9998, "{:?} vs {:?}", p.plane, prior.support);
    assert!((p.plane.offset - prior.support.offset).abs() < 0.005);
    assert_eq!(p.label, PlaneLabel::Floor);
}
