//! Depth maps, instance label images, and back-projection of a masked depth map into a point
//! cloud with outlier filtering (paper Sec. 3.1, "Point Cloud Extraction": the scene point cloud
//! split by the instance masks; the paper says outliers are filtered but not how, so the filter
//! is [`BackprojectConfig`]).

use crate::geom::camera::PinholeCamera;
use crate::geom::pointcloud::statistical_outlier_filter;
use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// A depth map in metres along the optical axis (OpenCV z); `0` (or non-finite) = no depth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub depth_m: Vec<f32>,
}

impl DepthImage {
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, depth_m: vec![0.0; (width as usize) * (height as usize)] }
    }

    /// From raw integer depth (e.g. a 16-bit PNG) and the metres per unit.
    pub fn from_u16(width: u32, height: u32, raw: &[u16], meters_per_unit: f32) -> Result<Self, DepthError> {
        let n = (width as usize) * (height as usize);
        if raw.len() != n {
            return Err(DepthError::SizeMismatch { expected: n, got: raw.len() });
        }
        Ok(Self { width, height, depth_m: raw.iter().map(|&d| f32::from(d) * meters_per_unit).collect() })
    }

    #[inline]
    pub fn get(&self, x: u32, y: u32) -> f32 {
        self.depth_m[(y as usize) * (self.width as usize) + x as usize]
    }

    /// Depth at a pixel if valid (inside, finite and positive).
    #[inline]
    pub fn valid_at(&self, x: i64, y: i64) -> Option<f32> {
        if x < 0 || y < 0 || x >= i64::from(self.width) || y >= i64::from(self.height) {
            return None;
        }
        let d = self.get(x as u32, y as u32);
        (d.is_finite() && d > 0.0).then_some(d)
    }
}

/// An instance label image (one integer per pixel, 0 = background).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelImage {
    pub width: u32,
    pub height: u32,
    pub labels: Vec<u32>,
}

impl LabelImage {
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, labels: vec![0; (width as usize) * (height as usize)] }
    }

    #[inline]
    pub fn get(&self, x: u32, y: u32) -> u32 {
        self.labels[(y as usize) * (self.width as usize) + x as usize]
    }

    /// The mask of one label.
    pub fn mask(&self, label: u32) -> Vec<bool> {
        self.labels.iter().map(|&l| l == label).collect()
    }

    /// The distinct non-zero labels, ascending.
    pub fn distinct_labels(&self) -> Vec<u32> {
        let mut v: Vec<u32> = self.labels.iter().copied().filter(|&l| l != 0).collect();
        v.sort_unstable();
        v.dedup();
        v
    }
}

/// Errors of depth handling.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DepthError {
    #[error("expected {expected} pixels, got {got}")]
    SizeMismatch { expected: usize, got: usize },
    #[error("depth map is {depth_w}x{depth_h} but the mask/camera is {w}x{h}")]
    ImageSize { depth_w: u32, depth_h: u32, w: u32, h: u32 },
    #[error("no valid depth inside the mask ({0} pixels left after filtering)")]
    TooFewPoints(usize),
}

/// Outlier filtering of back-projected instance points. The paper filters outliers without
/// saying how (Sec. 3.1); these are our choices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BackprojectConfig {
    /// Erode the mask by this many pixels first (drops mixed "flying" pixels on depth edges).
    pub erode_px: u32,
    /// Keep depths within `median +- depth_mad_k * 1.4826 * MAD` (robust z-score); `None` = off.
    pub depth_mad_k: Option<f32>,
    /// Never reject depths closer than this to the median (metres), however small the MAD.
    pub depth_min_band_m: f32,
    /// Statistical outlier removal: neighbours and std ratio; `None` = off.
    pub sor_k: Option<usize>,
    pub sor_std_ratio: f32,
    /// Minimum number of points required.
    pub min_points: usize,
}

impl Default for BackprojectConfig {
    fn default() -> Self {
        Self {
            erode_px: 2,
            depth_mad_k: Some(4.0),
            depth_min_band_m: 0.02,
            sor_k: Some(16),
            sor_std_ratio: 2.0,
            min_points: 10,
        }
    }
}

impl BackprojectConfig {
    /// No filtering at all (tests of exact geometry).
    pub fn unfiltered() -> Self {
        Self { erode_px: 0, depth_mad_k: None, depth_min_band_m: 0.0, sor_k: None, sor_std_ratio: 2.0, min_points: 1 }
    }
}

