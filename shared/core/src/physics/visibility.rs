//! What the input camera sees of each object: the vertices that lie on the nearest surface of
//! the whole scene drawn from the photo's camera. For a mesh lifted from one view these are the
//! photo's own pixels, which the correction must keep where they are; the rest (the guessed
//! back and sides, and what other objects hide) may yield.

use crate::geom::camera::PinholeCamera;
use crate::geom::pose::Similarity;
use crate::geom::unlit::{render_unlit, DrawItem, UnlitRender};
use crate::scene::{Asset, AssetKind, Scene};
use glam::Vec3;

/// A vertex is seen when its own asset's nearest surface at its pixel is no nearer than this
/// (metres, plus [`DEPTH_TOLERANCE_REL`] of its depth).
pub const DEPTH_TOLERANCE_M: f32 = 0.002;
/// Relative part of the depth tolerance (rasterised depth of relief grids, far objects).
pub const DEPTH_TOLERANCE_REL: f32 = 0.004;

/// Per asset of `scene` (in order): the vertices the input camera sees, in the asset's own
/// frame (so they follow the asset when it moves, and survive cuts of its hidden parts).
/// Empty for every asset when the scene has no input camera.
pub fn visible_points(scene: &Scene) -> Vec<Vec<Vec3>> {
    let Some(camera) = scene.camera else { return vec![Vec::new(); scene.assets.len()] };
    let render = input_view(scene, &camera);
    scene
        .assets
        .iter()
        .enumerate()
        .map(|(k, a)| {
            a.mesh
                .positions
                .iter()
                .copied()
                .filter(|&p| seen(&camera, &render, k as u32 + 1, a.camera_from_object.transform_point(p)))
                .collect()
        })
        .collect()
}

/// The scene drawn from its input camera, every asset with id `index + 1`.
fn input_view(scene: &Scene, camera: &PinholeCamera) -> UnlitRender {
    let items: Vec<DrawItem<'_>> = scene
        .assets
        .iter()
        .enumerate()
        .map(|(i, a)| DrawItem { mesh: &a.mesh, camera_from_object: a.camera_from_object, id: i as u32 + 1 })
        .collect();
    render_unlit(camera, &Similarity::default(), &items, [0, 0, 0, 0])
}

/// The input view of a scene before a change, to check what the change does to each asset's
/// pixels: a change keeps the view when the asset's pixels after cover at least `min_iou` IoU
/// of its pixels before and no more than `max_changed` of the image's pixels changed between
/// being the asset's and not (a large object may lose a small share of its pixels and still
/// change much of the image).
pub struct ViewCheck {
    camera: PinholeCamera,
    was: UnlitRender,
    min_iou: f32,
    max_changed: f32,
}

impl ViewCheck {
    /// `None` without an input camera.
    pub fn new(before: &Scene, min_iou: f32, max_changed: f32) -> Option<Self> {
        let camera = before.camera?;
        Some(Self { camera, was: input_view(before, &camera), min_iou, max_changed })
    }

    /// IoU of asset `k`'s pixels in `scene`'s input view with its pixels before (1 when it had
    /// none), and the share of the image's pixels that changed.
    pub fn change(&self, scene: &Scene, k: usize) -> (f32, f32) {
        self.change_in(&input_view(scene, &self.camera), k)
    }

    fn change_in(&self, now: &UnlitRender, k: usize) -> (f32, f32) {
        let id = k as u32 + 1;
        let (mut inter, mut union) = (0usize, 0usize);
        for (a, b) in self.was.ids.iter().zip(&now.ids) {
            let (a, b) = (*a == id, *b == id);
            inter += usize::from(a && b);
            union += usize::from(a || b);
        }
        let iou = if union == 0 { 1.0 } else { inter as f32 / union as f32 };
        (iou, (union - inter) as f32 / self.was.ids.len().max(1) as f32)
    }

    fn passes(&self, (iou, changed): (f32, f32)) -> bool {
        iou >= self.min_iou && changed <= self.max_changed
    }

    /// Whether asset `k` of `scene` keeps its pixels from before (see the type's docs).
    pub fn keeps(&self, scene: &Scene, k: usize) -> bool {
        self.passes(self.change(scene, k))
    }

