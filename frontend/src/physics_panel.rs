//! The physics panel (issue 16.5) and the scene document's physics section in the page.
//!
//! **Settle** rests the selected object (all foreground objects when none is selected) on its
//! support without interpenetrating its neighbours: the correction runs in the page first
//! (`zeroscene_core::physics::settle_with` compiled to wasm, on the scene document's meshes with
//! the poses the viewport shows), the objects that changed are animated from their old to their
//! new poses (0.6 s), cut meshes are swapped in, and the objects of each pair that overlapped
//! by more than [`PAIR_THRESHOLD_M`] are tinted red before and green after (red when still
//! overlapping). Then the same request (objects and supports) is persisted with
//! `POST /api/scenes/{id}/settle`; when that edit job is done the scene and its document are
//! reloaded from the server, so `scene.glb` and the page agree. **Revert** posts
//! `.../edits/{edit}/revert`. The panel lists the pairs with their overlap in mm and the
//! before / after numbers (deepest penetration into a support or a neighbour, widest floating
//! gap of a supported object) of the objects settled, in the page and on the server.
//!
//! The outliner's "rests on" ([`physics`]): each foreground object's support from the
//! document's physics section, editable; a change settles that object with the user's support
//! ([`start_settle`] with `supports: {object: support or null}`).
//!
//! Page state for tests, on `<body>`: `data-settle-state` =
//! `idle|running|animating|saving|done|failed|reverting|reverted`, `data-settle-error`,
//! `data-settle-ms` (the in-page correction's time), `data-settle-before`, `data-settle-after`
//! (page) and `data-settle-server` (the server's document after the job), each JSON
//! `{"penetration_mm", "gap_mm"}`; `data-settle-moved` (JSON ids the page changed),
//! `data-settle-result` (JSON `[{id, camera_from_object}]`: the page's settled poses),
//! `data-settle-pairs` (JSON `[{a, b, before_mm, after_mm}]`), `data-settle-edit`,
//! `data-settle-count` (settles persisted), `data-physics-objects` (objects in the document's
//! physics section).

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;

use leptos::prelude::*;
use zeroscene_api::edits::SettleRequest;
use zeroscene_api::pipeline::{PhysicsDoc, SceneDocument};
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::physics::{settle_with, Provenance, SettleConfig, SettleReport};
use zeroscene_core::scene::{Asset, AssetKind, Scene};

use crate::api;
use crate::dom;
use crate::edits::{self, EditProgress, EditRequest};
use crate::viewport::{self, SceneInfo};

/// Pairs overlapping by more than this are highlighted (metres).
pub const PAIR_THRESHOLD_M: f32 = 0.002;
/// Length of the animation into the settled poses (ms).
const ANIMATION_MS: f64 = 600.0;
const RED: [f32; 3] = [1.0, 0.1, 0.08];
const GREEN: [f32; 3] = [0.1, 0.9, 0.25];

/// Deepest penetration and widest gap of a set of objects (metres).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Numbers {
    pub penetration_m: f32,
    pub gap_m: f32,
}

impl Numbers {
    fn json(&self) -> String {
        serde_json::json!({"penetration_mm": self.penetration_m * 1e3, "gap_mm": self.gap_m * 1e3}).to_string()
    }
}

/// One overlapping pair (metres).
#[derive(Debug, Clone, PartialEq)]
pub struct PairRow {
    pub a: String,
    pub b: String,
    pub before_m: f32,
    pub after_m: f32,
}

/// What the panel shows of the last settle.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SettleView {
    /// See the module docs (`data-settle-state`).
    pub state: String,
    pub message: String,
    pub before: Option<Numbers>,
    pub after: Option<Numbers>,
    pub server: Option<Numbers>,
    pub pairs: Vec<PairRow>,
    /// The persisted settle edit (for Revert).
    pub edit: Option<String>,
    /// The objects in scope (`None`: all).
    pub objects: Option<Vec<String>>,
}

impl SettleView {
    fn busy(&self) -> bool {
        matches!(self.state.as_str(), "running" | "animating" | "saving" | "reverting")
    }
}

thread_local! {
    /// The server document of the scene shown: (scene id, document).
    static DOC: RefCell<Option<(String, Rc<SceneDocument>)>> = const { RefCell::new(None) };
    static PHYSICS: RefCell<Option<RwSignal<Option<PhysicsDoc>>>> = const { RefCell::new(None) };
    static VIEW: RefCell<Option<RwSignal<SettleView>>> = const { RefCell::new(None) };
    static PROGRESS: RefCell<Option<RwSignal<EditProgress>>> = const { RefCell::new(None) };
    static PERSISTED: std::cell::Cell<u32> = const { std::cell::Cell::new(0) };
}

