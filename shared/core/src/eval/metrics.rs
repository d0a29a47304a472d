//! Geometry and pose metrics (paper Sec. 4 "Quantitative comparison").
//!
//! - Chamfer distance: [`chamfer_distance`] is the sum of the two mean nearest-neighbour terms
//!   (see [`crate::geom::chamfer`]); pass [`DistanceKind::Plain`] for metres, `Squared` for m^2. The
//!   evaluation CLI reports the plain (metres) version and says so.
//! - F-score at a threshold tau: precision = fraction of predicted points within tau of the
//!   reference set, recall = fraction of reference points within tau of the prediction,
//!   F = 2PR / (P + R).
//! - Object level: per object; scene level: on the union of all objects' points.
//! - ADD-S (symmetric average distance): mean over the model points posed by the ground truth of
//!   the distance to the nearest model point posed by the prediction; ADD (non-symmetric) pairs
//!   points by index. Centroid error: distance between the posed model centroids. Scale error:
//!   `|S_pred / S_gt - 1|`. Rotation error: geodesic angle in degrees.

use crate::geom::chamfer::{chamfer_3d, DistanceKind};
use crate::geom::nn::{KdTree3, NnError};
use crate::geom::pointcloud::centroid;
use crate::geom::pose::{rotation_error_deg, Similarity};
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// Chamfer distance (both mean terms summed).
///
/// # Errors
/// [`NnError`] when a set is empty or non-finite.
pub fn chamfer_distance(a: &[Vec3], b: &[Vec3], kind: DistanceKind) -> Result<f32, NnError> {
    Ok(chamfer_3d(a, b, kind)?.total())
}

/// Precision, recall and F-score at a distance threshold (same units as the points).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FScore {
    pub threshold: f32,
    pub precision: f32,
    pub recall: f32,
    pub f_score: f32,
}

/// F-score of `predicted` against `reference` at `threshold`.
///
/// # Errors
/// [`NnError`] when a set is empty or non-finite.
pub fn f_score(predicted: &[Vec3], reference: &[Vec3], threshold: f32) -> Result<FScore, NnError> {
    let tp = KdTree3::new(predicted)?;
    let tr = KdTree3::new(reference)?;
    let t2 = threshold * threshold;
    let precision =
        predicted.iter().filter(|&&p| tr.nearest(p).distance_sq <= t2).count() as f32 / predicted.len() as f32;
    let recall = reference.iter().filter(|&&p| tp.nearest(p).distance_sq <= t2).count() as f32 / reference.len() as f32;
    let f = if precision + recall > 0.0 { 2.0 * precision * recall / (precision + recall) } else { 0.0 };
    Ok(FScore { threshold, precision, recall, f_score: f })
}

/// ADD-S: mean distance from each GT-posed model point to the nearest prediction-posed one.
///
/// # Errors
/// [`NnError`] when the model is empty or non-finite.
pub fn add_s(model_points: &[Vec3], predicted: &Similarity, ground_truth: &Similarity) -> Result<f32, NnError> {
    let pred: Vec<Vec3> = model_points.iter().map(|&p| predicted.transform_point(p)).collect();
    let tree = KdTree3::new(&pred)?;
    let s: f64 =
        model_points.iter().map(|&p| f64::from(tree.nearest(ground_truth.transform_point(p)).distance_sq.sqrt())).sum();
    Ok((s / model_points.len() as f64) as f32)
}

/// ADD: mean distance between corresponding posed model points.
pub fn add(model_points: &[Vec3], predicted: &Similarity, ground_truth: &Similarity) -> f32 {
    if model_points.is_empty() {
        return 0.0;
    }
    let s: f64 = model_points
        .iter()
        .map(|&p| f64::from(predicted.transform_point(p).distance(ground_truth.transform_point(p))))
        .sum();
    (s / model_points.len() as f64) as f32
}

