//! The drop test (issue 16, item 3): a scene checked with a real physics engine, rapier3d.
//!
//! Every foreground object becomes a dynamic rigid body whose collider is its convex hull (the
//! collider of core's contact metrics, [`zeroscene_core::physics::measure`]: the hull of the
//! posed mesh, filled down to the support for generated meshes), with the mass of that hull at
//! the density of its label ([`density_for_label`]). Each support plane (floor, table, wall)
//! is a static box: the plane's footprint (its mesh's inliers, along their principal axes, plus
//! a margin) and [`DropConfig::plane_thickness_m`] behind the plane, so a table does not extend
//! under the objects on the floor beside it the way a halfspace would. Gravity is 9.81 m/s^2
//! along the scene's down direction (core's relation graph: the largest floor or table's
//! normal, else the camera's +y). Objects start at rest where the scene puts them; after
//! [`DropConfig::seconds`] the report gives each one's drift (translation of its centre of mass,
//! rotation angle) beside the static metrics. A scene that stands drifts by nothing.
//!
//! Solver choices (rapier's defaults otherwise): a fixed step of 1/240 s (2 s is 480 steps; at
//! rapier's 1/60 s a 5 cm object moves a tenth of its size per step when it topples), 8 solver
//! iterations (stacks), friction 0.8 and restitution 0.05 on every collider (wood or plastic on
//! wood), `length_unit` 0.1 (tabletop objects are decimetres: rapier's slop and prediction
//! distances shrink to 0.5 and 2 mm) and no contact recycling (a pair that moved less than its
//! recycle distance would keep stale contacts, which for small objects is most of a fall).
//! Each hull is given to rapier as columns along gravity ([`DropConfig::collider_columns`]):
//! parry's polyhedron contact keeps only four vertices of a face.
//! Objects with nothing under them fall: they stay in the report, marked unsupported.

use glam::{Mat3, Quat, Vec3};
use rapier3d::prelude as rp;
use serde::Serialize;
use zeroscene_core::physics::{density_for_label, measure, ConvexHull, Provenance, SettleConfig, SupportPlane};
use zeroscene_core::scene::{Asset, AssetKind, Scene};

/// Settings of [`drop_test`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DropConfig {
    /// Simulated time (seconds).
    pub seconds: f32,
    /// Steps per second.
    pub rate_hz: f32,
    pub gravity_m_s2: f32,
    pub friction: f32,
    pub restitution: f32,
    pub solver_iterations: usize,
    /// Each object's hull goes to rapier as `n` x `n` columns along gravity
    /// ([`ConvexHull::columns`]), 1 for the plain hull. parry 0.31 takes the first four vertices
    /// of a face as its contact patch: a hull whose base is one face of many vertices (revolved
    /// and filled-down generated objects) rested on a sliver of its rim and rocked; with 4 x 4
    /// columns each piece's share of the base is small, so the contact covers the whole base.
    pub collider_columns: usize,
    /// Thickness of the static box behind each support plane (metres).
    pub plane_thickness_m: f32,
    /// Added on every side of a plane's footprint (metres).
    pub plane_margin_m: f32,
    /// What passes (the "done when").
    pub thresholds: Thresholds,
}

impl Default for DropConfig {
    fn default() -> Self {
        Self {
            seconds: 2.0,
            rate_hz: 240.0,
            gravity_m_s2: 9.81,
            friction: 0.8,
            restitution: 0.05,
            solver_iterations: 8,
            collider_columns: 4,
            plane_thickness_m: 0.1,
            plane_margin_m: 0.05,
            thresholds: Thresholds::default(),
        }
    }
}

/// Per-object limits: an object is `ok` when it is supported and within all of them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Thresholds {
    /// Into its support, and into any other object (metres).
    pub max_penetration_m: f32,
    /// Above its support (metres).
    pub max_gap_m: f32,
    pub max_drift_m: f32,
    pub max_drift_deg: f32,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self { max_penetration_m: 0.002, max_gap_m: 0.005, max_drift_m: 0.01, max_drift_deg: 3.0 }
    }
}

