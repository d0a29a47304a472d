//! Closed relief meshes lifted from an instance's depth and mask: the embedded default of the
//! image-to-3D role (paper Sec. 3.1 uses Hunyuan3D 2.5; this is the
//! no-weights fallback).
//!
//! Construction (all in the input camera's OpenCV frame, metres):
//! 1. The mask is cut into square cells of [`ReliefConfig::cell_px`] pixels; a cell is inside when
//!    at least half of its pixels are. Only the largest 4-connected group of cells is kept, and
//!    cells that touch another only at a corner get one of the two shared neighbours added, so
//!    that every vertex is manifold. Holes in the mask are kept (a mug handle stays a handle)
//!    unless [`ReliefConfig::fill_holes`] is set.
//! 2. Front surface: one vertex per cell corner, back-projected at the mean of the adjacent
//!    cells' depths (each cell's depth is the median of its valid depth pixels; invalid depth is
//!    filled from the object's own neighbouring depth first).
//! 3. Back surface, on the same camera rays as the front (so the silhouette seen from the input
//!    camera is the mask exactly), by the volume of the silhouette ([`ReliefConfig::shapes`],
//!    [`crate::scene::shapes`]): the back of the box standing on the prior's support that
//!    explains a box-like silhouette ([`ReliefConfig::support`]); a measured front reflected
//!    through the object's centre for a centrally symmetric mask; else the front plus twice the
//!    silhouette's half-depth (solid of revolution or inflation), at most a half-depth behind
//!    the fitted axis. With shapes off, the slab: the front depth mirrored about a back plane at
//!    `nearest front depth (5th percentile) + thickness / 2`, where the thickness is the mask's
//!    width in metres times [`ReliefConfig::depth_to_width`]. Either way at least
//!    [`ReliefConfig::min_thickness_fraction`] of the thickness behind the front, and not beyond
//!    the object's support and the background behind it when they are known
//!    ([`ReliefConfig::backstops`]).
//! 4. Side walls join front and back along every boundary edge of the cell set (outer and hole
//!    boundaries), so the mesh is closed (every edge in exactly two triangles) and consistently
//!    oriented with outward normals.
//!
//! UVs: front vertices use the image coordinates of their pixel inside the texture crop (the
//! mask's bounding box plus a margin), so the input view shows the photo exactly; back vertices
//! use the pixel mirrored left-right about the box's centre line, so the back shows the front
//! mirrored and each side wall sweeps across the object's own colours. Texels of the crop outside
//! the mask take the nearest object colour, so no background reaches the mesh. Depth farther
//! than [`ReliefConfig::outlier_band`] mask widths from the object's median is dropped first.

use crate::geom::camera::PinholeCamera;
use crate::geom::image2d::{
    check_same_size, crop, fill_invalid_depth_within, GrayF32Image, ImageError, Mask, PixelBox,
};
use crate::geom::mesh::{Mesh, PbrMaterial, Rgba8Image};
use crate::geom::pose::Similarity;
use glam::{Quat, Vec2, Vec3};
use std::collections::HashSet;

/// Errors of relief meshing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReliefError {
    #[error(transparent)]
    Image(#[from] ImageError),
    #[error("the mask has no cell of {0}x{0} pixels at least half inside")]
    EmptyMask(u32),
    #[error("the instance has no valid depth inside its mask")]
    NoDepth,
    #[error("cell size must be at least 1 pixel")]
    BadCellSize,
}

