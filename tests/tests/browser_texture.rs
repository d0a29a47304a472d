//! Texture editing end to end in the browser (issue 8): the real server (`zeroscene serve`,
//! embedded roles: procedural prompt materials), headless Chromium with WebGPU on SwiftShader
//! driven by `tests/browser/texture_flow.mjs`.
//!
//! 1. The YCB-V frame (`000001-color.png` + depth + K from `000001-gt.json`) is uploaded through
//!    the page and the scene loads; the first object is selected in the outliner.
//! 2. The prompt "red marble" (4 views, 512² texture) is sent with the texture panel, with the
//!    user's own picture (solid red, 4:3) for view 0 picked in "Image for view" after a text
//!    file the panel refuses (its message shown); view thumbnails appear from the `edit` events
//!    while the edit runs, one per view, and the view-00 thumbnail is the picture's colour on
//!    every pixel where the asset is seen (the server's result says `source: user-image`).
//! 3. The page fetches `mesh.glb` and the views and back-projects them on its own WebGPU device;
//!    the preview changes the asset's pixels towards red (screenshots before / after), and the
//!    page's texture matches the server's `base_color.png` over the texels the views see with a
//!    PSNR of at least [`MIN_PAGE_VS_SERVER_PSNR_DB`].
//! 4. Accept: the scene GLB downloaded from the page and the server's `scene.glb` pass the
//!    Khronos validator, and the object's material has base colour, metallic-roughness and
//!    normal textures.
//! 5. Revert: the server's `scene.glb` (validator-clean) has the object's material from before
//!    (no proposed normal map) and the page shows the asset as before the edit.
//!
//! Requires what `browser_app.rs` requires (web build, server binary, npm packages, Chromium,
//! eval data).

#![allow(clippy::expect_used, clippy::unwrap_used)] // test code: a failed expectation is the failure report

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::Value;
use zeroscene_core::formats::gltf::import_scene_glb;
use zeroscene_tests::{http_get, node_script, run_browser_flow, workspace_root, ycbv_upload_args, AppServer};

/// Page-vs-server PSNR floor (dB) over seen texels. Both back-project the same views with the
/// same kernels' maths; they differ by the server's super-resolution step (its views are
/// upscaled 2x before back-projection) and GPU vs. CPU rasterisation at texel borders.
const MIN_PAGE_VS_SERVER_PSNR_DB: f64 = 30.0;
const VIEWS: usize = 4;
/// The user's picture for view 0 (front): solid red, so the prompt's red assertions still hold.
const PICTURE_RGB: [u8; 3] = [235, 25, 25];

fn validate(path: &Path) {
    let out = node_script("tests/js", &["gltf-validator"], "validate.mjs", &[path]).unwrap_or_else(|e| panic!("{e}"));
    let report = out.json().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(report["numErrors"], 0, "{}: validator errors: {report:#}", path.display());
    assert_eq!(out.code, Some(0), "{}: {}", path.display(), out.stderr);
}

/// The object's material in a scene GLB has all three PBR textures.
fn assert_textured(glb: &[u8], object: &str, what: &str) {
    let scene = import_scene_glb(glb).unwrap_or_else(|e| panic!("{what}: {e}"));
    let a = scene.assets.iter().find(|a| a.id == object).unwrap_or_else(|| panic!("{what}: no {object}"));
    let m = &a.mesh.material;
    assert!(m.base_color_texture.is_some(), "{what}: {object} has no base colour texture");
    assert!(m.metallic_roughness_texture.is_some(), "{what}: {object} has no metallic-roughness texture");
    assert!(m.normal_texture.is_some(), "{what}: {object} has no normal texture");
    assert_eq!(a.mesh.uvs.len(), a.mesh.positions.len(), "{what}: UVs");
    let base = m.base_color_texture.as_ref().unwrap();
    let mean = base
        .pixels
        .iter()
        .fold([0f64; 3], |s, p| [s[0] + f64::from(p[0]), s[1] + f64::from(p[1]), s[2] + f64::from(p[2])]);
    assert!(
        mean[0] > 1.2 * mean[1] && mean[0] > 1.2 * mean[2],
        "{what}: the accepted texture of a red prompt is not red: {mean:?}"
    );
}

