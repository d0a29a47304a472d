//! End to end in a real browser: starts the real backend (`zeroscene serve --static-dir
//! target/web`), drives headless Chromium through the DevTools protocol
//! (`tests/browser/check_render.mjs`, npm `playwright-core` with `/usr/bin/chromium`), waits until
//! the app reports its state in the DOM, and checks the rendered canvas pixels.
//!
//! Requires (it builds nothing itself): the web build in `target/web` (`cargo xtask web`), the
//! server binary (`ZEROSCENE_BIN`, default `target/debug/zeroscene`: `cargo build -p zeroscene`),
//! `npm ci` in `tests/browser`, and Chromium. `cargo xtask test` does all
//! of that. `ZEROSCENE_E2E_URL=http://host:port/` tests an already running server instead.
//!
//! Pixel checks (see [`check_mesh_pixels`]): the four 6x6 corner patches are the clear colour
//! (each channel within 6/255), 7x7 patches at the projected centres of the sphere and the two
//! cubes have the objects' hues, and the lit side of the sphere is brighter than the far side.
//! The screenshot is also compared with a native (lavapipe) render of the same scene at the
//! same size: a pixel differs when a channel is off by more than 24/255, at most 0.5 % may differ
//! (rasterisers differ along edges). The negative control `?no-mesh=1` must fail the check.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test code: a failed expectation is the failure report

use std::path::Path;
use std::process::Command;

use glam::Vec3;
use zeroscene_core::geom::mesh::Rgba8Image;
use zeroscene_gpu::context::GpuContext;
use zeroscene_gpu::image_diff::{compare_images, ImageDiffConfig};
use zeroscene_gpu::offscreen::{OffscreenTarget, OFFSCREEN_FORMAT};
use zeroscene_gpu::renderer::Renderer;
use zeroscene_gpu::test_scene::{TestScene, CUBE_CENTRES};
use zeroscene_gpu::OrbitCamera;
use zeroscene_tests::{http_get, workspace_root, AppServer};

/// Browser vs native render: channel tolerance and allowed fraction of differing pixels.
const BROWSER_VS_NATIVE: ImageDiffConfig = ImageDiffConfig { max_channel_diff: 24, max_differing_fraction: 0.005 };
/// Corner patches must match the clear colour within this per channel.
const CLEAR_TOLERANCE: u8 = 6;

/// The server under test: one this test starts ([`AppServer`]), or `$ZEROSCENE_E2E_URL`.
enum Server {
    Local(AppServer),
    External(String),
}

impl Server {
    fn url(&self) -> &str {
        match self {
            Server::Local(s) => &s.url,
            Server::External(url) => url,
        }
    }
}

fn require(path: &Path, what: &str, fix: &str) {
    assert!(path.exists(), "{what} is missing at {} — {fix}", path.display());
}

fn start_server() -> Server {
    if let Ok(url) = std::env::var("ZEROSCENE_E2E_URL") {
        return Server::External(url);
    }
    let server = AppServer::start("e2e-data").unwrap_or_else(|e| panic!("{e:#}"));
    let index = http_get(server.port, "/").expect("GET / on the server");
    assert!(index.is_ok(), "GET / on the server: {}", index.head.lines().next().unwrap_or(""));
    assert!(
        String::from_utf8_lossy(&index.body).contains("zeroscene_frontend"),
        "GET / does not serve the app's index.html"
    );
    Server::Local(server)
}

#[derive(Debug)]
struct BrowserRun {
    report: serde_json::Value,
    screenshot: Rgba8Image,
}

impl BrowserRun {
    fn str(&self, key: &str) -> &str {
        self.report.get(key).and_then(|v| v.as_str()).unwrap_or("")
    }
}

fn run_browser(url: &str, gpu: &str, out_dir: &Path, name: &str) -> BrowserRun {
    run_browser_with(url, gpu, None, out_dir, name)
}

fn run_browser_with(url: &str, gpu: &str, action: Option<&str>, out_dir: &Path, name: &str) -> BrowserRun {
    let script_dir = workspace_root().join("tests/browser");
    require(
        &script_dir.join("node_modules/playwright-core"),
        "playwright-core",
        "run `npm ci` in tests/browser (scripts/setup.sh does)",
    );
    let out = out_dir.join(format!("{name}.png"));
    let output = Command::new("node")
        .arg(script_dir.join("check_render.mjs"))
        .arg(url)
        .arg(&out)
        .arg(format!("--gpu={gpu}"))
        .args(action.map(|a| format!("--action={a}")))
        .current_dir(&script_dir)
        .output()
        .expect("running node (install nodejs)");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    let line = stdout.lines().last().unwrap_or("");
    let report: serde_json::Value = serde_json::from_str(line)
        .unwrap_or_else(|e| panic!("check_render.mjs printed no JSON ({e}): {stdout}\n{stderr}"));
    assert!(output.status.success(), "check_render.mjs failed: {report}\n{stderr}");
    eprintln!("[{name}] {report}");
    let png = image::open(&out).unwrap_or_else(|e| panic!("reading {}: {e}", out.display())).to_rgba8();
    let screenshot =
        Rgba8Image { width: png.width(), height: png.height(), pixels: png.pixels().map(|p| p.0).collect() };
    BrowserRun { report, screenshot }
}

