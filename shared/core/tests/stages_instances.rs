//! Instance splitting of a salient-object mask (colour / depth cues) and the user edits
//! (box add, click split, merge), on synthetic images with exact answers and the real
//! YCB-Video frame (saliency = its ground-truth foreground, depth = its real depth).
//!
//! Run: `cargo test -p zeroscene-core --test stages_instances -- --nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod stages_common;

use glam::Vec2;
use stages_common::*;
use zeroscene_core::geom::image2d::{GrayF32Image, Mask, PixelBox};
use zeroscene_core::geom::mesh::Rgba8Image;
use zeroscene_core::scene::instances::{
    add_instance_from_box, extract_instances, instances_from_masks, merge_instances, split_instance, Instance,
    InstanceConfig, InstanceError,
};

const W: u32 = 320;
const H: u32 = 240;

fn saliency_of(mask: &Mask) -> GrayF32Image {
    GrayF32Image::from_vec(mask.width, mask.height, mask.data.iter().map(|&b| if b { 0.95 } else { 0.02 }).collect())
        .unwrap()
}

/// A photo: grey background; each (mask, colour) painted with +-`noise` per-pixel texture.
fn paint(parts: &[(&Mask, [u8; 3])], noise: i32) -> Rgba8Image {
    let mut img = Rgba8Image::new(W, H, [128, 128, 128, 255]);
    let mut s = 12345u32;
    for (m, c) in parts {
        for i in 0..m.data.len() {
            if m.data[i] {
                s = s.wrapping_mul(1103515245).wrapping_add(12345);
                let n = ((s >> 16) % (2 * noise as u32 + 1)) as i32 - noise;
                img.pixels[i] = [
                    (c[0] as i32 + n).clamp(0, 255) as u8,
                    (c[1] as i32 + n).clamp(0, 255) as u8,
                    (c[2] as i32 + n).clamp(0, 255) as u8,
                    255,
                ];
            }
        }
    }
    img
}

fn best_iou(instances: &[Instance], gt: &Mask) -> f32 {
    instances.iter().map(|i| i.mask.iou(gt)).fold(0.0, f32::max)
}

#[test]
fn touching_objects_split_by_colour() {
    let a = disc(W, H, 120.0, 120.0, 50.0);
    let b = disc(W, H, 200.0, 120.0, 40.0).intersection(&Mask {
        width: W,
        height: H,
        data: a.data.iter().map(|x| !x).collect(),
    });
    let photo = paint(&[(&a, [200, 40, 40]), (&b, [40, 60, 200])], 12);
    let r = extract_instances(&saliency_of(&a.union(&b)), &photo, None, &InstanceConfig::default()).unwrap();
    assert_eq!(r.instances.len(), 2, "{:?}", r.instances.iter().map(|i| i.area()).collect::<Vec<_>>());
    assert!(best_iou(&r.instances, &a) > 0.95 && best_iou(&r.instances, &b) > 0.95);
    for i in &r.instances {
        assert_eq!(Some(i.bbox), i.mask.bounding_box());
        let crop = i.crop(&photo, 2);
        assert_eq!((crop.width, crop.height), (i.bbox.width() + 4, i.bbox.height() + 4));
        let opaque = crop.pixels.iter().filter(|p| p[3] == 255).count();
        assert_eq!(opaque, i.area());
    }
}

#[test]
fn same_colour_objects_split_by_depth_only() {
    let a = disc(W, H, 120.0, 120.0, 50.0);
    let b = disc(W, H, 200.0, 120.0, 40.0).intersection(&Mask {
        width: W,
        height: H,
        data: a.data.iter().map(|x| !x).collect(),
    });
    let photo = paint(&[(&a, [180, 50, 50]), (&b, [180, 50, 50])], 25);
    let mut depth = GrayF32Image::new(W, H, 2.0);
    for i in 0..depth.data.len() {
        if a.data[i] {
            depth.data[i] = 0.9;
        } else if b.data[i] {
            depth.data[i] = 1.1;
        }
    }
    let sal = saliency_of(&a.union(&b));
    let with_depth = extract_instances(&sal, &photo, Some(&depth), &InstanceConfig::default()).unwrap();
    assert_eq!(with_depth.instances.len(), 2);
    assert!(best_iou(&with_depth.instances, &a) > 0.95 && best_iou(&with_depth.instances, &b) > 0.95);
    // Without depth the textured, same-coloured pair is one instance: the texture does not
    // over-split it, and there is no cue to separate them.
    let without = extract_instances(&sal, &photo, None, &InstanceConfig::default()).unwrap();
    assert_eq!(without.instances.len(), 1);
}

