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
//! does), [`types`] (the API's types) and [`events`] (the UI's listeners). This file holds the
//! public API used by the components; no child module uses it.

mod commands;
mod events;
mod frame;
mod gizmo;
mod input;
mod picking;
mod setup;
mod state;
mod types;

use std::collections::{HashMap, HashSet};
use web_sys::HtmlCanvasElement;

use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::scene::edit::{self, EditableScene, GizmoMode};
use zeroscene_core::scene::Scene;

use crate::dom;
pub use commands::command;
use events::notify;
pub use events::{on_edit, on_scene_change};
use frame::request_frame;
use state::{with_viewport, Loaded, VIEWPORT};
pub use types::*;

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
                tints: HashMap::new(),
                tinted: HashMap::new(),
                hidden: HashSet::new(),
                selected: None,
                mode: GizmoMode::Translate,
                axis: 'x',
                camera_view: false,
                grid: Vec::new(),
            });
            if let (Some(old), Some(l)) = (kept.as_ref(), v.loaded.as_mut()) {
                l.hidden = old.hidden.iter().filter(|id| l.meshes.contains_key(*id)).cloned().collect();
                l.tints = old
                    .tints
                    .iter()
                    .filter(|(id, _)| l.meshes.contains_key(*id))
                    .map(|(k, v)| (k.clone(), *v))
                    .collect();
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
            l.tinted.remove(id);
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

/// Tints assets (linear RGB their base colour is blended towards, e.g. red for penetrating
/// pairs), replacing the previous tints; an empty list clears them. Tints survive
/// [`reload_scene`] for the ids that still exist. `<body data-tinted>` lists `id:r,g,b` entries.
pub fn set_tints(tints: &[(String, [f32; 3])]) {
    with_viewport(|shared| {
        {
            let mut v = shared.borrow_mut();
            let Some(l) = v.loaded.as_mut() else { return };
            l.tints = tints.iter().cloned().collect();
            l.tinted.clear();
        }
        let list: Vec<String> =
            tints.iter().map(|(id, c)| format!("{id}:{:.2},{:.2},{:.2}", c[0], c[1], c[2])).collect();
        dom::set_body_attribute("data-tinted", &list.join(" "));
        request_frame(shared);
    });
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
