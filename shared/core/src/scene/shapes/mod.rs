//! Volume from a silhouette (issue 15, "objects with volume"): how deep an object is along each
//! camera ray through its mask, chosen per object from the mask's shape. The depth prior uses it
//! for the object's front ([`front_offset_m`]), the relief mesh for its back (the front plus
//! twice the half-depth), so a can comes out round instead of a slab.
//!
//! Two shapes come as a half-depth per pixel (pixels; metres = value x depth / fx):
//! - **Solid of revolution** when the mask is mirror-symmetric about a line along the image of
//!   gravity through it (cans, bottles, cups, bowls, vases): the line is the axis, each section
//!   across it has the silhouette's half-width `r` as radius, and a pixel at distance `t` from
//!   the axis sees `sqrt(r^2 - t^2)` in front of and behind the axis. The half-widths are in
//!   pixels at the object's depth, converted to metres at each pixel's own depth by the caller
//!   (the perspective correction of a fronto-parallel axis).
//! - **Inflation** otherwise (Teddy / Monster Mash): each pixel's local radius `R` is the radius
//!   of the largest disc inside the mask that contains it, `d` its distance to the boundary, and
//!   the half-depth that of a round tube of radius `R`: `sqrt(d (2R - d))`. A bottle's neck stays
//!   thin, a blob becomes a rounded pebble.
//!
//! Two more take over where they explain the object better ([`ShapeKind`]): a box standing on
//! the support fitted to the silhouette ([`cuboid`], without depth, via [`box_shape`]), and,
//! with measured depth, the front reflected through the object's centre (the relief's
//! [`ShapeKind::PointReflection`], for a mask that is its own half turn: [`SilhouetteShape::point_symmetry`]).
//! How each is chosen: ARCHITECTURE.md, "Volume from the silhouette".

pub mod cuboid;

use crate::geom::camera::PinholeCamera;
use crate::geom::image2d::{GrayF32Image, Mask};
use glam::{Vec2, Vec3};

/// Which volume a silhouette got.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShapeKind {
    Revolution,
    Inflation,
    /// With a measured front only (the relief): the back is the front reflected through the
    /// object's centre, exact for any centrally symmetric solid (boxes, cylinders, bricks) under
    /// a distant camera. Chosen when the mask is centrally symmetric.
    PointReflection,
    /// Without depth: a box standing on the support, fitted to the silhouette
    /// ([`cuboid::fit_cuboid`]), when it explains the mask (IoU >= `min_cuboid_iou`).
    Cuboid,
}

impl ShapeKind {
    /// The name in the scene document (`instances[].shape`), the same as its serde name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Revolution => "revolution",
            Self::Inflation => "inflation",
            Self::PointReflection => "point_reflection",
            Self::Cuboid => "cuboid",
        }
    }
}

/// Settings of [`silhouette_shape`].
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeConfig {
    /// Off: the callers keep their old slab (the relief's mirrored back, the prior's card).
    pub enabled: bool,
    /// Smallest IoU of the mask with its mirror image about the axis for a solid of revolution
    /// (a mug's handle or a box seen off its diagonal lowers it).
    pub min_symmetry: f32,
    /// Largest angle (degrees) between gravity and the image plane for the axis to be seen well
    /// enough: a camera looking down along an upright object's axis sees its top, not its profile.
    pub max_axis_tilt_deg: f32,
    /// The inflation's local radii are computed on a grid at most this many cells across.
    pub max_cells_across: u32,
    /// Smallest IoU of the mask with itself turned half a turn about its centroid for the
    /// relief to reflect a measured front through the object's centre (a box or a can seen
    /// whole); above 1 turns it off.
    pub min_point_symmetry: f32,
    /// Smallest IoU of a fitted box's silhouette with the mask for the box to be the shape;
    /// above 1 turns boxes off. A mirror-symmetric silhouette (most boxes seen from above are
    /// nearly one) stays a solid of revolution unless the box reaches
    /// `min_cuboid_iou_over_revolution` and the camera looks down on the object by at least
    /// `min_elevation_for_box_deg`: from above a can's top is an ellipse and a box's a
    /// parallelogram, but seen level both are rectangles, and then the round shape is kept.
    pub min_cuboid_iou: f32,
    pub min_cuboid_iou_over_revolution: f32,
    pub min_elevation_for_box_deg: f32,
}