/// Registers the page's signals: the document's physics section (read by the outliner), the
/// panel's state and the edit-job progress (settle edits show there too).
pub fn install(physics: RwSignal<Option<PhysicsDoc>>, view: RwSignal<SettleView>, progress: RwSignal<EditProgress>) {
    PHYSICS.with(|p| *p.borrow_mut() = Some(physics));
    VIEW.with(|v| *v.borrow_mut() = Some(view));
    PROGRESS.with(|p| *p.borrow_mut() = Some(progress));
    edits::on_reload(|id| Box::pin(async move { refresh_document(&id).await }));
    dom::set_body_attribute("data-settle-state", "idle");
}

fn set_physics(p: Option<PhysicsDoc>) {
    dom::set_body_attribute("data-physics-objects", &p.as_ref().map_or(0, |p| p.objects.len()).to_string());
    if let Some(s) = PHYSICS.with(|s| *s.borrow()) {
        let _ = s.try_set(p);
    }
}

/// Forgets the document (a new upload, or a GLB opened from disk).
pub fn clear_document() {
    DOC.with(|d| *d.borrow_mut() = None);
    set_physics(None);
    update_view(|v| *v = SettleView { state: "idle".to_owned(), ..Default::default() });
}

/// Fetches the scene's document (`GET /api/scenes/{id}`) for its physics section, meshes and
/// instances (after a load or a server-side edit).
pub async fn refresh_document(id: &str) {
    match api::get_scene(id).await {
        Ok(status) => {
            let doc = status.document;
            set_physics(doc.as_ref().and_then(|d| d.physics.clone()));
            DOC.with(|d| *d.borrow_mut() = doc.map(|doc| (id.to_owned(), Rc::new(doc))));
        }
        Err(e) => dom::log(&format!("fetching the scene document: {e}")),
    }
}

fn document(id: Option<&str>) -> Option<Rc<SceneDocument>> {
    DOC.with(|d| d.borrow().as_ref().filter(|(s, _)| Some(s.as_str()) == id).map(|(_, doc)| doc.clone()))
}

fn update_view(f: impl FnOnce(&mut SettleView)) {
    let Some(s) = VIEW.with(|s| *s.borrow()) else { return };
    let _ = s.try_update(f);
    let Some(v) = s.try_get_untracked() else { return };
    dom::set_body_attribute("data-settle-state", &v.state);
    dom::set_body_attribute("data-settle-error", if v.state == "failed" { v.message.as_str() } else { "" });
    let numbers = |n: Option<Numbers>| n.map(|n| n.json()).unwrap_or_default();
    dom::set_body_attribute("data-settle-before", &numbers(v.before));
    dom::set_body_attribute("data-settle-after", &numbers(v.after));
    dom::set_body_attribute("data-settle-server", &numbers(v.server));
    dom::set_body_attribute("data-settle-edit", v.edit.as_deref().unwrap_or(""));
    let pairs: Vec<serde_json::Value> = v
        .pairs
        .iter()
        .map(|p| serde_json::json!({"a": p.a, "b": p.b, "before_mm": p.before_m * 1e3, "after_mm": p.after_m * 1e3}))
        .collect();
    dom::set_body_attribute("data-settle-pairs", &serde_json::Value::Array(pairs).to_string());
}

fn busy() -> bool {
    VIEW.with(|s| s.borrow().and_then(|s| s.try_get_untracked())).is_some_and(|v| v.busy())
        || PROGRESS.with(|p| p.borrow().and_then(|p| p.try_get_untracked())).is_some_and(|p| p.busy())
}

/// Where a body's mesh came from, as the server decides it (`provenance_of` of the backend's
/// physics stage): relief meshes are generated (they may be cut), everything else a model.
fn provenance_of(doc: Option<&SceneDocument>, asset: &Asset) -> Provenance {
    match doc.and_then(|d| d.instances.iter().find(|i| i.object == asset.id)) {
        Some(i) if i.mesh == "core:relief" => Provenance::Generated,
        _ => Provenance::Model,
    }
}

