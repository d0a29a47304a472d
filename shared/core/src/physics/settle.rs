//! Physics-aware correction after the layout: every object rests on its support, nothing
//! interpenetrates, and the photo's own view stays as it was.
//!
//! The layout loss (paper Eq. 1) only fits points; this step enforces the contact and
//! non-penetration constraints on its result by the smallest changes that satisfy them, in the
//! relation graph's support order (supports before what they carry), as a projection onto the
//! constraints (position-based, as in Müller et al., "Position Based Dynamics", 2007) rather
//! than a penalty added to the loss: the constraints then hold exactly instead of trading
//! against the fit, and the fit is disturbed only as far as they require. Per object:
//!
//! - **Model meshes** (real shapes): translated along gravity so that the lowest point lies on
//!   the support surface (sinking and floating alike); pairs that overlap are pushed apart
//!   horizontally along their separating axis, half each (a stacked pair vertically: the upper
//!   one up).
//! - **Generated meshes** (lifted from one view, their hidden sides a guess): a floating object
//!   slides along the input camera's rays, scaled about the camera centre, until its lowest
//!   point touches the support: its image in the photo is unchanged (a similarity about the
//!   camera centre projects to the same pixels). The part below the support is cut away and the
//!   cut capped ([`super::clip::clip_mesh`]); where two objects overlap, the generated one(s)
//!   are cut along the separating axis (both at the middle of the overlap, or the generated one
//!   at the other's surface), since the overlap is made of hidden, guessed geometry. A generated
//!   mesh beyond the relation graph's thresholds of every plane rests on the plane such a slide
//!   reaches with the least change of scale, within x2 (`MAX_RAY_SLIDE`).
//!
//! Colliders are the convex hulls of the settled meshes; a generated object's collider is
//! filled down to its support (its hull includes its vertices' projections onto the support
//! surface), since what lies between an object's visible bottom and the table is not seen and
//! a one-view object has no reason to stand on less than its footprint.

use super::clip::clip_mesh;
use super::relations::{
    bodies, hull_gap, relation_graph_with, support_planes, surface_height, Provenance, RelationConfig, RelationGraph,
    SupportPlane, SupportRef,
};
use crate::geom::hull::ConvexHull;
use crate::geom::pose::Similarity;
use crate::scene::{Asset, AssetKind, Scene};
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// Settings of [`settle`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SettleConfig {
    pub relations: RelationConfig,
    /// Contact and penetration within this are satisfied (metres).
    pub tolerance_m: f32,
    /// Rounds of pair resolution (each round re-measures every pair).
    pub rounds: usize,
    /// Fill generated objects' colliders down to their support.
    pub fill_generated_colliders: bool,
    /// The input-view gate (the photo-fidelity rule that every stage keeps, issue 13): an
    /// object whose pixels seen from the input camera after the correction cover less than this
    /// IoU of its pixels before keeps its pose and mesh from before. 0 turns it off; scenes
    /// without an input camera have no gate.
    #[serde(default = "default_view_iou")]
    pub view_gate_iou: f32,
    /// ... and no more than this share of the image's pixels may change between being the
    /// object's and not (a large object's few per cent are much of the photo's PSNR).
    #[serde(default = "default_view_changed")]
    pub view_gate_max_changed: f32,
}

fn default_view_changed() -> f32 {
    0.002
}

fn default_view_iou() -> f32 {
    0.95
}

impl Default for SettleConfig {
    fn default() -> Self {
        Self {
            relations: RelationConfig::default(),
            tolerance_m: 0.0005,
            rounds: 6,
            fill_generated_colliders: true,
            view_gate_iou: default_view_iou(),
            view_gate_max_changed: default_view_changed(),
        }
    }
}

/// Contact state of one object.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ContactMetrics {
    /// How deep the object's collider reaches below its support surface (metres, >= 0).
    pub support_penetration_m: f32,
    /// Gap between the object's mesh and its support surface (metres, >= 0; 0 when unsupported).
    pub floating_gap_m: f32,
    /// Deepest overlap with any other object's collider (metres, >= 0).
    pub max_pair_penetration_m: f32,
}

/// What [`settle`] did to one object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyReport {
    pub id: String,
    pub name: String,
    pub provenance: Provenance,
    /// Asset id of its support (a plane or an object), `None` when it rests on nothing found.
    pub rests_on: Option<String>,
    pub before: ContactMetrics,
    pub after: ContactMetrics,
    /// Distance its centre moved (metres).
    pub moved_m: f32,
    /// Factor its scale was multiplied by.
    pub scale_factor: f32,
    /// Whether its mesh was cut (at its support or a neighbour).
    pub cut: bool,
    /// The input-view gate kept it as it was (its correction changed what the photo shows).
    #[serde(default)]
    pub kept_for_view: bool,
}

/// An overlapping pair before and after.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairReport {
    pub a: String,
    pub b: String,
    pub before_m: f32,
    pub after_m: f32,
}

/// The outcome of [`settle`] (also of [`measure`], with nothing changed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SettleReport {
    pub graph: RelationGraph,
    /// Per foreground object, in scene order.
    pub bodies: Vec<BodyReport>,
    /// Pairs that overlapped by more than the tolerance before or after.
    pub pairs: Vec<PairReport>,
    /// Per object (same order as `bodies`): its collider in its own frame (the frame of its
    /// mesh), ready for a rigid body at its pose.
    pub colliders: Vec<Option<ConvexHull>>,
    pub supports: Vec<SupportPlane>,
}

/// Relations and contact metrics of a scene, changing nothing.
pub fn measure(scene: &Scene, provenance: &dyn Fn(&Asset) -> Provenance, config: &SettleConfig) -> SettleReport {
    let mut copy = scene.clone();
    run(&mut copy, provenance, None, &[], config, false)
}

/// Settles the foreground objects of `scene` whose ids are in `only` (all when `None`); the
/// others stay as they are but still support and block. Returns the relations, the metrics
/// before and after, and the colliders.
pub fn settle(
    scene: &mut Scene,
    provenance: &dyn Fn(&Asset) -> Provenance,
    only: Option<&[String]>,
    config: &SettleConfig,
) -> SettleReport {
    run(scene, provenance, only, &[], config, true)
}

/// [`settle`] with the user's word on what rests on what: each `(object id, support)` replaces
/// the relation graph's support of that object (`Some(asset id)` of a plane or an object,
/// `None`: it rests on nothing and is left where it is). Unknown ids are ignored.
pub fn settle_with(
    scene: &mut Scene,
    provenance: &dyn Fn(&Asset) -> Provenance,
    only: Option<&[String]>,
    supports: &[(String, Option<String>)],
    config: &SettleConfig,
) -> SettleReport {
    run(scene, provenance, only, supports, config, true)
}

struct State {
    /// Index into scene.assets per body.
    asset: Vec<usize>,
    provenance: Vec<Provenance>,
    movable: Vec<bool>,
    cut: Vec<bool>,
    /// Per body: the vertices the input camera sees, in its own frame (generated bodies of a
    /// scene with a camera; empty otherwise): they keep their pixels and are never cut.
    seen: Vec<Vec<Vec3>>,
}

impl State {
    /// Body `i`'s seen vertices in the scene frame, at its pose in `scene` now.
    fn seen_world(&self, scene: &Scene, i: usize) -> Vec<Vec3> {
        let pose = scene.assets[self.asset[i]].camera_from_object;
        self.seen[i].iter().map(|p| pose.transform_point(*p)).collect()
    }
}

