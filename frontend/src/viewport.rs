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

use std::cell::RefCell;
use std::rc::Rc;

use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;
use web_sys::HtmlCanvasElement;
use std::collections::{HashMap, HashSet};

use glam::{Mat4, Vec2, Vec3, Vec4};
use zeroscene_core::scene::edit::{self, EditableScene, GizmoMode};
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::scene::{AssetKind, Scene};
use zeroscene_gpu::gpu_types::LineVertex;
use zeroscene_gpu::renderer::{MeshDraw, MeshId, Renderer, ViewCamera};
use zeroscene_gpu::test_scene::TestScene;
use zeroscene_gpu::{FrameSettings, OrbitCamera};

use crate::dom;

/// What the viewport reports to the UI.
#[derive(Debug, Clone, PartialEq)]
pub enum ViewportStatus {
    Loading,
    /// Rendering; `adapter` describes the WebGPU adapter.
    Ready { adapter: String },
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

#[derive(Debug, Clone, Copy, PartialEq)]
enum Drag {
    None,
    Orbit { x: f32, y: f32 },
    Pan { x: f32, y: f32 },
    /// Dragging the selected asset with the gizmo (positions in CSS pixels of the canvas).
    Gizmo { x0: f32, y0: f32, pose0: Similarity, pivot_in_camera: Vec3, axis_px_per_m: Vec2 },
}

/// Linear RGB the selected asset's base colour is blended towards.
const HIGHLIGHT_RGB: [f32; 3] = [1.0, 0.85, 0.25];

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

struct Loaded {
    edit: EditableScene,
    meshes: HashMap<String, MeshId>,
    /// Tinted copies of meshes, drawn for the selected asset (made on first selection).
    highlighted: HashMap<String, MeshId>,
    hidden: HashSet<String>,
    selected: Option<String>,
    mode: GizmoMode,
    axis: char,
    camera_view: bool,
    /// Grid under the scene and the world axes (made on load).
    grid: Vec<LineVertex>,
}

const GRID_RGBA: [f32; 4] = [0.23, 0.25, 0.30, 1.0];
const AXIS_RGBA: [[f32; 4]; 3] = [[0.92, 0.25, 0.25, 1.0], [0.35, 0.85, 0.35, 1.0], [0.3, 0.5, 1.0, 1.0]];

/// A grid of `2 * HALF_LINES + 1` lines each way in the world xz plane at the bottom of
/// `bounds`, with a spacing of a power of ten fitted to the scene size, and the x/y/z axes at
/// its centre.
fn grid_lines((lo, hi): (Vec3, Vec3)) -> Vec<LineVertex> {
    const HALF_LINES: i32 = 10;
    let size = (hi - lo).max_element().max(1e-3);
    let step = 10f32.powf((size / 4.0).log10().floor());
    let centre = Vec3::new(((lo.x + hi.x) * 0.5 / step).round() * step, lo.y, ((lo.z + hi.z) * 0.5 / step).round() * step);
    let extent = HALF_LINES as f32 * step;
    let v = |p: Vec3, color: [f32; 4]| LineVertex { position_in_world: p.to_array(), color };
    let mut out = Vec::new();
    for i in -HALF_LINES..=HALF_LINES {
        let o = i as f32 * step;
        out.push(v(centre + Vec3::new(o, 0.0, -extent), GRID_RGBA));
        out.push(v(centre + Vec3::new(o, 0.0, extent), GRID_RGBA));
        out.push(v(centre + Vec3::new(-extent, 0.0, o), GRID_RGBA));
        out.push(v(centre + Vec3::new(extent, 0.0, o), GRID_RGBA));
    }
    for (k, axis) in [Vec3::X, Vec3::Y, Vec3::Z].into_iter().enumerate() {
        out.push(v(centre, AXIS_RGBA[k]));
        out.push(v(centre + 2.0 * step * axis, AXIS_RGBA[k]));
    }
    out
}

impl Loaded {
    fn info(&self) -> SceneInfo {
        SceneInfo {
            assets: self
                .edit
                .scene
                .assets
                .iter()
                .map(|a| AssetRow {
                    id: a.id.clone(),
                    name: a.name.clone(),
                    kind: match a.kind {
                        AssetKind::Foreground => "foreground",
                        AssetKind::Background => "background",
                    },
                    visible: !self.hidden.contains(&a.id),
                })
                .collect(),
            selected: self.selected.clone(),
            can_undo: self.edit.can_undo(),
            can_redo: self.edit.can_redo(),
            mode: self.mode,
            axis: self.axis,
            camera_view: self.camera_view,
            has_camera: self.edit.scene.camera.is_some(),
            photo_size: self.edit.scene.camera.map(|c| (c.width, c.height)),
        }
    }