fn patch(img: &Rgba8Image, cx: i64, cy: i64, half: i64) -> Vec<[u8; 4]> {
    let mut out = Vec::new();
    for y in cy - half..=cy + half {
        for x in cx - half..=cx + half {
            if x >= 0 && y >= 0 && (x as u32) < img.width && (y as u32) < img.height {
                out.push(img.get(x as u32, y as u32));
            }
        }
    }
    out
}

fn mean(pixels: &[[u8; 4]]) -> [f32; 3] {
    let n = pixels.len().max(1) as f32;
    let mut m = [0.0; 3];
    for p in pixels {
        for k in 0..3 {
            m[k] += f32::from(p[k]) / n;
        }
    }
    m
}

/// Checks that the screenshot shows the built-in scene where `camera` puts it.
fn check_mesh_pixels(img: &Rgba8Image, camera: &OrbitCamera) -> Result<(), String> {
    let mut scene = TestScene::builtin();
    scene.camera = *camera;
    let (w, h) = (img.width, img.height);
    if w < 64 || h < 64 {
        return Err(format!("screenshot is only {w}x{h}"));
    }
    let clear = scene.clear_color_rgba8();
    for (cx, cy) in [(3, 3), (w as i64 - 4, 3), (3, h as i64 - 4), (w as i64 - 4, h as i64 - 4)] {
        for p in patch(img, cx, cy, 3) {
            if (0..3).any(|k| p[k].abs_diff(clear[k]) > CLEAR_TOLERANCE) {
                return Err(format!("corner patch at ({cx},{cy}) has {p:?}, expected the clear colour {clear:?}"));
            }
        }
    }
    let project = |p: Vec3| scene.project_to_pixel(p, w, h).map(|q| (q.x as i64, q.y as i64)).ok_or("behind camera");
    let (sx, sy) = project(Vec3::ZERO)?;
    let [r, g, b] = mean(&patch(img, sx, sy, 3));
    if !(r > 120.0 && r > g + 40.0 && g > b) {
        return Err(format!("sphere centre ({sx},{sy}) is {:?}, not orange", [r, g, b]));
    }
    for c in CUBE_CENTRES {
        let (x, y) = project(c)?;
        let [r, g, b] = mean(&patch(img, x, y, 3));
        if !(g > r + 30.0 && b > r + 30.0) {
            return Err(format!("cube centre ({x},{y}) is {:?}, not teal", [r, g, b]));
        }
    }
    let radius = scene.sphere_radius_px(h) * 0.7;
    let lit = mean(&patch(img, sx + (0.3 * radius) as i64, sy - (0.6 * radius) as i64, 2));
    let dark = mean(&patch(img, sx - (0.3 * radius) as i64, sy + (0.6 * radius) as i64, 2));
    if lit[0] + lit[1] < dark[0] + dark[1] + 40.0 {
        return Err(format!("sphere is not lit: light side {lit:?}, far side {dark:?}"));
    }
    Ok(())
}

fn native_render(width: u32, height: u32, camera: &OrbitCamera) -> Rgba8Image {
    let gpu = pollster::block_on(GpuContext::new_headless()).expect("a native wgpu adapter (lavapipe)");
    let mut scene = TestScene::builtin();
    scene.camera = *camera;
    let mut renderer = Renderer::new(&gpu.device, &gpu.queue, OFFSCREEN_FORMAT);
    let ids: Vec<_> = scene.meshes.iter().map(|m| renderer.upload_mesh(m).expect("upload")).collect();
    let target = OffscreenTarget::new(&gpu.device, width, height).expect("target");
    renderer.render(&target.view, width, height, &scene.camera, &scene.draws(&ids), &scene.settings).expect("render");
    target.read_rgba8(&gpu.device, &gpu.queue).expect("read back")
}

