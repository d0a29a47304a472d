//! Plane fitting and meshing: normals, RANSAC + least squares, denoising, labels, meshes.

use crate::geom::camera::PinholeCamera;
use crate::geom::linalg::{mean_and_covariance, symmetric_eigen3};
use crate::geom::mesh::{Mesh, PbrMaterial, Rgba8Image};
use crate::geom::plane::{fit_plane_indexed, Plane};
use crate::geom::pose::Similarity;
use crate::scene::{Asset, AssetKind};
use glam::{Quat, Vec2, Vec3};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use serde::{Deserialize, Serialize};
use std::num::NonZero;

/// Errors of background plane fitting.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanesError {
    #[error("need at least {needed} finite points, got {got}")]
    TooFewPoints { needed: usize, got: usize },
    #[error("{points} points but {colors} colours")]
    ColourCount { points: usize, colors: usize },
    #[error("no contact observation hit a background plane")]
    NoContactHit,
    #[error("invalid scale {0}")]
    BadScale(f32),
    #[error("placing a plane with the layout loss: {0}")]
    Layout(String),
}

/// How a plane's inliers become a polygon.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum PlaneOutline {
    /// Occupancy grid of `cell_m` (grown so that the grid has at most `max_cells` per side).
    OccupancyGrid { cell_m: f32, max_cells: u32 },
    /// Convex hull of the projected inliers.
    ConvexHull,
}

/// Settings of [`fit_background_planes`]. The paper (Sec. 3.2) gives the steps but no numbers;
/// the values below are ours, for metric depth of indoor scenes.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneFitConfig {
    /// Points are subsampled (uniform stride) to at most this many before fitting.
    pub max_points: usize,
    /// Neighbours for PCA normals.
    pub normal_neighbours: usize,
    /// Points whose neighbourhood has surface variation `l0 / (l0 + l1 + l2)` above this are
    /// treated as edges and left out of the normal partition.
    pub max_surface_variation: f32,
    /// Angular radius of a normal cluster (degrees).
    pub normal_cluster_angle_deg: f32,
    /// RANSAC hypotheses per plane.
    pub ransac_iterations: usize,
    /// RANSAC / refinement inlier distance (metres).
    pub inlier_threshold_m: f32,
    /// Rounds of least-squares refinement (Eq. 4) with re-collected inliers.
    pub refine_rounds: usize,
    /// Smallest plane, as a share of the (subsampled) points, and absolute.
    pub min_plane_fraction: f32,
    pub min_plane_points: usize,
    /// At most this many planes.
    pub max_planes: usize,
    /// Planes whose normals differ by less than this (degrees) and whose offsets differ by less
    /// than twice the inlier threshold are merged.
    pub merge_angle_deg: f32,
    pub outline: PlaneOutline,
    /// Known up direction in the camera frame (e.g. from the depth prior); otherwise it is
    /// estimated from the largest plane within `up_search_angle_deg` of the camera's -y.
    pub up_hint: Option<Vec3>,
    pub up_search_angle_deg: f32,
    /// A plane whose normal is within this angle of up / down / horizontal gets that class.
    pub label_angle_deg: f32,
    /// The lowest up-facing plane is the floor when it lies at least this far below the camera
    /// (a standing person holds a camera about 1.5 m up); otherwise it is a table.
    pub min_floor_distance_m: f32,
    /// Deterministic seed of RANSAC.
    pub seed: u64,
}

impl Default for PlaneFitConfig {
    fn default() -> Self {
        Self {
            max_points: 60_000,
            normal_neighbours: 16,
            max_surface_variation: 0.05,
            normal_cluster_angle_deg: 20.0,
            ransac_iterations: 300,
            inlier_threshold_m: 0.01,
            refine_rounds: 3,
            min_plane_fraction: 0.03,
            min_plane_points: 200,
            max_planes: 8,
            merge_angle_deg: 5.0,
            outline: PlaneOutline::OccupancyGrid { cell_m: 0.02, max_cells: 160 },
            up_hint: None,
            up_search_angle_deg: 60.0,
            label_angle_deg: 30.0,
            min_floor_distance_m: 1.0,
            seed: 0x5eed,
        }
    }
}