/// Distance between the posed models' centres ([`object_centre`]).
pub fn centroid_error(model_points: &[Vec3], predicted: &Similarity, ground_truth: &Similarity) -> f32 {
    let c = object_centre(model_points);
    predicted.transform_point(c).distance(ground_truth.transform_point(c))
}

/// The centre of an object's shape: the centre of mass of its points' convex hull (the mean of
/// the points when they span no volume). Unlike the points' mean, it does not depend on how
/// densely each part is sampled, so every symmetry of the shape keeps it in place: a pose that
/// differs from the truth by a symmetry (a box turned half-way) has no centre error. The YCB-
/// Video point models are not sampled evenly: their means lie 3.5 mm (gelatin box) and 8.3 mm
/// (foam brick) from their boxes' centres, which made such poses 7-17 mm "off" (session 12).
pub fn object_centre(model_points: &[Vec3]) -> Vec3 {
    crate::geom::hull::ConvexHull::from_points(model_points)
        .map(|h| h.mass_properties().center_of_mass)
        .filter(|c| c.is_finite())
        .or_else(|| centroid(model_points))
        .unwrap_or(Vec3::ZERO)
}

/// Relative scale error `|S_pred / S_gt - 1|`.
pub fn scale_error(predicted: &Similarity, ground_truth: &Similarity) -> f32 {
    (predicted.scale / ground_truth.scale - 1.0).abs()
}

/// The largest distance between two points (exact, O(n^2); use on a few thousand points).
pub fn diameter(points: &[Vec3]) -> f32 {
    let mut best = 0.0f32;
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            best = best.max(a.distance_squared(*b));
        }
    }
    best.sqrt()
}

/// Geometric self-symmetries of a model: rotations `S` (object frame, about the centroid) that
/// map the model onto itself. Candidates are the rotations by 180, 120 and 90 degrees about each
/// principal axis, and every 30 degrees about an axis that also maps onto itself under 45
/// degrees (a body of revolution); each is refined by a few ICP steps of the model against
/// itself and kept when its mean nearest-neighbour distance is below `tolerance` (model units;
/// the evaluation uses 4 % of the diameter: scanned models are not exactly symmetric) and it
/// stayed within 10 degrees of its candidate. Always contains
/// the identity first. For symmetry-aware rotation errors of the symmetric YCB-Video and LM-O
/// objects (issue 19): texture could break the tie, the geometry-only layout cannot.
pub fn symmetry_rotations(points: &[Vec3], tolerance: f32) -> Vec<glam::Quat> {
    use glam::{Mat3, Quat};
    let mut out = vec![Quat::IDENTITY];
    let Some(c) = centroid(points) else { return out };
    let Some(cov) = crate::geom::pointcloud::covariance(points) else { return out };
    let m = [
        [f64::from(cov.x_axis.x), f64::from(cov.y_axis.x), f64::from(cov.z_axis.x)],
        [f64::from(cov.x_axis.y), f64::from(cov.y_axis.y), f64::from(cov.z_axis.y)],
        [f64::from(cov.x_axis.z), f64::from(cov.y_axis.z), f64::from(cov.z_axis.z)],
    ];
    let (_, axes) = crate::geom::linalg::symmetric_eigen3(m);
    let centred: Vec<Vec3> = points.iter().map(|&p| p - c).collect();
    let Ok(tree) = KdTree3::new(&centred) else { return out };
    let mean_gap = |q: Quat| -> f32 {
        let s: f64 = centred.iter().map(|&p| f64::from(tree.nearest(q * p).distance_sq.sqrt())).sum();
        (s / centred.len() as f64) as f32
    };
    // ICP of the model onto itself from `q`: rotation only (both sets are centred).
    let refine = |mut q: Quat| -> Quat {
        for _ in 0..15 {
            let mut h = Mat3::ZERO;
            for &p in &centred {
                let n = centred[tree.nearest(q * p).index];
                h += Mat3::from_cols(n * p.x, n * p.y, n * p.z);
            }
            // Orthogonal polar factor by Higham's iteration R <- (R + R^-T) / 2.
            let mut r = h * (1.0 / h.determinant().abs().cbrt().max(1e-20));
            for _ in 0..30 {
                r = (r + r.inverse().transpose()) * 0.5;
            }
            if r.determinant() <= 0.0 || !r.is_finite() {
                break;
            }
            q = Quat::from_mat3(&r).normalize();
        }
        q
    };
    let consider = |q: Quat, out: &mut Vec<Quat>| {
        let q0 = q;
        let q = refine(q);
        if mean_gap(q) <= tolerance
            && crate::geom::pose::rotation_error_deg(q, q0) < 10.0
            && !out.iter().any(|o| crate::geom::pose::rotation_error_deg(*o, q) < 5.0)
        {
            out.push(q);
        }
    };
    for axis in axes {
        let a = axis.as_vec3().normalize_or_zero();
        if a == Vec3::ZERO {
            continue;
        }
        let turn = |deg: f32| Quat::from_axis_angle(a, deg.to_radians());
        let revolution = [45.0f32, 135.0].iter().all(|&d| {
            let q = refine(turn(d));
            mean_gap(q) <= tolerance && crate::geom::pose::rotation_error_deg(q, turn(d)) < 10.0
        });
        let angles: Vec<f32> = if revolution {
            (1..12).map(|k| 30.0 * k as f32).collect()
        } else {
            vec![180.0, 120.0, 240.0, 90.0, 270.0]
        };
        for deg in angles {
            consider(turn(deg), &mut out);
        }
    }
    out
}