fn world_points(a: &Asset) -> Vec<Vec3> {
    a.mesh.positions.iter().map(|p| a.camera_from_object.transform_point(*p)).collect()
}

/// `n . x + d >= 0` in the scene frame, as a plane in the asset's own frame.
fn to_object_plane(pose: &Similarity, n: Vec3, d: f32) -> (Vec3, f32) {
    let no = pose.rotation.conjugate() * n;
    (no, (n.dot(pose.translation) + d) / pose.scale)
}

fn cut_asset(a: &mut Asset, n: Vec3, d: f32) -> bool {
    let (no, dobj) = to_object_plane(&a.camera_from_object, n, d);
    match clip_mesh(&a.mesh, no, dobj) {
        Some(m) => {
            a.mesh = m;
            true
        }
        None => false,
    }
}

fn colliders(
    scene: &Scene,
    st: &State,
    graph: &RelationGraph,
    planes: &[SupportPlane],
    config: &SettleConfig,
) -> Vec<Option<ConvexHull>> {
    let up = -graph.down;
    let plain: Vec<Option<ConvexHull>> =
        st.asset.iter().map(|&k| ConvexHull::from_points(&world_points(&scene.assets[k]))).collect();
    let mut out = plain.clone();
    let mut filled = vec![false; out.len()];
    for i in 0..st.asset.len() {
        if st.provenance[i] != Provenance::Generated || !config.fill_generated_colliders {
            continue;
        }
        let (Some(s), Some(hull)) = (graph.supports[i], &plain[i]) else { continue };
        let mut pts = hull.vertices.clone();
        for v in &hull.vertices {
            if let Some(h) = surface_height(s, *v, graph.down, planes, &plain) {
                let below = up.dot(*v) - h;
                if below > 0.0 {
                    pts.push(*v - up * below);
                }
            }
        }
        if let Some(h) = ConvexHull::from_points(&pts) {
            filled[i] = pts.len() > hull.vertices.len();
            out[i] = Some(h);
        }
    }
    end_fills_at_neighbours(&plain, &filled, &mut out, config.tolerance_m);
    out
}

/// The hidden volume under a generated object ends where another object begins. A collider
/// filled down to its support is convex over the whole footprint of its mesh, so it also covers
/// whatever stands in a notch or hole of that footprint (an object on a board whose mask
/// surrounds it): two meshes that do not overlap get colliders that do. For each such pair (the
/// plain hulls of their meshes apart, within `tol`, the colliders overlapping) the filled
/// colliders are clipped at the plane between the plain hulls: in the middle of their widest
/// gap when both are filled, at the other's plain hull when one is. A mesh is never clipped
/// (its plain hull lies on its side), and pairs whose meshes overlap are left to the
/// correction's cuts. `filled[i]`: body `i`'s collider was filled down.
fn end_fills_at_neighbours(plain: &[Option<ConvexHull>], filled: &[bool], out: &mut [Option<ConvexHull>], tol: f32) {
    for i in 0..out.len() {
        for j in i + 1..out.len() {
            if !(filled[i] || filled[j]) {
                continue;
            }
            let (Some(pi), Some(pj), Some(ci), Some(cj)) = (&plain[i], &plain[j], &out[i], &out[j]) else { continue };
            if hull_gap(ci, cj) >= -tol {
                continue;
            }
            let Some(g) = super::relations::widest_gap(pi, pj) else { continue };
            if g.gap < -tol {
                continue;
            }
            let mid = 0.5 * (g.a_max + g.b_min);
            let (keep_i, keep_j) = match (filled[i], filled[j]) {
                (true, true) => (mid, mid),
                (true, false) => (g.b_min, g.b_min),
                _ => (g.a_max, g.a_max),
            };
            // i keeps axis . x <= keep_i, j keeps axis . x >= keep_j.
            let ci = if filled[i] { ci.clipped(-g.axis, keep_i) } else { None };
            let cj = if filled[j] { cj.clipped(g.axis, -keep_j) } else { None };
            if let Some(c) = ci {
                out[i] = Some(c);
            }
            if let Some(c) = cj {
                out[j] = Some(c);
            }
        }
    }
}

/// What the contact metrics are computed from, all in the scene frame: gravity, the support
/// planes, per body its support, its mesh's vertices and its collider. [`Self::metrics`] is the
/// CPU reference of the GPU kernel `zeroscene_gpu::physics` (the same sums, in f32).
#[derive(Debug, Clone, PartialEq)]
pub struct ContactProblem {
    pub down: Vec3,
    pub planes: Vec<SupportPlane>,
    pub supports: Vec<Option<SupportRef>>,
    pub points: Vec<Vec<Vec3>>,
    pub colliders: Vec<Option<ConvexHull>>,
}

/// Height above a support of the lowest of `vs` (`+inf` when none lies over it): negative when
/// it reaches below the support surface.
fn lowest_above(s: SupportRef, vs: &[Vec3], down: Vec3, planes: &[SupportPlane], hulls: &[Option<ConvexHull>]) -> f32 {
    let up = -down;
    vs.iter()
        .filter_map(|v| surface_height(s, *v, down, planes, hulls).map(|h| up.dot(*v) - h))
        .fold(f32::INFINITY, f32::min)
}

impl ContactProblem {
    /// Per body: the lowest mesh vertex and the lowest collider vertex above its support
    /// (metres, `+inf` without a support or a collider).
    pub fn support_lows(&self) -> Vec<(f32, f32)> {
        (0..self.points.len())
            .map(|i| match (self.supports[i], &self.colliders[i]) {
                (Some(s), Some(hull)) => (
                    lowest_above(s, &self.points[i], self.down, &self.planes, &self.colliders),
                    lowest_above(s, &hull.vertices, self.down, &self.planes, &self.colliders),
                ),
                _ => (f32::INFINITY, f32::INFINITY),
            })
            .collect()
    }

    /// Every pair `(i, j)`, `i < j`, of bodies with colliders and their [`hull_gap`].
    pub fn pair_gaps(&self) -> Vec<((usize, usize), f32)> {
        let mut out = Vec::new();
        for (i, a) in self.colliders.iter().enumerate() {
            for (j, b) in self.colliders.iter().enumerate().skip(i + 1) {
                if let (Some(a), Some(b)) = (a, b) {
                    out.push(((i, j), hull_gap(a, b)));
                }
            }
        }
        out
    }

    /// The contact metrics of every body (CPU).
    pub fn metrics(&self) -> Vec<ContactMetrics> {
        combine_metrics(self.points.len(), &self.support_lows(), &self.pair_gaps())
    }
}

/// Contact metrics from the per-body support lows and the pair gaps of [`ContactProblem`]
/// (shared by the CPU and GPU paths).
pub fn combine_metrics(n: usize, lows: &[(f32, f32)], pairs: &[((usize, usize), f32)]) -> Vec<ContactMetrics> {
    let mut out = vec![ContactMetrics::default(); n];
    for (m, &(mesh_low, hull_low)) in out.iter_mut().zip(lows) {
        m.support_penetration_m =
            if hull_low.min(mesh_low).is_finite() { (-hull_low.min(mesh_low)).max(0.0) } else { 0.0 };
        if mesh_low.is_finite() {
            m.floating_gap_m = mesh_low.max(0.0);
        }
    }
    for &((i, j), gap) in pairs {
        let pen = (-gap).max(0.0);
        for k in [i, j] {
            if let Some(m) = out.get_mut(k) {
                m.max_pair_penetration_m = m.max_pair_penetration_m.max(pen);
            }
        }
    }
    out
}

