//! The scene as rigid bodies and supports, gravity, and the relation graph: which object rests
//! on which plane or object, and which pairs touch.
//!
//! Frames: everything is in the scene's frame, the input camera's OpenCV frame (metres), like
//! the poses. Heights are `up . p` with `up = -down` (so they grow upwards; a table below the
//! camera has negative height).
//!
//! Gravity ([`gravity`]): the normal of the largest floor or table plane, pointing away from the
//! camera's side (the camera looks at the top of what it stands on), else the camera's own
//! down axis (+y in OpenCV, i.e. a level camera).
//!
//! Support ([`relation_graph`]): an object rests on the highest support surface (a horizontal
//! plane, or the top of another object whose footprint overlaps its own) that lies between
//! [`RelationConfig::max_sink_m`] above and [`RelationConfig::max_gap_m`] below the object's
//! lowest point; among objects, the one lower down is the support (occlusion order is not
//! needed: a stacked object's bottom touches the top of the one below). Objects whose hulls come
//! within [`RelationConfig::touch_m`] of each other touch.

use crate::geom::hull::ConvexHull;
use crate::geom::plane::{ransac_plane, Plane};
use crate::geom::pose::Similarity;
use crate::scene::{AssetKind, Scene};
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// Where a body's mesh came from, which decides what the correction may change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Provenance {
    /// Lifted from one view (relief meshes, a model's single-view output): the sides the photo
    /// does not show are a guess, so they yield (are cut) where they would enter a support or a
    /// neighbour, and the collider is filled down to the support.
    Generated,
    /// A real model (the user's mesh, a CAD model): the shape is kept, only the pose moves.
    Model,
}

/// One movable object.
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    pub id: String,
    pub name: String,
    pub label: Option<u32>,
    /// Mesh vertices in the object's own frame (thinned for the hull).
    pub points: Vec<Vec3>,
    pub pose: Similarity,
    pub provenance: Provenance,
}

impl Body {
    /// Vertices in the scene frame.
    pub fn world_points(&self) -> Vec<Vec3> {
        self.points.iter().map(|p| self.pose.transform_point(*p)).collect()
    }

    /// Convex hull in the scene frame.
    pub fn world_hull(&self) -> Option<ConvexHull> {
        ConvexHull::from_points(&self.world_points())
    }
}

/// A static support surface (a fitted background plane).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SupportPlane {
    pub id: String,
    pub name: String,
    /// Unit normal pointing up (against gravity) for floors and tables; scene frame.
    pub plane: Plane,
    /// Floor or table: objects may rest on it.
    pub horizontal: bool,
    /// Area of the plane's mesh (m^2): the largest horizontal one sets gravity.
    pub area_m2: f32,
}

/// What a body rests on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", content = "index", rename_all = "snake_case")]
pub enum SupportRef {
    Plane(usize),
    Object(usize),
}

/// Thresholds of [`relation_graph`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelationConfig {
    /// A support may lie this far above the object's lowest point (the object sinks into it).
    pub max_sink_m: f32,
    /// ... or this far below it (the object floats above it).
    pub max_gap_m: f32,
    /// Hulls closer than this touch.
    pub touch_m: f32,
    /// A plane is horizontal when its normal is within this angle of gravity (degrees).
    pub horizontal_deg: f32,
}

impl Default for RelationConfig {
    fn default() -> Self {
        Self { max_sink_m: 0.05, max_gap_m: 0.10, touch_m: 0.003, horizontal_deg: 20.0 }
    }
}

/// The relation graph of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelationGraph {
    /// Unit gravity direction in the scene frame.
    pub down: Vec3,
    /// Where `down` came from: `"plane:<id>"` or `"camera"`.
    pub gravity_source: String,
    /// Per body: what it rests on (`None`: nothing found within the thresholds).
    pub supports: Vec<Option<SupportRef>>,
    /// Pairs of bodies `(i, j)`, `i < j`, whose hulls touch or overlap.
    pub touching: Vec<(usize, usize)>,
}

