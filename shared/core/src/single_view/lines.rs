//! Straight line segments in a photo: an LSD-style detector (R. Grompone von Gioi et al., "LSD:
//! a Line Segment Detector", IPOL 2012), written for this crate.
//!
//! As in LSD: the image gradient on 2x2 blocks, pixels with a small gradient left out, the
//! pixels taken in decreasing gradient order as seeds, regions grown over 8-neighbours whose
//! level-line angle is within 22.5 degrees of the region's, each region approximated by a
//! rectangle and validated a contrario (the number of false alarms of its aligned-pixel count
//! under a binomial model must be below 1). A region whose rectangle is too sparse (under 70 %
//! aligned pixels, typically a curve or a corner) is shrunk around its seed until it is dense.
//! Departures from LSD: the photo is first averaged down to at most
//! [`LineConfig::max_side`] pixels on its long side and blurred with a small Gaussian instead of
//! the 0.8 Gaussian subsampling, and the tolerance re-estimation step is left out.

use crate::geom::mesh::Rgba8Image;
use glam::Vec2;
use serde::{Deserialize, Serialize};
use std::f32::consts::PI;

/// Settings of [`detect_segments`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LineConfig {
    /// The image is averaged down by an integer factor until its long side is at most this.
    pub max_side: u32,
    /// Gaussian blur before the gradient (pixels, at the working size).
    pub blur_sigma: f32,
    /// Angle tolerance (degrees) of region growing and of alignment: LSD's 22.5.
    pub angle_tolerance_deg: f32,
    /// Gradient quantisation noise bound (grey levels of 0..255): LSD's 2.
    pub quant: f32,
    /// Minimum share of aligned pixels in a region's rectangle: LSD's 0.7.
    pub density: f32,
    /// Segments shorter than this (pixels of the input image) are dropped.
    pub min_length_px: f32,
}

impl Default for LineConfig {
    fn default() -> Self {
        Self {
            max_side: 1024,
            blur_sigma: 0.8,
            angle_tolerance_deg: 22.5,
            quant: 2.0,
            density: 0.7,
            min_length_px: 8.0,
        }
    }
}

/// A detected segment, in pixel coordinates of the input image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LineSegment {
    pub p0: Vec2,
    pub p1: Vec2,
    /// Width of the region's rectangle (pixels of the input image).
    pub width: f32,
    /// -log10 of the number of false alarms (larger = more meaningful; > 0 accepted).
    pub significance: f32,
}

impl LineSegment {
    pub fn length(&self) -> f32 {
        self.p0.distance(self.p1)
    }

    pub fn midpoint(&self) -> Vec2 {
        0.5 * (self.p0 + self.p1)
    }

    /// Unit direction from `p0` to `p1`.
    pub fn direction(&self) -> Vec2 {
        (self.p1 - self.p0).normalize_or_zero()
    }
}

const NOT_DEF: f32 = -1000.0;

/// A grey image 0..255 at the working size and the factor it was reduced by.
fn working_gray(image: &Rgba8Image, config: &LineConfig) -> (Vec<f32>, usize, usize, u32) {
    let (w, h) = (image.width as usize, image.height as usize);
    let long = w.max(h) as u32;
    let k = long.div_ceil(config.max_side.max(16)).max(1) as usize;
    let (ww, wh) = (w / k, h / k);
    let mut g = vec![0.0f32; ww * wh];
    for y in 0..wh {
        for x in 0..ww {
            let mut s = 0.0;
            for dy in 0..k {
                for dx in 0..k {
                    let p = image.pixels[(y * k + dy) * w + x * k + dx];
                    s += 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32;
                }
            }
            g[y * ww + x] = s / (k * k) as f32;
        }
    }
    (gaussian_blur(&g, ww, wh, config.blur_sigma), ww, wh, k as u32)
}

