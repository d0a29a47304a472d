//! Synthetic RGB-D tabletop frames with exact ground truth, for measuring the layout (issue 19).
//!
//! A frame is a few known object models resting on a table plane, seen by a pinhole camera from
//! a random height and azimuth, rendered into a depth map and an instance label image, then
//! degraded the way a consumer RGB-D sensor degrades it:
//!
//! - **Axial noise** `sigma(z) = 1.2 mm + 1.9 mm/m^2 * (z - 0.4 m)^2` (Nguyen, Izadi and Lovell,
//!   "Modeling Kinect Sensor Noise", 3DIMPVT 2012), Gaussian, per pixel;
//! - **quantisation** of the depth to `quantum_m` (1 mm);
//! - **depth edges**: on a pixel whose 4-neighbours differ in depth by more than
//!   `edge_jump_m`, a hole with probability `edge_hole_p` or a "flying" depth between the two
//!   surfaces with probability `edge_flying_p`;
//! - **random holes** with probability `hole_p`;
//! - **label boundary noise**: each label pixel next to another label flips to that label with
//!   probability `label_flip_p` (segmentation masks are not pixel-exact).
//!
//! Models come as meshes (rasterised exactly, [`crate::geom::raster`]) or as surface points (splatted
//! as camera-facing discs of radius `splat_radius_factor` x the distance to the point's 4th
//! nearest neighbour, the union then eroded by the median disc radius, so that their
//! silhouettes are the surface's and not a disc radius larger). Objects
//! are placed on a disc of the table close enough that some occlude others.

use crate::geom::camera::PinholeCamera;
use crate::geom::depth::{DepthImage, LabelImage};
use crate::geom::mesh::{bounds_of, Mesh};
use crate::geom::pointcloud::median_spacing;
use crate::geom::pose::Similarity;
use crate::geom::raster::{render_depth, RasterObject};
use glam::{Mat3, Quat, Vec3};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One object model (object frame, metres after `units_to_m`).
#[derive(Debug, Clone)]
pub struct SyntheticModel {
    pub name: String,
    /// Surface points (object frame, model units).
    pub points: Vec<Vec3>,
    /// The mesh, when the model has one (rendered exactly; points are splatted otherwise).
    pub mesh: Option<Mesh>,
    /// Metres per model unit (1 for metres, 0.001 for millimetres).
    pub units_to_m: f32,
}

/// Sensor degradation (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SensorNoise {
    pub axial_base_m: f32,
    pub axial_quadratic_m: f32,
    pub quantum_m: f32,
    pub edge_jump_m: f32,
    pub edge_hole_p: f32,
    pub edge_flying_p: f32,
    pub hole_p: f32,
    pub label_flip_p: f32,
}

impl Default for SensorNoise {
    fn default() -> Self {
        Self {
            axial_base_m: 0.0012,
            axial_quadratic_m: 0.0019,
            quantum_m: 0.001,
            edge_jump_m: 0.02,
            edge_hole_p: 0.3,
            edge_flying_p: 0.3,
            hole_p: 0.01,
            label_flip_p: 0.3,
        }
    }
}

impl SensorNoise {
    /// No degradation at all (exact depth and labels).
    pub fn none() -> Self {
        Self {
            axial_base_m: 0.0,
            axial_quadratic_m: 0.0,
            quantum_m: 0.0,
            edge_jump_m: 0.02,
            edge_hole_p: 0.0,
            edge_flying_p: 0.0,
            hole_p: 0.0,
            label_flip_p: 0.0,
        }
    }
}

/// How frames are made.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SyntheticConfig {
    pub width: u32,
    pub height: u32,
    /// Focal length in pixels (the YCB-Video camera's is about 1,067).
    pub focal_px: f32,
    /// Camera distance to the table centre (metres), uniform in this range.
    pub distance_m: [f32; 2],
    /// Camera elevation above the table (degrees), uniform in this range.
    pub elevation_deg: [f32; 2],
    /// Objects are placed on a disc of this radius around the table centre.
    pub spread_m: f32,
    pub noise: SensorNoise,
    /// Splat radius of point models in units of their median point spacing.
    pub splat_radius_factor: f32,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
            focal_px: 1066.0,
            distance_m: [0.7, 1.0],
            elevation_deg: [30.0, 55.0],
            spread_m: 0.065,
            noise: SensorNoise::default(),
            splat_radius_factor: 0.8,
        }
    }
}

