//! Point sets (positions with optional unit normals) and their basic statistics.

use crate::geom::nn::{KdTree3, NnError};
use crate::geom::pose::Similarity;
use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

/// A point cloud. `normals` is empty or has one unit normal per point.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PointSet {
    pub points: Vec<Vec3>,
    pub normals: Vec<Vec3>,
}

/// Errors of point-set checks.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PointSetError {
    #[error("point set is empty")]
    Empty,
    #[error("point set has {normals} normals for {points} points")]
    NormalCount { points: usize, normals: usize },
    #[error("point set has a non-finite coordinate")]
    NonFinite,
}

impl PointSet {
    pub fn new(points: Vec<Vec3>) -> Self {
        Self { points, normals: Vec::new() }
    }

    pub fn with_normals(points: Vec<Vec3>, normals: Vec<Vec3>) -> Self {
        Self { points, normals }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    pub fn has_normals(&self) -> bool {
        !self.normals.is_empty() && self.normals.len() == self.points.len()
    }

    /// Checks non-emptiness, finiteness and the normal count.
    ///
    /// # Errors
    /// [`PointSetError`] describing the first problem found.
    pub fn validate(&self) -> Result<(), PointSetError> {
        if self.points.is_empty() {
            return Err(PointSetError::Empty);
        }
        if !self.normals.is_empty() && self.normals.len() != self.points.len() {
            return Err(PointSetError::NormalCount { points: self.points.len(), normals: self.normals.len() });
        }
        if self.points.iter().chain(&self.normals).any(|p| !p.is_finite()) {
            return Err(PointSetError::NonFinite);
        }
        Ok(())
    }

    pub fn centroid(&self) -> Option<Vec3> {
        centroid(&self.points)
    }

    /// Applies a similarity to points and normals.
    pub fn transformed(&self, t: &Similarity) -> PointSet {
        PointSet {
            points: self.points.iter().map(|&p| t.transform_point(p)).collect(),
            normals: self.normals.iter().map(|&n| t.transform_normal(n)).collect(),
        }
    }
}

/// Mean of the points; `None` when empty.
pub fn centroid(points: &[Vec3]) -> Option<Vec3> {
    if points.is_empty() {
        return None;
    }
    Some(points.iter().copied().sum::<Vec3>() / points.len() as f32)
}

/// Covariance matrix of the points about their centroid (`None` when empty).
pub fn covariance(points: &[Vec3]) -> Option<Mat3> {
    let c = centroid(points)?;
    let mut m = [[0.0f64; 3]; 3];
    for p in points {
        let d = (*p - c).as_dvec3().to_array();
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v += d[i] * d[j];
            }
        }
    }
    let n = points.len() as f64;
    Some(Mat3::from_cols_array_2d(&m.map(|r| r.map(|v| (v / n) as f32))))
}

/// Eigen-decomposition of a symmetric 3x3 matrix, eigenvalues descending, eigenvectors as the
/// matching columns (f32 front of the one Jacobi solver, [`crate::geom::linalg::symmetric_eigen3`]).
pub fn symmetric_eigen(m: Mat3) -> (Vec3, Mat3) {
    let a = m.to_cols_array_2d().map(|c| c.map(f64::from));
    let (vals, vecs) = crate::geom::linalg::symmetric_eigen3(a);
    let vals = Vec3::new(vals[2] as f32, vals[1] as f32, vals[0] as f32);
    (vals, Mat3::from_cols(vecs[2].as_vec3(), vecs[1].as_vec3(), vecs[0].as_vec3()))
}

/// Median distance from each point to its nearest other point (a point-spacing estimate).
///
/// # Errors
/// [`NnError`] when the set is empty or non-finite.
pub fn median_spacing(points: &[Vec3]) -> Result<f32, NnError> {
    let tree = KdTree3::new(points)?;
    if points.len() < 2 {
        return Ok(0.0);
    }
    let mut d: Vec<f32> =
        points.iter().map(|&p| tree.nearest_k(p, 2).get(1).map_or(0.0, |n| n.distance_sq.sqrt())).collect();
    let mid = d.len() / 2;
    d.select_nth_unstable_by(mid, f32::total_cmp);
    Ok(d[mid])
}

