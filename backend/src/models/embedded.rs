//! Embedded default implementations: no weights, no network. Each is a real, simple algorithm
//! whose behaviour is documented here; roles with no honest small default say so
//! ([`Unavailable3d`], [`UnavailableTextToImage`]).

use image::{imageops::FilterType, GrayImage, RgbImage, RgbaImage};
use zeroscene_core::geom::camera::PinholeCamera;

use super::roles::{
    Delighter, DepthEstimator, ImageTo3d, Inpainter, ModelError, PbrEstimator, Segmenter, SuperResolver, TextToImage,
};
use crate::input::DepthMap;

/// Copies `filled` into `image` where `mask` > 127.
pub fn composite(image: &RgbImage, filled: &RgbImage, mask: &GrayImage) -> RgbImage {
    RgbImage::from_fn(image.width(), image.height(), |x, y| {
        if mask.get_pixel(x, y).0[0] > 127 {
            *filled.get_pixel(x, y)
        } else {
            *image.get_pixel(x, y)
        }
    })
}

/// Foreground = pixels whose colour is rare along the image border.
///
/// A 16x16x16 RGB histogram of the border pixels (a band of `border_frac` of the shorter side)
/// models the background; a pixel is foreground when its bin (and its 26 neighbours) hold less
/// than `rare_frac` of the border pixels. The fallback when ISNet is not installed.
#[derive(Debug, Clone)]
pub struct BorderContrastSegmenter {
    pub border_frac: f32,
    pub rare_frac: f32,
}

impl Default for BorderContrastSegmenter {
    fn default() -> Self {
        Self { border_frac: 0.03, rare_frac: 0.002 }
    }
}

impl Segmenter for BorderContrastSegmenter {
    fn implementation(&self) -> String {
        "embedded:border-contrast".to_owned()
    }
    fn segment(&self, image: &RgbImage) -> Result<GrayImage, ModelError> {
        let (w, h) = image.dimensions();
        let band = ((w.min(h) as f32 * self.border_frac).ceil() as u32).max(1);
        let bin = |p: &image::Rgb<u8>| (usize::from(p.0[0] >> 4), usize::from(p.0[1] >> 4), usize::from(p.0[2] >> 4));
        let mut hist = vec![0u32; 16 * 16 * 16];
        let mut count = 0u32;
        for (x, y, p) in image.enumerate_pixels() {
            if x < band || y < band || x + band >= w || y + band >= h {
                let (r, g, b) = bin(p);
                hist[(r * 16 + g) * 16 + b] += 1;
                count += 1;
            }
        }
        let threshold = (self.rare_frac * count as f32).max(1.0);
        let smoothed = |r: usize, g: usize, b: usize| -> u32 {
            let mut s = 0;
            for dr in r.saturating_sub(1)..=(r + 1).min(15) {
                for dg in g.saturating_sub(1)..=(g + 1).min(15) {
                    for db in b.saturating_sub(1)..=(b + 1).min(15) {
                        s += hist[(dr * 16 + dg) * 16 + db];
                    }
                }
            }
            s
        };
        Ok(GrayImage::from_fn(w, h, |x, y| {
            let (r, g, b) = bin(image.get_pixel(x, y));
            image::Luma([if (smoothed(r, g, b) as f32) < threshold { 255 } else { 0 }])
        }))
    }
}

/// Depth from a ground-plane prior: the camera stands `camera_height_m` above a floor, the
/// horizon is the top image row, and every pixel below it sees the floor; depths are capped at
/// `max_depth_m`. Used only when the user gives no depth and no depth model is configured.
#[derive(Debug, Clone)]
pub struct GroundPlanePrior {
    pub camera_height_m: f32,
    pub max_depth_m: f32,
}

impl Default for GroundPlanePrior {
    fn default() -> Self {
        Self { camera_height_m: 1.2, max_depth_m: 10.0 }
    }
}

