//! Camera and gravity from a photo's straight lines: vanishing points, the focal length from
//! pairs of orthogonal vanishing directions, gravity from the vertical one or from the normal
//! of two horizontal ones (a Manhattan / Atlanta world: one vertical, any number of horizontal
//! directions), and the horizon.
//!
//! 1. Segments from [`super::lines::detect_segments`]; those shorter than
//!    [`CameraEstimateConfig::min_segment_frac`] of the image diagonal are dropped.
//! 2. Vanishing points by sequential RANSAC over pairs of segments (the intersection of their
//!    lines): a segment agrees with a point when the line from its midpoint to the point is
//!    within [`CameraEstimateConfig::inlier_angle_deg`] of the segment; the score is the agreeing
//!    segments' length (soft, Tukey-weighted). The best point is refit to its inliers (the
//!    least-squares common point of their lines), its inliers are removed, and the next is
//!    sought, up to [`CameraEstimateConfig::max_vanishing_points`].
//! 3. Focal length, principal point at the image centre, square pixels: each pair of finite
//!    points gives `f^2 = -(v_i - c) . (v_j - c)` if they are orthogonal directions; of these
//!    candidates (within the plausible field of view) the one is kept under which the most
//!    support lies on orthogonal pairs, then refined on a fine grid. Confidence combines the
//!    weaker point's support and the focal length's stability when each vanishing point is
//!    refit on half of its inliers.
//! 4. Gravity: the candidates are every vanishing direction and the normal of every
//!    near-orthogonal pair; a candidate's score is the support of the vanishing directions
//!    parallel or perpendicular to it, times a prior on pitch and roll (photos look down at
//!    what they show more often than up, and are rarely rolled). The winner is refit in least
//!    squares to the directions it explains; confidence is its support and its margin over the
//!    best candidate more than 10 degrees away.
//!
//! Everything here is in the OpenCV camera frame (x right, y down, z forward); "up" is the
//! opposite of gravity.

use super::lines::{detect_segments, LineConfig, LineSegment};
use crate::geom::linalg::symmetric_eigen3;
use crate::geom::mesh::Rgba8Image;
use glam::{DVec3, Vec2, Vec3};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use serde::{Deserialize, Serialize};

/// Settings of [`estimate_camera`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraEstimateConfig {
    pub lines: LineConfig,
    /// Segments shorter than this share of the image diagonal are not used.
    pub min_segment_frac: f32,
    /// A segment agrees with a vanishing point within this angle (degrees).
    pub inlier_angle_deg: f32,
    pub max_vanishing_points: usize,
    pub ransac_iterations: usize,
    /// A vanishing point needs at least this many segments.
    pub min_inliers: usize,
    /// Plausible vertical field of view (degrees) for the estimated focal length.
    pub min_fov_y_deg: f32,
    pub max_fov_y_deg: f32,
    /// Pitch prior (degrees down): flat between `pitch_flat_deg` (level photos and photos
    /// looking down at a table are equally common), falling off as a Gaussian of
    /// `pitch_sigma_up_deg` above it (looking up is rare for photos of objects) and
    /// `pitch_sigma_down_deg` below it (down to straight down). The roll prior is a Gaussian
    /// of `roll_sigma_deg`. `pitch_prior_deg` orients candidate directions and is the prior's up.
    pub pitch_flat_deg: (f32, f32),
    pub pitch_sigma_up_deg: f32,
    pub pitch_sigma_down_deg: f32,
    pub pitch_prior_deg: f32,
    pub roll_sigma_deg: f32,
    /// Below these confidences the caller should keep its prior (and say so). The focal
    /// length is used only when well conditioned (0.5); gravity as soon as the best
    /// explanation clearly beats the others (0.1, a margin of about 10 % under the prior),
    /// because the fixed prior it replaces is typically off by tens of degrees.
    pub min_focal_confidence: f32,
    pub min_gravity_confidence: f32,
    pub seed: u64,
}