/// Semantic class of a background plane from its normal relative to gravity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlaneLabel {
    Floor,
    Table,
    Wall,
    Ceiling,
    Other,
}

impl PlaneLabel {
    pub fn name(self) -> &'static str {
        match self {
            PlaneLabel::Floor => "floor",
            PlaneLabel::Table => "table",
            PlaneLabel::Wall => "wall",
            PlaneLabel::Ceiling => "ceiling",
            PlaneLabel::Other => "plane",
        }
    }
}

/// One fitted background plane and its asset.
#[derive(Debug, Clone, PartialEq)]
pub struct BackgroundPlane {
    pub plane: Plane,
    pub label: PlaneLabel,
    /// Indices of the inliers into the input point slice.
    pub inliers: Vec<usize>,
    /// The inliers projected onto the plane (denoised), camera frame: the layout optimiser's
    /// target points for this asset.
    pub points: Vec<Vec3>,
    /// Colours of `points` (empty when none were given).
    pub colors: Vec<[f32; 3]>,
    /// Planar textured polygon mesh in the camera frame (pose = identity).
    pub mesh: Mesh,
    /// RMS distance of the inliers to the plane before denoising (metres).
    pub rms_m: f32,
    /// Pose of `mesh` in the camera frame: the identity when fitted, then what
    /// [`place_background_planes`](crate::scene::planes::place_background_planes) found with the layout loss (paper Sec. 3.2, Eq. 1).
    pub camera_from_object: Similarity,
}

impl BackgroundPlane {
    /// The plane as a scene asset (the mesh is in camera space; `camera_from_object` is the
    /// identity unless [`place_background_planes`](crate::scene::planes::place_background_planes) moved it).
    pub fn to_asset(&self, id: &str) -> Asset {
        Asset {
            id: id.to_owned(),
            name: self.label.name().to_owned(),
            kind: AssetKind::Background,
            label: None,
            mesh: self.mesh.clone(),
            camera_from_object: self.camera_from_object,
        }
    }
}

/// Output of [`fit_background_planes`].
#[derive(Debug, Clone, PartialEq)]
pub struct BackgroundResult {
    /// Planes, largest first.
    pub planes: Vec<BackgroundPlane>,
    /// Up direction (against gravity) in the camera frame.
    pub up_in_camera: Vec3,
    /// Number of points used after subsampling.
    pub points_used: usize,
}

/// Per-point PCA normal (oriented towards the camera) and surface variation
/// `l0 / (l0 + l1 + l2)`, from the `k` nearest neighbours.
///
/// # Errors
/// [`PlanesError::TooFewPoints`] with fewer than 3 points or a non-finite point.
pub fn estimate_normals(points: &[Vec3], k: usize) -> Result<Vec<(Vec3, f32)>, PlanesError> {
    if points.len() < 3 || points.iter().any(|p| !p.is_finite()) {
        return Err(PlanesError::TooFewPoints { needed: 3, got: points.len() });
    }
    let raw: Vec<[f32; 3]> = points.iter().map(|p| p.to_array()).collect();
    let tree: ImmutableKdTree<f32, u32, 3, 32> = ImmutableKdTree::new_from_slice(&raw);
    let k = NonZero::new(k.clamp(3, points.len())).ok_or(PlanesError::TooFewPoints { needed: 3, got: points.len() })?;
    let mut out = Vec::with_capacity(points.len());
    for p in points {
        let nn = tree.nearest_n::<SquaredEuclidean>(&p.to_array(), k);
        let Some((_, c, _)) = mean_and_covariance(nn.iter().map(|m| points[m.item as usize])) else {
            out.push((Vec3::ZERO, 1.0));
            continue;
        };
        let (vals, vecs) = symmetric_eigen3(c);
        let sum = vals[0].max(0.0) + vals[1].max(0.0) + vals[2].max(0.0);
        let variation = if sum > 0.0 { (vals[0].max(0.0) / sum) as f32 } else { 1.0 };
        let mut n = vecs[0].as_vec3();
        if n.dot(*p) > 0.0 {
            n = -n;
        }
        out.push((n, variation));
    }
    Ok(out)
}