impl DepthEstimator for GroundPlanePrior {
    fn implementation(&self) -> String {
        "embedded:ground-plane-prior".to_owned()
    }
    fn estimate(&self, image: &RgbImage, camera: &PinholeCamera) -> Result<DepthMap, ModelError> {
        let (w, h) = image.dimensions();
        // Pitch so that row 0 is the horizon: tan(pitch) = cy / fy. World up in the camera frame
        // (OpenCV, y down): (0, -cos, -sin). A ray d = ((v - cy)/fy, 1) meets the floor at
        // t = h / -(d . up) when d . up < 0; its depth is z = t.
        let pitch = (camera.cy / camera.fy).atan();
        let (s, c) = pitch.sin_cos();
        let row_depth: Vec<f32> = (0..h)
            .map(|v| {
                let dy = (v as f32 - camera.cy) / camera.fy;
                let dot_up = -dy * c - s;
                if dot_up < 0.0 {
                    (self.camera_height_m / -dot_up).min(self.max_depth_m)
                } else {
                    self.max_depth_m
                }
            })
            .collect();
        let depth_m = (0..h).flat_map(|v| std::iter::repeat_n(row_depth[v as usize], w as usize)).collect();
        Ok(DepthMap { width: w, height: h, depth_m })
    }
}

/// Harmonic (Laplace) inpainting: the masked pixels solve `laplacian(u) = 0` with the unmasked
/// pixels as Dirichlet boundary. Solved coarse-to-fine: each pyramid level starts from the
/// upsampled coarser solution and runs `iterations` of successive over-relaxation (omega 1.8).
#[derive(Debug, Clone)]
pub struct HarmonicInpainter {
    pub iterations: usize,
}

impl Default for HarmonicInpainter {
    fn default() -> Self {
        Self { iterations: 60 }
    }
}

/// Solves one level in place. `known[i]` marks fixed pixels.
fn sor(values: &mut [[f32; 3]], known: &[bool], w: usize, h: usize, iterations: usize) {
    const OMEGA: f32 = 1.8;
    for _ in 0..iterations {
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if known[i] {
                    continue;
                }
                let mut sum = [0.0f32; 3];
                let mut n = 0.0;
                for (nx, ny) in [(x.wrapping_sub(1), y), (x + 1, y), (x, y.wrapping_sub(1)), (x, y + 1)] {
                    if nx < w && ny < h {
                        let v = values[ny * w + nx];
                        for k in 0..3 {
                            sum[k] += v[k];
                        }
                        n += 1.0;
                    }
                }
                for k in 0..3 {
                    values[i][k] += OMEGA * (sum[k] / n - values[i][k]);
                }
            }
        }
    }
}

/// Recursive coarse-to-fine solve; returns the filled values.
fn harmonic_fill(values: &[[f32; 3]], known: &[bool], w: usize, h: usize, iterations: usize) -> Vec<[f32; 3]> {
    let mut out = values.to_vec();
    if known.iter().all(|k| *k) {
        return out;
    }
    if w > 8 && h > 8 {
        // Restrict: average of known pixels in each 2x2 block.
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        let mut cv = vec![[0.0f32; 3]; cw * ch];
        let mut ck = vec![false; cw * ch];
        for cy in 0..ch {
            for cx in 0..cw {
                let mut s = [0.0f32; 3];
                let mut n = 0.0;
                for (x, y) in [(2 * cx, 2 * cy), (2 * cx + 1, 2 * cy), (2 * cx, 2 * cy + 1), (2 * cx + 1, 2 * cy + 1)] {
                    if x < w && y < h && known[y * w + x] {
                        for k in 0..3 {
                            s[k] += values[y * w + x][k];
                        }
                        n += 1.0;
                    }
                }
                if n > 0.0 {
                    cv[cy * cw + cx] = s.map(|v| v / n);
                    ck[cy * cw + cx] = true;
                }
            }
        }
        if ck.iter().any(|k| *k) {
            let coarse = harmonic_fill(&cv, &ck, cw, ch, iterations);
            for y in 0..h {
                for x in 0..w {
                    if !known[y * w + x] {
                        out[y * w + x] = coarse[(y / 2) * cw + x / 2];
                    }
                }
            }
        }
    } else {
        let mean = {
            let (mut s, mut n) = ([0.0f32; 3], 0.0);
            for (v, k) in values.iter().zip(known) {
                if *k {
                    for c in 0..3 {
                        s[c] += v[c];
                    }
                    n += 1.0;
                }
            }
            if n > 0.0 {
                s.map(|v| v / n)
            } else {
                [0.0; 3]
            }
        };
        for (v, k) in out.iter_mut().zip(known) {
            if !*k {
                *v = mean;
            }
        }
    }
    sor(&mut out, known, w, h, iterations);
    out
}

