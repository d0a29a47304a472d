//! Camera intrinsics helpers and a geometric depth prior for photos that come without depth:
//! the embedded default of the depth/pointmap role (the paper estimates a pointmap with DUSt3R,
//! Sec. 3.1; the documented geometric prior used when no depth model is installed).
//!
//! The prior's assumptions (all in [`DepthPriorConfig`]):
//! - the camera is a pinhole with an assumed vertical field of view unless intrinsics are known
//!   (EXIF 35 mm-equivalent focal length: [`intrinsics_from_35mm`]);
//! - the objects stand on one support plane (floor or table) below the camera, at an assumed
//!   camera height, seen with an assumed downward pitch and no roll. The horizon row follows
//!   from the pitch; when some object's lowest pixels would then lie above the horizon or
//!   farther than [`DepthPriorConfig::max_contact_ground_distance_m`], the pitch is increased
//!   until the highest contact lies at that distance (the pitch is estimated from the lowest
//!   mask pixels);
//! - each instance touches the support at its lowest mask pixels (the contact points); its depth
//!   is the ray-plane intersection there (an instance whose contact pixels have another
//!   instance just below them stands on that one instead, at its depth: [`stacked_on`]); its
//!   front is the near side of the volume its silhouette gives ([`crate::scene::shapes`]: a
//!   solid of revolution, an inflated shape, or a box standing on the support), its axis as far
//!   behind the contact depth as the base is deep (with shapes off: a fronto-parallel surface at
//!   that depth whose silhouette edges recede, [`DepthPriorConfig::roundness`]), never beyond
//!   the support plane;
//! - background: the support plane below the horizon, a fronto-parallel far wall elsewhere (and
//!   wherever the plane would be farther than the wall).
//!
//! The depth is metric only up to the assumed camera height: scaling the height scales the scene.

use crate::geom::camera::PinholeCamera;
use crate::geom::image2d::{GrayF32Image, Mask};
use crate::geom::plane::Plane;
use glam::{Vec2, Vec3};

/// Diagonal of a 36 x 24 mm full frame (mm): the reference of 35 mm-equivalent focal lengths
/// (CIPA DC-008 / EXIF `FocalLengthIn35mmFilm` is defined by the diagonal angle of view).
pub const FULL_FRAME_DIAGONAL_MM: f32 = 43.266_615;

/// Default assumed vertical field of view (degrees), defined with the cameras (the vanishing
/// point estimator falls back to it too).
pub use crate::geom::camera::DEFAULT_FOV_Y_DEG;

/// Errors of the intrinsics helpers and the depth prior.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DepthPriorError {
    #[error("image size {0}x{1} is empty")]
    EmptyImage(u32, u32),
    #[error("invalid {what}: {value}")]
    BadParameter { what: &'static str, value: f32 },
    #[error("instance mask {index} is {got:?}, the image is {expected:?}")]
    MaskSize { index: usize, got: (u32, u32), expected: (u32, u32) },
}

/// Intrinsics from an EXIF 35 mm-equivalent focal length (mm): `f_px = f_35 / 43.27 mm * diagonal
/// in pixels` (principal point at the image centre, square pixels).
///
/// # Errors
/// [`DepthPriorError`] for an empty image or a non-positive focal length.
pub fn intrinsics_from_35mm(focal_35mm_mm: f32, width: u32, height: u32) -> Result<PinholeCamera, DepthPriorError> {
    if width == 0 || height == 0 {
        return Err(DepthPriorError::EmptyImage(width, height));
    }
    if !(focal_35mm_mm.is_finite() && focal_35mm_mm > 0.0) {
        return Err(DepthPriorError::BadParameter { what: "35 mm focal length", value: focal_35mm_mm });
    }
    let diag = ((width as f32).powi(2) + (height as f32).powi(2)).sqrt();
    let f = focal_35mm_mm / FULL_FRAME_DIAGONAL_MM * diag;
    Ok(PinholeCamera::new(f, f, 0.5 * width as f32, 0.5 * height as f32, width, height))
}

