//! Geometry-condition maps and confidence-weighted back-projection into UV space (paper
//! Sec. 3.3): the CPU reference of `zeroscene_gpu::condition` and `zeroscene_gpu::backproject`.
//!
//! Over 700 lines since the 120-column formatting: the CPU reference of two GPU kernels
//! kept in one file so that each function sits next to the one the GPU tests match it against.
//!
//! 1. [`render_conditions`] rasterises a mesh from a [`View`] into per-pixel object-space
//!    position (3), normal (3) and depth-edge (1) maps, the 7-channel condition G of the paper,
//!    plus depth (metres along the optical axis) and UV maps.
//! 2. [`rasterize_uv_atlas`] rasterises the mesh in UV space: each texel of the atlas gets the
//!    surface point and normal it shows.
//! 3. [`backproject`] gathers, for every texel, the colour of each view that sees its point:
//!    confidence = cos(angle between the normal and the direction to the camera), zero beyond
//!    [`TextureBackprojectConfig::max_angle_deg`] (60 deg), zero on depth edges, times the
//!    view's weight; texture = sum(colour x confidence) / sum(confidence). Texels no view sees
//!    keep confidence 0 and are filled by [`fill_unseen_push_pull`].
//!
//! Sampling conventions (shared with the GPU shaders, so that both give the same answer):
//! pixel (i, j) of a view samples the camera ray through pixel coordinates (i, j) (OpenCV
//! centres, see [`PinholeCamera`]); texel (x, y) samples UV ((x + 0.5) / W, (y + 0.5) / H) (glTF,
//! v down). Attributes are interpolated perspective-correctly in views and affinely in UV space.
//! Triangles are two-sided; triangles with a vertex nearer than the view's near distance are
//! skipped. A texel projects to view pixel coordinates (u, v): its depth test and edge test use
//! the nearest pixel (floor(u + 0.5), floor(v + 0.5)), its colour is the bilinear sample at (u, v). Colours are
//! averaged in the stored (sRGB-encoded) values, scaled to 0..1.
//!
//! (`raster.rs` renders depth and labels only; this module needs per-pixel attributes, so it has
//! its own barycentric rasteriser with the same pixel convention.)
//!
//! ```
//! use zeroscene_core::texturing::backproject::*;
//! use zeroscene_core::geom::mesh::{Mesh, Rgba8Image};
//! use zeroscene_core::texturing::views::{default_views, ViewSetConfig};
//! use glam::Vec3;
//! let mesh = Mesh::cuboid(Vec3::splat(0.5));
//! let config = ViewSetConfig { resolution: 64, ..ViewSetConfig::default() };
//! let views = default_views(&config, Vec3::splat(-0.5), Vec3::splat(0.5)).unwrap();
//! let maps: Vec<_> = views.iter().map(|v| render_conditions(&mesh, v, &ConditionConfig::default()).unwrap()).collect();
//! // Every view photographs a uniformly red object.
//! let images: Vec<_> = maps.iter().map(|m| Rgba8Image::new(m.width, m.height, [255, 0, 0, 255])).collect();
//! let inputs: Vec<_> = views.iter().zip(&maps).zip(&images).map(|((v, m), i)| ViewImage { view: v, maps: m, image: i }).collect();
//! let atlas = rasterize_uv_atlas(&mesh, 32, 32).unwrap();
//! let result = backproject(&atlas, &inputs, &TextureBackprojectConfig::default()).unwrap();
//! let seen = result.confidence.iter().filter(|&&c| c > 0.0).count();
//! assert!(seen > 0);
//! for (c, w) in result.color.iter().zip(&result.confidence) {
//!     if *w > 0.0 { assert!((c[0] - 1.0).abs() < 1e-5 && c[1].abs() < 1e-5); }
//! }
//! ```

use crate::geom::camera::PinholeCamera;
use crate::geom::mesh::{Mesh, MeshError, Rgba8Image};
use crate::texturing::views::View;
use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// Settings of the condition maps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ConditionConfig {
    /// A covered pixel is a depth edge when one of its 8 neighbours is empty or differs in depth
    /// by more than this fraction of its own depth. The paper (Sec. 3.3) gives no threshold: 1 %
    /// is about 20x the depth step of a surface at 60 deg between neighbouring pixels of the
    /// default views, so smooth surfaces are never edges.
    pub depth_edge_threshold_rel: f32,
}