/// A rendered frame and its truth.
#[derive(Debug, Clone)]
pub struct SyntheticFrame {
    pub camera: PinholeCamera,
    pub depth: DepthImage,
    /// Label `i + 1` is `objects[i]`; 0 is the table and the empty background.
    pub labels: LabelImage,
    /// `camera_from_object` of each model (object units to camera metres).
    pub ground_truth: Vec<Similarity>,
    /// Visible pixels of each object before label noise.
    pub visible_pixels: Vec<usize>,
}

fn uniform(rng: &mut ChaCha8Rng) -> f32 {
    (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32
}

fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    let u1 = uniform(rng).max(1e-7);
    let u2 = uniform(rng);
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// The 6 axis-aligned "lying" orientations: which model axis points up.
fn resting_rotation(k: u32) -> Quat {
    use std::f32::consts::FRAC_PI_2;
    match k % 6 {
        0 => Quat::IDENTITY,
        1 => Quat::from_rotation_x(std::f32::consts::PI),
        2 => Quat::from_rotation_x(FRAC_PI_2),
        3 => Quat::from_rotation_x(-FRAC_PI_2),
        4 => Quat::from_rotation_z(FRAC_PI_2),
        _ => Quat::from_rotation_z(-FRAC_PI_2),
    }
}

/// Renders one frame of `models` (each used once) with the given seed.
///
/// # Panics
/// Never on valid models; models without points are skipped.
pub fn render_frame(models: &[SyntheticModel], config: &SyntheticConfig, seed: u64) -> SyntheticFrame {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5359_4e54);
    let (w, h) = (config.width, config.height);
    let camera =
        PinholeCamera::new(config.focal_px, config.focal_px, (w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0, w, h);
    // World: table z = 0, up +Z. Objects on a disc, spread in angle so that they do not stack.
    let n = models.len().max(1);
    let phase = uniform(&mut rng) * std::f32::consts::TAU;
    let mut world_from_object = Vec::with_capacity(models.len());
    for (i, m) in models.iter().enumerate() {
        let rest = resting_rotation(rng.next_u32());
        let yaw = Quat::from_rotation_z(uniform(&mut rng) * std::f32::consts::TAU);
        let rot = yaw * rest;
        let pts: Vec<Vec3> = m.points.iter().map(|&p| rot * (p * m.units_to_m)).collect();
        let (lo, hi) = bounds_of(&pts).unwrap_or((Vec3::ZERO, Vec3::ZERO));
        let centre = 0.5 * (lo + hi);
        let angle = phase + std::f32::consts::TAU * i as f32 / n as f32;
        let r = if n == 1 { 0.0 } else { config.spread_m * (0.6 + 0.4 * uniform(&mut rng)) };
        let at = Vec3::new(r * angle.cos(), r * angle.sin(), 0.0);
        // Rest on the table: lowest point at z = 0.
        let t = at - Vec3::new(centre.x, centre.y, lo.z);
        world_from_object.push(Similarity::new(rot, t, m.units_to_m));
    }
    // Camera looking at the table centre from an elevation and azimuth.
    let d = config.distance_m[0] + (config.distance_m[1] - config.distance_m[0]) * uniform(&mut rng);
    let el = (config.elevation_deg[0] + (config.elevation_deg[1] - config.elevation_deg[0]) * uniform(&mut rng))
        .to_radians();
    let az = uniform(&mut rng) * std::f32::consts::TAU;
    let target = Vec3::new(0.0, 0.0, 0.04);
    let eye = target + d * Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
    let forward = (target - eye).normalize();
    let right = forward.cross(Vec3::Z).normalize();
    let down = forward.cross(right);
    // OpenCV camera: x right, y down, z forward; rows of camera_from_world are the axes.
    let r_cw = Mat3::from_cols(right, down, forward).transpose();
    let q_cw = Quat::from_mat3(&r_cw);
    let camera_from_world = Similarity::new(q_cw, -(r_cw * eye), 1.0);
    let ground_truth: Vec<Similarity> = world_from_object.iter().map(|wo| camera_from_world.compose(wo)).collect();

    // Table: a large quad under everything (label 0).
    let table = table_grid(1.5, 60);
    let table_pose = camera_from_world;
    let mut raster: Vec<RasterObject<'_>> =
        vec![RasterObject { mesh: &table, camera_from_object: table_pose, label: 0 }];
    for (i, m) in models.iter().enumerate() {
        if let Some(mesh) = &m.mesh {
            raster.push(RasterObject { mesh, camera_from_object: ground_truth[i], label: i as u32 + 1 });
        }
    }
    let out = render_depth(&camera, &raster);
    let (mut depth, mut labels) = (out.depth, out.labels);
    for (i, m) in models.iter().enumerate() {
        if m.mesh.is_none() && !m.points.is_empty() {
            splat_points(
                &camera,
                &m.points,
                &ground_truth[i],
                config.splat_radius_factor,
                i as u32 + 1,
                &mut depth,
                &mut labels,
            );
        }
    }
    let visible_pixels =
        (0..models.len()).map(|i| labels.labels.iter().filter(|&&l| l == i as u32 + 1).count()).collect();
    degrade(&mut depth, &mut labels, &camera, &config.noise, &mut rng);
    SyntheticFrame { camera, depth, labels, ground_truth, visible_pixels }
}

/// A square of half-size `half` on z = 0, `n x n` quads (fine enough that the quads behind the
/// camera, which the rasteriser skips, do not take visible parts with them).
fn table_grid(half: f32, n: u32) -> Mesh {
    let mut positions = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            let (x, y) = (-half + 2.0 * half * i as f32 / n as f32, -half + 2.0 * half * j as f32 / n as f32);
            positions.push(Vec3::new(x, y, 0.0));
        }
    }
    let mut indices = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let a = j * (n + 1) + i;
            indices.extend_from_slice(&[a, a + 1, a + n + 2, a, a + n + 2, a + n + 1]);
        }
    }
    Mesh { positions, indices, ..Mesh::default() }
}

