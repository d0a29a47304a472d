//! Area-weighted surface sampling of meshes and seeded subsampling of point sets.
//!
//! Randomness comes from a ChaCha8 generator seeded by the caller, so results are reproducible
//! and no OS entropy is needed (wasm32).

use crate::geom::mesh::{triangle_area, Mesh};
use crate::geom::pointcloud::PointSet;
use glam::Vec3;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Errors of sampling.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SamplingError {
    #[error("mesh has no triangle of positive area")]
    ZeroArea,
    #[error("invalid mesh: {0}")]
    Mesh(#[from] crate::geom::mesh::MeshError),
}

/// A uniform float in [0, 1) from 24 random bits.
#[inline]
pub(crate) fn unit_f32(rng: &mut impl RngCore) -> f32 {
    (rng.next_u32() >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// Samples `count` points uniformly over the mesh surface (triangles picked with probability
/// proportional to their area, then a uniform barycentric point). Each point carries the unit
/// geometric normal of its triangle (counter-clockwise winding = outside).
///
/// # Errors
/// [`SamplingError`] when the mesh is invalid or has zero area.
pub fn sample_surface(mesh: &Mesh, count: usize, seed: u64) -> Result<PointSet, SamplingError> {
    mesh.validate()?;
    let mut cumulative = Vec::with_capacity(mesh.triangle_count());
    let mut total = 0.0f64;
    for t in 0..mesh.triangle_count() {
        total += f64::from(triangle_area(mesh.triangle(t)));
        cumulative.push(total);
    }
    if total.is_nan() || total <= 0.0 {
        return Err(SamplingError::ZeroArea);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = PointSet { points: Vec::with_capacity(count), normals: Vec::with_capacity(count) };
    for _ in 0..count {
        let r = f64::from(unit_f32(&mut rng)) * total;
        let t = cumulative.partition_point(|&c| c <= r).min(cumulative.len() - 1);
        let [a, b, c] = mesh.triangle(t);
        let (r1, r2) = (unit_f32(&mut rng).sqrt(), unit_f32(&mut rng));
        let p = a * (1.0 - r1) + b * (r1 * (1.0 - r2)) + c * (r1 * r2);
        out.points.push(p);
        out.normals.push((b - a).cross(c - a).normalize_or(Vec3::Z));
    }
    Ok(out)
}

/// A seeded random subset of `count` points without replacement (all points when the set is
/// not larger than `count`). Normals follow their points.
/// The triangles of `mesh` that face the camera (the origin of the camera frame) when posed by
/// `camera_from_object`, as a mesh in the object's frame (positions and UVs kept, unused
/// vertices kept too); `None` when no triangle faces it. No occlusion test: for a closed mesh this
/// is the side a depth map can see, the model that matches a depth target of its visible
/// surface (a relief mesh's front, built from that very depth).
pub fn camera_facing_part(mesh: &Mesh, camera_from_object: &crate::geom::pose::Similarity) -> Option<Mesh> {
    let posed: Vec<Vec3> = mesh.positions.iter().map(|&p| camera_from_object.transform_point(p)).collect();
    let mut indices = Vec::new();
    for t in mesh.indices.chunks_exact(3) {
        let [a, b, c] = [posed[t[0] as usize], posed[t[1] as usize], posed[t[2] as usize]];
        if (b - a).cross(c - a).dot(-a) > 0.0 {
            indices.extend_from_slice(t);
        }
    }
    (!indices.is_empty()).then(|| Mesh { indices, ..mesh.clone() })
}

/// The points (camera frame) whose projection through `camera` falls on `mask` (the pixels of
/// the instance that the photo shows); all of them when fewer than `min_kept` would remain.
/// With [`camera_facing_part`], the model of a depth target that sees only the visible surface:
/// parts hidden by other objects (an amodal mesh's completed region) have no target points.
pub fn points_seen_in_mask(
    points: &[Vec3],
    camera: &crate::geom::camera::PinholeCamera,
    mask: &crate::geom::image2d::Mask,
    min_kept: usize,
) -> Vec<Vec3> {
    let kept: Vec<Vec3> = points
        .iter()
        .copied()
        .filter(|&p| camera.project(p).is_some_and(|px| mask.get_or_false(px.x.round() as i64, px.y.round() as i64)))
        .collect();
    if kept.len() < min_kept {
        points.to_vec()
    } else {
        kept
    }
}

/// A mask of the pixels that `points` (camera frame) project to, grown by `grow_px`: the
/// visible region of an instance given its depth points.
pub fn projected_mask(
    points: &[Vec3],
    camera: &crate::geom::camera::PinholeCamera,
    grow_px: u32,
) -> crate::geom::image2d::Mask {
    let mut m = crate::geom::image2d::Mask::new(camera.width, camera.height);
    for &p in points {
        if let Some(px) = camera.project(p) {
            let (x, y) = (px.x.round() as i64, px.y.round() as i64);
            if x >= 0 && y >= 0 && x < i64::from(camera.width) && y < i64::from(camera.height) {
                m.set(x as u32, y as u32, true);
            }
        }
    }
    if grow_px > 0 {
        m.dilate(grow_px)
    } else {
        m
    }
}

pub fn subsample(set: &PointSet, count: usize, seed: u64) -> PointSet {
    if set.len() <= count {
        return set.clone();
    }
    let idx = sample_indices(set.len(), count, seed);
    PointSet {
        points: idx.iter().map(|&i| set.points[i]).collect(),
        normals: if set.has_normals() { idx.iter().map(|&i| set.normals[i]).collect() } else { Vec::new() },
    }
}

/// `count` distinct indices below `n` (partial Fisher-Yates), in increasing order.
pub fn sample_indices(n: usize, count: usize, seed: u64) -> Vec<usize> {
    let count = count.min(n);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut all: Vec<usize> = (0..n).collect();
    for i in 0..count {
        let j = i + (rng.next_u64() % (n - i) as u64) as usize;
        all.swap(i, j);
    }
    all.truncate(count);
    all.sort_unstable();
    all
}

/// Samples points on a point set "surface": a seeded subset when it is larger than `count`,
/// the set itself otherwise.
pub fn sample_points(set: &PointSet, count: usize, seed: u64) -> PointSet {
    subsample(set, count, seed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_lie_on_the_box_and_are_area_weighted() {
        let half = Vec3::new(1.0, 2.0, 3.0);
        let mesh = Mesh::cuboid(half);
        let s = sample_surface(&mesh, 20_000, 7).unwrap();
        assert_eq!(s.len(), 20_000);
        let mut on_z_faces = 0;
        for (p, n) in s.points.iter().zip(&s.normals) {
            let on_face = ((p.abs() - half).abs().min_element()) < 1e-4;
            assert!(on_face && (p.abs() - half).max_element() < 1e-4, "{p} not on the box");
            // Normal points outwards.
            assert!(n.dot(*p) > 0.0);
            if (p.z.abs() - 3.0).abs() < 1e-4 {
                on_z_faces += 1;
            }
        }
        // z faces: 2 * (2 x 4) = 16 of total area 88.
        let frac = on_z_faces as f32 / 20_000.0;
        assert!((frac - 16.0 / 88.0).abs() < 0.015, "z-face fraction {frac}");
        // Deterministic for a seed.
        assert_eq!(sample_surface(&mesh, 10, 7).unwrap().points, s.points[..10].to_vec());
    }

    #[test]
    fn zero_area_is_an_error() {
        let m = Mesh { positions: vec![Vec3::ZERO, Vec3::X, Vec3::X * 2.0], indices: vec![0, 1, 2], ..Mesh::default() };
        assert_eq!(sample_surface(&m, 10, 0).unwrap_err(), SamplingError::ZeroArea);
    }

    #[test]
    fn subsample_is_distinct() {
        let idx = sample_indices(100, 30, 3);
        assert_eq!(idx.len(), 30);
        assert!(idx.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(sample_indices(5, 30, 3), vec![0, 1, 2, 3, 4]);
    }
}