fn problem(
    scene: &Scene,
    st: &State,
    graph: &RelationGraph,
    planes: &[SupportPlane],
    hulls: &[Option<ConvexHull>],
) -> ContactProblem {
    ContactProblem {
        down: graph.down,
        planes: planes.to_vec(),
        supports: graph.supports.clone(),
        points: st.asset.iter().map(|&k| world_points(&scene.assets[k])).collect(),
        colliders: hulls.to_vec(),
    }
}

/// The contact problem of a scene as it is (relations found, nothing changed): what
/// [`measure`] scores, for the GPU path and its agreement test.
pub fn contact_problem(
    scene: &Scene,
    provenance: &dyn Fn(&Asset) -> Provenance,
    config: &SettleConfig,
) -> ContactProblem {
    let Prepared { planes, st, graph, .. } = prepare(scene, provenance, Some(&[]), config);
    let hulls = colliders(scene, &st, &graph, &planes, config);
    problem(scene, &st, &graph, &planes, &hulls)
}

/// What [`settle`], [`measure`] and [`contact_problem`] start from.
struct Prepared {
    planes: Vec<SupportPlane>,
    list: Vec<super::relations::Body>,
    st: State,
    graph: RelationGraph,
}

/// Supports, bodies (movable: those in `only`, all when `None`) and the relation graph of their
/// plain hulls (with [`straddled_supports`]).
fn prepare(
    scene: &Scene,
    provenance: &dyn Fn(&Asset) -> Provenance,
    only: Option<&[String]>,
    config: &SettleConfig,
) -> Prepared {
    let planes = support_planes(scene);
    let list = bodies(scene, provenance);
    let st = State {
        asset: list
            .iter()
            .map(|b| scene.assets.iter().position(|a| a.id == b.id && a.kind == AssetKind::Foreground).unwrap_or(0))
            .collect(),
        provenance: list.iter().map(|b| b.provenance).collect(),
        movable: list.iter().map(|b| only.is_none_or(|ids| ids.contains(&b.id))).collect(),
        cut: vec![false; list.len()],
        seen: vec![Vec::new(); list.len()],
    };
    let mut st = st;
    if scene.camera.is_some() && st.provenance.contains(&Provenance::Generated) {
        let mut seen = super::visibility::visible_points(scene);
        for i in 0..list.len() {
            if st.provenance[i] == Provenance::Generated {
                st.seen[i] = std::mem::take(&mut seen[st.asset[i]]);
            }
        }
    }
    let (down, source) = super::relations::gravity(&planes);
    let plain: Vec<Option<ConvexHull>> = list.iter().map(|b| b.world_hull()).collect();
    let mut graph = relation_graph_with(&plain, &planes, down, source, &config.relations);
    let seen_centres: Vec<Option<Vec3>> = (0..list.len())
        .map(|i| (!st.seen[i].is_empty()).then(|| list[i].pose.transform_point(mean(&st.seen[i]))))
        .collect();
    straddled_supports(&mut graph, &plain, &seen_centres, &st.provenance, &planes, config);
    if scene.camera.is_some() {
        let seen_world: Vec<Vec<Vec3>> =
            (0..list.len()).map(|i| st.seen[i].iter().map(|p| list[i].pose.transform_point(*p)).collect()).collect();
        ray_supports(&mut graph, &seen_world, &st.provenance, &planes, config);
    }
    Prepared { planes, list, st, graph }
}

/// The slides along the camera rays that [`rest_on_supports`] makes for a generated mesh: its
/// scale about the camera centre changes by at most this factor (or its inverse).
const MAX_RAY_SLIDE: f32 = 2.0;

/// A generated mesh still without a support (further below or above every plane than the
/// relation thresholds allow: without depth, the prior's distance along the camera rays is a
/// guess) rests on the horizontal plane that a slide along the camera rays brings its seen
/// vertices onto with the least change of scale, within [`MAX_RAY_SLIDE`]: the input view is
/// the same at any point of that slide, so the photo says nothing against it. Planes the camera
/// sees from below are not supports.
fn ray_supports(
    graph: &mut RelationGraph,
    seen: &[Vec<Vec3>],
    provenance: &[Provenance],
    planes: &[SupportPlane],
    config: &SettleConfig,
) {
    for i in 0..graph.supports.len() {
        if graph.supports[i].is_some() || provenance[i] != Provenance::Generated || seen[i].is_empty() {
            continue;
        }
        graph.supports[i] = best_horizontal_plane(planes, graph.down, config, |sn, sd| {
            if sd <= 0.0 {
                return None;
            }
            let lambda = first_contact_scale(&seen[i], sn, sd)?;
            (1.0 / MAX_RAY_SLIDE..=MAX_RAY_SLIDE).contains(&lambda).then(|| lambda.ln().abs())
        });
    }
}

fn metrics(
    scene: &Scene,
    st: &State,
    graph: &RelationGraph,
    planes: &[SupportPlane],
    hulls: &[Option<ConvexHull>],
) -> Vec<ContactMetrics> {
    problem(scene, st, graph, planes, hulls).metrics()
}

/// A generated mesh whose hidden back reaches deep under a plane it stands on (its centre, of
/// the vertices the input camera sees when known, above the plane, its lowest point more than
/// `max_sink` below): it rests on that plane and
/// the part inside the plane is cut away (without depth, the prior puts the visible contact
/// on the floor and the relief's guessed back below it).
fn straddled_supports(
    graph: &mut RelationGraph,
    plain: &[Option<ConvexHull>],
    seen_centres: &[Option<Vec3>],
    provenance: &[Provenance],
    planes: &[SupportPlane],
    config: &SettleConfig,
) {
    let down = graph.down;
    let up = -down;
    for (i, hull) in plain.iter().enumerate() {
        if graph.supports[i].is_some() || provenance[i] != Provenance::Generated {
            continue;
        }
        let Some(hull) = hull else { continue };
        // What the photo shows decides which side of the plane it stands on (the guessed back
        // may reach far below): the centre of its seen vertices, else of its hull.
        let centre = seen_centres.get(i).copied().flatten().unwrap_or_else(|| mean(&hull.vertices));
        graph.supports[i] = best_horizontal_plane(planes, down, config, |sn, sd| {
            let den = sn.dot(up);
            let low = hull.vertices.iter().map(|v| (sn.dot(*v) + sd) / den).fold(f32::INFINITY, f32::min);
            let mid = (sn.dot(centre) + sd) / den;
            (low < -config.relations.max_sink_m && mid > 0.0).then_some(mid)
        });
    }
}