impl Default for ConditionConfig {
    fn default() -> Self {
        Self { depth_edge_threshold_rel: 0.01 }
    }
}

/// Per-pixel maps of one view, row-major, top row first. Empty pixels have depth 0, zero
/// position/normal/uv and edge 0.
#[derive(Debug, Clone, PartialEq)]
pub struct ConditionMaps {
    pub width: u32,
    pub height: u32,
    /// Object-space surface point.
    pub position: Vec<Vec3>,
    /// Object-space unit normal (interpolated vertex normals).
    pub normal: Vec<Vec3>,
    /// Depth along the optical axis (metres); 0 = no surface.
    pub depth: Vec<f32>,
    pub uv: Vec<Vec2>,
    /// 1 on depth edges, else 0.
    pub edge: Vec<f32>,
}

impl ConditionMaps {
    /// The 7-channel condition G of the paper at pixel `i`: normal (3), position (3), edge (1).
    pub fn condition7(&self, i: usize) -> [f32; 7] {
        let (n, p) = (self.normal[i], self.position[i]);
        [n.x, n.y, n.z, p.x, p.y, p.z, self.edge[i]]
    }

    /// Number of pixels with a surface.
    pub fn covered_count(&self) -> usize {
        self.depth.iter().filter(|&&d| d > 0.0).count()
    }
}

/// The surface point and normal shown by each texel of a UV atlas.
#[derive(Debug, Clone, PartialEq)]
pub struct TexelAtlas {
    pub width: u32,
    pub height: u32,
    pub position: Vec<Vec3>,
    pub normal: Vec<Vec3>,
    /// True where a triangle covers the texel centre.
    pub covered: Vec<bool>,
}

/// Settings of the back-projection (paper Sec. 3.3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TextureBackprojectConfig {
    /// Views whose direction makes a larger angle with the normal get zero confidence (paper: 60).
    pub max_angle_deg: f32,
    /// A texel is visible in a view when its depth `z` exceeds the view's depth at its nearest
    /// pixel by at most `depth_tolerance_px * (z / fx) * (1 + tan(angle))`: this many pixel
    /// footprints, widened on slanted surfaces (the depth step between the texel and the nearest
    /// pixel centre grows with tan(angle); at most 0.71 footprints x tan(angle)). The paper gives
    /// no value. A tolerance relative to depth alone (e.g. 0.5 %) lets surfaces just behind a thin
    /// shell (an eyeball over its socket) take the shell's colour.
    pub depth_tolerance_px: f32,
}

impl Default for TextureBackprojectConfig {
    fn default() -> Self {
        Self { max_angle_deg: 60.0, depth_tolerance_px: 1.5 }
    }
}

/// The depth tolerance of [`TextureBackprojectConfig::depth_tolerance_px`] for a point at depth
/// `z` seen at an angle whose cosine is `cos_angle` (> 0) by a camera of focal length `fx`.
pub fn depth_tolerance(config: &TextureBackprojectConfig, z: f32, fx: f32, cos_angle: f32) -> f32 {
    let tan = (1.0 - cos_angle * cos_angle).max(0.0).sqrt() / cos_angle;
    config.depth_tolerance_px * (z / fx) * (1.0 + tan)
}

/// One photographed view: its camera, its condition maps (depth and edges are used) and its image.
#[derive(Debug, Clone, Copy)]
pub struct ViewImage<'a> {
    pub view: &'a View,
    pub maps: &'a ConditionMaps,
    pub image: &'a Rgba8Image,
}

/// The back-projected texture before filling.
#[derive(Debug, Clone, PartialEq)]
pub struct BackprojectResult {
    pub width: u32,
    pub height: u32,
    /// Confidence-weighted mean colour (RGBA 0..1); zero where unseen.
    pub color: Vec<[f32; 4]>,
    /// Total confidence; 0 marks a texel no view sees.
    pub confidence: Vec<f32>,
}

impl BackprojectResult {
    /// True where some view saw the texel.
    pub fn seen(&self, i: usize) -> bool {
        self.confidence[i] > 0.0
    }