/// Settings of [`relief_mesh`].
#[derive(Debug, Clone, PartialEq)]
pub struct ReliefConfig {
    /// Cell side in pixels (the grid resolution of the front surface). When `max_cells_across`
    /// asks for fewer cells, the cell grows.
    pub cell_px: u32,
    /// Largest number of cells along the longer side of the mask's box.
    pub max_cells_across: u32,
    /// Object depth (front to back) as a multiple of its width in metres.
    pub depth_to_width: f32,
    /// Smallest front-to-back gap, as a fraction of the thickness.
    pub min_thickness_fraction: f32,
    /// Fill holes of the mask before meshing (otherwise holes become tunnels).
    pub fill_holes: bool,
    /// Margin (pixels) of the texture crop around the mask's box.
    pub texture_margin_px: u32,
    /// Depth values farther than this multiple of the mask's width (metres) from the object's
    /// median depth are dropped before meshing (then filled from the object's own depth).
    pub outlier_band: f32,
    /// Centre the mesh at its bounding-box centre and return the offset as `camera_from_object`
    /// (otherwise the mesh is in camera coordinates and the pose is the identity).
    pub centre: bool,
    /// Surfaces behind the object, when known (the depth prior's floor or table and its far
    /// wall; normals towards the camera): the back stops at the first one its ray meets, so an
    /// object seen from above does not reach through its table (its thickness runs along the
    /// line of sight, which is then close to gravity) nor one far away through the wall.
    /// There the back keeps at least `min_thickness_on_support` of the thickness behind the
    /// front (a flat thing lying on the table stays thin instead of reaching
    /// `min_thickness_fraction` into it).
    pub backstops: Vec<crate::geom::plane::Plane>,
    pub min_thickness_on_support: f32,
    /// Volume from the silhouette ([`crate::scene::shapes`]): when enabled, the back on each ray
    /// is the shape's (step 3 of the module docs: the box's far side, the reflected front, or
    /// twice the silhouette's half-depth behind the front; the same shape the depth prior gives
    /// the front) instead of the front mirrored about a plane.
    pub shapes: crate::scene::shapes::ShapeConfig,
    /// Gravity's up in the camera frame, when known: the axis of solids of revolution (else
    /// the image's vertical).
    pub up: Option<Vec3>,
    /// The depth is measured (a sensor, a depth model), not the depth prior's guess: a
    /// centrally symmetric mask then gets its back by reflecting the front through the object's
    /// centre ([`crate::scene::shapes::ShapeKind::PointReflection`]). The prior's front is
    /// already the silhouette's shape, so reflecting it adds nothing.
    pub front_is_measured: bool,
    /// The depth prior's support plane (normal = up, towards the camera), when the front is
    /// the prior's: a box-like silhouette gets the back of the box standing on it that explains
    /// the silhouette ([`crate::scene::shapes::cuboid`]), when that box's front agrees with the
    /// front (an object standing on another object does not stand on the support).
    pub support: Option<crate::geom::plane::Plane>,
}

impl Default for ReliefConfig {
    fn default() -> Self {
        Self {
            cell_px: 2,
            max_cells_across: 96,
            depth_to_width: 1.0,
            min_thickness_fraction: 0.1,
            fill_holes: false,
            texture_margin_px: 2,
            outlier_band: 1.0,
            centre: true,
            backstops: Vec::new(),
            min_thickness_on_support: 0.02,
            shapes: crate::scene::shapes::ShapeConfig::default(),
            up: None,
            front_is_measured: true,
            support: None,
        }
    }
}

/// Output of [`relief_mesh`].
#[derive(Debug, Clone, PartialEq)]
pub struct ReliefResult {
    /// The closed, textured mesh (object frame when `centre`, else camera frame).
    pub mesh: Mesh,
    /// Maps mesh coordinates to camera-frame metres.
    pub camera_from_object: Similarity,
    /// Front-to-back thickness used (metres).
    pub thickness_m: f32,
    /// The crop of the photo used as texture (pixel box in the input image).
    pub texture_box: PixelBox,
    /// Number of cells meshed.
    pub cells: usize,
    /// The volume the back got (`None`: the mirrored slab) and the mask's mirror symmetry.
    pub shape: Option<(crate::scene::shapes::ShapeKind, f32)>,
}