impl Inpainter for HarmonicInpainter {
    fn implementation(&self) -> String {
        "embedded:harmonic".to_owned()
    }
    fn inpaint(&self, image: &RgbImage, mask: &GrayImage, _prompt: &str) -> Result<RgbImage, ModelError> {
        let (w, h) = image.dimensions();
        if mask.dimensions() != (w, h) {
            return Err(ModelError::BadOutput(format!("mask is {:?}, image is {:?}", mask.dimensions(), (w, h))));
        }
        let values: Vec<[f32; 3]> = image.pixels().map(|p| p.0.map(f32::from)).collect();
        let known: Vec<bool> = mask.pixels().map(|p| p.0[0] <= 127).collect();
        if !known.iter().any(|k| *k) {
            return Err(ModelError::BadOutput("the mask covers the whole image: nothing to inpaint from".to_owned()));
        }
        let filled = harmonic_fill(&values, &known, w as usize, h as usize, self.iterations);
        Ok(RgbImage::from_fn(w, h, |x, y| {
            image::Rgb(filled[(y * w + x) as usize].map(|v| v.round().clamp(0.0, 255.0) as u8))
        }))
    }
}

/// Exemplar-based inpainting (Criminisi et al. 2004) from core [`zeroscene_core::scene::inpaint`]: the
/// embedded default of the inpaint role (object removal and occlusion completion). The prompt
/// is ignored. [`HarmonicInpainter`] stays available as `embedded:harmonic`-style smooth fill
/// for callers that want a cheap, texture-free fill.
#[derive(Debug, Clone, Default)]
pub struct CriminisiInpainter {
    pub config: zeroscene_core::scene::inpaint::InpaintConfig,
}

impl Inpainter for CriminisiInpainter {
    fn implementation(&self) -> String {
        "embedded:criminisi".to_owned()
    }
    fn inpaint(&self, image: &RgbImage, mask: &GrayImage, _prompt: &str) -> Result<RgbImage, ModelError> {
        let (w, h) = image.dimensions();
        if mask.dimensions() != (w, h) {
            return Err(ModelError::BadOutput(format!("mask is {:?}, image is {:?}", mask.dimensions(), (w, h))));
        }
        let rgba = zeroscene_core::geom::mesh::Rgba8Image {
            width: w,
            height: h,
            pixels: image.pixels().map(|p| [p.0[0], p.0[1], p.0[2], 255]).collect(),
        };
        let hole = zeroscene_core::geom::image2d::Mask {
            width: w,
            height: h,
            data: mask.pixels().map(|p| p.0[0] > 127).collect(),
        };
        if hole.area() == 0 {
            return Ok(image.clone());
        }
        let out = zeroscene_core::scene::inpaint::inpaint(&rgba, &hole, &self.config)
            .map_err(|e| ModelError::BadOutput(e.to_string()))?;
        Ok(RgbImage::from_fn(w, h, |x, y| {
            let p = out.image.get(x, y);
            image::Rgb([p[0], p[1], p[2]])
        }))
    }
}

/// Image-to-3D has no embedded default in this build: configure the Hunyuan3D-2 adapter.
#[derive(Debug, Clone, Copy)]
pub struct Unavailable3d;

impl ImageTo3d for Unavailable3d {
    fn implementation(&self) -> String {
        "embedded:unavailable".to_owned()
    }
    fn generate(&self, _crop: &RgbaImage, _seed: u64) -> Result<Vec<u8>, ModelError> {
        Err(ModelError::Unavailable {
            role: "image_to_3d",
            reason:
                "no embedded image-to-3D implementation in this build; configure `[image_to_3d] kind = \"hunyuan3d\"`"
                    .to_owned(),
        })
    }
}

/// Text-to-image has no embedded default in this build.
#[derive(Debug, Clone, Copy)]
pub struct UnavailableTextToImage;