    /// Fraction of texels seen by some view.
    pub fn seen_fraction(&self) -> f32 {
        self.confidence.iter().filter(|&&c| c > 0.0).count() as f32 / self.confidence.len().max(1) as f32
    }

    /// The colours as RGBA8 (unseen texels transparent black).
    pub fn to_rgba8(&self) -> Rgba8Image {
        let mut out = Rgba8Image::new(self.width, self.height, [0; 4]);
        for (px, c) in out.pixels.iter_mut().zip(&self.color) {
            *px = c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8);
        }
        out
    }
}

/// Errors of this module.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BackprojectError {
    #[error("mesh is invalid: {0}")]
    InvalidMesh(#[from] MeshError),
    #[error("mesh has no UVs")]
    NoUvs,
    #[error("image size {width}x{height} is not usable")]
    BadSize { width: u32, height: u32 },
    #[error("view {view}: image is {image_width}x{image_height}, maps are {maps_width}x{maps_height}, camera is {camera_width}x{camera_height}")]
    SizeMismatch {
        view: usize,
        image_width: u32,
        image_height: u32,
        maps_width: u32,
        maps_height: u32,
        camera_width: u32,
        camera_height: u32,
    },
    /// A GPU implementation failed (device limits, read-back).
    #[error("GPU back-projection: {0}")]
    Device(String),
}

/// Largest image side accepted (pixels).
pub const MAX_SIDE: u32 = 16384;

fn check_size(width: u32, height: u32) -> Result<(), BackprojectError> {
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        return Err(BackprojectError::BadSize { width, height });
    }
    Ok(())
}

fn normals_of(mesh: &Mesh) -> Vec<Vec3> {
    if mesh.normals.len() == mesh.positions.len() {
        mesh.normals.clone()
    } else {
        let mut m = mesh.clone();
        m.compute_normals();
        m.normals
    }
}

#[inline]
fn edge_fn(a: Vec2, b: Vec2, p: Vec2) -> f32 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// Calls `f(x, y, [b0, b1, b2])` for every pixel centre `(x + offset, y + offset)` inside the
/// screen-space triangle `s` (both windings), with screen-space barycentrics.
fn raster_triangle(s: [Vec2; 3], width: u32, height: u32, offset: f32, mut f: impl FnMut(usize, usize, [f32; 3])) {
    let area = edge_fn(s[0], s[1], s[2]);
    if area.abs() < 1e-12 || !area.is_finite() {
        return;
    }
    let lo = s[0].min(s[1]).min(s[2]) - Vec2::splat(offset);
    let hi = s[0].max(s[1]).max(s[2]) - Vec2::splat(offset);
    let x0 = lo.x.ceil().max(0.0) as i64;
    let y0 = lo.y.ceil().max(0.0) as i64;
    let x1 = (hi.x.floor() as i64).min(i64::from(width) - 1);
    let y1 = (hi.y.floor() as i64).min(i64::from(height) - 1);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let p = Vec2::new(x as f32 + offset, y as f32 + offset);
            let b0 = edge_fn(s[1], s[2], p) / area;
            let b1 = edge_fn(s[2], s[0], p) / area;
            let b2 = 1.0 - b0 - b1;
            if b0 < 0.0 || b1 < 0.0 || b2 < 0.0 {
                continue;
            }
            f(x as usize, y as usize, [b0, b1, b2]);
        }
    }
}

