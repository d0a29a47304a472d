//! Small owned 2D rasters used by the photo -> scene stages: a float image (depth, saliency),
//! a binary mask, pixel boxes, and the morphology / connected-component helpers on them.
//!
//! Row-major, top row first, like [`crate::geom::mesh::Rgba8Image`]. Pixel `(x, y)` is column `x`,
//! row `y`; its centre is at integer coordinates (OpenCV convention, see [`crate::geom::camera`]).

use crate::geom::mesh::Rgba8Image;
use serde::{Deserialize, Serialize};

/// Errors of raster construction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImageError {
    #[error("buffer has {len} values for a {width}x{height} image")]
    BufferSize { len: usize, width: u32, height: u32 },
    #[error("image sizes differ: {a_width}x{a_height} vs {b_width}x{b_height}")]
    SizeMismatch { a_width: u32, a_height: u32, b_width: u32, b_height: u32 },
}

/// Checks that two rasters have the same size.
///
/// # Errors
/// [`ImageError::SizeMismatch`] when they differ.
pub fn check_same_size(a: (u32, u32), b: (u32, u32)) -> Result<(), ImageError> {
    if a != b {
        return Err(ImageError::SizeMismatch { a_width: a.0, a_height: a.1, b_width: b.0, b_height: b.1 });
    }
    Ok(())
}

/// A single-channel `f32` image (depth in metres, saliency 0..1, ...).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GrayF32Image {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

impl GrayF32Image {
    pub fn new(width: u32, height: u32, fill: f32) -> Self {
        Self { width, height, data: vec![fill; width as usize * height as usize] }
    }

    /// Wraps a row-major buffer.
    ///
    /// # Errors
    /// [`ImageError::BufferSize`] when `data.len() != width * height`.
    pub fn from_vec(width: u32, height: u32, data: Vec<f32>) -> Result<Self, ImageError> {
        if data.len() != width as usize * height as usize {
            return Err(ImageError::BufferSize { len: data.len(), width, height });
        }
        Ok(Self { width, height, data })
    }

    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    #[inline]
    pub fn get(&self, x: u32, y: u32) -> f32 {
        self.data[y as usize * self.width as usize + x as usize]
    }

    #[inline]
    pub fn set(&mut self, x: u32, y: u32, v: f32) {
        let w = self.width as usize;
        self.data[y as usize * w + x as usize] = v;
    }

    /// Pixels above `threshold` (strictly).
    pub fn threshold(&self, threshold: f32) -> Mask {
        Mask { width: self.width, height: self.height, data: self.data.iter().map(|&v| v > threshold).collect() }
    }
}

/// A binary mask.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mask {
    pub width: u32,
    pub height: u32,
    pub data: Vec<bool>,
}

/// An axis-aligned pixel box, `x0..x1` and `y0..y1` (max exclusive).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PixelBox {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
}

impl PixelBox {
    pub fn width(&self) -> u32 {
        self.x1.saturating_sub(self.x0)
    }
    pub fn height(&self) -> u32 {
        self.y1.saturating_sub(self.y0)
    }
    pub fn is_empty(&self) -> bool {
        self.width() == 0 || self.height() == 0
    }
    /// Grows the box by `pad` pixels on each side, clamped to a `width x height` image.
    pub fn padded(&self, pad: u32, width: u32, height: u32) -> PixelBox {
        PixelBox {
            x0: self.x0.saturating_sub(pad),
            y0: self.y0.saturating_sub(pad),
            x1: (self.x1 + pad).min(width),
            y1: (self.y1 + pad).min(height),
        }
    }
    /// Clamps the box to a `width x height` image.
    pub fn clamped(&self, width: u32, height: u32) -> PixelBox {
        PixelBox { x0: self.x0.min(width), y0: self.y0.min(height), x1: self.x1.min(width), y1: self.y1.min(height) }
    }
}