/// The plane among the horizontal ones (within the relation graph's tilt) whose support
/// half-space `score` rates lowest (`None`: not a candidate).
fn best_horizontal_plane(
    planes: &[SupportPlane],
    down: Vec3,
    config: &SettleConfig,
    score: impl Fn(Vec3, f32) -> Option<f32>,
) -> Option<SupportRef> {
    let cos_h = config.relations.horizontal_deg.to_radians().cos();
    planes
        .iter()
        .enumerate()
        .filter(|(_, p)| p.horizontal && p.plane.normal.dot(-down).abs() >= cos_h)
        .filter_map(|(k, _)| {
            let (sn, sd) = support_halfspace(SupportRef::Plane(k), down, planes, &[])?;
            score(sn, sd).map(|v| (k, v))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| SupportRef::Plane(k))
}

fn run(
    scene: &mut Scene,
    provenance: &dyn Fn(&Asset) -> Provenance,
    only: Option<&[String]>,
    overrides: &[(String, Option<String>)],
    config: &SettleConfig,
    apply: bool,
) -> SettleReport {
    let Prepared { planes, list, mut st, mut graph } = prepare(scene, provenance, only, config);
    let n = list.len();
    let up = -graph.down;
    for (object, support) in overrides {
        let Some(i) = list.iter().position(|b| &b.id == object) else { continue };
        graph.supports[i] = match support {
            None => None,
            Some(s) => match (planes.iter().position(|p| &p.id == s), list.iter().position(|b| &b.id == s)) {
                (Some(p), _) => Some(SupportRef::Plane(p)),
                (None, Some(o)) if o != i => Some(SupportRef::Object(o)),
                _ => graph.supports[i],
            },
        };
    }
    let before_hulls = colliders(scene, &st, &graph, &planes, config);
    let before = metrics(scene, &st, &graph, &planes, &before_hulls);
    let start: Vec<Similarity> = st.asset.iter().map(|&k| scene.assets[k].camera_from_object).collect();
    // The input view before the correction, and the assets to put back through the gate.
    let view = (apply && config.view_gate_iou > 0.0)
        .then(|| super::visibility::ViewCheck::new(scene, config.view_gate_iou, config.view_gate_max_changed))
        .flatten();
    let before_assets = view.as_ref().map(|_| scene.assets.clone());
    let mut kept = vec![false; n];
    if apply {
        // 1. Contact with the support, supports first.
        rest_on_supports(scene, &mut st, &graph, &planes, config, false, view.as_ref());
        // 2. Pairs that overlap.
        for _ in 0..config.rounds {
            let hulls = colliders(scene, &st, &graph, &planes, config);
            let mut changed = false;
            for i in 0..n {
                for j in i + 1..n {
                    let (Some(a), Some(b)) = (&hulls[i], &hulls[j]) else { continue };
                    if !(st.movable[i] || st.movable[j]) {
                        continue;
                    }
                    let Some((axis, overlap)) = separating_axis(a, b) else { continue };
                    if overlap <= config.tolerance_m {
                        continue;
                    }
                    let gen_i = st.provenance[i] == Provenance::Generated && st.movable[i];
                    let gen_j = st.provenance[j] == Provenance::Generated && st.movable[j];
                    let (ki, kj) = (st.asset[i], st.asset[j]);
                    if gen_i || gen_j {
                        // The cut of least overlap: both in the middle of the overlap along the
                        // separating axis, or the generated one at the other's surface.
                        let (a1, b0) = (a.extent_along(axis).1, b.extent_along(axis).0);
                        let (mi, mj) = match (gen_i, gen_j) {
                            (true, true) => (0.5 * (a1 + b0), 0.5 * (a1 + b0)),
                            (true, false) => (b0, b0),
                            _ => (a1, a1),
                        };
                        let least = PairCut { axis, keep_i: mi, keep_j: mj, residual: 0.0 };
                        let apply_cut = |scene: &mut Scene, c: &PairCut| {
                            let ci = gen_i && cut_asset(&mut scene.assets[ki], -c.axis, c.keep_i);
                            let cj = gen_j && cut_asset(&mut scene.assets[kj], c.axis, -c.keep_j);
                            (ci, cj)
                        };
                        // The cut of least overlap, unless it changes an object's pixels in the
                        // input view beyond the gate; then the cut that keeps both objects' seen
                        // vertices, when it separates them; else none (the overlap stays).
                        let saved = view.as_ref().map(|_| (scene.assets[ki].clone(), scene.assets[kj].clone()));
                        let mut done = apply_cut(scene, &least);
                        if let (Some(v), Some(saved)) = (&view, saved) {
                            if !(v.keeps(scene, ki) && v.keeps(scene, kj)) {
                                (scene.assets[ki], scene.assets[kj]) = saved;
                                let (si, sj) = (st.seen_world(scene, i), st.seen_world(scene, j));
                                let seen_cut = pair_cut(
                                    PairSide { hull: a, generated: gen_i, seen: &si },
                                    PairSide { hull: b, generated: gen_j, seen: &sj },
                                    0.5 * (mean(&a.vertices) + mean(&b.vertices)),
                                    up,
                                );
                                done = match seen_cut {
                                    Some(c) if c.residual <= config.tolerance_m => apply_cut(scene, &c),
                                    _ => (false, false),
                                };
                            }
                        }
                        st.cut[i] |= done.0;
                        st.cut[j] |= done.1;
                        changed |= done.0 || done.1;
                    } else {
                        // Model meshes move: horizontally unless the axis is mostly vertical.
                        let vertical = axis.dot(up).abs() > 0.7;
                        let dir = if vertical {
                            up * axis.dot(up).signum()
                        } else {
                            (axis - up * axis.dot(up)).normalize_or(axis)
                        };
                        changed = true;
                        let push = overlap / dir.dot(axis).abs().max(0.3);
                        match (st.movable[i], st.movable[j], vertical) {
                            (_, true, true) if axis.dot(up) > 0.0 => {
                                scene.assets[kj].camera_from_object.translation += dir * push
                            }
                            (true, _, true) => scene.assets[ki].camera_from_object.translation -= dir * push,
                            (true, true, false) => {
                                scene.assets[ki].camera_from_object.translation -= dir * (0.5 * push);
                                scene.assets[kj].camera_from_object.translation += dir * (0.5 * push);
                            }
                            (true, false, _) => scene.assets[ki].camera_from_object.translation -= dir * push,
                            (false, true, _) => scene.assets[kj].camera_from_object.translation += dir * push,
                            _ => {}
                        }
                    }
                }
            }
            if !changed {
                break;
            }
        }
        // 3. Model meshes pushed apart over a support that is not level: back onto it.
        rest_on_supports(scene, &mut st, &graph, &planes, config, true, view.as_ref());
        // 4. The input-view gate.
        if let (Some(v), Some(before)) = (&view, &before_assets) {
            for k in v.gate(before, scene) {
                if let Some(i) = st.asset.iter().position(|&a| a == k) {
                    st.cut[i] = false;
                    kept[i] = true;
                }
            }
        }
    }
    let after_hulls = colliders(scene, &st, &graph, &planes, config);
    let after = metrics(scene, &st, &graph, &planes, &after_hulls);
    let id_of = |s: SupportRef| match s {
        SupportRef::Plane(p) => planes.get(p).map(|x| x.id.clone()),
        SupportRef::Object(o) => list.get(o).map(|x| x.id.clone()),
    };
    let reports = (0..n)
        .map(|i| {
            let a = &scene.assets[st.asset[i]];
            let (p0, p1) = (start[i], a.camera_from_object);
            let centre = a.mesh.bounds().map(|(lo, hi)| 0.5 * (lo + hi)).unwrap_or_default();
            BodyReport {
                id: a.id.clone(),
                name: a.name.clone(),
                provenance: st.provenance[i],
                rests_on: graph.supports[i].and_then(id_of),
                before: before[i],
                after: after[i],
                moved_m: (p1.transform_point(centre) - p0.transform_point(centre)).length(),
                scale_factor: p1.scale / p0.scale,
                cut: st.cut[i],
                kept_for_view: kept[i],
            }
        })
        .collect();
    let mut pairs = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            let pen = |h: &[Option<ConvexHull>]| match (&h[i], &h[j]) {
                (Some(a), Some(b)) => (-hull_gap(a, b)).max(0.0),
                _ => 0.0,
            };
            let (b0, a0) = (pen(&before_hulls), pen(&after_hulls));
            if b0 > config.tolerance_m || a0 > config.tolerance_m {
                pairs.push(PairReport { a: list[i].id.clone(), b: list[j].id.clone(), before_m: b0, after_m: a0 });
            }
        }
    }
    let own_frame = (0..n)
        .map(|i| {
            let pose = scene.assets[st.asset[i]].camera_from_object;
            let inv = pose.inverse();
            after_hulls[i].as_ref().map(|h| h.transformed(|p| inv.transform_point(p)))
        })
        .collect();
    SettleReport { graph, bodies: reports, pairs, colliders: own_frame, supports: planes }
}