/// Renders the condition maps of `mesh` (object frame) seen from `view`.
///
/// # Errors
/// [`BackprojectError::InvalidMesh`] for a mesh failing [`Mesh::validate`],
/// [`BackprojectError::BadSize`] for a camera image size of 0 or above [`MAX_SIDE`].
pub fn render_conditions(
    mesh: &Mesh,
    view: &View,
    config: &ConditionConfig,
) -> Result<ConditionMaps, BackprojectError> {
    mesh.validate()?;
    let cam = &view.camera;
    let (w, h) = (cam.width, cam.height);
    check_size(w, h)?;
    let n_px = (w as usize) * (h as usize);
    let mut maps = ConditionMaps {
        width: w,
        height: h,
        position: vec![Vec3::ZERO; n_px],
        normal: vec![Vec3::ZERO; n_px],
        depth: vec![0.0; n_px],
        uv: vec![Vec2::ZERO; n_px],
        edge: vec![0.0; n_px],
    };
    let normals = normals_of(mesh);
    let has_uv = mesh.uvs.len() == mesh.positions.len();
    let in_cam: Vec<Vec3> = mesh.positions.iter().map(|&p| view.camera_from_object.transform_point3(p)).collect();
    let mut zbuf = vec![f32::INFINITY; n_px];
    for t in 0..mesh.triangle_count() {
        let idx = [mesh.indices[3 * t] as usize, mesh.indices[3 * t + 1] as usize, mesh.indices[3 * t + 2] as usize];
        let v = idx.map(|i| in_cam[i]);
        if v.iter().any(|p| p.z <= view.near_m) {
            continue;
        }
        let s = v.map(|p| Vec2::new(cam.fx * p.x / p.z + cam.cx, cam.fy * p.y / p.z + cam.cy));
        let inv_z = v.map(|p| 1.0 / p.z);
        raster_triangle(s, w, h, 0.0, |x, y, b| {
            let q = [b[0] * inv_z[0], b[1] * inv_z[1], b[2] * inv_z[2]];
            let z = 1.0 / (q[0] + q[1] + q[2]);
            let i = y * (w as usize) + x;
            if z < zbuf[i] {
                zbuf[i] = z;
                let pc = [q[0] * z, q[1] * z, q[2] * z];
                maps.depth[i] = z;
                maps.position[i] =
                    pc[0] * mesh.positions[idx[0]] + pc[1] * mesh.positions[idx[1]] + pc[2] * mesh.positions[idx[2]];
                maps.normal[i] =
                    (pc[0] * normals[idx[0]] + pc[1] * normals[idx[1]] + pc[2] * normals[idx[2]]).normalize_or_zero();
                if has_uv {
                    maps.uv[i] = pc[0] * mesh.uvs[idx[0]] + pc[1] * mesh.uvs[idx[1]] + pc[2] * mesh.uvs[idx[2]];
                }
            }
        });
    }
    maps.edge = depth_edges(&maps.depth, w, h, config.depth_edge_threshold_rel);
    Ok(maps)
}

/// The depth-edge map of a depth image (0 = empty): see [`ConditionConfig::depth_edge_threshold_rel`].
pub fn depth_edges(depth: &[f32], width: u32, height: u32, threshold_rel: f32) -> Vec<f32> {
    let (w, h) = (width as i64, height as i64);
    let mut edge = vec![0.0; depth.len()];
    for y in 0..h {
        for x in 0..w {
            let d = depth[(y * w + x) as usize];
            if d <= 0.0 {
                continue;
            }
            let mut is_edge = false;
            'n: for dy in -1..=1i64 {
                for dx in -1..=1i64 {
                    let (nx, ny) = (x + dx, y + dy);
                    if (dx == 0 && dy == 0) || nx < 0 || ny < 0 || nx >= w || ny >= h {
                        continue;
                    }
                    let dn = depth[(ny * w + nx) as usize];
                    if dn <= 0.0 || (dn - d).abs() > threshold_rel * d {
                        is_edge = true;
                        break 'n;
                    }
                }
            }
            if is_edge {
                edge[(y * w + x) as usize] = 1.0;
            }
        }
    }
    edge
}

/// Rasterises `mesh` in UV space into a `width` x `height` atlas.
///
/// # Errors
/// [`BackprojectError::NoUvs`] for a mesh without UVs, [`BackprojectError::InvalidMesh`] for an
/// invalid mesh, [`BackprojectError::BadSize`] for a bad atlas size.
pub fn rasterize_uv_atlas(mesh: &Mesh, width: u32, height: u32) -> Result<TexelAtlas, BackprojectError> {
    mesh.validate()?;
    check_size(width, height)?;
    if mesh.uvs.len() != mesh.positions.len() || mesh.uvs.is_empty() {
        return Err(BackprojectError::NoUvs);
    }
    let n = (width as usize) * (height as usize);
    let mut atlas = TexelAtlas {
        width,
        height,
        position: vec![Vec3::ZERO; n],
        normal: vec![Vec3::ZERO; n],
        covered: vec![false; n],
    };
    let normals = normals_of(mesh);
    let scale = Vec2::new(width as f32, height as f32);
    for t in 0..mesh.triangle_count() {
        let idx = [mesh.indices[3 * t] as usize, mesh.indices[3 * t + 1] as usize, mesh.indices[3 * t + 2] as usize];
        let s = idx.map(|i| mesh.uvs[i] * scale);
        raster_triangle(s, width, height, 0.5, |x, y, b| {
            let i = y * (width as usize) + x;
            atlas.covered[i] = true;
            atlas.position[i] =
                b[0] * mesh.positions[idx[0]] + b[1] * mesh.positions[idx[1]] + b[2] * mesh.positions[idx[2]];
            atlas.normal[i] =
                (b[0] * normals[idx[0]] + b[1] * normals[idx[1]] + b[2] * normals[idx[2]]).normalize_or_zero();
        });
    }
    Ok(atlas)
}

