//! Which model points count in the model-to-target halves: facing the camera, in the image, not
//! occluded by other surfaces, not hidden by the model itself (see [`VisibilityConfig`]).

use super::config::VisibilityConfig;
use super::loss::Prepared;
use super::problem::Occlusion;
use crate::geom::camera::MIN_DEPTH_M;
use glam::{Quat, Vec2, Vec3};

impl Prepared {
    /// The visible mask under the current pose (see [`VisibilityConfig`]).
    pub(super) fn visibility(
        &self,
        p: &[Vec3],
        rot: Quat,
        scale: f32,
        cfg: &VisibilityConfig,
        occ: Option<&Occlusion<'_>>,
    ) -> Vec<bool> {
        self.visibility_with(p, rot, scale, cfg, occ, self.observed.as_ref())
    }

    /// A camera-frame point's pixel, when it is in front of the camera and inside the image.
    pub(super) fn image_pixel(&self, q: Vec3) -> Option<Vec2> {
        let cam = &self.camera;
        if q.z <= MIN_DEPTH_M {
            return None;
        }
        let px = Vec2::new(cam.fx * q.x / q.z + cam.cx, cam.fy * q.y / q.z + cam.cy);
        cam.contains(px).then_some(px)
    }

    /// The nearest pixel `(x, y)` of `px` and its index in the image (clamped to the image).
    pub(super) fn pixel_index(&self, px: Vec2) -> (i64, i64, usize) {
        let cam = &self.camera;
        let (xi, yi) = (px.x.round() as i64, px.y.round() as i64);
        let idx = (yi.clamp(0, i64::from(cam.height) - 1) as usize) * (cam.width as usize)
            + xi.clamp(0, i64::from(cam.width) - 1) as usize;
        (xi, yi, idx)
    }

    /// Model points that can appear in the silhouette: in the image, in front of the camera and
    /// not behind another surface outside the instance mask.
    pub(super) fn silhouette_visibility(
        &self,
        p: &[Vec3],
        cfg: &VisibilityConfig,
        occ: Option<&Occlusion<'_>>,
    ) -> Vec<bool> {
        p.iter()
            .map(|&q| {
                let Some(px) = self.image_pixel(q) else { return false };
                occ.is_none_or(|o| {
                    let (xi, yi, idx) = self.pixel_index(px);
                    o.instance_mask[idx] || !occluded(o, xi, yi, q.z, cfg)
                })
            })
            .collect()
    }

    pub(super) fn visibility_with(
        &self,
        p: &[Vec3],
        rot: Quat,
        scale: f32,
        cfg: &VisibilityConfig,
        occ: Option<&Occlusion<'_>>,
        observed: Option<&Vec<bool>>,
    ) -> Vec<bool> {
        let cam = &self.camera;
        let n = p.len();
        let mut vis: Vec<bool> = (0..n)
            .map(|i| {
                let q = p[i];
                let Some(px) = self.image_pixel(q) else { return false };
                if cfg.use_normals && !self.normals.is_empty() {
                    let nrm = rot * self.normals[i];
                    if nrm.dot(q.normalize()) >= -cfg.min_facing_cos {
                        return false;
                    }
                }
                if let (Some(o), Some(observed)) = (occ, observed) {
                    let (xi, yi, idx) = self.pixel_index(px);
                    if o.instance_mask[idx] {
                        // On this instance: counted only where the sensor gave a target point
                        // (not in depth holes or the eroded rim).
                        if !observed[idx] {
                            return false;
                        }
                    } else if occluded(o, xi, yi, q.z, cfg) {
                        // Occluded. In front of the other surface it is a real error, kept.
                        return false;
                    }
                }
                true
            })
            .collect();
        if cfg.zbuffer {
            let z_mean = p.iter().map(|q| q.z).sum::<f32>() / n.max(1) as f32;
            let footprint_px = cam.fx * scale * self.spacing / z_mean.max(MIN_DEPTH_M);
            let cell = (cfg.cell_size_factor * footprint_px).max(1.0);
            let gw = ((cam.width as f32 / cell).ceil() as usize).max(1);
            let gh = ((cam.height as f32 / cell).ceil() as usize).max(1);
            let mut zmin = vec![f32::INFINITY; gw * gh];
            let cell_of = |q: Vec3| -> usize {
                let u = (cam.fx * q.x / q.z + cam.cx) / cell;
                let v = (cam.fy * q.y / q.z + cam.cy) / cell;
                (v.max(0.0) as usize).min(gh - 1) * gw + (u.max(0.0) as usize).min(gw - 1)
            };
            // All in-front points occlude (also back-facing ones: they are real surface).
            for q in p.iter().filter(|q| q.z > MIN_DEPTH_M) {
                let c = cell_of(*q);
                zmin[c] = zmin[c].min(q.z);
            }
            let tol = cfg.depth_tolerance_factor * scale * self.spacing;
            for i in 0..n {
                if vis[i] && p[i].z > zmin[cell_of(p[i])] + tol {
                    vis[i] = false;
                }
            }
        }
        let count = vis.iter().filter(|&&v| v).count();
        if (count as f32) < cfg.min_visible_fraction * n as f32 || count == 0 {
            vis.fill(true);
        }
        vis
    }
}

/// Whether a point at depth `z` on pixel `(x, y)` (outside the instance) is hidden by the scene
/// surface there: more than `occlusion_tolerance_m` behind it, or, with
/// `free_space_margin_m`, not more than that margin in front of it.
fn occluded(o: &Occlusion<'_>, x: i64, y: i64, z: f32, cfg: &VisibilityConfig) -> bool {
    o.depth.valid_at(x, y).is_some_and(|d| match cfg.free_space_margin_m {
        Some(m) => z >= d - m,
        None => d < z - cfg.occlusion_tolerance_m,
    })
}