/// One object's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DropObject {
    pub id: String,
    pub name: String,
    /// Class used for the density (from the name `foreground_<label>_<n>`).
    pub label: String,
    pub provenance: Provenance,
    /// Something (a plane or an object) lies under it within the relation graph's thresholds.
    pub supported: bool,
    /// Asset id of its support.
    pub rests_on: Option<String>,
    /// Whether it has a collider (a mesh with volume); without one it is not simulated.
    pub simulated: bool,
    pub density_kg_m3: f32,
    pub volume_m3: f32,
    pub mass_kg: f32,
    /// Static metrics before the drop (core's `measure`), metres.
    pub support_penetration_m: f32,
    pub floating_gap_m: f32,
    pub max_pair_penetration_m: f32,
    /// How far its centre of mass moved (metres; `None` when not simulated).
    pub drift_m: Option<f32>,
    /// Its rotation's angle (degrees).
    pub drift_deg: Option<f32>,
    /// Its drift along gravity (metres, positive downwards).
    pub drop_m: Option<f32>,
    /// Speed at the end (m/s).
    pub final_speed_m_s: Option<f32>,
    /// Slower than 1 cm/s at the end.
    pub at_rest: bool,
    pub ok: bool,
}

/// One static plane.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DropSupport {
    pub id: String,
    pub name: String,
    pub horizontal: bool,
    /// Unit normal (towards the camera's side) and offset: `n . p + d = 0`.
    pub normal: [f32; 3],
    pub offset: f32,
    /// Half sizes of its static box (metres): along the footprint's two axes, and thickness.
    pub box_half_extents: [f32; 3],
}

/// The drop test of one scene.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DropReport {
    pub engine: String,
    pub config: DropConfig,
    pub dt_s: f32,
    pub steps: usize,
    pub gravity_down: [f32; 3],
    pub gravity_source: String,
    pub supports: Vec<DropSupport>,
    pub objects: Vec<DropObject>,
    /// Every object ok.
    pub all_ok: bool,
    pub max_drift_m: f32,
    pub max_drift_deg: f32,
}

/// Why a scene cannot be tested.
#[derive(Debug, thiserror::Error)]
pub enum DropError {
    #[error("the scene has no foreground objects (nothing to drop)")]
    NoObjects,
    #[error("bad drop-test settings: {0}")]
    Config(String),
}

fn rv(v: Vec3) -> rp::Vector {
    rp::Vector::new(v.x, v.y, v.z)
}

fn gv(v: rp::Vector) -> Vec3 {
    Vec3::new(v.x, v.y, v.z)
}

/// The class in a pipeline object's name `foreground_<label>_<n>` (else the whole name).
pub fn label_of_name(name: &str) -> String {
    let rest = name.strip_prefix("foreground_").unwrap_or(name);
    match rest.rsplit_once('_') {
        Some((label, n)) if !label.is_empty() && n.chars().all(|c| c.is_ascii_digit()) => label.to_owned(),
        _ => rest.to_owned(),
    }
}