/// Bilinear sample of an RGBA8 image at pixel coordinates (pixel centres at integers), 0..1.
pub fn sample_pixel_bilinear(image: &Rgba8Image, p: Vec2) -> [f32; 4] {
    let x = p.x.clamp(0.0, image.width as f32 - 1.0);
    let y = p.y.clamp(0.0, image.height as f32 - 1.0);
    let x0 = (x.floor() as u32).min(image.width - 1);
    let y0 = (y.floor() as u32).min(image.height - 1);
    let x1 = (x0 + 1).min(image.width - 1);
    let y1 = (y0 + 1).min(image.height - 1);
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let (a, b, c, d) = (image.get(x0, y0), image.get(x1, y0), image.get(x0, y1), image.get(x1, y1));
    let mut out = [0.0; 4];
    for k in 0..4 {
        let top = f32::from(a[k]) * (1.0 - fx) + f32::from(b[k]) * fx;
        let bottom = f32::from(c[k]) * (1.0 - fx) + f32::from(d[k]) * fx;
        out[k] = (top * (1.0 - fy) + bottom * fy) / 255.0;
    }
    out
}

/// The confidence of `view` for a surface point with unit normal `n`, before the visibility test:
/// `weight * cos(angle)` when the angle is at most `max_angle`, else 0.
pub fn view_confidence(view: &View, p: Vec3, n: Vec3, cos_max_angle: f32) -> f32 {
    let c = view_cos(view, p, n);
    if c >= cos_max_angle && c > 0.0 {
        c * view.weight
    } else {
        0.0
    }
}

/// Cosine of the angle between the unit normal `n` at `p` and the direction to the view's camera.
pub fn view_cos(view: &View, p: Vec3, n: Vec3) -> f32 {
    n.dot((view.camera_position_in_object - p).normalize_or_zero())
}

/// Where a point lands in a view: `Some((pixel coordinates, nearest pixel index, depth))` when it
/// is in front of the camera and its nearest pixel is inside the image.
pub fn project_to_pixel(camera: &PinholeCamera, view: &View, p: Vec3) -> Option<(Vec2, usize, f32)> {
    let pc = view.camera_from_object.transform_point3(p);
    if pc.z <= view.near_m {
        return None;
    }
    let px = Vec2::new(camera.fx * pc.x / pc.z + camera.cx, camera.fy * pc.y / pc.z + camera.cy);
    let (ix, iy) = ((px.x + 0.5).floor(), (px.y + 0.5).floor());
    if ix < 0.0 || iy < 0.0 || ix >= camera.width as f32 || iy >= camera.height as f32 {
        return None;
    }
    Some((px, (iy as usize) * (camera.width as usize) + ix as usize, pc.z))
}

