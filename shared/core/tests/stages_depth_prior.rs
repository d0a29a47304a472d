//! The geometric depth prior (no depth given): a synthetic card standing on a floor seen by a
//! camera at a known height and pitch; the prior must put it at its true depth.
//!
//! Run: `cargo test -p zeroscene-core --test stages_depth_prior -- --nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod stages_common;

use glam::{Vec2, Vec3};
use stages_common::*;
use zeroscene_core::geom::image2d::Mask;
use zeroscene_core::scene::depth_prior::{
    depth_prior, depth_prior_with_up, intrinsics_from_35mm, intrinsics_from_fov, DepthPriorConfig, DEFAULT_FOV_Y_DEG,
};
use zeroscene_core::single_view::vanishing::up_from_pitch_roll;

/// Mask of a vertical 0.3 x 0.2 m card whose bottom edge stands on the floor `dist_m` ahead
/// (horizontally) of a camera `height_m` above the floor, pitched down by `pitch_deg`.
/// Returns the mask and the card bottom's true camera-frame depth.
fn card(
    cam: &zeroscene_core::geom::camera::PinholeCamera,
    height_m: f32,
    pitch_deg: f32,
    dist_m: f32,
    lateral_m: f32,
) -> (Mask, f32) {
    let p = pitch_deg.to_radians();
    card_below(cam, height_m, Vec3::new(0.0, p.cos(), p.sin()), dist_m, lateral_m)
}

/// [`card`] for any gravity direction `down` in the camera frame (pitch and roll).
fn card_below(
    cam: &zeroscene_core::geom::camera::PinholeCamera,
    height_m: f32,
    down: Vec3,
    dist_m: f32,
    lateral_m: f32,
) -> (Mask, f32) {
    let down = down.normalize();
    let forward_h = (Vec3::Z - down * down.dot(Vec3::Z)).normalize();
    let right = down.cross(forward_h).normalize();
    let bottom_centre = height_m * down + dist_m * forward_h + lateral_m * right;
    (card_at(cam, down, bottom_centre, 0.15, 0.2), bottom_centre.z)
}

#[test]
fn card_on_floor_gets_its_true_depth() {
    let cam = intrinsics_from_fov(DEFAULT_FOV_Y_DEG, 640, 480).unwrap();
    let cfg = DepthPriorConfig::default();
    let (a, za) = card(&cam, cfg.camera_height_m, cfg.pitch_down_deg, 1.2, -0.2);
    let (b, zb) = card(&cam, cfg.camera_height_m, cfg.pitch_down_deg, 2.0, 0.4);
    let r = depth_prior(&cam, &[a.clone(), b.clone()], &cfg).unwrap();
    println!(
        "true {za:.3} / {zb:.3} m, prior {:?}, horizon row {:.1}, pitch {:.1}",
        r.instance_depth_m, r.horizon_row, r.pitch_down_deg
    );
    assert!((r.pitch_down_deg - cfg.pitch_down_deg).abs() < 1e-3, "no horizon adjustment needed");
    // Contact pixels are pixel-quantised: within 2 % of the true depth.
    assert!((r.instance_depth_m[0] - za).abs() < 0.02 * za);
    assert!((r.instance_depth_m[1] - zb).abs() < 0.02 * zb);
    // With volume from the silhouette (the default) the rectangle is a box standing on its
    // contact: the bottom row's middle at the contact depth; its top edge, 0.2 m higher, is
    // nearer along the pitched optical axis by at most 0.2 m x sin(pitch).
    let bb = a.bounding_box().unwrap();
    let bottom = r.depth.get((bb.x0 + bb.x1) / 2, bb.y1 - 1);
    assert!((bottom - r.instance_depth_m[0]).abs() < 0.02 * za, "{bottom}");
    let nearest = (bb.y0..bb.y1)
        .flat_map(|y| (bb.x0..bb.x1).map(move |x| (x, y)))
        .filter(|&(x, y)| a.get(x, y))
        .map(|(x, y)| r.depth.get(x, y))
        .fold(f32::INFINITY, f32::min);
    let rise = 0.2 * cfg.pitch_down_deg.to_radians().sin();
    assert!(nearest >= r.instance_depth_m[0] - rise - 0.01 * za, "{nearest}");
    // With shapes off, the old card: centre at the contact depth, silhouette edges behind it.
    let mut card_cfg = cfg.clone();
    card_cfg.shapes.enabled = false;
    let r = depth_prior(&cam, &[a.clone(), b.clone()], &card_cfg).unwrap();
    let centre = r.depth.get((bb.x0 + bb.x1) / 2, (bb.y0 + bb.y1) / 2);
    assert!((centre - r.instance_depth_m[0]).abs() < 0.01 * za, "{centre}");
    assert!(r.depth.get(bb.x0, bb.y1 - 1) >= centre);
    // Background below the horizon lies on the support plane; above it is the far wall.
    let x = 600;
    let y = 470;
    let p = cam.unproject(Vec2::new(x as f32, y as f32), r.depth.get(x, y));
    assert!(r.support.signed_distance(p).abs() < 1e-3, "{}", r.support.signed_distance(p));
    assert!(r.up_in_camera.dot(p) < 0.0);
    assert!(r.horizon_row < 240.0);
    let top = r.depth.get(5, 0);
    assert!((top - r.far_wall_m).abs() < 1e-6 || r.horizon_row < 0.0);
    assert!(r.depth.data.iter().all(|d| d.is_finite() && *d > 0.0 && *d <= r.far_wall_m + 1e-4));
}

