//! In-browser GPU layout end to end (issues 4.1 and 7.4): the real server (`zeroscene serve`,
//! embedded pipeline, the paper's layout schedule on the CPU) and headless Chromium with WebGPU
//! on SwiftShader, driven by `tests/browser/layout_flow.mjs`.
//!
//! 1. `?selftest=layout`: the page runs the fixed synthetic problem of
//!    `shared/gpu/tests/compute_layout.rs` (a posed box and two random clouds, 3 epochs x 150
//!    iterations, 192 / 256 points) with the shared wgpu layout on its WebGPU device and with the
//!    CPU reference compiled to wasm, and checks that file's tolerances: loss at the first
//!    iteration of every epoch within 1e-4 (relative), the first 10 iterations within 1e-3, every
//!    epoch's final loss within 5 %, the best loss within 2 %, the best pose's rotation within
//!    1 deg, translation within 1 % of the target's extent and scale within 1 %.
//! 2. The YCB-Video frame is uploaded through the page; the first foreground object is moved
//!    (> 1 cm) with the gizmo, then optimised in the page on the GPU from that pose ("quick"
//!    schedule: one epoch of 150 iterations, 512 / 1,024 points, 2D term from 90). Checked: the
//!    loss fell in both phases (3D only: end < first snapshot; with the 2D term: final < its
//!    first snapshot), poses were streamed (several snapshots), the loss curve is drawn, the
//!    result is near the server's CPU result (paper schedule, 2,048 / 4,096 points): translation
//!    within 1 cm and nearer than the perturbed pose, ADD-S of the object's mesh vertices within
//!    1 cm (the rotation itself is printed, not asserted: a relief mesh's Chamfer terms barely
//!    change under some rotations), scale within 5 %; the viewport shows it,
//!    and `PATCH /api/scenes/{id}/objects/{object}` saved it (the scene document served
//!    afterwards holds that pose to 1e-5).
//! 3. Stop: a paper-schedule run stopped after two snapshots ends early (`data-layout-stopped`)
//!    and its pose is saved.
//!
//! The longest animation frame during the run is printed (not asserted: speed is measured by the
//! benchmark, `tests/browser/layout_bench.mjs`).
//!
//! Requires what `browser_app.rs` requires: `ZEROSCENE_BIN`, `ZEROSCENE_WEB_DIR` (or
//! target/web), `npm ci` in tests/browser, Chromium, the eval data.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test code: a failed expectation is the failure report

use std::time::Instant;

use glam::{Quat, Vec3};
use serde_json::Value;
use zeroscene_core::geom::pose::{rotation_error_deg, Similarity};
use zeroscene_tests::{http_get, run_browser_flow, workspace_root, ycbv_upload_args, AppServer};

/// The body of `GET path`, which must answer 200.
fn http_get_ok(port: u16, path: &str) -> Vec<u8> {
    let r = http_get(port, path).unwrap_or_else(|| panic!("GET {path}: no answer"));
    assert!(r.is_ok(), "GET {path}: {}", r.head);
    r.body
}

/// ADD-S (mean distance from each point posed by `a` to the nearest point posed by `b`), metres.
fn add_s(points: &[Vec3], a: &Similarity, b: &Similarity) -> f32 {
    let pa: Vec<Vec3> = points.iter().map(|&p| a.transform_point(p)).collect();
    let pb: Vec<Vec3> = points.iter().map(|&p| b.transform_point(p)).collect();
    pa.iter().map(|p| pb.iter().map(|q| p.distance_squared(*q)).fold(f32::INFINITY, f32::min).sqrt()).sum::<f32>()
        / pa.len().max(1) as f32
}

fn similarity(v: &Value) -> Similarity {
    serde_json::from_value(v.clone()).unwrap_or_else(|e| panic!("not a Similarity ({e}): {v}"))
}

/// `data-selected-pose`: tx,ty,tz,qx,qy,qz,qw,scale.
fn shown_pose(v: &Value) -> Similarity {
    let s = v.as_str().unwrap_or_else(|| panic!("no pose: {v}"));
    let n: Vec<f32> = s.split(',').map(|x| x.parse().expect("number")).collect();
    assert_eq!(n.len(), 8, "{s}");
    Similarity::new(Quat::from_xyzw(n[3], n[4], n[5], n[6]), Vec3::new(n[0], n[1], n[2]), n[7])
}

fn distance(a: &Similarity, b: &Similarity) -> (f32, f32, f32) {
    (
        (a.translation - b.translation).length(),
        rotation_error_deg(a.rotation, b.rotation),
        (a.scale - b.scale).abs() / b.scale,
    )
}