/// Builds a closed relief mesh for one instance.
///
/// `depth` holds metres along the optical axis (0 or non-finite = unknown); `photo` gives the
/// texture. All three rasters must have the camera's image size.
///
/// # Errors
/// [`ReliefError`] on size mismatch, an empty mask, no valid depth in the mask, or a zero cell.
pub fn relief_mesh(
    photo: &Rgba8Image,
    depth: &GrayF32Image,
    mask: &Mask,
    camera: &PinholeCamera,
    config: &ReliefConfig,
) -> Result<ReliefResult, ReliefError> {
    check_same_size((photo.width, photo.height), mask.size())?;
    check_same_size(depth.size(), mask.size())?;
    check_same_size((camera.width, camera.height), mask.size())?;
    if config.cell_px == 0 || config.max_cells_across == 0 {
        return Err(ReliefError::BadCellSize);
    }
    let mask = if config.fill_holes { mask.fill_holes() } else { mask.clone() };
    let bbox = mask.bounding_box().ok_or(ReliefError::EmptyMask(config.cell_px))?;
    let longer = bbox.width().max(bbox.height());
    let cell = config.cell_px.max(longer.div_ceil(config.max_cells_across));

    // Depth: drop values far from the object's own (background or occluder depth bleeding into
    // the mask at its edges would pull the front into long sheets), then fill holes inside the
    // mask from the object's own depth (not the background's).
    let depth_in = depth;
    let depth = fill_invalid_depth_within(&reject_depth_outliers(depth, &mask, camera, config.outlier_band), &mask);

    // Cell occupancy.
    let gw = bbox.width().div_ceil(cell) as i64;
    let gh = bbox.height().div_ceil(cell) as i64;
    let mut inside = vec![false; (gw * gh) as usize];
    let mut cell_depth = vec![0.0f32; (gw * gh) as usize];
    let mut samples = Vec::new();
    for cj in 0..gh {
        for ci in 0..gw {
            let (x0, y0) = (bbox.x0 + ci as u32 * cell, bbox.y0 + cj as u32 * cell);
            let (x1, y1) = ((x0 + cell).min(mask.width), (y0 + cell).min(mask.height));
            let (mut count, mut total) = (0u32, 0u32);
            samples.clear();
            for y in y0..y1 {
                for x in x0..x1 {
                    total += 1;
                    if mask.get(x, y) {
                        count += 1;
                        let d = depth.get(x, y);
                        if d > 0.0 {
                            samples.push(d);
                        }
                    }
                }
            }
            let k = (cj * gw + ci) as usize;
            if 2 * count >= cell * cell && total > 0 && !samples.is_empty() {
                inside[k] = true;
                cell_depth[k] = median(&mut samples);
            }
        }
    }
    if !inside.iter().any(|&b| b) {
        return Err(if mask.area() > 0 { ReliefError::NoDepth } else { ReliefError::EmptyMask(config.cell_px) });
    }
    let cells_mask = Mask { width: gw as u32, height: gh as u32, data: inside };
    let mut cells_mask = cells_mask.largest_component();
    make_vertex_manifold(&mut cells_mask);
    // Cells added by the manifold repair need a depth: the mean of their inside neighbours.
    for k in 0..cells_mask.data.len() {
        if cells_mask.data[k] && cell_depth[k] <= 0.0 {
            let (ci, cj) = ((k as i64) % gw, (k as i64) / gw);
            let (mut s, mut c) = (0.0, 0);
            for (dx, dy) in crate::geom::image2d::NEIGHBOURS_8 {
                let (x, y) = (ci + dx, cj + dy);
                if x >= 0 && y >= 0 && x < gw && y < gh && cell_depth[(y * gw + x) as usize] > 0.0 {
                    s += cell_depth[(y * gw + x) as usize];
                    c += 1;
                }
            }
            cell_depth[k] = if c > 0 { s / c as f32 } else { 1.0 };
        }
    }
    let at = |ci: i64, cj: i64| ci >= 0 && cj >= 0 && ci < gw && cj < gh && cells_mask.data[(cj * gw + ci) as usize];

    // Corner vertices: (gw + 1) x (gh + 1) lattice; index map.
    let lw = gw + 1;
    let mut corner_index = vec![u32::MAX; ((gw + 1) * (gh + 1)) as usize];
    let mut front_pixels: Vec<Vec2> = Vec::new();
    let mut front_depths: Vec<f32> = Vec::new();
    for vj in 0..=gh {
        for vi in 0..=gw {
            let (mut s, mut c) = (0.0f32, 0u32);
            for (ci, cj) in [(vi - 1, vj - 1), (vi, vj - 1), (vi - 1, vj), (vi, vj)] {
                if at(ci, cj) {
                    s += cell_depth[(cj * gw + ci) as usize];
                    c += 1;
                }
            }
            if c > 0 {
                corner_index[(vj * lw + vi) as usize] = front_pixels.len() as u32;
                // Corner (vi, vj) is the pixel-edge point between pixel centres.
                let px = Vec2::new(
                    bbox.x0 as f32 + (vi as u32 * cell) as f32 - 0.5,
                    bbox.y0 as f32 + (vj as u32 * cell) as f32 - 0.5,
                );
                front_pixels.push(px);
                front_depths.push(s / c as f32);
            }
        }
    }
    let nv = front_pixels.len();

    // Thickness from the mask's width in metres at the median depth.
    let mut sorted = front_depths.clone();
    let z_med = median(&mut sorted);
    let width_m = bbox.width() as f32 * z_med / camera.fx;
    let thickness = (width_m * config.depth_to_width).max(1e-4);
    // The object's depth extent starts at its nearest visible point: mirror about half a
    // thickness behind it (about the median front depth, an object whose visible surface recedes,
    // like a box's top face, came out half that recession too deep).
    let z_near = {
        let k = sorted.len() / 20;
        sorted[k.min(sorted.len() - 1)]
    };
    let z_mirror = z_near.max(z_med - 0.5 * thickness) + 0.5 * thickness;
    let shape = if config.shapes.enabled {
        // What hides the object: nearer depth just outside its mask (another object in front).
        let occluders = nearer_outside(depth_in, &mask, bbox.padded(4 * cell, mask.width, mask.height), z_med);
        crate::scene::shapes::silhouette_shape(&mask, camera, config.up, Some(&occluders), &config.shapes)
    } else {
        None
    };
    // With a shape, the object is as deep as the silhouette says: the thickness is its largest
    // depth extent (for the smallest gap and the support's share).
    let thickness = match &shape {
        Some(s) => (2.0 * s.max_half_depth_px * z_med / camera.fx).max(1e-4),
        None => thickness,
    };
    let min_gap = config.min_thickness_fraction * thickness;
    // Half-depth (metres) at a corner: the mean over its inside pixels.
    let corner_half_depth = |p: Vec2, z: f32| -> f32 {
        let Some(s) = &shape else { return 0.0 };
        let (mut sum, mut c) = (0.0, 0);
        for (dx, dy) in [(-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)] {
            let (x, y) = (p.x + dx, p.y + dy);
            if mask.get_or_false(x.round() as i64, y.round() as i64) {
                sum += s.half_depth_m(camera, x, y, z);
                c += 1;
            }
        }
        if c > 0 {
            sum / c as f32
        } else {
            0.0
        }
    };

    let tex_box = bbox.padded(config.texture_margin_px, photo.width, photo.height);
    let uv_of = |p: Vec2| {
        Vec2::new(
            (p.x + 0.5 - tex_box.x0 as f32) / tex_box.width() as f32,
            (p.y + 0.5 - tex_box.y0 as f32) / tex_box.height() as f32,
        )
    };

    let mut positions = Vec::with_capacity(2 * nv);
    let mut uvs = Vec::with_capacity(2 * nv);
    for k in 0..nv {
        positions.push(camera.unproject(front_pixels[k], front_depths[k]));
        uvs.push(uv_of(front_pixels[k]));
    }
    // The back shows the front mirrored left-right about the mask box's vertical centre line
    // (read from behind, a label reads as from the front), so the side walls sweep across the
    // object's own colours from one side to the other instead of stretching one boundary pixel
    // along the view direction.
    let mirror_x = (bbox.x0 + bbox.x1) as f32 - 1.0;
    let half_depths: Vec<f32> = (0..nv).map(|k| corner_half_depth(front_pixels[k], front_depths[k])).collect();
    // The shape's axis lies a half-depth behind the front; where the front is a hollow (a
    // mug's opening seen from above shows its inner bottom), front + 2 half-depths would reach
    // far behind the object: the back stops a half-depth behind the axis, fitted as a line
    // along the axis's image over the whole front (depth grows along it when the camera looks
    // down).
    let axis_depth = shape.as_ref().and_then(|s| {
        let along: Vec<f32> = front_pixels.iter().map(|p| (*p - s.axis_point).dot(s.axis_dir)).collect();
        let axis: Vec<f32> = (0..nv).map(|k| front_depths[k] + half_depths[k]).collect();
        robust_line(&along, &axis).map(|(a, b)| (a, b, along))
    });
    // Point reflection: the back at pixel q is the front at 2c - q reflected through the
    // centre's depth (the axis line at the centroid, so the mean depth extent is the shape's).
    let reflect = shape
        .as_ref()
        .filter(|s| config.front_is_measured && s.point_symmetry >= config.shapes.min_point_symmetry)
        .and_then(|s| {
            let (a, b, _) = axis_depth.as_ref()?;
            let zc = a + b * (s.centroid - s.axis_point).dot(s.axis_dir);
            Some((s.centroid, zc))
        });
    // A box on the prior's support, when its entry depths are the front's.
    let boxed = match (&shape, config.support) {
        (Some(s), Some(support)) if !config.front_is_measured => {
            crate::scene::shapes::box_shape(&mask, camera, &support, s.kind, &config.shapes).filter(|c| {
                let mut diffs: Vec<f32> = (0..nv)
                    .filter_map(|k| {
                        c.ray_depths(camera, front_pixels[k]).map(|(z_in, _)| (z_in - front_depths[k]).abs())
                    })
                    .collect();
                diffs.len() * 2 >= nv && median(&mut diffs) <= 0.25 * c.half.min_element()
            })
        }
        _ => None,
    };
    for k in 0..nv {
        let zf = front_depths[k];
        // The box's far side; else the front reflected through the centre; else the front plus
        // twice the half-depth, at most a half-depth behind the axis; without a shape the slab.
        let box_back = boxed.and_then(|c| c.ray_depths(camera, front_pixels[k])).map(|(_, z_out)| z_out);
        let reflected = || {
            let (c, zc) = reflect?;
            let q = 2.0 * c - front_pixels[k];
            // The front at the reflected corner: a pixel next to it inside the mask.
            [(0.5, 0.5), (-0.5, 0.5), (0.5, -0.5), (-0.5, -0.5)]
                .into_iter()
                .map(|(dx, dy)| ((q.x + dx).round() as i64, (q.y + dy).round() as i64))
                .find(|&(x, y)| mask.get_or_false(x, y))
                .map(|(x, y)| 2.0 * zc - depth.get(x as u32, y as u32))
                // A noisy or flying front pixel must not throw the back far away: no ray through
                // the object crosses more than 1.5 x its largest depth extent.
                .map(|zb| zb.min(zf + 1.5 * thickness))
        };
        let shaped = || {
            let hd = half_depths[k];
            let through = zf + 2.0 * hd;
            match &axis_depth {
                Some((a, b, along)) => through.min(a + b * along[k] + hd),
                None => through,
            }
        };
        let mut zb = match (&shape, box_back) {
            (None, _) => 2.0 * z_mirror - zf,
            (Some(_), Some(z_out)) => z_out,
            (Some(_), None) => reflected().unwrap_or_else(shaped),
        }
        .max(zf + min_gap);
        // Where the ray first meets a surface behind the object (rays going towards it only).
        let ray = camera.unproject(front_pixels[k], 1.0);
        let stop = config
            .backstops
            .iter()
            .filter_map(|s| {
                let towards = ray.dot(s.normal);
                (towards < -1e-6).then(|| -s.offset / towards)
            })
            .filter(|z| *z > 0.0)
            .fold(f32::INFINITY, f32::min);
        if stop.is_finite() {
            zb = zb.min(stop).max(zf + config.min_thickness_on_support * thickness);
        }
        positions.push(camera.unproject(front_pixels[k], zb));
        uvs.push(uv_of(Vec2::new(mirror_x - front_pixels[k].x, front_pixels[k].y)));
    }

    // Front triangles: normal towards the camera (-z). In pixel axes (x right, y down) with
    // camera z forward, (a, c, b) of a quad a=(i,j) b=(i+1,j) c=(i+1,j+1) d=(i,j+1) faces -z.
    let mut indices = Vec::new();
    let mut directed: HashSet<(u32, u32)> = HashSet::new();
    let mut front_tris = Vec::new();
    for cj in 0..gh {
        for ci in 0..gw {
            if !at(ci, cj) {
                continue;
            }
            let v = |i: i64, j: i64| corner_index[(j * lw + i) as usize];
            let (a, b, c, d) = (v(ci, cj), v(ci + 1, cj), v(ci + 1, cj + 1), v(ci, cj + 1));
            front_tris.push([a, c, b]);
            front_tris.push([a, d, c]);
        }
    }
    for t in &front_tris {
        for e in 0..3 {
            directed.insert((t[e], t[(e + 1) % 3]));
        }
    }
    let off = nv as u32;
    for t in &front_tris {
        indices.extend_from_slice(t);
        // Back: reversed winding.
        indices.extend_from_slice(&[t[0] + off, t[2] + off, t[1] + off]);
    }
    // Side walls along boundary edges (directed edge p->q of the front without its reverse).
    for t in &front_tris {
        for e in 0..3 {
            let (p, q) = (t[e], t[(e + 1) % 3]);
            if !directed.contains(&(q, p)) {
                indices.extend_from_slice(&[q, p, p + off]);
                indices.extend_from_slice(&[q, p + off, q + off]);
            }
        }
    }

    // Texels outside the mask take the nearest object colour: bilinear sampling at the boundary
    // and the mirrored back never pick up the background.
    let texture = crop_object_colours(photo, &mask, tex_box);
    let material = PbrMaterial {
        name: "relief".to_owned(),
        base_color_factor: [1.0; 4],
        base_color_texture: Some(texture),
        ..PbrMaterial::default()
    };
    let mut mesh = Mesh { positions, normals: Vec::new(), uvs, colors: Vec::new(), indices, material };
    let mut camera_from_object = Similarity::new(Quat::IDENTITY, Vec3::ZERO, 1.0);
    if config.centre {
        if let Some((lo, hi)) = mesh.bounds() {
            let c = 0.5 * (lo + hi);
            for p in &mut mesh.positions {
                *p -= c;
            }
            camera_from_object.translation = c;
        }
    }
    mesh.compute_normals();
    Ok(ReliefResult {
        mesh,
        camera_from_object,
        thickness_m: thickness,
        texture_box: tex_box,
        cells: cells_mask.area(),
        shape: shape.as_ref().map(|s| {
            if let Some(c) = boxed {
                (crate::scene::shapes::ShapeKind::Cuboid, c.iou)
            } else if reflect.is_some() {
                (crate::scene::shapes::ShapeKind::PointReflection, s.point_symmetry)
            } else {
                (s.kind, s.symmetry)
            }
        }),
    })
}

