//! Exemplar-based inpainting (Criminisi, Pérez and Toyama, "Region filling and object removal by
//! exemplar-based image inpainting", IEEE TIP 2004): the embedded default of the inpaint /
//! object-removal role (paper Sec. 3.1 occlusion completion and Sec. 3.2 object removal use a
//! VLM; the classical method used as the no-weights fallback).
//!
//! The fill front is processed in order of priority `P(p) = C(p) * D(p)`: the confidence term `C`
//! (share of already-reliable pixels in the patch around `p`) times the data term `D`
//! (`|isophote . front normal| / alpha`), so that linear structures are propagated into the hole
//! before flat texture. The patch around the chosen pixel is filled by copying the best-matching
//! fully known source patch (sum of squared RGB differences over the target's known pixels).
//!
//! Speed: the source search is restricted to a square window around the target
//! ([`InpaintConfig::search_radius`], doubled when it holds no valid source patch), the SSD stops
//! early once it exceeds the best so far, and priorities are updated only near the last fill
//! (a lazy max-heap). A 640x480 image with a 10% hole takes about a second in release mode on
//! one core (see `shared/core/tests/stages_inpaint.rs`).

use crate::geom::image2d::{check_same_size, ImageError, Mask};
use crate::geom::mesh::Rgba8Image;
use std::collections::BinaryHeap;

/// Errors of inpainting.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InpaintError {
    #[error(transparent)]
    Image(#[from] ImageError),
    #[error("patch size {0} must be odd and at least 3")]
    BadPatchSize(u32),
    #[error("the image has no fully known {0}x{0} patch to copy from")]
    NoSourcePatch(u32),
}

/// Settings of [`inpaint`].
#[derive(Debug, Clone, PartialEq)]
pub struct InpaintConfig {
    /// Patch side in pixels (odd). Criminisi et al. 2004, Sec. III/IV: 9x9 by default.
    pub patch_size: u32,
    /// Half-side of the square source search window around the target pixel; `None` searches
    /// the whole image (the original method; slow on large images).
    pub search_radius: Option<u32>,
    /// Normalisation of the data term (Criminisi et al. 2004: alpha = 255 for 8-bit images).
    pub alpha: f32,
    /// Added to the data term so that flat regions still get a confidence-ordered (onion-peel)
    /// fill instead of an arbitrary one.
    pub data_term_floor: f32,
    /// After the greedy fill, every hole pixel becomes the average of all copied patches that
    /// covered it (in the source positions each patch was copied from), instead of only the
    /// first copy. This "voting" step is ours (after Wexler et al. 2007); Criminisi et al. copy
    /// without blending (`false`). It softens seams between patches.
    pub blend_overlaps: bool,
}

impl Default for InpaintConfig {
    fn default() -> Self {
        Self { patch_size: 9, search_radius: Some(48), alpha: 255.0, data_term_floor: 1e-3, blend_overlaps: true }
    }
}

/// Output of [`inpaint`].
#[derive(Debug, Clone, PartialEq)]
pub struct InpaintResult {
    /// The filled image (pixels outside the hole are unchanged).
    pub image: Rgba8Image,
    /// Number of patches copied.
    pub iterations: usize,
    /// Number of hole pixels filled.
    pub filled_pixels: usize,
}

#[derive(PartialEq, Eq, PartialOrd, Ord)]
struct Entry {
    priority_bits: u32,
    index: usize,
}

