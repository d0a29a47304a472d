//! The viewport's state: the WebGPU objects, the orbit camera, the pointer drag and the loaded
//! editable scene; the current view and camera framing.

use std::cell::RefCell;
use std::collections::{HashMap, HashSet};
use std::rc::Rc;

use glam::{Mat4, Vec2, Vec3};
use web_sys::HtmlCanvasElement;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::scene::edit::{self, EditableScene, GizmoMode};
use zeroscene_core::scene::AssetKind;
use zeroscene_gpu::gpu_types::LineVertex;
use zeroscene_gpu::renderer::{MeshDraw, MeshId, Renderer, ViewCamera};
use zeroscene_gpu::{FrameSettings, OrbitCamera};

use super::types::{AssetRow, SceneInfo};

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Drag {
    None,
    Orbit {
        x: f32,
        y: f32,
    },
    Pan {
        x: f32,
        y: f32,
    },
    /// Dragging the selected asset with the gizmo (positions in CSS pixels of the canvas).
    Gizmo {
        x0: f32,
        y0: f32,
        pose0: Similarity,
        pivot_in_camera: Vec3,
        axis_px_per_m: Vec2,
    },
}

pub(super) struct Loaded {
    pub(super) edit: EditableScene,
    pub(super) meshes: HashMap<String, MeshId>,
    /// Tinted copies of meshes, drawn for the selected asset (made on first selection).
    pub(super) highlighted: HashMap<String, MeshId>,
    /// Linear RGB tints of assets (e.g. the settle panel's penetrating pairs); drawn instead of
    /// the selection highlight while set.
    pub(super) tints: HashMap<String, [f32; 3]>,
    /// Tinted copies of meshes for `tints` (made on first draw).
    pub(super) tinted: HashMap<String, MeshId>,
    pub(super) hidden: HashSet<String>,
    pub(super) selected: Option<String>,
    pub(super) mode: GizmoMode,
    pub(super) axis: char,
    pub(super) camera_view: bool,
    /// Grid under the scene and the world axes (made on load).
    pub(super) grid: Vec<LineVertex>,
}

impl Loaded {
    pub(super) fn info(&self) -> SceneInfo {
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

    pub(super) fn axis_in_world(&self) -> Vec3 {
        match self.axis {
            'y' => Vec3::Y,
            'z' => Vec3::Z,
            _ => Vec3::X,
        }
    }
}

pub(super) struct Viewport {
    pub(super) canvas: HtmlCanvasElement,
    pub(super) surface: wgpu::Surface<'static>,
    pub(super) device: wgpu::Device,
    pub(super) queue: wgpu::Queue,
    pub(super) config: wgpu::SurfaceConfiguration,
    pub(super) renderer: Renderer,
    pub(super) draws: Vec<MeshDraw>,
    pub(super) camera: OrbitCamera,
    pub(super) settings: FrameSettings,
    pub(super) drag: Drag,
    /// Where the pointer went down (CSS pixels in the canvas), to tell clicks from drags.
    pub(super) down_at: Option<(f32, f32)>,
    pub(super) frame_scheduled: bool,
    pub(super) frames_rendered: u64,
    pub(super) loaded: Option<Loaded>,
}

pub(super) type Shared = Rc<RefCell<Viewport>>;

impl Viewport {
    /// The current view: the orbit camera, or the input camera when "camera view" is on
    /// (letterboxed so the photo, shown with `object-fit: contain`, lines up).
    pub(super) fn view(&self, width: u32, height: u32) -> ViewCamera {
        let aspect = width as f32 / height.max(1) as f32;
        if let Some(cam) = self.loaded.as_ref().filter(|l| l.camera_view).and_then(|l| l.edit.scene.camera) {
            let photo_aspect = cam.width as f32 / cam.height.max(1) as f32;
            let (sx, sy) =
                if aspect > photo_aspect { (photo_aspect / aspect, 1.0) } else { (1.0, aspect / photo_aspect) };
            let letterbox = Mat4::from_scale(Vec3::new(sx, sy, 1.0));
            let camera_from_world = edit::world_from_camera().inverse();
            return ViewCamera {
                clip_from_world: letterbox * cam.clip_from_camera(0.01, 100.0) * camera_from_world,
                position_in_world: Vec3::ZERO,
            };
        }
        ViewCamera {
            clip_from_world: self.camera.clip_from_world(aspect),
            position_in_world: self.camera.position_in_world(),
        }
    }

    pub(super) fn css_size(&self) -> Vec2 {
        Vec2::new(self.canvas.client_width().max(1) as f32, self.canvas.client_height().max(1) as f32)
    }
}

pub(super) fn frame_all(v: &mut Viewport) {
    frame_assets(v, None);
}

/// Points the orbit camera at the bounds of one asset (or all visible ones), from the side of
/// the input camera.
pub(super) fn frame_assets(v: &mut Viewport, only: Option<&str>) {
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
    v.camera.distance_m = (1.2 * radius / (0.5 * v.camera.fov_y_rad).sin())
        .clamp(zeroscene_gpu::camera::MIN_DISTANCE_M, zeroscene_gpu::camera::MAX_DISTANCE_M);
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

thread_local! {
    /// The running viewport (set by `start`).
    pub(super) static VIEWPORT: std::cell::RefCell<Option<Shared>> = const { std::cell::RefCell::new(None) };
}

pub(super) fn with_viewport<R>(f: impl FnOnce(&Shared) -> R) -> Option<R> {
    VIEWPORT.with(|v| v.borrow().clone()).map(|s| f(&s))
}
