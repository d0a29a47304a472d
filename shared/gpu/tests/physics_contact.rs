//! The GPU contact metrics (`zeroscene_gpu::physics`) against the CPU reference
//! (`zeroscene_core::physics::ContactProblem`) on scenes with every case the correction sees:
//! objects floating above a tilted floor, sinking into it, overlapping each other, apart, and
//! resting on another object; boxes (few faces) and spheres (many). Runs on whatever adapter
//! wgpu finds (lavapipe on a machine without a GPU).
//!
//! Tolerance: 2e-6 m on every gap and height (both sides sum the same f32 products; only the
//! order of min/max differs, and the plane height is formed the same way).

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure report

use glam::{Quat, Vec3};
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::physics::{contact_problem, measure, settle, Provenance, SettleConfig, SupportRef};
use zeroscene_core::scene::{Asset, AssetKind, Scene};
use zeroscene_gpu::context::GpuContext;
use zeroscene_gpu::physics::GpuContacts;

fn scene(seed: u64, tilt_deg: f32) -> Scene {
    let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut rnd = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % 10_000) as f32 / 10_000.0
    };
    let cam = Quat::from_rotation_x(-tilt_deg.to_radians());
    let mut assets = vec![Asset {
        id: "plane-0".into(),
        name: "background_table_0".into(),
        kind: AssetKind::Background,
        label: None,
        mesh: Mesh::cuboid(Vec3::new(1.0, 0.0, 1.0)),
        camera_from_object: Similarity::new(cam, cam * Vec3::new(0.0, 0.3, 1.0), 1.0),
    }];
    for k in 0..7 {
        let half = Vec3::new(0.02 + 0.04 * rnd(), 0.02 + 0.04 * rnd(), 0.02 + 0.04 * rnd());
        // Bottoms from 3 cm in the table to 4 cm above it; some overlap in x.
        let bottom = 0.3 + 0.03 - 0.07 * rnd();
        let centre = Vec3::new(-0.3 + 0.09 * k as f32, bottom - half.y, 1.0 + 0.1 * (rnd() - 0.5));
        let mesh = if k % 2 == 0 { Mesh::cuboid(half) } else { Mesh::uv_sphere(half.y, 24, 12) };
        let spin = Quat::from_rotation_y(rnd() * 3.0);
        assets.push(Asset {
            id: format!("object-{k}"),
            name: format!("object_{k}"),
            kind: AssetKind::Foreground,
            label: None,
            mesh,
            camera_from_object: Similarity::new(cam * spin, cam * centre, 1.0),
        });
    }
    // A small box on top of object-0.
    let top = assets[1].mesh.bounds().unwrap().0.y; // cuboid: min y = -half.y (up is -y)
    assets.push(Asset {
        id: "object-top".into(),
        name: "object_top".into(),
        kind: AssetKind::Foreground,
        label: None,
        mesh: Mesh::cuboid(Vec3::splat(0.01)),
        camera_from_object: Similarity::new(
            cam,
            assets[1].camera_from_object.transform_point(Vec3::new(0.0, top - 0.015, 0.0)),
            1.0,
        ),
    });
    Scene { camera: None, assets }
}

fn close(a: f32, b: f32) -> bool {
    (a.is_infinite() && a == b) || (a - b).abs() <= 2e-6
}

#[test]
fn gpu_contact_metrics_match_the_cpu_reference() {
    let gpu = pollster::block_on(GpuContext::new_headless())
        .expect("a wgpu adapter (lavapipe: apt-get install mesa-vulkan-drivers libvulkan1)");
    let kernels = GpuContacts::new(&gpu.device);
    let mut saw_object_support = false;
    for (seed, tilt) in [(1, 0.0), (2, 25.0), (3, 40.0)] {
        for settled in [false, true] {
            let mut s = scene(seed, tilt);
            let generated = |a: &Asset| {
                if a.id.ends_with('1') || a.id.ends_with('4') {
                    Provenance::Generated
                } else {
                    Provenance::Model
                }
            };
            if settled {
                settle(&mut s, &generated, None, &SettleConfig::default());
            }
            let problem = contact_problem(&s, &generated, &SettleConfig::default());
            saw_object_support |= problem.supports.iter().any(|x| matches!(x, Some(SupportRef::Object(_))));
            let cpu_lows = problem.support_lows();
            let cpu_pairs = problem.pair_gaps();
            let g = pollster::block_on(kernels.measure(&gpu.device, &gpu.queue, &problem)).unwrap();
            assert_eq!(g.lows.len(), cpu_lows.len());
            for (i, (c, q)) in cpu_lows.iter().zip(&g.lows).enumerate() {
                assert!(close(c.0, q.0) && close(c.1, q.1), "seed {seed} body {i}: cpu {c:?} gpu {q:?}");
            }
            assert_eq!(g.pair_gaps.len(), cpu_pairs.len());
            let mut overlapping = 0;
            for (c, q) in cpu_pairs.iter().zip(&g.pair_gaps) {
                assert_eq!(c.0, q.0);
                assert!(close(c.1, q.1), "seed {seed} pair {:?}: cpu {} gpu {}", c.0, c.1, q.1);
                overlapping += usize::from(c.1 < 0.0);
            }
            if !settled {
                assert!(overlapping > 0, "seed {seed}: the scene should have overlapping pairs");
            }
            // The report of `measure` is these metrics.
            let report = measure(&s, &generated, &SettleConfig::default());
            for (b, m) in report.bodies.iter().zip(&g.metrics) {
                for (x, y) in [
                    (b.before.support_penetration_m, m.support_penetration_m),
                    (b.before.floating_gap_m, m.floating_gap_m),
                    (b.before.max_pair_penetration_m, m.max_pair_penetration_m),
                ] {
                    assert!(close(x, y), "seed {seed} {}: cpu {:?} gpu {m:?}", b.id, b.before);
                }
            }
        }
    }
    assert!(saw_object_support, "no object rested on another object");
}

#[test]
fn an_empty_scene_measures_nothing() {
    let gpu = pollster::block_on(GpuContext::new_headless()).expect("a wgpu adapter");
    let problem = contact_problem(&Scene::default(), &|_| Provenance::Model, &SettleConfig::default());
    let g = pollster::block_on(GpuContacts::new(&gpu.device).measure(&gpu.device, &gpu.queue, &problem)).unwrap();
    assert!(g.lows.is_empty() && g.pair_gaps.is_empty() && g.metrics.is_empty());
}