impl Mask {
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, data: vec![false; width as usize * height as usize] }
    }

    /// Wraps a row-major buffer.
    ///
    /// # Errors
    /// [`ImageError::BufferSize`] when `data.len() != width * height`.
    pub fn from_vec(width: u32, height: u32, data: Vec<bool>) -> Result<Self, ImageError> {
        if data.len() != width as usize * height as usize {
            return Err(ImageError::BufferSize { len: data.len(), width, height });
        }
        Ok(Self { width, height, data })
    }

    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    #[inline]
    pub fn get(&self, x: u32, y: u32) -> bool {
        self.data[y as usize * self.width as usize + x as usize]
    }

    /// `false` outside the image.
    #[inline]
    pub fn get_or_false(&self, x: i64, y: i64) -> bool {
        x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height && self.get(x as u32, y as u32)
    }

    #[inline]
    pub fn set(&mut self, x: u32, y: u32, v: bool) {
        let w = self.width as usize;
        self.data[y as usize * w + x as usize] = v;
    }

    /// Number of set pixels.
    pub fn area(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }

    /// Tight bounding box of the set pixels; `None` when empty.
    pub fn bounding_box(&self) -> Option<PixelBox> {
        let (w, h) = (self.width, self.height);
        let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
        for y in 0..h {
            for x in 0..w {
                if self.get(x, y) {
                    x0 = x0.min(x);
                    y0 = y0.min(y);
                    x1 = x1.max(x + 1);
                    y1 = y1.max(y + 1);
                }
            }
        }
        (x1 > x0).then_some(PixelBox { x0, y0, x1, y1 })
    }

    /// Pixel-wise OR.
    pub fn union(&self, other: &Mask) -> Mask {
        Mask {
            width: self.width,
            height: self.height,
            data: self.data.iter().zip(&other.data).map(|(a, b)| *a || *b).collect(),
        }
    }

    /// Pixel-wise AND.
    pub fn intersection(&self, other: &Mask) -> Mask {
        Mask {
            width: self.width,
            height: self.height,
            data: self.data.iter().zip(&other.data).map(|(a, b)| *a && *b).collect(),
        }
    }

    /// Intersection over union; 0 when both are empty.
    pub fn iou(&self, other: &Mask) -> f32 {
        let (mut i, mut u) = (0usize, 0usize);
        for (a, b) in self.data.iter().zip(&other.data) {
            i += usize::from(*a && *b);
            u += usize::from(*a || *b);
        }
        if u == 0 {
            0.0
        } else {
            i as f32 / u as f32
        }
    }

    /// Dilation with a square of half-size `radius` (separable, O(pixels x radius)).
    pub fn dilate(&self, radius: u32) -> Mask {
        self.morph(radius, true)
    }

    /// Erosion with a square of half-size `radius`; pixels outside the image count as unset.
    pub fn erode(&self, radius: u32) -> Mask {
        self.morph(radius, false)
    }

    fn morph(&self, radius: u32, dilate: bool) -> Mask {
        if radius == 0 {
            return self.clone();
        }
        let (w, h) = (self.width as i64, self.height as i64);
        let r = radius as i64;
        let pass = |src: &[bool], horizontal: bool| -> Vec<bool> {
            let mut out = vec![false; src.len()];
            for y in 0..h {
                for x in 0..w {
                    let mut acc = !dilate;
                    for d in -r..=r {
                        let (xx, yy) = if horizontal { (x + d, y) } else { (x, y + d) };
                        let v = xx >= 0 && yy >= 0 && xx < w && yy < h && src[(yy * w + xx) as usize];
                        if dilate && v {
                            acc = true;
                            break;
                        }
                        if !dilate && !v {
                            acc = false;
                            break;
                        }
                    }
                    out[(y * w + x) as usize] = acc;
                }
            }
            out
        };
        let tmp = pass(&self.data, true);
        Mask { width: self.width, height: self.height, data: pass(&tmp, false) }
    }

    /// Fills holes: unset pixels not 4-connected to the image border become set.
    pub fn fill_holes(&self) -> Mask {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut outside = vec![false; w * h];
        let mut stack = Vec::new();
        for x in 0..w {
            for y in [0, h.saturating_sub(1)] {
                stack.push(y * w + x);
            }
        }
        for y in 0..h {
            for x in [0, w.saturating_sub(1)] {
                stack.push(y * w + x);
            }
        }
        while let Some(i) = stack.pop() {
            if i >= w * h || outside[i] || self.data[i] {
                continue;
            }
            outside[i] = true;
            let (x, y) = (i % w, i / w);
            if x > 0 {
                stack.push(i - 1);
            }
            if x + 1 < w {
                stack.push(i + 1);
            }
            if y > 0 {
                stack.push(i - w);
            }
            if y + 1 < h {
                stack.push(i + w);
            }
        }
        Mask { width: self.width, height: self.height, data: outside.iter().map(|o| !o).collect() }
    }

    /// Connected components of the set pixels (8-connectivity when `eight`, else 4).
    pub fn connected_components(&self, eight: bool) -> Components {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut labels = vec![0u32; w * h];
        let mut areas = Vec::new();
        let mut stack = Vec::new();
        for start in 0..w * h {
            if !self.data[start] || labels[start] != 0 {
                continue;
            }
            let label = areas.len() as u32 + 1;
            let mut area = 0usize;
            labels[start] = label;
            stack.push(start);
            while let Some(i) = stack.pop() {
                area += 1;
                let (x, y) = ((i % w) as i64, (i / w) as i64);
                for (dx, dy) in NEIGHBOURS_8 {
                    if !eight && dx != 0 && dy != 0 {
                        continue;
                    }
                    let (xx, yy) = (x + dx, y + dy);
                    if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                        continue;
                    }
                    let j = yy as usize * w + xx as usize;
                    if self.data[j] && labels[j] == 0 {
                        labels[j] = label;
                        stack.push(j);
                    }
                }
            }
            areas.push(area);
        }
        Components { width: self.width, height: self.height, labels, areas }
    }

    /// Copy of the mask keeping only its largest 4-connected component.
    pub fn largest_component(&self) -> Mask {
        let cc = self.connected_components(false);
        let Some(best) = (0..cc.areas.len()).max_by_key(|&i| cc.areas[i]) else {
            return self.clone();
        };
        cc.mask_of(best as u32 + 1)
    }

    /// Euclidean-ish distance (chamfer 3-4 / 3) of every set pixel to the nearest unset pixel or
    /// the image border; 0 on unset pixels.
    pub fn distance_to_boundary(&self) -> GrayF32Image {
        let (w, h) = (self.width as usize, self.height as usize);
        let big = f32::MAX / 4.0;
        let mut d: Vec<f32> = self.data.iter().map(|&b| if b { big } else { 0.0 }).collect();
        let at = |d: &[f32], x: i64, y: i64| -> f32 {
            if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                0.0
            } else {
                d[y as usize * w + x as usize]
            }
        };
        let s2 = std::f32::consts::SQRT_2;
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let i = y as usize * w + x as usize;
                if d[i] == 0.0 {
                    continue;
                }
                let v = d[i]
                    .min(at(&d, x - 1, y) + 1.0)
                    .min(at(&d, x, y - 1) + 1.0)
                    .min(at(&d, x - 1, y - 1) + s2)
                    .min(at(&d, x + 1, y - 1) + s2);
                d[i] = v;
            }
        }
        for y in (0..h as i64).rev() {
            for x in (0..w as i64).rev() {
                let i = y as usize * w + x as usize;
                if d[i] == 0.0 {
                    continue;
                }
                let v = d[i]
                    .min(at(&d, x + 1, y) + 1.0)
                    .min(at(&d, x, y + 1) + 1.0)
                    .min(at(&d, x + 1, y + 1) + s2)
                    .min(at(&d, x - 1, y + 1) + s2);
                d[i] = v;
            }
        }
        GrayF32Image { width: self.width, height: self.height, data: d }
    }
}