    fn axis_in_world(&self) -> Vec3 {
        match self.axis {
            'y' => Vec3::Y,
            'z' => Vec3::Z,
            _ => Vec3::X,
        }
    }
}

struct Viewport {
    canvas: HtmlCanvasElement,
    surface: wgpu::Surface<'static>,
    device: wgpu::Device,
    queue: wgpu::Queue,
    config: wgpu::SurfaceConfiguration,
    renderer: Renderer,
    draws: Vec<MeshDraw>,
    camera: OrbitCamera,
    settings: FrameSettings,
    drag: Drag,
    /// Where the pointer went down (CSS pixels in the canvas), to tell clicks from drags.
    down_at: Option<(f32, f32)>,
    frame_scheduled: bool,
    frames_rendered: u64,
    loaded: Option<Loaded>,
}

type Shared = Rc<RefCell<Viewport>>;

thread_local! {
    static VIEWPORT: RefCell<Option<Shared>> = const { RefCell::new(None) };
    static LISTENER: RefCell<Option<Rc<dyn Fn(SceneInfo)>>> = const { RefCell::new(None) };
    static EDIT_LISTENER: RefCell<Option<Rc<dyn Fn(SceneEdit)>>> = const { RefCell::new(None) };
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

/// The [`SceneEdit`] that brings another copy of the scene to the state after `edit` was
/// applied (`undone = false`) or reverted (`true`).
fn scene_edit(edit: &edit::Edit, undone: bool) -> SceneEdit {
    match (edit, undone) {
        (edit::Edit::SetPose { id, after, .. }, false) => SceneEdit::Pose { id: id.clone(), pose: *after },
        (edit::Edit::SetPose { id, before, .. }, true) => SceneEdit::Pose { id: id.clone(), pose: *before },
        (edit::Edit::Delete { asset, .. }, false) => SceneEdit::Deleted { id: asset.id.clone() },
        (edit::Edit::Delete { asset, .. }, true) => SceneEdit::Restored { id: asset.id.clone() },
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
                l.grid = bounds.map(grid_lines).unwrap_or_default();
            }
            if kept.is_none() {
                frame_all(&mut v);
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
    with_viewport(|s| s.borrow().loaded.as_ref().and_then(|l| l.edit.scene.assets.iter().find(|a| a.id == id).map(|a| a.mesh.clone()))).flatten()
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
            let edits = apply_command(&mut v, c);
            notify(&v);
            edits
        };
        request_frame(shared);
        edits
    });
    emit_edits(edits.unwrap_or_default());
}

fn apply_command(v: &mut Viewport, c: Command) -> Vec<SceneEdit> {
    let mut edits = Vec::new();
    let Some(l) = v.loaded.as_mut() else { return edits };
    match c {
        Command::Select(id) => l.selected = id.filter(|id| l.meshes.contains_key(id)),
        Command::SetVisible(id, visible) => {
            if visible {
                l.hidden.remove(&id);
            } else {
                l.hidden.insert(id);
            }
        }
        Command::FrameSelected => {
            let selected = l.selected.clone();
            frame_assets(v, selected.as_deref());
        }
        Command::ToggleCameraView => l.camera_view = !l.camera_view && l.edit.scene.camera.is_some(),
        Command::SetMode(m) => l.mode = m,
        Command::SetAxis(a) => l.axis = a,
        Command::DeleteSelected => {
            if let Some(id) = l.selected.take() {
                match l.edit.delete(&id) {
                    Ok(()) => edits.push(SceneEdit::Deleted { id }),
                    Err(e) => dom::log(&format!("delete: {e}")),
                }
            }
        }
        Command::Undo => match l.edit.undo() {
            Ok(e) => edits.push(scene_edit(e, true)),
            Err(e) => dom::log(&e.to_string()),
        },
        Command::Redo => match l.edit.redo() {
            Ok(e) => edits.push(scene_edit(e, false)),
            Err(e) => dom::log(&e.to_string()),
        },
    }
    edits
}

