//! The support under an object (issue 19, beyond the paper): the plane it stands on, from the
//! scene depth around its mask, and the refinement's contact term against it.
//!
//! A partial view leaves the scale and the depth of a known asset free along the viewing rays
//! in one direction: shrinking the model about its visible surface keeps both Chamfer halves
//! nearly as low (the hidden side has no target), and growing it into the table is hidden from
//! the camera. Objects rest on something; on the shared frames the refined poses' lowest points
//! were 7-28 mm under the table or 50 mm over it where the truth touches it within 1 mm
//! (`examples/layout_bias.rs --support`). With [`RefineConfig::support_weight`] > 0 the
//! refinement adds `w * h^2`, `h` the signed height of the posed model's lowest point over the
//! support plane, when the object rests on it ([`Support::new`]), else `w * min(h, 0)^2`
//! (nothing sinks into the support). A resting object is also refined from its stable poses
//! (faces of its hull that hold its centre of mass, set on the plane): the paper's restarts
//! over all rotations leave near-symmetric objects tilted into the table, and the refinement
//! is local.

use super::config::RefineConfig;
use crate::geom::camera::{PinholeCamera, MIN_DEPTH_M};
use crate::geom::depth::DepthImage;
use crate::geom::hull::ConvexHull;
use crate::geom::plane::{ransac_plane, Plane};
use crate::geom::pose::Similarity;
use glam::{Quat, Vec2, Vec3};

/// Fewest background depth pixels a support plane is fitted to.
const MIN_SUPPORT_PIXELS: usize = 100;
/// Points sampled for the RANSAC fit (a regular subset of the window's).
const MAX_FIT_POINTS: usize = 4000;

/// The plane an instance stands on: the dominant plane (RANSAC, inlier band 5 mm or 0.5 % of the
/// depth, whichever is larger) of the scene depth at background pixels (`background[i]`: no
/// instance) in a window over the mask's lower half and below it (the mask's bounding box
/// widened by half its width on each side, from its middle row down to three quarters of its
/// height below it: in a photo the surface an object stands on shows around and under its
/// bottom; grown twice and four times as far while that finds no plane). Oriented towards the
/// camera. `None` when no window has 100 background pixels with depth of which the plane holds
/// a third, with the instance's own depth mostly on the plane's camera side.
pub fn support_plane(
    depth: &DepthImage,
    camera: &PinholeCamera,
    instance_mask: &[bool],
    background: &[bool],
) -> Option<Plane> {
    let (w, h) = (depth.width as usize, depth.height as usize);
    if instance_mask.len() != w * h || background.len() != w * h {
        return None;
    }
    let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0, usize::MAX, 0);
    for (i, _) in instance_mask.iter().enumerate().filter(|(_, &m)| m) {
        let (x, y) = (i % w, i / w);
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x0 > x1 {
        return None;
    }
    let (bw, bh) = (x1 - x0 + 1, y1 - y0 + 1);
    let at = |i: usize| {
        let d = depth.depth_m[i];
        (d > MIN_DEPTH_M && d.is_finite()).then(|| camera.unproject(Vec2::new((i % w) as f32, (i / w) as f32), d))
    };
    let own: Vec<Vec3> = instance_mask.iter().enumerate().filter(|(_, &m)| m).filter_map(|(i, _)| at(i)).collect();
    if own.is_empty() {
        return None;
    }
    // The window grows (x2, x4) while it shows too little of a plane: neighbours may cover it.
    [1, 2, 4].into_iter().find_map(|k| {
        let (wx0, wx1) = (x0.saturating_sub(k * bw / 2), (x1 + k * bw / 2).min(w - 1));
        let (wy0, wy1) = ((y0 + y1) / 2, (y1 + k * 3 * bh / 4).min(h - 1));
        let window: Vec<Vec3> = (wy0..=wy1)
            .flat_map(|y| (wx0..=wx1).map(move |x| y * w + x))
            .filter(|&i| background[i] && !instance_mask[i])
            .filter_map(at)
            .collect();
        fit_support(&window, &own)
    })
}