/// Fills the pixels of `image` where `hole` is set by exemplar-based inpainting.
///
/// Alpha is copied along with the colour. The search only copies patches that were fully known
/// in the input (the source region Phi of the paper).
///
/// # Errors
/// [`InpaintError`] when the sizes differ, the patch size is even or below 3, or no fully known
/// patch exists (hole too large for the image).
pub fn inpaint(image: &Rgba8Image, hole: &Mask, config: &InpaintConfig) -> Result<InpaintResult, InpaintError> {
    check_same_size((image.width, image.height), hole.size())?;
    let ps = config.patch_size;
    if ps < 3 || ps.is_multiple_of(2) {
        return Err(InpaintError::BadPatchSize(ps));
    }
    let half = (ps / 2) as i64;
    let (w, h) = (image.width as i64, image.height as i64);
    let n = (w * h) as usize;
    let hole_count = hole.area();
    if hole_count == 0 {
        return Ok(InpaintResult { image: image.clone(), iterations: 0, filled_pixels: 0 });
    }

    // Working buffers.
    let mut rgb: Vec<[f32; 3]> = image.pixels.iter().map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect();
    let mut alpha_ch: Vec<u8> = image.pixels.iter().map(|p| p[3]).collect();
    let mut known: Vec<bool> = hole.data.iter().map(|&b| !b).collect();
    let mut confidence: Vec<f32> = known.iter().map(|&k| if k { 1.0 } else { 0.0 }).collect();

    // Source patch centres: patch fully inside the image and fully known in the input.
    let mut integral = vec![0u32; ((w + 1) * (h + 1)) as usize];
    for y in 0..h {
        let mut row = 0u32;
        for x in 0..w {
            row += u32::from(hole.data[(y * w + x) as usize]);
            integral[((y + 1) * (w + 1) + x + 1) as usize] = integral[(y * (w + 1) + x + 1) as usize] + row;
        }
    }
    let holes_in = |x0: i64, y0: i64, x1: i64, y1: i64| -> u32 {
        let a = |x: i64, y: i64| integral[(y * (w + 1) + x) as usize];
        a(x1, y1) + a(x0, y0) - a(x0, y1) - a(x1, y0)
    };
    let mut source_ok = vec![false; n];
    let mut any_source = false;
    for y in half..h - half {
        for x in half..w - half {
            if holes_in(x - half, y - half, x + half + 1, y + half + 1) == 0 {
                source_ok[(y * w + x) as usize] = true;
                any_source = true;
            }
        }
    }
    if !any_source {
        return Err(InpaintError::NoSourcePatch(ps));
    }

    let gray = |rgb: &[[f32; 3]], i: usize| 0.299 * rgb[i][0] + 0.587 * rgb[i][1] + 0.114 * rgb[i][2];
    let patch_area = (ps * ps) as f32;

    let is_front = |known: &[bool], i: usize| -> bool {
        if known[i] {
            return false;
        }
        let (x, y) = ((i as i64) % w, (i as i64) / w);
        [(-1, 0), (1, 0), (0, -1), (0, 1)].iter().any(|&(dx, dy)| {
            let (xx, yy) = (x + dx, y + dy);
            xx >= 0 && yy >= 0 && xx < w && yy < h && known[(yy * w + xx) as usize]
        })
    };

    let priority = |rgb: &[[f32; 3]], known: &[bool], confidence: &[f32], i: usize| -> f32 {
        let (px, py) = ((i as i64) % w, (i as i64) / w);
        let mut c = 0.0f32;
        let mut best_grad = (0.0f32, 0.0f32, 0.0f32); // (gx, gy, |g|^2)
        for y in (py - half).max(0)..=(py + half).min(h - 1) {
            for x in (px - half).max(0)..=(px + half).min(w - 1) {
                let j = (y * w + x) as usize;
                if !known[j] {
                    continue;
                }
                c += confidence[j];
                // Central differences where both neighbours are known.
                let k = |xx: i64, yy: i64| xx >= 0 && yy >= 0 && xx < w && yy < h && known[(yy * w + xx) as usize];
                let gx = if k(x - 1, y) && k(x + 1, y) {
                    0.5 * (gray(rgb, (y * w + x + 1) as usize) - gray(rgb, (y * w + x - 1) as usize))
                } else {
                    0.0
                };
                let gy = if k(x, y - 1) && k(x, y + 1) {
                    0.5 * (gray(rgb, ((y + 1) * w + x) as usize) - gray(rgb, ((y - 1) * w + x) as usize))
                } else {
                    0.0
                };
                let m = gx * gx + gy * gy;
                if m > best_grad.2 {
                    best_grad = (gx, gy, m);
                }
            }
        }
        c /= patch_area;
        // Front normal: gradient of the known indicator (Sobel), pointing into the hole.
        let kv = |xx: i64, yy: i64| -> f32 {
            if xx >= 0 && yy >= 0 && xx < w && yy < h && known[(yy * w + xx) as usize] {
                1.0
            } else {
                0.0
            }
        };
        let nx = (kv(px + 1, py - 1) + 2.0 * kv(px + 1, py) + kv(px + 1, py + 1))
            - (kv(px - 1, py - 1) + 2.0 * kv(px - 1, py) + kv(px - 1, py + 1));
        let ny = (kv(px - 1, py + 1) + 2.0 * kv(px, py + 1) + kv(px + 1, py + 1))
            - (kv(px - 1, py - 1) + 2.0 * kv(px, py - 1) + kv(px + 1, py - 1));
        let nl = (nx * nx + ny * ny).sqrt();
        let d = if nl > 0.0 {
            // Isophote = gradient rotated by 90 degrees.
            let (ix, iy) = (-best_grad.1, best_grad.0);
            (ix * nx + iy * ny).abs() / nl / config.alpha
        } else {
            0.0
        };
        c * (d + config.data_term_floor)
    };

    let mut current = vec![f32::NAN; n];
    let mut heap = BinaryHeap::new();
    for (i, cur) in current.iter_mut().enumerate() {
        if is_front(&known, i) {
            let p = priority(&rgb, &known, &confidence, i);
            *cur = p;
            heap.push(Entry { priority_bits: p.to_bits(), index: i });
        }
    }

    let mut iterations = 0usize;
    let mut filled = 0usize;
    let mut copies: Vec<(i64, i64, i64, i64)> = Vec::new();
    let mut offsets: Vec<(i64, i64)> = Vec::with_capacity((ps * ps) as usize);
    let mut target: Vec<[f32; 3]> = Vec::with_capacity((ps * ps) as usize);
    while let Some(Entry { priority_bits, index }) = heap.pop() {
        if known[index] || current[index].to_bits() != priority_bits {
            continue;
        }
        let (px, py) = ((index as i64) % w, (index as i64) / w);
        // Known pixels of the target patch (offsets inside the image).
        offsets.clear();
        target.clear();
        for dy in -half..=half {
            for dx in -half..=half {
                let (x, y) = (px + dx, py + dy);
                if x >= 0 && y >= 0 && x < w && y < h && known[(y * w + x) as usize] {
                    offsets.push((dx, dy));
                    target.push(rgb[(y * w + x) as usize]);
                }
            }
        }
        // Best source patch in a window (doubled until it holds a candidate).
        let mut radius = config.search_radius.map_or(w.max(h), |r| (r as i64).max(1));
        let best = loop {
            let mut best: Option<(f32, i64, i64)> = None;
            for qy in (py - radius).max(half)..=(py + radius).min(h - 1 - half) {
                for qx in (px - radius).max(half)..=(px + radius).min(w - 1 - half) {
                    if !source_ok[(qy * w + qx) as usize] {
                        continue;
                    }
                    let limit = best.map_or(f32::INFINITY, |b| b.0);
                    let mut ssd = 0.0f32;
                    for (k, &(dx, dy)) in offsets.iter().enumerate() {
                        let s = rgb[((qy + dy) * w + qx + dx) as usize];
                        let t = target[k];
                        let (a, b, c) = (s[0] - t[0], s[1] - t[1], s[2] - t[2]);
                        ssd += a * a + b * b + c * c;
                        if ssd >= limit {
                            break;
                        }
                    }
                    if ssd < limit {
                        best = Some((ssd, qx, qy));
                    }
                }
            }
            if best.is_some() || radius >= w.max(h) {
                break best;
            }
            radius *= 2;
        };
        let Some((_, qx, qy)) = best else {
            return Err(InpaintError::NoSourcePatch(ps));
        };
        // Copy the unknown pixels and propagate the confidence.
        let c_p = confidence_of(&known, &confidence, px, py, half, w, h, patch_area);
        for dy in -half..=half {
            for dx in -half..=half {
                let (x, y) = (px + dx, py + dy);
                if x < 0 || y < 0 || x >= w || y >= h {
                    continue;
                }
                let j = (y * w + x) as usize;
                if known[j] {
                    continue;
                }
                let s = ((qy + dy) * w + qx + dx) as usize;
                rgb[j] = rgb[s];
                alpha_ch[j] = alpha_ch[s];
                confidence[j] = c_p;
                known[j] = true;
                filled += 1;
            }
        }
        iterations += 1;
        copies.push((px, py, qx, qy));
        if filled >= hole_count {
            break;
        }
        // Update priorities of front pixels whose patch overlaps the filled one.
        let r = 2 * half + 1;
        for y in (py - r).max(0)..=(py + r).min(h - 1) {
            for x in (px - r).max(0)..=(px + r).min(w - 1) {
                let j = (y * w + x) as usize;
                if is_front(&known, j) {
                    let p = priority(&rgb, &known, &confidence, j);
                    current[j] = p;
                    heap.push(Entry { priority_bits: p.to_bits(), index: j });
                }
            }
        }
    }

    if config.blend_overlaps {
        // Average, per hole pixel, the source pixels of every copied patch covering it.
        let mut sum = vec![[0.0f32; 3]; n];
        let mut count = vec![0u32; n];
        for &(px, py, qx, qy) in &copies {
            for dy in -half..=half {
                for dx in -half..=half {
                    let (x, y) = (px + dx, py + dy);
                    if x < 0 || y < 0 || x >= w || y >= h || !hole.data[(y * w + x) as usize] {
                        continue;
                    }
                    let j = (y * w + x) as usize;
                    let s = rgb[((qy + dy) * w + qx + dx) as usize];
                    for k in 0..3 {
                        sum[j][k] += s[k];
                    }
                    count[j] += 1;
                }
            }
        }
        for j in 0..n {
            if count[j] > 0 {
                rgb[j] = sum[j].map(|v| v / count[j] as f32);
            }
        }
    }
    let pixels = rgb
        .iter()
        .zip(&alpha_ch)
        .map(|(c, &a)| {
            [
                c[0].round().clamp(0.0, 255.0) as u8,
                c[1].round().clamp(0.0, 255.0) as u8,
                c[2].round().clamp(0.0, 255.0) as u8,
                a,
            ]
        })
        .collect();
    Ok(InpaintResult {
        image: Rgba8Image { width: image.width, height: image.height, pixels },
        iterations,
        filled_pixels: filled,
    })
}