fn frame_all(v: &mut Viewport) {
    frame_assets(v, None);
}

/// Points the orbit camera at the bounds of one asset (or all visible ones), from the side of
/// the input camera.
fn frame_assets(v: &mut Viewport, only: Option<&str>) {
    let Some(l) = &v.loaded else { return };
    let bounds = l
        .edit
        .scene
        .assets
        .iter()
        .filter(|a| only.is_none_or(|id| a.id == id) && !l.hidden.contains(&a.id))
        .filter_map(|a| edit::world_bounds(&a.mesh, &edit::world_from_object(&a.camera_from_object)))
        .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)));
    let Some((lo, hi)) = bounds else { return };
    let radius = (0.5 * (hi - lo).length()).max(0.01);
    v.camera.target = 0.5 * (lo + hi);
    v.camera.distance_m = (1.2 * radius / (0.5 * v.camera.fov_y_rad).sin()).clamp(zeroscene_gpu::camera::MIN_DISTANCE_M, zeroscene_gpu::camera::MAX_DISTANCE_M);
    v.camera.near_m = (v.camera.distance_m * 0.01).max(0.001);
    v.camera.far_m = v.camera.distance_m * 100.0;
    if only.is_none() {
        v.camera.yaw_rad = 0.0;
        v.camera.pitch_rad = 0.0;
    }
    if let Some(l) = v.loaded.as_mut() {
        l.camera_view = l.camera_view && only.is_none();
    }
}

/// Gizmo handles around pivot `c` (world frame) for an object of bounding radius `r`: the
/// three axes (the active one bright and longer), an arrow head (move), a ring (rotate) or a
/// square (scale) on the active axis.
fn gizmo_handles(c: Vec3, r: f32, mode: GizmoMode, active: char) -> Vec<LineVertex> {
    let mut out = Vec::new();
    let mut line = |a: Vec3, b: Vec3, color: [f32; 4]| {
        out.push(LineVertex { position_in_world: a.to_array(), color });
        out.push(LineVertex { position_in_world: b.to_array(), color });
    };
    let axes = [('x', Vec3::X), ('y', Vec3::Y), ('z', Vec3::Z)];
    for (k, &(name, axis)) in axes.iter().enumerate() {
        let on = name == active;
        let color = if on { AXIS_RGBA[k] } else { AXIS_RGBA[k].map(|v| v * 0.55) };
        let length = if on { 1.5 * r } else { 1.1 * r };
        let back = if on { length } else { 0.0 };
        line(c - back * axis, c + length * axis, color);
        if !on {
            continue;
        }
        // Two directions perpendicular to the axis.
        let u = axis.any_orthonormal_vector();
        let w = axis.cross(u);
        let tip = c + length * axis;
        match mode {
            GizmoMode::Translate => {
                let head = 0.18 * r;
                for d in [u, -u, w, -w] {
                    line(tip, tip - head * axis + 0.5 * head * d, color);
                }
            }
            GizmoMode::Rotate => {
                const SEGMENTS: usize = 48;
                let ring = 1.1 * r;
                let at = |i: usize| {
                    let t = i as f32 / SEGMENTS as f32 * std::f32::consts::TAU;
                    c + ring * (t.cos() * u + t.sin() * w)
                };
                for i in 0..SEGMENTS {
                    line(at(i), at(i + 1), color);
                }
            }
            GizmoMode::Scale => {
                let h = 0.08 * r;
                let corners = [u + w, u - w, -u - w, -u + w].map(|d| tip + h * d);
                for i in 0..4 {
                    line(corners[i], corners[(i + 1) % 4], color);
                }
            }
        }
    }
    out
}

impl Viewport {
    /// The current view: the orbit camera, or the input camera when "camera view" is on
    /// (letterboxed so the photo, shown with `object-fit: contain`, lines up).
    fn view(&self, width: u32, height: u32) -> ViewCamera {
        let aspect = width as f32 / height.max(1) as f32;
        if let Some(cam) = self.loaded.as_ref().filter(|l| l.camera_view).and_then(|l| l.edit.scene.camera) {
            let photo_aspect = cam.width as f32 / cam.height.max(1) as f32;
            let (sx, sy) = if aspect > photo_aspect { (photo_aspect / aspect, 1.0) } else { (1.0, aspect / photo_aspect) };
            let letterbox = Mat4::from_scale(Vec3::new(sx, sy, 1.0));
            let camera_from_world = edit::world_from_camera().inverse();
            return ViewCamera {
                clip_from_world: letterbox * cam.clip_from_camera(0.01, 100.0) * camera_from_world,
                position_in_world: Vec3::ZERO,
            };
        }
        ViewCamera { clip_from_world: self.camera.clip_from_world(aspect), position_in_world: self.camera.position_in_world() }
    }

