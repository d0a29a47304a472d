//! GPU picking (id buffer, `Renderer::request_pick`) against the CPU ray test
//! (`zeroscene_core::scene::edit::pick`) on the native adapter (lavapipe without a GPU): both must name
//! the same instance under every sampled pixel away from silhouettes, including where one
//! instance hides another, and "nothing" on the background.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test code: a failed expectation is the failure report

use glam::{Mat4, Vec2, Vec3, Vec4};
use zeroscene_core::scene::edit;
use zeroscene_gpu::context::GpuContext;
use zeroscene_gpu::offscreen::OFFSCREEN_FORMAT;
use zeroscene_gpu::renderer::{MeshDraw, PickHit, Renderer, ViewCamera};
use zeroscene_gpu::test_scene::TestScene;

/// The world ray through the centre of pixel `(x, y)` of a `w` x `h` target.
fn ray(view: &ViewCamera, x: u32, y: u32, w: u32, h: u32) -> (Vec3, Vec3) {
    let ndc = Vec2::new(2.0 * (x as f32 + 0.5) / w as f32 - 1.0, 1.0 - 2.0 * (y as f32 + 0.5) / h as f32);
    let inv = view.clip_from_world.inverse();
    let near = inv * Vec4::new(ndc.x, ndc.y, 0.0, 1.0);
    let far = inv * Vec4::new(ndc.x, ndc.y, 1.0, 1.0);
    let (near, far) = (near.truncate() / near.w, far.truncate() / far.w);
    (near, (far - near).normalize())
}

#[test]
fn gpu_picking_agrees_with_the_cpu_ray_test() {
    let gpu = pollster::block_on(GpuContext::new_headless()).expect("a wgpu adapter (lavapipe: mesa-vulkan-drivers)");
    let scene = TestScene::builtin();
    let mut renderer = Renderer::new(&gpu.device, &gpu.queue, OFFSCREEN_FORMAT);
    let ids: Vec<_> = scene.meshes.iter().map(|m| renderer.upload_mesh(m).expect("upload")).collect();
    let mut draws = scene.draws(&ids);
    // A third cube halfway between the camera and the sphere hides the sphere's centre.
    let eye = scene.camera.position_in_world();
    draws[1].world_from_object.push(Mat4::from_scale_rotation_translation(
        Vec3::splat(0.4),
        glam::Quat::IDENTITY,
        0.5 * eye,
    ));
    let targets: Vec<(Mat4, usize, usize)> = draws
        .iter()
        .enumerate()
        .flat_map(|(d, draw)| draw.world_from_object.iter().enumerate().map(move |(i, &m)| (m, d, i)))
        .collect();
    let meshes: Vec<&zeroscene_core::geom::mesh::Mesh> =
        draws.iter().map(|d| &scene.meshes[ids.iter().position(|&i| i == d.mesh).unwrap()]).collect();

    let (w, h) = (160u32, 120u32);
    let view =
        ViewCamera { clip_from_world: scene.camera.clip_from_world(w as f32 / h as f32), position_in_world: eye };
    let cpu = |x: u32, y: u32| -> Option<PickHit> {
        let (o, d) = ray(&view, x, y, w, h);
        edit::pick(targets.iter().map(|&(m, d, _)| (m, meshes[d])), o, d)
            .map(|(k, _)| PickHit { draw: targets[k].1, instance: targets[k].2 })
    };
    let mut gpu_pick = |x: u32, y: u32| renderer.pick_blocking(w, h, &view, &draws, x, y).expect("pick");

    // The occluding cube wins at the centre; the background is nothing.
    let centre = gpu_pick(w / 2, h / 2);
    assert_eq!(centre, Some(PickHit { draw: 1, instance: 2 }), "the nearer cube hides the sphere");
    assert_eq!(cpu(w / 2, h / 2), centre);
    assert_eq!(gpu_pick(0, 0), None);
    assert_eq!(gpu_pick(w + 5, 0), None, "a pixel outside the target is nothing");

    let (mut compared, mut agreed, mut seen) = (0, 0, std::collections::BTreeSet::new());
    for y in (2..h - 2).step_by(5) {
        for x in (2..w - 2).step_by(5) {
            let g = gpu_pick(x, y);
            seen.insert(g.map(|p| (p.draw, p.instance)));
            compared += 1;
            if g == cpu(x, y) {
                agreed += 1;
                continue;
            }
            // A disagreement must sit on a silhouette: a neighbour pixel shows something else.
            let neighbours = [(x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)].map(|(a, b)| gpu_pick(a, b));
            assert!(
                neighbours.iter().any(|n| *n != g),
                "GPU {g:?} vs CPU {:?} at ({x},{y}) away from any edge",
                cpu(x, y)
            );
        }
    }
    eprintln!("GPU and CPU picking agree on {agreed} of {compared} pixels");
    assert!(agreed * 100 >= compared * 97, "only {agreed} of {compared} pixels agree");
    for expected in [None, Some((0, 0)), Some((1, 0)), Some((1, 1)), Some((1, 2))] {
        assert!(seen.contains(&expected), "no sampled pixel shows {expected:?}: {seen:?}");
    }
    let _: &[MeshDraw] = &draws;
}