impl Default for ShapeConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            min_symmetry: 0.85,
            max_axis_tilt_deg: 60.0,
            max_cells_across: 96,
            min_point_symmetry: 0.9,
            min_cuboid_iou: 0.9,
            min_cuboid_iou_over_revolution: 0.95,
            min_elevation_for_box_deg: 20.0,
        }
    }
}

/// The volume of one silhouette.
#[derive(Debug, Clone, PartialEq)]
pub struct SilhouetteShape {
    pub kind: ShapeKind,
    /// IoU of the mask with its mirror about the axis line (also when inflation was chosen).
    pub symmetry: f32,
    /// The axis line in the image: a point on it and its unit direction (towards image "up" of
    /// gravity). For inflation: the line that was tested.
    pub axis_point: Vec2,
    pub axis_dir: Vec2,
    /// Half the object's extent along the line of sight at each pixel (pixels, 0 outside).
    pub half_depth_px: GrayF32Image,
    /// Largest value of `half_depth_px`.
    pub max_half_depth_px: f32,
    /// The mask's centroid and its IoU with itself turned half a turn about it.
    pub centroid: Vec2,
    pub point_symmetry: f32,
}

impl SilhouetteShape {
    /// Half-depth in metres at pixel `(x, y)` seen at depth `z` (nearest pixel; 0 outside).
    pub fn half_depth_m(&self, camera: &PinholeCamera, x: f32, y: f32, z: f32) -> f32 {
        let (xi, yi) = (x.round(), y.round());
        if xi < 0.0 || yi < 0.0 || xi >= self.half_depth_px.width as f32 || yi >= self.half_depth_px.height as f32 {
            return 0.0;
        }
        self.half_depth_px.get(xi as u32, yi as u32) * z / camera.fx
    }

    /// The largest half-depth among the mask pixels of the lowest quarter of its rows along
    /// the axis (pixels): how far behind its contact points (the front of its base) the
    /// object's axis lies.
    pub fn base_half_depth_px(&self, mask: &Mask) -> f32 {
        let Some(b) = mask.bounding_box() else { return 0.0 };
        let s_of = |x: u32, y: u32| (Vec2::new(x as f32, y as f32) - self.axis_point).dot(self.axis_dir);
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for y in b.y0..b.y1 {
            for x in b.x0..b.x1 {
                if mask.get(x, y) {
                    let s = s_of(x, y);
                    lo = lo.min(s);
                    hi = hi.max(s);
                }
            }
        }
        let limit = lo + 0.25 * (hi - lo);
        let mut best = 0.0f32;
        for y in b.y0..b.y1 {
            for x in b.x0..b.x1 {
                if mask.get(x, y) && s_of(x, y) <= limit {
                    best = best.max(self.half_depth_px.get(x, y));
                }
            }
        }
        if best > 0.0 {
            best
        } else {
            self.max_half_depth_px
        }
    }
}

/// The image direction of gravity's "up" at pixel `at` (unit; image up `(0, -1)` when `up` is
/// unknown) and the angle (degrees) between `up` and the image plane there.
pub fn image_up_direction(camera: &PinholeCamera, at: Vec2, up: Option<Vec3>) -> (Vec2, f32) {
    let Some(up) = up.filter(|u| u.is_finite() && u.length() > 1e-6).map(Vec3::normalize) else {
        return (Vec2::new(0.0, -1.0), 0.0);
    };
    let p = camera.unproject(at, 1.0);
    // Angle between up and the plane perpendicular to the ray.
    let tilt = up.dot(p.normalize()).clamp(-1.0, 1.0).asin().to_degrees().abs();
    let eps = 0.01;
    let (Some(a), Some(b)) = (camera.project(p), camera.project(p + eps * up)) else {
        return (Vec2::new(0.0, -1.0), 90.0);
    };
    let d = b - a;
    if d.length() < 1e-9 {
        return (Vec2::new(0.0, -1.0), 90.0);
    }
    (d.normalize(), tilt)
}

