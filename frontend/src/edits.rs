//! Editing that involves the server: the viewport's edits (gizmo moves, deletes, undo, redo)
//! are saved in order (`PATCH` / `DELETE` of the object, `POST .../restore` for an undone
//! delete), and the heavy edits (add, split or merge instances, a user mesh, re-running a
//! stage) are edit jobs: posted, followed on the scene's reopened event stream and by polling
//! the edit's row, then the scene is reloaded from the server (`scene.glb` + document), which
//! also brings in accepted texture edits.
//!
//! Page state on `<body>`: `data-sync-state` = `idle|saving|saved|failed|local-only` (the last
//! only with a server older than the restore route), `data-sync-count` (edits the server
//! confirmed), `data-sync-error`; `data-edit-state` =
//! `posting|queued|running|loading|done|failed|cancelled`, `data-edit-id`, `data-edit-kind`,
//! `data-edit-error`, `data-edits-done` (edit jobs finished and reloaded).

use std::cell::{Cell, RefCell};
use std::collections::VecDeque;

use leptos::prelude::*;
use zeroscene_api::edits::InstanceOp;
use zeroscene_api::JobStatus;
use zeroscene_core::scene::Scene;

use crate::api;
use crate::dom;
use crate::viewport::{self, SceneEdit};

/// What the user sees of saving edits.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SyncStatus {
    /// `idle`, `saving`, `saved`, `failed` or `local-only`.
    pub state: String,
    pub message: String,
    /// Edits the server confirmed.
    pub saved: u32,
}

/// What the user sees of the running (or last) edit job.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EditProgress {
    /// `none`, `posting`, `queued`, `running`, `loading`, `done`, `failed` or `cancelled`.
    pub state: String,
    pub kind: String,
    pub edit: Option<String>,
    pub stage: String,
    pub fraction: f32,
    pub message: String,
    pub implementation: Option<String>,
    pub error: Option<String>,
}

impl EditProgress {
    /// `true` while an edit job is posted or running (new edits wait).
    pub fn busy(&self) -> bool {
        matches!(self.state.as_str(), "posting" | "queued" | "running" | "loading")
    }
}

/// A heavy edit the server runs as an edit job.
#[derive(Debug, Clone)]
pub enum EditRequest {
    /// Box-prompted segmentation of a missed instance (photo pixels `x0, y0, x1, y1`).
    AddBox([f64; 4]),
    /// Split `object` with one seed per resulting piece (photo pixels).
    Split { object: String, points: Vec<[f64; 2]> },
    /// Merge these objects into one.
    Merge(Vec<String>),
    /// The user's own mesh for `object`.
    Mesh { object: String, file: web_sys::File },
    /// Re-run one stage (`meshes`, `layout`, `instances`) for `object`.
    Stage { object: String, stage: String },
    /// Settle objects on their supports (`POST /api/scenes/{id}/settle`).
    Settle(zeroscene_api::edits::SettleRequest),
}

impl EditRequest {
    fn kind(&self) -> &'static str {
        match self {
            Self::AddBox(_) => "add",
            Self::Split { .. } => "split",
            Self::Merge(_) => "merge",
            Self::Mesh { .. } => "mesh",
            Self::Stage { .. } => "stage",
            Self::Settle(_) => "settle",
        }
    }
}

thread_local! {
    /// The server scene the viewport shows (`None` for a GLB opened from disk).
    static SCENE_ID: RefCell<Option<String>> = const { RefCell::new(None) };
    static QUEUE: RefCell<VecDeque<(String, SceneEdit)>> = const { RefCell::new(VecDeque::new()) };
    static SAVING: Cell<bool> = const { Cell::new(false) };
    static SYNC: RefCell<Option<RwSignal<SyncStatus>>> = const { RefCell::new(None) };
    static SAVED: Cell<u32> = const { Cell::new(0) };
    static EDITS_DONE: Cell<u32> = const { Cell::new(0) };
    static ON_RELOAD: Cell<Option<ReloadHook>> = const { Cell::new(None) };
}

/// What else must refresh when the server scene is reloaded (the physics panel's document),
/// awaited before [`reload_from_server`] returns. Registered by that part, so this module does
/// not depend on it.
pub type ReloadHook = fn(String) -> std::pin::Pin<Box<dyn std::future::Future<Output = ()>>>;

/// Registers the [`ReloadHook`] (the last one registered wins).
pub fn on_reload(hook: ReloadHook) {
    ON_RELOAD.with(|h| h.set(Some(hook)));
}