    fn draws(&mut self) -> Vec<MeshDraw> {
        self.draws_with_ids().0
    }

    /// This frame's draws and, for a loaded scene, the asset id of each draw.
    fn draws_with_ids(&mut self) -> (Vec<MeshDraw>, Vec<String>) {
        let Some(l) = &mut self.loaded else { return (self.draws.clone(), Vec::new()) };
        if let Some(id) = l.selected.clone().filter(|id| !l.highlighted.contains_key(id)) {
            if let Some(a) = l.edit.scene.assets.iter().find(|a| a.id == id) {
                let mut mesh = a.mesh.clone();
                let f = &mut mesh.material.base_color_factor;
                // Blend towards the highlight colour; keep texture detail visible.
                for (k, h) in HIGHLIGHT_RGB.iter().enumerate() {
                    f[k] = 0.35 * f[k] + 0.65 * h;
                }
                match self.renderer.upload_mesh(&mesh) {
                    Ok(m) => {
                        l.highlighted.insert(id, m);
                    }
                    Err(e) => dom::log(&format!("highlight: {e}")),
                }
            }
        }
        let mut handles = Vec::new();
        if let Some(a) = l.selected.as_ref().and_then(|id| l.edit.scene.assets.iter().find(|a| &a.id == id)) {
            if let Some((lo, hi)) = edit::world_bounds(&a.mesh, &edit::world_from_object(&a.camera_from_object)) {
                let (c, r) = (0.5 * (lo + hi), 0.5 * (hi - lo).length() + 0.01);
                handles = gizmo_handles(c, r, l.mode, l.axis);
            }
        }
        self.renderer.set_lines(&l.grid);
        self.renderer.set_overlay_lines(&handles);
        l.edit
            .scene
            .assets
            .iter()
            .filter(|a| !l.hidden.contains(&a.id))
            .filter_map(|a| {
                let selected = l.selected.as_deref() == Some(a.id.as_str());
                let mesh = if selected { l.highlighted.get(&a.id).or(l.meshes.get(&a.id)) } else { l.meshes.get(&a.id) };
                mesh.map(|&mesh| (MeshDraw { mesh, world_from_object: vec![edit::world_from_object(&a.camera_from_object)] }, a.id.clone()))
            })
            .unzip()
    }

    fn css_size(&self) -> Vec2 {
        Vec2::new(self.canvas.client_width().max(1) as f32, self.canvas.client_height().max(1) as f32)
    }

    /// The world-frame ray under CSS pixel `(x, y)` of the canvas.
    fn ray(&self, x: f32, y: f32) -> (Vec3, Vec3) {
        let size = self.css_size();
        let view = self.view(size.x as u32, size.y as u32);
        let ndc = Vec2::new(2.0 * x / size.x - 1.0, 1.0 - 2.0 * y / size.y);
        let inv = view.clip_from_world.inverse();
        let near = inv * Vec4::new(ndc.x, ndc.y, 0.0, 1.0);
        let far = inv * Vec4::new(ndc.x, ndc.y, 1.0, 1.0);
        let (near, far) = (near.truncate() / near.w, far.truncate() / far.w);
        (near, (far - near).normalize_or_zero())
    }

    /// CSS pixel of a world point.
    fn project(&self, p: Vec3) -> Option<Vec2> {
        let size = self.css_size();
        let view = self.view(size.x as u32, size.y as u32);
        let c = view.clip_from_world * p.extend(1.0);
        (c.w > 1e-6).then(|| Vec2::new((c.x / c.w + 1.0) * 0.5 * size.x, (1.0 - c.y / c.w) * 0.5 * size.y))
    }