/// The volume of `mask` (see the module docs). `up`: gravity's up in the camera frame when
/// known (else the image's vertical is taken for it). `None` for an empty mask.
///
/// `occluders`: pixels outside the mask where something nearer hides the object (another
/// instance in front, nearer depth). The mask's edge there is not the object's contour: the
/// inflation measures distances to the contour only, so the object does not thin out where it
/// passes behind the occluder.
pub fn silhouette_shape(
    mask: &Mask,
    camera: &PinholeCamera,
    up: Option<Vec3>,
    occluders: Option<&Mask>,
    config: &ShapeConfig,
) -> Option<SilhouetteShape> {
    let b = mask.bounding_box()?;
    let (mut sum, mut n) = (Vec2::ZERO, 0usize);
    for y in b.y0..b.y1 {
        for x in b.x0..b.x1 {
            if mask.get(x, y) {
                sum += Vec2::new(x as f32, y as f32);
                n += 1;
            }
        }
    }
    if n == 0 {
        return None;
    }
    let centroid = sum / n as f32;
    let (dir, tilt) = image_up_direction(camera, centroid, up);
    let perp = Vec2::new(-dir.y, dir.x);

    // Sections across the axis: 1-pixel bins of s (along the axis), the extent in t.
    let st = |x: u32, y: u32| {
        let p = Vec2::new(x as f32, y as f32) - centroid;
        (p.dot(dir), p.dot(perp))
    };
    let (mut s_lo, mut s_hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for y in b.y0..b.y1 {
        for x in b.x0..b.x1 {
            if mask.get(x, y) {
                let (s, _) = st(x, y);
                s_lo = s_lo.min(s);
                s_hi = s_hi.max(s);
            }
        }
    }
    let bins = ((s_hi - s_lo).floor() as usize + 1).max(1);
    let bin_of = |s: f32| (((s - s_lo).floor()) as usize).min(bins - 1);
    let mut t_min = vec![f32::INFINITY; bins];
    let mut t_max = vec![f32::NEG_INFINITY; bins];
    let mut count = vec![0usize; bins];
    for y in b.y0..b.y1 {
        for x in b.x0..b.x1 {
            if mask.get(x, y) {
                let (s, t) = st(x, y);
                let k = bin_of(s);
                t_min[k] = t_min[k].min(t);
                t_max[k] = t_max[k].max(t);
                count[k] += 1;
            }
        }
    }
    // The axis: the median of the sections' mid-points, weighted by their pixel counts.
    let mut mids: Vec<(f32, usize)> =
        (0..bins).filter(|&k| count[k] > 0).map(|k| (0.5 * (t_min[k] + t_max[k]), count[k])).collect();
    mids.sort_by(|a, c| a.0.total_cmp(&c.0));
    let half = n / 2;
    let mut acc = 0;
    let mut t_axis = 0.0;
    for (m, c) in &mids {
        acc += c;
        if acc > half {
            t_axis = *m;
            break;
        }
    }
    let axis_point = centroid + t_axis * perp;

    // Mirror IoU about the axis line, and IoU with the half turn about the centroid.
    let symmetry = self_overlap(mask, b, n, |p| p - 2.0 * ((p - centroid).dot(perp) - t_axis) * perp);
    let point_symmetry = self_overlap(mask, b, n, |p| 2.0 * centroid - p);
    let revolution = symmetry >= config.min_symmetry && tilt <= config.max_axis_tilt_deg;

    let mut half_depth = GrayF32Image::new(mask.width, mask.height, 0.0);
    if revolution {
        // Section radii, smoothed over +-2 sections (median) so one ragged row does not dent it.
        let raw: Vec<f32> =
            (0..bins).map(|k| if count[k] > 0 { 0.5 * (t_max[k] - t_min[k] + 1.0) } else { 0.0 }).collect();
        let radius: Vec<f32> = (0..bins)
            .map(|k| {
                let mut w: Vec<f32> = raw[k.saturating_sub(2)..(k + 3).min(bins)].to_vec();
                w.sort_by(|a, c| a.total_cmp(c));
                w[w.len() / 2].max(0.5)
            })
            .collect();
        for y in b.y0..b.y1 {
            for x in b.x0..b.x1 {
                if mask.get(x, y) {
                    let (s, t) = st(x, y);
                    let r = radius[bin_of(s)];
                    let off = (t - t_axis).abs();
                    // Pixels outside the symmetric section (a handle) keep a sliver.
                    let hd = (r * r - off * off).max(0.0).sqrt().max(0.5);
                    half_depth.set(x, y, hd);
                }
            }
        }
    } else {
        inflate(mask, occluders, b, config.max_cells_across.max(8), &mut half_depth);
    }
    let max_half_depth_px = half_depth.data.iter().copied().fold(0.0f32, f32::max);
    Some(SilhouetteShape {
        kind: if revolution { ShapeKind::Revolution } else { ShapeKind::Inflation },
        symmetry,
        axis_point,
        axis_dir: dir,
        half_depth_px: half_depth,
        max_half_depth_px,
        centroid,
        point_symmetry,
    })
}

/// IoU of `mask` (`n` pixels inside box `b`) with its image under the pixel map `f`.
fn self_overlap(mask: &Mask, b: crate::geom::image2d::PixelBox, n: usize, f: impl Fn(Vec2) -> Vec2) -> f32 {
    let mut both = 0usize;
    for y in b.y0..b.y1 {
        for x in b.x0..b.x1 {
            if mask.get(x, y) {
                let q = f(Vec2::new(x as f32, y as f32));
                if mask.get_or_false(q.x.round() as i64, q.y.round() as i64) {
                    both += 1;
                }
            }
        }
    }
    both as f32 / (2 * n - both).max(1) as f32
}

/// Inflation half-depths (pixels) into `out` (see the module docs), on a grid of at most
/// `max_cells` cells across the mask's box.
fn inflate(
    mask: &Mask,
    occluders: Option<&Mask>,
    b: crate::geom::image2d::PixelBox,
    max_cells: u32,
    out: &mut GrayF32Image,
) {
    let cell = b.width().max(b.height()).div_ceil(max_cells).max(1);
    // The coarse grid over the box and a margin of outside cells (one, so the distance
    // reaches 0 at the mask's edge; half the box when occluders may continue the object
    // beyond it). A cell is inside when its centre pixel is.
    let (bw, bh) = (b.width().div_ceil(cell), b.height().div_ceil(cell));
    let m = if occluders.is_some() { bw.max(bh) / 2 + 1 } else { 1 };
    let (gw, gh) = (bw + 2 * m, bh + 2 * m);
    let pixel_of = |i: u32, j: u32| -> (i64, i64) {
        (
            i64::from(b.x0) + (i64::from(i) - i64::from(m)) * i64::from(cell) + i64::from(cell / 2),
            i64::from(b.y0) + (i64::from(j) - i64::from(m)) * i64::from(cell) + i64::from(cell / 2),
        )
    };
    let mut grid = Mask::new(gw, gh);
    for j in m..gh - m {
        for i in m..gw - m {
            let (x, y) = pixel_of(i, j);
            grid.set(i, j, mask.get((x as u32).min(b.x1 - 1), (y as u32).min(b.y1 - 1)));
        }
    }
    // Occluded cells are no contour: the distance passes through them (they count as inside
    // for the transform) but no disc is centred in them.
    let mut passable = grid.clone();
    if let Some(occ) = occluders.filter(|o| o.size() == mask.size()) {
        for j in 0..gh {
            for i in 0..gw {
                let (x, y) = pixel_of(i, j);
                let inside_image = x >= 0 && y >= 0 && x < i64::from(mask.width) && y < i64::from(mask.height);
                if inside_image && !grid.get(i, j) && occ.get(x as u32, y as u32) {
                    passable.set(i, j, true);
                }
            }
        }
    }
    let d = passable.distance_to_boundary();
    // Local radius: the largest disc (centre c, radius d(c)) that contains the cell.
    let mut radius = vec![0.0f32; (gw * gh) as usize];
    for cj in 0..gh as i64 {
        for ci in 0..gw as i64 {
            let rc = d.get(ci as u32, cj as u32);
            if rc <= 0.0 || !grid.get(ci as u32, cj as u32) {
                continue;
            }
            let r = rc.ceil() as i64;
            for j in (cj - r).max(0)..=(cj + r).min(gh as i64 - 1) {
                for i in (ci - r).max(0)..=(ci + r).min(gw as i64 - 1) {
                    let dd = ((i - ci) * (i - ci) + (j - cj) * (j - cj)) as f32;
                    let k = (j * gw as i64 + i) as usize;
                    if dd <= rc * rc && radius[k] < rc {
                        radius[k] = rc;
                    }
                }
            }
        }
    }
    // Per pixel: bilinear distance and nearest radius of the grid, in pixels. The grid's
    // distance counts from the centre of the first outside cell: half a cell less at the edge.
    let fc = cell as f32;
    for y in b.y0..b.y1 {
        for x in b.x0..b.x1 {
            if !mask.get(x, y) {
                continue;
            }
            let gx = (x - b.x0) as f32 / fc + m as f32 - 0.5 + 0.5 / fc;
            let gy = (y - b.y0) as f32 / fc + m as f32 - 0.5 + 0.5 / fc;
            let (i0, j0) = (gx.floor().max(0.0) as u32, gy.floor().max(0.0) as u32);
            let (i1, j1) = ((i0 + 1).min(gw - 1), (j0 + 1).min(gh - 1));
            let (fx, fy) = (gx - i0 as f32, gy - j0 as f32);
            let dv = (d.get(i0, j0) * (1.0 - fx) + d.get(i1, j0) * fx) * (1.0 - fy)
                + (d.get(i0, j1) * (1.0 - fx) + d.get(i1, j1) * fx) * fy;
            let (ni, nj) =
                (gx.round().clamp(0.0, (gw - 1) as f32) as u32, gy.round().clamp(0.0, (gh - 1) as f32) as u32);
            let rv = radius[(nj * gw + ni) as usize].max(dv);
            let dp = ((dv - 0.5) * fc).max(0.5);
            let rp = (rv - 0.5).max(0.5) * fc;
            let dp = dp.min(rp);
            out.set(x, y, (dp * (2.0 * rp - dp)).max(0.0).sqrt().max(0.5));
        }
    }
}

/// The box standing on `support` that explains `mask` well enough to be its shape (see
/// [`ShapeConfig::min_cuboid_iou`]), given the silhouette's other shape `kind`.
pub fn box_shape(
    mask: &Mask,
    camera: &PinholeCamera,
    support: &crate::geom::plane::Plane,
    kind: ShapeKind,
    config: &ShapeConfig,
) -> Option<cuboid::Cuboid> {
    if config.min_cuboid_iou > 1.0 {
        return None;
    }
    let c = cuboid::fit_cuboid(mask, camera, support)?;
    // How far the camera looks down on the box's centre.
    let ray = c.centre.normalize();
    let elevation = (-ray.dot(support.normal.normalize())).clamp(-1.0, 1.0).asin().to_degrees();
    let need = match kind {
        ShapeKind::Revolution if elevation < config.min_elevation_for_box_deg => f32::INFINITY,
        ShapeKind::Revolution => config.min_cuboid_iou_over_revolution,
        _ => config.min_cuboid_iou,
    };
    // Box-like: explained by the box better than by an ellipse (a bowl's or a ball's outline
    // fits a box at 0.9 too, but an ellipse better).
    (c.iou >= need && c.iou > ellipse_iou(mask)).then_some(c)
}

/// IoU of `mask` with the ellipse of the same centroid and second moments (a uniform ellipse
/// with covariance S is `(x - m)^T S^-1 (x - m) <= 4`).
pub fn ellipse_iou(mask: &Mask) -> f32 {
    let Some(b) = mask.bounding_box() else { return 0.0 };
    let (mut n, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
    for y in b.y0..b.y1 {
        for x in b.x0..b.x1 {
            if mask.get(x, y) {
                n += 1.0;
                sx += f64::from(x);
                sy += f64::from(y);
            }
        }
    }
    if n < 3.0 {
        return 0.0;
    }
    let (mx, my) = (sx / n, sy / n);
    let (mut cxx, mut cxy, mut cyy) = (0.0f64, 0.0f64, 0.0f64);
    for y in b.y0..b.y1 {
        for x in b.x0..b.x1 {
            if mask.get(x, y) {
                let (dx, dy) = (f64::from(x) - mx, f64::from(y) - my);
                cxx += dx * dx;
                cxy += dx * dy;
                cyy += dy * dy;
            }
        }
    }
    let (cxx, cxy, cyy) = (cxx / n + 1.0 / 12.0, cxy / n, cyy / n + 1.0 / 12.0);
    let det = cxx * cyy - cxy * cxy;
    if det <= 0.0 {
        return 0.0;
    }
    let (ixx, ixy, iyy) = (cyy / det, -cxy / det, cxx / det);
    // The ellipse reaches 2 sqrt(largest eigenvalue) from the centre.
    let largest = 0.5 * (cxx + cyy) + (0.25 * (cxx - cyy).powi(2) + cxy * cxy).sqrt();
    let reach = (2.0 * largest.sqrt()).ceil() as i64 + 1;
    let (x0, x1) = ((mx as i64 - reach).min(i64::from(b.x0)), (mx as i64 + reach).max(i64::from(b.x1)));
    let (y0, y1) = ((my as i64 - reach).min(i64::from(b.y0)), (my as i64 + reach).max(i64::from(b.y1)));
    let (mut both, mut ell) = (0usize, 0usize);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (dx, dy) = (x as f64 - mx, y as f64 - my);
            if dx * dx * ixx + 2.0 * dx * dy * ixy + dy * dy * iyy <= 4.0 {
                ell += 1;
                if mask.get_or_false(x, y) {
                    both += 1;
                }
            }
        }
    }
    both as f32 / (n as usize + ell - both).max(1) as f32
}