#[test]
fn horizon_moves_above_high_contacts() {
    let cam = intrinsics_from_fov(DEFAULT_FOV_Y_DEG, 640, 480).unwrap();
    // The camera really looks 40 deg down, so a card 3 m ahead appears in the upper half; the
    // prior assumes a level camera (horizon at the centre row), which would put the card's
    // bottom above the horizon, so the prior must raise the horizon (lower the pitch estimate
    // to fit the contact).
    let (m, _) = card(&cam, 1.0, 40.0, 3.0, 0.0);
    let bottom = m.bounding_box().unwrap().y1 as f32;
    let cfg = DepthPriorConfig { pitch_down_deg: 0.0, ..Default::default() };
    let default_horizon = cam.cy - cam.fy * cfg.pitch_down_deg.to_radians().tan();
    assert!(bottom < default_horizon, "test setup: {bottom} vs {default_horizon}");
    let r = depth_prior(&cam, &[m], &cfg).unwrap();
    println!("pitch {:.2} deg, horizon {:.1}, depth {:?}", r.pitch_down_deg, r.horizon_row, r.instance_depth_m);
    assert!(r.pitch_down_deg > cfg.pitch_down_deg);
    assert!(r.horizon_row < bottom);
    // The highest contact is put at the configured ground distance (4 m; truly 3 m): a finite,
    // plausible depth instead of "beyond the horizon".
    let c = r.contact_pixels[0].iter().min_by(|a, b| a.y.total_cmp(&b.y)).unwrap();
    let p = cam.unproject(*c, r.support.intersect_ray(cam.unproject(*c, 1.0)).unwrap());
    let ground = (p - r.up_in_camera * r.up_in_camera.dot(p)).length();
    assert!((ground - cfg.max_contact_ground_distance_m).abs() < 0.05, "ground distance {ground}");
    assert!(r.instance_depth_m[0].is_finite() && r.instance_depth_m[0] < 5.0);
}

#[test]
fn measured_gravity_places_cards_of_a_pitched_rolled_camera() {
    // The camera looks 50 deg down and is rolled 8 deg; the prior's assumption (30 deg, level)
    // puts the cards at the wrong depth, the measured up (what the vanishing points give) at
    // the right one.
    let cam = intrinsics_from_fov(DEFAULT_FOV_Y_DEG, 640, 480).unwrap();
    let cfg = DepthPriorConfig::default();
    let up = up_from_pitch_roll(50.0, 8.0);
    let (a, za) = card_below(&cam, cfg.camera_height_m, -up, 0.9, -0.15);
    let (b, zb) = card_below(&cam, cfg.camera_height_m, -up, 1.3, 0.25);
    let r = depth_prior_with_up(&cam, &[a.clone(), b.clone()], &cfg, Some(up)).unwrap();
    let assumed = depth_prior(&cam, &[a, b], &cfg).unwrap();
    println!("true {za:.3} / {zb:.3} m, measured up {:?}, assumed {:?}", r.instance_depth_m, assumed.instance_depth_m);
    assert!((r.pitch_down_deg - 50.0).abs() < 1e-3, "no horizon adjustment: {}", r.pitch_down_deg);
    assert!(r.up_in_camera.angle_between(up) < 1e-4);
    for (got, want) in r.instance_depth_m.iter().zip([za, zb]) {
        assert!((got - want).abs() < 0.02 * want, "{got} vs {want}");
    }
    assert!((assumed.instance_depth_m[0] - za).abs() > 0.1 * za, "the assumed pitch is wrong here");
    // A measured up whose horizon lies below a contact is pitched down until the contact
    // is at the limit distance, keeping the roll's x component.
    let level = up_from_pitch_roll(-20.0, 8.0);
    let (m, _) = card_below(&cam, 1.0, -up_from_pitch_roll(40.0, 8.0), 3.0, 0.0);
    let r = depth_prior_with_up(&cam, &[m], &cfg, Some(level)).unwrap();
    assert!(r.pitch_down_deg > -20.0, "{}", r.pitch_down_deg);
    assert!((r.up_in_camera.x - level.x).abs() < 1e-4);
    assert!(r.instance_depth_m[0].is_finite() && r.instance_depth_m[0] < 5.0, "{:?}", r.instance_depth_m);
}