/// The scene to settle: the document's assets (their meshes) with the poses the viewport shows;
/// assets the viewport no longer has (deleted) are left out. Without a document (a GLB opened
/// from disk), the viewport's scene.
fn page_scene(doc: Option<&SceneDocument>) -> Option<Scene> {
    let shown = viewport::current_scene()?;
    let Some(doc) = doc else { return Some(shown) };
    let mut scene = doc.scene.clone();
    scene.assets.retain(|a| shown.assets.iter().any(|s| s.id == a.id));
    for a in &mut scene.assets {
        if let Some(s) = shown.assets.iter().find(|s| s.id == a.id) {
            a.camera_from_object = s.camera_from_object;
        }
    }
    if scene.camera.is_none() {
        scene.camera = shown.camera;
    }
    Some(scene)
}

/// The deepest penetration (into the support or a neighbour) and the widest gap of a supported
/// object, over the bodies in `scope` (all when `None`), before (`after = false`) or after.
fn numbers_of(report: &SettleReport, scope: Option<&[String]>, after: bool) -> Numbers {
    let mut n = Numbers::default();
    for b in report.bodies.iter().filter(|b| scope.is_none_or(|s| s.contains(&b.id))) {
        let c = if after { &b.after } else { &b.before };
        n.penetration_m = n.penetration_m.max(c.support_penetration_m).max(c.max_pair_penetration_m);
        if b.rests_on.is_some() {
            n.gap_m = n.gap_m.max(c.floating_gap_m);
        }
    }
    n
}

/// The same numbers from the document's physics section (`after` of each object).
fn numbers_of_doc(p: &PhysicsDoc, scope: Option<&[String]>) -> Numbers {
    let mut n = Numbers::default();
    for o in p.objects.iter().filter(|o| scope.is_none_or(|s| s.contains(&o.id))) {
        n.penetration_m = n.penetration_m.max(o.after.support_penetration_m).max(o.after.max_pair_penetration_m);
        if o.rests_on.is_some() {
            n.gap_m = n.gap_m.max(o.after.floating_gap_m);
        }
    }
    n
}

fn lerp_pose(a: &Similarity, b: &Similarity, t: f32) -> Similarity {
    Similarity::new(
        a.rotation.slerp(b.rotation, t),
        a.translation.lerp(b.translation, t),
        a.scale + (b.scale - a.scale) * t,
    )
}

/// Settles `objects` (all when `None`) with the user's `supports` in the page, animates the
/// result, then persists it on the server (see the module docs). Ignored while a settle or an
/// edit job runs.
pub fn start_settle(objects: Option<Vec<String>>, supports: BTreeMap<String, Option<String>>) {
    if busy() {
        return;
    }
    update_view(|v| {
        v.state = "running".to_owned();
        v.message = "settling in the page…".to_owned();
    });
    wasm_bindgen_futures::spawn_local(run_settle(objects, supports));
}