/// Erodes a binary mask with a (2r+1)^2 square structuring element.
pub fn erode_mask(mask: &[bool], width: u32, height: u32, radius: u32) -> Vec<bool> {
    if radius == 0 {
        return mask.to_vec();
    }
    let (w, h, r) = (width as i64, height as i64, i64::from(radius));
    // Separable: horizontal then vertical min.
    let pass = |src: &[bool], dx: i64, dy: i64| -> Vec<bool> {
        let mut out = vec![false; src.len()];
        for y in 0..h {
            for x in 0..w {
                let mut all = true;
                for k in -r..=r {
                    let (xx, yy) = (x + k * dx, y + k * dy);
                    if xx < 0 || yy < 0 || xx >= w || yy >= h || !src[(yy * w + xx) as usize] {
                        all = false;
                        break;
                    }
                }
                out[(y * w + x) as usize] = all;
            }
        }
        out
    };
    let horizontal = pass(mask, 1, 0);
    pass(&horizontal, 0, 1)
}

/// Back-projects the masked pixels of a depth map into camera-frame points (metres), then filters
/// outliers as configured.
///
/// # Errors
/// [`DepthError`] on size mismatches or when fewer than `min_points` points remain.
pub fn backproject_mask(
    depth: &DepthImage,
    camera: &PinholeCamera,
    mask: &[bool],
    config: &BackprojectConfig,
) -> Result<Vec<Vec3>, DepthError> {
    let n = (depth.width as usize) * (depth.height as usize);
    if mask.len() != n {
        return Err(DepthError::SizeMismatch { expected: n, got: mask.len() });
    }
    if depth.width != camera.width || depth.height != camera.height {
        return Err(DepthError::ImageSize {
            depth_w: depth.width,
            depth_h: depth.height,
            w: camera.width,
            h: camera.height,
        });
    }
    let mask = erode_mask(mask, depth.width, depth.height, config.erode_px);
    let mut pixels: Vec<(u32, u32, f32)> = Vec::new();
    for y in 0..depth.height {
        for x in 0..depth.width {
            if mask[(y as usize) * (depth.width as usize) + x as usize] {
                if let Some(d) = depth.valid_at(i64::from(x), i64::from(y)) {
                    pixels.push((x, y, d));
                }
            }
        }
    }
    if let (Some(k), false) = (config.depth_mad_k, pixels.is_empty()) {
        let mut zs: Vec<f32> = pixels.iter().map(|p| p.2).collect();
        let med = median(&mut zs);
        let mut dev: Vec<f32> = zs.iter().map(|z| (z - med).abs()).collect();
        let mad = median(&mut dev);
        let band = (k * 1.4826 * mad).max(config.depth_min_band_m);
        pixels.retain(|p| (p.2 - med).abs() <= band);
    }
    let mut points: Vec<Vec3> =
        pixels.iter().map(|&(x, y, d)| camera.unproject(Vec2::new(x as f32, y as f32), d)).collect();
    if let (Some(k), true) = (config.sor_k, points.len() > config.sor_k.unwrap_or(0) + 1) {
        if let Ok(kept) = statistical_outlier_filter(&points, k, config.sor_std_ratio) {
            points = kept.into_iter().map(|i| points[i]).collect();
        }
    }
    if points.len() < config.min_points.max(1) {
        return Err(DepthError::TooFewPoints(points.len()));
    }
    Ok(points)
}

/// A depth map and a label image rebuilt from points sampled on a regular pixel grid (row by
/// row, every `stride` pixels, as the server's `points.ply`): each point fills its grid cell
/// (the nearest point wins where cells meet). The stride is the smallest step between
/// consecutive points of one row (1 when no row has two). Where the grid had no depth the
/// images stay empty (depth 0, label 0). For a layout [`Occlusion`](crate::layout::Occlusion)
/// where only the points are at hand (the page): accurate to half a stride.
pub fn splat_grid_points(camera: &PinholeCamera, points: &[Vec3], labels: &[u32]) -> (DepthImage, LabelImage) {
    let (w, h) = (i64::from(camera.width), i64::from(camera.height));
    let mut depth = DepthImage { width: camera.width, height: camera.height, depth_m: vec![0.0; (w * h) as usize] };
    let mut out = LabelImage::new(camera.width, camera.height);
    let pixels: Vec<Option<(i64, i64)>> =
        points.iter().map(|&p| camera.project(p).map(|px| (px.x.round() as i64, px.y.round() as i64))).collect();
    let stride = pixels
        .windows(2)
        .filter_map(|pair| match (pair[0], pair[1]) {
            (Some((x0, y0)), Some((x1, y1))) if y0 == y1 && x1 > x0 => Some(x1 - x0),
            _ => None,
        })
        .min()
        .unwrap_or(1)
        .max(1);
    let lo = (stride - 1) / 2;
    for (i, px) in pixels.iter().enumerate() {
        let Some((x, y)) = *px else { continue };
        let z = points[i].z;
        for yy in (y - lo).max(0)..(y - lo + stride).min(h) {
            for xx in (x - lo).max(0)..(x - lo + stride).min(w) {
                let k = (yy * w + xx) as usize;
                if depth.depth_m[k] <= 0.0 || z < depth.depth_m[k] {
                    depth.depth_m[k] = z;
                    out.labels[k] = labels.get(i).copied().unwrap_or(0);
                }
            }
        }
    }
    (depth, out)
}

