//! A box standing on its support, fitted to a silhouette (issue 15's cuboid for box-like
//! objects seen without depth): gravity and the support plane are known (the depth prior), so
//! a box resting on the plane has six unknowns, its footprint's centre on the plane (2), its
//! yaw about the up axis and its width, depth and height. They are fitted by maximising the IoU
//! of the box's projected silhouette (the convex hull of its 8 projected corners) with the mask,
//! on a grid of at most [`GRID`] cells across the mask's box, by Nelder-Mead from eight yaws,
//! then twice restarted from the best. A box-like silhouette (a hexagon or a rectangle) is then
//! explained almost exactly; a round or irregular one is not, and keeps its revolution or
//! inflation shape.

use crate::geom::camera::PinholeCamera;
use crate::geom::image2d::Mask;
use crate::geom::plane::Plane;
use glam::{Vec2, Vec3};

/// Cells across the mask's box of the grid the IoU is measured on.
pub const GRID: u32 = 64;

/// An oriented box in the camera frame (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cuboid {
    pub centre: Vec3,
    /// Unit axes: two along the support, the third = up.
    pub axes: [Vec3; 3],
    pub half: Vec3,
    /// IoU of its projected silhouette with the mask it was fitted to (on the fitting grid).
    pub iou: f32,
}

impl Cuboid {
    /// Depths (along the optical axis) where the camera ray through `pixel` enters and leaves
    /// the box; `None` when it misses.
    pub fn ray_depths(&self, camera: &PinholeCamera, pixel: Vec2) -> Option<(f32, f32)> {
        let dir = camera.unproject(pixel, 1.0); // z = 1: t is the depth
        let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
        for k in 0..3 {
            let a = self.axes[k];
            let o = -self.centre.dot(a); // origin (camera) relative to the centre, along a
            let d = dir.dot(a);
            let h = self.half[k];
            if d.abs() < 1e-9 {
                if o.abs() > h {
                    return None;
                }
                continue;
            }
            let (mut ta, mut tb) = ((-h - o) / d, (h - o) / d);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return None;
            }
        }
        (t1 > 0.0 && t0 > 0.0).then_some((t0, t1))
    }

    fn corners(&self) -> [Vec3; 8] {
        let mut out = [Vec3::ZERO; 8];
        for (i, c) in out.iter_mut().enumerate() {
            let s = |b: usize| if i & (1 << b) == 0 { -1.0 } else { 1.0 };
            *c = self.centre
                + s(0) * self.half.x * self.axes[0]
                + s(1) * self.half.y * self.axes[1]
                + s(2) * self.half.z * self.axes[2];
        }
        out
    }
}

/// The box of parameters `p = [u, v, yaw, ln w, ln d, ln h]` on `support` (see the module docs):
/// footprint centre `origin + u e1 + v e2` on the plane.
fn cuboid_of(p: &[f64; 6], origin: Vec3, e1: Vec3, e2: Vec3, up: Vec3) -> Cuboid {
    let (s, c) = (p[2] as f32).sin_cos();
    let a1 = c * e1 + s * e2;
    let a2 = up.cross(a1).normalize();
    let half = Vec3::new((p[3] as f32).exp(), (p[4] as f32).exp(), (p[5] as f32).exp()) * 0.5;
    let foot = origin + p[0] as f32 * e1 + p[1] as f32 * e2;
    Cuboid { centre: foot + half.z * up, axes: [a1, a2, up], half, iou: 0.0 }
}

/// IoU on the grid of the cuboid's projected hull with the grid's mask cells.
struct Grid {
    x0: f32,
    y0: f32,
    step: f32,
    w: u32,
    h: u32,
    inside: Vec<bool>,
    area: usize,
}

impl Grid {
    fn new(mask: &Mask) -> Option<Self> {
        let b = mask.bounding_box()?;
        // A margin of a quarter of the box on each side, so a too large box costs IoU too.
        let (bw, bh) = (b.width() as f32, b.height() as f32);
        let (mx, my) = (0.25 * bw, 0.25 * bh);
        let step = ((bw + 2.0 * mx).max(bh + 2.0 * my) / GRID as f32).max(1.0);
        let (x0, y0) = (b.x0 as f32 - mx, b.y0 as f32 - my);
        let w = ((bw + 2.0 * mx) / step).ceil() as u32;
        let h = ((bh + 2.0 * my) / step).ceil() as u32;
        let mut inside = vec![false; (w * h) as usize];
        for j in 0..h {
            for i in 0..w {
                let (x, y) = (x0 + (i as f32 + 0.5) * step, y0 + (j as f32 + 0.5) * step);
                inside[(j * w + i) as usize] = mask.get_or_false(x.floor() as i64, y.floor() as i64);
            }
        }
        let area = inside.iter().filter(|b| **b).count();
        (area > 0).then_some(Self { x0, y0, step, w, h, inside, area })
    }

