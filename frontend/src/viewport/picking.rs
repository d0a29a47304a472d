//! Screen <-> world (rays through CSS pixels, projection of world points) and selection by
//! click: the GPU id buffer first, the CPU ray test of core `edit::pick` as the fallback.

use glam::{Vec2, Vec3, Vec4};
use zeroscene_core::scene::edit;

use super::events::notify;
use super::frame::request_frame;
use super::state::{Shared, Viewport};
use crate::dom;

impl Viewport {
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
    pub(super) fn project(&self, p: Vec3) -> Option<Vec2> {
        let size = self.css_size();
        let view = self.view(size.x as u32, size.y as u32);
        let c = view.clip_from_world * p.extend(1.0);
        (c.w > 1e-6).then(|| Vec2::new((c.x / c.w + 1.0) * 0.5 * size.x, (1.0 - c.y / c.w) * 0.5 * size.y))
    }

    /// The visible asset under CSS pixel `(x, y)`.
    pub(super) fn pick(&self, x: f32, y: f32) -> Option<String> {
        let l = self.loaded.as_ref()?;
        let (origin, dir) = self.ray(x, y);
        let visible: Vec<_> = l.edit.scene.assets.iter().filter(|a| !l.hidden.contains(&a.id)).collect();
        let (i, _) =
            edit::pick(visible.iter().map(|a| (edit::world_from_object(&a.camera_from_object), &a.mesh)), origin, dir)?;
        Some(visible[i].id.clone())
    }
}

/// Selects the asset under CSS pixel `(x, y)` of the canvas from the GPU id buffer (read back
/// asynchronously); the CPU ray test answers when the GPU pick fails.
pub(super) fn select_by_gpu_pick(shared: &Shared, x: f32, y: f32) {
    let pending = {
        let mut guard = shared.borrow_mut();
        let v = &mut *guard;
        let (width, height) = (v.config.width, v.config.height);
        let css = v.css_size();
        let (px, py) =
            ((x / css.x * width as f32).floor().max(0.0) as u32, (y / css.y * height as f32).floor().max(0.0) as u32);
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