/// A tiny deterministic generator (SplitMix64) for RANSAC sampling.
struct SplitMix(u64);
impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Fits the background planes (paper Sec. 3.2, see the module docs for the steps).
///
/// `colors` (linear RGB 0..1, one per point) are optional; `texture` is the object-free photo
/// used as the planes' base colour texture (UVs come from `camera` either way).
///
/// # Errors
/// [`PlanesError`] when there are too few finite points or the colour count is wrong.
pub fn fit_background_planes(
    points: &[Vec3],
    colors: Option<&[[f32; 3]]>,
    camera: &PinholeCamera,
    texture: Option<&Rgba8Image>,
    config: &PlaneFitConfig,
) -> Result<BackgroundResult, PlanesError> {
    if let Some(c) = colors {
        if c.len() != points.len() {
            return Err(PlanesError::ColourCount { points: points.len(), colors: c.len() });
        }
    }
    // Finite points, subsampled by a uniform stride.
    let finite: Vec<usize> = (0..points.len()).filter(|&i| points[i].is_finite() && points[i].z > 0.0).collect();
    let stride = finite.len().div_ceil(config.max_points.max(1)).max(1);
    let used: Vec<usize> = finite.iter().copied().step_by(stride).collect();
    let needed = config.min_plane_points.max(3);
    if used.len() < needed {
        return Err(PlanesError::TooFewPoints { needed, got: used.len() });
    }
    let pts: Vec<Vec3> = used.iter().map(|&i| points[i]).collect();
    let normals = estimate_normals(&pts, config.normal_neighbours)?;
    let min_points = config.min_plane_points.max((config.min_plane_fraction * pts.len() as f32) as usize).max(3);
    let cos_cluster = config.normal_cluster_angle_deg.to_radians().cos();
    let thr = config.inlier_threshold_m;
    let mut rng = SplitMix(config.seed);

    // 1. Partition by normal direction: greedy mode seeking on the sphere.
    let mut free: Vec<usize> = (0..pts.len())
        .filter(|&i| normals[i].1 <= config.max_surface_variation && normals[i].0 != Vec3::ZERO)
        .collect();
    let mut clusters: Vec<Vec<usize>> = Vec::new();
    while free.len() >= min_points && clusters.len() < 4 * config.max_planes {
        let probe: Vec<usize> = (0..free.len().min(2000)).map(|_| free[rng.below(free.len())]).collect();
        let support = |dir: Vec3| probe.iter().filter(|&&i| normals[i].0.dot(dir) > cos_cluster).count();
        let mut best = (0usize, Vec3::ZERO);
        for _ in 0..64 {
            let cand = normals[free[rng.below(free.len())]].0;
            let s = support(cand);
            if s > best.0 {
                best = (s, cand);
            }
        }
        // Mean-shift steps towards the mode.
        let mut dir = best.1;
        for _ in 0..5 {
            let sum: Vec3 = probe.iter().map(|&i| normals[i].0).filter(|n| n.dot(dir) > cos_cluster).sum();
            dir = sum.normalize_or(dir);
        }
        let (members, rest): (Vec<usize>, Vec<usize>) =
            free.iter().partition(|&&i| normals[i].0.dot(dir) > cos_cluster);
        if members.len() < min_points {
            break;
        }
        clusters.push(members);
        free = rest;
    }

    // 2. Sequential RANSAC inside each normal cluster, then Eq. 4 refinement.
    let mut found: Vec<(Plane, Vec<usize>)> = Vec::new();
    for cluster in &clusters {
        let mut remaining = cluster.clone();
        while remaining.len() >= min_points && found.len() < 2 * config.max_planes {
            let mut best: Option<(usize, Plane)> = None;
            for _ in 0..config.ransac_iterations {
                let (a, b, c) = (
                    pts[remaining[rng.below(remaining.len())]],
                    pts[remaining[rng.below(remaining.len())]],
                    pts[remaining[rng.below(remaining.len())]],
                );
                let n = (b - a).cross(c - a);
                if n.length_squared() < 1e-12 {
                    continue;
                }
                let n = n.normalize();
                let plane = Plane { normal: n, offset: -n.dot(a) }.oriented_to_camera();
                let count = remaining.iter().filter(|&&i| plane.signed_distance(pts[i]).abs() < thr).count();
                if best.as_ref().is_none_or(|b| count > b.0) {
                    best = Some((count, plane));
                }
            }
            let Some((count, mut plane)) = best else { break };
            if count < min_points {
                break;
            }
            let mut inliers: Vec<usize> =
                remaining.iter().copied().filter(|&i| plane.signed_distance(pts[i]).abs() < thr).collect();
            for _ in 0..config.refine_rounds {
                if let Some(p) = fit_plane_indexed(&pts, Some(&inliers)) {
                    plane = p;
                }
                inliers = remaining.iter().copied().filter(|&i| plane.signed_distance(pts[i]).abs() < thr).collect();
            }
            if inliers.len() < min_points {
                break;
            }
            let taken: std::collections::HashSet<usize> = inliers.iter().copied().collect();
            remaining.retain(|i| !taken.contains(i));
            found.push((plane, inliers));
        }
    }

    // 3. Merge near-duplicates, then collect every inlier among all used points (edge points
    //    excluded from the normal partition still lie on their plane), largest first.
    found.sort_by_key(|f| std::cmp::Reverse(f.1.len()));
    let cos_merge = config.merge_angle_deg.to_radians().cos();
    let mut merged: Vec<(Plane, Vec<usize>)> = Vec::new();
    for (plane, inl) in found {
        if let Some(m) = merged
            .iter_mut()
            .find(|m| m.0.normal.dot(plane.normal) > cos_merge && (m.0.offset - plane.offset).abs() < 2.0 * thr)
        {
            m.1.extend(inl);
            if let Some(p) = fit_plane_indexed(&pts, Some(&m.1)) {
                m.0 = p;
            }
        } else {
            merged.push((plane, inl));
        }
    }
    merged.truncate(config.max_planes);
    let mut owner = vec![usize::MAX; pts.len()];
    let mut best_dist = vec![f32::INFINITY; pts.len()];
    for (k, (plane, _)) in merged.iter().enumerate() {
        for i in 0..pts.len() {
            let d = plane.signed_distance(pts[i]).abs();
            let normal_ok = normals[i].0.dot(plane.normal) > cos_cluster || normals[i].1 > config.max_surface_variation;
            if d < thr && d < best_dist[i] && normal_ok {
                best_dist[i] = d;
                owner[i] = k;
            }
        }
    }

    // 4. Up direction and labels.
    let up = match config.up_hint {
        Some(u) => u.normalize_or(-Vec3::Y),
        None => {
            let cos_up = config.up_search_angle_deg.to_radians().cos();
            merged.iter().find(|(p, _)| p.normal.dot(-Vec3::Y) > cos_up).map_or(-Vec3::Y, |(p, _)| p.normal)
        }
    };
    let cos_label = config.label_angle_deg.to_radians().cos();
    let sin_label = config.label_angle_deg.to_radians().sin();
    let mut labels: Vec<PlaneLabel> = merged
        .iter()
        .map(|(p, _)| {
            let c = p.normal.dot(up);
            if c > cos_label {
                PlaneLabel::Table
            } else if c < -cos_label {
                PlaneLabel::Ceiling
            } else if c.abs() < sin_label {
                PlaneLabel::Wall
            } else {
                PlaneLabel::Other
            }
        })
        .collect();
    // The lowest up-facing plane (largest distance below the camera) is the floor if far enough.
    if let Some(k) = (0..merged.len())
        .filter(|&k| labels[k] == PlaneLabel::Table)
        .max_by(|&a, &b| merged[a].0.offset.total_cmp(&merged[b].0.offset))
    {
        if merged[k].0.offset >= config.min_floor_distance_m {
            labels[k] = PlaneLabel::Floor;
        }
    }

    // 5. Denoise, mesh, texture.
    let mut planes = Vec::new();
    for (k, (plane, _)) in merged.iter().enumerate() {
        let members: Vec<usize> = (0..pts.len()).filter(|&i| owner[i] == k).collect();
        if members.len() < min_points {
            continue;
        }
        let plane = fit_plane_indexed(&pts, Some(&members)).unwrap_or(*plane);
        let rms =
            (members.iter().map(|&i| plane.signed_distance(pts[i]).powi(2)).sum::<f32>() / members.len() as f32).sqrt();
        let projected: Vec<Vec3> = members.iter().map(|&i| plane.project(pts[i])).collect();
        let mesh = plane_mesh(&plane, &projected, camera, texture, config.outline, labels[k]);
        planes.push(BackgroundPlane {
            plane,
            label: labels[k],
            inliers: members.iter().map(|&i| used[i]).collect(),
            colors: colors.map_or_else(Vec::new, |c| members.iter().map(|&i| c[used[i]]).collect()),
            points: projected,
            mesh,
            rms_m: rms,
            camera_from_object: Similarity::new(Quat::IDENTITY, Vec3::ZERO, 1.0),
        });
    }
    planes.sort_by_key(|p| std::cmp::Reverse(p.points.len()));
    Ok(BackgroundResult { planes, up_in_camera: up, points_used: pts.len() })
}

