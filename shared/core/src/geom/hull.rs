//! Convex hulls in 3D and the mass properties of closed meshes: the colliders of the physics
//! correction ([`super::settle`]), of the drop test and of the simulator exports.
//!
//! [`ConvexHull::from_points`] is the incremental algorithm (Clarkson-Shor style, as in
//! O'Rourke's *Computational Geometry in C*, ch. 4) in f64: start from a non-degenerate
//! tetrahedron, add the remaining points farthest-first; each point outside the current hull
//! removes the faces it sees and joins the horizon to itself. Inputs above
//! [`MAX_HULL_INPUT`] points are thinned to the extreme points along a fixed set of directions
//! plus a voxel subsample first, so the cost stays bounded on dense meshes.
//!
//! Meshes from depth maps sit on pixel grids: many points are coplanar, collinear or repeated,
//! which breaks the horizon of a plain incremental hull (a pipeline relief mesh gave 5.9 million
//! "faces" for 3,776 vertices). As in qhull's `QJ` option, duplicates are merged and the points
//! are joggled first (a deterministic offset of at most 1e-6 of the extent per axis, 0.1 um on a
//! 10 cm object), so the construction sees points in general position; the result is checked
//! (closed, two faces per edge, Euler's `F = 2V - 4`) and rebuilt with a 10x larger joggle if
//! it is not. The hull keeps the input's own vertex positions; a face plane is taken from the
//! joggled construction only where the original triangle is degenerate.
//!
//! [`mass_properties`] integrates volume, centre of mass and the inertia tensor of a closed,
//! outward-oriented triangle mesh exactly (signed tetrahedra from the origin, Tonon 2004).

use glam::{DMat3, DVec3, Mat3, Vec3};
use serde::{Deserialize, Serialize};

/// Points considered by the hull after thinning (see the module doc).
pub const MAX_HULL_INPUT: usize = 4096;

/// A closed convex polytope: vertices, outward triangles and one plane per triangle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConvexHull {
    pub vertices: Vec<Vec3>,
    /// Counter-clockwise seen from outside (outward normals).
    pub triangles: Vec<[u32; 3]>,
    /// Per triangle: unit outward normal and offset, `n . p + d` is the signed distance.
    pub planes: Vec<(Vec3, f32)>,
}

impl ConvexHull {
    /// Hull of `points`; `None` when they span no volume (fewer than 4 points, or all within
    /// `1e-7` of a plane relative to their extent).
    pub fn from_points(points: &[Vec3]) -> Option<Self> {
        let pts: Vec<DVec3> = thin(points).into_iter().map(|p| p.as_dvec3()).filter(|p| p.is_finite()).collect();
        let pts = dedup(&pts);
        if !spans_volume(&pts) {
            return None;
        }
        let scale = extent(&pts);
        for (attempt, amount) in [1e-6, 1e-5, 1e-4].into_iter().enumerate() {
            let jog = joggle(&pts, amount * scale, attempt as u64);
            if let Some(h) = build(&pts, &jog) {
                if h.is_closed_manifold() {
                    return Some(h);
                }
            }
        }
        None
    }