    /// The visible asset under CSS pixel `(x, y)`.
    fn pick(&self, x: f32, y: f32) -> Option<String> {
        let l = self.loaded.as_ref()?;
        let (origin, dir) = self.ray(x, y);
        let visible: Vec<_> = l.edit.scene.assets.iter().filter(|a| !l.hidden.contains(&a.id)).collect();
        let (i, _) = edit::pick(visible.iter().map(|a| (edit::world_from_object(&a.camera_from_object), &a.mesh)), origin, dir)?;
        Some(visible[i].id.clone())
    }

    /// Starts a gizmo drag when `(x, y)` is on the selected asset.
    fn gizmo_drag(&self, x: f32, y: f32) -> Option<Drag> {
        let l = self.loaded.as_ref()?;
        let id = l.selected.as_ref()?;
        if self.pick(x, y).as_ref() != Some(id) {
            return None;
        }
        let asset = l.edit.scene.assets.iter().find(|a| &a.id == id)?;
        let (lo, hi) = edit::world_bounds(&asset.mesh, &edit::world_from_object(&asset.camera_from_object))?;
        let pivot_world = 0.5 * (lo + hi);
        let a = self.project(pivot_world)?;
        let b = self.project(pivot_world + 0.1 * l.axis_in_world())?;
        Some(Drag::Gizmo {
            x0: x,
            y0: y,
            pose0: asset.camera_from_object,
            pivot_in_camera: edit::world_from_camera().inverse().transform_point3(pivot_world),
            axis_px_per_m: (b - a) / 0.1,
        })
    }

    fn gizmo_pose(&self, drag: &Drag, x: f32, y: f32) -> Option<(String, Similarity)> {
        let Drag::Gizmo { x0, y0, pose0, pivot_in_camera, axis_px_per_m } = *drag else { return None };
        let l = self.loaded.as_ref()?;
        let amount = edit::drag_amount(l.mode, axis_px_per_m, Vec2::new(x - x0, y - y0));
        let axis = edit::camera_axis_from_world(l.axis_in_world());
        Some((l.selected.clone()?, edit::apply_gizmo(&pose0, l.mode, axis, pivot_in_camera, amount)))
    }
}

/// Selects the asset under CSS pixel `(x, y)` of the canvas from the GPU id buffer (read back
/// asynchronously); the CPU ray test answers when the GPU pick fails.
fn select_by_gpu_pick(shared: &Shared, x: f32, y: f32) {
    let pending = {
        let mut guard = shared.borrow_mut();
        let v = &mut *guard;
        let (width, height) = (v.config.width, v.config.height);
        let css = v.css_size();
        let (px, py) = ((x / css.x * width as f32).floor().max(0.0) as u32, (y / css.y * height as f32).floor().max(0.0) as u32);
        let (draws, ids) = v.draws_with_ids();
        let view = v.view(width, height);
        v.renderer.request_pick(width, height, &view, &draws, px, py).map(|p| (p, ids))
    };
    let finish = move |shared: &Shared, hit: Option<Option<String>>| {
        {
            let mut v = shared.borrow_mut();
            let (method, hit) = match hit {
                Some(hit) => ("gpu", hit),
                None => ("cpu", v.pick(x, y)),
            };
            dom::set_body_attribute("data-pick-method", method);
            if let Some(l) = v.loaded.as_mut() {
                l.selected = hit.filter(|id| l.meshes.contains_key(id));
            }
            notify(&v);
        }
        request_frame(shared);
    };
    match pending {
        Ok((pending, ids)) => {
            let shared = shared.clone();
            pending.read(move |result| {
                let hit = match result {
                    Ok(hit) => Some(hit.and_then(|h| ids.get(h.draw).cloned())),
                    Err(e) => {
                        dom::log(&format!("GPU picking failed, using the ray test: {e}"));
                        None
                    }
                };
                finish(&shared, hit);
            });
        }
        Err(e) => {
            dom::log(&format!("GPU picking failed, using the ray test: {e}"));
            finish(shared, None);
        }
    }
}

fn canvas_xy(canvas: &HtmlCanvasElement, e: &web_sys::MouseEvent) -> (f32, f32) {
    let r = canvas.get_bounding_client_rect();
    ((f64::from(e.client_x()) - r.left()) as f32, (f64::from(e.client_y()) - r.top()) as f32)
}