    fn iou(&self, c: &Cuboid, camera: &PinholeCamera) -> f32 {
        let mut pts = Vec::with_capacity(8);
        for p in c.corners() {
            if p.z <= 1e-3 {
                return 0.0;
            }
            match camera.project(p) {
                Some(q) => pts.push(q),
                None => return 0.0,
            }
        }
        let hull = crate::scene::planes::convex_hull(&pts);
        if hull.len() < 3 {
            return 0.0;
        }
        let n = hull.len();
        let (lo, hi) = hull
            .iter()
            .fold((Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY)), |(l, h), p| (l.min(*p), h.max(*p)));
        let mut hull_area = 0usize;
        let mut both = 0usize;
        // Cells of the grid inside the hull (all edges on one side); hull cells outside the grid
        // count to the union by the hull's exact area instead.
        let inside_hull = |q: Vec2| {
            let mut sign = 0.0f32;
            for k in 0..n {
                let (a, b) = (hull[k], hull[(k + 1) % n]);
                let c = (b - a).perp_dot(q - a);
                if c != 0.0 {
                    if sign == 0.0 {
                        sign = c.signum();
                    } else if c.signum() != sign {
                        return false;
                    }
                }
            }
            true
        };
        let (i0, i1) = (((lo.x - self.x0) / self.step).floor().max(0.0) as u32, ((hi.x - self.x0) / self.step).ceil());
        let (j0, j1) = (((lo.y - self.y0) / self.step).floor().max(0.0) as u32, ((hi.y - self.y0) / self.step).ceil());
        for j in j0..(j1.max(0.0) as u32).min(self.h) {
            for i in i0..(i1.max(0.0) as u32).min(self.w) {
                let q = Vec2::new(self.x0 + (i as f32 + 0.5) * self.step, self.y0 + (j as f32 + 0.5) * self.step);
                if inside_hull(q) {
                    hull_area += 1;
                    if self.inside[(j * self.w + i) as usize] {
                        both += 1;
                    }
                }
            }
        }
        // The hull's part outside the grid (a box far too large) is union too.
        let mut poly_area = 0.0f32;
        for k in 0..n {
            poly_area += hull[k].perp_dot(hull[(k + 1) % n]);
        }
        let poly_cells = (0.5 * poly_area.abs() / (self.step * self.step)) as usize;
        let hull_cells = hull_area.max(poly_cells);
        both as f32 / (self.area + hull_cells - both).max(1) as f32
    }
}