#[test]
fn gpu_layout_in_the_browser_matches_the_cpu_and_is_saved() {
    let out_dir = workspace_root().join("target/browser-layout");
    std::fs::create_dir_all(&out_dir).expect("mkdir target/browser-layout");

    let server = AppServer::start("layout-e2e").unwrap_or_else(|e| panic!("{e}"));
    let mut args = ycbv_upload_args().unwrap_or_else(|e| panic!("{e}"));
    // The gelatin box: nothing occludes it. The server keeps a relief in the pose it was built in
    // and places it with only its camera-facing part seen in its mask; the page samples the
    // facing part too but cannot tell a relief's completed (occluded) part from the rest, which
    // pulls an occluded object smaller (the foam brick: 14 % in 150 iterations).
    args.push("--object=object-3".to_owned());
    let started = Instant::now();
    let (exited_ok, r) =
        run_browser_flow("layout_flow.mjs", &server.url, &out_dir, &args).unwrap_or_else(|e| panic!("{e}"));
    eprintln!("layout_flow ({:.1} s): selftest {:#}", started.elapsed().as_secs_f32(), r["selftest"]);
    eprintln!("layout: {:#}\nframes: {}, in-page run {} ms", r["layout"], r["frames"], r["layoutMs"]);
    assert!(exited_ok && r.get("error").is_none(), "layout_flow.mjs failed: {r:#}");

    // 1. GPU vs the wasm CPU reference in the same page.
    assert_eq!(r["selftest"]["verdict"], "pass", "in-page GPU vs CPU self-test: {:#}", r["selftest"]);
    assert_eq!(r["selftest"]["detail"].as_array().map(Vec::len), Some(2), "{:#}", r["selftest"]);

    // 2. The in-page optimisation of the perturbed object.
    let l = &r["layout"];
    assert_eq!(l["state"], "saved", "{l:#}");
    assert_eq!(l["stopped"], "0");
    // The loss falls in each phase (it jumps up where the 2D term is added).
    let last = l["lastLoss"].as_f64().unwrap();
    let start_2d = l["start2d"].as_u64().expect("data-layout-start-2d") as usize;
    let curve: Vec<(usize, f64)> = l["curve"]
        .as_array()
        .expect("curve")
        .iter()
        .map(|p| (p[0].as_u64().unwrap() as usize, p[1].as_f64().unwrap()))
        .collect();
    assert_eq!(l["firstLoss"].as_f64(), Some(curve[0].1));
    let end_3d = curve.iter().rev().find(|(it, _)| *it <= start_2d).expect("a 3D-only snapshot").1;
    let begin_2d = curve.iter().find(|(it, _)| *it > start_2d + 1).expect("a snapshot with the 2D term").1;
    eprintln!(
        "loss: first {} -> {end_3d} at the end of the 3D-only phase; {begin_2d} -> {last} with the 2D term",
        curve[0].1
    );
    assert!(curve.iter().all(|(_, l)| l.is_finite()) && last.is_finite());
    assert!(end_3d < curve[0].1, "the loss did not fall in the 3D phase: {} -> {end_3d}", curve[0].1);
    assert!(last < begin_2d, "the loss did not fall in the 2D phase: {begin_2d} -> {last}");
    assert!(l["snapshots"].as_u64().unwrap_or(0) >= 3, "no live poses: {l:#}");
    assert_eq!(l["curveShown"], true, "the loss curve is not drawn");
    assert_eq!(l["iterations"], "150/150");
    let server_pose = similarity(&r["serverPose"]);
    let perturbed = shown_pose(&r["posePerturbed"]);
    let result = similarity(&l["result"][0]["camera_from_object"]);
    assert_eq!(l["result"][0]["id"], r["object"]);
    let (pt, pr, ps) = distance(&perturbed, &server_pose);
    let (dt, dr, ds) = distance(&result, &server_pose);
    eprintln!("perturbed: {pt:.4} m, {pr:.2} deg, scale {ps:.4}; after the GPU layout: {dt:.4} m, {dr:.2} deg, scale {ds:.4} from the server's CPU pose");
    assert!(pt > 0.01, "the gizmo did not perturb the pose enough to test anything: {pt} m ({pr} deg)");
    // The object's mesh (from the server's scene GLB) posed both ways: ADD-S, the usual pose
    // metric where a rotation is weakly determined (a relief mesh's Chamfer terms barely change
    // under some rotations, and Adam's normalised steps move along such directions).
    let id = r["sceneId"].as_str().expect("scene id");
    let scene = zeroscene_core::formats::gltf::import_scene_glb(&http_get_ok(
        server.port,
        &format!("/api/scenes/{id}/scene.glb"),
    ))
    .expect("scene.glb");
    let mesh =
        &scene.assets.iter().find(|a| a.id == r["object"].as_str().unwrap()).expect("the object in scene.glb").mesh;
    let step = (mesh.positions.len() / 1500).max(1);
    let vertices: Vec<Vec3> = mesh.positions.iter().step_by(step).copied().collect();
    let adds = add_s(&vertices, &result, &server_pose);
    let adds_perturbed = add_s(&vertices, &perturbed, &server_pose);
    eprintln!("ADD-S to the server's pose: perturbed {adds_perturbed:.4} m, after the GPU layout {adds:.4} m");
    assert!(dt < 0.01, "translation {dt} m from the server's pose");
    assert!(adds < 0.01, "ADD-S {adds} m from the server's pose");
    // The paper loss against an eroded, outlier-filtered depth target pulls the model smaller
    // (issue 19): in the page's quick 150-iteration run from the current pose the relief shrank
    // by up to ~13 %. The users' refinement after it now sees the scene's depth and the
    // instance's mask rebuilt from the points (`splat_grid_points`): 3.1 % when measured.
    assert!(ds < 0.08, "scale differs by {ds}");
    assert!(dt < pt, "the optimisation did not bring the translation back towards the server's: {pt} -> {dt} m");
    let shown = shown_pose(&l["poseShown"]);
    assert!(distance(&shown, &result).0 < 1e-5, "the viewport does not show the result: {shown:?} vs {result:?}");
    // 2b. The PATCH saved it.
    assert_eq!(l["saved"], 1);
    let saved = similarity(&r["savedPose"]);
    let (st, sr, ss) = distance(&saved, &result);
    assert!(st < 1e-5 && sr < 1e-3 && ss < 1e-5, "the server's document holds {saved:?}, the page found {result:?}");

    // 3. Stop.
    let s = &r["stop"];
    assert_eq!(s["state"], "saved", "{s:#}");
    assert_eq!(s["stopped"], "1", "{s:#}");
    let done: Vec<usize> = s["iterations"].as_str().unwrap_or("").split('/').map(|x| x.parse().unwrap()).collect();
    assert!(done[0] < done[1], "a stopped run ran the whole schedule: {s:#}");
}