/// Starts the viewport on `canvas`; `report` is called with each status change.
pub fn start(canvas: HtmlCanvasElement, options: ViewportOptions, report: impl Fn(ViewportStatus) + 'static) {
    wasm_bindgen_futures::spawn_local(async move {
        match init(canvas, options).await {
            Ok((shared, adapter)) => {
                VIEWPORT.with(|v| *v.borrow_mut() = Some(shared.clone()));
                dom::set_body_attribute("data-adapter", &adapter);
                report(ViewportStatus::Ready { adapter });
                install_input(&shared);
                request_frame(&shared);
            }
            Err(status) => {
                dom::log(&status.message());
                report(status);
            }
        }
    });
}

fn navigator_has_gpu() -> bool {
    web_sys::window()
        .and_then(|w| js_sys::Reflect::get(&w.navigator(), &JsValue::from_str("gpu")).ok())
        .is_some_and(|gpu| !gpu.is_undefined() && !gpu.is_null())
}

async fn init(canvas: HtmlCanvasElement, options: ViewportOptions) -> Result<(Shared, String), ViewportStatus> {
    if !navigator_has_gpu() {
        let secure = web_sys::window().is_some_and(|w| w.is_secure_context());
        let reason = if secure {
            "navigator.gpu is undefined"
        } else {
            "navigator.gpu is undefined because this page is not a secure context: open it over https or from localhost"
        };
        return Err(ViewportStatus::NoWebGpu(reason.to_owned()));
    }
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = wgpu::Backends::BROWSER_WEBGPU;
    let instance = wgpu::Instance::new(desc);
    let surface = instance
        .create_surface(wgpu::SurfaceTarget::Canvas(canvas.clone()))
        .map_err(|e| ViewportStatus::Error(format!("canvas surface: {e}")))?;
    let adapter = instance
        .request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: Some(&surface),
            apply_limit_buckets: false,
        })
        .await
        .map_err(|e| ViewportStatus::NoWebGpu(format!("no WebGPU adapter: {e}")))?;
    let info = adapter.get_info();
    let adapter_text = [info.name.clone(), info.driver.clone(), info.driver_info.clone()]
        .into_iter()
        .filter(|s| !s.is_empty())
        .collect::<Vec<_>>()
        .join(" ");
    let (device, queue) = adapter
        .request_device(&wgpu::DeviceDescriptor { label: Some("zeroscene"), ..Default::default() })
        .await
        .map_err(|e| ViewportStatus::Error(format!("WebGPU device: {e}")))?;
    let caps = surface.get_capabilities(&adapter);
    // The shader writes sRGB-encoded values itself, so the target must be a non-sRGB format.
    let format = caps
        .formats
        .iter()
        .copied()
        .find(|f| !f.is_srgb())
        .or_else(|| caps.formats.first().copied())
        .ok_or_else(|| ViewportStatus::Error("the canvas offers no texture format".to_owned()))?;
    let (width, height) = canvas_size(&canvas);
    let config = wgpu::SurfaceConfiguration {
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
        format,
        color_space: Default::default(),
        width,
        height,
        present_mode: wgpu::PresentMode::Fifo,
        desired_maximum_frame_latency: 2,
        alpha_mode: wgpu::CompositeAlphaMode::Opaque,
        view_formats: vec![],
    };
    surface.configure(&device, &config);

    let scene = TestScene::builtin();
    let mut renderer = Renderer::new(&device, &queue, format);
    let draws = if options.draw_meshes {
        let ids = scene
            .meshes
            .iter()
            .map(|m| renderer.upload_mesh(m))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| ViewportStatus::Error(e.to_string()))?;
        scene.draws(&ids)
    } else {
        Vec::new()
    };
    let viewport = Viewport {
        canvas,
        surface,
        device,
        queue,
        config,
        renderer,
        draws,
        camera: scene.camera,
        settings: scene.settings,
        drag: Drag::None,
        down_at: None,
        frame_scheduled: false,
        frames_rendered: 0,
        loaded: None,
    };
    let adapter_text = if adapter_text.is_empty() { "WebGPU adapter".to_owned() } else { adapter_text };
    Ok((Rc::new(RefCell::new(viewport)), format!("{adapter_text}, {format:?}")))
}

/// The canvas's drawing-buffer size for its CSS size and the device pixel ratio (at least 1x1).
fn canvas_size(canvas: &HtmlCanvasElement) -> (u32, u32) {
    let dpr = web_sys::window().map_or(1.0, |w| w.device_pixel_ratio());
    let w = ((f64::from(canvas.client_width()) * dpr).round() as u32).clamp(1, 4096);
    let h = ((f64::from(canvas.client_height()) * dpr).round() as u32).clamp(1, 4096);
    canvas.set_width(w);
    canvas.set_height(h);
    (w, h)
}

