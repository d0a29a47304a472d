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

mod charts;
mod pack;

pub use charts::{MIN_FACING_COS, OVERLAP_GRID_CELLS};
pub use pack::SKYLINE_MAX_CHARTS;

use charts::{cells_inside, grow_charts, project_chart, self_overlaps, split_overlapping, weld, Chart};
use pack::{shelf_pack, skyline_pack};
use std::collections::HashMap;

use crate::geom::mesh::{Mesh, MeshError};
use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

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
        assert!(
            (r.distortion.max_ratio - 1.0).abs() < 1e-3 && (r.distortion.min_ratio - 1.0).abs() < 1e-3,
            "{:?}",
            r.distortion
        );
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
                assert_eq!(
                    o,
                    -1,
                    "texel ({x}, {y}) covered by {o} (chart {}) and {t} (chart {})",
                    if o >= 0 { r.chart_of_triangle[o as usize] } else { 0 },
                    r.chart_of_triangle[t]
                );
                owner[y * n + x] = t as i64;
            });
        }
        assert!((r.distortion.max_ratio - 1.0).abs() < 0.05, "{:?}", r.distortion);
    }
}
