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
    /// The same plane with the camera (the origin) on its positive side.
    pub fn oriented_to_camera(mut self) -> Self {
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

/// The plane with the most points within `tol` (deterministic sampling), refined by least
/// squares on its inliers.
pub fn ransac_plane(points: &[Vec3], tol: f32) -> Option<Plane> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len();
    let mut best: Option<(usize, Plane)> = None;
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n as u64) as usize
    };
    for _ in 0..200 {
        let (a, b, c) = (points[next()], points[next()], points[next()]);
        let nrm = (b - a).cross(c - a);
        if nrm.length_squared() < 1e-12 {
            continue;
        }
        let nrm = nrm.normalize();
        let pl = Plane { normal: nrm, offset: -nrm.dot(a) };
        let count = points.iter().filter(|p| pl.signed_distance(**p).abs() <= tol).count();
        if best.as_ref().is_none_or(|(c0, _)| count > *c0) {
            best = Some((count, pl));
        }
    }
    let (_, pl) = best?;
    let inliers: Vec<Vec3> = points.iter().copied().filter(|p| pl.signed_distance(*p).abs() <= tol).collect();
    let refined = fit_plane_least_squares(&inliers).unwrap_or(pl);
    // Keep the sampled orientation.
    Some(if refined.normal.dot(pl.normal) < 0.0 {
        Plane { normal: -refined.normal, offset: -refined.offset }
    } else {
        refined
    })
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