#[test]
fn tiny_components_are_removed() {
    let a = disc(W, H, 100.0, 100.0, 40.0);
    let speck = disc(W, H, 280.0, 200.0, 5.0);
    let photo = paint(&[(&a, [30, 160, 30]), (&speck, [30, 160, 30])], 5);
    let r = extract_instances(&saliency_of(&a.union(&speck)), &photo, None, &InstanceConfig::default()).unwrap();
    assert_eq!(r.instances.len(), 1);
    assert!(r.instances[0].mask.iou(&a) > 0.99);
}

#[test]
fn user_edits_add_split_merge() {
    let a = disc(W, H, 120.0, 120.0, 50.0);
    let b = disc(W, H, 200.0, 120.0, 40.0).intersection(&Mask {
        width: W,
        height: H,
        data: a.data.iter().map(|x| !x).collect(),
    });
    let photo = paint(&[(&a, [200, 40, 40]), (&b, [40, 60, 200])], 12);
    let cfg = InstanceConfig::default();
    let mut inst = extract_instances(&saliency_of(&a.union(&b)), &photo, None, &cfg).unwrap().instances;
    let ids: Vec<u32> = inst.iter().map(|i| i.id).collect();
    // Merge both, then split them again from one click in each.
    let kept = merge_instances(&mut inst, &ids).unwrap();
    assert_eq!(inst.len(), 1);
    assert_eq!(inst[0].id, kept);
    assert_eq!(inst[0].area(), a.union(&b).area());
    let parts =
        split_instance(&mut inst, kept, &[Vec2::new(110.0, 120.0), Vec2::new(215.0, 120.0)], &photo, None, &cfg)
            .unwrap();
    assert_eq!(parts.len(), 2);
    assert!(inst.iter().find(|i| i.id == parts[0]).unwrap().mask.iou(&a) > 0.95);
    assert!(inst.iter().find(|i| i.id == parts[1]).unwrap().mask.iou(&b) > 0.95);
    // Add a missed object from a box: the box-prompted saliency is a square inside the box.
    let bbox = PixelBox { x0: 250, y0: 20, x1: 310, y1: 80 };
    let mut local = GrayF32Image::new(60, 60, 0.0);
    for y in 10..50 {
        for x in 10..50 {
            local.set(x, y, 0.9);
        }
    }
    let new_id = add_instance_from_box(&mut inst, (W, H), bbox, &local, &cfg).unwrap();
    let added = inst.iter().find(|i| i.id == new_id).unwrap();
    assert_eq!(added.area(), 1600);
    assert_eq!(added.bbox, PixelBox { x0: 260, y0: 30, x1: 300, y1: 70 });
    // Errors.
    assert!(matches!(merge_instances(&mut inst, &[parts[0]]), Err(InstanceError::TooFew { .. })));
    assert!(matches!(merge_instances(&mut inst, &[parts[0], 999]), Err(InstanceError::UnknownId(999))));
    assert!(matches!(
        split_instance(&mut inst, parts[0], &[Vec2::new(1.0, 1.0), Vec2::new(120.0, 120.0)], &photo, None, &cfg),
        Err(InstanceError::ClickOutside { .. })
    ));
    assert!(
        add_instance_from_box(&mut inst, (W, H), PixelBox { x0: 300, y0: 0, x1: 400, y1: 10 }, &local, &cfg).is_err()
    );
}