impl Default for CameraEstimateConfig {
    fn default() -> Self {
        Self {
            lines: LineConfig::default(),
            min_segment_frac: 0.03,
            inlier_angle_deg: 1.5,
            max_vanishing_points: 5,
            ransac_iterations: 2000,
            min_inliers: 5,
            min_fov_y_deg: 15.0,
            max_fov_y_deg: 110.0,
            pitch_flat_deg: (0.0, 60.0),
            pitch_sigma_up_deg: 20.0,
            pitch_sigma_down_deg: 30.0,
            pitch_prior_deg: 30.0,
            roll_sigma_deg: 12.0,
            min_focal_confidence: 0.5,
            min_gravity_confidence: 0.1,
            seed: 7,
        }
    }
}

/// A vanishing point: homogeneous pixel coordinates (`w` = 0 at infinity) and the segments that
/// meet there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VanishingPoint {
    pub homogeneous: [f32; 3],
    /// Indices into [`CameraEstimate::segments`].
    pub inliers: Vec<usize>,
    /// Total length of the inliers (pixels).
    pub support_px: f32,
}

impl VanishingPoint {
    /// The point in pixels, when finite.
    pub fn pixel(&self) -> Option<Vec2> {
        let [x, y, w] = self.homogeneous;
        (w.abs() > 1e-9).then(|| Vec2::new(x / w, y / w))
    }
}

/// What [`estimate_camera`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraEstimate {
    pub width: u32,
    pub height: u32,
    pub segments: Vec<LineSegment>,
    pub vanishing_points: Vec<VanishingPoint>,
    /// Estimated focal length (pixels), whatever its confidence; `None` when no orthogonal pair
    /// was found. Equal to the given one when a focal length was given.
    pub focal_px: Option<f32>,
    pub focal_confidence: f32,
    /// The focal length used for the gravity estimate (the estimate, the given one, or the
    /// fallback).
    pub focal_used_px: f32,
    /// Up (against gravity) in the camera frame, whatever its confidence.
    pub up_in_camera: Option<[f32; 3]>,
    pub gravity_confidence: f32,
    /// Index of the vertical vanishing point, and the horizontal ones.
    pub vertical: Option<usize>,
    pub horizontal: Vec<usize>,
    pub pitch_down_deg: Option<f32>,
    pub roll_deg: Option<f32>,
    /// The horizon as a homogeneous line `a x + b y + c = 0` in pixels.
    pub horizon: Option<[f32; 3]>,
}

impl CameraEstimate {
    /// The focal length when confident enough.
    pub fn confident_focal(&self, config: &CameraEstimateConfig) -> Option<f32> {
        self.focal_px.filter(|_| self.focal_confidence >= config.min_focal_confidence)
    }

    /// Up in the camera frame when confident enough.
    pub fn confident_up(&self, config: &CameraEstimateConfig) -> Option<Vec3> {
        self.up_in_camera.filter(|_| self.gravity_confidence >= config.min_gravity_confidence).map(Vec3::from)
    }

    /// The horizon's two ends on the image border, when it crosses the image.
    pub fn horizon_in_image(&self) -> Option<(Vec2, Vec2)> {
        let [a, b, c] = self.horizon?;
        clip_line(a, b, c, self.width as f32, self.height as f32)
    }
}

/// Pitch (degrees, positive looking down: the optical axis below the horizontal) and roll
/// (degrees: the image x-axis out of the horizontal, positive when its right end is higher)
/// of a camera with the given up direction in its frame. Roll is measured on the x-axis, not
/// as the horizon's angle in the image, so that it stays small for a camera held level and
/// looking straight down.
pub fn pitch_roll_deg(up: Vec3) -> (f32, f32) {
    let u = up.normalize_or_zero();
    ((-u.z).clamp(-1.0, 1.0).asin().to_degrees(), u.x.clamp(-1.0, 1.0).asin().to_degrees())
}

/// Up in the camera frame of a camera pitched down by `pitch_deg` and rolled by `roll_deg`
/// (the inverse of [`pitch_roll_deg`]; needs `sin^2 pitch + sin^2 roll <= 1`).
pub fn up_from_pitch_roll(pitch_deg: f32, roll_deg: f32) -> Vec3 {
    let (sp, sr) = (pitch_deg.to_radians().sin(), roll_deg.to_radians().sin());
    Vec3::new(sr, -(1.0 - sp * sp - sr * sr).max(0.0).sqrt(), -sp)
}