fn request_frame(shared: &Shared) {
    {
        let mut v = shared.borrow_mut();
        if v.frame_scheduled {
            return;
        }
        v.frame_scheduled = true;
    }
    let shared = shared.clone();
    let callback = Closure::once_into_js(move || draw_frame(&shared));
    if let Some(window) = web_sys::window() {
        // Scheduling can only fail without a window; then nothing is drawn.
        let _ = window.request_animation_frame(callback.unchecked_ref());
    }
}

fn draw_frame(shared: &Shared) {
    let mut guard = shared.borrow_mut();
    let v = &mut *guard;
    v.frame_scheduled = false;
    let (width, height) = canvas_size(&v.canvas);
    if (width, height) != (v.config.width, v.config.height) {
        v.config.width = width;
        v.config.height = height;
        v.surface.configure(&v.device, &v.config);
    }
    let frame = match v.surface.get_current_texture() {
        wgpu::CurrentSurfaceTexture::Success(t) | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
        wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
            v.surface.configure(&v.device, &v.config);
            drop(guard);
            request_frame(shared);
            return;
        }
        other => {
            dom::log(&format!("skipping a frame: {other:?}"));
            return;
        }
    };
    let target = frame.texture.create_view(&Default::default());
    let draws = v.draws();
    let result = if v.loaded.is_some() {
        let view = v.view(width, height);
        v.renderer.render_view(&target, width, height, &view, &draws, &v.settings)
    } else {
        v.renderer.render(&target, width, height, &v.camera, &draws, &v.settings)
    };
    match result {
        Ok(()) => {
            v.queue.present(frame);
            v.frames_rendered += 1;
            dom::set_body_attribute("data-frames-rendered", &v.frames_rendered.to_string());
        }
        Err(e) => dom::log(&format!("render failed: {e}")),
    }
}

fn listen<E: wasm_bindgen::convert::FromWasmAbi + 'static>(target: &web_sys::EventTarget, kind: &str, passive: bool, f: impl FnMut(E) + 'static) {
    let closure = Closure::<dyn FnMut(E)>::new(f);
    let options = web_sys::AddEventListenerOptions::new();
    options.set_passive(passive);
    // Adding a listener only fails for a detached target; input then just does nothing.
    let _ = target.add_event_listener_with_callback_and_add_event_listener_options(kind, closure.as_ref().unchecked_ref(), &options);
    // The viewport lives as long as the page.
    closure.forget();
}

