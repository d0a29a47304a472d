//! The viewport owns the canvas, the WebGPU device, the [`Renderer`] and the orbit-camera input.
//! Components start it with [`start`] and learn its state through the callback.
//!
//! Frames are drawn on demand (after start, input or a resize) from `requestAnimationFrame`.
//!
//! A click selects what the GPU id buffer shows under the cursor ([`Renderer::request_pick`],
//! read back asynchronously; the CPU ray test of core `edit::pick` is the fallback when the
//! read-back fails); `<body data-pick-method="gpu|cpu">` says which answered the last click.
//! Edits of the user (gizmo release, delete, undo, redo) are reported as [`SceneEdit`]s to the
//! listener of [`on_edit`] (the app saves them to the server). The selected asset shows gizmo
//! handles drawn on top of the scene: the three axes (the active one bright, with an arrow head
//! in move mode, a ring around it in rotate mode, a square at its end in scale mode).
//!
//! The module is split by concern: [`state`] (the viewport's data and camera framing),
//! [`setup`] (WebGPU start-up), [`frame`] (the frame loop and this frame's draws), [`gizmo`]
//! (grid and gizmo line geometry), [`picking`] (screen rays and selection by click), [`input`]
//! (pointer, wheel and keyboard listeners, gizmo drags) and [`commands`] (what each UI command
//! does). This file holds the public API used by the components.

mod commands;
mod frame;
mod gizmo;
mod input;
mod picking;
mod setup;
mod state;

use std::cell::RefCell;
use std::rc::Rc;

use std::collections::{HashMap, HashSet};
use web_sys::HtmlCanvasElement;

use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::scene::edit::{self, EditableScene, GizmoMode};
use zeroscene_core::scene::Scene;

use crate::dom;
use frame::request_frame;
use state::{Loaded, Shared, Viewport};

/// What the viewport reports to the UI.
#[derive(Debug, Clone, PartialEq)]
pub enum ViewportStatus {
    Loading,
    /// Rendering; `adapter` describes the WebGPU adapter.
    Ready {
        adapter: String,
    },
    /// The browser has no WebGPU (or no adapter); the reason is shown to the user.
    NoWebGpu(String),
    /// WebGPU exists but setting up the renderer failed.
    Error(String),
}

impl ViewportStatus {
    /// The value of `<body data-app-state>`.
    pub fn key(&self) -> &'static str {
        match self {
            Self::Loading => "loading",
            Self::Ready { .. } => "ready",
            Self::NoWebGpu(_) => "no-webgpu",
            Self::Error(_) => "error",
        }
    }

    /// The text shown to the user.
    pub fn message(&self) -> String {
        match self {
            Self::Loading => "Starting WebGPU…".to_owned(),
            Self::Ready { adapter } => format!("WebGPU ready ({adapter})"),
            Self::NoWebGpu(reason) => format!(
                "WebGPU is not available in this browser, so the 3D viewer cannot start ({reason}). \
                 Use a current Chrome or Edge, or enable WebGPU in Firefox or Safari."
            ),
            Self::Error(e) => format!("The 3D viewer failed to start: {e}"),
        }
    }
}

/// Start-up options of the viewport.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ViewportOptions {
    /// Draw the built-in test scene (`false` with `?no-mesh=1`: clear colour only).
    pub draw_meshes: bool,
}

impl ViewportOptions {
    /// Reads the URL switches.
    pub fn from_url() -> Self {
        Self { draw_meshes: !dom::query_flag("no-mesh") }
    }
}

/// One row of the outliner.
#[derive(Debug, Clone, PartialEq)]
pub struct AssetRow {
    pub id: String,
    pub name: String,
    /// `foreground` or `background`.
    pub kind: &'static str,
    pub visible: bool,
}

/// What the viewport tells the UI about the loaded scene after every change.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SceneInfo {
    pub assets: Vec<AssetRow>,
    pub selected: Option<String>,
    pub can_undo: bool,
    pub can_redo: bool,
    pub mode: GizmoMode,
    /// The gizmo axis: `x`, `y` or `z` (world frame of the viewer, y up).
    pub axis: char,
    pub camera_view: bool,
    pub has_camera: bool,
    /// Width and height in pixels of the input photo (from the scene's camera).
    pub photo_size: Option<(u32, u32)>,
}

/// An edit of the user, reported after it was applied (undo and redo included) so that a
/// copy elsewhere (the server's scene) can follow.
#[derive(Debug, Clone, PartialEq)]
pub enum SceneEdit {
    /// Asset `id` now has pose `pose` (camera frame, the document's `camera_from_object`).
    Pose { id: String, pose: Similarity },
    /// Asset `id` was deleted.
    Deleted { id: String },
    /// An undo brought deleted asset `id` back.
    Restored { id: String },
}