impl RelationGraph {
    /// Bodies in an order where every object comes after the object it rests on.
    pub fn support_order(&self) -> Vec<usize> {
        let n = self.supports.len();
        let depth = |mut i: usize| {
            let mut d = 0;
            while let Some(SupportRef::Object(j)) = self.supports[i] {
                d += 1;
                i = j;
                if d > n {
                    break;
                }
            }
            d
        };
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by_key(|&i| depth(i));
        order
    }
}

/// Gravity and its source (see the module doc).
pub fn gravity(planes: &[SupportPlane]) -> (Vec3, String) {
    match planes.iter().filter(|p| p.horizontal).max_by(|a, b| a.area_m2.total_cmp(&b.area_m2)) {
        Some(p) => (-p.plane.normal, format!("plane:{}", p.id)),
        None => (Vec3::Y, "camera".to_owned()),
    }
}

/// Height of the support surface `s` below the point `p` (along gravity), if it lies there.
pub fn surface_height(
    s: SupportRef,
    p: Vec3,
    down: Vec3,
    planes: &[SupportPlane],
    hulls: &[Option<ConvexHull>],
) -> Option<f32> {
    let up = -down;
    match s {
        SupportRef::Plane(i) => {
            let pl = &planes.get(i)?.plane;
            let den = pl.normal.dot(up);
            if den.abs() < 1e-6 {
                return None;
            }
            // p + t up lies on the plane.
            let t = -pl.signed_distance(p) / den;
            Some(up.dot(p) + t)
        }
        SupportRef::Object(j) => hulls.get(j)?.as_ref().map(|h| h.extent_along(up).1),
    }
}

/// Horizontal overlap of two hulls' footprints (projections along gravity): the share of the
/// smaller footprint's extent, from their extents along two horizontal axes.
fn footprint_overlap(a: &ConvexHull, b: &ConvexHull, down: Vec3) -> f32 {
    let u = down.any_orthonormal_vector();
    let v = down.cross(u);
    let mut share = 1.0f32;
    for axis in [u, v] {
        let (a0, a1) = a.extent_along(axis);
        let (b0, b1) = b.extent_along(axis);
        let inter = (a1.min(b1) - a0.max(b0)).max(0.0);
        let smaller = (a1 - a0).min(b1 - b0).max(1e-6);
        share = share.min(inter / smaller);
    }
    share
}

/// The relation graph of `bodies` on `planes` (module doc).
pub fn relation_graph(bodies: &[Body], planes: &[SupportPlane], config: &RelationConfig) -> RelationGraph {
    let (down, gravity_source) = gravity(planes);
    let hulls: Vec<Option<ConvexHull>> = bodies.iter().map(Body::world_hull).collect();
    relation_graph_with(&hulls, planes, down, gravity_source, config)
}

/// [`relation_graph`] for hulls already posed in the scene frame.
pub fn relation_graph_with(
    hulls: &[Option<ConvexHull>],
    planes: &[SupportPlane],
    down: Vec3,
    gravity_source: String,
    config: &RelationConfig,
) -> RelationGraph {
    let up = -down;
    let cos_h = config.horizontal_deg.to_radians().cos();
    let mut supports = vec![None; hulls.len()];
    for (i, hull) in hulls.iter().enumerate() {
        let Some(hull) = hull else { continue };
        let (low, high) = hull.extent_along(up);
        let centre_low = {
            let c = hull.vertices.iter().copied().sum::<Vec3>() / hull.vertices.len().max(1) as f32;
            c - up * (up.dot(c) - low)
        };
        let mut best: Option<(SupportRef, f32)> = None;
        let mut consider = |s: SupportRef, h: f32| {
            if h <= low + config.max_sink_m && h >= low - config.max_gap_m && best.is_none_or(|(_, bh)| h > bh) {
                best = Some((s, h));
            }
        };
        for (k, p) in planes.iter().enumerate() {
            if !p.horizontal || p.plane.normal.dot(up).abs() < cos_h {
                continue;
            }
            if let Some(h) = surface_height(SupportRef::Plane(k), centre_low, down, planes, hulls) {
                consider(SupportRef::Plane(k), h);
            }
        }
        for (j, other) in hulls.iter().enumerate() {
            let Some(other) = other else { continue };
            if j == i {
                continue;
            }
            let (olow, otop) = other.extent_along(up);
            // The support is lower down and its top is below this object's middle.
            if olow >= low || otop >= 0.5 * (low + high) || footprint_overlap(hull, other, down) < 0.3 {
                continue;
            }
            consider(SupportRef::Object(j), otop);
        }
        supports[i] = best.map(|(s, _)| s);
    }
    let mut touching = Vec::new();
    for i in 0..hulls.len() {
        for j in i + 1..hulls.len() {
            if let (Some(a), Some(b)) = (&hulls[i], &hulls[j]) {
                if hull_gap(a, b) <= config.touch_m {
                    touching.push((i, j));
                }
            }
        }
    }
    RelationGraph { down, gravity_source, supports, touching }
}

