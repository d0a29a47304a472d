//! Pointer, wheel and keyboard listeners: orbit, pan and zoom, gizmo drags (a live preview,
//! one undoable edit on release), click to select, and the keyboard shortcuts.

use glam::Vec2;
use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;
use web_sys::HtmlCanvasElement;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::scene::edit::{self, GizmoMode};

use super::commands::command;
use super::events::{emit_edits, notify};
use super::frame::request_frame;
use super::picking::select_by_gpu_pick;
use super::state::{Drag, Shared, Viewport};
use super::types::{Command, SceneEdit};
use crate::dom;

impl Viewport {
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

fn canvas_xy(canvas: &HtmlCanvasElement, e: &web_sys::MouseEvent) -> (f32, f32) {
    let r = canvas.get_bounding_client_rect();
    ((f64::from(e.client_x()) - r.left()) as f32, (f64::from(e.client_y()) - r.top()) as f32)
}

fn listen<E: wasm_bindgen::convert::FromWasmAbi + 'static>(
    target: &web_sys::EventTarget,
    kind: &str,
    passive: bool,
    f: impl FnMut(E) + 'static,
) {
    let closure = Closure::<dyn FnMut(E)>::new(f);
    let options = web_sys::AddEventListenerOptions::new();
    options.set_passive(passive);
    // Adding a listener only fails for a detached target; input then just does nothing.
    let _ = target.add_event_listener_with_callback_and_add_event_listener_options(
        kind,
        closure.as_ref().unchecked_ref(),
        &options,
    );
    // The viewport lives as long as the page.
    closure.forget();
}

pub(super) fn install_input(shared: &Shared) {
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
                            if let Some(a) =
                                v.loaded.as_mut().and_then(|l| l.edit.scene.assets.iter_mut().find(|a| a.id == id))
                            {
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
                let click = v.down_at.take().is_some_and(|(x0, y0)| (x - x0).abs() + (y - y0).abs() < 4.0)
                    && kind == "pointerup";
                if let Drag::Gizmo { pose0, .. } = drag {
                    let moved = v.gizmo_pose(&drag, x, y);
                    if let (Some((id, pose)), Some(l)) = (moved, v.loaded.as_mut()) {
                        if let Some(a) = l.edit.scene.assets.iter_mut().find(|a| a.id == id) {
                            a.camera_from_object = pose0;
                        }
                        if !click {
                            let changed = l
                                .edit
                                .scene
                                .assets
                                .iter()
                                .find(|a| a.id == id)
                                .is_some_and(|a| a.camera_from_object != pose);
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
