//! Background that covers the whole photo and continues behind and under the objects.
//!
//! Fitted planes (paper Sec. 3.2) only have inliers where the background is seen; meshed from
//! those alone they leave a hole wherever an object stood, and nothing covers the background
//! that is not planar. [`cover_background`] gives every pixel of the input image one surface:
//!
//! 1. The image is cut into square cells (at most [`CoverConfig::max_cells_across`] along the
//!    longer side). A background cell (its pixels outside the objects' mask) is assigned the
//!    first plane (planes come largest first) whose depth along the cell's ray is within a
//!    tolerance of the cell's median depth; otherwise it is *backdrop* at its own depth.
//! 2. Cells under objects, or without depth, take the label of the nearest assigned cell
//!    (breadth-first, so a table continues under the objects standing on it and a wall behind
//!    them), provided that plane lies behind the object's nearest depth in the cell and within
//!    [`CoverConfig::max_depth_factor`] times the scene's 95th-percentile depth; otherwise the
//!    cell becomes backdrop, with a depth diffused from the surrounding backdrop cells and kept
//!    behind the object.
//! 3. Each plane's cells are meshed as one grid whose corners are the rays through the cells'
//!    pixel corners cut with the plane: seen from the input camera each plane mesh covers its
//!    cells exactly. The backdrop is meshed the same way at its cells' (corner-averaged) depths.
//!    UVs are the pixel positions in the texture (the object-free photo) cropped to each mesh's
//!    cells, so the input view shows the object-free photo there. Where neighbouring cells lie
//!    on different surfaces, a *curtain* quad joins the two along their common edge (a table's
//!    front edge down to the floor), part of the farther surface's mesh: nearby views see no
//!    gap between surfaces. Curtains lie along the input camera's rays, invisible from it.
//!
//! Because every mesh is cut along the input camera's rays, moving a plane (scale calibration
//! about the camera, or the Sec. 3.2 placement by the layout loss) changes its 3D geometry but
//! not the input view: callers mesh with the final planes.

use crate::geom::camera::PinholeCamera;
use crate::geom::image2d::{fill_invalid_depth, GrayF32Image, Mask, PixelBox};
use crate::geom::mesh::{Mesh, PbrMaterial, Rgba8Image};
use crate::geom::plane::Plane;
use glam::{Vec2, Vec3};
use std::collections::VecDeque;

/// Settings of [`cover_background`].
#[derive(Debug, Clone, PartialEq)]
pub struct CoverConfig {
    /// Smallest cell side (pixels).
    pub cell_px: u32,
    /// Most cells along the longer image side (the cell grows for large photos).
    pub max_cells_across: u32,
    /// A cell belongs to a plane when |plane depth - cell depth| is below this fraction of the
    /// depth ...
    pub plane_tolerance_rel: f32,
    /// ... or below this many metres.
    pub plane_tolerance_m: f32,
    /// Planes are not extended past this multiple of the scene's 95th-percentile depth.
    pub max_depth_factor: f32,
    /// A plane continued under an object must lie at least this fraction behind the object's
    /// nearest depth in the cell.
    pub behind_margin_rel: f32,
}

impl Default for CoverConfig {
    fn default() -> Self {
        Self {
            cell_px: 4,
            max_cells_across: 320,
            plane_tolerance_rel: 0.04,
            plane_tolerance_m: 0.02,
            max_depth_factor: 3.0,
            behind_margin_rel: 0.01,
        }
    }
}

/// One covering mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct CoverMesh {
    /// Index into the planes given, or `None` for the backdrop.
    pub plane: Option<usize>,
    pub mesh: Mesh,
    pub cells: usize,
    /// Cells that lie under an object (continued behind or under it).
    pub cells_under_objects: usize,
}

/// Output of [`cover_background`].
#[derive(Debug, Clone, PartialEq)]
pub struct CoverOutput {
    /// Meshes with at least one cell: planes in the order given, then the backdrop.
    pub meshes: Vec<CoverMesh>,
    /// Cell side used (pixels).
    pub cell_px: u32,
}

/// A curtain: (far surface label, near surface label, its two cell corners).
type Curtain = (i32, i32, (usize, usize), (usize, usize));

const BACKDROP: i32 = -1;
const NONE: i32 = -2;

fn median(v: &mut [f32]) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    Some(v[v.len() / 2])
}