/// Separation of two hulls: the largest gap along any face normal of either (positive when
/// they are apart, a lower bound of their distance; negative when they overlap, minus the
/// smallest push along those normals that separates them).
pub fn hull_gap(a: &ConvexHull, b: &ConvexHull) -> f32 {
    widest_gap(a, b).map_or(f32::NEG_INFINITY, |g| g.gap)
}

/// Where [`hull_gap`] is found: along `axis` (a face normal of either hull, oriented from `a`
/// to `b`) `a` ends at `a_max` and `b` begins at `b_min`; `gap = b_min - a_max`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gap {
    pub axis: Vec3,
    pub a_max: f32,
    pub b_min: f32,
    pub gap: f32,
}

/// The face normal of either hull along which they are furthest apart (see [`hull_gap`]);
/// `None` when both have no faces.
pub fn widest_gap(a: &ConvexHull, b: &ConvexHull) -> Option<Gap> {
    let mut best: Option<Gap> = None;
    for (n, _) in a.planes.iter().chain(b.planes.iter()) {
        let (a0, a1) = a.extent_along(*n);
        let (b0, b1) = b.extent_along(*n);
        for g in [
            Gap { axis: *n, a_max: a1, b_min: b0, gap: b0 - a1 },
            Gap { axis: -*n, a_max: -a0, b_min: -b1, gap: a0 - b1 },
        ] {
            if best.is_none_or(|b| g.gap > b.gap) {
                best = Some(g);
            }
        }
    }
    best
}

/// Horizontal background planes of a scene are supports; walls are kept for gravity-free
/// reference. A background asset's plane is fitted to its mesh (RANSAC over its vertices, the
/// curtains along depth jumps are outliers); its label comes from the asset's name
/// (`background_floor_0`, `background_table_1`, ...).
pub fn support_planes(scene: &Scene) -> Vec<SupportPlane> {
    let mut out = Vec::new();
    for a in scene.assets.iter().filter(|a| a.kind == AssetKind::Background) {
        let name = a.name.to_ascii_lowercase();
        let horizontal = name.contains("floor") || name.contains("table");
        if !horizontal && !name.contains("wall") {
            continue;
        }
        let pts: Vec<Vec3> = a.mesh.positions.iter().map(|p| a.camera_from_object.transform_point(*p)).collect();
        let Some(plane) = ransac_plane(&pts, 0.002) else { continue };
        // Normals point towards the camera's side (the camera sees the plane's top).
        let plane = plane.oriented_to_camera();
        let area = a.mesh.area() * a.camera_from_object.scale * a.camera_from_object.scale;
        out.push(SupportPlane { id: a.id.clone(), name: a.name.clone(), plane, horizontal, area_m2: area });
    }
    out
}

/// The scene's foreground assets as bodies; `provenance(asset)` says which meshes are
/// generated.
pub fn bodies(scene: &Scene, provenance: impl Fn(&crate::scene::Asset) -> Provenance) -> Vec<Body> {
    scene
        .assets
        .iter()
        .filter(|a| a.kind == AssetKind::Foreground && !a.mesh.positions.is_empty())
        .map(|a| Body {
            id: a.id.clone(),
            name: a.name.clone(),
            label: a.label,
            points: a.mesh.positions.clone(),
            pose: a.camera_from_object,
            provenance: provenance(a),
        })
        .collect()
}