fn clip_line(a: f32, b: f32, c: f32, w: f32, h: f32) -> Option<(Vec2, Vec2)> {
    let mut pts: Vec<Vec2> = Vec::new();
    if b.abs() > 1e-9 {
        for x in [0.0, w] {
            let y = -(a * x + c) / b;
            if (0.0..=h).contains(&y) {
                pts.push(Vec2::new(x, y));
            }
        }
    }
    if a.abs() > 1e-9 {
        for y in [0.0, h] {
            let x = -(b * y + c) / a;
            if (0.0..=w).contains(&x) {
                pts.push(Vec2::new(x, y));
            }
        }
    }
    pts.dedup_by(|p, q| p.distance(*q) < 1e-3);
    (pts.len() >= 2).then(|| (pts[0], pts[pts.len() - 1]))
}

/// A segment in normalised coordinates (pixels relative to the image centre over `scale`).
struct NSeg {
    line: DVec3,
    mid: DVec3,
    len: f64,
}

fn nseg(s: &LineSegment, centre: Vec2, scale: f32) -> NSeg {
    let a = ((s.p0 - centre) / scale).as_dvec2().extend(1.0);
    let b = ((s.p1 - centre) / scale).as_dvec2().extend(1.0);
    let mut line = a.cross(b);
    let n = line.truncate().length().max(1e-12);
    line /= n;
    NSeg { line, mid: 0.5 * (a + b), len: s.length() as f64 }
}

/// Angle (radians) between a segment and the line from its midpoint to `v`.
fn residual(s: &NSeg, v: DVec3) -> f64 {
    let l = s.mid.cross(v);
    let n = l.truncate().length();
    if n < 1e-12 {
        return 0.0; // the point is the midpoint itself
    }
    let c = (l.truncate().dot(s.line.truncate()) / n).abs().min(1.0);
    c.acos()
}

fn soft(res: f64, thr: f64) -> f64 {
    if res >= thr {
        0.0
    } else {
        let t = res / thr;
        1.0 - t * t
    }
}

/// Least-squares common point of the inliers' lines (length-weighted).
fn refit(segs: &[NSeg], inliers: &[usize]) -> Option<DVec3> {
    if inliers.len() < 2 {
        return None;
    }
    let mut m = [[0.0f64; 3]; 3];
    for &i in inliers {
        let l = segs[i].line;
        let w = segs[i].len;
        let la = l.to_array();
        for r in 0..3 {
            for c in 0..3 {
                m[r][c] += w * la[r] * la[c];
            }
        }
    }
    let (_, vecs) = symmetric_eigen3(m);
    Some(vecs[0])
}

fn vp_direction(v: DVec3, scale: f64, f: f64) -> DVec3 {
    DVec3::new(v.x * scale / f, v.y * scale / f, v.z).normalize_or_zero()
}

fn fov_focal(fov_deg: f32, h: u32) -> f64 {
    0.5 * h as f64 / (0.5 * fov_deg as f64).to_radians().tan()
}

/// Sum of the weaker support over near-orthogonal pairs under focal `f` (Gaussian, 3 degrees).
fn orthogonality_score(vps: &[(DVec3, f64)], scale: f64, f: f64) -> f64 {
    let dirs: Vec<DVec3> = vps.iter().map(|(v, _)| vp_direction(*v, scale, f)).collect();
    let sigma = 3f64.to_radians();
    let mut s = 0.0;
    for i in 0..dirs.len() {
        for j in i + 1..dirs.len() {
            let dev = dirs[i].dot(dirs[j]).abs().min(1.0).asin();
            s += vps[i].1.min(vps[j].1) * (-(dev * dev) / (2.0 * sigma * sigma)).exp();
        }
    }
    s
}