fn gaussian_blur(src: &[f32], w: usize, h: usize, sigma: f32) -> Vec<f32> {
    if sigma <= 0.0 || w == 0 || h == 0 {
        return src.to_vec();
    }
    let r = (3.0 * sigma).ceil() as i64;
    let kernel: Vec<f32> = (-r..=r).map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let norm: f32 = kernel.iter().sum();
    let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
    let mut tmp = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for (j, kv) in kernel.iter().enumerate() {
                s += kv * src[y * w + clamp(x as i64 + j as i64 - r, w)];
            }
            tmp[y * w + x] = s / norm;
        }
    }
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for (j, kv) in kernel.iter().enumerate() {
                s += kv * tmp[clamp(y as i64 + j as i64 - r, h) * w + x];
            }
            out[y * w + x] = s / norm;
        }
    }
    out
}

/// ln Gamma(x) for x > 0 (Lanczos, g = 7).
fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection.
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// -log10(NFA) of `k` aligned pixels among `n` with probability `p` each, `log_nt` = log10 of
/// the number of tests (LSD's `nfa`).
fn significance(n: usize, k: usize, p: f64, log_nt: f64) -> f64 {
    if n == 0 || k == 0 {
        return -log_nt;
    }
    if k > n {
        return f64::INFINITY;
    }
    let (nf, kf) = (n as f64, k as f64);
    let ln_term =
        ln_gamma(nf + 1.0) - ln_gamma(kf + 1.0) - ln_gamma(nf - kf + 1.0) + kf * p.ln() + (nf - kf) * (1.0 - p).ln();
    // Sum the tail: term(i+1) = term(i) * (n-i)/(i+1) * p/(1-p).
    let mut term = ln_term.exp();
    if term == 0.0 {
        // Underflow: the tail is dominated by its first term.
        return -(log_nt + ln_term / std::f64::consts::LN_10);
    }
    let mut tail = term;
    let mut i = kf;
    while i < nf {
        term *= (nf - i) / (i + 1.0) * p / (1.0 - p);
        tail += term;
        if term < tail * 1e-10 {
            break;
        }
        i += 1.0;
    }
    -(log_nt + tail.log10())
}

fn angle_diff(a: f32, b: f32) -> f32 {
    let mut d = a - b;
    while d <= -PI {
        d += 2.0 * PI;
    }
    while d > PI {
        d -= 2.0 * PI;
    }
    d.abs()
}

struct Rect {
    c: Vec2,
    dir: Vec2,
    l_min: f32,
    l_max: f32,
    w_min: f32,
    w_max: f32,
    theta: f32,
}

fn region_rect(region: &[(usize, usize)], mag: &[f32], w: usize, reg_angle: f32) -> Rect {
    let mut sw = 0.0f32;
    let mut c = Vec2::ZERO;
    for &(x, y) in region {
        let m = mag[y * w + x];
        c += m * Vec2::new(x as f32, y as f32);
        sw += m;
    }
    c /= sw.max(1e-6);
    let (mut ixx, mut iyy, mut ixy) = (0.0f32, 0.0f32, 0.0f32);
    for &(x, y) in region {
        let m = mag[y * w + x];
        let d = Vec2::new(x as f32, y as f32) - c;
        ixx += m * d.x * d.x;
        iyy += m * d.y * d.y;
        ixy += m * d.x * d.y;
    }
    // Principal axis of the weighted scatter.
    let theta0 = 0.5 * (2.0 * ixy).atan2(ixx - iyy);
    let mut theta = theta0;
    if angle_diff(theta, reg_angle) > 0.5 * PI {
        theta += PI;
    }
    let dir = Vec2::new(theta.cos(), theta.sin());
    let nrm = Vec2::new(-dir.y, dir.x);
    let (mut l_min, mut l_max, mut w_min, mut w_max) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for &(x, y) in region {
        let d = Vec2::new(x as f32, y as f32) - c;
        let l = d.dot(dir);
        let wv = d.dot(nrm);
        l_min = l_min.min(l);
        l_max = l_max.max(l);
        w_min = w_min.min(wv);
        w_max = w_max.max(wv);
    }
    // As LSD: the width between the extreme pixel centres, at least 1.
    let pad = 0.5 * (1.0 - (w_max - w_min)).max(0.0);
    Rect { c, dir, l_min, l_max, w_min: w_min - pad, w_max: w_max + pad, theta }
}

