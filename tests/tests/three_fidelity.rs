//! The downloaded GLB, rendered by three.js from its `input_camera` (with the projection in the
//! node's extras, principal point off centre), shows what the project's own render shows: the
//! YCB-Video frame's scene from `zeroscene generate`, rendered unlit by
//! `tests/js/three_render.mjs` in headless Chromium (WebGL on SwiftShader) and by core's
//! `geom::unlit::render_unlit`, must agree: both cover the image, and the colours match at 30 dB
//! PSNR or more (both sample textures bilinearly; the photo's sensor noise makes any half-pixel
//! disagreement cost many dB, so this also checks the pixel-centre convention).
//!
//! Needs the `zeroscene` binary (`$ZEROSCENE_BIN`, default target/debug/zeroscene; `cargo xtask
//! test` builds it), `npm ci --prefix tests/js` and Chromium.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::Command;

use zeroscene_core::eval::fidelity::{psnr, scene_items};
use zeroscene_core::geom::mesh::Rgba8Image;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::unlit::{render_unlit, EMPTY_COLOR};
use zeroscene_tests::{eval_data_dir, node_script, workspace_root, TempDir};

#[test]
fn three_js_render_of_the_glb_from_its_input_camera_matches_the_projects_render() {
    let tmp = TempDir::new("three-fidelity").unwrap();
    let glb = tmp.path().join("scene.glb");
    let bin =
        std::env::var("ZEROSCENE_BIN").map_or_else(|_| workspace_root().join("target/debug/zeroscene"), PathBuf::from);
    assert!(
        bin.is_file(),
        "{} missing: build it with `cargo build -p zeroscene` (cargo xtask test does)",
        bin.display()
    );
    let dir = eval_data_dir().join("ycbv");
    let gt: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("000001-gt.json")).unwrap()).unwrap();
    let k = &gt["camera"]["K"];
    let out = Command::new(&bin)
        .args([
            "generate",
            dir.join("000001-color.png").to_str().unwrap(),
            "--depth",
            dir.join("000001-depth.png").to_str().unwrap(),
        ])
        .args(["--depth-scale", &gt["depth"]["meters_per_unit"].to_string()])
        .args(["--intrinsics", &format!("{},{},{},{}", k[0][0], k[1][1], k[0][2], k[1][2])])
        .args(["--layout-epochs", "1", "--layout-iterations", "50", "-o", glb.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let scene = zeroscene_core::formats::gltf::import_scene_glb(&std::fs::read(&glb).unwrap()).unwrap();
    let camera = scene.camera.expect("the GLB carries its camera");
    assert!((camera.cx - 320.0).abs() > 5.0, "the frame's principal point is off centre: {camera:?}");
    let ours = render_unlit(&camera, &Similarity::default(), &scene_items(&scene), EMPTY_COLOR);

    let png = tmp.path().join("three.png");
    let r = node_script("tests/js", &["three", "playwright-core"], "three_render.mjs", &[glb.as_path(), png.as_path()])
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.code, Some(0), "three_render.mjs: {}\n{}", r.stdout, r.stderr);
    let theirs = Rgba8Image::from_encoded(&std::fs::read(&png).unwrap()).unwrap();
    assert_eq!((theirs.width, theirs.height), (camera.width, camera.height));
    let drawn = |p: &[u8; 4]| *p != EMPTY_COLOR;
    let their_cover = theirs.pixels.iter().filter(|p| drawn(p)).count() as f32 / theirs.pixels.len() as f32;
    assert!(
        ours.coverage() >= 0.99 && their_cover >= 0.99,
        "coverage: ours {}, three.js {their_cover}",
        ours.coverage()
    );
    let db = psnr(&ours.color, &theirs);
    // Both pictures beside the GLB, for a person to look at when this fails.
    std::fs::write(workspace_root().join("target/three-fidelity-core.png"), ours.color.to_png().unwrap()).ok();
    std::fs::copy(&png, workspace_root().join("target/three-fidelity-three.png")).ok();
    eprintln!("three.js vs core unlit render of the YCB-Video scene: {db:.2} dB, coverage {their_cover:.4}");
    assert!(db >= 30.0, "three.js render differs from the project's: {db:.2} dB");
}