/// The 8 neighbour offsets `(dx, dy)`.
pub const NEIGHBOURS_8: [(i64, i64); 8] = [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)];

/// Result of [`Mask::connected_components`]: label 0 = unset, components are 1..=n.
#[derive(Debug, Clone, PartialEq)]
pub struct Components {
    pub width: u32,
    pub height: u32,
    pub labels: Vec<u32>,
    /// `areas[k]` is the pixel count of label `k + 1`.
    pub areas: Vec<usize>,
}

impl Components {
    pub fn count(&self) -> usize {
        self.areas.len()
    }
    /// Mask of one label.
    pub fn mask_of(&self, label: u32) -> Mask {
        Mask { width: self.width, height: self.height, data: self.labels.iter().map(|&l| l == label).collect() }
    }
}

/// Converts an sRGB byte to a float 0..1 luminance-style gray value of an RGBA pixel.
#[inline]
pub fn luma(p: [u8; 4]) -> f32 {
    (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32) / 255.0
}

/// Fills invalid depth values (`<= 0` or non-finite) inside `region` (or everywhere when `None`)
/// by repeated averaging of valid 8-neighbours (inward propagation, like a distance-ordered
/// nearest-valid fill). Pixels with no valid pixel reachable stay 0.
pub fn fill_invalid_depth(depth: &GrayF32Image, region: Option<&Mask>) -> GrayF32Image {
    let (w, h) = (depth.width as usize, depth.height as usize);
    let valid = |v: f32| v.is_finite() && v > 0.0;
    let mut out = depth.clone();
    let mut todo: Vec<usize> = (0..w * h)
        .filter(|&i| !valid(out.data[i]) && region.is_none_or(|m| m.data.get(i).copied().unwrap_or(false)))
        .collect();
    for v in out.data.iter_mut() {
        if !valid(*v) {
            *v = 0.0;
        }
    }
    while !todo.is_empty() {
        let mut updates = Vec::new();
        let mut rest = Vec::new();
        for &i in &todo {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            let (mut sum, mut n) = (0.0f32, 0u32);
            for (dx, dy) in NEIGHBOURS_8 {
                let (xx, yy) = (x + dx, y + dy);
                if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                    continue;
                }
                let v = out.data[yy as usize * w + xx as usize];
                if v > 0.0 {
                    sum += v;
                    n += 1;
                }
            }
            if n > 0 {
                updates.push((i, sum / n as f32));
            } else {
                rest.push(i);
            }
        }
        if updates.is_empty() {
            break;
        }
        for (i, v) in updates {
            out.data[i] = v;
        }
        todo = rest;
    }
    out
}