/// Intrinsics from an assumed vertical field of view (degrees).
///
/// # Errors
/// [`DepthPriorError`] for an empty image or a field of view outside (0, 180) degrees.
pub fn intrinsics_from_fov(fov_y_deg: f32, width: u32, height: u32) -> Result<PinholeCamera, DepthPriorError> {
    if width == 0 || height == 0 {
        return Err(DepthPriorError::EmptyImage(width, height));
    }
    if !(fov_y_deg > 0.0 && fov_y_deg < 180.0) {
        return Err(DepthPriorError::BadParameter { what: "vertical field of view (deg)", value: fov_y_deg });
    }
    Ok(PinholeCamera::from_fov_y(fov_y_deg.to_radians(), width, height))
}

/// Intrinsics from what is known: the 35 mm-equivalent focal length when present, else the
/// assumed vertical field of view.
///
/// # Errors
/// See [`intrinsics_from_35mm`] and [`intrinsics_from_fov`].
pub fn intrinsics_or_assumed(
    focal_35mm_mm: Option<f32>,
    fov_y_deg: f32,
    width: u32,
    height: u32,
) -> Result<PinholeCamera, DepthPriorError> {
    match focal_35mm_mm {
        Some(f) => intrinsics_from_35mm(f, width, height),
        None => intrinsics_from_fov(fov_y_deg, width, height),
    }
}

/// Settings of [`depth_prior`].
#[derive(Debug, Clone, PartialEq)]
pub struct DepthPriorConfig {
    /// Camera height above the support plane (metres). 1.0 m: a photo taken while seated at, or
    /// standing over, a table; the whole scene scales with it.
    pub camera_height_m: f32,
    /// Downward pitch of the optical axis (degrees). 30 deg: a typical "objects on a table" shot.
    pub pitch_down_deg: f32,
    /// The highest contact point may lie at most this far away along the ground (metres); when
    /// the assumed pitch would put it farther (or above the horizon), the pitch is increased
    /// until it lies exactly this far: the pitch is then estimated from the lowest mask pixels.
    pub max_contact_ground_distance_m: f32,
    /// Contact points are the lowest mask pixel of every column whose lowest pixel is within this
    /// share of the box height from the mask's bottom row.
    pub contact_band: f32,
    /// The far wall sits at `max(far_wall_min_m, far_wall_factor * farthest contact depth)`.
    pub far_wall_min_m: f32,
    pub far_wall_factor: f32,
    /// How far the silhouette edges of an instance recede behind its contact depth, as a share
    /// of its half width (0 = flat card, 1 = half-cylinder-like).
    pub roundness: f32,
    /// Volume from each instance's silhouette ([`crate::scene::shapes`]): the front is the near
    /// side of the silhouette's solid of revolution or inflation, its axis as far behind the
    /// contact points as the base is deep, or of the box standing on the support that explains
    /// a box-like silhouette (replaces `roundness` when enabled).
    pub shapes: crate::scene::shapes::ShapeConfig,
}

impl Default for DepthPriorConfig {
    fn default() -> Self {
        Self {
            camera_height_m: 1.0,
            pitch_down_deg: 30.0,
            max_contact_ground_distance_m: 4.0,
            contact_band: 0.1,
            far_wall_min_m: 3.0,
            far_wall_factor: 1.5,
            roundness: 0.5,
            shapes: crate::scene::shapes::ShapeConfig::default(),
        }
    }
}

/// Output of [`depth_prior`].
#[derive(Debug, Clone, PartialEq)]
pub struct DepthPriorResult {
    /// Dense depth (metres along the optical axis) at image size.
    pub depth: GrayF32Image,
    /// The support plane in the camera frame (normal = up, towards the camera).
    pub support: Plane,
    /// Gravity-up direction in the camera frame.
    pub up_in_camera: Vec3,
    /// Pitch actually used (degrees, after the horizon adjustment).
    pub pitch_down_deg: f32,
    /// Image row of the horizon (may lie outside the image).
    pub horizon_row: f32,
    /// Far wall depth (metres).
    pub far_wall_m: f32,
    /// Per instance: contact depth (metres) and its contact pixels.
    pub instance_depth_m: Vec<f32>,
    pub contact_pixels: Vec<Vec<Vec2>>,
    /// Per instance: the instance it stands on (most of its contact pixels have that instance
    /// just below them in the image), else `None` (it stands on the support).
    pub rests_on: Vec<Option<usize>>,
    /// Per instance: the volume its front got (`None` with shapes off or an empty mask).
    pub shapes: Vec<Option<crate::scene::shapes::ShapeKind>>,
}