/// Rotation error (degrees) up to the model's symmetries: `min_S angle(R_pred, R_gt * S)`.
pub fn symmetric_rotation_error_deg(predicted: glam::Quat, ground_truth: glam::Quat, symmetries: &[glam::Quat]) -> f32 {
    symmetries
        .iter()
        .map(|s| rotation_error_deg(predicted, ground_truth * *s))
        .fold(rotation_error_deg(predicted, ground_truth), f32::min)
}

/// All pose metrics of one object.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseMetrics {
    pub add_s: f32,
    pub add: f32,
    /// ADD-S divided by the model diameter (under the GT scale).
    pub add_s_over_diameter: f32,
    pub centroid_error: f32,
    pub scale_error: f32,
    pub rotation_error_deg: f32,
    /// Chamfer distance (plain, same units as the camera frame) between the posed model sets.
    pub chamfer: f32,
    pub f_score: FScore,
}

/// Pose metrics of one object from its model points (object frame).
///
/// # Errors
/// [`NnError`] when the model is empty or non-finite.
pub fn pose_metrics(
    model_points: &[Vec3],
    predicted: &Similarity,
    ground_truth: &Similarity,
    f_threshold: f32,
) -> Result<PoseMetrics, NnError> {
    let adds = add_s(model_points, predicted, ground_truth)?;
    let d = diameter(model_points) * ground_truth.scale;
    let pred: Vec<Vec3> = model_points.iter().map(|&p| predicted.transform_point(p)).collect();
    let gt: Vec<Vec3> = model_points.iter().map(|&p| ground_truth.transform_point(p)).collect();
    Ok(PoseMetrics {
        add_s: adds,
        add: add(model_points, predicted, ground_truth),
        add_s_over_diameter: if d > 0.0 { adds / d } else { f32::INFINITY },
        centroid_error: centroid_error(model_points, predicted, ground_truth),
        scale_error: scale_error(predicted, ground_truth),
        rotation_error_deg: rotation_error_deg(predicted.rotation, ground_truth.rotation),
        chamfer: chamfer_distance(&pred, &gt, DistanceKind::Plain)?,
        f_score: f_score(&pred, &gt, f_threshold)?,
    })
}