/// Confidence term C(p) of the paper at the moment of filling (known pixels' confidences / area).
#[allow(clippy::too_many_arguments)]
fn confidence_of(
    known: &[bool],
    confidence: &[f32],
    px: i64,
    py: i64,
    half: i64,
    w: i64,
    h: i64,
    patch_area: f32,
) -> f32 {
    let mut c = 0.0;
    for y in (py - half).max(0)..=(py + half).min(h - 1) {
        for x in (px - half).max(0)..=(px + half).min(w - 1) {
            let j = (y * w + x) as usize;
            if known[j] {
                c += confidence[j];
            }
        }
    }
    c / patch_area
}

/// Settings of [`remove_objects`].
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectRemovalConfig {
    /// The objects' mask is dilated by this many pixels first, so that the objects' soft edges
    /// and shadows' cores are not copied into the background (paper Sec. 3.2 removes "all
    /// foreground objects"; the margin is ours).
    pub dilate_px: u32,
    pub inpaint: InpaintConfig,
}

impl Default for ObjectRemovalConfig {
    fn default() -> Self {
        Self { dilate_px: 4, inpaint: InpaintConfig::default() }
    }
}

/// Output of [`remove_objects`].
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectRemovalResult {
    /// The object-free photo.
    pub image: Rgba8Image,
    /// The mask that was filled (the dilated objects' mask).
    pub filled_mask: Mask,
}

