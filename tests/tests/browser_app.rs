//! The browser app end to end (issue 7): the real server (`zeroscene serve`, embedded pipeline),
//! headless Chromium with WebGPU on SwiftShader driven by `tests/browser/app_flow.mjs`.
//!
//! 1. A non-image "photo" is refused in the page with a message, nothing is uploaded; a
//!    fake PNG passes the page's checks, the server refuses it and the page shows its
//!    `{error, code}`.
//! 2. The YCB-V frame (`000001-color.png` + `000001-depth.png`, depth scale and K from
//!    `000001-gt.json`) is uploaded through the page's file inputs; progress arrives over SSE for
//!    every pipeline stage with the implementation that ran it; the scene GLB is fetched,
//!    imported and drawn (as many assets as the server's scene document lists).
//!
//! 1c. The chosen photo's camera preview (segments, horizon, focal length, gravity) before upload.
//! 2b. Editing the uploaded scene with the server (when the server's OpenAPI document lists
//!    the scene-edit routes; otherwise the step is skipped with a message): a click on a drawn
//!    pixel selects an asset by GPU picking (`data-pick-method=gpu`), a 60 px gizmo drag moves
//!    it and the move is saved (`PATCH`): the server's document then holds the page's pose; a
//!    box drawn on the photo (the first line of `000001-box.txt`) adds an instance through an
//!    edit job, after which the outliner lists a new asset id; merging two other objects (outliner
//!    selection + "merge with") leaves one where there were two; the downloaded scene GLB passes
//!    the Khronos validator and three.js and holds the moved pose and the new asset; undo and
//!    redo of the move are saved too (the server's pose follows both), and deleting the added
//!    asset removes it from the server's document.
//! 3. A scene GLB with known assets (written here with core `gltf::export_glb`) is opened in
//!    the page; a click on a drawn pixel selects an asset (GPU-free ray picking against the
//!    meshes), a 60 px drag in move mode along x changes only its x translation, Ctrl+Z restores
//!    the exact pose, Ctrl+Shift+Z re-applies it, Delete + Ctrl+Z removes and restores the asset.
//! 4. The scene and the selected asset are downloaded (blob URL, playwright download event);
//!    both pass the Khronos glTF validator and load in three.js, and the downloaded scene holds
//!    the edited pose.
//! 5. A second upload is cancelled with the page's button while it runs.
//!
//! Requires what `browser_e2e.rs` requires (web build, server binary, `npm ci` in tests/browser
//! and tests/js, Chromium) plus the eval data (`ZEROSCENE_EVAL_DATA`).

#![allow(clippy::expect_used, clippy::unwrap_used)] // test code: a failed expectation is the failure report

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::{Quat, Vec3};
use serde_json::Value;
use zeroscene_core::formats::gltf::{export_glb, import_scene_glb};
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::scene::{Asset, AssetKind, Scene};
use zeroscene_tests::{
    eval_data_dir, http_get, node_script, run_browser_flow, workspace_root, ycbv_upload_args, AppServer,
};

/// Pipeline stages the server reports (backend `pipeline::Stage`).
const STAGES: [&str; 10] =
    ["decode", "segment", "depth", "point_cloud", "instances", "meshes", "layout", "background", "physics", "export"];

