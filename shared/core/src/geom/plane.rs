//! Planes `n . p + d = 0` and their least-squares fit (paper Sec. 3.2, Eq. 4).

use crate::geom::linalg::{mean_and_covariance, symmetric_eigen3};
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// A plane `n . p + d = 0`, `|n| = 1`, the camera on the positive side.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Plane {
    pub normal: Vec3,
    pub offset: f32,
}

impl Plane {
    /// Signed distance (positive on the camera's side).
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        self.normal.dot(p) + self.offset
    }
    /// Orthogonal projection onto the plane.
    pub fn project(&self, p: Vec3) -> Vec3 {
        p - self.signed_distance(p) * self.normal
    }
    /// Ray parameter `t > 0` where `t * dir` (from the camera centre) meets the plane.
    pub fn intersect_ray(&self, dir: Vec3) -> Option<f32> {
        let den = self.normal.dot(dir);
        if den.abs() < 1e-9 {
            return None;
        }
        let t = -self.offset / den;
        (t > 0.0).then_some(t)
    }
    pub(crate) fn oriented_to_camera(mut self) -> Self {
        if self.offset < 0.0 {
            self.normal = -self.normal;
            self.offset = -self.offset;
        }
        self
    }
}

/// Constrained least-squares plane (paper Sec. 3.2, Eq. 4): minimises `sum (n . b + d)^2` subject
/// to `|n| = 1`; the solution is `n` = the eigenvector of the smallest eigenvalue of the points'
/// covariance and `d = -n . mean`. Oriented towards the camera. `None` for fewer than 3 points.
pub fn fit_plane_least_squares(points: &[Vec3]) -> Option<Plane> {
    fit_plane_indexed(points, None)
}

pub(crate) fn fit_plane_indexed(points: &[Vec3], idx: Option<&[usize]>) -> Option<Plane> {
    let (mean, c, _) = match idx {
        Some(ix) => mean_and_covariance(ix.iter().map(|&i| points[i]))?,
        None => mean_and_covariance(points.iter().copied())?,
    };
    let (_, vecs) = symmetric_eigen3(c);
    let n = vecs[0];
    Some(Plane { normal: n.as_vec3(), offset: (-n.dot(mean)) as f32 }.oriented_to_camera())
}