/// Removes all foreground objects (paper Sec. 3.2): dilates their union mask and inpaints it.
///
/// # Errors
/// See [`inpaint`].
pub fn remove_objects(
    image: &Rgba8Image,
    objects: &Mask,
    config: &ObjectRemovalConfig,
) -> Result<ObjectRemovalResult, InpaintError> {
    check_same_size((image.width, image.height), objects.size())?;
    let filled_mask = objects.dilate(config.dilate_px);
    let result = inpaint(image, &filled_mask, &config.inpaint)?;
    Ok(ObjectRemovalResult { image: result.image, filled_mask })
}

/// PSNR (dB, peak 255) between two images over the RGB channels of the pixels set in `region`;
/// `f32::INFINITY` when identical there, `NaN` when the region is empty.
///
/// # Errors
/// [`ImageError::SizeMismatch`] when the sizes differ.
pub fn psnr_in_mask(a: &Rgba8Image, b: &Rgba8Image, region: &Mask) -> Result<f32, ImageError> {
    check_same_size((a.width, a.height), (b.width, b.height))?;
    check_same_size((a.width, a.height), region.size())?;
    let (mut se, mut count) = (0.0f64, 0usize);
    for ((pa, pb), &m) in a.pixels.iter().zip(&b.pixels).zip(&region.data) {
        if m {
            for k in 0..3 {
                let d = pa[k] as f64 - pb[k] as f64;
                se += d * d;
            }
            count += 3;
        }
    }
    if count == 0 {
        return Ok(f32::NAN);
    }
    let mse = se / count as f64;
    Ok(if mse == 0.0 { f32::INFINITY } else { (10.0 * (255.0f64 * 255.0 / mse).log10()) as f32 })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn fills_stripes_exactly() {
        // Vertical stripes of period 4: the hole must be filled with the same stripes.
        let (w, h) = (64u32, 48u32);
        let mut img = Rgba8Image::new(w, h, [0, 0, 0, 255]);
        for y in 0..h {
            for x in 0..w {
                let v = if (x / 2) % 2 == 0 { 200 } else { 30 };
                img.set(x, y, [v, v / 2, 255 - v, 255]);
            }
        }
        let mut hole = Mask::new(w, h);
        for y in 18..30 {
            for x in 25..38 {
                hole.set(x, y, true);
            }
        }
        let mut damaged = img.clone();
        for (p, &m) in damaged.pixels.iter_mut().zip(&hole.data) {
            if m {
                *p = [255, 0, 255, 255];
            }
        }
        let r = inpaint(&damaged, &hole, &InpaintConfig::default()).unwrap();
        assert_eq!(r.filled_pixels, hole.area());
        assert_eq!(r.image, img);
        assert!(psnr_in_mask(&r.image, &img, &hole).unwrap().is_infinite());
    }

    #[test]
    fn rejects_bad_input() {
        let img = Rgba8Image::new(8, 8, [0; 4]);
        let cfg = InpaintConfig { patch_size: 4, ..Default::default() };
        assert!(matches!(inpaint(&img, &Mask::new(8, 8), &cfg), Err(InpaintError::BadPatchSize(4))));
        assert!(inpaint(&img, &Mask::new(7, 8), &InpaintConfig::default()).is_err());
        let mut all = Mask::new(8, 8);
        all.data.iter_mut().for_each(|b| *b = true);
        assert!(matches!(inpaint(&img, &all, &InpaintConfig::default()), Err(InpaintError::NoSourcePatch(9))));
    }
}