/// Scene-level Chamfer (plain) and F-score on the union of the posed objects.
///
/// # Errors
/// [`NnError`] when the sets are empty or non-finite.
pub fn scene_metrics(
    objects: &[(&[Vec3], Similarity, Similarity)],
    f_threshold: f32,
) -> Result<(f32, FScore), NnError> {
    let mut pred = Vec::new();
    let mut gt = Vec::new();
    for (pts, p, g) in objects {
        pred.extend(pts.iter().map(|&x| p.transform_point(x)));
        gt.extend(pts.iter().map(|&x| g.transform_point(x)));
    }
    Ok((chamfer_distance(&pred, &gt, DistanceKind::Plain)?, f_score(&pred, &gt, f_threshold)?))
}

/// Instance segmentation against ground-truth visible masks (photo-fidelity issue): which
/// annotated objects are found, split or merged.
///
/// - an object is *recalled* when some predicted instance has IoU >= `recall_iou` with it;
/// - an object is *split* when two or more predicted instances each cover at least
///   [`SPLIT_MIN_COVER`] of it and lie mostly (more than half their pixels) on it;
/// - a predicted instance *merges* objects when it covers at least [`SPLIT_MIN_COVER`] of two
///   or more of them.
///
/// Only objects with more than `min_visible_px` visible pixels are scored.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InstanceScores {
    pub objects: Vec<ObjectInstanceScore>,
    pub scored: usize,
    pub recalled: usize,
    pub recall: f32,
    pub split: usize,
    /// Predicted instances that merge two or more scored objects.
    pub merging_instances: usize,
    pub predicted: usize,
}

/// One ground-truth object in [`InstanceScores`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObjectInstanceScore {
    pub id: u32,
    pub visible_px: usize,
    pub best_iou: f32,
    pub best_instance: Option<u32>,
    /// Predicted instances that each cover >= [`SPLIT_MIN_COVER`] of it and lie mostly on it.
    pub pieces: Vec<u32>,
}

/// Share of an object a piece must cover to count for a split or a merge.
pub const SPLIT_MIN_COVER: f32 = 0.1;

/// Scores `predicted` instance masks against `truth` (see [`InstanceScores`]).
pub fn instance_scores(
    predicted: &[(u32, &crate::geom::image2d::Mask)],
    truth: &[(u32, &crate::geom::image2d::Mask)],
    min_visible_px: usize,
    recall_iou: f32,
) -> InstanceScores {
    let mut objects = Vec::new();
    let areas: Vec<usize> = predicted.iter().map(|(_, m)| m.area()).collect();
    let mut covers_of: Vec<usize> = vec![0; predicted.len()];
    for (gid, g) in truth {
        let ga = g.area();
        if ga <= min_visible_px {
            continue;
        }
        let (mut best_iou, mut best_instance, mut pieces) = (0.0f32, None, Vec::new());
        for (k, (pid, p)) in predicted.iter().enumerate() {
            let inter = p.data.iter().zip(&g.data).filter(|(a, b)| **a && **b).count();
            if inter == 0 {
                continue;
            }
            let iou = inter as f32 / (ga + areas[k] - inter) as f32;
            if iou > best_iou {
                best_iou = iou;
                best_instance = Some(*pid);
            }
            let cover = inter as f32 / ga as f32;
            if cover >= SPLIT_MIN_COVER {
                covers_of[k] += 1;
                if 2 * inter > areas[k] {
                    pieces.push(*pid);
                }
            }
        }
        objects.push(ObjectInstanceScore { id: *gid, visible_px: ga, best_iou, best_instance, pieces });
    }
    let scored = objects.len();
    let recalled = objects.iter().filter(|o| o.best_iou >= recall_iou).count();
    InstanceScores {
        scored,
        recalled,
        recall: if scored == 0 { 1.0 } else { recalled as f32 / scored as f32 },
        split: objects.iter().filter(|o| o.pieces.len() >= 2).count(),
        merging_instances: covers_of.iter().filter(|&&c| c >= 2).count(),
        predicted: predicted.len(),
        objects,
    }
}