/// Pixels inside the rectangle: (total, aligned).
fn rect_counts(r: &Rect, angles: &[f32], w: usize, h: usize, tol: f32) -> (usize, usize) {
    let nrm = Vec2::new(-r.dir.y, r.dir.x);
    let corners = [
        r.c + r.dir * r.l_min + nrm * r.w_min,
        r.c + r.dir * r.l_min + nrm * r.w_max,
        r.c + r.dir * r.l_max + nrm * r.w_min,
        r.c + r.dir * r.l_max + nrm * r.w_max,
    ];
    let x0 = corners.iter().map(|p| p.x).fold(f32::MAX, f32::min).floor().max(0.0) as usize;
    let x1 = (corners.iter().map(|p| p.x).fold(f32::MIN, f32::max).ceil() as usize).min(w.saturating_sub(1));
    let y0 = corners.iter().map(|p| p.y).fold(f32::MAX, f32::min).floor().max(0.0) as usize;
    let y1 = (corners.iter().map(|p| p.y).fold(f32::MIN, f32::max).ceil() as usize).min(h.saturating_sub(1));
    let (mut n, mut k) = (0usize, 0usize);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let d = Vec2::new(x as f32, y as f32) - r.c;
            let l = d.dot(r.dir);
            let wv = d.dot(nrm);
            if l < r.l_min || l > r.l_max || wv < r.w_min || wv > r.w_max {
                continue;
            }
            n += 1;
            let a = angles[y * w + x];
            if a != NOT_DEF && angle_diff(a, r.theta) < tol {
                k += 1;
            }
        }
    }
    (n, k)
}

/// Grows the region of `seed` over unused 8-neighbours within `tol` of the region's angle;
/// returns the region's angle.
fn grow(
    seed: usize,
    angles: &[f32],
    used: &mut [bool],
    w: usize,
    h: usize,
    tol: f32,
    region: &mut Vec<(usize, usize)>,
) -> f32 {
    region.clear();
    region.push((seed % w, seed / w));
    used[seed] = true;
    let mut reg_angle = angles[seed];
    let (mut sx, mut sy) = (reg_angle.cos(), reg_angle.sin());
    let mut i = 0;
    while i < region.len() {
        let (x, y) = region[i];
        i += 1;
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                if used[j] || angles[j] == NOT_DEF || angle_diff(angles[j], reg_angle) >= tol {
                    continue;
                }
                used[j] = true;
                region.push((nx as usize, ny as usize));
                sx += angles[j].cos();
                sy += angles[j].sin();
                reg_angle = sy.atan2(sx);
            }
        }
    }
    reg_angle
}