/// Splats posed points as camera-facing discs into the depth and label images (z-tested). The
/// union of the discs is eroded by the median disc radius (a morphological closing of the
/// projected points), so the silhouette is the surface's, not a disc radius larger (which made
/// point models' frames report objects ~5 % too large against their ground truth).
fn splat_points(
    camera: &PinholeCamera,
    points: &[Vec3],
    pose: &Similarity,
    radius_factor: f32,
    label: u32,
    depth: &mut DepthImage,
    labels: &mut LabelImage,
) {
    // Per-point radius: the distance to the 4th nearest neighbour (point models are not sampled
    // uniformly; a global spacing leaves holes where they are sparse).
    let fallback = median_spacing(points).unwrap_or(0.0);
    let tree = crate::geom::nn::KdTree3::new(points).ok();
    let (w, h) = (i64::from(camera.width), i64::from(camera.height));
    // The object's own nearest depth per pixel (0 = not covered).
    let mut own = vec![0.0f32; (w * h) as usize];
    let mut radii = Vec::with_capacity(points.len());
    for &p in points {
        let local =
            tree.as_ref().and_then(|t| t.nearest_k(p, 5).last().map(|n| n.distance_sq.sqrt())).unwrap_or(fallback);
        let radius = radius_factor * local * pose.scale;
        let q = pose.transform_point(p);
        if q.z <= 1e-3 {
            continue;
        }
        let (u, v) = (camera.fx * q.x / q.z + camera.cx, camera.fy * q.y / q.z + camera.cy);
        let r_px = camera.fx * radius / q.z;
        radii.push(r_px);
        let (x0, x1) = ((u - r_px).ceil() as i64, (u + r_px).floor() as i64);
        let (y0, y1) = ((v - r_px).ceil() as i64, (v + r_px).floor() as i64);
        for y in y0.max(0)..=y1.min(h - 1) {
            for x in x0.max(0)..=x1.min(w - 1) {
                let (dx, dy) = (x as f32 - u, y as f32 - v);
                if dx * dx + dy * dy > r_px * r_px {
                    continue;
                }
                let i = (y * w + x) as usize;
                if own[i] <= 0.0 || q.z < own[i] {
                    own[i] = q.z;
                }
            }
        }
    }
    if radii.is_empty() {
        return;
    }
    radii.sort_by(f32::total_cmp);
    let r_e = radii[radii.len() / 2];
    let r_i = r_e.floor() as i64;
    // Disc offsets of the erosion (pixels strictly inside radius r_e).
    let offsets: Vec<(i64, i64)> = (-r_i..=r_i)
        .flat_map(|dy| (-r_i..=r_i).map(move |dx| (dx, dy)))
        .filter(|&(dx, dy)| ((dx * dx + dy * dy) as f32) < r_e * r_e)
        .collect();
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let z = own[i];
            if z <= 0.0 {
                continue;
            }
            let inside = offsets.iter().all(|&(dx, dy)| {
                let (xx, yy) = (x + dx, y + dy);
                xx < 0 || yy < 0 || xx >= w || yy >= h || own[(yy * w + xx) as usize] > 0.0
            });
            let cur = depth.depth_m[i];
            if inside && (cur <= 0.0 || z < cur) {
                depth.depth_m[i] = z;
                labels.labels[i] = label;
            }
        }
    }
}