/// The support surface of `s` as a half-space `n . x + d >= 0` (scene frame, `n` unit, on the
/// side objects rest on): a plane as fitted, an object's collider by its top along gravity.
fn support_halfspace(
    s: SupportRef,
    down: Vec3,
    planes: &[SupportPlane],
    hulls: &[Option<ConvexHull>],
) -> Option<(Vec3, f32)> {
    let up = -down;
    match s {
        SupportRef::Plane(k) => {
            let p = planes.get(k)?.plane;
            let n = if p.normal.dot(up) < 0.0 { -p.normal } else { p.normal };
            let d = if p.normal.dot(up) < 0.0 { -p.offset } else { p.offset };
            Some((n, d))
        }
        SupportRef::Object(j) => hulls.get(j)?.as_ref().map(|h| (up, -h.extent_along(up).1)),
    }
}

/// Step 1 of [`settle`]: every movable object (only model meshes when `models_only`) brought
/// into contact with its support, supports first. Heights are measured against the support's
/// own surface (a fitted plane need not be level with gravity): a model mesh is translated along
/// gravity by its lowest point's height above that surface; a generated mesh sinking into it is
/// cut along it; a generated mesh floating above it slides along the camera rays by the exact
/// factor that brings its first point onto it.
fn rest_on_supports(
    scene: &mut Scene,
    st: &mut State,
    graph: &RelationGraph,
    planes: &[SupportPlane],
    config: &SettleConfig,
    models_only: bool,
    view: Option<&super::visibility::ViewCheck>,
) {
    let down = graph.down;
    let up = -down;
    let n = st.asset.len();
    for i in graph.support_order() {
        let Some(s) = graph.supports[i] else { continue };
        if !st.movable[i] || (models_only && st.provenance[i] != Provenance::Model) {
            continue;
        }
        let k = st.asset[i];
        // The supporting object's hull as it is now (it was settled before this one).
        let mut current: Vec<Option<ConvexHull>> = vec![None; n];
        if let SupportRef::Object(j) = s {
            current[j] = ConvexHull::from_points(&world_points(&scene.assets[st.asset[j]]));
        }
        let Some((sn, sd)) = support_halfspace(s, down, planes, &current) else { continue };
        let den = sn.dot(up);
        if den < 1e-3 {
            continue;
        }
        let pts = world_points(&scene.assets[k]);
        // Height along gravity above the support surface of the lowest point.
        let height = |v: &Vec3| (sn.dot(*v) + sd) / den;
        let Some(gap) = pts.iter().map(height).min_by(f32::total_cmp) else { continue };
        let seen = st.seen_world(scene, i);
        let a = &mut scene.assets[k];
        match st.provenance[i] {
            Provenance::Model => {
                if gap.abs() > config.tolerance_m {
                    a.camera_from_object.translation -= up * gap;
                }
            }
            Provenance::Generated => {
                if gap < -config.tolerance_m {
                    // Cut at the surface. When seen vertices lie below it, the object may
                    // first slide along the camera rays towards the camera (its pixels
                    // unchanged) until the lowest seen vertex is on it, so that the cut takes
                    // only hidden parts; but a slide also brings forward what the support hid
                    // in the input view, so with an input camera both are tried and the one
                    // that changes fewer pixels of the input view wins.
                    let seen_low = seen.iter().map(height).fold(f32::INFINITY, f32::min);
                    let lambda = (seen_low < -config.tolerance_m && sd > 0.0)
                        .then(|| first_contact_scale(&seen, sn, sd))
                        .flatten()
                        .filter(|l| (1.0 / MAX_RAY_SLIDE..1.0).contains(l));
                    match (lambda, view) {
                        (Some(l), Some(v)) => {
                            let saved = a.clone();
                            let plain_cut = cut_asset(a, sn, sd);
                            let plain = v.change(scene, k).1;
                            let cut_only = std::mem::replace(&mut scene.assets[k], saved);
                            let a = &mut scene.assets[k];
                            scale_about_camera(&mut a.camera_from_object, l);
                            let slid_cut = cut_asset(a, sn, sd);
                            // The fewer pixels changed wins.
                            if plain < v.change(scene, k).1 {
                                scene.assets[k] = cut_only;
                                st.cut[i] |= plain_cut;
                            } else {
                                st.cut[i] |= slid_cut;
                            }
                        }
                        (Some(l), None) => {
                            scale_about_camera(&mut a.camera_from_object, l);
                            st.cut[i] |= cut_asset(a, sn, sd);
                        }
                        (None, _) => st.cut[i] |= cut_asset(a, sn, sd),
                    }
                } else if gap > config.tolerance_m {
                    match first_contact_scale(&pts, sn, sd) {
                        Some(l) if (1.0 / MAX_RAY_SLIDE..MAX_RAY_SLIDE).contains(&l) => {
                            scale_about_camera(&mut a.camera_from_object, l)
                        }
                        _ => a.camera_from_object.translation -= up * gap,
                    }
                }
            }
        }
    }
}

/// The factor of the scaling about the camera centre that first brings one of `points` onto
/// the plane `n . x + d = 0` from the side `n . x + d > 0`: scaling by lambda moves v to
/// lambda v, so the first point to reach it is the one with the smallest `-d / (n . v)`.
fn first_contact_scale(points: &[Vec3], n: Vec3, d: f32) -> Option<f32> {
    points
        .iter()
        .filter(|v| n.dot(**v) < 0.0)
        .map(|v| -d / n.dot(*v))
        .filter(|l| l.is_finite() && *l > 0.0)
        .min_by(f32::total_cmp)
}

/// `pose` scaled by `lambda` about the camera centre: the object slides along the camera rays
/// and projects to the same pixels.
fn scale_about_camera(pose: &mut Similarity, lambda: f32) {
    pose.translation *= lambda;
    pose.scale *= lambda;
}

fn mean(points: &[Vec3]) -> Vec3 {
    points.iter().copied().sum::<Vec3>() / points.len().max(1) as f32
}

/// The least share of its extent along the cut axis that [`pair_cut`] leaves an object.
const MIN_KEPT: f32 = 0.3;