impl TextToImage for UnavailableTextToImage {
    fn implementation(&self) -> String {
        "embedded:unavailable".to_owned()
    }
    fn generate(
        &self,
        _prompt: &str,
        _condition: &RgbImage,
        _known: Option<(&RgbImage, &GrayImage)>,
    ) -> Result<RgbImage, ModelError> {
        Err(ModelError::Unavailable {
            role: "text_to_image",
            reason: "no embedded text-to-image implementation in this build".to_owned(),
        })
    }
}

/// Lanczos3 resampling (`image::imageops::resize`).
#[derive(Debug, Clone, Copy)]
pub struct LanczosUpscaler;

impl SuperResolver for LanczosUpscaler {
    fn implementation(&self) -> String {
        "embedded:lanczos3".to_owned()
    }
    fn upscale(&self, image: &RgbImage, factor: u32) -> Result<RgbImage, ModelError> {
        if factor == 0 {
            return Err(ModelError::BadOutput("factor must be >= 1".to_owned()));
        }
        Ok(image::imageops::resize(image, image.width() * factor, image.height() * factor, FilterType::Lanczos3))
    }
}

/// Single-scale retinex: divides each pixel by its Gaussian-blurred luminance (sigma =
/// `sigma_frac` of the shorter side) and rescales to the image's mean luminance, which flattens
/// smooth shading while keeping texture.
#[derive(Debug, Clone)]
pub struct RetinexDelighter {
    pub sigma_frac: f32,
}

impl Default for RetinexDelighter {
    fn default() -> Self {
        Self { sigma_frac: 0.1 }
    }
}

fn luminance(p: &image::Rgb<u8>) -> f32 {
    0.2126 * f32::from(p.0[0]) + 0.7152 * f32::from(p.0[1]) + 0.0722 * f32::from(p.0[2])
}

impl Delighter for RetinexDelighter {
    fn implementation(&self) -> String {
        "embedded:retinex".to_owned()
    }
    fn delight(&self, image: &RgbImage) -> Result<RgbImage, ModelError> {
        let (w, h) = image.dimensions();
        let lum = image::ImageBuffer::<image::Luma<f32>, Vec<f32>>::from_fn(w, h, |x, y| {
            image::Luma([luminance(image.get_pixel(x, y))])
        });
        let sigma = (w.min(h) as f32 * self.sigma_frac).max(0.5);
        let blurred = image::imageops::blur(&lum, sigma);
        let mean = lum.pixels().map(|p| p.0[0]).sum::<f32>() / (w as f32 * h as f32).max(1.0);
        Ok(RgbImage::from_fn(w, h, |x, y| {
            let gain = mean / blurred.get_pixel(x, y).0[0].max(1.0);
            image::Rgb(image.get_pixel(x, y).0.map(|v| (f32::from(v) * gain).round().clamp(0.0, 255.0) as u8))
        }))
    }
}

/// Metallic 0 everywhere; roughness from local contrast: `base + gain * local std of luminance`
/// (3x3), clamped to 0.3..1. Smooth, uniform regions read as glossier.
#[derive(Debug, Clone)]
pub struct HeuristicPbr {
    pub base_roughness: f32,
    pub contrast_gain: f32,
}

impl Default for HeuristicPbr {
    fn default() -> Self {
        Self { base_roughness: 0.5, contrast_gain: 0.02 }
    }
}