/// Two foreground objects and a floor, in front of the input camera (OpenCV frame, metres).
fn edit_scene() -> Scene {
    let mut ball = Mesh::uv_sphere(0.08, 24, 12);
    ball.material.base_color_factor = [0.9, 0.3, 0.1, 1.0];
    let mut box_mesh = Mesh::cuboid(Vec3::splat(0.06));
    box_mesh.material.base_color_factor = [0.1, 0.6, 0.5, 1.0];
    let mut floor = Mesh::cuboid(Vec3::new(0.4, 0.005, 0.3));
    floor.material.base_color_factor = [0.5, 0.5, 0.5, 1.0];
    let asset = |id: &str, kind, mesh: Mesh, t: Vec3| Asset {
        id: id.to_owned(),
        name: id.to_owned(),
        kind,
        label: None,
        mesh,
        camera_from_object: Similarity::new(Quat::from_rotation_y(0.3), t, 1.0),
    };
    Scene {
        camera: Some(zeroscene_core::geom::camera::PinholeCamera::new(
            1066.778, 1067.487, 312.9869, 241.3109, 640, 480,
        )),
        assets: vec![
            asset("object-1", AssetKind::Foreground, ball, Vec3::new(0.0, 0.0, 0.6)),
            asset("object-2", AssetKind::Foreground, box_mesh, Vec3::new(0.17, 0.02, 0.65)),
            asset("plane-0", AssetKind::Background, floor, Vec3::new(0.0, 0.1, 0.65)),
        ],
    }
}

/// `data-selected-pose`: tx,ty,tz,qx,qy,qz,qw,scale.
fn pose(v: &Value) -> [f32; 8] {
    let s = v.as_str().unwrap_or_else(|| panic!("no pose: {v}"));
    let n: Vec<f32> = s.split(',').map(|x| x.parse().expect("number")).collect();
    n.try_into().unwrap_or_else(|n: Vec<f32>| panic!("pose has {} numbers: {s}", n.len()))
}

/// `true` when the server's OpenAPI document lists `method` for `path`.
fn server_has_route(port: u16, path: &str, method: &str) -> bool {
    let Some(response) = http_get(port, "/api/openapi.json") else { return false };
    let doc = response.json();
    doc.pointer(&format!("/paths/{}/{method}", path.replace('~', "~0").replace('/', "~1"))).is_some()
}

fn validate_and_load(path: &Path) -> Value {
    let out = node_script("tests/js", &["gltf-validator"], "validate.mjs", &[path]).unwrap_or_else(|e| panic!("{e}"));
    let report = out.json().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(report["numErrors"], 0, "{}: validator errors: {report:#}", path.display());
    assert_eq!(out.code, Some(0), "{}: {}", path.display(), out.stderr);
    let out = node_script("tests/js", &["three", "playwright-core"], "three_load.mjs", &[path])
        .unwrap_or_else(|e| panic!("{e}"));
    let three = out.json().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(three["ok"], true, "{}: three.js failed: {three:#}", path.display());
    three
}