/// Static box of a support plane: (centre, rotation with columns (a, b, n), half extents).
fn plane_box(plane: &SupportPlane, asset: Option<&Asset>, config: &DropConfig) -> (Vec3, Quat, Vec3) {
    let n = plane.plane.normal.normalize_or(Vec3::Y);
    let on_plane = |p: Vec3| p - n * plane.plane.signed_distance(p);
    let mut pts: Vec<Vec3> = asset
        .map(|a| {
            a.mesh
                .positions
                .iter()
                .map(|p| a.camera_from_object.transform_point(*p))
                .filter(|p| plane.plane.signed_distance(*p).abs() <= 0.01)
                .map(on_plane)
                .collect()
        })
        .unwrap_or_default();
    if pts.len() < 3 {
        // No mesh to bound it: a large square around the plane's closest point to the camera.
        let c = on_plane(Vec3::ZERO);
        let u = n.any_orthonormal_vector();
        let v = n.cross(u);
        pts = vec![c + 5.0 * (u + v), c - 5.0 * (u + v), c + 5.0 * (u - v), c - 5.0 * (u - v)];
    }
    let mean = pts.iter().copied().sum::<Vec3>() / pts.len() as f32;
    let u = n.any_orthonormal_vector();
    let v = n.cross(u);
    let (mut cuu, mut cvv, mut cuv) = (0.0f32, 0.0f32, 0.0f32);
    for p in &pts {
        let d = *p - mean;
        let (x, y) = (d.dot(u), d.dot(v));
        cuu += x * x;
        cvv += y * y;
        cuv += x * y;
    }
    let theta = 0.5 * (2.0 * cuv).atan2(cuu - cvv);
    let a = (u * theta.cos() + v * theta.sin()).normalize_or(u);
    let b = n.cross(a);
    let ext = |axis: Vec3| {
        pts.iter()
            .map(|p| axis.dot(*p - mean))
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), x| (lo.min(x), hi.max(x)))
    };
    let (a0, a1) = ext(a);
    let (b0, b1) = ext(b);
    let half = Vec3::new(
        0.5 * (a1 - a0) + config.plane_margin_m,
        0.5 * (b1 - b0) + config.plane_margin_m,
        0.5 * config.plane_thickness_m,
    );
    let centre = mean + a * (0.5 * (a0 + a1)) + b * (0.5 * (b0 + b1)) - n * (0.5 * config.plane_thickness_m);
    (centre, Quat::from_mat3(&Mat3::from_cols(a, b, n)), half)
}

/// The collider of a posed hull as rapier takes it, relative to its centre of mass `com`: a
/// compound of its columns along `down` ([`DropConfig::collider_columns`]), each a convex mesh
/// (or rapier's own hull of the piece's vertices where parry refuses the mesh).
fn rapier_collider(hull: &ConvexHull, com: Vec3, down: Vec3, columns: usize) -> Option<rp::ColliderBuilder> {
    let shape = |h: &ConvexHull| {
        let local: Vec<rp::Vector> = h.vertices.iter().map(|p| rv(*p - com)).collect();
        rp::SharedShape::convex_mesh(local.clone(), &h.triangles).or_else(|| rp::SharedShape::convex_hull(&local))
    };
    let pieces: Vec<rp::SharedShape> = hull.columns(down, columns).iter().filter_map(shape).collect();
    match pieces.len() {
        0 => None,
        1 => pieces.into_iter().next().map(rp::ColliderBuilder::new),
        _ => Some(rp::ColliderBuilder::compound(pieces.into_iter().map(|s| (rp::Pose::IDENTITY, s)).collect())),
    }
}