/// How far behind the depth `z_contact` of its contact points the object's front lies at
/// pixel `(x, y)` (metres): the axis is the base's half-depth behind the contact, the front
/// that axis minus the pixel's half-depth. 0 where the object is thickest at its base.
pub fn front_offset_m(
    shape: &SilhouetteShape,
    base_half_depth_px: f32,
    camera: &PinholeCamera,
    x: u32,
    y: u32,
    z_contact: f32,
) -> f32 {
    let to_m = z_contact / camera.fx;
    ((base_half_depth_px - shape.half_depth_px.get(x, y)) * to_m).max(0.0)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn cam() -> PinholeCamera {
        PinholeCamera::new(500.0, 500.0, 100.0, 100.0, 200, 200)
    }

    #[test]
    fn an_upright_bottle_is_a_solid_of_revolution() {
        // Body radius 30 px (rows 100-180), neck radius 10 px (rows 40-100), centred at x = 100.
        let mut m = Mask::new(200, 200);
        for y in 40..180u32 {
            let r = if y >= 100 { 30 } else { 10 };
            for x in 100 - r..100 + r {
                m.set(x, y, true);
            }
        }
        let s = silhouette_shape(&m, &cam(), None, None, &ShapeConfig::default()).unwrap();
        assert_eq!(s.kind, ShapeKind::Revolution);
        assert!(s.symmetry > 0.95, "{}", s.symmetry);
        // Axis through x = 99.5; on the body's centre line the half-depth is its radius.
        assert!((s.half_depth_px.get(100, 150) - 30.0).abs() < 1.5, "{}", s.half_depth_px.get(100, 150));
        assert!((s.half_depth_px.get(100, 60) - 10.0).abs() < 1.5, "{}", s.half_depth_px.get(100, 60));
        // Near the body's side it is small: a circle's chord.
        assert!(s.half_depth_px.get(128, 150) < 12.0, "{}", s.half_depth_px.get(128, 150));
        assert!((s.base_half_depth_px(&m) - 30.0).abs() < 1.5);
    }

    #[test]
    fn a_lopsided_blob_is_inflated_with_its_local_radius() {
        // A wide disc (radius 40) with a thin arm (half-width 6) to its right: not symmetric.
        let mut m = Mask::new(200, 200);
        for y in 0..200u32 {
            for x in 0..200u32 {
                let (dx, dy) = (x as f32 - 60.0, y as f32 - 100.0);
                if dx * dx + dy * dy < 1600.0 || ((60..190).contains(&x) && (94..106).contains(&y)) {
                    m.set(x, y, true);
                }
            }
        }
        let s = silhouette_shape(&m, &cam(), None, None, &ShapeConfig::default()).unwrap();
        assert_eq!(s.kind, ShapeKind::Inflation, "symmetry {}", s.symmetry);
        let centre = s.half_depth_px.get(60, 100);
        let arm = s.half_depth_px.get(160, 100);
        assert!((centre - 40.0).abs() < 5.0, "{centre}");
        assert!((arm - 6.0).abs() < 3.0, "{arm}");
        // Thin at the edge.
        assert!(s.half_depth_px.get(21, 100) < 10.0);
    }

    #[test]
    fn an_occluded_edge_is_not_the_contour() {
        // A wide rectangle whose lower part is hidden by a nearer object: with the occluder
        // known, the cut edge does not thin it out.
        let mut m = Mask::new(200, 200);
        let mut occ = Mask::new(200, 200);
        for y in 40..200u32 {
            for x in 40..160u32 {
                if y < 100 {
                    m.set(x, y, true);
                } else if (x as i64 - 100).abs() < 70 {
                    occ.set(x, y, true);
                }
            }
        }
        // Make it lopsided so that it is inflated, not revolved.
        for y in 40..60u32 {
            for x in 160..190u32 {
                m.set(x, y, true);
            }
        }
        let cfg = ShapeConfig { min_symmetry: 1.1, ..ShapeConfig::default() };
        let free = silhouette_shape(&m, &cam(), None, None, &cfg).unwrap();
        let hidden = silhouette_shape(&m, &cam(), None, Some(&occ), &cfg).unwrap();
        assert_eq!(hidden.kind, ShapeKind::Inflation);
        let (a, b) = (free.half_depth_px.get(100, 98), hidden.half_depth_px.get(100, 98));
        assert!(a < 12.0 && b > 2.0 * a, "at the cut edge: free {a}, occluded {b}");
        // The true contour above still thins out.
        assert!(hidden.half_depth_px.get(100, 40) < 12.0);
    }

    #[test]
    fn an_ellipse_fits_an_oval_better_than_a_rectangle() {
        let mut oval = Mask::new(200, 200);
        let mut rect = Mask::new(200, 200);
        for y in 0..200u32 {
            for x in 0..200u32 {
                let (dx, dy) = (x as f32 - 100.0, y as f32 - 100.0);
                oval.set(x, y, dx * dx / 3600.0 + dy * dy / 900.0 < 1.0);
                rect.set(x, y, dx.abs() < 60.0 && dy.abs() < 30.0);
            }
        }
        let (e, r) = (ellipse_iou(&oval), ellipse_iou(&rect));
        assert!(e > 0.97, "{e}");
        assert!(r < 0.9, "{r}");
    }

    #[test]
    fn the_axis_follows_the_image_of_gravity() {
        // Camera rolled: up points to the image's upper right.
        let up = Vec3::new(0.5, -0.866, 0.0);
        let (d, tilt) = image_up_direction(&cam(), Vec2::new(100.0, 100.0), Some(up));
        assert!((d - Vec2::new(0.5, -0.866)).length() < 1e-3, "{d}");
        assert!(tilt < 1e-3);
        // Looking straight down: up along the ray.
        let (_, tilt) = image_up_direction(&cam(), Vec2::new(100.0, 100.0), Some(Vec3::NEG_Z));
        assert!(tilt > 89.0);
    }
}