fn install_input(shared: &Shared) {
    let canvas: web_sys::EventTarget = shared.borrow().canvas.clone().into();
    {
        let shared = shared.clone();
        listen(&canvas, "pointerdown", true, move |e: web_sys::PointerEvent| {
            let mut v = shared.borrow_mut();
            let (x, y) = canvas_xy(&v.canvas, &e);
            let pan = e.button() == 2 || e.button() == 1 || e.shift_key();
            let gizmo = if e.button() == 0 && !pan { v.gizmo_drag(x, y) } else { None };
            v.drag = gizmo.unwrap_or(if pan { Drag::Pan { x, y } } else { Drag::Orbit { x, y } });
            v.down_at = Some((x, y));
            // Capture keeps the drag alive outside the canvas; failure only loses that.
            let _ = v.canvas.set_pointer_capture(e.pointer_id());
        });
    }
    {
        let shared = shared.clone();
        listen(&canvas, "pointermove", true, move |e: web_sys::PointerEvent| {
            let changed = {
                let mut v = shared.borrow_mut();
                let (x, y) = canvas_xy(&v.canvas, &e);
                let height_css = v.canvas.client_height() as f32;
                match v.drag {
                    Drag::None => false,
                    Drag::Orbit { x: x0, y: y0 } => {
                        v.camera.orbit(x - x0, y - y0);
                        v.drag = Drag::Orbit { x, y };
                        if let Some(l) = v.loaded.as_mut() {
                            l.camera_view = false;
                        }
                        true
                    }
                    Drag::Pan { x: x0, y: y0 } => {
                        v.camera.pan(x - x0, y - y0, height_css);
                        v.drag = Drag::Pan { x, y };
                        if let Some(l) = v.loaded.as_mut() {
                            l.camera_view = false;
                        }
                        true
                    }
                    drag @ Drag::Gizmo { .. } => {
                        // Live preview: the pose is written directly; the undoable edit is
                        // recorded once on release.
                        if let Some((id, pose)) = v.gizmo_pose(&drag, x, y) {
                            if let Some(a) = v.loaded.as_mut().and_then(|l| l.edit.scene.assets.iter_mut().find(|a| a.id == id)) {
                                a.camera_from_object = pose;
                            }
                        }
                        true
                    }
                }
            };
            if changed {
                request_frame(&shared);
            }
        });
    }
    for kind in ["pointerup", "pointercancel"] {
        let shared = shared.clone();
        listen(&canvas, kind, true, move |e: web_sys::PointerEvent| {
            let mut edits = Vec::new();
            let mut pick_at = None;
            {
                let mut v = shared.borrow_mut();
                let (x, y) = canvas_xy(&v.canvas, &e);
                let drag = std::mem::replace(&mut v.drag, Drag::None);
                let click = v.down_at.take().is_some_and(|(x0, y0)| (x - x0).abs() + (y - y0).abs() < 4.0) && kind == "pointerup";
                if let Drag::Gizmo { pose0, .. } = drag {
                    let moved = v.gizmo_pose(&drag, x, y);
                    if let (Some((id, pose)), Some(l)) = (moved, v.loaded.as_mut()) {
                        if let Some(a) = l.edit.scene.assets.iter_mut().find(|a| a.id == id) {
                            a.camera_from_object = pose0;
                        }
                        if !click {
                            let changed = l.edit.scene.assets.iter().find(|a| a.id == id).is_some_and(|a| a.camera_from_object != pose);
                            match l.edit.set_pose(&id, pose) {
                                Ok(()) if changed => edits.push(SceneEdit::Pose { id, pose }),
                                Ok(()) => {}
                                Err(err) => dom::log(&format!("move: {err}")),
                            }
                        }
                    }
                }
                if click && v.loaded.is_some() {
                    pick_at = Some((x, y));
                }
                notify(&v);
            }
            if let Some((x, y)) = pick_at {
                select_by_gpu_pick(&shared, x, y);
            }
            request_frame(&shared);
            emit_edits(edits);
        });
    }
    {
        let shared = shared.clone();
        listen(&canvas, "wheel", false, move |e: web_sys::WheelEvent| {
            e.prevent_default();
            // deltaMode 1 = lines, 2 = pages: convert to pixels.
            let scale = match e.delta_mode() {
                1 => 40.0,
                2 => 800.0,
                _ => 1.0,
            };
            {
                let mut v = shared.borrow_mut();
                v.camera.zoom((e.delta_y() * scale) as f32);
                if let Some(l) = v.loaded.as_mut() {
                    l.camera_view = false;
                }
            }
            request_frame(&shared);
        });
    }
    listen(&canvas, "contextmenu", false, |e: web_sys::Event| e.prevent_default());
    if let Some(window) = web_sys::window() {
        {
            let shared = shared.clone();
            listen(&window.clone().into(), "resize", true, move |_: web_sys::Event| request_frame(&shared));
        }
        listen(&window.into(), "keydown", false, move |e: web_sys::KeyboardEvent| {
            let in_field = e
                .target()
                .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
                .is_some_and(|el| matches!(el.tag_name().as_str(), "INPUT" | "TEXTAREA" | "SELECT"));
            if in_field {
                return;
            }
            let ctrl = e.ctrl_key() || e.meta_key();
            let key = e.key().to_lowercase();
            let c = match key.as_str() {
                "z" if ctrl && e.shift_key() => Command::Redo,
                "z" if ctrl => Command::Undo,
                "y" if ctrl => Command::Redo,
                "w" => Command::SetMode(GizmoMode::Translate),
                "e" => Command::SetMode(GizmoMode::Rotate),
                "r" => Command::SetMode(GizmoMode::Scale),
                "x" | "y" | "z" => Command::SetAxis(key.chars().next().unwrap_or('x')),
                "f" => Command::FrameSelected,
                "delete" | "backspace" => Command::DeleteSelected,
                "escape" => Command::Select(None),
                _ => return,
            };
            e.prevent_default();
            command(c);
        });
    }
}