/// Starts saving the viewport's edits; `status` shows how that goes.
pub fn install(status: RwSignal<SyncStatus>) {
    SYNC.with(|s| *s.borrow_mut() = Some(status));
    set_sync("idle", "");
    viewport::on_edit(|edit| {
        let Some(id) = SCENE_ID.with(|s| s.borrow().clone()) else { return };
        QUEUE.with(|q| q.borrow_mut().push_back((id, edit)));
        if !SAVING.with(Cell::get) {
            SAVING.with(|s| s.set(true));
            wasm_bindgen_futures::spawn_local(drain());
        }
    });
}

/// Sets (or clears) the server scene the viewport's edits are saved to.
pub fn set_server_scene(id: Option<String>) {
    SCENE_ID.with(|s| *s.borrow_mut() = id);
}

/// The server scene shown, if any.
pub fn server_scene() -> Option<String> {
    SCENE_ID.with(|s| s.borrow().clone())
}

fn set_sync(state: &str, message: &str) {
    dom::set_body_attribute("data-sync-state", state);
    dom::set_body_attribute("data-sync-error", if state == "failed" { message } else { "" });
    let saved = SAVED.with(Cell::get);
    dom::set_body_attribute("data-sync-count", &saved.to_string());
    if let Some(s) = SYNC.with(|s| *s.borrow()) {
        let _ = s.try_set(SyncStatus { state: state.to_owned(), message: message.to_owned(), saved });
    }
}

/// Resolves once every queued viewport edit was sent (so that a server-side edit that starts
/// next sees the poses shown).
pub async fn wait_saved() {
    while SAVING.with(Cell::get) || QUEUE.with(|q| !q.borrow().is_empty()) {
        dom::sleep_ms(50).await;
    }
}

/// The code of the API's answer to a route it does not have: a server older than the restore
/// route (`POST .../objects/{object}/restore`) answers an undone delete with it.
const NO_SUCH_ROUTE: &str = "unknown_asset";

/// Sends the queued edits one after the other (order matters: a move, then its undo). An undone
/// delete is restored on the server (`POST .../restore`); only a server without that route
/// leaves it `local-only` (back in this view and its downloads, not on the server).
async fn drain() {
    while let Some((id, edit)) = QUEUE.with(|q| q.borrow_mut().pop_front()) {
        set_sync("saving", "");
        let result = match &edit {
            SceneEdit::Pose { id: object, pose } => api::patch_object_pose(&id, object, pose).await.map(|_| "saved"),
            SceneEdit::Deleted { id: object } => api::delete_object(&id, object).await.map(|_| "saved"),
            SceneEdit::Restored { id: object } => match api::restore_object(&id, object).await {
                Err(e) if e.code == NO_SUCH_ROUTE => Ok("local-only"),
                other => other.map(|_| "saved"),
            },
        };
        match result {
            Ok("local-only") => {
                let SceneEdit::Restored { id: object } = &edit else { continue };
                set_sync("local-only", &format!("{object} is back in this view (and in downloads from it); this server cannot restore deleted objects"));
            }
            Ok(_) => {
                SAVED.with(|s| s.set(s.get() + 1));
                set_sync("saved", "");
            }
            Err(e) => {
                dom::log(&format!("saving {edit:?}: {e}"));
                set_sync("failed", &format!("saving the edit failed: {e}"));
            }
        }
    }
    SAVING.with(|s| s.set(false));
}

/// The scene `id` as the server has it now: `scene.glb` imported, the camera from the document
/// when the GLB has none.
///
/// # Errors
/// A message for the user.
pub async fn fetch_scene(id: &str) -> Result<Scene, String> {
    let bytes = api::scene_glb(id).await.map_err(|e| format!("fetching the scene: {e}"))?;
    let mut scene =
        zeroscene_core::formats::gltf::import_scene_glb(&bytes).map_err(|e| format!("reading the scene GLB: {e}"))?;
    if scene.camera.is_none() {
        if let Ok(status) = api::get_scene(id).await {
            scene.camera = status.document.and_then(|d| d.scene.camera);
        }
    }
    Ok(scene)
}

/// Reloads the server scene into the viewport, keeping the view (e.g. after a texture edit was
/// accepted, so that downloads include it).
///
/// # Errors
/// A message for the user; `Ok(false)` when the viewport shows no server scene.
pub async fn reload_from_server() -> Result<bool, String> {
    let Some(id) = server_scene() else { return Ok(false) };
    let scene = fetch_scene(&id).await?;
    for p in viewport::reload_scene(scene)? {
        dom::log(&format!("asset not shown: {p}"));
    }
    if let Some(hook) = ON_RELOAD.with(Cell::get) {
        hook(id).await;
    }
    Ok(true)
}