/// Commands from the UI.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    Select(Option<String>),
    SetVisible(String, bool),
    FrameSelected,
    ToggleCameraView,
    SetMode(GizmoMode),
    SetAxis(char),
    DeleteSelected,
    Undo,
    Redo,
}

/// A registered callback (the UI's), told about each `T`.
type Listener<T> = RefCell<Option<Rc<dyn Fn(T)>>>;

thread_local! {
    static VIEWPORT: RefCell<Option<Shared>> = const { RefCell::new(None) };
    static LISTENER: Listener<SceneInfo> = const { RefCell::new(None) };
    static EDIT_LISTENER: Listener<SceneEdit> = const { RefCell::new(None) };
}

/// Registers the callback told about each edit of the user (see [`SceneEdit`]).
pub fn on_edit(f: impl Fn(SceneEdit) + 'static) {
    EDIT_LISTENER.with(|l| *l.borrow_mut() = Some(Rc::new(f)));
}

/// Tells the edit listener (call with no viewport borrow held).
fn emit_edits(edits: Vec<SceneEdit>) {
    if edits.is_empty() {
        return;
    }
    if let Some(f) = EDIT_LISTENER.with(|l| l.borrow().clone()) {
        for e in edits {
            f(e);
        }
    }
}

/// Registers the UI's callback for scene changes (selection, edits, visibility).
pub fn on_scene_change(f: impl Fn(SceneInfo) + 'static) {
    LISTENER.with(|l| *l.borrow_mut() = Some(Rc::new(f)));
}

fn notify(v: &Viewport) {
    let Some(loaded) = &v.loaded else { return };
    let info = loaded.info();
    dom::set_body_attribute("data-asset-count", &info.assets.len().to_string());
    dom::set_body_attribute("data-selected-asset", info.selected.as_deref().unwrap_or(""));
    let pose = info
        .selected
        .as_ref()
        .and_then(|id| loaded.edit.scene.assets.iter().find(|a| &a.id == id))
        .map(|a| {
            let p = a.camera_from_object;
            let (x, y, z, w) = (p.rotation.x, p.rotation.y, p.rotation.z, p.rotation.w);
            format!("{},{},{},{x},{y},{z},{w},{}", p.translation.x, p.translation.y, p.translation.z, p.scale)
        })
        .unwrap_or_default();
    dom::set_body_attribute("data-selected-pose", &pose);
    dom::set_body_attribute("data-gizmo-mode", info.mode.name());
    dom::set_body_attribute("data-camera-view", if info.camera_view { "1" } else { "0" });
    if let Some(f) = LISTENER.with(|l| l.borrow().clone()) {
        f(info);
    }
}

fn with_viewport<R>(f: impl FnOnce(&Shared) -> R) -> Option<R> {
    VIEWPORT.with(|v| v.borrow().clone()).map(|s| f(&s))
}

/// Replaces what is shown by `scene` (uploads its meshes; assets that fail to upload are
/// reported and skipped).
///
/// # Errors
/// When the viewport has not started.
pub fn load_scene(scene: Scene) -> Result<Vec<String>, String> {
    install_scene(scene, false)
}

/// As [`load_scene`] for a new version of the same scene (e.g. after a server-side edit): the
/// view, the gizmo mode and axis, hidden assets and the selection stay where their ids still
/// exist; the edit history starts again.
///
/// # Errors
/// When the viewport has not started.
pub fn reload_scene(scene: Scene) -> Result<Vec<String>, String> {
    install_scene(scene, true)
}

fn install_scene(scene: Scene, keep_view: bool) -> Result<Vec<String>, String> {
    with_viewport(|shared| {
        let mut problems = Vec::new();
        {
            let mut v = shared.borrow_mut();
            let kept = if keep_view { v.loaded.take() } else { None };
            v.renderer.clear_meshes();
            let mut meshes = HashMap::new();
            for a in &scene.assets {
                match v.renderer.upload_mesh(&a.mesh) {
                    Ok(id) => {
                        meshes.insert(a.id.clone(), id);
                    }
                    Err(e) => problems.push(format!("{}: {e}", a.name)),
                }
            }
            v.loaded = Some(Loaded {
                edit: EditableScene::new(scene),
                meshes,
                highlighted: HashMap::new(),
                hidden: HashSet::new(),
                selected: None,
                mode: GizmoMode::Translate,
                axis: 'x',
                camera_view: false,
                grid: Vec::new(),
            });
            if let (Some(old), Some(l)) = (kept.as_ref(), v.loaded.as_mut()) {
                l.hidden = old.hidden.iter().filter(|id| l.meshes.contains_key(*id)).cloned().collect();
                l.selected = old.selected.clone().filter(|id| l.meshes.contains_key(id));
                l.mode = old.mode;
                l.axis = old.axis;
                l.camera_view = old.camera_view && l.edit.scene.camera.is_some();
            }
            if let Some(l) = v.loaded.as_mut() {
                let bounds = l
                    .edit
                    .scene
                    .assets
                    .iter()
                    .filter_map(|a| edit::world_bounds(&a.mesh, &edit::world_from_object(&a.camera_from_object)))
                    .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)));
                l.grid = bounds.map(gizmo::grid_lines).unwrap_or_default();
            }
            if kept.is_none() {
                state::frame_all(&mut v);
            }
            notify(&v);
        }
        request_frame(shared);
        problems
    })
    .ok_or_else(|| "the 3D viewer is not running".to_owned())
}

