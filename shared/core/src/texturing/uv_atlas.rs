//! Chart-based UV unwrapping for meshes without usable UVs (paper Sec. 3.3 needs a UV texture to
//! back-project into; this is an xatlas-like unwrapper in plain Rust).
//!
//! 1. **Charts**: faces are grown into charts by normal-cone region growing: starting from the
//!    largest unassigned face, a connected neighbour joins while its normal is within
//!    [`UvAtlasConfig::max_chart_angle_deg`] of the chart's area-weighted mean normal.
//!    Connectivity is by welded positions, so meshes whose files split vertices still form charts.
//! 2. **Parameterisation**: each chart is projected onto the plane of its mean normal, rotated to
//!    its principal axes. A face whose projection flips (normal . axis <= [`MIN_FACING_COS`]) is
//!    returned to the pool and starts another chart. Every chart's projected triangles are then
//!    tested pairwise (separating axes, bucketed); when two overlap (a self-overlapping projection), the chart is
//!    split into connected sub-charts grown breadth-first that each cover every cell at most once.
//! 3. **Packing**: every chart gets the same texel density (texel area proportional to 3D area);
//!    charts are rotated to lie flat and packed by decreasing height into the unit square
//!    (bottom-left skyline packing; shelves above [`SKYLINE_MAX_CHARTS`] charts),
//!    with [`UvAtlasConfig::padding_texels`] texels of padding; the density is the largest that
//!    fits (bisection).
//! 4. Vertices on chart borders are duplicated (one copy per chart).
//!
//! ```
//! use zeroscene_core::geom::mesh::Mesh;
//! use zeroscene_core::texturing::uv_atlas::{unwrap_uvs, UvAtlasConfig};
//! let mut mesh = Mesh::uv_sphere(1.0, 16, 8);
//! mesh.uvs.clear();
//! let atlas = unwrap_uvs(&mesh, &UvAtlasConfig::default()).unwrap();
//! assert_eq!(atlas.mesh.uvs.len(), atlas.mesh.positions.len());
//! assert!(atlas.chart_count > 1 && atlas.chart_count < mesh.triangle_count());
//! ```

use std::collections::HashMap;

use crate::geom::mesh::{Mesh, MeshError};
use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// A face joins a chart's projection only when its normal's cosine with the projection axis
/// exceeds this (keeps projected triangles well away from flipping).
pub const MIN_FACING_COS: f32 = 0.2;
/// Most buckets along a side of the grid that accelerates the per-chart overlap test.
pub const OVERLAP_GRID_CELLS: usize = 256;

/// Settings of [`unwrap_uvs`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UvAtlasConfig {
    /// Largest angle between a face normal and its chart's mean normal (degrees). 40 deg keeps
    /// projection stretch below 1 / cos 40 = 1.3 while avoiding confetti on curved meshes.
    pub max_chart_angle_deg: f32,
    /// Texture size the padding refers to (texels along each side).
    pub texture_size: u32,
    /// Empty texels kept around each chart (against bleeding under bilinear filtering and mips).
    pub padding_texels: u32,
}

impl Default for UvAtlasConfig {
    fn default() -> Self {
        Self { max_chart_angle_deg: 40.0, texture_size: 1024, padding_texels: 4 }
    }
}

/// Area figures of one chart.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChartStats {
    pub face_count: usize,
    /// Surface area in object units squared.
    pub area_3d: f32,
    /// Area in UV space (unit square = 1).
    pub area_uv: f32,
}

/// Texel-area distortion: per chart, `(area_uv / area_3d) / (total_uv / total_3d)`; 1 = every
/// chart has the mean texel density.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DistortionReport {
    pub min_ratio: f32,
    pub max_ratio: f32,
    /// Area-weighted standard deviation of the ratio.
    pub std_ratio: f32,
    /// Fraction of the unit square covered by charts.
    pub utilisation: f32,
}

/// The unwrapped mesh and its charts.
#[derive(Debug, Clone, PartialEq)]
pub struct UvAtlasResult {
    /// The input mesh with `uvs` (border vertices duplicated; same triangles in the same order).
    pub mesh: Mesh,
    /// Chart of every triangle.
    pub chart_of_triangle: Vec<u32>,
    pub chart_count: usize,
    pub charts: Vec<ChartStats>,
    pub distortion: DistortionReport,
}