    /// Whether every directed edge appears once with its twin, and `F = 2V - 4`.
    fn is_closed_manifold(&self) -> bool {
        let mut edges: Vec<(u32, u32)> =
            self.triangles.iter().flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])]).collect();
        edges.sort_unstable();
        let unique = edges.windows(2).all(|w| w[0] != w[1]);
        unique
            && self.triangles.len() + 4 == 2 * self.vertices.len()
            && edges.iter().all(|&(a, b)| edges.binary_search(&(b, a)).is_ok())
    }

    /// Signed distance of `p` to the hull: exact inside (negative, the distance to the nearest
    /// face) and a lower bound outside (the largest face-plane distance), which is exact wherever
    /// the nearest hull point lies inside a face.
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        self.planes.iter().map(|(n, d)| n.dot(p) + d).fold(f32::NEG_INFINITY, f32::max)
    }

    /// The hull as a closed triangle mesh (positions and indices).
    pub fn mesh_indices(&self) -> Vec<u32> {
        self.triangles.iter().flatten().copied().collect()
    }

    /// Volume, centre of mass and inertia at unit density.
    pub fn mass_properties(&self) -> MassProperties {
        mass_properties(&self.vertices, &self.mesh_indices(), 1.0)
    }

    /// The hull moved by `f` (a similarity: planes are recomputed).
    pub fn transformed(&self, f: impl Fn(Vec3) -> Vec3) -> Self {
        let vertices: Vec<Vec3> = self.vertices.iter().map(|&p| f(p)).collect();
        // A similarity maps a plane's normal as it maps a direction: n' = f(v + n) - f(v).
        let planes = self
            .triangles
            .iter()
            .zip(&self.planes)
            .map(|(t, (n, _))| {
                let v = self.vertices[t[0] as usize];
                let fv = vertices[t[0] as usize];
                let n2 = (f(v + *n) - fv).normalize_or(*n);
                (n2, -n2.dot(fv))
            })
            .collect();
        Self { vertices, triangles: self.triangles.clone(), planes }
    }

    /// The part of the hull on the side of the plane where `n . p + d >= 0` (with `n` unit),
    /// `None` when nothing with volume is left.
    pub fn clipped(&self, n: Vec3, d: f32) -> Option<Self> {
        let mut kept: Vec<Vec3> = self.vertices.iter().copied().filter(|p| n.dot(*p) + d >= 0.0).collect();
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (self.vertices[t[k] as usize], self.vertices[t[(k + 1) % 3] as usize]);
                let (da, db) = (n.dot(a) + d, n.dot(b) + d);
                if (da < 0.0) != (db < 0.0) {
                    kept.push(a + (b - a) * (da / (da - db)));
                }
            }
        }
        Self::from_points(&kept)
    }

    /// The hull cut into `cells` x `cells` columns along `axis` (a grid over its extent across
    /// the axis): a convex decomposition whose pieces fill the hull exactly, each with a share
    /// of every face that `axis` crosses. Empty cells are left out; `cells` <= 1 gives the hull.
    ///
    /// What it is for: a physics engine that takes a few vertices of a face as its contact patch
    /// (parry 0.31 takes a face's first four) rests a hull whose base is one face of many
    /// vertices on a sliver of its rim; columns spread the contact over the whole base.
    pub fn columns(&self, axis: Vec3, cells: usize) -> Vec<Self> {
        if cells <= 1 {
            return vec![self.clone()];
        }
        let u = axis.normalize_or(Vec3::Y).any_orthonormal_vector();
        let v = axis.normalize_or(Vec3::Y).cross(u);
        // Cut positions strictly inside the extent, so the outer cells keep the hull's own sides.
        let cuts = |dir: Vec3| {
            let (lo, hi) = self.extent_along(dir);
            (1..cells).map(|k| lo + (hi - lo) * k as f32 / cells as f32).collect::<Vec<f32>>()
        };
        // Slab k of `h` along `dir`: dir . p >= cuts[k - 1] (k > 0) and dir . p <= cuts[k].
        let slab = |h: &Self, dir: Vec3, cuts: &[f32], k: usize| -> Option<Self> {
            let mut piece = Some(h.clone());
            if k > 0 {
                piece = piece?.clipped(dir, -cuts[k - 1]);
            }
            if k < cuts.len() {
                piece = piece?.clipped(-dir, cuts[k]);
            }
            piece
        };
        let (cu, cv) = (cuts(u), cuts(v));
        let mut out = Vec::new();
        for i in 0..cells {
            let Some(strip) = slab(self, u, &cu, i) else { continue };
            for j in 0..cells {
                if let Some(piece) = slab(&strip, v, &cv, j) {
                    out.push(piece);
                }
            }
        }
        if out.is_empty() {
            out.push(self.clone());
        }
        out
    }

    /// Lowest and highest value of `dir . v` over the vertices.
    pub fn extent_along(&self, dir: Vec3) -> (f32, f32) {
        self.vertices
            .iter()
            .map(|v| dir.dot(*v))
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), x| (lo.min(x), hi.max(x)))
    }
}