#[test]
fn upload_progress_view_edit_and_download_in_the_browser() {
    let eval = eval_data_dir().join("ycbv");

    let out_dir = workspace_root().join("target/browser-app");
    std::fs::create_dir_all(&out_dir).expect("mkdir target/browser-app");
    let glb_path = out_dir.join("edit-scene.glb");
    let scene = edit_scene();
    std::fs::write(&glb_path, export_glb(&scene).expect("export")).expect("write glb");

    let server = AppServer::start("app-e2e").unwrap_or_else(|e| panic!("{e}"));
    let edit_routes =
        ["/api/scenes/{id}/objects/{object}", "/api/scenes/{id}/instances", "/api/scenes/{id}/edits/{edit}"];
    let server_edits = server_has_route(server.port, edit_routes[0], "patch")
        && server_has_route(server.port, edit_routes[1], "post")
        && server_has_route(server.port, edit_routes[2], "get");
    if !server_edits {
        eprintln!(
            "SKIPPED step 2b: the server's /api/openapi.json does not list the scene-edit routes {edit_routes:?}"
        );
    }
    // The first object of the ground-truth boxes: `name x0 y0 x1 y1`.
    let boxes = std::fs::read_to_string(eval.join("000001-box.txt")).expect("000001-box.txt");
    let add_box: Vec<f64> =
        boxes.lines().next().expect("a box").split_whitespace().skip(1).map(|v| v.parse().expect("number")).collect();
    let mut args = ycbv_upload_args().unwrap_or_else(|e| panic!("{e}"));
    args.extend([
        format!("--glb={}", glb_path.display()),
        format!("--add-box={}", add_box.iter().map(|v| format!("{v:.0}")).collect::<Vec<_>>().join(",")),
        format!("--server-edits={}", u8::from(server_edits)),
        "--timeout-ms=300000".to_owned(),
    ]);
    let started = Instant::now();
    let (exited_ok, r) =
        run_browser_flow("app_flow.mjs", &server.url, &out_dir, &args).unwrap_or_else(|e| panic!("{e}"));
    eprintln!("app_flow ({:.1} s): {r}", started.elapsed().as_secs_f32());
    assert!(exited_ok && r.get("error").is_none(), "app_flow.mjs failed: {r:#}");

    // 1. Client-side refusal.
    assert!(r["clientError"].as_str().unwrap_or("").contains("PNG or JPEG"), "{}", r["clientError"]);
    assert_eq!(r["stateAfterClientError"], "none", "a refused file must not start an upload");

    // 1b. The server's refusal is shown with its code.
    let shown = r["serverError"]["shown"].as_str().unwrap_or("");
    assert!(
        ["(unsupported_type)", "(corrupt_image)"].iter().any(|c| shown.contains(c)),
        "the server's error and code are not shown: {:#}",
        r["serverError"]
    );

    // 1c. The camera preview: a file that is not an image says so; the YCB-Video photo's lines
    // (a box, a table edge, a keyboard) give segments, vanishing points and the camera, drawn
    // over the photo, with the focal length and gravity the server will use (the page runs
    // core's single_view in wasm: the numbers are the server's, see eval-geometry).
    assert!(
        r["cameraAfterBadFile"].as_str().unwrap_or("").starts_with("error"),
        "the preview of a non-image: {}",
        r["cameraAfterBadFile"]
    );
    let cam = &r["cameraPreview"];
    assert!(cam["segments"].as_u64().unwrap_or(0) >= 20, "camera preview: {cam:#}");
    // The horizon is drawn when it crosses the photo (here it lies above it: 34 deg down).
    let horizon = cam["horizonDrawn"].as_bool().unwrap_or(false);
    assert_eq!(cam["horizon"], if horizon { "1" } else { "0" }, "{cam:#}");
    assert_eq!(cam["lines"].as_u64(), cam["segments"].as_u64().map(|n| n + u64::from(horizon)), "{cam:#}");
    assert_eq!(cam["focalUsed"], "1", "the YCB-Video frame's focal length comes from its lines: {cam:#}");
    let focal: f64 = cam["focal"].as_str().and_then(|f| f.parse().ok()).expect("focal");
    assert!((focal / 1067.5 - 1.0).abs() < 0.1, "focal {focal} px vs the true 1067.5: {cam:#}");
    let pitch: f64 = cam["pitch"].as_str().and_then(|f| f.parse().ok()).expect("pitch");
    assert!((pitch - 34.4).abs() < 6.0, "pitch {pitch} deg vs the table's 34.4: {cam:#}");
    assert!(cam["caption"].as_str().unwrap_or("").contains("focal"), "{cam:#}");
    // Two clicks on the photo mark a known length, in photo pixels (640 x 480): 30 % and 70 %
    // across, 60 % down.
    let known = &r["knownLength"];
    assert_eq!(known["points"], "2", "{known:#}");
    let line: Vec<f64> =
        known["line"].as_array().expect("the known-length line").iter().filter_map(|v| v.as_f64()).collect();
    let want = [192.0, 288.0, 448.0, 288.0];
    assert!(line.iter().zip(want).all(|(a, b)| (a - b).abs() < 4.0), "known-length line {line:?} vs {want:?}");
    // The objects' volume can be chosen before upload; the default is the shape from each
    // silhouette (the server's `auto`, so nothing is sent).
    assert_eq!(r["objectShape"]["value"], "auto", "{:#}", r["objectShape"]);
    assert_eq!(r["objectShape"]["options"], serde_json::json!(["auto", "slab"]), "{:#}", r["objectShape"]);

    // 2. Upload, progress, scene.
    assert_eq!(r["upload"]["state"], "loaded", "upload: {:#}", r["upload"]);
    let stages: Vec<&str> =
        r["stages"].as_array().expect("stages").iter().filter_map(|s| s["stage"].as_str()).collect();
    for s in STAGES {
        assert!(stages.contains(&s), "stage {s} not shown; shown: {stages:?}");
    }
    let implementation = |stage: &str| {
        r["stages"]
            .as_array()
            .and_then(|a| a.iter().find(|s| s["stage"] == stage))
            .and_then(|s| s["implementation"].as_str())
            .map(str::to_owned)
    };
    assert!(
        implementation("segment").is_some_and(|i| !i.is_empty()),
        "the segment stage names no implementation: {:#}",
        r["stages"]
    );
    assert_eq!(
        implementation("depth").as_deref(),
        Some("user"),
        "the uploaded depth map was not used: {:#}",
        r["stages"]
    );
    let id = r["upload"]["sceneId"].as_str().expect("scene id");
    let doc: Value =
        serde_json::from_slice(&http_get(server.port, &format!("/api/scenes/{id}")).expect("GET scene").body)
            .expect("scene json");
    // The document read here is the one after the whole flow (step 2b edits the scene); the page
    // read the server's count right after the upload.
    let server_assets = r["upload"]["serverAssetCount"].as_u64().map_or_else(
        || doc.pointer("/document/scene/assets").and_then(Value::as_array).map_or(0, Vec::len),
        |n| n as usize,
    );
    assert_eq!(
        r["upload"]["assetCount"].as_u64(),
        Some(server_assets as u64),
        "the viewer shows a different number of assets than the server made"
    );
    assert_eq!(r["outlinerRows"].as_array().map(Vec::len), Some(server_assets), "outliner rows");
    if server_assets > 0 {
        assert!(
            r["uploadPixels"]["fraction"].as_f64().unwrap_or(0.0) > 0.01,
            "the uploaded scene's assets are not drawn: {}",
            r["uploadPixels"]
        );
    }
    eprintln!("upload to loaded scene: {} ms, {server_assets} assets", r["uploadMs"]);
    if doc.pointer("/document/scene/camera").is_some_and(|c| !c.is_null()) {
        assert_eq!(r["cameraView"]["state"], "1", "camera view: {:#}", r["cameraView"]);
        let (ov, cv) = (&r["cameraView"]["overlay"], &r["cameraView"]["canvas"]);
        for k in ["x", "y", "width", "height"] {
            let (a, b) = (ov[k].as_f64().unwrap_or(-1.0), cv[k].as_f64().unwrap_or(-2.0));
            assert!((a - b).abs() < 1.0, "the photo overlay does not cover the canvas ({k}: {a} vs {b})");
        }
    }

    // 2b. Editing with the server.
    if server_edits && server_assets > 0 {
        let s = &r["server"];
        let selected = s["selected"].as_str().expect("selected on the uploaded scene");
        let doc_assets = doc.pointer("/document/scene/assets").and_then(Value::as_array).expect("assets");
        assert!(doc_assets.iter().any(|a| a["id"] == selected), "selected {selected:?} is not a server asset");
        assert_eq!(s["pickMethod"], "gpu", "the click was not answered by GPU picking: {s:#}");
        assert_eq!(s["syncState"], "saved", "the gizmo move was not saved: {s:#}");
        let (before, after) = (pose(&s["poseBefore"]), pose(&s["poseAfterDrag"]));
        assert!(
            after[0] - before[0] > 0.001,
            "the gizmo drag did not move {selected} along x: {before:?} -> {after:?}"
        );
        let id = r["upload"]["sceneId"].as_str().expect("scene id");
        let now: Value =
            serde_json::from_slice(&http_get(server.port, &format!("/api/scenes/{id}")).expect("GET scene").body)
                .expect("scene json");
        let saved: Similarity = now
            .pointer("/document/scene/assets")
            .and_then(Value::as_array)
            .and_then(|a| a.iter().find(|a| a["id"] == selected))
            .map(|a| serde_json::from_value(a["camera_from_object"].clone()).expect("pose json"))
            .unwrap_or_else(|| panic!("{selected} is gone from the server's document: {now:#}"));
        assert!(
            (saved.translation - Vec3::new(after[0], after[1], after[2])).length() < 1e-4
                && (saved.scale - after[7]).abs() < 1e-5,
            "the server's pose {saved:?} is not the page's {after:?}"
        );
        // Undo and redo are saved as well.
        let server_pose = |v: &Value| -> Similarity {
            serde_json::from_value(v["server"]["camera_from_object"].clone())
                .unwrap_or_else(|e| panic!("no server pose ({e}): {v:#}"))
        };
        assert_eq!(s["afterUndo"]["syncState"], "saved", "{s:#}");
        assert_eq!(pose(&s["afterUndo"]["pose"]), before, "undo must restore the exact pose");
        let undone = server_pose(&s["afterUndo"]);
        assert!(
            (undone.translation - Vec3::new(before[0], before[1], before[2])).length() < 1e-4,
            "the server did not follow the undo: {undone:?} vs {before:?}"
        );
        assert_eq!(s["afterRedo"]["syncState"], "saved", "{s:#}");
        let redone = server_pose(&s["afterRedo"]);
        assert!(
            (redone.translation - Vec3::new(after[0], after[1], after[2])).length() < 1e-4,
            "the server did not follow the redo: {redone:?} vs {after:?}"
        );
        let add = &s["addEdit"];
        assert_eq!(add["state"], "done", "adding an instance from a box failed: {s:#}");
        let before_rows: Vec<&str> =
            s["rowsBefore"].as_array().expect("rows").iter().filter_map(Value::as_str).collect();
        let new_rows: Vec<&str> = s["rowsAfter"]
            .as_array()
            .expect("rows")
            .iter()
            .filter_map(Value::as_str)
            .filter(|r| !before_rows.contains(r))
            .collect();
        assert!(
            !new_rows.is_empty(),
            "no new asset in the outliner after adding an instance: {before_rows:?} -> {:?}",
            s["rowsAfter"]
        );
        // Merging two objects leaves one object where there were two.
        let merge = &s["merge"];
        assert_eq!(merge["state"], "done", "merging failed: {merge:#}");
        let merged_rows: Vec<&str> =
            merge["rowsAfter"].as_array().expect("rows").iter().filter_map(Value::as_str).collect();
        let after_add: Vec<&str> = s["rowsAfter"].as_array().expect("rows").iter().filter_map(Value::as_str).collect();
        assert_eq!(
            merged_rows.len() + 1,
            after_add.len(),
            "a merge of two objects must leave one: {after_add:?} -> {merged_rows:?}"
        );
        let merged: Vec<&str> =
            merge["objects"].as_array().expect("objects").iter().filter_map(Value::as_str).collect();
        assert!(
            merged.iter().any(|m| !merged_rows.contains(m)),
            "both merged objects are still listed: {merged_rows:?}"
        );
        let download = PathBuf::from(s["download"].as_str().expect("server download"));
        validate_and_load(&download);
        let back =
            import_scene_glb(&std::fs::read(&download).expect("read download")).expect("import the downloaded scene");
        assert!(
            new_rows.iter().all(|n| back.assets.iter().any(|a| a.id == *n)),
            "the download lacks the added asset {new_rows:?}"
        );
        let moved =
            back.assets.iter().find(|a| a.id == selected).expect("the moved asset in the download").camera_from_object;
        assert!(
            (moved.translation - saved.translation).length() < 1e-4,
            "downloaded pose {moved:?} vs saved {saved:?}"
        );
        // Deleting the added asset removed it on the server too.
        let deleted = &s["afterDelete"];
        assert_eq!(deleted["deleted"].as_str(), new_rows.first().copied(), "{s:#}");
        assert_eq!(deleted["syncState"], "saved", "{deleted:#}");
        assert!(deleted["server"].is_null(), "the server still has the deleted asset: {deleted:#}");
        assert_eq!(deleted["assetCount"].as_u64(), Some(merged_rows.len() as u64 - 1));
        // Its undo restored it on the server, as it was before the delete.
        let undone = &s["afterUndoDelete"];
        assert_eq!(undone["syncState"], "saved", "the undone delete was not saved: {undone:#}");
        assert_eq!(undone["assetCount"].as_u64(), Some(merged_rows.len() as u64), "{undone:#}");
        assert!(!undone["server"].is_null(), "the server's document lacks the restored asset: {s:#}");
        assert_eq!(undone["server"], s["beforeDelete"], "the restored asset differs from the deleted one: {s:#}");
    }

    // 3. Editing.
    assert_eq!(r["opened"]["assetCount"], 3);
    assert!(r["opened"]["fraction"].as_f64().unwrap_or(0.0) > 0.02, "{}", r["opened"]);
    let selected = r["selected"].as_str().expect("selected");
    assert!(scene.assets.iter().any(|a| a.id == selected), "selected {selected:?}");
    assert_eq!(r["outlinerSelected"], serde_json::json!([selected]), "the outliner does not highlight the selection");
    let before = pose(&r["poseBefore"]);
    let original = scene.assets.iter().find(|a| a.id == selected).expect("asset").camera_from_object;
    assert!((before[0] - original.translation.x).abs() < 1e-6 && (before[2] - original.translation.z).abs() < 1e-6);
    let after = pose(&r["poseAfterDrag"]);
    let dx = after[0] - before[0];
    assert!(dx > 0.005, "a 60 px drag to the right along x should move the asset right: dx = {dx} m");
    for k in 1..8 {
        assert!(
            (after[k] - before[k]).abs() < 1e-5,
            "component {k} changed in a move along x: {before:?} -> {after:?}"
        );
    }
    assert_eq!(pose(&r["poseAfterUndo"]), before, "undo must restore the exact pose");
    assert_eq!(pose(&r["poseAfterRedo"]), after, "redo must re-apply the move");
    assert_eq!(r["modeAfterE"], "rotate");
    assert_eq!(r["countAfterDelete"], 2);
    assert_eq!(r["countAfterUndoDelete"], 3);

    // 4. Downloads.
    assert_eq!(r["downloadName"], "scene.glb");
    let downloaded = PathBuf::from(r["download"].as_str().expect("download path"));
    let three = validate_and_load(&downloaded);
    assert!(three["meshCount"].as_u64().unwrap_or(0) >= 3, "{three:#}");
    let back = import_scene_glb(&std::fs::read(&downloaded).expect("read download")).expect("import downloaded GLB");
    assert_eq!(back.assets.len(), 3);
    let moved =
        back.assets.iter().find(|a| a.id == selected).expect("selected asset in the download").camera_from_object;
    assert!(
        (moved.translation.x - after[0]).abs() < 1e-5 && (moved.translation.y - after[1]).abs() < 1e-5,
        "downloaded pose {moved:?} vs edited {after:?}"
    );
    let untouched = back.assets.iter().find(|a| a.id != selected).expect("other asset");
    let orig = scene.assets.iter().find(|a| a.id == untouched.id).expect("orig");
    assert!((untouched.camera_from_object.translation - orig.camera_from_object.translation).length() < 1e-5);
    assert_eq!(r["assetDownloadName"], format!("{selected}.glb"));
    let asset_path = PathBuf::from(r["assetDownload"].as_str().expect("asset download"));
    validate_and_load(&asset_path);

    // 5. Cancel.
    assert_eq!(r["afterCancel"]["state"], "cancelled", "{:#}", r["afterCancel"]);
    assert!(r["afterCancel"]["message"].as_str().unwrap_or("").contains("cancel"), "{:#}", r["afterCancel"]);
}