/// Mask of a vertical card (half width `hw`, height `ht`, facing the camera's horizontal
/// forward direction) whose bottom edge's centre is `bottom` (camera frame), for gravity `down`.
fn card_at(cam: &zeroscene_core::geom::camera::PinholeCamera, down: Vec3, bottom: Vec3, hw: f32, ht: f32) -> Mask {
    let down = down.normalize();
    let forward_h = (Vec3::Z - down * down.dot(Vec3::Z)).normalize();
    let right = down.cross(forward_h).normalize();
    let mut m = Mask::new(cam.width, cam.height);
    for y in 0..cam.height {
        for x in 0..cam.width {
            let dir = cam.unproject(Vec2::new(x as f32, y as f32), 1.0);
            let den = forward_h.dot(dir);
            if den <= 0.0 {
                continue;
            }
            let q = dir * (forward_h.dot(bottom) / den);
            let rel = q - bottom;
            if rel.dot(right).abs() <= hw && (0.0..=ht).contains(&-rel.dot(down)) {
                m.set(x, y, true);
            }
        }
    }
    m
}

#[test]
fn an_object_on_another_stands_at_its_depth() {
    // A box-like card on the floor 1.5 m ahead and a small card standing on its top: the small
    // one's lowest pixels lie on the box, not on the floor (whose ray would put it far behind).
    let cam = intrinsics_from_fov(DEFAULT_FOV_Y_DEG, 640, 480).unwrap();
    let cfg = DepthPriorConfig::default();
    let p = cfg.pitch_down_deg.to_radians();
    let down = Vec3::new(0.0, p.cos(), p.sin());
    let forward_h = (Vec3::Z - down * down.dot(Vec3::Z)).normalize();
    let box_bottom = cfg.camera_height_m * down + 1.5 * forward_h;
    let boxm = card_at(&cam, down, box_bottom, 0.2, 0.25);
    let can_bottom = box_bottom - 0.25 * down;
    let can = card_at(&cam, down, can_bottom, 0.05, 0.15);
    // The can overlaps the box's top rows in the image: the box's mask is what is left.
    let mut boxm = boxm;
    for i in 0..boxm.data.len() {
        if can.data[i] {
            boxm.data[i] = false;
        }
    }
    let r = depth_prior(&cam, &[boxm, can], &cfg).unwrap();
    println!(
        "depths {:?}, rests on {:?}, true {:.3} / {:.3}",
        r.instance_depth_m, r.rests_on, box_bottom.z, can_bottom.z
    );
    assert_eq!(r.rests_on, vec![None, Some(0)]);
    assert!((r.instance_depth_m[0] - box_bottom.z).abs() < 0.02 * box_bottom.z);
    // It stands at the box's depth (the prior's cards are fronto-parallel, so the box's top is
    // at its contact depth: 8 % behind the truth here), not on the floor behind the box that
    // its contact rays would reach (a third too far).
    assert_eq!(r.instance_depth_m[1], r.instance_depth_m[0]);
    assert!((r.instance_depth_m[1] - can_bottom.z).abs() < 0.1 * can_bottom.z, "{:?}", r.instance_depth_m);
    let c = r.contact_pixels[1][r.contact_pixels[1].len() / 2];
    let floor = r.support.intersect_ray(cam.unproject(c, 1.0)).unwrap();
    println!("floor behind the can's contact: {floor:.3} m");
    assert!(floor > 1.25 * can_bottom.z, "test setup: {floor}");
    assert!((r.pitch_down_deg - cfg.pitch_down_deg).abs() < 1e-3, "the stacked contacts do not move the horizon");
}

#[test]
fn intrinsics_helpers_and_errors() {
    // A phone's 26 mm-equivalent main camera on a 4032 x 3024 photo: f ~ 3024 px.
    let cam = intrinsics_from_35mm(26.0, 4032, 3024).unwrap();
    assert!((cam.fx - 3029.3).abs() < 1.0, "{}", cam.fx);
    assert!(intrinsics_from_fov(0.0, 640, 480).is_err());
    let cam = intrinsics_from_fov(60.0, 64, 48).unwrap();
    let bad = zeroscene_core::scene::depth_prior::DepthPriorConfig { camera_height_m: -1.0, ..Default::default() };
    assert!(depth_prior(&cam, &[], &bad).is_err());
    assert!(depth_prior(&cam, &[Mask::new(10, 10)], &DepthPriorConfig::default()).is_err());
    let r = depth_prior(&cam, &[], &DepthPriorConfig::default()).unwrap();
    assert!(r.instance_depth_m.is_empty());
    let _ = disc(4, 4, 1.0, 1.0, 1.0);
}