/// Extreme points along 26 directions plus a voxel subsample, when there are too many points.
fn thin(points: &[Vec3]) -> Vec<Vec3> {
    if points.len() <= MAX_HULL_INPUT {
        return points.to_vec();
    }
    let mut out = Vec::with_capacity(MAX_HULL_INPUT + 26);
    for dx in -1..=1 {
        for dy in -1..=1 {
            for dz in -1..=1 {
                if dx == 0 && dy == 0 && dz == 0 {
                    continue;
                }
                let dir = Vec3::new(dx as f32, dy as f32, dz as f32);
                if let Some(p) = points.iter().copied().max_by(|a, b| dir.dot(*a).total_cmp(&dir.dot(*b))) {
                    out.push(p);
                }
            }
        }
    }
    // Voxel grid sized for about MAX_HULL_INPUT occupied surface cells: keep one point per cell.
    let (lo, hi) = crate::geom::mesh::bounds_of(points).unwrap_or((Vec3::ZERO, Vec3::ONE));
    let extent = (hi - lo).max_element().max(1e-9);
    let cells = ((MAX_HULL_INPUT / 6) as f32).sqrt().max(2.0);
    let cell = extent / cells;
    let mut seen = std::collections::HashSet::new();
    for p in points {
        let k = ((*p - lo) / cell).floor().as_ivec3();
        if seen.insert(k) {
            out.push(*p);
        }
    }
    out
}

struct Face {
    v: [usize; 3],
    n: DVec3,
    d: f64,
    alive: bool,
}

fn make_face(p: &[DVec3], v: [usize; 3]) -> Face {
    let n = (p[v[1]] - p[v[0]]).cross(p[v[2]] - p[v[0]]);
    let len = n.length();
    let n = if len > 0.0 { n / len } else { DVec3::ZERO };
    Face { v, n, d: -n.dot(p[v[0]]), alive: true }
}

fn extent(p: &[DVec3]) -> f64 {
    let (lo, hi) = p
        .iter()
        .fold((DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)), |(lo, hi), q| (lo.min(*q), hi.max(*q)));
    (hi - lo).max_element()
}

/// The points with repeats (within 1e-7 of the extent) removed.
fn dedup(p: &[DVec3]) -> Vec<DVec3> {
    let scale = extent(p);
    if scale.is_nan() || scale <= 0.0 {
        return p.to_vec();
    }
    let q = 1e-7 * scale;
    let mut seen = std::collections::HashSet::new();
    p.iter()
        .copied()
        .filter(|v| seen.insert(((v.x / q).round() as i64, (v.y / q).round() as i64, (v.z / q).round() as i64)))
        .collect()
}

/// Whether the points span a volume (not all within 1e-7 of the extent of one plane).
fn spans_volume(p: &[DVec3]) -> bool {
    initial_tetrahedron(p, 1e-7 * extent(p)).is_some()
}

/// Each point moved by a deterministic pseudo-random offset in `[-amount, amount]^3`.
fn joggle(p: &[DVec3], amount: f64, seed: u64) -> Vec<DVec3> {
    let mut state = 0x2545_f491_4f6c_dd1d_u64 ^ seed.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    p.iter().map(|v| *v + DVec3::new(next(), next(), next()) * amount).collect()
}

/// Two extreme points, the farthest from their line, the farthest from their plane; `None`
/// when the points are flat within `eps`.
fn initial_tetrahedron(p: &[DVec3], eps: f64) -> Option<[usize; 4]> {
    if p.len() < 4 || eps.is_nan() || eps < 0.0 {
        return None;
    }
    let i0 = (0..p.len()).min_by(|&a, &b| p[a].x.total_cmp(&p[b].x))?;
    let i1 =
        (0..p.len()).max_by(|&a, &b| (p[a] - p[i0]).length_squared().total_cmp(&(p[b] - p[i0]).length_squared()))?;
    let dir = (p[i1] - p[i0]).normalize_or_zero();
    let line_dist = |q: DVec3| {
        let w = q - p[i0];
        (w - dir * w.dot(dir)).length()
    };
    let i2 = (0..p.len()).max_by(|&a, &b| line_dist(p[a]).total_cmp(&line_dist(p[b])))?;
    if line_dist(p[i2]) <= eps {
        return None;
    }
    let n012 = (p[i1] - p[i0]).cross(p[i2] - p[i0]).normalize_or_zero();
    let i3 = (0..p.len()).max_by(|&a, &b| n012.dot(p[a] - p[i0]).abs().total_cmp(&n012.dot(p[b] - p[i0]).abs()))?;
    if n012.dot(p[i3] - p[i0]).abs() <= eps {
        return None;
    }
    Some([i0, i1, i2, i3])
}