/// Like [`fill_invalid_depth`], but only the depth inside `mask` is used and filled: holes of an
/// object are filled from the object's own depth, never from the background behind it. Pixels
/// outside the mask become 0.
pub fn fill_invalid_depth_within(depth: &GrayF32Image, mask: &Mask) -> GrayF32Image {
    let mut own = depth.clone();
    for (d, &m) in own.data.iter_mut().zip(&mask.data) {
        if !m {
            *d = 0.0;
        }
    }
    fill_invalid_depth(&own, Some(mask))
}

/// Copies a box of an image.
pub fn crop(image: &Rgba8Image, b: PixelBox) -> Rgba8Image {
    let b = b.clamped(image.width, image.height);
    let mut out = Rgba8Image::new(b.width().max(1), b.height().max(1), [0, 0, 0, 255]);
    for y in 0..b.height() {
        for x in 0..b.width() {
            out.set(x, y, image.get(b.x0 + x, b.y0 + y));
        }
    }
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn disc(w: u32, h: u32, cx: f32, cy: f32, r: f32) -> Mask {
        let mut m = Mask::new(w, h);
        for y in 0..h {
            for x in 0..w {
                if (x as f32 - cx).powi(2) + (y as f32 - cy).powi(2) <= r * r {
                    m.set(x, y, true);
                }
            }
        }
        m
    }

    #[test]
    fn components_and_holes() {
        let a = disc(64, 64, 16.0, 16.0, 8.0).union(&disc(64, 64, 48.0, 48.0, 8.0));
        let cc = a.connected_components(true);
        assert_eq!(cc.count(), 2);
        let ring = disc(64, 64, 32.0, 32.0, 20.0).intersection(&Mask {
            width: 64,
            height: 64,
            data: disc(64, 64, 32.0, 32.0, 10.0).data.iter().map(|b| !b).collect(),
        });
        let filled = ring.fill_holes();
        assert_eq!(filled.area(), disc(64, 64, 32.0, 32.0, 20.0).area());
    }

    #[test]
    fn morphology_and_distance() {
        let d = disc(64, 64, 32.0, 32.0, 10.0);
        assert!(d.dilate(2).area() > d.area());
        assert!(d.erode(2).area() < d.area());
        let dist = d.distance_to_boundary();
        assert!((dist.get(32, 32) - 11.0).abs() < 1.5, "{}", dist.get(32, 32));
        let b = d.bounding_box().unwrap();
        assert_eq!((b.x0, b.x1, b.y0, b.y1), (22, 43, 22, 43));
    }

    #[test]
    fn depth_holes_filled() {
        let mut dep = GrayF32Image::new(20, 20, 1.0);
        for y in 5..15 {
            for x in 5..15 {
                dep.set(x, y, 0.0);
            }
        }
        let f = fill_invalid_depth(&dep, None);
        assert!(f.data.iter().all(|&v| (v - 1.0).abs() < 1e-6));
        // Within a mask: the background (depth 5) must not leak into the object's hole.
        let mut obj = GrayF32Image::new(20, 20, 5.0);
        let mut m = Mask::new(20, 20);
        for y in 4..16 {
            for x in 4..16 {
                m.set(x, y, true);
                obj.set(x, y, if x < 6 { 0.0 } else { 1.0 });
            }
        }
        let f = fill_invalid_depth_within(&obj, &m);
        assert!((f.get(4, 10) - 1.0).abs() < 1e-6 && f.get(0, 0) == 0.0);
    }
}