/// The drop test of `scene` (module doc); `provenance(asset)` says which meshes are generated
/// (their colliders are filled down to their support, as in core's metrics).
///
/// # Errors
/// [`DropError::NoObjects`] for a scene without foreground objects, [`DropError::Config`] for
/// a non-positive duration or rate.
pub fn drop_test(
    scene: &Scene,
    provenance: &dyn Fn(&Asset) -> Provenance,
    config: &DropConfig,
) -> Result<DropReport, DropError> {
    if !(config.seconds.is_finite() && config.seconds > 0.0 && config.seconds <= 600.0) {
        return Err(DropError::Config(format!("seconds must be in (0, 600], got {}", config.seconds)));
    }
    if !(config.rate_hz.is_finite() && config.rate_hz >= 10.0) {
        return Err(DropError::Config(format!("rate must be >= 10 Hz, got {}", config.rate_hz)));
    }
    if !scene.assets.iter().any(|a| a.kind == AssetKind::Foreground && !a.mesh.positions.is_empty()) {
        return Err(DropError::NoObjects);
    }
    let report = measure(scene, provenance, &SettleConfig::default());
    let down = report.graph.down.normalize_or(Vec3::Y);
    let dt = 1.0 / config.rate_hz;
    let steps = (config.seconds * config.rate_hz).round().max(1.0) as usize;

    let mut world = rp::PhysicsWorld::new();
    world.gravity = rv(down * config.gravity_m_s2);
    world.integration_parameters.dt = dt;
    world.integration_parameters.num_solver_iterations = config.solver_iterations.max(1);
    world.integration_parameters.length_unit = 0.1;
    world.integration_parameters.contact_recycling = false;

    let mut supports = Vec::new();
    for plane in &report.supports {
        let asset = scene.assets.iter().find(|a| a.id == plane.id);
        let (centre, rot, half) = plane_box(plane, asset, config);
        let pose = rp::Pose::from_parts(rv(centre), rp::Rotation::from_xyzw(rot.x, rot.y, rot.z, rot.w));
        world.insert_collider(
            rp::ColliderBuilder::cuboid(half.x, half.y, half.z)
                .position(pose)
                .friction(config.friction)
                .restitution(config.restitution),
            None,
        );
        supports.push(DropSupport {
            id: plane.id.clone(),
            name: plane.name.clone(),
            horizontal: plane.horizontal,
            normal: plane.plane.normal.to_array(),
            offset: plane.plane.offset,
            box_half_extents: half.to_array(),
        });
    }

    // Bodies: origin at the hull's centre of mass, axes of the scene (rotation drift is then
    // the body's rotation angle).
    struct Sim {
        handle: rp::RigidBodyHandle,
        com0: Vec3,
    }
    let mut sims: Vec<Option<Sim>> = Vec::new();
    let mut masses = Vec::new();
    for (b, collider) in report.bodies.iter().zip(&report.colliders) {
        let asset = scene.assets.iter().find(|a| a.id == b.id && a.kind == AssetKind::Foreground);
        let label = label_of_name(&b.name);
        let density = density_for_label(&label);
        let posed: Option<ConvexHull> = match (collider, asset) {
            (Some(h), Some(a)) => Some(h.transformed(|p| a.camera_from_object.transform_point(p))),
            _ => None,
        };
        let mp = posed.as_ref().map(|h| h.mass_properties());
        masses.push((label, density, mp.map(|m| m.volume).unwrap_or(0.0)));
        let (Some(hull), Some(mp)) = (posed, mp) else {
            sims.push(None);
            continue;
        };
        if mp.volume <= 0.0 || !mp.center_of_mass.is_finite() {
            sims.push(None);
            continue;
        }
        let com = mp.center_of_mass;
        let Some(builder) = rapier_collider(&hull, com, down, config.collider_columns) else {
            sims.push(None);
            continue;
        };
        let (handle, _) = world.insert(
            rp::RigidBodyBuilder::dynamic().translation(rv(com)),
            builder.density(density).friction(config.friction).restitution(config.restitution),
        );
        let com0 = gv(world.bodies[handle].center_of_mass());
        sims.push(Some(Sim { handle, com0 }));
    }

    for _ in 0..steps {
        world.step();
    }

    let t = &config.thresholds;
    let mut objects = Vec::new();
    for (i, b) in report.bodies.iter().enumerate() {
        let (label, density, volume) = masses[i].clone();
        let (drift_m, drift_deg, drop_m, speed) = match &sims[i] {
            Some(s) => {
                let body = &world.bodies[s.handle];
                let d = gv(body.center_of_mass()) - s.com0;
                let r = body.rotation();
                let angle = 2.0 * r.w.abs().clamp(0.0, 1.0).acos();
                (Some(d.length()), Some(angle.to_degrees()), Some(d.dot(down)), Some(gv(body.linvel()).length()))
            }
            None => (None, None, None, None),
        };
        let supported = b.rests_on.is_some();
        let m = b.before;
        let at_rest = speed.is_some_and(|v| v < 0.01);
        let ok = supported
            && m.support_penetration_m <= t.max_penetration_m
            && m.max_pair_penetration_m <= t.max_penetration_m
            && m.floating_gap_m <= t.max_gap_m
            && drift_m.is_some_and(|d| d <= t.max_drift_m)
            && drift_deg.is_some_and(|d| d <= t.max_drift_deg);
        objects.push(DropObject {
            id: b.id.clone(),
            name: b.name.clone(),
            label,
            provenance: b.provenance,
            supported,
            rests_on: b.rests_on.clone(),
            simulated: sims[i].is_some(),
            density_kg_m3: density,
            volume_m3: volume,
            mass_kg: density * volume,
            support_penetration_m: m.support_penetration_m,
            floating_gap_m: m.floating_gap_m,
            max_pair_penetration_m: m.max_pair_penetration_m,
            drift_m,
            drift_deg,
            drop_m,
            final_speed_m_s: speed,
            at_rest,
            ok,
        });
    }
    let max_of = |f: fn(&DropObject) -> Option<f32>| objects.iter().filter_map(f).fold(0.0f32, f32::max);
    Ok(DropReport {
        engine: "rapier3d 0.36".to_owned(),
        config: config.clone(),
        dt_s: dt,
        steps,
        gravity_down: down.to_array(),
        gravity_source: report.graph.gravity_source.clone(),
        supports,
        all_ok: objects.iter().all(|o| o.ok),
        max_drift_m: max_of(|o| o.drift_m),
        max_drift_deg: max_of(|o| o.drift_deg),
        objects,
    })
}