/// The dominant plane of `window` (see [`support_plane`]) when it holds a third of the points
/// and the instance's points `own` lie mostly on its camera side.
fn fit_support(window: &[Vec3], own: &[Vec3]) -> Option<Plane> {
    if window.len() < MIN_SUPPORT_PIXELS {
        return None;
    }
    let stride = window.len().div_ceil(MAX_FIT_POINTS);
    let sample: Vec<Vec3> = window.iter().copied().step_by(stride).collect();
    let mut zs: Vec<f32> = sample.iter().map(|p| p.z).collect();
    zs.sort_by(f32::total_cmp);
    let tol = (0.005 * zs[zs.len() / 2]).max(0.005);
    let plane = ransac_plane(&sample, tol)?.oriented_to_camera();
    let inliers = sample.iter().filter(|p| plane.signed_distance(**p).abs() <= tol).count();
    if 3 * inliers < sample.len() {
        return None;
    }
    let above = own.iter().filter(|&&p| plane.signed_distance(p) > 0.0).count();
    (2 * above > own.len()).then_some(plane)
}

/// The support of one run: the plane, whether the object rests on it, and the model's stable
/// faces (object-frame outward normals) when it does.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Support {
    pub(super) plane: Plane,
    pub(super) resting: bool,
    pub(super) stable_normals: Vec<Vec3>,
}

/// Faces of the hull within this angle (cosine) are one face.
const COPLANAR_COS: f32 = 0.9995;
/// A start within this angle (radians, 2 degrees) of a stable pose is not snapped.
const MIN_SNAP_RAD: f32 = 0.035;

impl Support {
    /// `resting` when its lowest observed point (2nd percentile of `target`'s heights over the
    /// plane, robust to a few mixed pixels) is within [`RefineConfig::support_contact_m`] of the
    /// plane, or, with the scene's depth, mask and camera, unless its mask's lower boundary
    /// shows it standing on another object ([`something_under`]: its bottom hidden by an
    /// occluder is no evidence either way, and an object rests on something). `model` are the
    /// object-frame model points (for the stable faces).
    pub(super) fn new(
        plane: Plane,
        target: &[Vec3],
        model: &[Vec3],
        scene: Option<(&DepthImage, &[bool], &PinholeCamera)>,
        rc: &RefineConfig,
    ) -> Option<Self> {
        if target.is_empty() {
            return None;
        }
        let mut heights: Vec<f32> = target.iter().map(|&p| plane.signed_distance(p)).collect();
        heights.sort_by(f32::total_cmp);
        let low = heights[heights.len() / 50];
        let resting = low < rc.support_contact_m || scene.is_some_and(|s| !something_under(&plane, s));
        let stable_normals = if resting { stable_normals(model) } else { Vec::new() };
        Some(Self { plane, resting, stable_normals })
    }

    /// Starts in the object's stable poses on the support: each of its `faces` largest stable
    /// faces down, at `yaws` turns about the plane's normal, at `scale`, its centre `centre`
    /// (object frame) behind the target's centroid by the model's mean radius along the viewing
    /// ray, then moved along the normal onto the plane.
    pub(super) fn stable_starts(
        &self,
        faces: usize,
        yaws: usize,
        scale: f32,
        target_centroid: Vec3,
        centre: Vec3,
        model: &[Vec3],
    ) -> Vec<Similarity> {
        if !self.resting || model.is_empty() {
            return Vec::new();
        }
        let down = -self.plane.normal;
        let radius = model.iter().map(|p| (*p - centre).length()).sum::<f32>() / model.len() as f32;
        let c = target_centroid + target_centroid.normalize_or(Vec3::Z) * (scale * radius);
        let mut out = Vec::new();
        for &m in self.stable_normals.iter().take(faces) {
            let base = Quat::from_rotation_arc(m, down);
            for k in 0..yaws {
                let yaw = Quat::from_axis_angle(self.plane.normal, std::f32::consts::TAU * k as f32 / yaws as f32);
                let rotation = (yaw * base).normalize();
                out.push(self.dropped(Similarity::new(rotation, c - scale * (rotation * centre), scale), model));
            }
        }
        out
    }

    /// `start` turned (about its centre `start(centre)`) by the least rotation that sets its
    /// nearest stable face on the support, then moved along the plane's normal so that its
    /// lowest point touches it; `None` when the object does not rest on the support, has no
    /// stable face, or already stands on one (within 2 degrees).
    pub(super) fn snapped(&self, start: Similarity, centre: Vec3, model: &[Vec3]) -> Option<Similarity> {
        if !self.resting {
            return None;
        }
        let down = -self.plane.normal;
        let (cos, m) = self
            .stable_normals
            .iter()
            .map(|&m| ((start.rotation * m).dot(down), m))
            .max_by(|a, b| a.0.total_cmp(&b.0))?;
        if cos.clamp(-1.0, 1.0).acos() < MIN_SNAP_RAD {
            return None;
        }
        let turn = Quat::from_rotation_arc((start.rotation * m).normalize(), down);
        let c = start.transform_point(centre);
        let rotation = (turn * start.rotation).normalize();
        Some(self.dropped(Similarity::new(rotation, c - start.scale * (rotation * centre), start.scale), model))
    }

