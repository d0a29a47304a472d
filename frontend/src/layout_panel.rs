//! The layout panel (issue 7.4): optimise the selected asset or all foreground assets on the GPU
//! in the page ([`crate::gpu_layout`]), with the poses moving in the viewport and the loss curve
//! drawn live; stop; the result is saved with `PATCH /api/scenes/{id}/objects/{object}`
//! `{"camera_from_object": ...}` and recorded as an undoable edit. Without WebGPU the panel says
//! so (the server's result stays shown).
//!
//! Page state for tests, on `<body>`: `data-layout-state` =
//! `idle|loading|running|saving|saved|failed|no-webgpu`, `data-layout-error`,
//! `data-layout-iterations` (done/total per epoch), `data-layout-first-loss` and
//! `data-layout-last-loss` (sum over the assets: first snapshot and final result),
//! `data-layout-snapshots` (snapshots drawn), `data-layout-stopped` (`1` when stopped early),
//! `data-layout-result` (JSON: `[{id, camera_from_object, loss, iterations}]`),
//! `data-layout-curve` (JSON `[[iterations, loss], ...]` of the snapshots), `data-layout-start-2d`
//! (the first iteration with the 2D term: the loss jumps there as the term is added),
//! `data-layout-saved` (assets saved), `data-layout-longest-chunk-ms`.
//!
//! Page modes `?selftest=layout` and `?bench=layout`: [`crate::layout_modes`].

use std::cell::{Cell, RefCell};
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use leptos::prelude::*;
use wasm_bindgen::JsCast;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::scene::AssetKind;

use crate::api;
use crate::dom;
use crate::gpu_layout::{self, ScenePoints, Schedule, Start};
use crate::viewport::{self, SceneInfo};

/// What the panel shows.
#[derive(Debug, Clone, PartialEq, Default)]
struct RunState {
    /// See the module docs (`data-layout-state`).
    state: String,
    message: String,
    /// (iterations done, summed loss) per snapshot.
    curve: Vec<(usize, f32)>,
    total: usize,
}

fn set_state(set: WriteSignal<RunState>, state: &str, message: &str) {
    dom::set_body_attribute("data-layout-state", state);
    if state == "failed" || state == "no-webgpu" {
        dom::set_body_attribute("data-layout-error", message);
        dom::log(&format!("layout: {message}"));
    }
    set.update(|s| {
        s.state = state.to_owned();
        s.message = message.to_owned();
    });
}

thread_local! {
    /// The last `points.ply` fetched: (scene id, points).
    static POINTS: RefCell<Option<(String, Rc<ScenePoints>)>> = const { RefCell::new(None) };
}

async fn scene_points(scene: &str) -> Result<Rc<ScenePoints>, String> {
    if let Some(p) = POINTS.with(|p| p.borrow().as_ref().filter(|(id, _)| id == scene).map(|(_, p)| p.clone())) {
        return Ok(p);
    }
    let bytes = api::get_bytes(&format!("/scenes/{scene}/assets/points.ply"))
        .await
        .map_err(|e| format!("fetching the scene's points: {e}"))?;
    let parsed = Rc::new(gpu_layout::parse_points_ply(&bytes)?);
    POINTS.with(|p| *p.borrow_mut() = Some((scene.to_owned(), parsed.clone())));
    Ok(parsed)
}

/// `PATCH /api/scenes/{id}/objects/{object}` with the pose.
async fn save_pose(scene: &str, object: &str, pose: &Similarity) -> Result<(), String> {
    api::patch_object_pose(scene, object, pose).await.map(|_| ()).map_err(|e| e.to_string())
}

fn pose_json(p: &Similarity) -> serde_json::Value {
    serde_json::to_value(p).unwrap_or(serde_json::Value::Null)
}