impl PbrEstimator for HeuristicPbr {
    fn implementation(&self) -> String {
        "embedded:contrast-roughness".to_owned()
    }
    fn metallic_roughness(&self, albedo: &RgbImage) -> Result<RgbImage, ModelError> {
        let (w, h) = albedo.dimensions();
        Ok(RgbImage::from_fn(w, h, |x, y| {
            let (mut s, mut s2, mut n) = (0.0f32, 0.0f32, 0.0f32);
            for yy in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                for xx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                    let l = luminance(albedo.get_pixel(xx, yy));
                    s += l;
                    s2 += l * l;
                    n += 1.0;
                }
            }
            let std = (s2 / n - (s / n).powi(2)).max(0.0).sqrt();
            let roughness = (self.base_roughness + self.contrast_gain * std).clamp(0.3, 1.0);
            image::Rgb([0, (roughness * 255.0).round() as u8, 0])
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn harmonic_inpainting_reproduces_a_linear_ramp() {
        // A linear function is harmonic: filling a hole in a ramp must give the ramp back.
        let img = RgbImage::from_fn(64, 48, |x, y| image::Rgb([(x * 3) as u8, (y * 4) as u8, 100]));
        let mask = GrayImage::from_fn(64, 48, |x, y| {
            image::Luma([if (20..40).contains(&x) && (10..30).contains(&y) { 255 } else { 0 }])
        });
        let mut damaged = img.clone();
        for (x, y, p) in damaged.enumerate_pixels_mut() {
            if mask.get_pixel(x, y).0[0] > 0 {
                *p = image::Rgb([255, 0, 255]);
            }
        }
        let out = HarmonicInpainter::default().inpaint(&damaged, &mask, "").unwrap();
        let max_err = out
            .pixels()
            .zip(img.pixels())
            .flat_map(|(a, b)| (0..3).map(move |k| (i32::from(a.0[k]) - i32::from(b.0[k])).abs()))
            .max()
            .unwrap();
        assert!(max_err <= 2, "max error {max_err}");
    }

    #[test]
    fn criminisi_fills_a_hole_in_a_flat_region_with_its_colour() {
        let img = RgbImage::from_fn(
            48,
            40,
            |x, _| if x < 24 { image::Rgb([200, 40, 40]) } else { image::Rgb([30, 60, 200]) },
        );
        let mask = GrayImage::from_fn(48, 40, |x, y| {
            image::Luma([if (4..14).contains(&x) && (12..24).contains(&y) { 255 } else { 0 }])
        });
        let out = CriminisiInpainter::default().inpaint(&img, &mask, "").unwrap();
        assert_eq!(out.get_pixel(8, 18).0, [200, 40, 40]);
        assert_eq!(out.get_pixel(40, 5).0, [30, 60, 200]);
    }

    #[test]
    fn border_contrast_finds_a_central_object() {
        let img = RgbImage::from_fn(80, 60, |x, y| {
            if (30..50).contains(&x) && (20..40).contains(&y) {
                image::Rgb([200, 30, 30])
            } else {
                image::Rgb([40, 90, 160])
            }
        });
        let mask = BorderContrastSegmenter::default().segment(&img).unwrap();
        assert_eq!(mask.get_pixel(40, 30).0[0], 255);
        assert_eq!(mask.get_pixel(5, 5).0[0], 0);
    }

    #[test]
    fn ground_plane_prior_matches_geometry() {
        let cam = PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480);
        let d = GroundPlanePrior::default().estimate(&RgbImage::new(640, 480), &cam).unwrap();
        // Bottom rows are nearer than rows close to the horizon; depth at the principal row:
        // the optical axis meets the floor at h / sin(pitch).
        let pitch = (240.0f32 / 500.0).atan();
        assert!((d.get(320, 240) - 1.2 / pitch.sin()).abs() < 1e-3);
        assert!(d.get(0, 479) < d.get(0, 100));
        assert!(d.get(0, 0) <= 10.0);
    }

    #[test]
    fn lanczos_upscales_by_factor() {
        let out = LanczosUpscaler.upscale(&RgbImage::from_pixel(10, 7, image::Rgb([9, 8, 7])), 3).unwrap();
        assert_eq!(out.dimensions(), (30, 21));
        assert!(out.pixels().all(|p| p.0 == [9, 8, 7]));
    }

    #[test]
    fn retinex_flattens_a_shading_ramp() {
        let img = RgbImage::from_fn(64, 64, |x, _| {
            let v = (60 + x * 2) as u8;
            image::Rgb([v, v, v])
        });
        let out = RetinexDelighter { sigma_frac: 0.25 }.delight(&img).unwrap();
        let spread = |im: &RgbImage| {
            let v: Vec<u8> = (8..56).map(|x| im.get_pixel(x, 32).0[0]).collect();
            v.iter().max().unwrap() - v.iter().min().unwrap()
        };
        assert!(spread(&out) < spread(&img) / 2, "{} vs {}", spread(&out), spread(&img));
    }
}