/// In-plane orthonormal basis `(origin, e1, e2)` with `e1 x e2 = n`; `e1` follows the camera's x
/// axis where possible.
fn plane_basis(plane: &Plane) -> (Vec3, Vec3, Vec3) {
    let n = plane.normal;
    let origin = -plane.offset * n;
    let seed = if n.dot(Vec3::X).abs() < 0.9 { Vec3::X } else { Vec3::Y };
    let e1 = (seed - n * n.dot(seed)).normalize_or(Vec3::X);
    let e2 = n.cross(e1);
    (origin, e1, e2)
}

/// Meshes projected inliers as a planar polygon, front face towards the camera.
fn plane_mesh(
    plane: &Plane,
    projected: &[Vec3],
    camera: &PinholeCamera,
    texture: Option<&Rgba8Image>,
    outline: PlaneOutline,
    label: PlaneLabel,
) -> Mesh {
    let (origin, e1, e2) = plane_basis(plane);
    let uv: Vec<Vec2> = projected.iter().map(|p| Vec2::new((*p - origin).dot(e1), (*p - origin).dot(e2))).collect();
    let mut coords: Vec<Vec2> = Vec::new();
    let mut indices: Vec<u32> = Vec::new();
    match outline {
        PlaneOutline::ConvexHull => {
            let hull = convex_hull(&uv);
            if hull.len() >= 3 {
                coords = hull;
                for i in 1..coords.len() as u32 - 1 {
                    indices.extend_from_slice(&[0, i, i + 1]);
                }
            }
        }
        PlaneOutline::OccupancyGrid { cell_m, max_cells } => {
            let lo = uv.iter().fold(Vec2::splat(f32::INFINITY), |a, &b| a.min(b));
            let hi = uv.iter().fold(Vec2::splat(f32::NEG_INFINITY), |a, &b| a.max(b));
            if lo.is_finite() && hi.is_finite() {
                let ext = hi - lo;
                let cell = cell_m.max(ext.max_element() / max_cells.max(1) as f32).max(1e-6);
                let gw = ((ext.x / cell).floor() as usize + 1).max(1);
                let gh = ((ext.y / cell).floor() as usize + 1).max(1);
                let mut occ = crate::geom::image2d::Mask::new(gw as u32, gh as u32);
                for p in &uv {
                    let i = (((p.x - lo.x) / cell) as usize).min(gw - 1);
                    let j = (((p.y - lo.y) / cell) as usize).min(gh - 1);
                    occ.set(i as u32, j as u32, true);
                }
                // Closing by one cell bridges gaps between sparse samples; keep the cells that were
                // occupied or are enclosed by the closing.
                let occ = occ.dilate(1).erode(1).union(&occ);
                let mut corner = vec![u32::MAX; (gw + 1) * (gh + 1)];
                let mut vid = |i: usize, j: usize, coords: &mut Vec<Vec2>| -> u32 {
                    let k = j * (gw + 1) + i;
                    if corner[k] == u32::MAX {
                        corner[k] = coords.len() as u32;
                        coords.push(lo + Vec2::new(i as f32, j as f32) * cell);
                    }
                    corner[k]
                };
                for j in 0..gh {
                    for i in 0..gw {
                        if !occ.get(i as u32, j as u32) {
                            continue;
                        }
                        let a = vid(i, j, &mut coords);
                        let b = vid(i + 1, j, &mut coords);
                        let c = vid(i + 1, j + 1, &mut coords);
                        let d = vid(i, j + 1, &mut coords);
                        indices.extend_from_slice(&[a, b, c, a, c, d]);
                    }
                }
            }
        }
    }
    let positions: Vec<Vec3> = coords.iter().map(|c| origin + c.x * e1 + c.y * e2).collect();
    let uvs: Vec<Vec2> = positions
        .iter()
        .map(|p| {
            let px = camera.project(*p).unwrap_or(Vec2::ZERO);
            Vec2::new((px.x + 0.5) / camera.width as f32, (px.y + 0.5) / camera.height as f32)
        })
        .collect();
    let normals = vec![plane.normal; positions.len()];
    let material = PbrMaterial {
        name: label.name().to_owned(),
        base_color_factor: [1.0; 4],
        base_color_texture: texture.cloned(),
        roughness_factor: 0.9,
        double_sided: true,
        ..PbrMaterial::default()
    };
    Mesh { positions, normals, uvs, colors: Vec::new(), indices, material }
}