/// Covers the image (see the module docs). `assign_planes` are the planes in the frame of
/// `depth` (as fitted); `mesh_planes` the same planes where they finally lie (after scale
/// calibration and placement), `depth_scale` the calibration scale applied to the backdrop.
/// `objects` marks the foreground pixels (their depth is the objects', not the background's);
/// `object_depth` is the depth of the objects as they finally stand (e.g. their meshes rendered
/// from the input camera; 0 where none), which every continued surface must stay behind.
#[allow(clippy::too_many_arguments)]
pub fn cover_background(
    assign_planes: &[Plane],
    mesh_planes: &[Plane],
    depth_scale: f32,
    depth: &GrayF32Image,
    objects: &Mask,
    object_depth: &GrayF32Image,
    camera: &PinholeCamera,
    texture: &Rgba8Image,
    names: &[&str],
    config: &CoverConfig,
) -> CoverOutput {
    let (w, h) = (camera.width, camera.height);
    let cell = config.cell_px.max(1).max(w.max(h).div_ceil(config.max_cells_across.max(1)));
    let (gw, gh) = (w.div_ceil(cell) as usize, h.div_ceil(cell) as usize);
    let valid = |z: f32| z.is_finite() && z > 0.0;
    let mut all: Vec<f32> = depth.data.iter().copied().filter(|&z| valid(z)).collect();
    all.sort_by(f32::total_cmp);
    let p95 = all.get(all.len() * 95 / 100).copied().unwrap_or(1.0);
    let max_depth = config.max_depth_factor * p95 * depth_scale.max(1e-6);
    let ray = |px: Vec2| camera.unproject(px, 1.0);
    let centre = |ci: usize, cj: usize| -> Vec2 {
        let x0 = (ci as u32 * cell) as f32;
        let y0 = (cj as u32 * cell) as f32;
        Vec2::new(
            (x0 + cell as f32 - 1.0).min(w as f32 - 1.0) * 0.5 + x0 * 0.5,
            (y0 + cell as f32 - 1.0).min(h as f32 - 1.0) * 0.5 + y0 * 0.5,
        )
    };

    // 1. Per-cell background depth, object nearest depth, and assignment.
    let n = gw * gh;
    let mut label = vec![NONE; n];
    let mut bg_depth = vec![0.0f32; n];
    let mut obj_near = vec![f32::INFINITY; n];
    let mut under = vec![false; n];
    let mut samples = Vec::new();
    for cj in 0..gh {
        for ci in 0..gw {
            let k = cj * gw + ci;
            samples.clear();
            let (mut obj_px, mut total) = (0u32, 0u32);
            for y in (cj as u32 * cell)..((cj as u32 + 1) * cell).min(h) {
                for x in (ci as u32 * cell)..((ci as u32 + 1) * cell).min(w) {
                    total += 1;
                    let z = depth.get(x, y);
                    let oz = object_depth.get(x, y);
                    if valid(oz) {
                        obj_near[k] = obj_near[k].min(oz);
                    }
                    if objects.get(x, y) {
                        obj_px += 1;
                    } else if valid(z) {
                        samples.push(z);
                    }
                }
            }
            under[k] = 2 * obj_px > total;
            if under[k] || 2 * samples.len() < (total - obj_px) as usize {
                continue;
            }
            let Some(d) = median(&mut samples) else { continue };
            bg_depth[k] = d;
            let dir = ray(centre(ci, cj));
            let tol = config.plane_tolerance_m.max(config.plane_tolerance_rel * d);
            // The first (largest) plane within the tolerance: near-coplanar planes would
            // otherwise alternate cell by cell with the depth noise.
            let best = assign_planes
                .iter()
                .enumerate()
                .filter_map(|(p, plane)| plane.intersect_ray(dir).map(|t| (p, (t - d).abs())))
                .find(|(_, e)| *e < tol);
            label[k] = best.map_or(BACKDROP, |(p, _)| p as i32);
        }
    }

    // 2. Breadth-first fill of the unassigned cells from the nearest assigned ones.
    let plane_ok = |p: usize, k: usize, ci: usize, cj: usize| -> bool {
        let Some(t) = mesh_planes.get(p).and_then(|pl| pl.intersect_ray(ray(centre(ci, cj)))) else { return false };
        let behind = !obj_near[k].is_finite() || t >= obj_near[k] * (1.0 + config.behind_margin_rel);
        t <= max_depth && behind
    };
    let mut queue: VecDeque<usize> = (0..n).filter(|&k| label[k] != NONE).collect();
    while let Some(k) = queue.pop_front() {
        let (ci, cj) = (k % gw, k / gw);
        for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
            let (x, y) = (ci as i64 + dx, cj as i64 + dy);
            if x < 0 || y < 0 || x >= gw as i64 || y >= gh as i64 {
                continue;
            }
            let m = y as usize * gw + x as usize;
            if label[m] != NONE {
                continue;
            }
            label[m] = match label[k] {
                p if p >= 0 && plane_ok(p as usize, m, x as usize, y as usize) => p,
                _ => BACKDROP,
            };
            queue.push_back(m);
        }
    }
    // No cell assigned at all (no depth anywhere): everything is backdrop.
    for l in &mut label {
        if *l == NONE {
            *l = BACKDROP;
        }
    }
    // A plane cell whose own ray does not meet the final plane within range is backdrop.
    for k in 0..n {
        if label[k] >= 0 && !plane_ok(label[k] as usize, k, k % gw, k / gw) && obj_near[k].is_infinite() {
            let t = mesh_planes.get(label[k] as usize).and_then(|pl| pl.intersect_ray(ray(centre(k % gw, k / gw))));
            if t.is_none_or(|t| t > max_depth) {
                label[k] = BACKDROP;
            }
        }
    }

    // Backdrop depth per cell: own background depth, else diffused from backdrop neighbours,
    // kept behind the objects, scaled like the planes.
    let mut bd = GrayF32Image::new(gw as u32, gh as u32, 0.0);
    for k in 0..n {
        if label[k] == BACKDROP && bg_depth[k] > 0.0 {
            bd.data[k] = bg_depth[k];
        }
    }
    if !bd.data.iter().any(|&z| z > 0.0) {
        // Nothing to diffuse from: the backdrop sits behind everything seen.
        let far = all.last().copied().unwrap_or(1.0) * 1.1;
        for (d, &l) in bd.data.iter_mut().zip(&label) {
            if l == BACKDROP {
                *d = far;
            }
        }
    }
    let bd = fill_invalid_depth(&bd, None);
    let backdrop_depth: Vec<f32> = (0..n)
        .map(|k| {
            let z = if bd.data[k] > 0.0 { bd.data[k] } else { p95 };
            let z =
                if obj_near[k].is_finite() { z.max(obj_near[k] * (1.0 + 4.0 * config.behind_margin_rel)) } else { z };
            z * depth_scale
        })
        .collect();

    // 3. Meshes. A corner's point on surface `g` (a plane, or the backdrop).
    let corner_px = |vi: usize, vj: usize| {
        Vec2::new(((vi as u32 * cell).min(w)) as f32 - 0.5, ((vj as u32 * cell).min(h)) as f32 - 0.5)
    };
    let corner_depth = |g: i32, vi: usize, vj: usize| -> f32 {
        let px = corner_px(vi, vj);
        if g >= 0 {
            let plane = &mesh_planes[g as usize];
            // A corner past the plane's horizon: the depth of the nearest cell's centre.
            plane.intersect_ray(ray(px)).filter(|t| *t <= max_depth).unwrap_or_else(|| {
                let (ci, cj) = (vi.min(gw - 1), vj.min(gh - 1));
                plane.intersect_ray(ray(centre(ci, cj))).unwrap_or(max_depth).min(max_depth)
            })
        } else {
            let (mut s, mut c) = (0.0, 0);
            for (ci, cj) in [
                (vi as i64 - 1, vj as i64 - 1),
                (vi as i64, vj as i64 - 1),
                (vi as i64 - 1, vj as i64),
                (vi as i64, vj as i64),
            ] {
                if ci >= 0 && cj >= 0 && (ci as usize) < gw && (cj as usize) < gh {
                    let k = cj as usize * gw + ci as usize;
                    if label[k] == BACKDROP {
                        s += backdrop_depth[k];
                        c += 1;
                    }
                }
            }
            if c > 0 {
                s / c as f32
            } else {
                p95 * depth_scale
            }
        }
    };
    // Curtains: where two neighbouring cells lie on different surfaces, a quad joins the two
    // surfaces along their common cell edge (e.g. a table's front edge down to the floor), so a
    // nearby view sees no gap between them. It belongs to the farther surface's mesh.
    let mut curtains: Vec<Curtain> = Vec::new();
    for cj in 0..gh {
        for ci in 0..gw {
            let k = cj * gw + ci;
            for (dx, dy) in [(1usize, 0usize), (0, 1)] {
                let (x, y) = (ci + dx, cj + dy);
                if x >= gw || y >= gh {
                    continue;
                }
                let m = y * gw + x;
                if label[k] == label[m] {
                    continue;
                }
                let (a, b) = if dx == 1 { ((ci + 1, cj), (ci + 1, cj + 1)) } else { ((ci, cj + 1), (ci + 1, cj + 1)) };
                let mid = |g: i32| corner_depth(g, a.0, a.1) + corner_depth(g, b.0, b.1);
                let (far, near) =
                    if mid(label[k]) >= mid(label[m]) { (label[k], label[m]) } else { (label[m], label[k]) };
                curtains.push((far, near, a, b));
            }
        }
    }
    let mut meshes = Vec::new();
    let groups: Vec<i32> = (0..mesh_planes.len() as i32).chain([BACKDROP]).collect();
    for g in groups {
        let cells: Vec<usize> = (0..n).filter(|&k| label[k] == g).collect();
        if cells.is_empty() {
            continue;
        }
        let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
        for &k in &cells {
            let (ci, cj) = ((k % gw) as u32, (k / gw) as u32);
            x0 = x0.min(ci * cell);
            y0 = y0.min(cj * cell);
            x1 = x1.max(((ci + 1) * cell).min(w));
            y1 = y1.max(((cj + 1) * cell).min(h));
        }
        let tex_box = PixelBox { x0, y0, x1, y1 };
        let tex = crate::geom::image2d::crop(texture, tex_box);
        let uv_of = |px: Vec2| {
            Vec2::new(
                ((px.x + 0.5 - x0 as f32) / tex_box.width() as f32).clamp(0.0, 1.0),
                ((px.y + 0.5 - y0 as f32) / tex_box.height() as f32).clamp(0.0, 1.0),
            )
        };
        let lw = gw + 1;
        let mut corner = vec![u32::MAX; lw * (gh + 1)];
        let mut positions = Vec::new();
        let mut uvs = Vec::new();
        let mut indices = Vec::new();
        let mut vertex = |vi: usize, vj: usize, positions: &mut Vec<Vec3>, uvs: &mut Vec<Vec2>| -> u32 {
            let key = vj * lw + vi;
            if corner[key] == u32::MAX {
                let px = corner_px(vi, vj);
                corner[key] = positions.len() as u32;
                positions.push(camera.unproject(px, corner_depth(g, vi, vj)));
                uvs.push(uv_of(px));
            }
            corner[key]
        };
        let mut under_count = 0;
        for &k in &cells {
            let (ci, cj) = (k % gw, k / gw);
            if under[k] {
                under_count += 1;
            }
            let a = vertex(ci, cj, &mut positions, &mut uvs);
            let b = vertex(ci + 1, cj, &mut positions, &mut uvs);
            let c = vertex(ci + 1, cj + 1, &mut positions, &mut uvs);
            let d = vertex(ci, cj + 1, &mut positions, &mut uvs);
            // Facing the camera (normal towards -z) in pixel axes: (a, c, b), (a, d, c).
            indices.extend_from_slice(&[a, c, b, a, d, c]);
        }
        for &(_, near, a, b) in curtains.iter().filter(|c| c.0 == g) {
            let fa = vertex(a.0, a.1, &mut positions, &mut uvs);
            let fb = vertex(b.0, b.1, &mut positions, &mut uvs);
            let base = positions.len() as u32;
            for (vi, vj) in [a, b] {
                let px = corner_px(vi, vj);
                positions.push(camera.unproject(px, corner_depth(near, vi, vj)));
                uvs.push(uv_of(px));
            }
            indices.extend_from_slice(&[fa, fb, base + 1, fa, base + 1, base]);
        }
        let name = match g {
            p if p >= 0 => names.get(p as usize).copied().unwrap_or("plane"),
            _ => "backdrop",
        };
        let material = PbrMaterial {
            name: name.to_owned(),
            base_color_factor: [1.0; 4],
            base_color_texture: Some(tex),
            roughness_factor: 0.9,
            double_sided: true,
            ..PbrMaterial::default()
        };
        let mut mesh = Mesh { positions, normals: Vec::new(), uvs, colors: Vec::new(), indices, material };
        mesh.compute_normals();
        meshes.push(CoverMesh {
            plane: (g >= 0).then_some(g as usize),
            mesh,
            cells: cells.len(),
            cells_under_objects: under_count,
        });
    }
    CoverOutput { meshes, cell_px: cell }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::geom::pose::Similarity;
    use crate::geom::unlit::{render_unlit, DrawItem, EMPTY_COLOR};

    #[test]
    fn a_floor_and_a_wall_cover_the_image_and_continue_behind_an_object() {
        let cam = PinholeCamera::from_fov_y(1.0, 120, 90);
        // Floor 0.5 m below the camera (y down: +y), wall at z = 3.
        let floor = Plane { normal: Vec3::new(0.0, -1.0, 0.0), offset: 0.5 };
        let wall = Plane { normal: Vec3::new(0.0, 0.0, -1.0), offset: 3.0 };
        let mut depth = GrayF32Image::new(120, 90, 0.0);
        for y in 0..90 {
            for x in 0..120 {
                let dir = cam.unproject(Vec2::new(x as f32, y as f32), 1.0);
                let t = [floor.intersect_ray(dir), wall.intersect_ray(dir)]
                    .into_iter()
                    .flatten()
                    .fold(f32::INFINITY, f32::min);
                depth.set(x, y, t);
            }
        }
        // An object in the middle at 1.5 m hides floor and wall.
        let mut objects = Mask::new(120, 90);
        for y in 30..70 {
            for x in 45..75 {
                objects.set(x, y, true);
                depth.set(x, y, 1.5);
            }
        }
        let tex = Rgba8Image::new(120, 90, [200, 100, 50, 255]);
        let mut object_depth = GrayF32Image::new(120, 90, 0.0);
        for (i, &m) in objects.data.iter().enumerate() {
            if m {
                object_depth.data[i] = 1.5;
            }
        }
        let out = cover_background(
            &[floor, wall],
            &[floor, wall],
            1.0,
            &depth,
            &objects,
            &object_depth,
            &cam,
            &tex,
            &["floor", "wall"],
            &CoverConfig::default(),
        );
        assert_eq!(
            out.meshes.len(),
            2,
            "no backdrop needed: {:?}",
            out.meshes.iter().map(|m| (m.plane, m.cells)).collect::<Vec<_>>()
        );
        assert!(out.meshes.iter().all(|m| m.cells_under_objects > 0));
        let items: Vec<DrawItem<'_>> = out
            .meshes
            .iter()
            .enumerate()
            .map(|(i, m)| DrawItem { mesh: &m.mesh, camera_from_object: Similarity::default(), id: i as u32 + 1 })
            .collect();
        let r = render_unlit(&cam, &Similarity::default(), &items, EMPTY_COLOR);
        assert_eq!(r.coverage(), 1.0);
        // Behind the object the surfaces are the planes (depth > the object's 1.5 m).
        for y in 30..70 {
            for x in 45..75 {
                assert!(r.depth[y * 120 + x] > 1.5, "{x},{y}");
            }
        }
        // Every rendered pixel lies on one of the planes.
        for (i, &z) in r.depth.iter().enumerate() {
            let p = cam.unproject(Vec2::new((i % 120) as f32, (i / 120) as f32), z);
            let d = floor.signed_distance(p).abs().min(wall.signed_distance(p).abs());
            assert!(d < 0.02 * z.max(1.0), "pixel {i}: {d}");
        }
    }

    #[test]
    fn non_planar_background_becomes_a_backdrop_at_its_depth() {
        let cam = PinholeCamera::from_fov_y(1.0, 64, 48);
        let mut depth = GrayF32Image::new(64, 48, 0.0);
        for y in 0..48 {
            for x in 0..64 {
                depth.set(x, y, 2.0 + 0.5 * ((x as f32) * 0.3).sin());
            }
        }
        let tex = Rgba8Image::new(64, 48, [10, 20, 30, 255]);
        let out = cover_background(
            &[],
            &[],
            2.0,
            &depth,
            &Mask::new(64, 48),
            &GrayF32Image::new(64, 48, 0.0),
            &cam,
            &tex,
            &[],
            &CoverConfig::default(),
        );
        assert_eq!(out.meshes.len(), 1);
        assert!(out.meshes[0].plane.is_none());
        let r = render_unlit(
            &cam,
            &Similarity::default(),
            &[DrawItem { mesh: &out.meshes[0].mesh, camera_from_object: Similarity::default(), id: 1 }],
            EMPTY_COLOR,
        );
        assert_eq!(r.coverage(), 1.0);
        assert!(r.color.pixels.iter().all(|p| *p == [10, 20, 30, 255]));
        // Scaled like the planes (x2), within the corner averaging.
        let z = r.depth[24 * 64 + 32];
        assert!((3.0..=5.0).contains(&z), "{z}");
    }
}