/// The scene with the user's edits (`None` before a scene is loaded).
pub fn current_scene() -> Option<Scene> {
    with_viewport(|s| s.borrow().loaded.as_ref().map(|l| l.edit.scene.clone())).flatten()
}

/// The page's WebGPU device and queue (`None` without WebGPU): for GPU work beside the
/// renderer, e.g. [`crate::texture_preview`].
pub fn gpu() -> Option<(wgpu::Device, wgpu::Queue)> {
    with_viewport(|s| {
        let v = s.borrow();
        (v.device.clone(), v.queue.clone())
    })
}

/// A copy of an asset's mesh as currently shown.
pub fn asset_mesh(id: &str) -> Option<Mesh> {
    with_viewport(|s| {
        s.borrow().loaded.as_ref().and_then(|l| l.edit.scene.assets.iter().find(|a| a.id == id).map(|a| a.mesh.clone()))
    })
    .flatten()
}

/// Replaces an asset's mesh (and material) in place, e.g. a texture preview; the pose and the
/// edit history are kept.
///
/// # Errors
/// When the viewport is not running, the asset does not exist or the mesh cannot be uploaded.
pub fn set_asset_mesh(id: &str, mesh: Mesh) -> Result<(), String> {
    with_viewport(|shared| {
        {
            let mut guard = shared.borrow_mut();
            let v = &mut *guard;
            let l = v.loaded.as_mut().ok_or("no scene is loaded")?;
            let asset = l.edit.scene.assets.iter_mut().find(|a| a.id == id).ok_or_else(|| format!("no asset {id}"))?;
            let mesh_id = v.renderer.upload_mesh(&mesh).map_err(|e| e.to_string())?;
            asset.mesh = mesh;
            l.meshes.insert(id.to_owned(), mesh_id);
            l.highlighted.remove(id);
            notify(v);
        }
        request_frame(shared);
        Ok(())
    })
    .ok_or_else(|| "the 3D viewer is not running".to_owned())?
}

/// Sets an asset's pose (camera frame), e.g. live poses of the in-page layout. With
/// `undo_from: Some(before)` the change from `before` is recorded as one undoable edit; with
/// `None` it is a preview (no history), as during a gizmo drag.
///
/// # Errors
/// When the viewport is not running or the asset does not exist.
pub fn set_asset_pose(id: &str, pose: Similarity, undo_from: Option<Similarity>) -> Result<(), String> {
    with_viewport(|shared| {
        {
            let mut v = shared.borrow_mut();
            let l = v.loaded.as_mut().ok_or("no scene is loaded")?;
            let asset = l.edit.scene.assets.iter_mut().find(|a| a.id == id).ok_or_else(|| format!("no asset {id}"))?;
            match undo_from {
                None => asset.camera_from_object = pose,
                Some(before) => {
                    asset.camera_from_object = before;
                    l.edit.set_pose(id, pose).map_err(|e| e.to_string())?;
                }
            }
            notify(&v);
        }
        request_frame(shared);
        Ok(())
    })
    .ok_or_else(|| "the 3D viewer is not running".to_owned())?
}

/// Runs a UI command.
pub fn command(c: Command) {
    let edits = with_viewport(|shared| {
        let edits = {
            let mut v = shared.borrow_mut();
            let edits = commands::apply_command(&mut v, c);
            notify(&v);
            edits
        };
        request_frame(shared);
        edits
    });
    emit_edits(edits.unwrap_or_default());
}

/// Starts the viewport on `canvas`; `report` is called with each status change.
pub fn start(canvas: HtmlCanvasElement, options: ViewportOptions, report: impl Fn(ViewportStatus) + 'static) {
    wasm_bindgen_futures::spawn_local(async move {
        match setup::init(canvas, options).await {
            Ok((shared, adapter)) => {
                VIEWPORT.with(|v| *v.borrow_mut() = Some(shared.clone()));
                dom::set_body_attribute("data-adapter", &adapter);
                report(ViewportStatus::Ready { adapter });
                input::install_input(&shared);
                request_frame(&shared);
            }
            Err(status) => {
                dom::log(&status.message());
                report(status);
            }
        }
    });
}