async fn run_settle(objects: Option<Vec<String>>, supports: BTreeMap<String, Option<String>>) {
    let fail = |message: String| {
        dom::log(&format!("settle: {message}"));
        update_view(|v| {
            v.state = "failed".to_owned();
            v.message = message;
        });
    };
    // The server settles what it has: the viewport's moves must be saved first.
    edits::wait_saved().await;
    let scene_id = edits::server_scene();
    if let Some(id) = scene_id.as_deref() {
        if document(Some(id)).is_none() {
            refresh_document(id).await;
        }
    }
    let doc = document(scene_id.as_deref());
    let Some(mut scene) = page_scene(doc.as_deref()) else { return fail("no scene is loaded".to_owned()) };
    let before = scene.clone();
    let provenance = |a: &Asset| provenance_of(doc.as_deref(), a);
    let overrides: Vec<(String, Option<String>)> = supports.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    let t0 = dom::now_ms();
    // As the server's settle edit: no input-view gate (the user may have moved objects away from
    // their photo pose and asks for them to be settled).
    let config = SettleConfig { view_gate_iou: 0.0, ..SettleConfig::default() };
    let report = settle_with(&mut scene, &provenance, objects.as_deref(), &overrides, &config);
    let ms = dom::now_ms() - t0;
    dom::set_body_attribute("data-settle-ms", &format!("{ms:.1}"));
    let pairs: Vec<PairRow> = report
        .pairs
        .iter()
        .filter(|p| p.before_m > PAIR_THRESHOLD_M || p.after_m > PAIR_THRESHOLD_M)
        .map(|p| PairRow { a: p.a.clone(), b: p.b.clone(), before_m: p.before_m, after_m: p.after_m })
        .collect();
    let moved: Vec<(String, Similarity, Similarity)> = before
        .assets
        .iter()
        .zip(&scene.assets)
        .filter(|(b, a)| b.kind == AssetKind::Foreground && b.camera_from_object != a.camera_from_object)
        .map(|(b, a)| (a.id.clone(), b.camera_from_object, a.camera_from_object))
        .collect();
    let cut: Vec<&Asset> =
        scene.assets.iter().filter(|a| report.bodies.iter().any(|b| b.cut && b.id == a.id)).collect();
    let ids: Vec<&String> = moved.iter().map(|(id, _, _)| id).collect();
    dom::set_body_attribute("data-settle-moved", &serde_json::to_string(&ids).unwrap_or_default());
    let poses: Vec<serde_json::Value> =
        moved.iter().map(|(id, _, to)| serde_json::json!({"id": id, "camera_from_object": to})).collect();
    dom::set_body_attribute("data-settle-result", &serde_json::Value::Array(poses).to_string());
    let (nb, na) = (numbers_of(&report, objects.as_deref(), false), numbers_of(&report, objects.as_deref(), true));
    update_view(|v| {
        v.state = "animating".to_owned();
        v.message = format!("settled in the page in {ms:.0} ms: {} object(s) moved, {} cut", moved.len(), cut.len());
        v.before = Some(nb);
        v.after = Some(na);
        v.server = None;
        v.pairs = pairs.clone();
        v.edit = None;
        v.objects = objects.clone();
    });
    // Before: both objects of each overlapping pair in red.
    let red: Vec<(String, [f32; 3])> = pairs
        .iter()
        .filter(|p| p.before_m > PAIR_THRESHOLD_M)
        .flat_map(|p| [(p.a.clone(), RED), (p.b.clone(), RED)])
        .collect();
    viewport::set_tints(&red);
    if !red.is_empty() {
        dom::sleep_ms(400).await;
    }
    let start = dom::now_ms();
    loop {
        let t = ((dom::now_ms() - start) / ANIMATION_MS).clamp(0.0, 1.0) as f32;
        let eased = t * t * (3.0 - 2.0 * t);
        for (id, from, to) in &moved {
            if let Err(e) = viewport::set_asset_pose(id, lerp_pose(from, to, eased), None) {
                dom::log(&format!("settle animation: {e}"));
            }
        }
        if t >= 1.0 {
            break;
        }
        dom::next_frame().await;
    }
    for (id, _, to) in &moved {
        let _ = viewport::set_asset_pose(id, *to, None);
    }
    for a in &cut {
        if let Err(e) = viewport::set_asset_mesh(&a.id, a.mesh.clone()) {
            dom::log(&format!("settle: the cut mesh of {}: {e}", a.id));
        }
    }
    // After: resolved pairs green, the others still red.
    let after: Vec<(String, [f32; 3])> = pairs
        .iter()
        .flat_map(|p| {
            let c = if p.after_m > PAIR_THRESHOLD_M { RED } else { GREEN };
            [(p.a.clone(), c), (p.b.clone(), c)]
        })
        .collect();
    viewport::set_tints(&after);
    let (Some(id), Some(progress)) = (scene_id, PROGRESS.with(|p| *p.borrow())) else {
        return update_view(|v| {
            v.state = "done".to_owned();
            v.message.push_str(" (this scene is not on the server: nothing saved)");
        });
    };
    update_view(|v| v.state = "saving".to_owned());
    let request = SettleRequest { objects: objects.clone(), supports };
    edits::run_edit(id.clone(), EditRequest::Settle(request), progress).await;
    let p = progress.get_untracked();
    if p.state != "done" {
        let message = format!("the server did not save the settle: {}", p.error.unwrap_or(p.state));
        // Show what the server has.
        if let Err(e) = edits::reload_from_server().await {
            dom::log(&format!("settle: reloading: {e}"));
        }
        return fail(message);
    }
    PERSISTED.with(|c| c.set(c.get() + 1));
    dom::set_body_attribute("data-settle-count", &PERSISTED.with(std::cell::Cell::get).to_string());
    let server =
        document(Some(id.as_str())).and_then(|d| d.physics.as_ref().map(|p| numbers_of_doc(p, objects.as_deref())));
    update_view(|v| {
        v.state = "done".to_owned();
        v.edit = p.edit.clone();
        v.server = server;
        v.message.push_str("; saved on the server");
    });
}