/// Normals estimated by PCA over the `k` nearest neighbours, oriented away from the centroid
/// (right for convex-ish shapes; a documented approximation for point-only assets).
///
/// # Errors
/// [`NnError`] when the set is empty or non-finite.
pub fn estimate_normals(points: &[Vec3], k: usize) -> Result<Vec<Vec3>, NnError> {
    let tree = KdTree3::new(points)?;
    let c = centroid(points).unwrap_or(Vec3::ZERO);
    Ok(points
        .iter()
        .map(|&p| {
            let nbrs: Vec<Vec3> = tree.nearest_k(p, k.max(3)).iter().map(|n| points[n.index]).collect();
            let n = covariance(&nbrs).map_or(Vec3::Z, |cov| symmetric_eigen(cov).1.z_axis).normalize_or(Vec3::Z);
            if n.dot(p - c) < 0.0 {
                -n
            } else {
                n
            }
        })
        .collect())
}

/// Statistical outlier removal: drops points whose mean distance to their `k` nearest neighbours
/// exceeds the global mean of that quantity by more than `std_ratio` standard deviations.
/// Returns the kept indices.
///
/// # Errors
/// [`NnError`] when the set is empty or non-finite.
pub fn statistical_outlier_filter(points: &[Vec3], k: usize, std_ratio: f32) -> Result<Vec<usize>, NnError> {
    let tree = KdTree3::new(points)?;
    let mean_d: Vec<f32> = points
        .iter()
        .map(|&p| {
            let nb = tree.nearest_k(p, k + 1);
            let s: f32 = nb.iter().skip(1).map(|n| n.distance_sq.sqrt()).sum();
            s / (nb.len().saturating_sub(1)).max(1) as f32
        })
        .collect();
    let n = mean_d.len() as f32;
    let mu = mean_d.iter().sum::<f32>() / n;
    let sd = (mean_d.iter().map(|d| (d - mu) * (d - mu)).sum::<f32>() / n).sqrt();
    let limit = mu + std_ratio * sd;
    Ok((0..points.len()).filter(|&i| mean_d[i] <= limit).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigen_of_diagonal_and_rotated() {
        let (vals, vecs) = symmetric_eigen(Mat3::from_diagonal(Vec3::new(1.0, 5.0, 3.0)));
        assert!((vals - Vec3::new(5.0, 3.0, 1.0)).length() < 1e-5);
        assert!(vecs.x_axis.dot(Vec3::Y).abs() > 0.999);
        let r = Mat3::from_euler(glam::EulerRot::XYZ, 0.4, -0.3, 1.0);
        let m = r * Mat3::from_diagonal(Vec3::new(4.0, 2.0, 1.0)) * r.transpose();
        let (vals, vecs) = symmetric_eigen(m);
        assert!((vals - Vec3::new(4.0, 2.0, 1.0)).length() < 1e-4);
        for k in 0..3 {
            let v = vecs.col(k);
            assert!((m * v - vals[k] * v).length() < 1e-4);
        }
    }

    #[test]
    fn normals_of_a_sphere_point_outwards() {
        let mesh = crate::geom::mesh::Mesh::uv_sphere(1.0, 32, 16);
        let pts = crate::geom::sampling::sample_surface(&mesh, 2000, 5).unwrap().points;
        let normals = estimate_normals(&pts, 10).unwrap();
        for (p, n) in pts.iter().zip(&normals) {
            assert!(n.dot(p.normalize()) > 0.9);
        }
    }

    #[test]
    fn outlier_filter_drops_far_points() {
        let mut pts: Vec<Vec3> =
            (0..400).map(|i| Vec3::new((i % 20) as f32 * 0.01, (i / 20) as f32 * 0.01, 0.0)).collect();
        pts.push(Vec3::new(5.0, 5.0, 5.0));
        let kept = statistical_outlier_filter(&pts, 8, 2.0).unwrap();
        assert!(!kept.contains(&400));
        assert!(kept.len() >= 390);
    }
}
