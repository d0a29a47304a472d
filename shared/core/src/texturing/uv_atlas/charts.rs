//! Charts: faces grown by normal direction, projected on their axis, split where the projection
//! overlaps itself.

use crate::geom::mesh::Mesh;
use glam::{Vec2, Vec3};
use std::collections::HashMap;

/// A face joins a chart's projection only when its normal's cosine with the projection axis
/// exceeds this (keeps projected triangles well away from flipping).
pub const MIN_FACING_COS: f32 = 0.2;
/// Most buckets along a side of the grid that accelerates the per-chart overlap test.
pub const OVERLAP_GRID_CELLS: usize = 256;

pub(super) struct Chart {
    pub(super) faces: Vec<usize>,
    pub(super) axis: Vec3,
}

pub(super) fn weld(positions: &[Vec3]) -> Vec<u32> {
    let (lo, hi) = crate::geom::mesh::bounds_of(positions).unwrap_or((Vec3::ZERO, Vec3::ONE));
    let eps = ((hi - lo).max_element() * 1e-6).max(1e-12);
    let mut map: HashMap<(i64, i64, i64), u32> = HashMap::new();
    positions
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let key = ((p.x / eps).round() as i64, (p.y / eps).round() as i64, (p.z / eps).round() as i64);
            *map.entry(key).or_insert(i as u32)
        })
        .collect()
}

/// Grows charts over `faces` (a subset of the mesh) with the given angle.
pub(super) fn grow_charts(
    faces: &[usize],
    normals: &[Vec3],
    areas: &[f32],
    adjacency: &[Vec<usize>],
    max_angle_deg: f32,
) -> Vec<Chart> {
    let cos_max = max_angle_deg.to_radians().cos();
    let mut allowed: HashMap<usize, bool> = faces.iter().map(|&f| (f, true)).collect();
    let mut order = faces.to_vec();
    order.sort_by(|&a, &b| areas[b].total_cmp(&areas[a]).then(a.cmp(&b)));
    let mut charts = Vec::new();
    for &seed in &order {
        if allowed.get(&seed) != Some(&true) {
            continue;
        }
        allowed.insert(seed, false);
        let mut members = vec![seed];
        let mut sum = normals[seed] * areas[seed].max(1e-20);
        let mut frontier = vec![seed];
        while let Some(f) = frontier.pop() {
            for &g in &adjacency[f] {
                if allowed.get(&g) != Some(&true) {
                    continue;
                }
                let axis = sum.normalize_or(normals[seed]);
                if normals[g].dot(axis) >= cos_max && normals[g].dot(normals[seed]) > MIN_FACING_COS {
                    allowed.insert(g, false);
                    members.push(g);
                    sum += normals[g] * areas[g].max(1e-20);
                    frontier.push(g);
                }
            }
        }
        // Faces that face away from the final axis go back to the pool.
        let axis = sum.normalize_or(normals[seed]);
        let (keep, reject): (Vec<usize>, Vec<usize>) =
            members.into_iter().partition(|&f| f == seed || normals[f].dot(axis) > MIN_FACING_COS);
        for f in reject {
            allowed.insert(f, true);
        }
        let axis = if normals[seed].dot(axis) > MIN_FACING_COS { axis } else { normals[seed] };
        charts.push(Chart { faces: keep, axis });
    }
    charts
}

pub(super) fn plane_basis(axis: Vec3) -> (Vec3, Vec3) {
    let helper = if axis.x.abs() < 0.9 { Vec3::X } else { Vec3::Y };
    let t = axis.cross(helper).normalize_or(Vec3::X);
    let b = axis.cross(t);
    (t, b)
}