/// `depth` with the values under `mask` that lie farther than `band` x the mask's width (in
/// metres at the median depth) from the median depth set to 0. An object's depth spans at most
/// about its width; farther values are the background or an occluder seen through the mask's
/// edge.
pub fn reject_depth_outliers(depth: &GrayF32Image, mask: &Mask, camera: &PinholeCamera, band: f32) -> GrayF32Image {
    let mut vals: Vec<f32> =
        mask.data.iter().zip(&depth.data).filter(|(m, d)| **m && **d > 0.0 && d.is_finite()).map(|(_, d)| *d).collect();
    let Some(bbox) = mask.bounding_box() else { return depth.clone() };
    if vals.is_empty() || !(band.is_finite() && band > 0.0) {
        return depth.clone();
    }
    let z_med = median(&mut vals);
    let width_m = bbox.width().max(bbox.height()) as f32 * z_med / camera.fx;
    let limit = band * width_m;
    let mut out = depth.clone();
    for (d, &m) in out.data.iter_mut().zip(&mask.data) {
        if m && (*d - z_med).abs() > limit {
            *d = 0.0;
        }
    }
    out
}

/// The crop `b` of `photo` where pixels outside `mask` take the colour of the nearest pixel
/// inside it (breadth-first from the mask, 8-neighbours).
pub fn crop_object_colours(photo: &Rgba8Image, mask: &Mask, b: PixelBox) -> Rgba8Image {
    let mut out = crop(photo, b);
    let (w, h) = (out.width as usize, out.height as usize);
    let mut done = vec![false; w * h];
    let mut queue = std::collections::VecDeque::new();
    for y in 0..h {
        for x in 0..w {
            let (gx, gy) = (b.x0 + x as u32, b.y0 + y as u32);
            if gx < mask.width && gy < mask.height && mask.get(gx, gy) {
                done[y * w + x] = true;
                queue.push_back((x, y));
            }
        }
    }
    if queue.is_empty() {
        return out;
    }
    while let Some((x, y)) = queue.pop_front() {
        let c = out.get(x as u32, y as u32);
        for (dx, dy) in crate::geom::image2d::NEIGHBOURS_8 {
            let (nx, ny) = (x as i64 + dx, y as i64 + dy);
            if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                continue;
            }
            let k = ny as usize * w + nx as usize;
            if !done[k] {
                done[k] = true;
                out.set(nx as u32, ny as u32, c);
                queue.push_back((nx as usize, ny as usize));
            }
        }
    }
    out
}

