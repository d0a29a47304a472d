//! The frame loop: frames are drawn on demand from `requestAnimationFrame`, with this frame's
//! draws (tinted assets, the selected asset highlighted, the grid and the gizmo handles).

use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;
use web_sys::HtmlCanvasElement;

use zeroscene_core::scene::edit;
use zeroscene_gpu::renderer::MeshDraw;

use super::gizmo::gizmo_handles;
use super::state::{Shared, Viewport};
use crate::dom;

/// Linear RGB the selected asset's base colour is blended towards.
const HIGHLIGHT_RGB: [f32; 3] = [1.0, 0.85, 0.25];

impl Viewport {
    fn draws(&mut self) -> Vec<MeshDraw> {
        self.draws_with_ids().0
    }

    /// This frame's draws and, for a loaded scene, the asset id of each draw.
    pub(super) fn draws_with_ids(&mut self) -> (Vec<MeshDraw>, Vec<String>) {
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
        let missing: Vec<(String, [f32; 3])> =
            l.tints.iter().filter(|(id, _)| !l.tinted.contains_key(*id)).map(|(k, v)| (k.clone(), *v)).collect();
        for (id, tint) in missing {
            if let Some(a) = l.edit.scene.assets.iter().find(|a| a.id == id) {
                let mut mesh = a.mesh.clone();
                let f = &mut mesh.material.base_color_factor;
                for (k, h) in tint.iter().enumerate() {
                    f[k] = 0.3 * f[k] + 0.7 * h;
                }
                match self.renderer.upload_mesh(&mesh) {
                    Ok(m) => {
                        l.tinted.insert(id, m);
                    }
                    Err(e) => dom::log(&format!("tint: {e}")),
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
                let mesh = match l.tinted.get(&a.id) {
                    Some(t) => Some(t),
                    None if selected => l.highlighted.get(&a.id).or(l.meshes.get(&a.id)),
                    None => l.meshes.get(&a.id),
                };
                mesh.map(|&mesh| {
                    (
                        MeshDraw { mesh, world_from_object: vec![edit::world_from_object(&a.camera_from_object)] },
                        a.id.clone(),
                    )
                })
            })
            .unzip()
    }
}

/// The canvas's drawing-buffer size for its CSS size and the device pixel ratio (at least 1x1).
pub(super) fn canvas_size(canvas: &HtmlCanvasElement) -> (u32, u32) {
    let dpr = web_sys::window().map_or(1.0, |w| w.device_pixel_ratio());
    let w = ((f64::from(canvas.client_width()) * dpr).round() as u32).clamp(1, 4096);
    let h = ((f64::from(canvas.client_height()) * dpr).round() as u32).clamp(1, 4096);
    canvas.set_width(w);
    canvas.set_height(h);
    (w, h)
}

pub(super) fn request_frame(shared: &Shared) {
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
