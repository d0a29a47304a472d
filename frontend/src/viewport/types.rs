//! The types of the viewport's public API (re-exported by `viewport`).

use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::scene::edit::GizmoMode;

use crate::dom;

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