/// Back-projects the views into the atlas's texels (see the module docs).
///
/// # Errors
/// [`BackprojectError::SizeMismatch`] when a view's image, maps and camera differ in size.
pub fn backproject(
    atlas: &TexelAtlas,
    views: &[ViewImage<'_>],
    config: &TextureBackprojectConfig,
) -> Result<BackprojectResult, BackprojectError> {
    for (k, v) in views.iter().enumerate() {
        let c = &v.view.camera;
        if v.image.width != v.maps.width
            || v.image.height != v.maps.height
            || c.width != v.maps.width
            || c.height != v.maps.height
            || v.image.pixels.len() != (v.image.width as usize) * (v.image.height as usize)
        {
            return Err(BackprojectError::SizeMismatch {
                view: k,
                image_width: v.image.width,
                image_height: v.image.height,
                maps_width: v.maps.width,
                maps_height: v.maps.height,
                camera_width: c.width,
                camera_height: c.height,
            });
        }
    }
    let n = atlas.position.len();
    let mut result = BackprojectResult {
        width: atlas.width,
        height: atlas.height,
        color: vec![[0.0; 4]; n],
        confidence: vec![0.0; n],
    };
    let cos_max = config.max_angle_deg.to_radians().cos();
    for i in 0..n {
        if !atlas.covered[i] {
            continue;
        }
        let (p, nrm) = (atlas.position[i], atlas.normal[i]);
        let mut sum = [0.0f32; 4];
        let mut total = 0.0f32;
        for v in views {
            let conf = view_confidence(v.view, p, nrm, cos_max);
            if conf <= 0.0 {
                continue;
            }
            let Some((px, pi, z)) = project_to_pixel(&v.view.camera, v.view, p) else { continue };
            let d = v.maps.depth[pi];
            let cos_angle = view_cos(v.view, p, nrm);
            if d <= 0.0 || v.maps.edge[pi] > 0.5 || z - d > depth_tolerance(config, z, v.view.camera.fx, cos_angle) {
                continue;
            }
            let c = sample_pixel_bilinear(v.image, px);
            for k in 0..4 {
                sum[k] += c[k] * conf;
            }
            total += conf;
        }
        if total > 0.0 {
            result.color[i] = sum.map(|s| s / total);
            result.confidence[i] = total;
        }
    }
    Ok(result)
}

/// One level of the push-pull pyramid: width, height, colour, seen.
type PyramidLevel = (usize, usize, Vec<[f32; 4]>, Vec<bool>);

/// Fills the texels with zero confidence by push-pull: a pyramid of confidence-masked averages
/// (each level halves the size; a coarse texel averages its seen children), then every unseen
/// texel takes the value of its parent, coarsest first. Seen texels are unchanged. When no texel
/// is seen, the texture is returned unchanged.
pub fn fill_unseen_push_pull(result: &BackprojectResult) -> Rgba8Image {
    let (w0, h0) = (result.width as usize, result.height as usize);
    // levels[k] = (width, height, colour, seen)
    let mut levels: Vec<PyramidLevel> =
        vec![(w0, h0, result.color.clone(), result.confidence.iter().map(|&c| c > 0.0).collect())];
    loop {
        let (w, h, color, seen) = &levels[levels.len() - 1];
        if (*w <= 1 && *h <= 1) || !seen.iter().any(|&s| !s) {
            break;
        }
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        let mut cc = vec![[0.0f32; 4]; cw * ch];
        let mut cs = vec![false; cw * ch];
        for y in 0..ch {
            for x in 0..cw {
                let mut sum = [0.0f32; 4];
                let mut count = 0u32;
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let (fx, fy) = (2 * x + dx, 2 * y + dy);
                    if fx < *w && fy < *h && seen[fy * w + fx] {
                        let c = color[fy * w + fx];
                        for k in 0..4 {
                            sum[k] += c[k];
                        }
                        count += 1;
                    }
                }
                if count > 0 {
                    cc[y * cw + x] = sum.map(|s| s / count as f32);
                    cs[y * cw + x] = true;
                }
            }
        }
        levels.push((cw, ch, cc, cs));
    }
    // Pull: coarse to fine.
    for k in (0..levels.len() - 1).rev() {
        let (upper, lower) = levels.split_at_mut(k + 1);
        let (w, h, color, seen) = &mut upper[k];
        let (cw, _, cc, cs) = &lower[0];
        for y in 0..*h {
            for x in 0..*w {
                let i = y * *w + x;
                let j = (y / 2) * cw + x / 2;
                if !seen[i] && cs[j] {
                    color[i] = cc[j];
                    seen[i] = true;
                }
            }
        }
    }
    let mut out = Rgba8Image::new(result.width, result.height, [0; 4]);
    for (px, c) in out.pixels.iter_mut().zip(&levels[0].2) {
        *px = c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8);
    }
    out
}

