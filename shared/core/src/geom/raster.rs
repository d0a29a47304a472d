//! A small CPU depth rasteriser: renders posed triangle meshes into a depth map and an instance
//! label image through a pinhole camera (OpenCV convention). It is the exact reference for
//! synthetic test scenes (and for "depth rendered from ground truth" evaluation).
//!
//! Pixel (i, j) samples the ray through pixel centre (i, j) (see [`PinholeCamera`]); depth is
//! interpolated perspective-correctly (1/z linear in screen space). Triangles are two-sided.
//! Triangles with a vertex closer than `near_m` are skipped (no near-plane clipping).

use crate::geom::camera::PinholeCamera;
use crate::geom::depth::{DepthImage, LabelImage};
use crate::geom::mesh::Mesh;
use crate::geom::pose::Similarity;
use glam::{Vec2, Vec3};

/// One mesh to render, its pose and the label written where it is visible.
#[derive(Debug, Clone, Copy)]
pub struct RasterObject<'a> {
    pub mesh: &'a Mesh,
    pub camera_from_object: Similarity,
    pub label: u32,
}

/// Rendered depth (metres, 0 = empty) and labels (0 = background).
#[derive(Debug, Clone, PartialEq)]
pub struct RasterOutput {
    pub depth: DepthImage,
    pub labels: LabelImage,
}

/// Default near distance (metres) below which triangles are skipped.
pub const DEFAULT_NEAR_M: f32 = 1e-3;

/// Renders the objects with a z-buffer.
pub fn render_depth(camera: &PinholeCamera, objects: &[RasterObject<'_>]) -> RasterOutput {
    let (w, h) = (camera.width, camera.height);
    let mut depth = DepthImage::new(w, h);
    let mut labels = LabelImage::new(w, h);
    let mut zbuf = vec![f32::INFINITY; (w as usize) * (h as usize)];
    for obj in objects {
        let verts: Vec<Vec3> = obj.mesh.positions.iter().map(|&p| obj.camera_from_object.transform_point(p)).collect();
        for t in 0..obj.mesh.triangle_count() {
            let idx = &obj.mesh.indices[3 * t..3 * t + 3];
            let v = [verts[idx[0] as usize], verts[idx[1] as usize], verts[idx[2] as usize]];
            if v.iter().any(|p| p.z <= DEFAULT_NEAR_M) {
                continue;
            }
            let s: [Vec2; 3] =
                v.map(|p| Vec2::new(camera.fx * p.x / p.z + camera.cx, camera.fy * p.y / p.z + camera.cy));
            let area = edge(s[0], s[1], s[2]);
            if area.abs() < 1e-12 {
                continue;
            }
            let lo = s[0].min(s[1]).min(s[2]);
            let hi = s[0].max(s[1]).max(s[2]);
            let x0 = lo.x.ceil().max(0.0) as i64;
            let y0 = lo.y.ceil().max(0.0) as i64;
            let x1 = (hi.x.floor() as i64).min(i64::from(w) - 1);
            let y1 = (hi.y.floor() as i64).min(i64::from(h) - 1);
            let inv_z = v.map(|p| 1.0 / p.z);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let p = Vec2::new(x as f32, y as f32);
                    let b0 = edge(s[1], s[2], p) / area;
                    let b1 = edge(s[2], s[0], p) / area;
                    let b2 = 1.0 - b0 - b1;
                    if b0 < 0.0 || b1 < 0.0 || b2 < 0.0 {
                        continue;
                    }
                    let z = 1.0 / (b0 * inv_z[0] + b1 * inv_z[1] + b2 * inv_z[2]);
                    let i = (y as usize) * (w as usize) + x as usize;
                    if z < zbuf[i] {
                        zbuf[i] = z;
                        depth.depth_m[i] = z;
                        labels.labels[i] = obj.label;
                    }
                }
            }
        }
    }
    RasterOutput { depth, labels }
}

#[inline]
fn edge(a: Vec2, b: Vec2, p: Vec2) -> f32 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Quat;

    #[test]
    fn renders_a_facing_square_at_the_right_depth_and_size() {
        let cam = PinholeCamera::new(100.0, 100.0, 50.0, 50.0, 101, 101);
        let mesh = Mesh::cuboid(Vec3::new(0.5, 0.5, 0.5));
        let pose = Similarity::new(Quat::IDENTITY, Vec3::new(0.0, 0.0, 5.0), 1.0);
        let out = render_depth(&cam, &[RasterObject { mesh: &mesh, camera_from_object: pose, label: 3 }]);
        // Front face at z = 4.5 spans x in [-0.5, 0.5] -> pixels 50 +- 100*0.5/4.5 = +-11.1.
        assert!((out.depth.get(50, 50) - 4.5).abs() < 1e-4);
        assert_eq!(out.labels.get(50, 50), 3);
        assert_eq!(out.labels.get(61, 50), 3);
        assert_eq!(out.labels.get(62, 50), 0);
        assert_eq!(out.labels.get(39, 50), 3);
        assert_eq!(out.labels.get(38, 50), 0);
        let covered = out.labels.labels.iter().filter(|&&l| l == 3).count();
        assert_eq!(covered, 23 * 23);
    }

    #[test]
    fn sphere_depth_is_exact_at_centre_and_z_buffer_keeps_nearest() {
        let cam = PinholeCamera::new(200.0, 200.0, 64.0, 64.0, 128, 128);
        let sphere = Mesh::uv_sphere(1.0, 64, 32);
        let near = Similarity::new(Quat::IDENTITY, Vec3::new(0.0, 0.0, 4.0), 1.0);
        let far = Similarity::new(Quat::IDENTITY, Vec3::new(0.0, 0.0, 8.0), 2.0);
        let out = render_depth(
            &cam,
            &[
                RasterObject { mesh: &sphere, camera_from_object: far, label: 2 },
                RasterObject { mesh: &sphere, camera_from_object: near, label: 1 },
            ],
        );
        assert!((out.depth.get(64, 64) - 3.0).abs() < 5e-3);
        assert_eq!(out.labels.get(64, 64), 1);
        // Every rendered depth is on one of the spheres (tessellation error < 1%).
        for y in 0..128 {
            for x in 0..128 {
                let d = out.depth.get(x, y);
                if d > 0.0 {
                    let p = cam.unproject(Vec2::new(x as f32, y as f32), d);
                    let (c, r) =
                        if out.labels.get(x, y) == 1 { (near.translation, 1.0) } else { (far.translation, 2.0) };
                    assert!(((p - c).length() - r).abs() < 0.01 * r, "pixel {x},{y}");
                }
            }
        }
    }
}