    /// `pose` moved along the plane's normal until the posed `model`'s lowest point is on it.
    fn dropped(&self, mut pose: Similarity, model: &[Vec3]) -> Similarity {
        let low =
            model.iter().map(|&x| self.plane.signed_distance(pose.transform_point(x))).fold(f32::INFINITY, f32::min);
        if low.is_finite() {
            pose.translation -= low * self.plane.normal;
        }
        pose
    }

    /// The contact term at the posed model points `p`: its value, and its gradient added to
    /// `g` (at the lowest point only).
    pub(super) fn term(&self, weight: f32, p: &[Vec3], g: &mut [Vec3]) -> f32 {
        let Some((i, h)) =
            p.iter().map(|&q| self.plane.signed_distance(q)).enumerate().min_by(|a, b| a.1.total_cmp(&b.1))
        else {
            return 0.0;
        };
        let r = if self.resting { h } else { h.min(0.0) };
        g[i] += (2.0 * weight * r) * self.plane.normal;
        weight * r * r
    }
}

/// Whether the object stands on something other than the plane: along its mask's lower
/// boundary (each mask pixel whose next two pixels below are outside the mask), the scene at
/// the second of them either
/// lies on the plane (within 1 cm: the object touches the support, or the support shows in
/// front of it), is nearer than the object's pixel above it by more than 1 cm plus 1 % of its
/// depth (an occluder in front: no evidence), or is at the object's depth and more than 1 cm
/// over the plane (another object it touches from above: stacked). Stacked when such pixels
/// are at least a tenth of the boundary and outnumber those on the plane.
fn something_under(plane: &Plane, (depth, mask, camera): (&DepthImage, &[bool], &PinholeCamera)) -> bool {
    let (w, h) = (depth.width as i64, depth.height as i64);
    let inside = |x: i64, y: i64| x >= 0 && y >= 0 && x < w && y < h && mask[(y * w + x) as usize];
    let point = |x: i64, y: i64| depth.valid_at(x, y).map(|d| camera.unproject(Vec2::new(x as f32, y as f32), d));
    let (mut boundary, mut on_plane, mut on_other) = (0usize, 0usize, 0usize);
    for y in 1..h - 2 {
        for x in 0..w {
            if !inside(x, y) || inside(x, y + 1) || inside(x, y + 2) {
                continue;
            }
            boundary += 1;
            let (Some(nb), Some(own)) = (point(x, y + 2), point(x, y - 1).or_else(|| point(x, y))) else { continue };
            let hp = plane.signed_distance(nb);
            if hp.abs() <= 0.01 {
                on_plane += 1;
            } else if nb.z < own.z - (0.01 + 0.01 * own.z) {
                // An occluder in front: says nothing.
            } else if hp > 0.01 && (nb.z - own.z).abs() <= 0.01 + 0.01 * own.z {
                on_other += 1;
            }
        }
    }
    on_other * 10 >= boundary.max(1) && on_other > on_plane
}