async fn revert(scene: String, edit: String) {
    update_view(|v| {
        v.state = "reverting".to_owned();
        v.message = "reverting the settle on the server…".to_owned();
    });
    if let Err(e) = api::texture_decision(&scene, &edit, "revert").await {
        return update_view(|v| {
            v.state = "failed".to_owned();
            v.message = format!("the server did not revert the settle: {e}");
        });
    }
    viewport::set_tints(&[]);
    let reloaded = edits::reload_from_server().await;
    update_view(|v| {
        v.state = if reloaded.is_ok() { "reverted" } else { "failed" }.to_owned();
        v.message = match &reloaded {
            Ok(_) => "the poses and meshes from before the settle are back".to_owned(),
            Err(e) => format!("reverted on the server; reloading failed: {e}"),
        };
        v.edit = None;
        v.after = None;
        v.server = None;
    });
}

fn mm(n: Option<Numbers>, f: fn(&Numbers) -> f32) -> String {
    n.map(|n| format!("{:.1}", f(&n) * 1e3)).unwrap_or_else(|| "–".to_owned())
}

/// The panel: Settle, Revert, the before/after numbers and the overlapping pairs.
#[component]
pub fn PhysicsPanel(
    /// The viewport's scene state.
    info: ReadSignal<Option<SceneInfo>>,
    /// The panel's state ([`install`]).
    view: RwSignal<SettleView>,
    /// The edit job's progress.
    progress: RwSignal<EditProgress>,
) -> impl IntoView {
    let selected_fg = move || {
        info.get().and_then(|i| {
            i.selected.clone().filter(|id| i.assets.iter().any(|a| &a.id == id && a.kind == "foreground"))
        })
    };
    let disabled = move || view.get().busy() || progress.get().busy();
    let name = move |id: &str| {
        info.get_untracked()
            .and_then(|i| i.assets.into_iter().find(|a| a.id == id).map(|a| a.name))
            .unwrap_or_else(|| id.to_owned())
    };
    let settle = move |_| start_settle(selected_fg().map(|id| vec![id]), BTreeMap::new());
    let on_revert = move |_| {
        if let (Some(scene), Some(edit)) = (edits::server_scene(), view.get_untracked().edit) {
            wasm_bindgen_futures::spawn_local(revert(scene, edit));
        }
    };
    view! {
        <Show when=move || info.get().is_some()>
            <section class="section" id="physics-panel">
                <h2>"Physics"</h2>
                <p class="hint">"Settle rests the selected object (all when none is selected) on what it stands on, without interpenetrating its neighbours: computed in the page, then saved by the server."</p>
                <div class="row">
                    <button type="button" id="settle" disabled=disabled on:click=settle>
                        {move || if selected_fg().is_some() { "Settle selected" } else { "Settle all" }}
                    </button>
                    <button type="button" id="settle-revert" disabled=move || disabled() || view.get().edit.is_none() on:click=on_revert>"Revert"</button>
                </div>
                <p class="hint" id="settle-message" data-state=move || view.get().state>{move || view.get().message}</p>
                <Show when=move || view.get().before.is_some()>
                    <table id="settle-numbers" class="numbers">
                        <tr><th></th><th>"max penetration (mm)"</th><th>"max gap (mm)"</th></tr>
                        <tr><td>"before"</td>
                            <td id="settle-before-penetration">{move || mm(view.get().before, |n| n.penetration_m)}</td>
                            <td id="settle-before-gap">{move || mm(view.get().before, |n| n.gap_m)}</td></tr>
                        <tr><td>"after (page)"</td>
                            <td id="settle-after-penetration">{move || mm(view.get().after, |n| n.penetration_m)}</td>
                            <td id="settle-after-gap">{move || mm(view.get().after, |n| n.gap_m)}</td></tr>
                        <tr><td>"after (server)"</td>
                            <td id="settle-server-penetration">{move || mm(view.get().server, |n| n.penetration_m)}</td>
                            <td id="settle-server-gap">{move || mm(view.get().server, |n| n.gap_m)}</td></tr>
                    </table>
                </Show>
                <Show when=move || !view.get().pairs.is_empty()>
                    <p class="hint">"Overlapping pairs (> 2 mm):"</p>
                    <ul id="settle-pairs">
                        {move || view.get().pairs.into_iter().map(|p| {
                            let resolved = p.after_m <= PAIR_THRESHOLD_M;
                            view! {
                                <li class=if resolved { "pair resolved" } else { "pair penetrating" }
                                    data-a=p.a.clone() data-b=p.b.clone()>
                                    {format!("{} ↔ {}: {:.1} mm → {:.1} mm", name(&p.a), name(&p.b), p.before_m * 1e3, p.after_m * 1e3)}
                                </li>
                            }
                        }).collect_view()}
                    </ul>
                </Show>
            </section>
        </Show>
    }
}