    /// The input-view gate: every foreground asset of `after` (the same assets as `before`,
    /// the assets of the scene this check was made from, in the same order, some moved or cut)
    /// that does not keep its pixels (see the type's docs) is put back as it was in `before`;
    /// repeated while putting one back changes another's pixels (at most 4 rounds). Returns the
    /// indices put back; none when the asset lists differ.
    pub fn gate(&self, before: &[Asset], after: &mut Scene) -> Vec<usize> {
        if before.len() != after.assets.len() {
            return Vec::new();
        }
        let mut back = Vec::new();
        for _ in 0..4 {
            let now = input_view(after, &self.camera);
            let mut changed = false;
            for (k, (a, b)) in after.assets.iter_mut().zip(before).enumerate() {
                if a.kind != AssetKind::Foreground || back.contains(&k) {
                    continue;
                }
                if a.mesh == b.mesh && a.camera_from_object == b.camera_from_object {
                    continue;
                }
                if !self.passes(self.change_in(&now, k)) {
                    *a = b.clone();
                    back.push(k);
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        back
    }
}

/// [`ViewCheck::gate`] of `after` against `before` with these thresholds; nothing happens
/// without an input camera.
pub fn view_gate(before: &Scene, after: &mut Scene, min_iou: f32, max_changed: f32) -> Vec<usize> {
    ViewCheck::new(before, min_iou, max_changed).map_or_else(Vec::new, |check| check.gate(&before.assets, after))
}

/// Whether the camera-frame point `p` of the asset drawn with `id` is seen: at its pixel of
/// `render`, or at one of the 8 around it (vertices on a silhouette's rim fall on either side
/// of it; steep surfaces change depth within a pixel), the nearest surface is the asset's own
/// and not nearer than `p` (beyond the tolerance). Another asset there, or the asset's own
/// nearer surface (its front, when `p` is on its back or on a side wall along the line of
/// sight) hides it.
fn seen(camera: &PinholeCamera, render: &UnlitRender, id: u32, p: Vec3) -> bool {
    let Some(px) = camera.project(p) else { return false };
    if !camera.contains(px) {
        return false;
    }
    let (w, h) = (camera.width as i64, camera.height as i64);
    let (x, y) = (px.x as i64, px.y as i64);
    let tol = DEPTH_TOLERANCE_M + DEPTH_TOLERANCE_REL * p.z;
    (-1..=1).any(|dy| {
        (-1..=1).any(|dx| {
            let (u, v) = (x + dx, y + dy);
            if u < 0 || v < 0 || u >= w || v >= h {
                return false;
            }
            let k = (v * w + u) as usize;
            render.ids[k] == id && render.depth[k] >= p.z - tol
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::mesh::Mesh;
    use crate::scene::{Asset, AssetKind};

    fn asset(id: &str, mesh: Mesh, at: Vec3) -> Asset {
        Asset {
            id: id.into(),
            name: id.into(),
            kind: AssetKind::Foreground,
            label: None,
            mesh,
            camera_from_object: Similarity { translation: at, ..Similarity::default() },
        }
    }

    #[test]
    fn the_front_of_a_box_is_seen_and_its_back_and_what_it_hides_are_not() {
        let camera = PinholeCamera::from_fov_y(50f32.to_radians(), 160, 120);
        let front = asset("front", Mesh::cuboid(Vec3::splat(0.05)), Vec3::new(0.0, 0.0, 1.0));
        let behind = asset("behind", Mesh::cuboid(Vec3::splat(0.03)), Vec3::new(0.0, 0.0, 1.5));
        let scene = Scene { camera: Some(camera), assets: vec![front, behind] };
        let vis = visible_points(&scene);
        // The box's camera-facing face is at z = -0.05 in its frame; its back at +0.05.
        assert!(!vis[0].is_empty());
        assert!(vis[0].iter().all(|p| p.z < 0.0), "{:?}", vis[0]);
        assert!(vis[0].iter().any(|p| (p.z + 0.05).abs() < 1e-4));
        // The small box straight behind is hidden entirely.
        assert!(vis[1].is_empty(), "{:?}", vis[1]);
        // Without a camera nothing is known.
        let blind = Scene { camera: None, ..scene };
        assert!(visible_points(&blind).iter().all(Vec::is_empty));
    }
}