/// Projects a chart's vertices (per face corner) to its plane, on principal axes.
pub(super) fn project_chart(mesh: &Mesh, chart: &Chart) -> Vec<[Vec2; 3]> {
    let (t, b) = plane_basis(chart.axis);
    let mut tris: Vec<[Vec2; 3]> =
        chart.faces.iter().map(|&f| mesh.triangle(f).map(|p| Vec2::new(p.dot(t), p.dot(b)))).collect();
    // Principal axes of the projected corners.
    let n = (tris.len() * 3) as f32;
    let mean = tris.iter().flatten().fold(Vec2::ZERO, |a, &p| a + p) / n;
    let (mut sxx, mut syy, mut sxy) = (0.0f32, 0.0f32, 0.0f32);
    for p in tris.iter().flatten() {
        let d = *p - mean;
        sxx += d.x * d.x;
        syy += d.y * d.y;
        sxy += d.x * d.y;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (s, c) = angle.sin_cos();
    for tri in &mut tris {
        for p in tri.iter_mut() {
            let d = *p - mean;
            *p = Vec2::new(c * d.x + s * d.y, -s * d.x + c * d.y);
        }
    }
    tris
}

pub(super) fn edge(a: Vec2, b: Vec2, p: Vec2) -> f32 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// Calls `f(x, y)` for every cell centre strictly inside the triangle (grid coordinates).
pub(super) fn cells_inside(tri: [Vec2; 3], cols: usize, rows: usize, mut f: impl FnMut(usize, usize)) {
    let area = edge(tri[0], tri[1], tri[2]);
    if area.abs() < 1e-20 {
        return;
    }
    let lo = tri[0].min(tri[1]).min(tri[2]);
    let hi = tri[0].max(tri[1]).max(tri[2]);
    let x0 = (lo.x - 0.5).ceil().max(0.0) as usize;
    let y0 = (lo.y - 0.5).ceil().max(0.0) as usize;
    let x1 = ((hi.x - 0.5).floor() as i64).min(cols as i64 - 1);
    let y1 = ((hi.y - 0.5).floor() as i64).min(rows as i64 - 1);
    if x1 < 0 || y1 < 0 {
        return;
    }
    for y in y0..=(y1 as usize) {
        for x in x0..=(x1 as usize) {
            let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            let b0 = edge(tri[1], tri[2], p) / area;
            let b1 = edge(tri[2], tri[0], p) / area;
            let b2 = 1.0 - b0 - b1;
            const E: f32 = 1e-4;
            if b0 > E && b1 > E && b2 > E {
                f(x, y);
            }
        }
    }
}

/// True when the interiors of two 2D triangles intersect (separating-axis test; touching along
/// an edge or at a vertex, within `eps`, is not an overlap).
pub(super) fn triangles_overlap(a: &[Vec2; 3], b: &[Vec2; 3], eps: f32) -> bool {
    for tri in [a, b] {
        for k in 0..3 {
            let e = tri[(k + 1) % 3] - tri[k];
            let n = Vec2::new(-e.y, e.x);
            let len = n.length();
            if len < 1e-30 {
                continue;
            }
            let n = n / len;
            let (mut amin, mut amax, mut bmin, mut bmax) =
                (f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::NEG_INFINITY);
            for p in a {
                let d = n.dot(*p);
                amin = amin.min(d);
                amax = amax.max(d);
            }
            for p in b {
                let d = n.dot(*p);
                bmin = bmin.min(d);
                bmax = bmax.max(d);
            }
            if amax <= bmin + eps || bmax <= amin + eps {
                return false;
            }
        }
    }
    true
}

/// A uniform grid of buckets over a chart's projection, for overlap queries.
pub(super) struct BucketGrid {
    pub(super) lo: Vec2,
    pub(super) scale: f32,
    pub(super) cols: usize,
    pub(super) rows: usize,
    pub(super) cells: Vec<Vec<usize>>,
    pub(super) eps: f32,
}

impl BucketGrid {
    pub(super) fn new(tris: &[[Vec2; 3]]) -> Self {
        let lo = tris.iter().flatten().fold(Vec2::splat(f32::INFINITY), |a, &p| a.min(p));
        let hi = tris.iter().flatten().fold(Vec2::splat(f32::NEG_INFINITY), |a, &p| a.max(p));
        let ext = (hi - lo).max_element().max(1e-20);
        let side = ((tris.len() as f32).sqrt().ceil() as usize).clamp(1, OVERLAP_GRID_CELLS);
        let scale = side as f32 / ext;
        let cols = (((hi.x - lo.x) * scale).ceil() as usize).clamp(1, side);
        let rows = (((hi.y - lo.y) * scale).ceil() as usize).clamp(1, side);
        Self { lo, scale, cols, rows, cells: vec![Vec::new(); cols * rows], eps: ext * 1e-5 }
    }
    pub(super) fn cell_range(&self, tri: &[Vec2; 3]) -> (usize, usize, usize, usize) {
        let lo = (tri[0].min(tri[1]).min(tri[2]) - self.lo) * self.scale;
        let hi = (tri[0].max(tri[1]).max(tri[2]) - self.lo) * self.scale;
        let c = |v: f32, n: usize| (v.floor().max(0.0) as usize).min(n - 1);
        (c(lo.x, self.cols), c(hi.x, self.cols), c(lo.y, self.rows), c(hi.y, self.rows))
    }
    /// True when `tri` overlaps a triangle already inserted.
    pub(super) fn overlaps(&self, tri: &[Vec2; 3], tris: &[[Vec2; 3]]) -> bool {
        let (x0, x1, y0, y1) = self.cell_range(tri);
        (y0..=y1).any(|y| {
            (x0..=x1).any(|x| self.cells[y * self.cols + x].iter().any(|&j| triangles_overlap(tri, &tris[j], self.eps)))
        })
    }
    pub(super) fn insert(&mut self, k: usize, tri: &[Vec2; 3]) {
        let (x0, x1, y0, y1) = self.cell_range(tri);
        for y in y0..=y1 {
            for x in x0..=x1 {
                self.cells[y * self.cols + x].push(k);
            }
        }
    }
}

/// True when two triangles of the projected chart overlap.
pub(super) fn self_overlaps(tris: &[[Vec2; 3]]) -> bool {
    let mut grid = BucketGrid::new(tris);
    for (k, tri) in tris.iter().enumerate() {
        if grid.overlaps(tri, tris) {
            return true;
        }
        grid.insert(k, tri);
    }
    false
}

/// Splits a chart whose projection overlaps itself into connected sub-charts that do not: each
/// sub-chart grows breadth-first from the first remaining face and takes a neighbour only when
/// its projected triangle overlaps none of the sub-chart's triangles (exact separating-axis test;
/// all sub-charts keep the chart's axis).
pub(super) fn split_overlapping(chart: &Chart, tris: &[[Vec2; 3]], adjacency: &[Vec<usize>]) -> Vec<Chart> {
    let local: HashMap<usize, usize> = chart.faces.iter().enumerate().map(|(k, &f)| (f, k)).collect();
    let mut remaining = vec![true; chart.faces.len()];
    let mut out = Vec::new();
    for start in 0..chart.faces.len() {
        if !remaining[start] {
            continue;
        }
        let mut grid = BucketGrid::new(tris);
        let mut faces = Vec::new();
        let mut queue = std::collections::VecDeque::from([start]);
        let mut queued = vec![false; chart.faces.len()];
        queued[start] = true;
        while let Some(k) = queue.pop_front() {
            if grid.overlaps(&tris[k], tris) {
                queued[k] = false;
                continue;
            }
            grid.insert(k, &tris[k]);
            remaining[k] = false;
            faces.push(chart.faces[k]);
            for g in &adjacency[chart.faces[k]] {
                if let Some(&j) = local.get(g) {
                    if remaining[j] && !queued[j] {
                        queued[j] = true;
                        queue.push_back(j);
                    }
                }
            }
        }
        out.push(Chart { faces, axis: chart.axis });
    }
    out
}
