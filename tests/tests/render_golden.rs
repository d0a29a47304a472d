//! Renders the built-in test scene natively (Vulkan; lavapipe on machines without a GPU) and
//! compares it with the checked-in golden image `tests/tests/golden/test_scene_320x240.png`.
//!
//! Tolerance ([`ImageDiffConfig::default`]): a pixel differs when any channel differs by more
//! than 8/255; the test passes when at most 0.5 % of the pixels differ.
//! Regenerate the golden only on purpose: `ZEROSCENE_BLESS=1 cargo test -p zeroscene-tests --test render_golden`.
//! On failure the actual image is written to `target/golden-failures/` for inspection.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test code: a failed expectation is the failure report

use std::path::PathBuf;

use zeroscene_core::geom::mesh::Rgba8Image;
use zeroscene_gpu::context::GpuContext;
use zeroscene_gpu::image_diff::{compare_images, ImageDiffConfig};
use zeroscene_gpu::offscreen::{OffscreenTarget, OFFSCREEN_FORMAT};
use zeroscene_gpu::renderer::Renderer;
use zeroscene_gpu::test_scene::TestScene;

const WIDTH: u32 = 320;
const HEIGHT: u32 = 240;

fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn render_test_scene(width: u32, height: u32) -> Rgba8Image {
    let gpu = pollster::block_on(GpuContext::new_headless())
        .expect("a wgpu adapter (lavapipe: apt-get install mesa-vulkan-drivers libvulkan1)");
    eprintln!("adapter: {}", gpu.adapter_summary());
    let scene = TestScene::builtin();
    let mut renderer = Renderer::new(&gpu.device, &gpu.queue, OFFSCREEN_FORMAT);
    let ids: Vec<_> = scene.meshes.iter().map(|m| renderer.upload_mesh(m).expect("upload")).collect();
    let target = OffscreenTarget::new(&gpu.device, width, height).expect("target");
    renderer.render(&target.view, width, height, &scene.camera, &scene.draws(&ids), &scene.settings).expect("render");
    target.read_rgba8(&gpu.device, &gpu.queue).expect("read back")
}

fn to_image(img: &Rgba8Image) -> image::RgbaImage {
    image::RgbaImage::from_fn(img.width, img.height, |x, y| image::Rgba(img.get(x, y)))
}

fn from_image(img: &image::RgbaImage) -> Rgba8Image {
    Rgba8Image { width: img.width(), height: img.height(), pixels: img.pixels().map(|p| p.0).collect() }
}

#[test]
fn test_scene_matches_golden_image() {
    let golden_path = workspace_root().join("tests/tests/golden/test_scene_320x240.png");
    let actual = render_test_scene(WIDTH, HEIGHT);
    if std::env::var("ZEROSCENE_BLESS").is_ok_and(|v| v == "1") {
        to_image(&actual).save(&golden_path).expect("write golden");
        eprintln!("ZEROSCENE_BLESS=1: wrote {}", golden_path.display());
        return;
    }
    let golden = image::open(&golden_path)
        .unwrap_or_else(|e| panic!("cannot read {} ({e}); create it with ZEROSCENE_BLESS=1", golden_path.display()))
        .to_rgba8();
    let config = ImageDiffConfig::default();
    let diff = compare_images(&from_image(&golden), &actual, &config).expect("same size");
    eprintln!("golden diff: {diff:?} (tolerance {config:?})");
    if !diff.passed {
        let dir = workspace_root().join("target/golden-failures");
        std::fs::create_dir_all(&dir).expect("mkdir");
        let out = dir.join("test_scene_320x240.actual.png");
        to_image(&actual).save(&out).expect("write actual");
        panic!("render differs from the golden image: {diff:?}; actual written to {}", out.display());
    }
}

#[test]
fn golden_image_shows_the_objects() {
    // Guards the golden itself: it is not an empty frame and has the clear colour in the corners.
    if std::env::var("ZEROSCENE_BLESS").is_ok_and(|v| v == "1") {
        return; // the other test is rewriting the file right now
    }
    let golden_path = workspace_root().join("tests/tests/golden/test_scene_320x240.png");
    let Ok(golden) = image::open(&golden_path) else {
        panic!("missing {}; create it with ZEROSCENE_BLESS=1", golden_path.display());
    };
    let golden = from_image(&golden.to_rgba8());
    let scene = TestScene::builtin();
    let clear = scene.clear_color_rgba8();
    assert_eq!(golden.get(0, 0), clear);
    let covered = golden.pixels.iter().filter(|&&p| p != clear).count() as f64 / golden.pixels.len() as f64;
    assert!((0.05..0.6).contains(&covered), "objects cover {covered:.3} of the golden image");
}