fn median(v: &mut [f32]) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    v.select_nth_unstable_by(mid, f32::total_cmp);
    v[mid]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_back_projects_exactly() {
        let cam = PinholeCamera::new(100.0, 100.0, 32.0, 24.0, 64, 48);
        let mut depth = DepthImage::new(64, 48);
        depth.depth_m.fill(2.0);
        let mask = vec![true; 64 * 48];
        let pts = backproject_mask(&depth, &cam, &mask, &BackprojectConfig::unfiltered()).unwrap();
        assert_eq!(pts.len(), 64 * 48);
        assert!(pts.iter().all(|p| (p.z - 2.0).abs() < 1e-6));
        assert!((pts[0] - Vec3::new(-32.0 / 100.0 * 2.0, -24.0 / 100.0 * 2.0, 2.0)).length() < 1e-5);
    }

    #[test]
    fn filters_drop_flying_pixels_and_far_outliers() {
        let cam = PinholeCamera::new(100.0, 100.0, 32.0, 24.0, 64, 48);
        let mut depth = DepthImage::new(64, 48);
        let mut mask = vec![false; 64 * 48];
        for y in 10..30 {
            for x in 10..40 {
                let i = y * 64 + x;
                mask[i] = true;
                depth.depth_m[i] = 1.0;
            }
        }
        depth.depth_m[20 * 64 + 20] = 3.0; // a far outlier inside
        depth.depth_m[10 * 64 + 10] = 0.3; // a flying pixel on the border
        let pts = backproject_mask(&depth, &cam, &mask, &BackprojectConfig::default()).unwrap();
        assert!(pts.iter().all(|p| (p.z - 1.0).abs() < 1e-6));
        // 16 x 26 pixels survive the erosion, minus the far outlier; SOR may trim a few corner
        // pixels of the perfect grid (their neighbours are farther), never more than 5 %.
        assert!(pts.len() < 16 * 26 && pts.len() >= (16 * 26) * 95 / 100, "{}", pts.len());
        let empty = vec![false; 64 * 48];
        assert!(matches!(
            backproject_mask(&depth, &cam, &empty, &BackprojectConfig::default()),
            Err(DepthError::TooFewPoints(0))
        ));
    }

    #[test]
    fn erosion_shrinks_a_square() {
        let mut m = vec![false; 100];
        for y in 2..8 {
            for x in 2..8 {
                m[y * 10 + x] = true;
            }
        }
        let e = erode_mask(&m, 10, 10, 1);
        assert_eq!(e.iter().filter(|&&b| b).count(), 16);
    }

    #[test]
    fn grid_points_splat_back_into_their_cells() {
        let cam = PinholeCamera::new(100.0, 100.0, 31.5, 23.5, 64, 48);
        // A plane at 1 m with a box (label 2) at 0.8 m in front, sampled every 3 pixels.
        let depth_at = |x: u32, y: u32| if (20..40).contains(&x) && (10..30).contains(&y) { 0.8 } else { 1.0 };
        let (mut points, mut labels) = (Vec::new(), Vec::new());
        for y in (0..48).step_by(3) {
            for x in (0..64).step_by(3) {
                let z = depth_at(x, y);
                points.push(cam.unproject(Vec2::new(x as f32, y as f32), z));
                labels.push(if z < 1.0 { 2 } else { 1 });
            }
        }
        let (d, l) = splat_grid_points(&cam, &points, &labels);
        // Every pixel up to the last grid row's cells (y 46) is in some cell.
        assert!(d.depth_m[..47 * 64].iter().all(|&z| z > 0.0), "a pixel in no cell");
        let mask = l.mask(2);
        let n = mask.iter().filter(|&&m| m).count();
        // The box covers x 20..40, y 10..30; its grid points (x 21..=39, y 12..=27, every 3)
        // fill the cells x 20..=40, y 11..=28.
        assert_eq!(n, 21 * 18);
        for y in 0..48u32 {
            for x in 0..64u32 {
                let k = (y * 64 + x) as usize;
                if mask[k] {
                    assert!((d.depth_m[k] - 0.8).abs() < 1e-6);
                    assert!((20..=40).contains(&x) && (11..=28).contains(&y), "({x}, {y}) outside the box's cells");
                }
            }
        }
    }
}