/// The factor that makes the distance between the surfaces seen at pixels `a` and `b` (at the
/// depths of `depth`, nearest pixel) equal to `metres`: a user's known length sets the metric
/// scale of a prior's scene (the whole scene scales about the camera, so the image is kept).
/// `None` when a pixel lies outside the image, has no depth, or both points coincide.
pub fn known_length_scale(camera: &PinholeCamera, depth: &GrayF32Image, a: Vec2, b: Vec2, metres: f32) -> Option<f32> {
    let at = |p: Vec2| -> Option<Vec3> {
        let (x, y) = (p.x.round(), p.y.round());
        if x < 0.0 || y < 0.0 || x >= depth.width as f32 || y >= depth.height as f32 {
            return None;
        }
        let z = depth.get(x as u32, y as u32);
        (z.is_finite() && z > 0.0).then(|| camera.unproject(p, z))
    };
    let d = at(a)?.distance(at(b)?);
    let s = metres / d;
    (d > 1e-9 && s.is_finite() && s > 0.0).then_some(s)
}

/// Which instance each one stands on: the instance that lies just below (1-3 rows) at least
/// 80 % of its contact pixels, when its columns lie within that instance's columns (a can on a
/// box; an object behind another, whose bottom the front one hides, is usually not within
/// it) and that instance's own bottom is lower in the image (so the relation has no cycles);
/// `None` for those standing on the support.
pub fn stacked_on(instance_masks: &[Mask], contacts: &[Vec<Vec2>]) -> Vec<Option<usize>> {
    let bottom: Vec<f32> = contacts.iter().map(|c| c.iter().map(|p| p.y).fold(f32::MIN, f32::max)).collect();
    (0..instance_masks.len())
        .map(|i| {
            let c = &contacts[i];
            if c.is_empty() {
                return None;
            }
            let mut votes = vec![0usize; instance_masks.len()];
            for p in c {
                let (x, y) = (p.x as i64, p.y as i64);
                if let Some(j) = (0..instance_masks.len())
                    .find(|&j| j != i && (1..=3).any(|dy| instance_masks[j].get_or_false(x, y + dy)))
                {
                    votes[j] += 1;
                }
            }
            let (j, n) = votes.iter().copied().enumerate().max_by_key(|(_, n)| *n)?;
            let (bi, bj) = (instance_masks[i].bounding_box()?, instance_masks[j].bounding_box()?);
            let within = bi.x0 >= bj.x0 && bi.x1 <= bj.x1;
            (5 * n >= 4 * c.len() && within && bottom[j] > bottom[i]).then_some(j)
        })
        .collect()
}

/// Lowest mask pixel of every column within the bottom band of the mask.
pub fn contact_pixels(mask: &Mask, band: f32) -> Vec<Vec2> {
    let Some(b) = mask.bounding_box() else { return Vec::new() };
    let limit = b.y1 as f32 - 1.0 - band.max(0.0) * b.height() as f32;
    let mut out = Vec::new();
    for x in b.x0..b.x1 {
        if let Some(y) = (b.y0..b.y1).rev().find(|&y| mask.get(x, y)) {
            if y as f32 >= limit {
                out.push(Vec2::new(x as f32, y as f32));
            }
        }
    }
    out
}

/// Builds the geometric depth prior (see the module docs) with the assumed pitch and no roll.
///
/// # Errors
/// [`DepthPriorError`] for bad parameters or masks of the wrong size.
pub fn depth_prior(
    camera: &PinholeCamera,
    instance_masks: &[Mask],
    config: &DepthPriorConfig,
) -> Result<DepthPriorResult, DepthPriorError> {
    depth_prior_with_up(camera, instance_masks, config, None)
}