/// The hull of the joggled points `p` (indices shared with `orig`), output at the original
/// positions.
fn build(orig: &[DVec3], p: &[DVec3]) -> Option<ConvexHull> {
    let scale = extent(p);
    if scale.is_nan() || scale <= 0.0 {
        return None;
    }
    // Joggled points are in general position: only rounding needs a margin.
    let eps = 1e-12 * scale;
    let [i0, i1, i2, i3] = initial_tetrahedron(p, eps)?;
    let n012 = (p[i1] - p[i0]).cross(p[i2] - p[i0]).normalize_or_zero();
    let mut faces: Vec<Face> = Vec::new();
    let base = if n012.dot(p[i3] - p[i0]) > 0.0 { [i0, i2, i1] } else { [i0, i1, i2] };
    faces.push(make_face(p, base));
    faces.push(make_face(p, [base[0], base[1], i3]));
    faces.push(make_face(p, [base[1], base[2], i3]));
    faces.push(make_face(p, [base[2], base[0], i3]));
    // The last three must face away from the base's opposite vertex: fix their winding.
    let centroid = (p[i0] + p[i1] + p[i2] + p[i3]) / 4.0;
    for f in faces.iter_mut() {
        if f.n.dot(centroid) + f.d > 0.0 {
            f.v.swap(1, 2);
            f.n = -f.n;
            f.d = -f.d;
        }
    }
    let used = [i0, i1, i2, i3];
    // Farthest-first order from the centroid makes most later points interior.
    let mut order: Vec<usize> = (0..p.len()).filter(|i| !used.contains(i)).collect();
    order.sort_by(|&a, &b| (p[b] - centroid).length_squared().total_cmp(&(p[a] - centroid).length_squared()));
    let mut alive_count = faces.len();
    for &i in &order {
        let q = p[i];
        let visible: Vec<usize> =
            (0..faces.len()).filter(|&f| faces[f].alive && faces[f].n.dot(q) + faces[f].d > eps).collect();
        if visible.is_empty() {
            continue;
        }
        // Horizon: directed edges of visible faces whose twin belongs to a non-visible face.
        let mut edges = std::collections::HashMap::new();
        for &f in &visible {
            let v = faces[f].v;
            for k in 0..3 {
                edges.insert((v[k], v[(k + 1) % 3]), ());
            }
        }
        // Sorted: the map's order is random per process, and the hull must not be.
        let mut horizon: Vec<(usize, usize)> =
            edges.keys().filter(|&&(a, b)| !edges.contains_key(&(b, a))).copied().collect();
        horizon.sort_unstable();
        for &f in &visible {
            faces[f].alive = false;
        }
        alive_count = alive_count + horizon.len() - visible.len();
        for (a, b) in horizon {
            faces.push(make_face(p, [a, b, i]));
        }
        if faces.len() > 2 * alive_count + 256 {
            // Compact dead faces once they outnumber the live ones: every point scans the list.
            faces.retain(|f| f.alive);
        }
    }
    let alive: Vec<&Face> = faces.iter().filter(|f| f.alive).collect();
    if alive.iter().any(|f| f.n == DVec3::ZERO) {
        return None;
    }
    let mut remap = std::collections::HashMap::new();
    let mut vertices = Vec::new();
    let mut triangles = Vec::with_capacity(alive.len());
    let mut planes = Vec::with_capacity(alive.len());
    for f in &alive {
        let mut t = [0u32; 3];
        for k in 0..3 {
            let next = vertices.len() as u32;
            t[k] = *remap.entry(f.v[k]).or_insert_with(|| {
                vertices.push(orig[f.v[k]].as_vec3());
                next
            });
        }
        triangles.push(t);
        // The original triangle's plane, or the joggled one where the original is degenerate.
        let (a, b, c) = (orig[f.v[0]], orig[f.v[1]], orig[f.v[2]]);
        let cross = (b - a).cross(c - a);
        let n = match cross.try_normalize() {
            Some(n) if n.dot(f.n) > 0.999 => n,
            _ => f.n,
        };
        planes.push((n.as_vec3(), (-n.dot(a)) as f32));
    }
    Some(ConvexHull { vertices, triangles, planes })
}