/// The similarity (rotation, translation, isotropic scale) that best maps `from` onto `to` for
/// paired points, in least squares (Umeyama's scale with Horn's quaternion rotation; the 4x4
/// eigenvector by power iteration on the shifted matrix). `None` for fewer than 3 pairs or
/// points all at one place.
pub fn fit_similarity(from: &[Vec3], to: &[Vec3]) -> Option<Similarity> {
    let n = from.len().min(to.len());
    if n < 3 {
        return None;
    }
    let cf = from[..n].iter().fold(glam::DVec3::ZERO, |a, p| a + p.as_dvec3()) / n as f64;
    let ct = to[..n].iter().fold(glam::DVec3::ZERO, |a, p| a + p.as_dvec3()) / n as f64;
    let mut s = [[0.0f64; 3]; 3];
    let mut var_f = 0.0f64;
    for k in 0..n {
        let a = from[k].as_dvec3() - cf;
        let b = to[k].as_dvec3() - ct;
        var_f += a.length_squared();
        let (aa, bb) = (a.to_array(), b.to_array());
        for r in 0..3 {
            for c in 0..3 {
                s[r][c] += aa[r] * bb[c];
            }
        }
    }
    if var_f < 1e-18 {
        return None;
    }
    let (sxx, sxy, sxz) = (s[0][0], s[0][1], s[0][2]);
    let (syx, syy, syz) = (s[1][0], s[1][1], s[1][2]);
    let (szx, szy, szz) = (s[2][0], s[2][1], s[2][2]);
    let nm = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let shift: f64 = nm.iter().flatten().map(|v| v.abs()).sum::<f64>() + 1e-12;
    let mut q = [1.0f64, 0.1, 0.1, 0.1];
    for _ in 0..500 {
        let mut nq = [0.0f64; 4];
        for r in 0..4 {
            nq[r] = shift * q[r] + (0..4).map(|c| nm[r][c] * q[c]).sum::<f64>();
        }
        let len = nq.iter().map(|v| v * v).sum::<f64>().sqrt();
        if len < 1e-300 {
            return None;
        }
        q = nq.map(|v| v / len);
    }
    // Horn's quaternion is (w, x, y, z).
    let rot = glam::DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize();
    let mut dot = 0.0f64;
    for k in 0..n {
        dot += (to[k].as_dvec3() - ct).dot(rot * (from[k].as_dvec3() - cf));
    }
    let scale = (dot / var_f).max(1e-9);
    let translation = ct - rot * cf * scale;
    Some(Similarity { rotation: rot.as_quat(), translation: translation.as_vec3(), scale: scale as f32 })
}

/// Similarity ICP: `iterations` rounds of nearest neighbours in both directions between
/// `moving` (transformed by the current estimate) and `fixed`, and [`fit_similarity`] on all the
/// pairs, from `start`. Both directions, so that a partial or thin prediction is not shrunk onto
/// the nearest part of the reference (one-way pairs pull its scale down). Returns the estimate
/// mapping `moving` onto `fixed`.
///
/// # Errors
/// [`NnError`] when a set is empty or non-finite.
pub fn similarity_icp(
    moving: &[Vec3],
    fixed: &[Vec3],
    start: Similarity,
    iterations: usize,
) -> Result<Similarity, NnError> {
    let tree = KdTree3::new(fixed)?;
    let mut est = start;
    for _ in 0..iterations {
        let moved: Vec<Vec3> = moving.iter().map(|p| est.transform_point(*p)).collect();
        let back = KdTree3::new(&moved)?;
        let mut from: Vec<Vec3> = moved.clone();
        let mut to: Vec<Vec3> = moved.iter().map(|p| fixed[tree.nearest(*p).index]).collect();
        for q in fixed {
            from.push(moved[back.nearest(*q).index]);
            to.push(*q);
        }
        let Some(step) = fit_similarity(&from, &to) else { break };
        est = step.compose(&est);
    }
    Ok(est)
}