#[test]
fn browser_renders_the_mesh_and_explains_missing_webgpu() {
    let server = start_server();
    let out_dir = workspace_root().join("target/browser-e2e");
    std::fs::create_dir_all(&out_dir).expect("mkdir target/browser-e2e");

    // 1. WebGPU on SwiftShader: the scene is drawn where the camera puts it.
    let start_camera = TestScene::builtin().camera;
    let run = run_browser(server.url(), "swiftshader", &out_dir, "webgpu");
    assert_eq!(run.str("state"), "ready", "app state: {}", run.report);
    assert!(run.report["frames"].as_u64().unwrap_or(0) >= 1);
    if let Err(e) = check_mesh_pixels(&run.screenshot, &start_camera) {
        panic!("the mesh check failed on the WebGPU page: {e} (screenshot in target/browser-e2e/webgpu.png)");
    }
    let native = native_render(run.screenshot.width, run.screenshot.height, &start_camera);
    let diff = compare_images(&native, &run.screenshot, &BROWSER_VS_NATIVE).expect("same size");
    eprintln!("browser (SwiftShader) vs native (lavapipe): {diff:?}");
    assert!(diff.passed, "browser render differs from the native render: {diff:?}");

    // 2. Negative control: without the mesh the same check must fail.
    let url = format!("{}?no-mesh=1", server.url().trim_end_matches('/').to_owned() + "/");
    let run = run_browser(&url, "swiftshader", &out_dir, "no-mesh");
    assert_eq!(run.str("state"), "ready");
    let e = check_mesh_pixels(&run.screenshot, &start_camera)
        .expect_err("the mesh check passed on a page that draws no mesh");
    eprintln!("negative control rejected as expected: {e}");

    // 3. A browser without the WebGPU flags offers no adapter: the page says so.
    let run = run_browser(server.url(), "none", &out_dir, "no-adapter");
    assert_eq!(run.str("state"), "no-webgpu", "{}", run.report);
    assert!(run.str("message").contains("WebGPU is not available"), "{}", run.report);

    // 4. No navigator.gpu at all (the page opened from a non-secure origin): the same message.
    let run = run_browser(server.url(), "insecure-origin", &out_dir, "no-navigator-gpu");
    assert_eq!(run.str("navigatorGpu"), "undefined", "{}", run.report);
    assert!(run.str("message").contains("not a secure context"), "{}", run.report);
    assert_eq!(run.str("state"), "no-webgpu", "{}", run.report);
    assert!(run.str("message").contains("WebGPU is not available"), "{}", run.report);
    assert!(check_mesh_pixels(&run.screenshot, &start_camera).is_err());
}

/// Replays one browser input on the Rust camera (argument: viewport height in CSS pixels).
type CameraInput = Box<dyn Fn(&mut OrbitCamera, f32)>;

#[test]
fn browser_orbit_pan_and_zoom_move_the_camera() {
    // Each input is replayed on the Rust camera; the browser frame must match a native render
    // from that camera, and must no longer match the native render from the start camera.
    let server = start_server();
    let out_dir = workspace_root().join("target/browser-e2e");
    std::fs::create_dir_all(&out_dir).expect("mkdir target/browser-e2e");
    let start_camera = TestScene::builtin().camera;
    let cases: [(&str, &str, CameraInput); 3] = [
        ("orbit", "orbit:120,30", Box::new(|c: &mut OrbitCamera, _| c.orbit(120.0, 30.0))),
        ("pan", "pan:-60,30", Box::new(|c: &mut OrbitCamera, h| c.pan(-60.0, 30.0, h))),
        ("zoom", "zoom:-200", Box::new(|c: &mut OrbitCamera, _| c.zoom(-200.0))),
    ];
    for (name, action, apply) in cases {
        let run = run_browser_with(server.url(), "swiftshader", Some(action), &out_dir, name);
        assert_eq!(run.str("state"), "ready", "{}", run.report);
        let mut expected = start_camera;
        apply(&mut expected, run.screenshot.height as f32);
        if let Err(e) = check_mesh_pixels(&run.screenshot, &expected) {
            panic!("{name}: the frame does not show the scene from the moved camera: {e}");
        }
        let unmoved = native_render(run.screenshot.width, run.screenshot.height, &start_camera);
        let before = compare_images(&unmoved, &run.screenshot, &BROWSER_VS_NATIVE).expect("same size");
        assert!(!before.passed, "{name}: the view did not change: {before:?}");
        let native = native_render(run.screenshot.width, run.screenshot.height, &expected);
        let diff = compare_images(&native, &run.screenshot, &BROWSER_VS_NATIVE).expect("same size");
        eprintln!("{name}: browser vs native from the moved camera: {diff:?}");
        assert!(diff.passed, "{name}: browser frame differs from the native render: {diff:?}");
    }
}

#[test]
fn mesh_check_rejects_a_blank_or_shifted_image() {
    // The pixel check itself, on native renders: the real scene passes, a blank frame and a
    // frame with the camera turned away fail.
    let camera = TestScene::builtin().camera;
    let img = native_render(400, 300, &camera);
    check_mesh_pixels(&img, &camera).expect("native render passes");
    let clear = TestScene::builtin().clear_color_rgba8();
    assert!(check_mesh_pixels(&Rgba8Image::new(400, 300, clear), &camera).is_err());
    let mut shifted = Rgba8Image::new(400, 300, clear);
    for y in 0..300 {
        for x in 60..400 {
            shifted.set(x, y, img.get(x - 60, y));
        }
    }
    assert!(check_mesh_pixels(&shifted, &camera).is_err());
}