/// Outward normals of the faces of the points' convex hull that the body can rest on: the
/// projection of the hull's centre of mass onto the face lies inside it (coplanar hull
/// triangles merged into one face); largest face first.
fn stable_normals(points: &[Vec3]) -> Vec<Vec3> {
    let Some(hull) = ConvexHull::from_points(points) else { return Vec::new() };
    let com = hull.mass_properties().center_of_mass;
    // Group the triangles by plane: (normal, offset, triangles, area).
    let mut faces: Vec<(Vec3, f32, Vec<usize>, f32)> = Vec::new();
    for (t, &(n, d)) in hull.planes.iter().enumerate() {
        let [a, b, c] = hull.triangles[t].map(|i| hull.vertices[i as usize]);
        let area = 0.5 * (b - a).cross(c - a).length();
        match faces.iter_mut().find(|f| f.0.dot(n) > COPLANAR_COS) {
            Some(f) => {
                f.2.push(t);
                f.3 += area;
            }
            None => faces.push((n, d, vec![t], area)),
        }
    }
    let mut stable: Vec<(Vec3, f32)> = faces
        .into_iter()
        .filter(|(n, d, tris, _)| {
            let q = com - (n.dot(com) + d) * *n;
            tris.iter().any(|&t| {
                let [a, b, c] = hull.triangles[t].map(|i| hull.vertices[i as usize]);
                let inside = |u: Vec3, v: Vec3| (v - u).cross(q - u).dot(*n) >= 0.0;
                inside(a, b) && inside(b, c) && inside(c, a)
            })
        })
        .map(|(n, _, _, area)| (n, area))
        .collect();
    stable.sort_by(|a, b| b.1.total_cmp(&a.1));
    stable.into_iter().map(|(n, _)| n).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> PinholeCamera {
        PinholeCamera::new(500.0, 500.0, 80.0, 60.0, 160, 120)
    }

    /// A table 0.8 m below a camera pitched down: depth of the plane `y = 0.3` rotated.
    fn table_depth(cam: &PinholeCamera, plane: Plane) -> DepthImage {
        let mut d = vec![0.0; (cam.width * cam.height) as usize];
        for y in 0..cam.height {
            for x in 0..cam.width {
                let ray = cam.unproject(Vec2::new(x as f32, y as f32), 1.0);
                if let Some(t) = plane.intersect_ray(ray) {
                    d[(y * cam.width + x) as usize] = t * ray.z;
                }
            }
        }
        DepthImage { width: cam.width, height: cam.height, depth_m: d }
    }

    #[test]
    fn the_plane_under_a_mask_is_found_and_faces_the_camera() {
        let cam = camera();
        let n = Vec3::new(0.0, -0.8, -0.6).normalize();
        let truth = Plane { normal: n, offset: 0.5 };
        let mut depth = table_depth(&cam, truth);
        let mut mask = vec![false; depth.depth_m.len()];
        for y in 30..70 {
            for x in 60..100 {
                let i = y * 160 + x;
                mask[i] = true;
                depth.depth_m[i] *= 0.97; // the object, in front of the table
            }
        }
        let background: Vec<bool> = mask.iter().map(|m| !m).collect();
        let p = support_plane(&depth, &cam, &mask, &background).expect("a plane");
        assert!(p.normal.dot(n) > 0.999, "{:?}", p.normal);
        assert!((p.offset - 0.5).abs() < 1e-3, "{}", p.offset);
        // Nothing to stand on: no background in the window.
        assert!(support_plane(&depth, &cam, &mask, &vec![false; mask.len()]).is_none());
        // The instance behind the plane: not its support.
        for (d, &m) in depth.depth_m.iter_mut().zip(&mask) {
            if m {
                *d *= 1.2;
            }
        }
        assert!(support_plane(&depth, &cam, &mask, &background).is_none());
    }

    #[test]
    fn the_term_pulls_a_resting_object_down_and_keeps_a_stacked_one_out_of_the_table() {
        let plane = Plane { normal: Vec3::Y * -1.0, offset: 0.5 }; // y = 0.5 is the table; up is -y
        let rc = RefineConfig { support_contact_m: 0.02, ..RefineConfig::default() };
        let floating = [Vec3::new(0.0, 0.49, 1.0), Vec3::new(0.0, 0.40, 1.0)]; // 1 cm over the table
        let resting = Support::new(plane, &floating, &[], None, &rc).expect("support");
        assert!(resting.resting);
        let mut g = [Vec3::ZERO; 2];
        let v = resting.term(2.0, &floating, &mut g);
        assert!((v - 2.0 * 0.01 * 0.01).abs() < 1e-7, "{v}");
        // Gradient descent moves the lowest point down (+y), onto the table.
        assert!(g[0].y < 0.0 && g[1] == Vec3::ZERO, "{g:?}");
        let high = [Vec3::new(0.0, 0.30, 1.0), Vec3::new(0.0, 0.20, 1.0)]; // 20 cm up: on something else
        let stacked = Support::new(plane, &high, &[], None, &rc).expect("support");
        assert!(!stacked.resting);
        let mut g = [Vec3::ZERO; 2];
        assert_eq!(stacked.term(2.0, &high, &mut g), 0.0);
        let sunk = [Vec3::new(0.0, 0.52, 1.0)];
        let mut g = [Vec3::ZERO];
        assert!(stacked.term(2.0, &sunk, &mut g) > 0.0);
        assert!(g[0].y > 0.0, "pushed up (-y) by descent: {g:?}");
    }

    #[test]
    fn a_tilted_box_is_snapped_onto_its_face() {
        // A 4 x 2 x 1 box (object frame), its centre at the origin.
        let mut model = Vec::new();
        for i in 0..=8 {
            for j in 0..=4 {
                for k in 0..=2 {
                    let p = Vec3::new(i as f32 / 2.0 - 2.0, j as f32 / 2.0 - 1.0, k as f32 / 2.0 - 0.5);
                    if p.x.abs() == 2.0 || p.y.abs() == 1.0 || p.z.abs() == 0.5 {
                        model.push(p * 0.01);
                    }
                }
            }
        }
        let normals = stable_normals(&model);
        assert_eq!(normals.len(), 6, "{normals:?}");
        let plane = Plane { normal: -Vec3::Y, offset: 0.5 };
        let rc = RefineConfig::default();
        let support = Support::new(plane, &[Vec3::new(0.0, 0.49, 1.0)], &model, None, &rc).expect("support");
        // Tilted 20 degrees about the camera's z axis, floating.
        let tilt = Quat::from_rotation_z(20f32.to_radians());
        let start = Similarity::new(tilt, Vec3::new(0.0, 0.45, 1.0), 1.0);
        let snapped = support.snapped(start, Vec3::ZERO, &model).expect("snapped");
        let up = snapped.rotation * Vec3::Y;
        assert!(up.dot(Vec3::Y).abs() > 0.9999, "a face down: {up}");
        assert!((snapped.translation - Vec3::new(0.0, 0.49, 1.0)).length() < 1e-4, "{}", snapped.translation);
        // Standing on a face already: nothing to snap.
        assert!(support.snapped(snapped, Vec3::ZERO, &model).is_none());
    }

    /// A box on the table, and a smaller box on that box, seen from 45 degrees above: the
    /// lower box rests on the table plane, the upper one stands on the lower box.
    #[test]
    fn a_box_on_a_box_stands_on_it_and_the_box_under_it_on_the_table() {
        use crate::geom::mesh::Mesh;
        use crate::geom::raster::{render_depth, RasterObject};
        let cam = PinholeCamera::new(300.0, 300.0, 80.0, 60.0, 160, 120);
        // World: table top z = 0, up +z; the camera at (0, -0.5, 0.5) looking at the origin.
        let eye = Vec3::new(0.0, -0.5, 0.5);
        let f = (-eye).normalize();
        let r = f.cross(Vec3::Z).normalize();
        let d = f.cross(r);
        let rows = [r.x, r.y, r.z, d.x, d.y, d.z, f.x, f.y, f.z];
        let rot = Similarity::from_rotation_rows(rows, Vec3::ZERO, 1.0);
        let cam_from_world = Similarity::new(rot.rotation, -rot.transform_point(eye), 1.0);
        let at = |c: Vec3| cam_from_world.compose(&Similarity::new(Quat::IDENTITY, c, 1.0));
        let (table, lower, upper) = (
            Mesh::cuboid(Vec3::new(0.6, 0.6, 0.01)),
            Mesh::cuboid(Vec3::new(0.06, 0.06, 0.03)),
            Mesh::cuboid(Vec3::new(0.03, 0.03, 0.02)),
        );
        let out = render_depth(
            &cam,
            &[
                RasterObject { mesh: &table, camera_from_object: at(Vec3::new(0.0, 0.0, -0.01)), label: 0 },
                RasterObject { mesh: &lower, camera_from_object: at(Vec3::new(0.0, 0.0, 0.03)), label: 1 },
                RasterObject { mesh: &upper, camera_from_object: at(Vec3::new(0.0, 0.0, 0.08)), label: 2 },
            ],
        );
        let background = out.labels.mask(0);
        let rc = RefineConfig::default();
        let w = cam.width as usize;
        let target_of = |mask: &[bool]| -> Vec<Vec3> {
            mask.iter()
                .enumerate()
                .filter(|(_, &m)| m)
                .map(|(i, _)| cam.unproject(Vec2::new((i % w) as f32, (i / w) as f32), out.depth.depth_m[i]))
                .collect()
        };
        let (lower_mask, upper_mask) = (out.labels.mask(1), out.labels.mask(2));
        assert!(upper_mask.iter().filter(|&&m| m).count() > 100, "the upper box is seen");
        let plane = support_plane(&out.depth, &cam, &lower_mask, &background).expect("the table under the lower box");
        let up = cam_from_world.transform_normal(Vec3::Z);
        assert!(plane.normal.dot(up) > 0.999, "the table's normal: {:?} vs {up}", plane.normal);
        assert!(plane.signed_distance(cam_from_world.transform_point(Vec3::ZERO)).abs() < 1e-3);
        let lower = Support::new(plane, &target_of(&lower_mask), &[], Some((&out.depth, &lower_mask, &cam)), &rc);
        assert!(lower.expect("support").resting, "the lower box rests on the table");
        // The upper box, with the table's plane: stacked on the lower box.
        let upper = Support::new(plane, &target_of(&upper_mask), &[], Some((&out.depth, &upper_mask, &cam)), &rc);
        assert!(!upper.expect("support").resting, "the upper box stands on the lower one");
    }
}