#[cfg(test)]
mod tests {

    #[test]
    fn a_box_has_its_half_turns_as_symmetries_and_an_l_shape_none() {
        use crate::geom::mesh::Mesh;
        let cuboid =
            crate::geom::sampling::sample_surface(&Mesh::cuboid(Vec3::new(0.05, 0.03, 0.02)), 3000, 1).unwrap().points;
        let d = diameter(&cuboid);
        let sym = symmetry_rotations(&cuboid, 0.02 * d);
        assert_eq!(sym.len(), 4, "identity and three half turns");
        let turned = glam::Quat::from_rotation_z(std::f32::consts::PI) * glam::Quat::from_rotation_x(0.1);
        let err = symmetric_rotation_error_deg(turned, glam::Quat::IDENTITY, &sym);
        assert!((err - 0.1f32.to_degrees()).abs() < 0.5, "symmetric error {err}");
        let mut l = Mesh::cuboid(Vec3::new(0.08, 0.02, 0.03));
        let b = Mesh::cuboid(Vec3::new(0.02, 0.04, 0.03));
        let base = l.positions.len() as u32;
        l.positions.extend(b.positions.iter().map(|&p| p + Vec3::new(-0.06, 0.06, 0.0)));
        l.normals.extend(b.normals.iter().copied());
        l.uvs.extend(b.uvs.iter().copied());
        l.indices.extend(b.indices.iter().map(|&i| i + base));
        let pts = crate::geom::sampling::sample_surface(&l, 3000, 1).unwrap().points;
        assert_eq!(symmetry_rotations(&pts, 0.02 * diameter(&pts)).len(), 1, "only the identity");
    }
    use super::*;
    use glam::Quat;

    #[test]
    fn perfect_pose_has_zero_errors() {
        let pts = crate::geom::mesh::Mesh::cuboid(Vec3::new(0.1, 0.2, 0.05)).positions;
        let gt = Similarity::new(Quat::from_rotation_y(0.3), Vec3::new(0.0, 0.1, 1.0), 1.0);
        let m = pose_metrics(&pts, &gt, &gt, 0.01).unwrap();
        assert!(m.add_s < 1e-6 && m.add < 1e-6 && m.centroid_error < 1e-6 && m.scale_error < 1e-6);
        assert!(m.chamfer < 1e-6 && (m.f_score.f_score - 1.0).abs() < 1e-6);
    }

    #[test]
    fn translation_offset_is_measured() {
        let pts = crate::geom::mesh::Mesh::cuboid(Vec3::new(0.1, 0.2, 0.05)).positions;
        let gt = Similarity::new(Quat::IDENTITY, Vec3::new(0.0, 0.0, 1.0), 1.0);
        let pred = Similarity::new(Quat::IDENTITY, Vec3::new(0.01, 0.0, 1.0), 1.1);
        let m = pose_metrics(&pts, &pred, &gt, 0.005).unwrap();
        assert!((m.centroid_error - 0.01).abs() < 1e-5);
        assert!((m.scale_error - 0.1).abs() < 1e-5);
        assert!(m.add > m.add_s - 1e-6);
        assert!((diameter(&pts) - (0.2f32 * 0.2 + 0.4 * 0.4 + 0.1 * 0.1).sqrt()).abs() < 1e-5);
        assert!(m.f_score.f_score < 1.0);
    }

    #[test]
    fn a_half_turn_of_a_box_sampled_unevenly_has_no_centre_error() {
        // A 4 x 2 x 1 box's corners, and many more points on its +x end: their mean lies off
        // the box's centre, its hull's centre of mass does not.
        let mut pts = crate::geom::mesh::Mesh::cuboid(Vec3::new(0.2, 0.1, 0.05)).positions;
        for i in 0..200 {
            pts.push(Vec3::new(0.2, 0.1 * ((i % 20) as f32 / 9.5 - 1.0), 0.05 * ((i / 20) as f32 / 4.5 - 1.0)));
        }
        assert!(centroid(&pts).unwrap().x > 0.05);
        assert!(object_centre(&pts).length() < 1e-4, "{}", object_centre(&pts));
        let gt = Similarity::new(Quat::IDENTITY, Vec3::new(0.0, 0.0, 1.0), 1.0);
        let flipped = Similarity::new(Quat::from_rotation_z(std::f32::consts::PI), gt.translation, 1.0);
        assert!(centroid_error(&pts, &flipped, &gt) < 1e-4);
    }