/// Errors of [`unwrap_uvs`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UvAtlasError {
    #[error("mesh is invalid: {0}")]
    InvalidMesh(#[from] MeshError),
    #[error("mesh has no triangles with area")]
    Empty,
    #[error("bad configuration: {0}")]
    BadConfig(&'static str),
    #[error("charts do not fit in the texture with {padding} texels of padding")]
    DoesNotFit { padding: u32 },
}

/// True when the mesh has one UV per vertex, all finite, and its UV triangles have area.
pub fn has_usable_uvs(mesh: &Mesh) -> bool {
    if mesh.uvs.len() != mesh.positions.len() || mesh.uvs.is_empty() || !mesh.uvs.iter().all(|u| u.is_finite()) {
        return false;
    }
    let area: f32 = (0..mesh.triangle_count())
        .map(|t| {
            let i = &mesh.indices[3 * t..3 * t + 3];
            let (a, b, c) = (mesh.uvs[i[0] as usize], mesh.uvs[i[1] as usize], mesh.uvs[i[2] as usize]);
            0.5 * (b - a).perp_dot(c - a).abs()
        })
        .sum();
    area > 1e-6
}

struct Chart {
    faces: Vec<usize>,
    axis: Vec3,
}

fn weld(positions: &[Vec3]) -> Vec<u32> {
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
fn grow_charts(faces: &[usize], normals: &[Vec3], areas: &[f32], adjacency: &[Vec<usize>], max_angle_deg: f32) -> Vec<Chart> {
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
        let (keep, reject): (Vec<usize>, Vec<usize>) = members.into_iter().partition(|&f| f == seed || normals[f].dot(axis) > MIN_FACING_COS);
        for f in reject {
            allowed.insert(f, true);
        }
        let axis = if normals[seed].dot(axis) > MIN_FACING_COS { axis } else { normals[seed] };
        charts.push(Chart { faces: keep, axis });
    }
    charts
}

fn plane_basis(axis: Vec3) -> (Vec3, Vec3) {
    let helper = if axis.x.abs() < 0.9 { Vec3::X } else { Vec3::Y };
    let t = axis.cross(helper).normalize_or(Vec3::X);
    let b = axis.cross(t);
    (t, b)
}

/// Projects a chart's vertices (per face corner) to its plane, on principal axes.
fn project_chart(mesh: &Mesh, chart: &Chart) -> Vec<[Vec2; 3]> {
    let (t, b) = plane_basis(chart.axis);
    let mut tris: Vec<[Vec2; 3]> = chart.faces.iter().map(|&f| mesh.triangle(f).map(|p| Vec2::new(p.dot(t), p.dot(b)))).collect();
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

fn edge(a: Vec2, b: Vec2, p: Vec2) -> f32 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// Calls `f(x, y)` for every cell centre strictly inside the triangle (grid coordinates).
fn cells_inside(tri: [Vec2; 3], cols: usize, rows: usize, mut f: impl FnMut(usize, usize)) {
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
fn triangles_overlap(a: &[Vec2; 3], b: &[Vec2; 3], eps: f32) -> bool {
    for tri in [a, b] {
        for k in 0..3 {
            let e = tri[(k + 1) % 3] - tri[k];
            let n = Vec2::new(-e.y, e.x);
            let len = n.length();
            if len < 1e-30 {
                continue;
            }
            let n = n / len;
            let (mut amin, mut amax, mut bmin, mut bmax) = (f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::NEG_INFINITY);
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
struct BucketGrid {
    lo: Vec2,
    scale: f32,
    cols: usize,
    rows: usize,
    cells: Vec<Vec<usize>>,
    eps: f32,
}

impl BucketGrid {
    fn new(tris: &[[Vec2; 3]]) -> Self {
        let lo = tris.iter().flatten().fold(Vec2::splat(f32::INFINITY), |a, &p| a.min(p));
        let hi = tris.iter().flatten().fold(Vec2::splat(f32::NEG_INFINITY), |a, &p| a.max(p));
        let ext = (hi - lo).max_element().max(1e-20);
        let side = ((tris.len() as f32).sqrt().ceil() as usize).clamp(1, OVERLAP_GRID_CELLS);
        let scale = side as f32 / ext;
        let cols = (((hi.x - lo.x) * scale).ceil() as usize).clamp(1, side);
        let rows = (((hi.y - lo.y) * scale).ceil() as usize).clamp(1, side);
        Self { lo, scale, cols, rows, cells: vec![Vec::new(); cols * rows], eps: ext * 1e-5 }
    }
    fn cell_range(&self, tri: &[Vec2; 3]) -> (usize, usize, usize, usize) {
        let lo = (tri[0].min(tri[1]).min(tri[2]) - self.lo) * self.scale;
        let hi = (tri[0].max(tri[1]).max(tri[2]) - self.lo) * self.scale;
        let c = |v: f32, n: usize| (v.floor().max(0.0) as usize).min(n - 1);
        (c(lo.x, self.cols), c(hi.x, self.cols), c(lo.y, self.rows), c(hi.y, self.rows))
    }
    /// True when `tri` overlaps a triangle already inserted.
    fn overlaps(&self, tri: &[Vec2; 3], tris: &[[Vec2; 3]]) -> bool {
        let (x0, x1, y0, y1) = self.cell_range(tri);
        (y0..=y1).any(|y| (x0..=x1).any(|x| self.cells[y * self.cols + x].iter().any(|&j| triangles_overlap(tri, &tris[j], self.eps))))
    }
    fn insert(&mut self, k: usize, tri: &[Vec2; 3]) {
        let (x0, x1, y0, y1) = self.cell_range(tri);
        for y in y0..=y1 {
            for x in x0..=x1 {
                self.cells[y * self.cols + x].push(k);
            }
        }
    }
}

/// True when two triangles of the projected chart overlap.
fn self_overlaps(tris: &[[Vec2; 3]]) -> bool {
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
fn split_overlapping(chart: &Chart, tris: &[[Vec2; 3]], adjacency: &[Vec<usize>]) -> Vec<Chart> {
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

/// Places boxes (width, height) on shelves of width 1 with `pad` around each; returns the
/// lower-left corners and the total height used.
fn shelf_pack(sizes: &[Vec2], order: &[usize], pad: f32) -> (Vec<Vec2>, f32) {
    let mut corners = vec![Vec2::ZERO; sizes.len()];
    let (mut x, mut y, mut shelf_h) = (0.0f32, 0.0f32, 0.0f32);
    for &i in order {
        let w = sizes[i].x + 2.0 * pad;
        let h = sizes[i].y + 2.0 * pad;
        if x + w > 1.0 && x > 0.0 {
            y += shelf_h;
            x = 0.0;
            shelf_h = 0.0;
        }
        corners[i] = Vec2::new(x + pad, y + pad);
        x += w;
        shelf_h = shelf_h.max(h);
        if w > 1.0 {
            // A box wider than the square never fits.
            return (corners, f32::INFINITY);
        }
    }
    (corners, y + shelf_h)
}

#[allow(clippy::needless_range_loop)] // parallel per-corner arrays
/// Most charts packed with the skyline packer; above, the (linear-time) shelf packer is used.
pub const SKYLINE_MAX_CHARTS: usize = 1000;

/// Bottom-left skyline packing of boxes (width, height) into a strip of width 1, with `pad`
/// around each: each box goes where its top ends lowest (ties: leftmost). Returns the lower-left
/// corners and the height used.
fn skyline_pack(sizes: &[Vec2], order: &[usize], pad: f32) -> (Vec<Vec2>, f32) {
    let mut corners = vec![Vec2::ZERO; sizes.len()];
    // Segments (x, y, width), left to right, covering [0, 1].
    let mut sky: Vec<(f32, f32, f32)> = vec![(0.0, 0.0, 1.0)];
    let mut top = 0.0f32;
    for &i in order {
        let (w, h) = (sizes[i].x + 2.0 * pad, sizes[i].y + 2.0 * pad);
        if w > 1.0 {
            return (corners, f32::INFINITY);
        }
        let mut best: Option<(f32, f32, usize)> = None; // (y, x, segment)
        for s in 0..sky.len() {
            let x = sky[s].0;
            if x + w > 1.0 + 1e-7 {
                break;
            }
            let mut y = 0.0f32;
            for seg in &sky[s..] {
                if seg.0 >= x + w - 1e-9 {
                    break;
                }
                y = y.max(seg.1);
            }
            if best.is_none_or(|b| y < b.0 - 1e-9) {
                best = Some((y, x, s));
            }
        }
        let Some((y, x, _)) = best else { return (corners, f32::INFINITY) };
        corners[i] = Vec2::new(x + pad, y + pad);
        top = top.max(y + h);
        // New skyline: segments left of x, the box top, what remains right of x + w.
        let mut next = Vec::with_capacity(sky.len() + 2);
        for &(sx, sy, sw) in &sky {
            let end = sx + sw;
            if end <= x + 1e-9 || sx >= x + w - 1e-9 {
                if sx >= x + w - 1e-9 && next.last().is_none_or(|l: &(f32, f32, f32)| l.0 + l.2 < x + w - 1e-9) {
                    next.push((x, y + h, w));
                }
                next.push((sx, sy, sw));
                continue;
            }
            if sx < x {
                next.push((sx, sy, x - sx));
            }
            if next.last().is_none_or(|l: &(f32, f32, f32)| l.0 + l.2 < x + w - 1e-9) {
                next.push((x, y + h, w));
            }
            if end > x + w {
                next.push((x + w, sy, end - x - w));
            }
        }
        if next.last().is_none_or(|l| l.0 + l.2 < x + w - 1e-9) {
            next.push((x, y + h, w));
        }
        // Merge neighbours of equal height.
        let mut merged: Vec<(f32, f32, f32)> = Vec::with_capacity(next.len());
        for seg in next {
            match merged.last_mut() {
                Some(l) if (l.1 - seg.1).abs() < 1e-9 => l.2 = seg.0 + seg.2 - l.0,
                _ => merged.push(seg),
            }
        }
        sky = merged;
    }
    (corners, top)
}

/// Unwraps `mesh` into a chart atlas (see the module docs). Existing UVs are ignored.
///
/// # Errors
/// [`UvAtlasError::InvalidMesh`], [`UvAtlasError::Empty`] for a mesh without area,
/// [`UvAtlasError::BadConfig`] for an angle outside (0, 90) or a zero texture size,
/// [`UvAtlasError::DoesNotFit`] when the padding alone fills the texture.
pub fn unwrap_uvs(mesh: &Mesh, config: &UvAtlasConfig) -> Result<UvAtlasResult, UvAtlasError> {
    mesh.validate()?;
    if !(config.max_chart_angle_deg > 0.0 && config.max_chart_angle_deg < 90.0) {
        return Err(UvAtlasError::BadConfig("max_chart_angle_deg must be in (0, 90)"));
    }
    if config.texture_size == 0 {
        return Err(UvAtlasError::BadConfig("texture_size must be positive"));
    }
    let nt = mesh.triangle_count();
    let mut normals = Vec::with_capacity(nt);
    let mut areas = Vec::with_capacity(nt);
    for t in 0..nt {
        let [a, b, c] = mesh.triangle(t);
        let cr = (b - a).cross(c - a);
        areas.push(0.5 * cr.length());
        normals.push(cr.normalize_or_zero());
    }
    let total_area: f32 = areas.iter().sum();
    if total_area.is_nan() || total_area <= 0.0 {
        return Err(UvAtlasError::Empty);
    }
    // Adjacency over welded edges.
    let welded = weld(&mesh.positions);
    let mut edges: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for t in 0..nt {
        let i = &mesh.indices[3 * t..3 * t + 3];
        for k in 0..3 {
            let (a, b) = (welded[i[k] as usize], welded[i[(k + 1) % 3] as usize]);
            if a != b {
                edges.entry((a.min(b), a.max(b))).or_default().push(t);
            }
        }
    }
    let mut adjacency = vec![Vec::new(); nt];
    for faces in edges.values() {
        for &f in faces {
            for &g in faces {
                if f != g && !adjacency[f].contains(&g) {
                    adjacency[f].push(g);
                }
            }
        }
    }
    for a in &mut adjacency {
        a.sort_unstable();
    }
    // Degenerate faces get their own tiny charts with any axis; skip them in growing.
    let good: Vec<usize> = (0..nt).filter(|&t| areas[t] > 0.0 && normals[t].length_squared() > 0.5).collect();
    let mut charts: Vec<(Chart, Vec<[Vec2; 3]>)> = Vec::new();
    for chart in grow_charts(&good, &normals, &areas, &adjacency, config.max_chart_angle_deg) {
        let tris = project_chart(mesh, &chart);
        if chart.faces.len() > 1 && self_overlaps(&tris) {
            for sub in split_overlapping(&chart, &tris, &adjacency) {
                let t = project_chart(mesh, &sub);
                charts.push((sub, t));
            }
        } else {
            charts.push((chart, tris));
        }
    }
    for t in 0..nt {
        if !(areas[t] > 0.0 && normals[t].length_squared() > 0.5) {
            let chart = Chart { faces: vec![t], axis: Vec3::Z };
            let tris = vec![[Vec2::ZERO; 3]];
            charts.push((chart, tris));
        }
    }
    // Lay every chart flat (wider than tall) with its box corner at the origin.
    let mut sizes = Vec::with_capacity(charts.len());
    for (_, tris) in &mut charts {
        let lo = tris.iter().flatten().fold(Vec2::splat(f32::INFINITY), |a, &p| a.min(p));
        let hi = tris.iter().flatten().fold(Vec2::splat(f32::NEG_INFINITY), |a, &p| a.max(p));
        let mut size = hi - lo;
        let rotate = size.y > size.x;
        for tri in tris.iter_mut() {
            for p in tri.iter_mut() {
                let d = *p - lo;
                *p = if rotate { Vec2::new(size.y - d.y, d.x) } else { d };
            }
        }
        if rotate {
            size = Vec2::new(size.y, size.x);
        }
        sizes.push(size);
    }
    let mut order: Vec<usize> = (0..charts.len()).collect();
    order.sort_by(|&a, &b| sizes[b].y.total_cmp(&sizes[a].y).then(sizes[b].x.total_cmp(&sizes[a].x)));
    let pad = config.padding_texels as f32 / config.texture_size as f32;
    let pack = if charts.len() <= SKYLINE_MAX_CHARTS { skyline_pack } else { shelf_pack };
    let fits = |s: f32| {
        let scaled: Vec<Vec2> = sizes.iter().map(|&z| z * s).collect();
        pack(&scaled, &order, pad).1 <= 1.0
    };
    // Bisection on the density: start from the area bound.
    let mut hi = 1.0 / total_area.sqrt();
    let mut lo = 0.0f32;
    if !fits(1e-12) {
        return Err(UvAtlasError::DoesNotFit { padding: config.padding_texels });
    }
    while fits(hi) {
        lo = hi;
        hi *= 2.0;
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if fits(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let scale = lo;
    let scaled: Vec<Vec2> = sizes.iter().map(|&z| z * scale).collect();
    let (corners, _) = pack(&scaled, &order, pad);
    // Build the output mesh: one vertex per (chart, input vertex).
    let mut out = mesh.clone();
    out.positions.clear();
    out.normals.clear();
    out.colors.clear();
    out.uvs.clear();
    out.indices = vec![0; mesh.indices.len()];
    let has_normals = mesh.normals.len() == mesh.positions.len();
    let has_colors = mesh.colors.len() == mesh.positions.len();
    let mut chart_of_triangle = vec![0u32; nt];
    let mut stats = Vec::with_capacity(charts.len());
    for (c, (chart, tris)) in charts.iter().enumerate() {
        let mut remap: HashMap<u32, u32> = HashMap::new();
        let mut area_3d = 0.0;
        let mut area_uv = 0.0;
        for (k, &f) in chart.faces.iter().enumerate() {
            chart_of_triangle[f] = c as u32;
            area_3d += areas[f];
            let uv = tris[k].map(|p| corners[c] + p * scale);
            area_uv += 0.5 * (uv[1] - uv[0]).perp_dot(uv[2] - uv[0]).abs();
            for (j, uv_j) in uv.iter().enumerate() {
                let vi = mesh.indices[3 * f + j];
                let next = out.positions.len() as u32;
                let id = *remap.entry(vi).or_insert_with(|| {
                    out.positions.push(mesh.positions[vi as usize]);
                    if has_normals {
                        out.normals.push(mesh.normals[vi as usize]);
                    }
                    if has_colors {
                        out.colors.push(mesh.colors[vi as usize]);
                    }
                    // glTF v points down: flip so the chart keeps its orientation on screen.
                    out.uvs.push(Vec2::new(uv_j.x, 1.0 - uv_j.y));
                    next
                });
                out.indices[3 * f + j] = id;
            }
        }
        stats.push(ChartStats { face_count: chart.faces.len(), area_3d, area_uv });
    }
    let distortion = distortion_report(&stats);
    Ok(UvAtlasResult { mesh: out, chart_of_triangle, chart_count: charts.len(), charts: stats, distortion })
}

/// The texel-area distortion of a set of charts (see [`DistortionReport`]).
pub fn distortion_report(charts: &[ChartStats]) -> DistortionReport {
    let total_3d: f32 = charts.iter().map(|c| c.area_3d).sum();
    let total_uv: f32 = charts.iter().map(|c| c.area_uv).sum();
    let mean = if total_3d > 0.0 { total_uv / total_3d } else { 0.0 };
    let (mut min_ratio, mut max_ratio, mut var) = (f32::INFINITY, 0.0f32, 0.0f32);
    for c in charts.iter().filter(|c| c.area_3d > 0.0 && mean > 0.0) {
        let r = c.area_uv / c.area_3d / mean;
        min_ratio = min_ratio.min(r);
        max_ratio = max_ratio.max(r);
        var += c.area_3d * (r - 1.0) * (r - 1.0);
    }
    if !min_ratio.is_finite() {
        min_ratio = 0.0;
    }
    DistortionReport { min_ratio, max_ratio, std_ratio: (var / total_3d.max(1e-30)).sqrt(), utilisation: total_uv }
}

/// Rasterises every chart's UV triangles into a `size` x `size` grid; returns per texel the
/// number of distinct charts whose triangles cover its centre (for atlas-quality checks).
pub fn chart_coverage(result: &UvAtlasResult, size: u32) -> Vec<u8> {
    let n = size as usize;
    let mut owner: Vec<i64> = vec![-1; n * n];
    let mut count = vec![0u8; n * n];
    let m = &result.mesh;
    for t in 0..m.triangle_count() {
        let c = i64::from(result.chart_of_triangle[t]);
        let tri = [0, 1, 2].map(|k| m.uvs[m.indices[3 * t + k] as usize] * size as f32);
        cells_inside(tri, n, n, |x, y| {
            let i = y * n + x;
            if owner[i] != c {
                count[i] = count[i].saturating_add(1);
                owner[i] = c;
            }
        });
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_unwraps_into_six_planar_charts_without_stretch() {
        let mut mesh = Mesh::cuboid(Vec3::splat(0.5));
        mesh.uvs.clear();
        let r = unwrap_uvs(&mesh, &UvAtlasConfig::default()).unwrap();
        assert_eq!(r.chart_count, 6);
        assert!((r.distortion.max_ratio - 1.0).abs() < 1e-3 && (r.distortion.min_ratio - 1.0).abs() < 1e-3, "{:?}", r.distortion);
        assert!(r.distortion.utilisation > 0.3, "{:?}", r.distortion);
        assert!(chart_coverage(&r, 256).iter().all(|&c| c <= 1));
        assert!(has_usable_uvs(&r.mesh));
    }

    #[test]
    fn bad_config_is_refused() {
        let mesh = Mesh::cuboid(Vec3::splat(0.5));
        let c = UvAtlasConfig { max_chart_angle_deg: 95.0, ..UvAtlasConfig::default() };
        assert!(matches!(unwrap_uvs(&mesh, &c), Err(UvAtlasError::BadConfig(_))));
        let c = UvAtlasConfig { texture_size: 4, padding_texels: 4, ..UvAtlasConfig::default() };
        assert!(matches!(unwrap_uvs(&mesh, &c), Err(UvAtlasError::DoesNotFit { .. })));
    }
}

#[cfg(test)]
mod overlap_tests {
    use super::*;

    /// A ramp winding 1.5 turns around +y with a small pitch: every normal is within a few
    /// degrees of +y, so one chart would hold it all, but its projection overlaps itself.
    fn helical_ramp() -> Mesh {
        let (steps, turns) = (96u32, 1.5f32);
        let mut m = Mesh::default();
        for i in 0..=steps {
            let t = i as f32 / steps as f32 * turns * std::f32::consts::TAU;
            for r in [0.5f32, 1.0] {
                m.positions.push(Vec3::new(r * t.cos(), 0.02 * t, r * t.sin()));
            }
        }
        for i in 0..steps {
            let (a, b, c, d) = (2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3);
            m.indices.extend([a, c, b, b, c, d]);
        }
        m
    }

    #[test]
    fn self_overlapping_projection_is_split_not_confetti() {
        let mesh = helical_ramp();
        let r = unwrap_uvs(&mesh, &UvAtlasConfig::default()).unwrap();
        assert!(r.chart_count >= 2 && r.chart_count <= 4, "{} charts", r.chart_count);
        // Inside every chart no two triangles overlap: rasterise per chart.
        let n = 512usize;
        let mut owner = vec![-1i64; n * n];
        for t in 0..r.mesh.triangle_count() {
            let tri = [0, 1, 2].map(|k| r.mesh.uvs[r.mesh.indices[3 * t + k] as usize] * n as f32);
            cells_inside(tri, n, n, |x, y| {
                let o = owner[y * n + x];
                assert_eq!(o, -1, "texel ({x}, {y}) covered by {o} (chart {}) and {t} (chart {})", if o >= 0 { r.chart_of_triangle[o as usize] } else { 0 }, r.chart_of_triangle[t]);
                owner[y * n + x] = t as i64;
            });
        }
        assert!((r.distortion.max_ratio - 1.0).abs() < 0.05, "{:?}", r.distortion);
    }
}