/// One body of an overlapping pair, for [`pair_cut`].
#[derive(Clone, Copy)]
struct PairSide<'a> {
    hull: &'a ConvexHull,
    /// Its mesh may be cut (generated and movable).
    generated: bool,
    /// Its vertices the input camera sees (scene frame): never cut.
    seen: &'a [Vec3],
}

/// Where to cut an overlapping pair: `i` keeps `axis . x <= keep_i`, `j` keeps `axis . x >=
/// keep_j` (a side that is not generated is not cut).
#[derive(Debug, Clone, Copy, PartialEq)]
struct PairCut {
    axis: Vec3,
    keep_i: f32,
    keep_j: f32,
    /// Overlap along `axis` that the cut leaves (metres, >= 0).
    residual: f32,
}

/// The cut of an overlapping pair that keeps every seen vertex of both: along each candidate
/// axis (the hulls' face normals, gravity and the line of sight through `sight`, each way), the
/// generated side(s) are cut in the middle of the overlap (or at the other's surface when only
/// one is generated), moved outwards as far as their seen vertices need. The axis that leaves
/// the least overlap wins, then the one that cuts least. `None` when the hulls are apart.
///
/// A pair of relief meshes overlaps in their guessed backs (each pixel belongs to one object):
/// the overlap can be cut away without touching the photo, and the axis that does it is often
/// not the one of least overlap (which may run through a seen top face).
fn pair_cut(i: PairSide<'_>, j: PairSide<'_>, sight: Vec3, up: Vec3) -> Option<PairCut> {
    let mut axes: Vec<Vec3> = i.hull.planes.iter().chain(j.hull.planes.iter()).map(|(n, _)| *n).collect();
    axes.push(up);
    axes.push(sight.normalize_or(up));
    let mut best: Option<(PairCut, f32)> = None;
    for n in axes {
        let (a0, a1) = i.hull.extent_along(n);
        let (b0, b1) = j.hull.extent_along(n);
        for (axis, lo, hi) in [(n, a1, b0), (-n, -a0, -b1)] {
            // Along `axis`: i's top is `lo`, j's bottom `hi`; they overlap by lo - hi.
            if lo - hi <= 0.0 {
                return None;
            }
            let seen_top = i.seen.iter().map(|p| axis.dot(*p)).fold(f32::NEG_INFINITY, f32::max);
            let seen_bottom = j.seen.iter().map(|p| axis.dot(*p)).fold(f32::INFINITY, f32::min);
            // A cut keeps at least MIN_KEPT of each object's extent along the axis, so that a
            // thin relief is not cut down to its seen face (a sheet with no volume).
            let (ext_i, ext_j) =
                ((lo - i.hull.extent_along(axis).0).max(1e-6), (j.hull.extent_along(axis).1 - hi).max(1e-6));
            let floor_i = (lo - (1.0 - MIN_KEPT) * ext_i).max(seen_top);
            let ceil_j = (hi + (1.0 - MIN_KEPT) * ext_j).min(seen_bottom);
            let (keep_i, keep_j) = match (i.generated, j.generated) {
                (true, true) => {
                    let m = 0.5 * (lo + hi);
                    if floor_i <= ceil_j {
                        let m = m.clamp(floor_i, ceil_j);
                        (m, m)
                    } else {
                        (m.max(floor_i), m.min(ceil_j))
                    }
                }
                (true, false) => (hi.max(floor_i), hi),
                (false, true) => (lo, lo.min(ceil_j)),
                (false, false) => (lo, hi),
            };
            let (top, bottom) = (lo.min(keep_i), hi.max(keep_j));
            let residual = (top - bottom).max(0.0);
            // What the cut takes, as shares of each object's extent along the axis.
            let removed = (lo - top) / ext_i + (bottom - hi) / ext_j;
            let c = PairCut { axis, keep_i, keep_j, residual };
            if best.is_none_or(|(b, r)| (residual, removed) < (b.residual, r)) {
                best = Some((c, removed));
            }
        }
    }
    best.map(|(c, _)| c)
}