async fn run(
    scene: Option<String>,
    ids: Vec<String>,
    schedule: Schedule,
    start: Start,
    stop: Arc<AtomicBool>,
    set: WriteSignal<RunState>,
) {
    for k in [
        "data-layout-error",
        "data-layout-result",
        "data-layout-stopped",
        "data-layout-saved",
        "data-layout-first-loss",
        "data-layout-last-loss",
    ] {
        dom::set_body_attribute(k, "");
    }
    set.update(|s| s.curve.clear());
    // Phase times on the page clock (performance.now(), ms), to place slow frames.
    let mut phases = vec![("clicked", gpu_layout::now_ms())];
    set_state(set, "loading", "fetching the scene's points");
    let Some((device, queue)) = viewport::gpu() else {
        return set_state(set, "no-webgpu", "WebGPU is not available in this browser, so the layout cannot run in the page; the server's result is shown.");
    };
    let Some(scene_id) = scene else {
        return set_state(
            set,
            "failed",
            "this scene is not on the server (open it from an upload to optimise and save)",
        );
    };
    let points = match scene_points(&scene_id).await {
        Ok(p) => p,
        Err(e) => return set_state(set, "failed", &e),
    };
    phases.push(("points", gpu_layout::now_ms()));
    // Let a frame through between the CPU steps (parsing the points, filtering and sampling),
    // so that none of them adds to another in one long frame.
    gpu_layout::next_frame().await;
    let Some(scene) = viewport::current_scene() else { return set_state(set, "failed", "no scene is loaded") };
    let Some(camera) = scene.camera else { return set_state(set, "failed", "the scene has no camera") };
    let config = schedule.config(start);
    let targets = match gpu_layout::build_targets(&scene, &points, &ids, &config, start) {
        Ok(t) => t,
        Err(e) => return set_state(set, "failed", &e),
    };
    phases.push(("targets", gpu_layout::now_ms()));
    gpu_layout::next_frame().await;
    set.update(|s| s.total = config.iterations_per_epoch);
    set_state(
        set,
        "running",
        &format!(
            "optimising {} asset(s): {} epoch(s) × {} iterations on the GPU",
            targets.len(),
            config.epochs,
            config.iterations_per_epoch
        ),
    );
    let snapshots = Cell::new(0usize);
    let curve = RefCell::new(Vec::<(usize, f32)>::new());
    dom::set_body_attribute("data-layout-start-2d", &config.start_2d_iteration.to_string());
    let on_snapshot = |done: usize, total: usize, live: &[(String, Similarity, f32)]| {
        for (id, pose, _) in live {
            if let Err(e) = viewport::set_asset_pose(id, *pose, None) {
                dom::log(&format!("layout preview: {e}"));
            }
        }
        let loss: f32 = live.iter().map(|(_, _, l)| l).sum();
        if snapshots.get() == 0 {
            dom::set_body_attribute("data-layout-first-loss", &loss.to_string());
        }
        snapshots.set(snapshots.get() + 1);
        dom::set_body_attribute("data-layout-snapshots", &snapshots.get().to_string());
        dom::set_body_attribute("data-layout-iterations", &format!("{done}/{total}"));
        curve.borrow_mut().push((done, loss));
        set.update(|s| s.curve.push((done, loss)));
    };
    let result =
        gpu_layout::optimise(&device, &queue, &targets, &points, camera, &config, start, stop.clone(), on_snapshot)
            .await;
    let (outcomes, longest) = match result {
        Ok(r) => r,
        Err(e) => {
            for t in &targets {
                let _ = viewport::set_asset_pose(&t.id, t.pose0, None);
            }
            return set_state(set, "failed", &e);
        }
    };
    phases.push(("optimised", gpu_layout::now_ms()));
    let phase_json: serde_json::Map<String, serde_json::Value> =
        phases.iter().map(|(k, t)| ((*k).to_owned(), serde_json::json!(t.round()))).collect();
    dom::set_body_attribute("data-layout-phases", &serde_json::Value::Object(phase_json).to_string());
    dom::set_body_attribute("data-layout-longest-chunk-ms", &format!("{longest:.1}"));
    dom::set_body_attribute("data-layout-curve", &serde_json::to_string(&*curve.borrow()).unwrap_or_default());
    let stopped = outcomes.iter().any(|o| o.cancelled);
    dom::set_body_attribute("data-layout-stopped", if stopped { "1" } else { "0" });
    let total_loss: f32 = outcomes.iter().map(|o| o.loss).sum();
    dom::set_body_attribute("data-layout-last-loss", &total_loss.to_string());
    let record: Vec<serde_json::Value> = outcomes
        .iter()
        .map(|o| serde_json::json!({"id": o.id, "camera_from_object": pose_json(&o.camera_from_object), "loss": o.loss, "iterations": o.iterations}))
        .collect();
    dom::set_body_attribute("data-layout-result", &serde_json::Value::Array(record).to_string());
    for (o, t) in outcomes.iter().zip(&targets) {
        if let Err(e) = viewport::set_asset_pose(&o.id, o.camera_from_object, Some(t.pose0)) {
            dom::log(&format!("layout result: {e}"));
        }
    }
    set_state(set, "saving", "saving the poses on the server");
    let mut saved = 0;
    for o in &outcomes {
        if let Err(e) = save_pose(&scene_id, &o.id, &o.camera_from_object).await {
            return set_state(set, "failed", &format!("the poses were optimised but saving {} failed: {e}", o.id));
        }
        saved += 1;
        dom::set_body_attribute("data-layout-saved", &saved.to_string());
    }
    let how = if stopped { "stopped early" } else { "done" };
    set_state(set, "saved", &format!("{how}: loss {total_loss:.3e}, {saved} pose(s) saved"));
}