#[test]
fn real_ycbv_foreground_split_into_objects() {
    let photo = load_rgba("ycbv/000001-color.png");
    let depth = load_depth_m("ycbv/000001-depth.png", ycbv_meters_per_unit());
    let (w, h, labels) = load_labels("ycbv/000001-label.png");
    let fg = label_mask(w, h, &labels, |l| l > 0);
    let sal = saliency_of(&fg);
    let cfg = InstanceConfig::default();
    let gt: Vec<(u8, Mask)> = [8u8, 14, 21].iter().map(|&l| (l, label_mask(w, h, &labels, |x| x == l))).collect();
    for use_depth in [true, false] {
        let r = extract_instances(&sal, &photo, use_depth.then_some(&depth), &cfg).unwrap();
        let ious: Vec<f32> = gt.iter().map(|(_, m)| best_iou(&r.instances, m)).collect();
        println!(
            "depth {use_depth}: {} instances (areas {:?}), best IoU per GT object {ious:?}",
            r.instances.len(),
            r.instances.iter().map(|i| i.area()).collect::<Vec<_>>()
        );
        if use_depth {
            // The mug and the foam brick are both red and touch: depth separates them.
            // Measured: 3 instances, IoU 1.00 / 0.96 / 0.97.
            assert!(ious.iter().all(|&i| i > 0.9), "{ious:?}");
            assert_eq!(r.instances.len(), 3);
        }
    }
    // Clicks split a merged mug + brick back apart.
    let mut inst = vec![];
    let merged = gt[1].1.union(&gt[2].1);
    inst.push(
        extract_instances(&saliency_of(&merged), &photo, None, &InstanceConfig { felzenszwalb_k: 1e9, ..cfg.clone() })
            .unwrap()
            .instances
            .remove(0),
    );
    let id = inst[0].id;
    let parts =
        split_instance(&mut inst, id, &[Vec2::new(400.0, 180.0), Vec2::new(460.0, 320.0)], &photo, Some(&depth), &cfg)
            .unwrap();
    let ious: Vec<f32> = parts
        .iter()
        .zip([&gt[1].1, &gt[2].1])
        .map(|(pid, m)| inst.iter().find(|i| i.id == *pid).unwrap().mask.iou(m))
        .collect();
    println!("click split of mug + brick: IoU {ious:?}");
    // Measured: IoU 0.98 / 0.98.
    assert!(ious.iter().all(|&i| i > 0.9), "{ious:?}");
}

#[test]
fn a_models_overlapping_masks_become_a_partition_by_score() {
    // Two overlapping boxes and a sliver: the higher score keeps the overlap, the sliver (under
    // the minimum area once the others took their pixels) is dropped, labels are kept.
    let rect = |x0, y0, x1, y1| rect(W, H, x0, y0, x1, y1);
    let masks = vec![
        (rect(10, 10, 110, 110), "box".to_owned(), 0.6),
        (rect(60, 60, 160, 160), "cup".to_owned(), 0.9),
        (rect(100, 100, 112, 112), String::new(), 0.3),
    ];
    let out = instances_from_masks(masks, W, H, 50).unwrap();
    assert_eq!(out.len(), 2);
    assert_eq!((out[0].id, out[0].label.as_str(), out[0].area()), (1, "cup", 100 * 100));
    assert_eq!((out[1].id, out[1].label.as_str(), out[1].area()), (2, "box", 100 * 100 - 50 * 50));
    assert!(!out[1].mask.get(80, 80) && out[0].mask.get(80, 80));
    assert_eq!(out[1].bbox, PixelBox { x0: 10, y0: 10, x1: 110, y1: 110 });
    // Unnamed masks are named by id; a mask of the wrong size is an error.
    let out = instances_from_masks(vec![(rect(0, 0, 20, 20), String::new(), 1.0)], W, H, 1).unwrap();
    assert_eq!(out[0].label, "object-1");
    assert!(instances_from_masks(vec![(Mask::new(5, 5), String::new(), 1.0)], W, H, 1).is_err());
}