    #[test]
    fn instance_scores_find_recall_splits_and_merges() {
        use crate::geom::image2d::Mask;
        let rect = |x0: u32, x1: u32| {
            let mut m = Mask::new(100, 10);
            for y in 0..10 {
                for x in x0..x1 {
                    m.set(x, y, true);
                }
            }
            m
        };
        let (a, b, c) = (rect(0, 30), rect(30, 60), rect(60, 100));
        // a found whole; b split in two halves; c merged with nothing but found.
        let (pa, pb1, pb2, pc) = (rect(0, 29), rect(30, 45), rect(45, 60), rect(60, 100));
        let s = instance_scores(&[(1, &pa), (2, &pb1), (3, &pb2), (4, &pc)], &[(10, &a), (11, &b), (12, &c)], 100, 0.5);
        // (half of b has IoU exactly 0.5: found, but b is still split.)
        assert_eq!((s.scored, s.recalled, s.split, s.merging_instances), (3, 3, 1, 0));
        assert_eq!(s.objects[1].pieces, vec![2, 3]);
        // One instance over a and b merges them (each at IoU 0.5); c is missed.
        let ab = rect(0, 60);
        let s = instance_scores(&[(1, &ab)], &[(10, &a), (11, &b), (12, &c)], 100, 0.5);
        assert_eq!((s.scored, s.recalled, s.split, s.merging_instances), (3, 2, 0, 1));
        // Objects at or below the size floor are not scored.
        assert_eq!(instance_scores(&[(1, &ab)], &[(10, &a), (12, &c)], 300, 0.5).scored, 1);
    }

    #[test]
    fn fits_and_icps_a_known_similarity() {
        let pts: Vec<Vec3> = (0..200)
            .map(|i| {
                let a = i as f32 * 0.37;
                Vec3::new(
                    a.sin() * (1.0 + 0.3 * (a * 1.7).cos()),
                    (a * 0.61).cos() * 0.8,
                    (a * 2.3).sin() * 0.5 + 0.01 * i as f32,
                )
            })
            .collect();
        let truth = Similarity {
            rotation: glam::Quat::from_euler(glam::EulerRot::XYZ, 0.3, -0.5, 0.2),
            translation: Vec3::new(0.4, -0.2, 1.5),
            scale: 1.3,
        };
        let moved: Vec<Vec3> = pts.iter().map(|p| truth.transform_point(*p)).collect();
        let fit = fit_similarity(&pts, &moved).unwrap();
        assert!((fit.scale - 1.3).abs() < 1e-4, "{fit:?}");
        assert!(fit.rotation.angle_between(truth.rotation) < 1e-3, "{fit:?}");
        assert!((fit.translation - truth.translation).length() < 1e-4, "{fit:?}");
        // ICP from a perturbed start converges to the same.
        let start = Similarity {
            rotation: glam::Quat::from_rotation_y(-0.45),
            translation: Vec3::new(0.35, -0.15, 1.4),
            scale: 1.2,
        };
        let icp = similarity_icp(&pts, &moved, start, 60).unwrap();
        let err: f32 = pts.iter().zip(&moved).map(|(p, q)| icp.transform_point(*p).distance(*q)).fold(0.0, f32::max);
        assert!(err < 1e-2, "ICP residual {err}: {icp:?}");
        assert!(fit_similarity(&pts[..2], &moved[..2]).is_none());
    }
}
