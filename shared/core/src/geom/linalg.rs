//! Small dense linear algebra: the symmetric 3x3 eigen-decomposition (the one Jacobi solver of
//! the crate: plane fits, PCA normals, principal axes) and the f64 mean and covariance it is fed.

use glam::{DVec3, Vec3};

/// Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations.
///
/// Returns the eigenvalues in ascending order and the matching unit eigenvectors.
pub fn symmetric_eigen3(m: [[f64; 3]; 3]) -> ([f64; 3], [DVec3; 3]) {
    let mut a = m;
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _sweep in 0..50 {
        let off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
        let scale = a[0][0] * a[0][0] + a[1][1] * a[1][1] + a[2][2] * a[2][2] + 2.0 * off;
        if off <= 1e-30 * scale.max(1e-300) || off == 0.0 {
            break;
        }
        for (p, q) in [(0usize, 1usize), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // A' = J^T A J with J the rotation in the (p, q) plane.
            for row in a.iter_mut() {
                let akp = row[p];
                let akq = row[q];
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (row_p, row_q) = (a[p], a[q]);
            for k in 0..3 {
                a[p][k] = c * row_p[k] - s * row_q[k];
                a[q][k] = s * row_p[k] + c * row_q[k];
            }
            for row in &mut v {
                let vkp = row[p];
                let vkq = row[q];
                row[p] = c * vkp - s * vkq;
                row[q] = s * vkp + c * vkq;
            }
        }
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| a[i][i].total_cmp(&a[j][j]));
    let vals = order.map(|i| a[i][i]);
    let vecs = order.map(|i| DVec3::new(v[0][i], v[1][i], v[2][i]).normalize_or(DVec3::Z));
    (vals, vecs)
}

/// Mean and covariance (f64) of points.
pub(crate) fn mean_and_covariance(points: impl Iterator<Item = Vec3> + Clone) -> Option<(DVec3, [[f64; 3]; 3], usize)> {
    let mut n = 0usize;
    let mut mean = DVec3::ZERO;
    for p in points.clone() {
        mean += p.as_dvec3();
        n += 1;
    }
    if n < 3 {
        return None;
    }
    mean /= n as f64;
    let mut c = [[0.0f64; 3]; 3];
    for p in points {
        let d = p.as_dvec3() - mean;
        let d = [d.x, d.y, d.z];
        for i in 0..3 {
            for j in 0..3 {
                c[i][j] += d[i] * d[j];
            }
        }
    }
    for row in &mut c {
        for v in row.iter_mut() {
            *v /= n as f64;
        }
    }
    Some((mean, c, n))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_matches_known_eigenvalues() {
        // Rotated diag(1, 2, 5).
        let r = glam::DMat3::from_quat(glam::DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -0.7, 1.1));
        let m = r * glam::DMat3::from_diagonal(DVec3::new(5.0, 1.0, 2.0)) * r.transpose();
        let a = [
            [m.x_axis.x, m.y_axis.x, m.z_axis.x],
            [m.x_axis.y, m.y_axis.y, m.z_axis.y],
            [m.x_axis.z, m.y_axis.z, m.z_axis.z],
        ];
        let (vals, vecs) = symmetric_eigen3(a);
        assert!(
            (vals[0] - 1.0).abs() < 1e-9 && (vals[1] - 2.0).abs() < 1e-9 && (vals[2] - 5.0).abs() < 1e-9,
            "{vals:?}"
        );
        assert!(vecs[0].dot(r.y_axis).abs() > 1.0 - 1e-9);
        assert!(vecs[2].dot(r.x_axis).abs() > 1.0 - 1e-9);
        // Already diagonal and repeated eigenvalues.
        let (vals, _) = symmetric_eigen3([[3.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, 1.0]]);
        assert_eq!(vals, [1.0, 3.0, 3.0]);
    }
}