/// The focal length that makes the most support orthogonal: `(f, score, weaker support)`.
fn best_focal(vps: &[(DVec3, f64)], scale: f64, f_range: (f64, f64)) -> Option<(f64, f64)> {
    let mut cands = Vec::new();
    for i in 0..vps.len() {
        for j in i + 1..vps.len() {
            let (a, b) = (vps[i].0, vps[j].0);
            if a.z.abs() < 1e-9 || b.z.abs() < 1e-9 {
                continue;
            }
            let (pa, pb) = (a.truncate() / a.z * scale, b.truncate() / b.z * scale);
            let f2 = -pa.dot(pb);
            if f2 > 0.0 {
                let f = f2.sqrt();
                if f >= f_range.0 && f <= f_range.1 {
                    cands.push(f);
                }
            }
        }
    }
    let mut best: Option<(f64, f64)> = None;
    for f in cands {
        // Refine each candidate on a fine log grid of +-10 %.
        for k in -20..=20 {
            let ff = f * (1.0 + 0.005 * k as f64);
            if ff < f_range.0 || ff > f_range.1 {
                continue;
            }
            let s = orthogonality_score(vps, scale, ff);
            if best.is_none_or(|(_, bs)| s > bs) {
                best = Some((ff, s));
            }
        }
    }
    best
}

/// Gravity under focal length `f` (module docs, step 4): up, its confidence, the vertical
/// vanishing point and the horizontal ones.
fn solve_gravity(
    vp_h: &[DVec3],
    weighted: &[(DVec3, f64)],
    scale_d: f64,
    f: f64,
    diag: f32,
    config: &CameraEstimateConfig,
) -> (Option<[f32; 3]>, f32, Option<usize>, Vec<usize>) {
    let dirs: Vec<DVec3> = vp_h.iter().map(|v| vp_direction(*v, scale_d, f)).collect();
    let prior_up = up_from_pitch_roll(config.pitch_prior_deg, 0.0).as_dvec3();
    let orient = |g: DVec3| if g.dot(prior_up) < 0.0 { -g } else { g };
    // Each direction as the vertical, and as a horizontal one (the prior's up made
    // perpendicular to it), and the prior itself.
    let mut cands: Vec<DVec3> = dirs.iter().map(|d| orient(*d)).collect();
    cands.extend(dirs.iter().map(|d| (prior_up - d * prior_up.dot(*d)).normalize_or_zero()));
    cands.push(prior_up);
    for i in 0..dirs.len() {
        for j in i + 1..dirs.len() {
            if dirs[i].dot(dirs[j]).abs() < 10f64.to_radians().sin() {
                cands.push(orient(dirs[i].cross(dirs[j]).normalize_or_zero()));
            }
        }
    }
    let sig = 2.5f64.to_radians();
    let explain = |g: DVec3| -> (f64, Vec<(usize, bool)>) {
        let mut s = 0.0;
        let mut which = Vec::new();
        for (k, d) in dirs.iter().enumerate() {
            let c = d.dot(g).abs().min(1.0);
            let par = c.acos(); // 0 when parallel
            let perp = c.asin(); // 0 when perpendicular
            let kp = (-(par * par) / (2.0 * sig * sig)).exp();
            let kh = (-(perp * perp) / (2.0 * sig * sig)).exp();
            s += weighted[k].1 * kp.max(kh);
            if kp > 0.3 || kh > 0.3 {
                which.push((k, kp > kh));
            }
        }
        (s, which)
    };
    let prior = |g: DVec3| -> f64 {
        let (p, r) = pitch_roll_deg(g.as_vec3());
        let (lo, hi) = config.pitch_flat_deg;
        let dp = if p < lo {
            (lo - p) / config.pitch_sigma_up_deg
        } else if p > hi {
            (p - hi) / config.pitch_sigma_down_deg
        } else {
            0.0
        };
        let dr = r / config.roll_sigma_deg;
        (-0.5 * (dp * dp + dr * dr) as f64).exp()
    };
    let mut scored: Vec<(DVec3, f64, f64)> = cands
        .iter()
        .filter(|g| g.length() > 0.5)
        .map(|&g| {
            let s = explain(g).0;
            (g, s * prior(g), s)
        })
        .filter(|c| c.2 > 1e-9)
        .collect();
    scored.sort_by(|a, b| b.1.total_cmp(&a.1));
    let (mut up_in_camera, mut gravity_confidence, mut vertical, mut horizontal) = (None, 0.0f32, None, Vec::new());
    if let Some(&(g0, s0, support)) = scored.first() {
        let (_, which) = explain(g0);
        // Least squares: perpendicular to the horizontal directions, along the vertical one.
        let mut m = [[0.0f64; 3]; 3];
        for &(k, par) in &which {
            let d = dirs[k].to_array();
            let w = weighted[k].1;
            for r in 0..3 {
                for c in 0..3 {
                    let id = if r == c { 1.0 } else { 0.0 };
                    m[r][c] += w * if par { id - d[r] * d[c] } else { d[r] * d[c] };
                }
            }
        }
        let (vals, vecs) = symmetric_eigen3(m);
        // With one horizontal direction alone the fit is not determined: keep the candidate.
        let g = if vals[1] > 1e-6 * vals[2].max(1e-12) && which.len() >= 2 { orient(vecs[0]) } else { g0 };
        let g = if g.dot(g0) > 5f64.to_radians().cos() { g } else { g0 };
        let second = scored.iter().find(|c| c.0.dot(g0).abs() < 10f64.to_radians().cos()).map_or(0.0, |c| c.1);
        let margin = 1.0 - second / s0.max(1e-12);
        let support_term = (support / (0.5 * diag as f64)).min(1.0);
        // One direction fixes only one of gravity's two degrees of freedom.
        let dof_term = if which.len() >= 2 { 1.0 } else { 0.5 };
        gravity_confidence = (margin * support_term * dof_term) as f32;
        up_in_camera = Some(g.as_vec3().to_array());
        for &(k, par) in &which {
            if par {
                vertical = Some(k);
            } else {
                horizontal.push(k);
            }
        }
    }
    (up_in_camera, gravity_confidence, vertical, horizontal)
}