/// The axis (a face normal of either hull, oriented from `a` to `b`) along which the overlap of
/// the two hulls' extents is smallest, and that overlap; `None` when they are apart: the
/// [`super::relations::widest_gap`] of overlapping hulls.
pub fn separating_axis(a: &ConvexHull, b: &ConvexHull) -> Option<(Vec3, f32)> {
    super::relations::widest_gap(a, b).filter(|g| g.gap < 0.0).map(|g| (g.axis, -g.gap))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::geom::mesh::Mesh;
    use glam::Quat;

    /// A floor (the plane y = 0.3 of the camera frame, seen from above at 30 degrees or level
    /// when `tilt` is 0) and the given objects.
    fn scene(tilt_deg: f32, objects: &[(&str, Vec3, Vec3)]) -> (Scene, Quat) {
        // World: up = -y; the camera is pitched down by `tilt` about x.
        let world_to_cam = Quat::from_rotation_x(-tilt_deg.to_radians());
        let floor = Asset {
            id: "plane-0".into(),
            name: "background_floor_0".into(),
            kind: AssetKind::Background,
            label: None,
            mesh: Mesh::cuboid(Vec3::new(1.0, 0.0, 1.0)),
            camera_from_object: Similarity::new(world_to_cam, world_to_cam * Vec3::new(0.0, 0.3, 1.0), 1.0),
        };
        let mut assets = vec![floor];
        for (id, centre, half) in objects {
            assets.push(Asset {
                id: (*id).into(),
                name: format!("object_{id}"),
                kind: AssetKind::Foreground,
                label: None,
                mesh: Mesh::cuboid(*half),
                camera_from_object: Similarity::new(world_to_cam, world_to_cam * *centre, 1.0),
            });
        }
        (Scene { camera: None, assets }, world_to_cam)
    }

    fn model(_: &Asset) -> Provenance {
        Provenance::Model
    }
    fn generated(_: &Asset) -> Provenance {
        Provenance::Generated
    }

    fn assert_rests(report: &SettleReport) {
        for b in &report.bodies {
            assert_eq!(b.rests_on.as_deref(), Some("plane-0"), "{b:?}");
            assert!(b.after.support_penetration_m <= 0.002, "{b:?}");
            assert!(b.after.floating_gap_m <= 0.005, "{b:?}");
            assert!(b.after.max_pair_penetration_m <= 0.002, "{b:?}");
        }
    }

    #[test]
    fn model_objects_come_down_or_up_onto_the_floor_along_gravity() {
        for tilt in [0.0, 30.0] {
            // One 3 cm above the floor (y = 0.3 - 0.05 - 0.03), one 2 cm in it.
            let (mut s, rot) = scene(
                tilt,
                &[
                    ("a", Vec3::new(-0.2, 0.22, 1.0), Vec3::splat(0.05)),
                    ("b", Vec3::new(0.2, 0.27, 1.0), Vec3::splat(0.05)),
                ],
            );
            let report = settle(&mut s, &model, None, &SettleConfig::default());
            assert_eq!(report.graph.gravity_source, "plane:plane-0");
            assert!((report.graph.down - rot * Vec3::Y).length() < 1e-3, "{}", report.graph.down);
            assert!((report.bodies[0].before.floating_gap_m - 0.03).abs() < 1e-3, "{:?}", report.bodies[0]);
            assert!((report.bodies[1].before.support_penetration_m - 0.02).abs() < 1e-3, "{:?}", report.bodies[1]);
            assert_rests(&report);
            // Only along gravity, by the gap.
            for (asset, want) in s.assets[1..].iter().zip([0.25, 0.25]) {
                let world = rot.conjugate() * asset.camera_from_object.translation;
                assert!((world.y - want).abs() < 1e-3 && (world.z - 1.0).abs() < 1e-4, "{world}");
            }
            assert!(report.bodies.iter().all(|b| !b.cut && b.scale_factor == 1.0));
        }
    }

    #[test]
    fn generated_objects_slide_along_the_camera_rays_and_keep_their_image() {
        let (mut s, _) = scene(30.0, &[("a", Vec3::new(0.1, 0.21, 1.2), Vec3::new(0.05, 0.04, 0.03))]);
        let before = world_points(&s.assets[1]);
        let report = settle(&mut s, &generated, None, &SettleConfig::default());
        assert_rests(&report);
        let b = &report.bodies[0];
        assert!(b.before.floating_gap_m > 0.04, "{b:?}");
        assert!(b.scale_factor > 1.0 && !b.cut, "{b:?}");
        // Same pixels: every vertex on its own camera ray.
        for (p, q) in before.iter().zip(world_points(&s.assets[1])) {
            assert!(p.normalize().angle_between(q.normalize()) < 1e-5, "{p} -> {q}");
        }
    }

    #[test]
    fn a_generated_object_far_above_the_floor_rests_on_it_by_a_slide_along_the_rays() {
        // 14 cm above a level floor, beyond the relation graph's 10 cm: without depth the
        // prior's distance is a guess, and the slide that brings it down keeps its image.
        let (mut s, _) = scene(0.0, &[("a", Vec3::new(0.02, 0.12, 1.0), Vec3::splat(0.04))]);
        s.camera = Some(crate::geom::camera::PinholeCamera::from_fov_y(50f32.to_radians(), 320, 240));
        let before = world_points(&s.assets[1]);
        let unsupported = settle(&mut s.clone(), &model, None, &SettleConfig::default());
        assert_eq!(unsupported.bodies[0].rests_on, None, "a model mesh is not slid");
        let report = settle(&mut s, &generated, None, &SettleConfig::default());
        assert_rests(&report);
        let b = &report.bodies[0];
        assert!(b.before.floating_gap_m > 0.13 && !b.kept_for_view, "{b:?}");
        assert!((b.scale_factor - 0.3 / 0.16).abs() < 0.01, "{b:?}");
        for (p, q) in before.iter().zip(world_points(&s.assets[1])) {
            assert!(p.normalize().angle_between(q.normalize()) < 1e-5, "{p} -> {q}");
        }
        // Beyond the slide's limit (x2), it stays unsupported.
        let (mut far, _) = scene(0.0, &[("a", Vec3::new(0.02, 0.06, 1.0), Vec3::splat(0.04))]);
        far.camera = s.camera;
        assert_eq!(settle(&mut far, &generated, None, &SettleConfig::default()).bodies[0].rests_on, None);
    }

    #[test]
    fn a_sinking_generated_object_is_cut_at_the_floor_and_its_collider_filled() {
        let (mut s, rot) = scene(20.0, &[("a", Vec3::new(0.0, 0.28, 1.0), Vec3::splat(0.05))]);
        let report = settle(&mut s, &generated, None, &SettleConfig::default());
        assert_rests(&report);
        let b = &report.bodies[0];
        assert!(b.cut && (b.before.support_penetration_m - 0.03).abs() < 1e-3, "{b:?}");
        assert_eq!(b.moved_m, 0.0);
        // The kept part: from the cube's top (y = 0.23) to the floor (y = 0.3).
        let (lo, hi) = crate::geom::mesh::bounds_of(
            &world_points(&s.assets[1]).iter().map(|p| rot.conjugate() * *p).collect::<Vec<_>>(),
        )
        .unwrap();
        assert!((lo.y - 0.23).abs() < 1e-4 && (hi.y - 0.3).abs() < 1e-4, "{lo} {hi}");
        s.assets[1].mesh.validate().unwrap();
        assert!(report.colliders[0].is_some());
    }

    #[test]
    fn a_fill_ends_where_another_object_begins() {
        // A generated sheet 5 cm above the floor on one leg (a relief whose underside is
        // hidden) over a generated cube on the floor near its far end: the meshes are about
        // 1 cm apart, but the sheet's collider, filled down to the floor, would take the cube's
        // place.
        let (mut s, rot) = scene(
            20.0,
            &[
                ("sheet", Vec3::new(0.0, 0.245, 1.0), Vec3::new(0.2, 0.005, 0.2)),
                ("cube", Vec3::new(0.15, 0.285, 1.0), Vec3::splat(0.015)),
            ],
        );
        let leg = Mesh::cuboid(Vec3::new(0.01, 0.0275, 0.01));
        let sheet = &mut s.assets[1].mesh;
        let base = sheet.positions.len() as u32;
        sheet.positions.extend(leg.positions.iter().map(|p| *p + Vec3::new(-0.19, 0.0275, 0.0)));
        sheet.indices.extend(leg.indices.iter().map(|i| i + base));
        let report = measure(&s, &generated, &SettleConfig::default());
        let (sheet, cube) = (&report.bodies[0], &report.bodies[1]);
        assert_eq!((sheet.rests_on.as_deref(), cube.rests_on.as_deref()), (Some("plane-0"), Some("plane-0")));
        assert!(
            sheet.before.max_pair_penetration_m <= 0.0005 && cube.before.max_pair_penetration_m <= 0.0005,
            "{report:?}"
        );
        // The sheet's collider still holds its mesh and reaches the floor under its leg; the
        // cube's reaches the floor.
        let pose = |k: usize| s.assets[k].camera_from_object;
        let hull = |i: usize| report.colliders[i].as_ref().unwrap().transformed(|p| pose(i + 1).transform_point(p));
        assert!(world_points(&s.assets[1]).iter().all(|p| hull(0).signed_distance(*p) < 1e-4));
        let up = rot * Vec3::NEG_Y;
        let floor = up.dot(rot * Vec3::new(0.0, 0.3, 1.0));
        assert!((hull(0).extent_along(up).0 - floor).abs() < 1e-4);
        assert!((hull(1).extent_along(up).0 - floor).abs() < 1e-4);
        // Settling keeps them apart without cutting either.
        let report = settle(&mut s, &generated, None, &SettleConfig::default());
        assert!(report.bodies.iter().all(|b| b.after.max_pair_penetration_m <= 0.002 && !b.cut), "{report:?}");
    }

    #[test]
    fn overlapping_model_objects_are_pushed_apart_and_generated_ones_cut() {
        for prov in [model as fn(&Asset) -> Provenance, generated] {
            let (mut s, _) = scene(
                0.0,
                &[
                    ("a", Vec3::new(-0.04, 0.25, 1.0), Vec3::splat(0.05)),
                    ("b", Vec3::new(0.04, 0.25, 1.0), Vec3::splat(0.05)),
                ],
            );
            let report = settle(&mut s, &prov, None, &SettleConfig::default());
            assert_eq!(report.pairs.len(), 1, "{:?}", report.pairs);
            assert!((report.pairs[0].before_m - 0.02).abs() < 1e-3, "{:?}", report.pairs);
            assert!(report.pairs[0].after_m <= 0.002, "{:?}", report.pairs);
            assert_rests(&report);
        }
    }

    /// A generated box in front and one behind it, overlapping by 5 cm in depth and 8 cm
    /// sideways, seen by a camera at the origin looking down +z (no floor).
    fn front_and_back() -> Scene {
        let camera = crate::geom::camera::PinholeCamera::from_fov_y(40f32.to_radians(), 200, 150);
        let boxed = |id: &str, at: Vec3| Asset {
            id: id.into(),
            name: id.into(),
            kind: AssetKind::Foreground,
            label: None,
            mesh: Mesh::cuboid(Vec3::splat(0.1)),
            camera_from_object: Similarity::new(Quat::IDENTITY, at, 1.0),
        };
        Scene {
            camera: Some(camera),
            assets: vec![boxed("front", Vec3::new(0.0, 0.0, 1.0)), boxed("back", Vec3::new(0.12, 0.0, 1.15))],
        }
    }

    #[test]
    fn an_overlap_of_generated_meshes_is_cut_where_the_camera_does_not_see() {
        let before = front_and_back();
        let mut s = before.clone();
        // A strict gate: the least-overlap cut (along z, 2.5 cm into the back box's front
        // face, which shrinks its image by 5 %) is refused.
        let strict = SettleConfig { view_gate_iou: 0.99, view_gate_max_changed: 0.0005, ..SettleConfig::default() };
        let report = settle(&mut s, &generated, None, &strict);
        // No cut through a seen face (the back box's front face, where the front box does not
        // cover it): the hidden back of the front box, or the hidden part of the back box,
        // yields.
        assert!(report.pairs[0].before_m > 0.04 && report.pairs[0].after_m <= 0.002, "{:?}", report.pairs);
        assert!(report.bodies.iter().all(|b| !b.kept_for_view), "{:?}", report.bodies);
        assert!(report.bodies.iter().any(|b| b.cut), "{:?}", report.bodies);
        let check = crate::physics::visibility::ViewCheck::new(&before, 0.999, 0.0005).unwrap();
        for k in 0..2 {
            let (iou, changed) = check.change(&s, k);
            assert!(iou > 0.995 && changed < 0.0005, "asset {k}: iou {iou}, changed {changed}");
        }
    }

    #[test]
    fn the_input_view_gate_puts_back_an_object_whose_pixels_a_correction_changed() {
        // Without a camera there is no gate: the pair is cut along its least overlap, through
        // the back box's front face.
        let mut blind = front_and_back();
        blind.camera = None;
        let r = settle(&mut blind, &generated, None, &SettleConfig::default());
        assert!(r.bodies.iter().all(|b| !b.kept_for_view));
        // The gate itself: moving the back box sideways changes its pixels, so it goes back.
        let before = front_and_back();
        let mut after = before.clone();
        after.assets[1].camera_from_object.translation.x += 0.05;
        after.assets[0].camera_from_object.translation.z -= 0.001;
        let back = crate::physics::visibility::view_gate(&before, &mut after, 0.95, 0.002);
        assert_eq!(back, vec![1]);
        assert_eq!(after.assets[1], before.assets[1]);
        // The front box moved along its line of sight by 1 mm: its pixels are the same; it stays.
        assert_ne!(after.assets[0], before.assets[0]);
    }

    #[test]
    fn a_box_on_a_box_rests_on_it_and_the_users_word_wins() {
        let objects =
            [("a", Vec3::new(0.0, 0.25, 1.0), Vec3::splat(0.05)), ("b", Vec3::new(0.0, 0.17, 1.0), Vec3::splat(0.02))];
        let (mut s, _) = scene(0.0, &objects);
        let report = settle(&mut s, &model, None, &SettleConfig::default());
        assert_eq!(report.bodies[1].rests_on.as_deref(), Some("a"), "{:?}", report.bodies[1]);
        assert!(report.bodies[1].before.floating_gap_m > 0.005);
        assert!(report.bodies[1].after.floating_gap_m <= 0.001, "{:?}", report.bodies[1]);
        // The user says b rests on nothing: it stays where it is.
        let (mut s2, _) = scene(0.0, &objects);
        let t = s2.assets[2].camera_from_object;
        let r2 = settle_with(&mut s2, &model, None, &[("b".into(), None)], &SettleConfig::default());
        assert_eq!(r2.bodies[1].rests_on, None);
        assert_eq!(s2.assets[2].camera_from_object, t);
        // Only `a` is settled: b stays too.
        let (mut s3, _) = scene(0.0, &objects);
        settle(&mut s3, &model, Some(&["a".to_owned()]), &SettleConfig::default());
        assert_eq!(s3.assets[2].camera_from_object, t);
    }
    #[test]
    fn a_support_that_is_not_level_with_gravity_is_met_along_its_own_surface() {
        // Gravity from the big floor; the objects stand on a smaller table tilted by 8 degrees.
        for prov in [model as fn(&Asset) -> Provenance, generated] {
            for lift in [-0.02f32, 0.03] {
                let (mut s, _) =
                    scene(0.0, &[("a", Vec3::new(0.0, 0.1 - 0.05 - lift, 1.0), Vec3::new(0.08, 0.05, 0.06))]);
                let tilt = Quat::from_rotation_z(8f32.to_radians());
                s.assets.insert(
                    1,
                    Asset {
                        id: "plane-1".into(),
                        name: "background_table_1".into(),
                        kind: AssetKind::Background,
                        label: None,
                        mesh: Mesh::cuboid(Vec3::new(0.3, 0.0, 0.3)),
                        camera_from_object: Similarity::new(tilt, Vec3::new(0.0, 0.1, 1.0), 1.0),
                    },
                );
                let report = settle(&mut s, &prov, None, &SettleConfig::default());
                let b = &report.bodies[0];
                assert_eq!(report.graph.gravity_source, "plane:plane-0");
                assert_eq!(b.rests_on.as_deref(), Some("plane-1"), "{b:?}");
                assert!(b.before.support_penetration_m > 0.01 || b.before.floating_gap_m > 0.01, "{b:?}");
                assert!(b.after.support_penetration_m <= 0.002 && b.after.floating_gap_m <= 0.005, "{lift}: {b:?}");
            }
        }
    }
    #[test]
    fn a_generated_mesh_whose_guessed_back_reaches_deep_under_the_floor_is_cut_there() {
        // Centre 5 cm above the floor, bottom 25 cm below it: far beyond the 5 cm sink limit.
        let (mut s, _) = scene(30.0, &[("a", Vec3::new(0.0, 0.25, 1.0), Vec3::new(0.05, 0.3, 0.05))]);
        let report = settle(&mut s, &generated, None, &SettleConfig::default());
        let b = &report.bodies[0];
        assert_eq!(b.rests_on.as_deref(), Some("plane-0"), "{b:?}");
        assert!(b.cut && b.before.support_penetration_m > 0.2, "{b:?}");
        assert!(b.after.support_penetration_m <= 0.002 && b.after.floating_gap_m <= 0.005, "{b:?}");
        // A model mesh is not cut: it is left where it is (nothing found within the limits).
        let (mut s, _) = scene(30.0, &[("a", Vec3::new(0.0, 0.25, 1.0), Vec3::new(0.05, 0.3, 0.05))]);
        let report = settle(&mut s, &model, None, &SettleConfig::default());
        assert_eq!(report.bodies[0].rests_on, None);
    }
}