/// Adds cells until no two cells touch only at a corner (a non-manifold vertex).
fn make_vertex_manifold(cells: &mut Mask) {
    let (w, h) = (cells.width as i64, cells.height as i64);
    loop {
        let mut changed = false;
        for j in 0..h - 1 {
            for i in 0..w - 1 {
                let a = cells.get(i as u32, j as u32);
                let b = cells.get(i as u32 + 1, j as u32);
                let c = cells.get(i as u32, j as u32 + 1);
                let d = cells.get(i as u32 + 1, j as u32 + 1);
                if a && d && !b && !c {
                    cells.set(i as u32 + 1, j as u32, true);
                    changed = true;
                } else if b && c && !a && !d {
                    cells.set(i as u32, j as u32, true);
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }
}

/// The pixels of box `b` outside `mask` whose depth is nearer than `z` by more than 3 %:
/// whatever stands in front of the object there.
fn nearer_outside(depth: &GrayF32Image, mask: &Mask, b: PixelBox, z: f32) -> Mask {
    let mut out = Mask::new(mask.width, mask.height);
    for y in b.y0..b.y1 {
        for x in b.x0..b.x1 {
            let d = depth.get(x, y);
            if !mask.get(x, y) && d.is_finite() && d > 0.0 && d < 0.97 * z {
                out.set(x, y, true);
            }
        }
    }
    out
}

/// Least-squares line `y = a + b x`, refitted once without the points whose residual exceeds
/// 2.5 x the median absolute residual (hollows and occluder bleed). `None` below 3 points.
fn robust_line(x: &[f32], y: &[f32]) -> Option<(f32, f32)> {
    let fit = |keep: &dyn Fn(usize) -> bool| -> Option<(f32, f32)> {
        let (mut n, mut sx, mut sy, mut sxx, mut sxy) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for i in (0..x.len()).filter(|&i| keep(i)) {
            let (xi, yi) = (f64::from(x[i]), f64::from(y[i]));
            n += 1.0;
            sx += xi;
            sy += yi;
            sxx += xi * xi;
            sxy += xi * yi;
        }
        if n < 3.0 {
            return None;
        }
        let det = n * sxx - sx * sx;
        let b = if det.abs() > 1e-9 * n * n { (n * sxy - sx * sy) / det } else { 0.0 };
        Some((((sy - b * sx) / n) as f32, b as f32))
    };
    let (a, b) = fit(&|_| true)?;
    let res: Vec<f32> = x.iter().zip(y).map(|(xi, yi)| (yi - a - b * xi).abs()).collect();
    let mad = median(&mut res.clone()).max(1e-6);
    fit(&|i| res[i] <= 2.5 * mad).or(Some((a, b)))
}

fn median(v: &mut [f32]) -> f32 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Topology report of a triangle mesh (used by tests and by callers that accept user meshes).
#[derive(Debug, Clone, PartialEq)]
pub struct MeshTopology {
    /// Every undirected edge is used by exactly two triangles.
    pub closed: bool,
    /// Every directed edge occurs at most once and its reverse exactly once (consistent winding).
    pub consistently_oriented: bool,
    /// Every vertex's triangle fan is one disc (single cycle of neighbours).
    pub vertex_manifold: bool,
    /// Signed volume (positive for outward-facing counter-clockwise triangles).
    pub signed_volume: f64,
    /// V - E + F.
    pub euler_characteristic: i64,
}

/// Checks closedness, orientation and vertex-manifoldness, and computes the signed volume.
pub fn mesh_topology(mesh: &Mesh) -> MeshTopology {
    use std::collections::HashMap;
    let mut undirected: HashMap<(u32, u32), u32> = HashMap::new();
    let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
    let mut volume = 0.0f64;
    for t in mesh.indices.chunks_exact(3) {
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            *directed.entry((a, b)).or_default() += 1;
            *undirected.entry((a.min(b), a.max(b))).or_default() += 1;
        }
        let [p, q, r] = [t[0], t[1], t[2]].map(|i| mesh.positions[i as usize].as_dvec3());
        volume += p.dot(q.cross(r)) / 6.0;
    }
    let closed = undirected.values().all(|&c| c == 2);
    let consistently_oriented = directed.iter().all(|(&(a, b), &c)| c == 1 && directed.get(&(b, a)) == Some(&1));
    // Vertex manifold: the "opposite edges" around each vertex form one cycle.
    let mut fans: HashMap<u32, Vec<(u32, u32)>> = HashMap::new();
    for t in mesh.indices.chunks_exact(3) {
        for e in 0..3 {
            fans.entry(t[e]).or_default().push((t[(e + 1) % 3], t[(e + 2) % 3]));
        }
    }
    let vertex_manifold = fans.values().all(|fan| {
        let next: HashMap<u32, u32> = fan.iter().copied().collect();
        if next.len() != fan.len() {
            return false;
        }
        let start = fan[0].0;
        let mut cur = start;
        let mut steps = 0;
        loop {
            let Some(&n) = next.get(&cur) else { return false };
            cur = n;
            steps += 1;
            if cur == start || steps > fan.len() {
                break;
            }
        }
        cur == start && steps == fan.len()
    });
    let used: HashSet<u32> = mesh.indices.iter().copied().collect();
    let euler = used.len() as i64 - undirected.len() as i64 + (mesh.indices.len() / 3) as i64;
    MeshTopology { closed, consistently_oriented, vertex_manifold, signed_volume: volume, euler_characteristic: euler }
}