/// Volume, centre of mass and inertia of a solid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MassProperties {
    /// Cubic metres (for metre meshes).
    pub volume: f32,
    /// `density * volume`.
    pub mass: f32,
    pub center_of_mass: Vec3,
    /// Inertia tensor about the centre of mass, in the mesh's axes (kg m^2 for kg/m^3 density).
    pub inertia: Mat3,
}

/// Mass properties of the closed, outward-oriented triangle mesh `positions`/`indices` at
/// `density`; a mesh with negative signed volume (inward triangles) is taken as its mirror.
pub fn mass_properties(positions: &[Vec3], indices: &[u32], density: f32) -> MassProperties {
    let mut vol = 0.0f64;
    let mut first = DVec3::ZERO;
    // Second moments about the origin: integrals of x^2, y^2, z^2, xy, yz, zx.
    let mut second = [0.0f64; 6];
    for t in indices.chunks_exact(3) {
        let (a, b, c) = (
            positions[t[0] as usize].as_dvec3(),
            positions[t[1] as usize].as_dvec3(),
            positions[t[2] as usize].as_dvec3(),
        );
        let v6 = a.dot(b.cross(c));
        vol += v6 / 6.0;
        first += (a + b + c) * (v6 / 24.0);
        let s = a + b + c;
        for (k, (i, j)) in [(0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (2, 0)].into_iter().enumerate() {
            // Integral of x_i x_j over the tetrahedron (0, a, b, c).
            let sum = a[i] * a[j] + b[i] * b[j] + c[i] * c[j] + s[i] * s[j];
            second[k] += v6 / 120.0 * sum;
        }
    }
    let sign = if vol < 0.0 { -1.0 } else { 1.0 };
    let (vol, first) = (vol * sign, first * sign);
    let second = second.map(|x| x * sign);
    let com = if vol > 0.0 { first / vol } else { DVec3::ZERO };
    let rho = density as f64;
    let (xx, yy, zz, xy, yz, zx) = (second[0], second[1], second[2], second[3], second[4], second[5]);
    let origin =
        DMat3::from_cols(DVec3::new(yy + zz, -xy, -zx), DVec3::new(-xy, xx + zz, -yz), DVec3::new(-zx, -yz, xx + yy))
            * rho;
    // Parallel axis theorem back to the centre of mass.
    let m = rho * vol;
    let c = com;
    let shift = DMat3::from_cols(
        DVec3::new(c.y * c.y + c.z * c.z, -c.x * c.y, -c.x * c.z),
        DVec3::new(-c.x * c.y, c.x * c.x + c.z * c.z, -c.y * c.z),
        DVec3::new(-c.x * c.z, -c.y * c.z, c.x * c.x + c.y * c.y),
    ) * m;
    let inertia = origin - shift;
    MassProperties { volume: vol as f32, mass: m as f32, center_of_mass: com.as_vec3(), inertia: inertia.as_mat3() }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::geom::mesh::Mesh;

    #[test]
    fn hull_of_a_cube_with_interior_points() {
        let mut pts = Mesh::cuboid(Vec3::new(0.5, 1.0, 1.5)).positions;
        for i in 0..200 {
            let t = i as f32 / 200.0;
            pts.push(Vec3::new(0.4 * (t * 7.0).sin(), 0.9 * (t * 3.0).cos(), 1.4 * (t * 11.0).sin()));
        }
        let hull = ConvexHull::from_points(&pts).unwrap();
        assert_eq!(hull.vertices.len(), 8);
        assert_eq!(hull.triangles.len(), 12);
        let mp = hull.mass_properties();
        assert!((mp.volume - 6.0).abs() < 1e-4, "{}", mp.volume);
        assert!(mp.center_of_mass.length() < 1e-5);
        // Box 1 x 2 x 3 of mass 6: Ixx = m (b^2 + c^2) / 12.
        assert!((mp.inertia.x_axis.x - 6.0 * (4.0 + 9.0) / 12.0).abs() < 1e-3);
        assert!((mp.inertia.z_axis.z - 6.0 * (1.0 + 4.0) / 12.0).abs() < 1e-3);
        assert!(mp.inertia.x_axis.y.abs() < 1e-4);
        assert!((hull.signed_distance(Vec3::ZERO) + 0.5).abs() < 1e-6);
        assert!((hull.signed_distance(Vec3::new(0.0, 0.0, 2.0)) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn hull_of_a_sphere_is_closed_and_outward() {
        let s = Mesh::uv_sphere(0.3, 24, 12);
        let hull = ConvexHull::from_points(&s.positions).unwrap();
        let mut edges = std::collections::HashMap::new();
        for t in &hull.triangles {
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        assert!(edges.iter().all(|(&(a, b), &n)| n == 1 && edges.get(&(b, a)) == Some(&1)));
        let mp = hull.mass_properties();
        let ball = 4.0 / 3.0 * std::f32::consts::PI * 0.027;
        assert!(mp.volume < ball && mp.volume > 0.9 * ball, "{} vs {ball}", mp.volume);
        for v in &s.positions {
            assert!(hull.signed_distance(*v) < 1e-5);
        }
    }

    #[test]
    fn flat_points_have_no_hull_and_clipping_halves_a_box() {
        let flat: Vec<Vec3> = (0..20).map(|i| Vec3::new(i as f32, (i * i) as f32, 0.0)).collect();
        assert!(ConvexHull::from_points(&flat).is_none());
        let hull = ConvexHull::from_points(&Mesh::cuboid(Vec3::ONE).positions).unwrap();
        let half = hull.clipped(Vec3::Y, 0.0).unwrap();
        assert!((half.mass_properties().volume - 4.0).abs() < 1e-4);
        assert!((half.extent_along(Vec3::Y).0).abs() < 1e-6);
        let moved = hull.transformed(|p| p * 2.0 + Vec3::X);
        assert!((moved.mass_properties().volume - 64.0).abs() < 1e-2);
    }

    #[test]
    fn columns_fill_the_hull_and_share_its_base() {
        // A 57-gon prism: its base is one face of 57 vertices.
        let pts: Vec<Vec3> = (0..57)
            .flat_map(|k| {
                let a = std::f32::consts::TAU * k as f32 / 57.0;
                [Vec3::new(a.cos(), 0.0, a.sin()), Vec3::new(0.8 * a.cos(), 1.0, 0.8 * a.sin())]
            })
            .collect();
        let hull = ConvexHull::from_points(&pts).unwrap();
        let whole = hull.mass_properties();
        let pieces = hull.columns(Vec3::Y, 4);
        assert!(pieces.len() >= 12 && pieces.len() <= 16, "{}", pieces.len());
        let (mut vol, mut first) = (0.0f32, Vec3::ZERO);
        let mut on_base = 0;
        for p in &pieces {
            let m = p.mass_properties();
            vol += m.volume;
            first += m.center_of_mass * m.volume;
            // Every piece reaches the base and stays inside the hull.
            on_base += usize::from(p.extent_along(Vec3::Y).0.abs() < 1e-5);
            assert!(p.vertices.iter().all(|v| hull.signed_distance(*v) < 1e-4));
        }
        assert_eq!(on_base, pieces.len());
        assert!((vol - whole.volume).abs() < 1e-3 * whole.volume, "{vol} vs {}", whole.volume);
        assert!((first / vol - whole.center_of_mass).length() < 1e-3);
        assert_eq!(hull.columns(Vec3::Y, 1).len(), 1);
    }
}