/// Applies [`SensorNoise`].
fn degrade(
    depth: &mut DepthImage,
    labels: &mut LabelImage,
    camera: &PinholeCamera,
    noise: &SensorNoise,
    rng: &mut ChaCha8Rng,
) {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let clean = depth.depth_m.clone();
    let clean_labels = labels.labels.clone();
    let neighbours = |i: usize| -> [Option<usize>; 4] {
        let (x, y) = (i % w, i / w);
        [(x > 0).then(|| i - 1), (x + 1 < w).then(|| i + 1), (y > 0).then(|| i - w), (y + 1 < h).then(|| i + w)]
    };
    for i in 0..w * h {
        let z = clean[i];
        if z <= 0.0 {
            continue;
        }
        let mut far: Option<f32> = None;
        for j in neighbours(i).into_iter().flatten() {
            let zj = clean[j];
            if zj > 0.0 && (zj - z).abs() > noise.edge_jump_m {
                far = Some(far.map_or(zj, |f: f32| f.max(zj)));
            }
        }
        let mut out = z;
        if let Some(other) = far {
            let r = uniform(rng);
            if r < noise.edge_hole_p {
                out = 0.0;
            } else if r < noise.edge_hole_p + noise.edge_flying_p {
                out = z + (other - z) * uniform(rng);
            }
        }
        if out > 0.0 && uniform(rng) < noise.hole_p {
            out = 0.0;
        }
        if out > 0.0 {
            let sigma = noise.axial_base_m + noise.axial_quadratic_m * (out - 0.4).powi(2);
            out += sigma * gaussian(rng);
            if noise.quantum_m > 0.0 {
                out = (out / noise.quantum_m).round() * noise.quantum_m;
            }
        }
        depth.depth_m[i] = out.max(0.0);
        if noise.label_flip_p > 0.0 {
            let other = neighbours(i).into_iter().flatten().map(|j| clean_labels[j]).find(|&l| l != clean_labels[i]);
            if let Some(l) = other {
                if uniform(rng) < noise.label_flip_p {
                    labels.labels[i] = l;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::sampling::sample_surface;

    #[test]
    fn exact_frame_back_projects_onto_the_models() {
        let mesh = Mesh::cuboid(Vec3::new(0.04, 0.03, 0.02));
        let points = sample_surface(&mesh, 2000, 1).unwrap().points;
        let models = vec![
            SyntheticModel { name: "box".into(), points: points.clone(), mesh: Some(mesh.clone()), units_to_m: 1.0 },
            SyntheticModel { name: "splat".into(), points, mesh: None, units_to_m: 1.0 },
        ];
        let cfg = SyntheticConfig { noise: SensorNoise::none(), ..SyntheticConfig::default() };
        let f = render_frame(&models, &cfg, 3);
        assert_eq!(f.ground_truth.len(), 2);
        for (i, gt) in f.ground_truth.iter().enumerate() {
            assert!(f.visible_pixels[i] > 500, "object {i}: {} px", f.visible_pixels[i]);
            // Every labelled pixel lies on the posed box (within the splat's flatness).
            let inv = gt.inverse();
            let mut worst = 0.0f32;
            for (k, &l) in f.labels.labels.iter().enumerate() {
                if l == i as u32 + 1 {
                    let (x, y) = ((k % 640) as f32, (k / 640) as f32);
                    let p = inv.transform_point(f.camera.unproject(glam::Vec2::new(x, y), f.depth.depth_m[k]));
                    let outside = (p.abs() - Vec3::new(0.04, 0.03, 0.02)).max(Vec3::ZERO).length();
                    let inside = (Vec3::new(0.04, 0.03, 0.02) - p.abs()).min_element().max(0.0);
                    worst = worst.max(outside.max(inside));
                }
            }
            // Splats are flat discs: at the box's edges they stick out by up to their radius.
            assert!(worst < if i == 0 { 1e-4 } else { 6e-3 }, "object {i}: {worst} m off the surface");
        }
    }

    #[test]
    fn noise_is_seeded_and_adds_holes() {
        let mesh = Mesh::cuboid(Vec3::new(0.05, 0.05, 0.05));
        let points = sample_surface(&mesh, 500, 1).unwrap().points;
        let models = vec![SyntheticModel { name: "box".into(), points, mesh: Some(mesh), units_to_m: 1.0 }];
        let cfg = SyntheticConfig::default();
        let a = render_frame(&models, &cfg, 7);
        let b = render_frame(&models, &cfg, 7);
        assert_eq!(a.depth, b.depth);
        let holes = a.depth.depth_m.iter().filter(|&&d| d <= 0.0).count();
        assert!(holes > 0);
    }
}