/// [`depth_prior`] with gravity measured from the photo (`up_in_camera`, e.g. from its
/// vanishing points) instead of the assumed pitch. The same horizon rule applies: when the
/// highest contact would lie above the horizon or too far, the camera is pitched further down
/// (up rotated about the camera's x-axis, keeping the roll) until it lies at the limit.
///
/// # Errors
/// [`DepthPriorError`] for bad parameters or masks of the wrong size.
pub fn depth_prior_with_up(
    camera: &PinholeCamera,
    instance_masks: &[Mask],
    config: &DepthPriorConfig,
    up_in_camera: Option<Vec3>,
) -> Result<DepthPriorResult, DepthPriorError> {
    let (w, h) = (camera.width, camera.height);
    if w == 0 || h == 0 {
        return Err(DepthPriorError::EmptyImage(w, h));
    }
    if !(config.camera_height_m.is_finite() && config.camera_height_m > 0.0) {
        return Err(DepthPriorError::BadParameter { what: "camera height (m)", value: config.camera_height_m });
    }
    if !(config.pitch_down_deg > -89.0 && config.pitch_down_deg < 89.0) {
        return Err(DepthPriorError::BadParameter { what: "pitch (deg)", value: config.pitch_down_deg });
    }
    for (index, m) in instance_masks.iter().enumerate() {
        if m.size() != (w, h) {
            return Err(DepthPriorError::MaskSize { index, got: m.size(), expected: (w, h) });
        }
    }
    let contacts: Vec<Vec<Vec2>> = instance_masks.iter().map(|m| contact_pixels(m, config.contact_band)).collect();
    let rests_on = stacked_on(instance_masks, &contacts);
    // The horizon rule looks at the contacts on the support only: a stacked object's contacts
    // lie on the object under it, higher in the image.
    let ground_contacts: Vec<&Vec2> =
        contacts.iter().zip(&rests_on).filter(|(_, r)| r.is_none()).flat_map(|(c, _)| c.iter()).collect();
    if !(config.max_contact_ground_distance_m.is_finite() && config.max_contact_ground_distance_m > 0.0) {
        return Err(DepthPriorError::BadParameter {
            what: "max contact ground distance (m)",
            value: config.max_contact_ground_distance_m,
        });
    }
    // A pixel row v looks alpha(v) = atan((v - cy) / fy) below the optical axis, so
    // alpha(v) + pitch below the horizon; it meets the ground at distance h / tan(that).
    let mut pitch = config.pitch_down_deg.to_radians();
    if let Some(top_contact) = ground_contacts.iter().map(|p| p.y).min_by(|a, b| a.total_cmp(b)) {
        let alpha = ((top_contact - camera.cy) / camera.fy).atan();
        let min_pitch = (config.camera_height_m / config.max_contact_ground_distance_m).atan() - alpha;
        pitch = pitch.max(min_pitch);
    }
    let mut up = Vec3::new(0.0, -pitch.cos(), -pitch.sin());
    if let Some(measured) = up_in_camera.filter(|u| u.is_finite() && u.length() > 1e-6) {
        up = measured.normalize();
        if let Some(top) = ground_contacts.iter().min_by(|a, b| a.y.total_cmp(&b.y)) {
            // Angle of the top contact's ray below the horizon must reach atan(h / max).
            let ray = camera.unproject(**top, 1.0).normalize();
            let need = (config.camera_height_m / config.max_contact_ground_distance_m).atan();
            for _ in 0..8 {
                let below = (-ray.dot(up)).clamp(-1.0, 1.0).asin();
                if below >= need - 1e-4 {
                    break;
                }
                // Pitching down by d turns up about +x: (y, z) -> (y cos d - z sin d, y sin d + z cos d).
                let d = need - below;
                let (s, c) = d.sin_cos();
                up = Vec3::new(up.x, up.y * c - up.z * s, up.y * s + up.z * c).normalize();
            }
        }
        pitch = (-up.z).clamp(-1.0, 1.0).asin();
    }
    // Horizon row at the principal point's column: rays with ray . up = 0.
    let horizon = if up.y.abs() > 1e-6 { camera.cy - camera.fy * up.z / up.y } else { f32::INFINITY };
    let support = Plane { normal: up, offset: config.camera_height_m };
    let plane_depth = |px: Vec2| -> Option<f32> {
        let dir = camera.unproject(px, 1.0);
        support.intersect_ray(dir)
    };
    let mut instance_depth_m: Vec<f32> = contacts
        .iter()
        .map(|c| {
            let mut d: Vec<f32> = c.iter().filter_map(|&p| plane_depth(p)).collect();
            d.sort_by(|a, b| a.total_cmp(b));
            d.get(d.len() / 2).copied().unwrap_or(f32::NAN)
        })
        .collect();
    // A stacked object stands at the depth of the one it rests on (a card on a card), down
    // the chain (no cycles: `stacked_on` only links to instances whose contacts are lower).
    for i in 0..instance_depth_m.len() {
        let mut j = i;
        for _ in 0..instance_depth_m.len() {
            match rests_on[j] {
                Some(k) => j = k,
                None => break,
            }
        }
        if j != i {
            instance_depth_m[i] = instance_depth_m[j];
        }
    }
    let farthest = instance_depth_m.iter().copied().filter(|d| d.is_finite()).fold(0.0f32, f32::max);
    let far_wall = config.far_wall_min_m.max(config.far_wall_factor * farthest);

    let mut depth = GrayF32Image::new(w, h, far_wall);
    for y in 0..h {
        for x in 0..w {
            if let Some(z) = plane_depth(Vec2::new(x as f32, y as f32)) {
                depth.set(x, y, z.min(far_wall));
            }
        }
    }
    // Instances, far to near so that nearer ones win where masks overlap.
    let mut order: Vec<usize> = (0..instance_masks.len()).filter(|&i| instance_depth_m[i].is_finite()).collect();
    order.sort_by(|&a, &b| instance_depth_m[b].total_cmp(&instance_depth_m[a]));
    let mut shapes = vec![None; instance_masks.len()];
    // The nearest instance depth at each pixel (infinite where none): what hides an instance
    // is wherever a nearer one lies (one pass over the masks, not one per pair).
    let mut nearest = vec![f32::INFINITY; (w as usize) * (h as usize)];
    if config.shapes.enabled {
        for (m, &z) in instance_masks.iter().zip(&instance_depth_m) {
            for (n, &inside) in nearest.iter_mut().zip(&m.data) {
                if inside && z < *n {
                    *n = z;
                }
            }
        }
    }
    for i in order {
        let m = &instance_masks[i];
        let z_c = instance_depth_m[i].min(far_wall);
        let Some(b) = m.bounding_box() else { continue };
        let half_width_m = 0.5 * b.width() as f32 * z_c / camera.fx;
        let shape = if config.shapes.enabled {
            // Nearer instances hide it where they lie.
            let z = instance_depth_m[i];
            let occluders = Mask { width: w, height: h, data: nearest.iter().map(|&n| n < z).collect() };
            crate::scene::shapes::silhouette_shape(m, camera, Some(up), Some(&occluders), &config.shapes)
        } else {
            None
        };
        // The old rounded card (shapes off): edges recede with the distance to the boundary.
        let dist = if shape.is_none() { m.distance_to_boundary() } else { GrayF32Image::new(1, 1, 0.0) };
        let dmax = dist.data.iter().copied().fold(0.0f32, f32::max).max(1.0);
        let base = shape.as_ref().map_or(0.0, |s| s.base_half_depth_px(m));
        shapes[i] = shape.as_ref().map(|s| s.kind);
        // A box-like silhouette standing on the support (not on another object) is a box.
        let cuboid = match (&shape, rests_on[i]) {
            (Some(s), None) => crate::scene::shapes::box_shape(m, camera, &support, s.kind, &config.shapes),
            _ => None,
        };
        if cuboid.is_some() {
            shapes[i] = Some(crate::scene::shapes::ShapeKind::Cuboid);
        }
        for y in b.y0..b.y1 {
            for x in b.x0..b.x1 {
                if !m.get(x, y) {
                    continue;
                }
                let entry = cuboid.and_then(|c| c.ray_depths(camera, Vec2::new(x as f32, y as f32))).map(|d| d.0);
                let recede = match (&shape, entry) {
                    (Some(_), Some(z_in)) => z_in - z_c,
                    (Some(s), None) => crate::scene::shapes::front_offset_m(s, base, camera, x, y, z_c),
                    (None, _) => {
                        let r = 1.0 - (dist.get(x, y) / dmax).min(1.0);
                        config.roundness * half_width_m * (1.0 - (1.0 - r * r).max(0.0).sqrt())
                    }
                };
                // Nothing of an object lies under its support: the receding edges stop there
                // (a large flat thing seen from above would otherwise curl into the table).
                let z = match plane_depth(Vec2::new(x as f32, y as f32)) {
                    Some(zp) if zp > 0.0 => (z_c + recede).min(zp.max(z_c)),
                    _ => z_c + recede,
                };
                depth.set(x, y, z.min(far_wall));
            }
        }
    }
    Ok(DepthPriorResult {
        depth,
        support,
        up_in_camera: up,
        pitch_down_deg: pitch.to_degrees(),
        horizon_row: horizon,
        far_wall_m: far_wall,
        instance_depth_m,
        contact_pixels: contacts,
        rests_on,
        shapes,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn a_known_length_scales_the_scene() {
        let cam = PinholeCamera::new(100.0, 100.0, 50.0, 50.0, 100, 100);
        // A fronto-parallel wall 2 m away: pixels 50 apart are 1 m apart there.
        let depth = GrayF32Image::new(100, 100, 2.0);
        let s = known_length_scale(&cam, &depth, Vec2::new(25.0, 50.0), Vec2::new(75.0, 50.0), 0.5).unwrap();
        assert!((s - 0.5).abs() < 1e-5, "{s}");
        assert!(known_length_scale(&cam, &depth, Vec2::new(25.0, 50.0), Vec2::new(25.0, 50.0), 0.5).is_none());
        assert!(known_length_scale(&cam, &depth, Vec2::new(-5.0, 50.0), Vec2::new(25.0, 50.0), 0.5).is_none());
        let holes = GrayF32Image::new(100, 100, 0.0);
        assert!(known_length_scale(&cam, &holes, Vec2::new(25.0, 50.0), Vec2::new(75.0, 50.0), 0.5).is_none());
    }

    #[test]
    fn an_upright_can_gets_a_round_front_standing_on_its_contact() {
        // Level camera 1 m above the floor; a can's silhouette (a 20 px wide rectangle) whose
        // lowest row meets the floor at z_c. Its front is round: nearest (at the contact depth)
        // on the centre line, a radius (10 px at z_c) farther at the sides.
        let cam = PinholeCamera::new(200.0, 200.0, 100.0, 100.0, 200, 200);
        let mut m = Mask::new(200, 200);
        for y in 120..160 {
            for x in 90..110 {
                m.set(x, y, true);
            }
        }
        let up = Some(Vec3::new(0.0, -1.0, 0.0));
        let r = depth_prior_with_up(&cam, std::slice::from_ref(&m), &DepthPriorConfig::default(), up).unwrap();
        assert_eq!(r.shapes, vec![Some(crate::scene::shapes::ShapeKind::Revolution)]);
        let z_c = r.instance_depth_m[0];
        let radius_m = 10.0 * z_c / cam.fx;
        let (centre, side) = (r.depth.get(100, 140), r.depth.get(109, 140));
        assert!((centre - z_c).abs() < 0.1 * radius_m, "centre {centre}, contact {z_c}");
        assert!(side - centre > 0.5 * radius_m, "side {side}, centre {centre}, radius {radius_m}");
        // Off: the old rounded card, which recedes by at most half the half-width.
        let mut cfg = DepthPriorConfig::default();
        cfg.shapes.enabled = false;
        let old = depth_prior_with_up(&cam, std::slice::from_ref(&m), &cfg, up).unwrap();
        assert_eq!(old.shapes, vec![None]);
        assert!(old.depth.get(109, 140) - old.depth.get(100, 140) <= 0.5 * radius_m + 1e-4);
    }

    #[test]
    fn full_frame_50mm() {
        // A 36x24 image at "50 mm": f_px = 50 / 43.27 * diag = 50 px per mm -> f = 50 * 1 (1 px = 1 mm).
        let cam = intrinsics_from_35mm(50.0, 36, 24).unwrap();
        assert!((cam.fx - 50.0).abs() < 1e-3, "{}", cam.fx);
        assert!(intrinsics_from_35mm(0.0, 36, 24).is_err());
        assert!(intrinsics_from_fov(60.0, 0, 24).is_err());
        let c = intrinsics_or_assumed(None, 60.0, 640, 480).unwrap();
        assert!((c.fov_y_rad().to_degrees() - 60.0).abs() < 1e-3);
    }
}