fn set_edit(progress: RwSignal<EditProgress>, f: impl FnOnce(&mut EditProgress)) {
    let _ = progress.try_update(f);
    let Some(p) = progress.try_get_untracked() else { return };
    dom::set_body_attribute("data-edit-state", &p.state);
    dom::set_body_attribute("data-edit-kind", &p.kind);
    dom::set_body_attribute("data-edit-id", p.edit.as_deref().unwrap_or(""));
    dom::set_body_attribute("data-edit-error", p.error.as_deref().unwrap_or(""));
}

/// Posts `request` for scene `id`, follows the edit job and reloads the scene when it is done.
pub async fn run_edit(id: String, request: EditRequest, progress: RwSignal<EditProgress>) {
    let kind = request.kind().to_owned();
    set_edit(progress, |p| *p = EditProgress { state: "posting".to_owned(), kind: kind.clone(), ..Default::default() });
    let posted = match &request {
        EditRequest::AddBox(b) => api::edit_instances(&id, &InstanceOp::Add { bbox: *b }).await,
        EditRequest::Split { object, points } => {
            api::edit_instances(&id, &InstanceOp::Split { object: object.clone(), points: points.clone() }).await
        }
        EditRequest::Merge(objects) => api::edit_instances(&id, &InstanceOp::Merge { objects: objects.clone() }).await,
        EditRequest::Mesh { object, file } => api::put_object_mesh(&id, object, file).await,
        EditRequest::Stage { object, stage } => api::rerun_stage(&id, object, stage).await,
        EditRequest::Settle(r) => api::post_settle(&id, r).await,
    };
    let edit = match posted {
        Ok(e) => e,
        Err(e) => {
            return set_edit(progress, |p| {
                p.state = "failed".to_owned();
                p.error = Some(format!("the server refused the edit: {e}"));
            })
        }
    };
    set_edit(progress, |p| {
        p.state = "queued".to_owned();
        p.edit = Some(edit.clone());
    });
    let mine = edit.clone();
    let source = api::open_edit_events(&id, move |e| {
        if e.edit != mine {
            return;
        }
        set_edit(progress, |p| {
            if !p.busy() || p.state == "loading" {
                return;
            }
            if matches!(e.status, JobStatus::Queued | JobStatus::Running) {
                p.state = e.status.as_str().to_owned();
            }
            if !e.stage.is_empty() {
                p.stage = e.stage.clone();
            }
            p.fraction = e.fraction;
            p.message = e.message.clone();
            p.implementation = e.implementation.clone().or(p.implementation.take());
        });
    });
    if let Err(e) = &source {
        dom::log(&format!("edit progress stream: {e}"));
    }
    // The edit's row is the authority on when it is over; the stream only shows progress.
    let row = loop {
        match api::get_edit(&id, &edit).await {
            Ok(row) if row.status.is_terminal() => break Ok(row),
            Ok(_) => {}
            Err(e) if e.code != "network" => break Err(e.to_string()),
            Err(e) => dom::log(&format!("polling the edit: {e}")),
        }
        dom::sleep_ms(500).await;
    };
    if let Ok(s) = &source {
        s.close();
    }
    let row = match row {
        Ok(r) => r,
        Err(e) => {
            return set_edit(progress, |p| {
                p.state = "failed".to_owned();
                p.error = Some(format!("following the edit: {e}"));
            })
        }
    };
    if row.status != JobStatus::Done {
        let status = row.status.as_str().to_owned();
        let error = row.error.unwrap_or_else(|| status.clone());
        return set_edit(progress, |p| {
            p.state = status;
            p.error = Some(error);
        });
    }
    set_edit(progress, |p| {
        p.state = "loading".to_owned();
        p.fraction = 1.0;
    });
    match reload_from_server().await {
        Ok(_) => {
            EDITS_DONE.with(|d| d.set(d.get() + 1));
            dom::set_body_attribute("data-edits-done", &EDITS_DONE.with(Cell::get).to_string());
            set_edit(progress, |p| {
                p.state = "done".to_owned();
                p.message = "the scene was reloaded from the server".to_owned();
            });
        }
        Err(e) => set_edit(progress, |p| {
            p.state = "failed".to_owned();
            p.error = Some(format!("reloading the edited scene: {e}"));
        }),
    }
}