/// Nelder-Mead minimisation of `f` from `x0` with initial steps `step` (`iters` evaluations at
/// most).
fn nelder_mead(f: &dyn Fn(&[f64; 6]) -> f64, x0: [f64; 6], step: [f64; 6], iters: usize) -> ([f64; 6], f64) {
    let mut simplex: Vec<([f64; 6], f64)> = Vec::with_capacity(7);
    simplex.push((x0, f(&x0)));
    for k in 0..6 {
        let mut x = x0;
        x[k] += step[k];
        simplex.push((x, f(&x)));
    }
    let mut evals = 7;
    while evals < iters {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let worst = simplex[6];
        let mut centroid = [0.0; 6];
        for (x, _) in &simplex[..6] {
            for k in 0..6 {
                centroid[k] += x[k] / 6.0;
            }
        }
        let at = |t: f64| {
            let mut x = [0.0; 6];
            for k in 0..6 {
                x[k] = centroid[k] + t * (worst.0[k] - centroid[k]);
            }
            x
        };
        let r = at(-1.0);
        let fr = f(&r);
        evals += 1;
        if fr < simplex[0].1 {
            let e = at(-2.0);
            let fe = f(&e);
            evals += 1;
            simplex[6] = if fe < fr { (e, fe) } else { (r, fr) };
        } else if fr < simplex[5].1 {
            simplex[6] = (r, fr);
        } else {
            let c = at(0.5);
            let fc = f(&c);
            evals += 1;
            if fc < worst.1 {
                simplex[6] = (c, fc);
            } else {
                let best = simplex[0].0;
                for s in simplex.iter_mut().skip(1) {
                    for (v, b) in s.0.iter_mut().zip(best) {
                        *v = b + 0.5 * (*v - b);
                    }
                    s.1 = f(&s.0);
                }
                evals += 6;
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    simplex[0]
}

/// The box standing on `support` (normal = up, towards the camera) whose silhouette best
/// matches `mask`, starting at the mask's contact pixels. `None` for an empty mask or one whose
/// lowest pixels do not see the support.
pub fn fit_cuboid(mask: &Mask, camera: &PinholeCamera, support: &Plane) -> Option<Cuboid> {
    let grid = Grid::new(mask)?;
    let b = mask.bounding_box()?;
    let up = support.normal.normalize();
    // The footprint's start: where the bottom-centre pixel's ray meets the support.
    let bottom = Vec2::new(0.5 * (b.x0 + b.x1) as f32, b.y1 as f32 - 1.0);
    let ray = camera.unproject(bottom, 1.0);
    let z = support.intersect_ray(ray)?;
    let q = ray * z;
    // Plane basis: e1 = the camera's x-axis flattened onto the plane, e2 = up x e1 (away from
    // the camera for a camera looking forward).
    let e1 = (Vec3::X - Vec3::X.dot(up) * up).try_normalize()?;
    let e2 = up.cross(e1).normalize();
    let e2 = if e2.dot(q) < 0.0 { -e2 } else { e2 };
    let to_m = z / camera.fx;
    let width = (b.width() as f32 * to_m).max(1e-3);
    let height = (b.height() as f32 * to_m).max(1e-3);
    let cost = |p: &[f64; 6]| -> f64 { 1.0 - f64::from(grid.iou(&cuboid_of(p, q, e1, e2, up), camera)) };
    let mut best: Option<([f64; 6], f64)> = None;
    let mut side = f64::from(width);
    for k in 0..8 {
        let yaw = (f64::from(k) * 11.25).to_radians();
        // A square footprint as wide as the silhouette, its front edge at the contact.
        side = f64::from(width) / (yaw.cos().abs() + yaw.sin().abs());
        let x0 = [0.0, 0.5 * side, yaw, side.ln(), side.ln(), f64::from(height).ln()];
        let step = [0.2 * side, 0.2 * side, 0.2, 0.25, 0.25, 0.25];
        let r = nelder_mead(&cost, x0, step, 300);
        if best.is_none_or(|b| r.1 < b.1) {
            best = Some(r);
        }
    }
    // Two restarts from the best with smaller steps (a simplex that collapsed early).
    for shrink in [0.5, 0.25] {
        let (x, c) = best?;
        let step =
            [0.2 * side * shrink, 0.2 * side * shrink, 0.2 * shrink, 0.25 * shrink, 0.25 * shrink, 0.25 * shrink];
        let r = nelder_mead(&cost, x, step, 400);
        if r.1 < c {
            best = Some(r);
        }
    }
    let (p, c) = best?;
    let mut cub = cuboid_of(&p, q, e1, e2, up);
    cub.iou = (1.0 - c) as f32;
    Some(cub)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn a_box_on_a_table_is_found_from_its_silhouette() {
        // Camera 0.6 m above a table, looking 40 deg down; a 12 x 8 x 15 cm box turned 30 deg.
        let cam = PinholeCamera::new(500.0, 500.0, 160.0, 120.0, 320, 240);
        let pitch = 40f32.to_radians();
        let up = Vec3::new(0.0, -pitch.cos(), -pitch.sin());
        let support = Plane { normal: up, offset: 0.6 };
        let ground = camera_point_on(&support, &cam, Vec2::new(160.0, 150.0));
        let e1 = (Vec3::X - Vec3::X.dot(up) * up).normalize();
        let e2 = up.cross(e1).normalize();
        let e2 = if e2.dot(ground) < 0.0 { -e2 } else { e2 };
        let yaw = 30f32.to_radians();
        let a1 = yaw.cos() * e1 + yaw.sin() * e2;
        let truth = Cuboid {
            centre: ground + 0.075 * up,
            axes: [a1, up.cross(a1).normalize(), up],
            half: Vec3::new(0.06, 0.04, 0.075),
            iou: 1.0,
        };
        let mut mask = Mask::new(320, 240);
        for y in 0..240 {
            for x in 0..320 {
                if truth.ray_depths(&cam, Vec2::new(x as f32, y as f32)).is_some() {
                    mask.set(x, y, true);
                }
            }
        }
        let fit = fit_cuboid(&mask, &cam, &support).unwrap();
        println!("fit {fit:?}");
        assert!(fit.iou > 0.93, "iou {}", fit.iou);
        // Height and centre to a centimetre; footprint extents up to a swap of the axes.
        assert!((fit.half.z - 0.075).abs() < 0.01, "{:?}", fit.half);
        assert!((fit.centre - truth.centre).length() < 0.015, "{} vs {}", fit.centre, truth.centre);
        let (mut a, mut b) = (fit.half.x, fit.half.y);
        if a < b {
            std::mem::swap(&mut a, &mut b);
        }
        assert!((a - 0.06).abs() < 0.012 && (b - 0.04).abs() < 0.012, "{:?}", fit.half);
        // A disc is not a box: its fit explains it worse.
        let mut disc = Mask::new(320, 240);
        for y in 0..240u32 {
            for x in 0..320u32 {
                let (dx, dy) = (x as f32 - 160.0, y as f32 - 120.0);
                if dx * dx + dy * dy < 1600.0 {
                    disc.set(x, y, true);
                }
            }
        }
        let round = fit_cuboid(&disc, &cam, &support).unwrap();
        assert!(round.iou < fit.iou, "disc {} vs box {}", round.iou, fit.iou);
    }

    fn camera_point_on(plane: &Plane, cam: &PinholeCamera, px: Vec2) -> Vec3 {
        let ray = cam.unproject(px, 1.0);
        ray * plane.intersect_ray(ray).unwrap()
    }
}
