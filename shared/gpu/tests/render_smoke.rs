//! Renders the built-in test scene on the native adapter (lavapipe without a GPU) and checks
//! the pixels where the objects must be. The pixel-exact comparison against the golden image
//! lives in `tests/tests/render_golden.rs`.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test code: a failed expectation is the failure report

use glam::Vec3;
use zeroscene_gpu::context::GpuContext;
use zeroscene_gpu::offscreen::{OffscreenTarget, OFFSCREEN_FORMAT};
use zeroscene_gpu::renderer::{MeshDraw, Renderer};
use zeroscene_gpu::test_scene::{TestScene, CUBE_CENTRES};

fn is_orange(p: [u8; 4]) -> bool {
    p[0] > 120 && p[0] > p[1] + 40 && p[1] > p[2]
}

fn is_teal(p: [u8; 4]) -> bool {
    p[1] > p[0] + 30 && p[2] > p[0] + 30
}

#[test]
fn test_scene_lands_where_the_camera_says() {
    let gpu = pollster::block_on(GpuContext::new_headless()).expect("a wgpu adapter (lavapipe: mesa-vulkan-drivers)");
    eprintln!("adapter: {}", gpu.adapter_summary());
    let scene = TestScene::builtin();
    let mut renderer = Renderer::new(&gpu.device, &gpu.queue, OFFSCREEN_FORMAT);
    let ids: Vec<_> = scene.meshes.iter().map(|m| renderer.upload_mesh(m).expect("upload")).collect();
    let (w, h) = (320, 240);
    let target = OffscreenTarget::new(&gpu.device, w, h).expect("target");
    renderer.render(&target.view, w, h, &scene.camera, &scene.draws(&ids), &scene.settings).expect("render");
    let image = target.read_rgba8(&gpu.device, &gpu.queue).expect("read back");

    let clear = scene.clear_color_rgba8();
    for (x, y) in [(0, 0), (w - 1, 0), (0, h - 1), (w - 1, h - 1)] {
        assert_eq!(image.get(x, y), clear, "corner ({x},{y})");
    }
    let centre = scene.project_to_pixel(Vec3::ZERO, w, h).expect("in front");
    let p = image.get(centre.x as u32, centre.y as u32);
    assert!(is_orange(p), "sphere centre pixel {p:?}");
    for c in CUBE_CENTRES {
        let q = scene.project_to_pixel(c, w, h).expect("in front");
        let p = image.get(q.x as u32, q.y as u32);
        assert!(is_teal(p), "cube centre pixel {p:?} at {q}");
    }
    // Lit, not flat: the sphere's side facing the light is brighter than the side away from it.
    let r = scene.sphere_radius_px(h) * 0.7;
    let lit = image.get((centre.x + 0.3 * r) as u32, (centre.y - 0.6 * r) as u32);
    let dark = image.get((centre.x - 0.3 * r) as u32, (centre.y + 0.6 * r) as u32);
    assert!(
        u32::from(lit[0]) + u32::from(lit[1]) > u32::from(dark[0]) + u32::from(dark[1]) + 40,
        "lit {lit:?} vs dark {dark:?}"
    );

    // Drawing nothing leaves only the clear colour: the checks above really see the meshes.
    renderer.render(&target.view, w, h, &scene.camera, &[], &scene.settings).expect("render");
    let empty = target.read_rgba8(&gpu.device, &gpu.queue).expect("read back");
    assert!(empty.pixels.iter().all(|&p| p == clear));
    let _: &[MeshDraw] = &[];
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let gpu = pollster::block_on(GpuContext::new_headless()).expect("a wgpu adapter");
    let mut renderer = Renderer::new(&gpu.device, &gpu.queue, OFFSCREEN_FORMAT);
    let mut mesh = zeroscene_core::geom::mesh::Mesh::cuboid(Vec3::ONE);
    mesh.indices.push(9999);
    assert!(renderer.upload_mesh(&mesh).is_err());
    assert!(renderer.upload_mesh(&zeroscene_core::geom::mesh::Mesh::default()).is_err());
    let target = OffscreenTarget::new(&gpu.device, 8, 8).expect("target");
    let scene = TestScene::builtin();
    let draw = MeshDraw { mesh: zeroscene_gpu::MeshId(5), world_from_object: vec![glam::Mat4::IDENTITY] };
    assert!(renderer.render(&target.view, 8, 8, &scene.camera, &[draw], &scene.settings).is_err());
    assert!(OffscreenTarget::new(&gpu.device, 0, 8).is_err());
}