/// Detects straight segments (see the module docs), longest first.
pub fn detect_segments(image: &Rgba8Image, config: &LineConfig) -> Vec<LineSegment> {
    if image.width < 4 || image.height < 4 {
        return Vec::new();
    }
    let (g, w, h, k) = working_gray(image, config);
    if w < 4 || h < 4 {
        return Vec::new();
    }
    let tol = config.angle_tolerance_deg.to_radians();
    let p = (config.angle_tolerance_deg / 180.0) as f64;
    let rho = config.quant / tol.sin();
    let mut angles = vec![NOT_DEF; w * h];
    let mut mag = vec![0.0f32; w * h];
    let mut max_mag = 0.0f32;
    for y in 0..h - 1 {
        for x in 0..w - 1 {
            let a = g[y * w + x];
            let b = g[y * w + x + 1];
            let c = g[(y + 1) * w + x];
            let d = g[(y + 1) * w + x + 1];
            let com1 = d - a;
            let com2 = b - c;
            let gx = com1 + com2;
            let gy = com1 - com2;
            let m = (0.25 * (gx * gx + gy * gy)).sqrt();
            mag[y * w + x] = m;
            if m > rho {
                angles[y * w + x] = gx.atan2(-gy);
                max_mag = max_mag.max(m);
            }
        }
    }
    // Pseudo-order: 1024 bins of the gradient magnitude, strongest first.
    const BINS: usize = 1024;
    let mut bins: Vec<Vec<u32>> = vec![Vec::new(); BINS];
    for (i, &a) in angles.iter().enumerate() {
        if a != NOT_DEF {
            let b = ((mag[i] / max_mag.max(1e-6)) * (BINS - 1) as f32) as usize;
            bins[b.min(BINS - 1)].push(i as u32);
        }
    }
    let log_nt = 5.0 * ((w as f64).log10() + (h as f64).log10()) / 2.0 + 11f64.log10();
    let min_region = ((-log_nt / p.log10()).ceil() as usize).max(5);
    let mut used = vec![false; w * h];
    let mut out = Vec::new();
    let mut region: Vec<(usize, usize)> = Vec::new();
    for bin in bins.iter().rev() {
        for &seed in bin {
            let seed = seed as usize;
            if used[seed] || angles[seed] == NOT_DEF {
                continue;
            }
            let mut reg_angle = grow(seed, &angles, &mut used, w, h, tol, &mut region);
            if region.len() < min_region {
                continue;
            }

            // Rectangle; when too sparse, re-grow with the tolerance of the angles near the
            // seed (LSD's refine), then shrink around the seed.
            let seed_xy = Vec2::new((seed % w) as f32, (seed / w) as f32);
            let mut rect = region_rect(&region, &mag, w, reg_angle);
            let density = |r: &Rect, n: usize| n as f32 / ((r.l_max - r.l_min).max(1.0) * (r.w_max - r.w_min));
            if density(&rect, region.len()) < config.density {
                let ang_c = angles[seed];
                let (mut sum, mut s_sum, mut n) = (0.0f32, 0.0f32, 0usize);
                let width = rect.w_max - rect.w_min;
                for &(x, y) in &region {
                    used[y * w + x] = false;
                    if Vec2::new(x as f32, y as f32).distance(seed_xy) < width {
                        let mut d = angles[y * w + x] - ang_c;
                        d = (d + PI).rem_euclid(2.0 * PI) - PI;
                        sum += d;
                        s_sum += d * d;
                        n += 1;
                    }
                }
                let mean = sum / n.max(1) as f32;
                let tau = 2.0 * ((s_sum - 2.0 * mean * sum) / n.max(1) as f32 + mean * mean).max(0.0).sqrt();
                reg_angle = grow(seed, &angles, &mut used, w, h, tau.clamp(1e-3, tol), &mut region);
                if region.len() < 2 {
                    continue;
                }
                rect = region_rect(&region, &mag, w, reg_angle);
            }
            let mut ok = false;
            for _ in 0..8 {
                let area = (rect.l_max - rect.l_min).max(1.0) * (rect.w_max - rect.w_min);
                if region.len() as f32 / area.max(1.0) >= config.density {
                    ok = true;
                    break;
                }
                let radius = 0.75
                    * region
                        .iter()
                        .map(|&(x, y)| Vec2::new(x as f32, y as f32).distance(seed_xy))
                        .fold(0.0f32, f32::max);
                let before = region.len();
                region.retain(|&(x, y)| {
                    let keep = Vec2::new(x as f32, y as f32).distance(seed_xy) <= radius;
                    if !keep {
                        used[y * w + x] = false;
                    }
                    keep
                });
                if region.len() < min_region.max(2) || region.len() == before {
                    break;
                }
                rect = region_rect(&region, &mag, w, reg_angle);
            }
            if !ok {
                continue;
            }
            let (n, kk) = rect_counts(&rect, &angles, w, h, tol);
            let sig = significance(n, kk, p, log_nt);
            if sig <= 0.0 {
                continue;
            }
            // Gradient sits at the 2x2 block centre: +0.5 px, then back to input pixels.
            let scale = k as f32;
            let to_input = |q: Vec2| (q + Vec2::splat(0.5)) * scale - Vec2::splat(0.5 * (scale - 1.0));
            let a = rect.c + rect.dir * rect.l_min;
            let b = rect.c + rect.dir * rect.l_max;
            let seg = LineSegment {
                p0: to_input(a),
                p1: to_input(b),
                width: (rect.w_max - rect.w_min) * scale,
                significance: sig as f32,
            };
            if seg.length() >= config.min_length_px {
                out.push(seg);
            }
        }
    }
    out.sort_by(|a, b| b.length().total_cmp(&a.length()));
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn canvas(w: u32, h: u32, f: impl Fn(f32, f32) -> u8) -> Rgba8Image {
        let mut pixels = Vec::with_capacity((w * h) as usize);
        for y in 0..h {
            for x in 0..w {
                let v = f(x as f32, y as f32);
                pixels.push([v, v, v, 255]);
            }
        }
        Rgba8Image { width: w, height: h, pixels }
    }

    #[test]
    fn ln_gamma_matches_factorials() {
        let mut f = 1.0f64;
        for n in 1..20 {
            f *= n as f64;
            assert!((ln_gamma(n as f64 + 1.0) - f.ln()).abs() < 1e-9, "{n}");
        }
    }

    #[test]
    fn finds_the_edges_of_a_rotated_square() {
        // A bright square rotated by 20 degrees on a dark ground, with mild noise.
        let (c, sn) = (20f32.to_radians().cos(), 20f32.to_radians().sin());
        let img = canvas(320, 240, |x, y| {
            let (dx, dy) = (x - 160.0, y - 120.0);
            let (u, v) = (c * dx + sn * dy, -sn * dx + c * dy);
            let noise = ((x * 12.9898 + y * 78.233).sin() * 43_758.547).fract().abs() * 12.0;
            (if u.abs() < 60.0 && v.abs() < 60.0 { 200.0 } else { 40.0 } + noise) as u8
        });
        let segs = detect_segments(&img, &LineConfig::default());
        let long: Vec<_> = segs.iter().filter(|s| s.length() > 80.0).collect();
        assert!(long.len() >= 4, "{} long segments of {}", long.len(), segs.len());
        for s in &long[..4] {
            let a = s.direction().y.atan2(s.direction().x).to_degrees().rem_euclid(90.0);
            assert!((a - 20.0).abs() < 1.5, "angle {a}");
            // Each lies on the square's outline: |u| or |v| = 60 at both ends.
            for p in [s.p0, s.p1] {
                let (dx, dy) = (p.x - 160.0, p.y - 120.0);
                let (u, v) = (c * dx + sn * dy, -sn * dx + c * dy);
                let off = (u.abs() - 60.0).abs().min((v.abs() - 60.0).abs());
                assert!(off < 2.0, "endpoint {p} is {off} px off the outline");
            }
        }
    }

    #[test]
    fn noise_gives_no_segments() {
        let img =
            canvas(200, 200, |x, y| (((x * 12.9898 + y * 78.233).sin() * 43_758.547).fract().abs() * 255.0) as u8);
        let segs = detect_segments(&img, &LineConfig::default());
        assert!(segs.iter().all(|s| s.length() < 20.0), "{:?}", segs.iter().map(|s| s.length()).collect::<Vec<_>>());
        assert!(detect_segments(&canvas(2, 2, |_, _| 0), &LineConfig::default()).is_empty());
    }
}