/// An SVG polyline of the loss (log scale) against the iteration.
fn curve_points(curve: &[(usize, f32)], total: usize) -> String {
    let logs: Vec<f32> = curve.iter().map(|(_, l)| l.max(1e-12).log10()).collect();
    let (lo, hi) = logs.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let span = (hi - lo).max(1e-3);
    curve
        .iter()
        .zip(&logs)
        .map(|((it, _), lg)| {
            format!("{:.1},{:.1}", 200.0 * *it as f32 / total.max(1) as f32, 4.0 + 72.0 * (hi - lg) / span)
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The panel: scope (selected / all), schedule, start, run/stop, live loss curve.
#[component]
pub fn LayoutPanel(
    /// The viewport's scene state.
    info: ReadSignal<Option<SceneInfo>>,
    /// The server's scene id (`None` for a GLB opened from disk).
    scene_id: Signal<Option<String>>,
) -> impl IntoView {
    let (run_state, set_run) = signal(RunState { state: "idle".to_owned(), ..Default::default() });
    let (schedule, set_schedule) = signal(Schedule::Paper);
    let (start, set_start) = signal(Start::Restarts);
    let stop = Arc::new(AtomicBool::new(false));
    dom::set_body_attribute("data-layout-state", "idle");
    let running = move || matches!(run_state.get().state.as_str(), "loading" | "running" | "saving");
    let selected_fg = move || {
        info.get().and_then(|i| {
            i.selected.clone().filter(|id| i.assets.iter().any(|a| &a.id == id && a.kind == "foreground"))
        })
    };
    let go = {
        let stop = stop.clone();
        move |all: bool| {
            let Some(i) = info.get_untracked() else { return };
            let ids: Vec<String> = if all {
                viewport::current_scene()
                    .map(|s| {
                        s.assets
                            .iter()
                            .filter(|a| a.kind == AssetKind::Foreground && a.label.is_some())
                            .map(|a| a.id.clone())
                            .collect()
                    })
                    .unwrap_or_default()
            } else {
                i.selected.into_iter().collect()
            };
            if ids.is_empty() {
                set_state(set_run, "failed", "no foreground asset to optimise");
                return;
            }
            stop.store(false, Ordering::Relaxed);
            wasm_bindgen_futures::spawn_local(run(
                scene_id.get_untracked(),
                ids,
                schedule.get_untracked(),
                start.get_untracked(),
                stop.clone(),
                set_run,
            ));
        }
    };
    let go_sel = go.clone();
    let stop_flag = stop;
    view! {
        <Show when=move || info.get().is_some()>
            <section class="section" id="layout-panel">
                <h2>"Layout (GPU in the page)"</h2>
                <div class="row">
                    <label>"Schedule "
                        <select id="layout-schedule" on:change=move |e| {
                            let v = e.target().and_then(|t| t.dyn_into::<web_sys::HtmlSelectElement>().ok()).map(|s| s.value()).unwrap_or_default();
                            if let Some(s) = Schedule::parse(&v) { set_schedule.set(s) }
                        }>
                            {Schedule::ALL.into_iter().map(|s| view! { <option value=s.key() selected=move || schedule.get() == s>{s.label()}</option> }).collect_view()}
                        </select>
                    </label>
                </div>
                <div class="row">
                    <label>"Start "
                        <select id="layout-start" on:change=move |e| {
                            let v = e.target().and_then(|t| t.dyn_into::<web_sys::HtmlSelectElement>().ok()).map(|s| s.value()).unwrap_or_default();
                            set_start.set(if v == "current" { Start::CurrentPose } else { Start::Restarts });
                        }>
                            <option value="restarts" selected=move || start.get() == Start::Restarts>"paper restarts"</option>
                            <option value="current" selected=move || start.get() == Start::CurrentPose>"from the current pose"</option>
                        </select>
                    </label>
                </div>
                <div class="row">
                    <button type="button" id="layout-run-selected" disabled=move || running() || selected_fg().is_none() on:click={ let g = go_sel.clone(); move |_| g(false) }>"Optimise selected"</button>
                    <button type="button" id="layout-run-all" disabled=running on:click={ let g = go.clone(); move |_| g(true) }>"Optimise all"</button>
                    <button type="button" id="layout-stop" disabled=move || !running() on:click={ let stop = stop_flag.clone(); move |_| stop.store(true, Ordering::Relaxed) }>"Stop"</button>
                </div>
                <p class="hint" id="layout-message">{move || run_state.get().message}</p>
                <Show when=move || !run_state.get().curve.is_empty()>
                    <svg id="layout-curve" viewBox="0 0 200 80" width="100%" height="80" preserveAspectRatio="none">
                        <rect x="0" y="0" width="200" height="80" fill="none" stroke="#444"></rect>
                        <polyline fill="none" stroke="#f0c040" stroke-width="1.5"
                            points=move || { let s = run_state.get(); curve_points(&s.curve, s.total) }></polyline>
                    </svg>
                    <p class="hint">"loss (log scale) against iterations; last "
                        <span id="layout-loss">{move || run_state.get().curve.last().map(|(_, l)| format!("{l:.3e}")).unwrap_or_default()}</span>
                    </p>
                </Show>
            </section>
        </Show>
    }
}