fn redness(rgb: &Value) -> f64 {
    let c: Vec<f64> = rgb.as_array().expect("rgb").iter().map(|v| v.as_f64().unwrap_or(0.0)).collect();
    c[0] - 0.5 * (c[1] + c[2])
}

#[test]
fn texture_edit_from_a_prompt_with_gpu_preview_in_the_browser() {
    let out_dir = workspace_root().join("target/browser-texture");
    std::fs::create_dir_all(&out_dir).expect("mkdir target/browser-texture");

    // The user's picture for the front view (4:3, centre-cropped by the server) and a file the
    // panel must refuse.
    let picture = out_dir.join("front-view.png");
    image::RgbImage::from_pixel(64, 48, image::Rgb(PICTURE_RGB)).save(&picture).expect("write front-view.png");
    let not_an_image = out_dir.join("not-an-image.txt");
    std::fs::write(&not_an_image, "this is text").expect("write not-an-image.txt");

    let server = AppServer::start("texture-e2e").unwrap_or_else(|e| panic!("{e}"));
    let mut args = ycbv_upload_args().unwrap_or_else(|e| panic!("{e}"));
    args.extend([
        "--prompt=red marble".to_owned(),
        // The gelatin box (white and red): the largest object, the foam brick, is red all over
        // (its relief texture holds only its own colours), so a red prompt changes few pixels.
        "--object=object-3".to_owned(),
        format!("--views={VIEWS}"),
        "--texture-size=512".to_owned(),
        format!("--view-image={}", picture.display()),
        format!("--bad-view-image={}", not_an_image.display()),
    ]);
    let started = Instant::now();
    let (exited_ok, r) =
        run_browser_flow("texture_flow.mjs", &server.url, &out_dir, &args).unwrap_or_else(|e| panic!("{e}"));
    eprintln!("texture_flow ({:.1} s): {r}", started.elapsed().as_secs_f32());
    assert!(exited_ok && r.get("error").is_none(), "texture_flow.mjs failed: {r:#}");

    // 1. Scene.
    assert_eq!(r["scene"]["state"], "loaded", "{:#}", r["scene"]);
    let object = r["object"].as_str().expect("object");
    let scene_id = r["scene"]["id"].as_str().expect("scene id");

    // 2. Thumbnails, one per view, while the edit runs.
    assert!(
        r["thumbsWhileGenerating"].as_u64().unwrap_or(0) >= 1,
        "no view thumbnail appeared while the edit ran: {r:#}"
    );
    let thumbs = r["thumbnails"].as_array().expect("thumbnails");
    let files: Vec<&str> = thumbs.iter().filter_map(|t| t["file"].as_str()).collect();
    let expected: Vec<String> = (0..VIEWS).map(|k| format!("view-{k:02}.png")).collect();
    assert_eq!(files, expected, "thumbnails");
    assert!(thumbs.iter().all(|t| t["loaded"] == true), "a thumbnail did not load: {thumbs:?}");

    // 3. The page's GPU preview.
    // The refused file left no picture; the good one is view 0's, and view-00 shows it.
    assert!(r["badPicture"]["error"].as_str().is_some_and(|e| e.contains("PNG or JPEG")), "{:#}", r["badPicture"]);
    assert!(
        r["badPicture"]["shown"].as_str().is_some_and(|e| e.contains("PNG or JPEG")),
        "the refusal is not shown: {:#}",
        r["badPicture"]
    );
    assert_eq!(r["badPicture"]["pictures"], "", "{:#}", r["badPicture"]);
    assert_eq!(r["picture"]["pictures"], "0", "{:#}", r["picture"]);
    assert_eq!(r["picture"]["error"], "", "{:#}", r["picture"]);
    let v0 = &r["view0"];
    assert!(v0["opaque"].as_u64().unwrap_or(0) > 1000, "view-00 shows too little of the asset: {v0:#}");
    let mean: Vec<f64> =
        v0["mean"].as_array().expect("view-00 mean").iter().map(|v| v.as_f64().unwrap_or(-1.0)).collect();
    for c in 0..3 {
        assert!(
            (mean[c] - f64::from(PICTURE_RGB[c])).abs() <= 2.0,
            "view-00 is not the user's picture: mean {mean:?}, picture {PICTURE_RGB:?}"
        );
    }
    assert_eq!(v0["far"], 0, "view-00 has pixels that are not the picture's colour: {v0:#}");
    let p = &r["preview"];
    assert_eq!(p["state"], "preview", "{p:#}");
    let psnr = p["psnr"].as_f64().expect("page-vs-server PSNR");
    eprintln!(
        "page vs server base colour: {psnr:.2} dB over {:.1} % seen texels; page GPU back-projection {} ms; edit {} ms",
        100.0 * p["seen"].as_f64().unwrap_or(0.0),
        p["gpuMs"],
        r["editMs"]
    );
    assert!(
        psnr >= MIN_PAGE_VS_SERVER_PSNR_DB,
        "the page's back-projection differs from the server's: {psnr:.2} dB < {MIN_PAGE_VS_SERVER_PSNR_DB} dB"
    );
    let page_seen = p["seen"].as_f64().unwrap_or(0.0);
    assert!(page_seen > 0.5, "the views see too few texels: {p:#}");
    let edit = p["edit"].as_str().expect("edit id");
    let got = http_get(server.port, &format!("/api/scenes/{scene_id}/edits/{edit}")).expect("GET edit");
    assert!(got.is_ok(), "{}", got.head);
    let row: Value = serde_json::from_slice(&got.body).expect("edit json");
    let server_seen = row
        .pointer("/result/metrics/seen_fraction")
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("no seen_fraction: {row:#}"));
    assert!(
        (page_seen - server_seen).abs() < 0.05,
        "the page sees {page_seen:.3} of the texels, the server {server_seen:.3}"
    );
    assert_eq!(row.pointer("/result/views").and_then(Value::as_array).map(Vec::len), Some(VIEWS), "{row:#}");
    assert_eq!(
        row.pointer("/result/views/0/source").and_then(Value::as_str),
        Some("user-image"),
        "view 0 did not come from the user's picture: {row:#}"
    );
    assert_eq!(row.pointer("/result/views/1/source").and_then(Value::as_str), Some("generator"), "{row:#}");
    let px = &r["previewPixels"];
    assert!(px["fraction"].as_f64().unwrap_or(0.0) > 0.005, "the preview changed no pixels: {px:#}");
    // The changed pixels show the red prompt. (The objects of this frame are red already, and
    // their relief textures hold only their own colours, so "redder than before" is no test:
    // red marble can be darker than the box's printed red.)
    let (before, after) = (redness(&px["before"]), redness(&px["after"]));
    let a: Vec<f64> = px["after"].as_array().expect("after").iter().map(|v| v.as_f64().unwrap_or(0.0)).collect();
    assert!(
        a[0] >= 2.0 * a[1] && a[0] >= 2.0 * a[2] && after > 40.0,
        "the red preview is not red: mean {a:?}, redness {before:.1} -> {after:.1} ({px:#})"
    );

    // 4. Accepted: the page's download and the server's scene.glb.
    let download = PathBuf::from(r["download"].as_str().expect("download"));
    validate(&download);
    assert_textured(&std::fs::read(&download).expect("read download"), object, "downloaded scene");
    let accepted = PathBuf::from(r["serverAccepted"].as_str().expect("server scene after accept"));
    validate(&accepted);
    assert_textured(&std::fs::read(&accepted).expect("read"), object, "server scene.glb after accept");

    // 5. Reverted: the server's scene has the object's material from before, the page shows it.
    let reverted = PathBuf::from(r["serverReverted"].as_str().expect("server scene after revert"));
    validate(&reverted);
    let back = import_scene_glb(&std::fs::read(&reverted).expect("read")).expect("import reverted");
    let a = back.assets.iter().find(|a| a.id == object).expect("object after revert");
    assert!(a.mesh.material.normal_texture.is_none(), "the reverted object still has the proposed normal map");
    let rp = &r["revertedPixels"];
    assert!(
        rp["fraction"].as_f64().unwrap_or(1.0) < 0.2 * px["fraction"].as_f64().unwrap_or(0.0),
        "the page still shows the texture after revert: {rp:#} vs preview {px:#}"
    );
}