/// Estimates focal length, gravity and the horizon from the photo's lines (module docs).
/// `known_focal_px` (EXIF or the user's) skips the focal estimate; the principal point is
/// the image centre.
pub fn estimate_camera(
    image: &Rgba8Image,
    known_focal_px: Option<f32>,
    config: &CameraEstimateConfig,
) -> CameraEstimate {
    let segments = detect_segments(image, &config.lines);
    estimate_from_segments(segments, image.width, image.height, known_focal_px, config)
}

/// [`estimate_camera`] on segments already detected.
pub fn estimate_from_segments(
    all: Vec<LineSegment>,
    width: u32,
    height: u32,
    known_focal_px: Option<f32>,
    config: &CameraEstimateConfig,
) -> CameraEstimate {
    let diag = ((width as f32).powi(2) + (height as f32).powi(2)).sqrt();
    let centre = Vec2::new(0.5 * width as f32, 0.5 * height as f32);
    let scale = 0.5 * diag;
    let min_len = config.min_segment_frac * diag;
    let segments: Vec<LineSegment> = all.into_iter().filter(|s| s.length() >= min_len).take(600).collect();
    let segs: Vec<NSeg> = segments.iter().map(|s| nseg(s, centre, scale)).collect();
    let thr = (config.inlier_angle_deg as f64).to_radians();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
    let mut free: Vec<bool> = vec![true; segs.len()];
    let mut vps: Vec<VanishingPoint> = Vec::new();
    let mut vp_h: Vec<DVec3> = Vec::new();
    for _ in 0..config.max_vanishing_points {
        let idx: Vec<usize> = (0..segs.len()).filter(|&i| free[i]).collect();
        if idx.len() < config.min_inliers.max(2) {
            break;
        }
        // Length-weighted sampling of pairs.
        let cum: Vec<f64> = idx
            .iter()
            .scan(0.0, |acc, &i| {
                *acc += segs[i].len;
                Some(*acc)
            })
            .collect();
        let total = cum.last().copied().unwrap_or(0.0);
        let pick = |r: u64| -> usize {
            let t = (r as f64 / u64::MAX as f64) * total;
            idx[cum.partition_point(|&c| c < t).min(idx.len() - 1)]
        };
        let score_of = |v: DVec3| -> f64 { idx.iter().map(|&i| segs[i].len * soft(residual(&segs[i], v), thr)).sum() };
        let mut best: Option<(DVec3, f64)> = None;
        for _ in 0..config.ransac_iterations {
            let (a, b) = (pick(rng.next_u64()), pick(rng.next_u64()));
            if a == b {
                continue;
            }
            let v = segs[a].line.cross(segs[b].line);
            if v.length() < 1e-9 {
                continue;
            }
            let v = v.normalize();
            let s = score_of(v);
            if best.is_none_or(|(_, bs)| s > bs) {
                best = Some((v, s));
            }
        }
        let Some((mut v, _)) = best else { break };
        // Refit twice on the inliers.
        for _ in 0..2 {
            let inl: Vec<usize> = idx.iter().copied().filter(|&i| residual(&segs[i], v) < thr).collect();
            if let Some(r) = refit(&segs, &inl) {
                v = r;
            }
        }
        let inliers: Vec<usize> = idx.iter().copied().filter(|&i| residual(&segs[i], v) < thr).collect();
        if inliers.len() < config.min_inliers {
            break;
        }
        for &i in &inliers {
            free[i] = false;
        }
        let support_px = inliers.iter().map(|&i| segs[i].len).sum::<f64>() as f32;
        let hom = [
            (v.x * scale as f64 + centre.x as f64 * v.z) as f32,
            (v.y * scale as f64 + centre.y as f64 * v.z) as f32,
            v.z as f32,
        ];
        let n = (hom[0].powi(2) + hom[1].powi(2) + hom[2].powi(2)).sqrt().max(1e-12);
        vps.push(VanishingPoint { homogeneous: [hom[0] / n, hom[1] / n, hom[2] / n], inliers, support_px });
        vp_h.push(v);
    }

    let scale_d = scale as f64;
    let f_range = (fov_focal(config.max_fov_y_deg, height), fov_focal(config.min_fov_y_deg, height));
    let weighted: Vec<(DVec3, f64)> = vp_h.iter().zip(&vps).map(|(v, p)| (*v, p.support_px as f64)).collect();
    let (focal_px, focal_confidence) = match known_focal_px {
        Some(f) => (Some(f), 1.0),
        None => match best_focal(&weighted, scale_d, f_range) {
            None => (None, 0.0),
            Some((f, _)) => {
                // The near-orthogonal pairs that hold it up.
                let dirs: Vec<DVec3> = vp_h.iter().map(|v| vp_direction(*v, scale_d, f)).collect();
                let mut pairs: Vec<(usize, usize, f64)> = Vec::new();
                for i in 0..dirs.len() {
                    for j in i + 1..dirs.len() {
                        if dirs[i].dot(dirs[j]).abs() < 5f64.to_radians().sin() {
                            pairs.push((i, j, weighted[i].1.min(weighted[j].1)));
                        }
                    }
                }
                // Model selection: the focal length again from half of each point's inliers.
                let half = |parity: usize| -> Option<f64> {
                    let hv: Vec<(DVec3, f64)> = vps
                        .iter()
                        .zip(&vp_h)
                        .map(|(p, v)| {
                            let sub: Vec<usize> = p.inliers.iter().copied().skip(parity).step_by(2).collect();
                            (refit(&segs, &sub).unwrap_or(*v), p.support_px as f64 * 0.5)
                        })
                        .collect();
                    best_focal(&hv, scale_d, f_range).map(|(ff, _)| ff)
                };
                let split = match (half(0), half(1)) {
                    (Some(a), Some(b)) => ((a - f).abs().max((b - f).abs())) / f,
                    _ => 1.0,
                };
                // Conditioning: the pair's focal length when each inlier line is turned about its
                // midpoint by its point's residual spread (a parametric bootstrap). Two points near
                // infinity, or one at infinity, leave the focal length undetermined: it scatters.
                let conditioning = |i: usize, j: usize| -> f64 {
                    {
                        let sigma = |k: usize| -> f64 {
                            let r: Vec<f64> = vps[k].inliers.iter().map(|&s| residual(&segs[s], vp_h[k])).collect();
                            (r.iter().map(|x| x * x).sum::<f64>() / r.len().max(1) as f64)
                                .sqrt()
                                .max(0.1f64.to_radians())
                        };
                        let (si, sj) = (sigma(i), sigma(j));
                        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed ^ 0x5eed);
                        let mut gauss = || {
                            let u1 = (rng.next_u64() as f64 + 1.0) / (u64::MAX as f64 + 2.0);
                            let u2 = rng.next_u64() as f64 / u64::MAX as f64;
                            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
                        };
                        let mut errs = Vec::new();
                        for _ in 0..24 {
                            let mut pts = [DVec3::ZERO; 2];
                            for (slot, (k, s)) in [(i, si), (j, sj)].into_iter().enumerate() {
                                let mut m = [[0.0f64; 3]; 3];
                                for &q in &vps[k].inliers {
                                    let a = gauss() * s;
                                    let (sa, ca) = a.sin_cos();
                                    let n = segs[q].line.truncate();
                                    let n = glam::DVec2::new(ca * n.x - sa * n.y, sa * n.x + ca * n.y);
                                    let mid = segs[q].mid.truncate();
                                    let l = n.extend(-n.dot(mid)).to_array();
                                    for r in 0..3 {
                                        for c in 0..3 {
                                            m[r][c] += segs[q].len * l[r] * l[c];
                                        }
                                    }
                                }
                                pts[slot] = symmetric_eigen3(m).1[0];
                            }
                            let (a, b) = (pts[0], pts[1]);
                            let err = if a.z.abs() < 1e-9 || b.z.abs() < 1e-9 {
                                1.0
                            } else {
                                let f2 = -(a.truncate() / a.z * scale_d).dot(b.truncate() / b.z * scale_d);
                                if f2 > 0.0 {
                                    (f2.sqrt() / f - 1.0).abs().min(1.0)
                                } else {
                                    1.0
                                }
                            };
                            errs.push(err);
                        }
                        errs.sort_by(|a, b| a.total_cmp(b));
                        errs[errs.len() / 2]
                    }
                };
                // The best-conditioned pair with support decides.
                let stability = |spread: f64| (-(spread * spread) / (2.0 * 0.1 * 0.1)).exp();
                // Corroboration: a gravity under `f` that explains both points of a pair as
                // vertical / horizontal directions; else `f` may rest on two directions that only
                // look orthogonal under it.
                let (_, g_conf, g_vert, g_hor) = solve_gravity(&vp_h, &weighted, scale_d, f, diag, config);
                let explained = |k: usize| g_vert == Some(k) || g_hor.contains(&k);
                let pairs: Vec<(usize, usize, f64)> =
                    pairs.into_iter().filter(|&(i, j, _)| explained(i) && explained(j)).collect();
                let best_pair = pairs
                    .iter()
                    .map(|&(i, j, w)| (w / (0.5 * diag as f64)).min(1.0) * stability(conditioning(i, j)))
                    .fold(0.0f64, f64::max);
                let corroboration = (g_conf as f64 / 0.2).min(1.0);
                let (support_term, stability) = (best_pair * corroboration, stability(split));
                (Some(f as f32), (support_term * stability) as f32)
            }
        },
    };
    let focal_used = match focal_px {
        Some(f) if known_focal_px.is_some() || focal_confidence >= config.min_focal_confidence => f as f64,
        _ => fov_focal(crate::geom::camera::DEFAULT_FOV_Y_DEG, height),
    };

    let (up_in_camera, gravity_confidence, vertical, horizontal) =
        solve_gravity(&vp_h, &weighted, scale_d, focal_used, diag, config);
    let (pitch_down_deg, roll_deg, horizon) = match up_in_camera {
        Some(u) => {
            let u = Vec3::from(u);
            let (p, r) = pitch_roll_deg(u);
            // Points whose rays are perpendicular to up: x^T K^-T up = 0.
            let f = focal_used as f32;
            let (cx, cy) = (centre.x, centre.y);
            let l = [u.x / f, u.y / f, u.z - (u.x * cx + u.y * cy) / f];
            (Some(p), Some(r), Some(l))
        }
        None => (None, None, None),
    };
    CameraEstimate {
        width,
        height,
        segments,
        vanishing_points: vps,
        focal_px,
        focal_confidence,
        focal_used_px: focal_used as f32,
        up_in_camera,
        gravity_confidence,
        vertical,
        horizontal,
        pitch_down_deg,
        roll_deg,
        horizon,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::geom::camera::PinholeCamera;

    /// Segments of a synthetic Manhattan scene (a room's floor grid and box edges) seen by
    /// `cam` pitched and rolled.
    fn manhattan_segments(cam: &PinholeCamera, up: Vec3) -> Vec<LineSegment> {
        // World axes in the camera frame: up, and two horizontals.
        let fwd0 = Vec3::Z - up * up.dot(Vec3::Z);
        let h1 = fwd0.normalize();
        let h2 = up.cross(h1).normalize();
        let (h1, h2) = ((h1 + h2).normalize(), (h1 - h2).normalize()); // 45 deg yaw
        let ground = -1.2 * up; // the floor 1.2 m below the camera
        let mut segs = Vec::new();
        let mut push = |a: Vec3, b: Vec3| {
            if let (Some(p), Some(q)) = (cam.project(a), cam.project(b)) {
                if cam.contains(p) && cam.contains(q) && p.distance(q) > 30.0 {
                    segs.push(LineSegment { p0: p, p1: q, width: 1.0, significance: 10.0 });
                }
            }
        };
        let origin = ground + 3.0 * Vec3::Z;
        for k in -4..=4 {
            let o = origin + h2 * (0.4 * k as f32);
            push(o - h1 * 0.8, o + h1 * 0.8);
            let o = origin + h1 * (0.4 * k as f32);
            push(o - h2 * 0.8, o + h2 * 0.8);
        }
        for k in -3..=3 {
            let o = origin + h1 * (0.35 * k as f32) + h2 * 0.3;
            push(o, o + up * 0.9);
            let o = origin + h2 * (0.35 * k as f32) - h1 * 0.3;
            push(o, o + up * 0.7);
        }
        segs
    }

    #[test]
    fn recovers_focal_and_gravity_of_a_manhattan_scene() {
        for (fov, pitch, roll) in [(50.0f32, 35.0f32, 4.0f32), (70.0, 15.0, -6.0), (40.0, 50.0, 0.0)] {
            let cam = PinholeCamera::from_fov_y(fov.to_radians(), 640, 480);
            let up = up_from_pitch_roll(pitch, roll);
            let (p, r) = pitch_roll_deg(up);
            assert!((p - pitch).abs() < 1e-3 && (r - roll).abs() < 1e-3);
            let segs = manhattan_segments(&cam, up);
            assert!(segs.len() > 20, "{} segments", segs.len());
            let est = estimate_from_segments(segs, 640, 480, None, &CameraEstimateConfig::default());
            let f = est.focal_px.unwrap();
            assert!((f / cam.fy - 1.0).abs() < 0.03, "fov {fov}: focal {f} vs {}", cam.fy);
            assert!(est.focal_confidence > 0.5, "{}", est.focal_confidence);
            let g = Vec3::from(est.up_in_camera.unwrap());
            let err = g.angle_between(up).to_degrees();
            assert!(err < 1.0, "fov {fov} pitch {pitch}: gravity off by {err} deg");
            assert!(est.gravity_confidence > 0.5, "{}", est.gravity_confidence);
            // The horizon passes through the horizontal vanishing points.
            let [a, b, c] = est.horizon.unwrap();
            for &k in &est.horizontal {
                if let Some(v) = est.vanishing_points[k].pixel() {
                    let d = (a * v.x + b * v.y + c).abs() / (a * a + b * b).sqrt();
                    assert!(d < 0.02 * v.length().max(800.0), "horizon misses a vanishing point by {d} px");
                }
            }
        }
    }

    #[test]
    fn no_lines_no_estimate() {
        let est = estimate_from_segments(Vec::new(), 640, 480, None, &CameraEstimateConfig::default());
        assert!(est.focal_px.is_none() && est.up_in_camera.is_none());
        assert_eq!(est.focal_confidence, 0.0);
        assert!(est.confident_up(&CameraEstimateConfig::default()).is_none());
        // A known focal length is kept.
        let est = estimate_from_segments(Vec::new(), 640, 480, Some(500.0), &CameraEstimateConfig::default());
        assert_eq!(est.focal_px, Some(500.0));
        assert_eq!(est.focal_used_px, 500.0);
    }
}