/// PSNR (dB, peak 255) between two RGBA8 images over RGB of the texels where `mask` is true;
/// `None` when the sizes differ or the mask is empty; infinite for identical texels.
pub fn masked_psnr_rgb(a: &Rgba8Image, b: &Rgba8Image, mask: &[bool]) -> Option<f64> {
    if a.width != b.width || a.height != b.height || mask.len() != a.pixels.len() || b.pixels.len() != a.pixels.len() {
        return None;
    }
    let mut se = 0.0f64;
    let mut count = 0usize;
    for ((pa, pb), &m) in a.pixels.iter().zip(&b.pixels).zip(mask) {
        if m {
            for k in 0..3 {
                let d = f64::from(pa[k]) - f64::from(pb[k]);
                se += d * d;
            }
            count += 3;
        }
    }
    if count == 0 {
        return None;
    }
    let mse = se / count as f64;
    Some(if mse == 0.0 { f64::INFINITY } else { 10.0 * (255.0f64 * 255.0 / mse).log10() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::texturing::views::{default_views, ViewSetConfig};

    fn cube_views(res: u32) -> Vec<View> {
        default_views(
            &ViewSetConfig { resolution: res, ..ViewSetConfig::default() },
            Vec3::splat(-0.5),
            Vec3::splat(0.5),
        )
        .unwrap()
    }

    #[test]
    fn front_view_of_a_cube_has_exact_depth_normals_and_edges() {
        let mesh = Mesh::cuboid(Vec3::splat(0.5));
        let views = cube_views(65);
        let v = &views[0];
        let maps = render_conditions(&mesh, v, &ConditionConfig::default()).unwrap();
        let c = (32 * 65 + 32) as usize;
        let dist = v.camera_position_in_object.z;
        assert!((maps.depth[c] - (dist - 0.5)).abs() < 1e-4);
        assert!((maps.normal[c] - Vec3::Z).length() < 1e-5);
        // Pixel 32 is half a pixel from the principal point (cx = 32.5).
        assert!((maps.position[c].z - 0.5).abs() < 1e-4 && maps.position[c].truncate().length() < 0.02);
        assert_eq!(maps.edge[c], 0.0);
        // The silhouette is an edge: walk right from the centre to the first empty pixel.
        let row = 32 * 65;
        let last = (32..65).take_while(|&x| maps.depth[row + x] > 0.0).last().unwrap();
        assert_eq!(maps.edge[row + last], 1.0);
        assert_eq!(maps.edge[row + last - 2], 0.0);
        // Positions are on the cube surface and consistent with depth.
        for i in 0..maps.depth.len() {
            if maps.depth[i] > 0.0 {
                assert!((maps.position[i].abs().max_element() - 0.5).abs() < 1e-4);
                let pc = v.camera_from_object.transform_point3(maps.position[i]);
                assert!((pc.z - maps.depth[i]).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn uv_atlas_of_a_quad_is_linear() {
        let mesh = Mesh {
            positions: vec![
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(2.0, 0.0, 0.0),
                Vec3::new(2.0, 2.0, 0.0),
                Vec3::new(0.0, 2.0, 0.0),
            ],
            uvs: vec![Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(1.0, 1.0), Vec2::new(0.0, 1.0)],
            indices: vec![0, 1, 2, 0, 2, 3],
            ..Mesh::default()
        };
        let atlas = rasterize_uv_atlas(&mesh, 8, 8).unwrap();
        assert!(atlas.covered.iter().all(|&c| c));
        let p = atlas.position[3 * 8 + 5];
        assert!((p - Vec3::new(2.0 * 5.5 / 8.0, 2.0 * 3.5 / 8.0, 0.0)).length() < 1e-5);
        assert!(matches!(rasterize_uv_atlas(&Mesh::uv_sphere(1.0, 4, 4), 0, 8), Err(BackprojectError::BadSize { .. })));
    }

    #[test]
    fn occluded_texels_get_no_colour_from_a_view() {
        // Two parallel quads, the near one hides the far one in the front view only.
        let mut mesh = Mesh::default();
        for (z, u0) in [(0.5f32, 0.0f32), (-0.5, 0.5)] {
            let b = mesh.positions.len() as u32;
            mesh.positions.extend([
                Vec3::new(-0.5, -0.5, z),
                Vec3::new(0.5, -0.5, z),
                Vec3::new(0.5, 0.5, z),
                Vec3::new(-0.5, 0.5, z),
            ]);
            mesh.normals.extend([Vec3::Z; 4]);
            mesh.uvs.extend([
                Vec2::new(u0, 1.0),
                Vec2::new(u0 + 0.5, 1.0),
                Vec2::new(u0 + 0.5, 0.0),
                Vec2::new(u0, 0.0),
            ]);
            mesh.indices.extend([b, b + 1, b + 2, b, b + 2, b + 3]);
        }
        let views = cube_views(64);
        let front = &views[0..1];
        let maps = render_conditions(&mesh, &front[0], &ConditionConfig::default()).unwrap();
        let image = Rgba8Image::new(64, 64, [0, 255, 0, 255]);
        let atlas = rasterize_uv_atlas(&mesh, 32, 16).unwrap();
        let r = backproject(
            &atlas,
            &[ViewImage { view: &front[0], maps: &maps, image: &image }],
            &TextureBackprojectConfig::default(),
        )
        .unwrap();
        let near_seen = (0..16).flat_map(|y| (0..16).map(move |x| y * 32 + x)).filter(|&i| r.seen(i)).count();
        let far_seen = (0..16).flat_map(|y| (16..32).map(move |x| y * 32 + x)).filter(|&i| r.seen(i)).count();
        assert!(near_seen > 150, "near quad seen at {near_seen} texels");
        assert_eq!(far_seen, 0, "the hidden quad must not be coloured");
        // Confidence on the near quad: cos of the angle to the camera times weight 1, ~1 on axis.
        let centre = 8 * 32 + 8;
        assert!(r.confidence[centre] > 0.99 && r.confidence[centre] <= 1.0);
    }

    #[test]
    fn grazing_views_get_zero_confidence() {
        let views = cube_views(16);
        let cos60 = 60f32.to_radians().cos();
        // Normal +x, the front camera (on +z) sees it at 90 deg, the right camera at 0.
        assert_eq!(view_confidence(&views[0], Vec3::ZERO, Vec3::X, cos60), 0.0);
        assert!((view_confidence(&views[1], Vec3::ZERO, Vec3::X, cos60) - 1.0).abs() < 1e-5);
        // Oblique views carry weight 0.1.
        let c = view_confidence(&views[6], Vec3::ZERO, views[6].camera_position_in_object.normalize(), cos60);
        assert!((c - 0.1).abs() < 1e-5);
    }

    #[test]
    fn push_pull_fills_every_texel_and_keeps_seen_ones() {
        let mut r = BackprojectResult { width: 5, height: 3, color: vec![[0.0; 4]; 15], confidence: vec![0.0; 15] };
        r.color[7] = [1.0, 0.5, 0.25, 1.0];
        r.confidence[7] = 1.0;
        r.color[0] = [0.0, 0.0, 1.0, 1.0];
        r.confidence[0] = 0.5;
        let out = fill_unseen_push_pull(&r);
        assert_eq!(out.pixels[7], [255, 128, 64, 255]);
        assert_eq!(out.pixels[0], [0, 0, 255, 255]);
        assert!(out.pixels.iter().all(|p| p[3] == 255), "{:?}", out.pixels);
    }

    #[test]
    fn psnr_of_identical_and_shifted_images() {
        let a = Rgba8Image::new(4, 4, [100, 100, 100, 255]);
        let mut b = a.clone();
        assert_eq!(masked_psnr_rgb(&a, &b, &[true; 16]), Some(f64::INFINITY));
        b.pixels[0] = [110, 100, 100, 255];
        let expected = 10.0 * (255.0f64 * 255.0 / (100.0 / 3.0)).log10();
        assert!(
            (masked_psnr_rgb(&a, &b, &[true; 16]).unwrap() - 10.0 * (255.0f64 * 255.0 / (100.0 / 48.0)).log10()).abs()
                < 1e-9
        );
        let mut mask = [false; 16];
        mask[0] = true;
        assert!((masked_psnr_rgb(&a, &b, &mask).unwrap() - expected).abs() < 1e-9);
        assert_eq!(masked_psnr_rgb(&a, &b, &[false; 16]), None);
    }
}