/// Convex hull (Andrew's monotone chain), counter-clockwise.
pub fn convex_hull(points: &[Vec2]) -> Vec<Vec2> {
    let mut p: Vec<Vec2> = points.iter().copied().filter(|q| q.is_finite()).collect();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: Vec2, a: Vec2, b: Vec2| (a - o).perp_dot(b - o);
    let mut hull: Vec<Vec2> = Vec::with_capacity(2 * p.len());
    for &q in &p {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
            hull.pop();
        }
        hull.push(q);
    }
    let lower = hull.len() + 1;
    for &q in p.iter().rev().skip(1) {
        while hull.len() >= lower && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
            hull.pop();
        }
        hull.push(q);
    }
    hull.pop();
    hull
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::geom::plane::fit_plane_least_squares;

    #[test]
    fn least_squares_plane_exact() {
        let n = Vec3::new(0.2, -0.9, -0.3).normalize();
        let d = 0.8;
        let (_, e1, e2) = plane_basis(&Plane { normal: n, offset: d });
        let pts: Vec<Vec3> =
            (0..100).map(|i| -d * n + (i % 10) as f32 * 0.1 * e1 + (i / 10) as f32 * 0.07 * e2).collect();
        let p = fit_plane_least_squares(&pts).unwrap();
        assert!(p.normal.dot(n) > 1.0 - 1e-6 && (p.offset - d).abs() < 1e-5, "{p:?}");
    }

    #[test]
    fn hull_of_square() {
        let pts = [Vec2::ZERO, Vec2::X, Vec2::ONE, Vec2::Y, Vec2::splat(0.5)];
        assert_eq!(convex_hull(&pts).len(), 4);
    }
}
