//! Settle in the page end to end (issue 16.5): the real server (`zeroscene serve`, embedded
//! pipeline) and headless Chromium with WebGPU on SwiftShader, driven by
//! `tests/browser/settle_flow.mjs`.
//!
//! The YCB-Video frame is uploaded through the page. The outliner shows what each foreground
//! object rests on, as the document's physics section says. One supported object is lifted with
//! the gizmo (saved with `PATCH`), then "Settle selected": the correction runs in the page (core
//! physics in wasm; its time is printed and must stay under [`MAX_SETTLE_MS`]), the page's
//! numbers for the object are within the thresholds (penetration <= 2 mm, floating gap
//! <= 5 mm; before, the lift shows as a gap), the panel shows them, the edit job
//! (`POST /api/scenes/{id}/settle`) finishes and the server's document agrees: the same support,
//! the thresholds, the pose within 2 mm of the page's. Revert puts the lifted pose back.
//!
//! Requires what `browser_app.rs` requires: `ZEROSCENE_BIN`, `ZEROSCENE_WEB_DIR` (or
//! target/web), `npm ci` in tests/browser, Chromium, the eval data.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test code: a failed expectation is the failure report

use std::time::Instant;

use serde_json::Value;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_tests::{run_browser_flow, workspace_root, ycbv_upload_args, AppServer};

const MAX_PENETRATION_MM: f64 = 2.0;
const MAX_GAP_MM: f64 = 5.0;
/// The in-page correction of one object of the YCB-Video scene (SwiftShader machine, debug wasm).
const MAX_SETTLE_MS: f64 = 1000.0;

fn similarity(v: &Value) -> Similarity {
    serde_json::from_value(v.clone()).unwrap_or_else(|e| panic!("not a Similarity ({e}): {v}"))
}

fn mm(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("no {key} in {v}"))
}

fn panel_mm(v: &Value, key: &str) -> f64 {
    v[key].as_str().and_then(|s| s.parse().ok()).unwrap_or_else(|| panic!("panel cell {key}: {v}"))
}

#[test]
fn settle_in_the_page_rests_the_lifted_object_and_the_server_agrees() {
    let out_dir = workspace_root().join("target/browser-settle");
    std::fs::create_dir_all(&out_dir).expect("mkdir target/browser-settle");
    let server = AppServer::start("settle-e2e").unwrap_or_else(|e| panic!("{e}"));
    let args = ycbv_upload_args().unwrap_or_else(|e| panic!("{e}"));
    let started = Instant::now();
    let (exited_ok, r) =
        run_browser_flow("settle_flow.mjs", &server.url, &out_dir, &args).unwrap_or_else(|e| panic!("{e}"));
    eprintln!(
        "settle_flow ({:.1} s): object {}, settle {:#}",
        started.elapsed().as_secs_f32(),
        r["object"],
        r["settle"]
    );
    assert!(exited_ok && r.get("error").is_none(), "settle_flow.mjs failed: {r:#}");
    let object = r["object"].as_str().unwrap();

    // The outliner shows the document's supports.
    let shown = &r["restsOnShown"];
    for o in r["physicsBefore"]["objects"].as_array().unwrap() {
        let row = &shown[o["id"].as_str().unwrap()];
        match o["rests_on"].as_str() {
            Some(s) => {
                assert_eq!(row["support"], s, "outliner row of {}: {row}", o["id"]);
                assert!(row["text"].as_str().unwrap().starts_with("rests on "), "{row}");
                assert_eq!(row["select"], s, "{row}");
            }
            None => assert_eq!(row["text"], "free", "{row}"),
        }
    }

    // The in-page correction.
    let s = &r["settle"];
    assert_eq!(s["state"], "done", "{s:#}");
    let ms = s["ms"].as_f64().unwrap();
    eprintln!("in-page settle: {ms:.1} ms; click to saved and reloaded: {} ms", r["settleWallMs"]);
    assert!(ms < MAX_SETTLE_MS, "the in-page settle took {ms} ms");
    let (before, after, on_server) = (&s["before"], &s["after"], &s["server"]);
    assert!(mm(before, "gap_mm") > MAX_GAP_MM, "the lift did not leave a gap to settle: {before}");
    assert!(mm(after, "penetration_mm") <= MAX_PENETRATION_MM, "{after}");
    assert!(mm(after, "gap_mm") <= MAX_GAP_MM, "{after}");
    assert!(s["moved"].as_array().unwrap().iter().any(|m| m == object), "{s:#}");
    let p = &s["panel"];
    assert!((panel_mm(p, "afterPenetration") - mm(after, "penetration_mm")).abs() < 0.051, "{p}");
    assert!((panel_mm(p, "afterGap") - mm(after, "gap_mm")).abs() < 0.051, "{p}");
    assert!((panel_mm(p, "beforeGap") - mm(before, "gap_mm")).abs() < 0.051, "{p}");

    // The server's document after the job agrees.
    assert!(mm(on_server, "penetration_mm") <= MAX_PENETRATION_MM, "{on_server}");
    assert!(mm(on_server, "gap_mm") <= MAX_GAP_MM, "{on_server}");
    assert!((panel_mm(p, "serverGap") - mm(on_server, "gap_mm")).abs() < 0.051, "{p}");
    let physics = &r["physicsAfter"];
    assert_eq!(physics["settled"], true);
    let o = physics["objects"].as_array().unwrap().iter().find(|o| o["id"] == object).unwrap();
    assert_eq!(
        o["rests_on"],
        r["physicsBefore"]["objects"].as_array().unwrap().iter().find(|o| o["id"] == object).unwrap()["rests_on"]
    );
    assert_eq!(r["restsOnAfter"][object]["support"], o["rests_on"], "the outliner after the settle");
    assert!(o["after"]["support_penetration_m"].as_f64().unwrap() * 1e3 <= MAX_PENETRATION_MM, "{o}");
    assert!(o["after"]["max_pair_penetration_m"].as_f64().unwrap() * 1e3 <= MAX_PENETRATION_MM, "{o}");
    assert!(o["after"]["floating_gap_m"].as_f64().unwrap() * 1e3 <= MAX_GAP_MM, "{o}");
    let page_pose =
        s["result"].as_array().unwrap().iter().find(|x| x["id"] == object).expect("the page's settled pose");
    let page_pose = similarity(&page_pose["camera_from_object"]);
    let server_pose = similarity(&r["poseSettledServer"]);
    let lifted = similarity(&r["poseLiftedServer"]);
    let d = (page_pose.translation - server_pose.translation).length();
    eprintln!(
        "lifted {:.1} mm from the server's pose; page vs server settled pose: {:.2} mm",
        (lifted.translation - similarity(&r["poseServer"]).translation).length() * 1e3,
        d * 1e3
    );
    assert!(d < 0.002, "the page settled {object} {d} m away from the server");

    // Revert.
    assert_eq!(r["revert"]["state"], "reverted", "{:#}", r["revert"]);
    let reverted = similarity(&r["poseReverted"]);
    assert!(
        (reverted.translation - lifted.translation).length() < 1e-5,
        "the revert did not bring back the lifted pose"
    );
}