/// The report as a text table (lengths in millimetres).
pub fn format_table(report: &DropReport) -> String {
    use std::fmt::Write as _;
    let name_of = |id: &Option<String>| match id {
        None => "(nothing: unsupported)".to_owned(),
        Some(id) => report
            .supports
            .iter()
            .find(|s| &s.id == id)
            .map(|s| s.name.clone())
            .or_else(|| report.objects.iter().find(|o| &o.id == id).map(|o| o.name.clone()))
            .unwrap_or_else(|| id.clone()),
    };
    let mm = |v: Option<f32>| v.map(|x| format!("{:.1}", x * 1000.0)).unwrap_or_else(|| "-".to_owned());
    let deg = |v: Option<f32>| v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".to_owned());
    let rows: Vec<[String; 8]> = report
        .objects
        .iter()
        .map(|o| {
            [
                o.name.clone(),
                name_of(&o.rests_on),
                mm(Some(o.support_penetration_m)),
                mm(Some(o.floating_gap_m)),
                mm(Some(o.max_pair_penetration_m)),
                mm(o.drift_m),
                deg(o.drift_deg),
                if o.ok { "yes".to_owned() } else { "NO".to_owned() },
            ]
        })
        .collect();
    let header = ["object", "rests on", "penetration mm", "gap mm", "pair overlap mm", "drift mm", "drift deg", "ok?"];
    let mut width: Vec<usize> = header.iter().map(|h| h.len()).collect();
    for r in &rows {
        for (w, c) in width.iter_mut().zip(r) {
            *w = (*w).max(c.chars().count());
        }
    }
    let mut out = String::new();
    let line = |out: &mut String, cells: &[&str]| {
        let mut s = String::new();
        for (k, (c, w)) in cells.iter().zip(&width).enumerate() {
            if k < 2 {
                let _ = write!(s, "{c:<w$}  ");
            } else {
                let _ = write!(s, "{c:>w$}  ");
            }
        }
        let _ = writeln!(out, "{}", s.trim_end());
    };
    line(&mut out, &header);
    for r in &rows {
        let cells: Vec<&str> = r.iter().map(String::as_str).collect();
        line(&mut out, &cells);
    }
    let t = &report.config.thresholds;
    let _ = writeln!(
        out,
        "{} s at {} Hz ({} steps), gravity {:.3?} from {}; worst drift {:.1} mm, {:.2} deg; ok: penetration <= {} mm, \
         gap <= {} mm, drift <= {} mm and {} deg: {}",
        report.config.seconds,
        report.config.rate_hz,
        report.steps,
        report.gravity_down,
        report.gravity_source,
        report.max_drift_m * 1000.0,
        report.max_drift_deg,
        t.max_penetration_m * 1000.0,
        t.max_gap_m * 1000.0,
        t.max_drift_m * 1000.0,
        t.max_drift_deg,
        if report.all_ok { "all objects" } else { "NOT all objects" },
    );
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn labels_from_pipeline_names() {
        assert_eq!(label_of_name("foreground_mustard bottle_3"), "mustard bottle");
        assert_eq!(label_of_name("foreground_can_12"), "can");
        assert_eq!(label_of_name("mug"), "mug");
        assert_eq!(label_of_name("foreground_box"), "box");
    }
}
