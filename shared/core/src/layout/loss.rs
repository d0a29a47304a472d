//! The loss of Sec. 3.1 and its gradient: 3D and 2D Chamfer terms between the posed model
//! points and the target, evaluated with exact nearest neighbours over fixed indices.

use super::config::{LayoutConfig, ScaleParam, Units2d};
use super::problem::LayoutError;
use super::support::Support;
use crate::geom::camera::{PinholeCamera, MIN_DEPTH_M};
use crate::geom::chamfer::ChamferTerms;
use crate::geom::nn::{ExactIndex, ExactIndex2, ExactIndex3, KdTree2, KdTree3, Neighbour, MAX_BATCH};
use crate::geom::pose::Similarity;
use glam::{Mat3, Quat, Vec2, Vec3};

/// Maps camera points to the configured 2D units: `u = kx * x / z + ox`, `v = ky * y / z + oy`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Projector {
    pub(super) kx: f32,
    pub(super) ky: f32,
    pub(super) ox: f32,
    pub(super) oy: f32,
}

impl Projector {
    pub(super) fn new(camera: &PinholeCamera, units: Units2d) -> Self {
        match units {
            Units2d::Pixels => Self { kx: camera.fx, ky: camera.fy, ox: camera.cx, oy: camera.cy },
            Units2d::NormalizedImage => Self { kx: 1.0, ky: 1.0, ox: 0.0, oy: 0.0 },
            Units2d::Ndc => {
                let half = 0.5 * camera.width.min(camera.height) as f32;
                let (w2, h2) = (0.5 * camera.width as f32, 0.5 * camera.height as f32);
                Self {
                    kx: camera.fx / half,
                    ky: camera.fy / half,
                    ox: (camera.cx - w2) / half,
                    oy: (camera.cy - h2) / half,
                }
            }
        }
    }

    #[inline]
    pub(super) fn project(&self, p: Vec3) -> Vec2 {
        Vec2::new(self.kx * p.x / p.z + self.ox, self.ky * p.y / p.z + self.oy)
    }

    /// `J^T g` for `J = d project / d p`.
    #[inline]
    pub(super) fn pull_back(&self, p: Vec3, g: Vec2) -> Vec3 {
        let iz = 1.0 / p.z;
        Vec3::new(self.kx * iz * g.x, self.ky * iz * g.y, -(self.kx * p.x * g.x + self.ky * p.y * g.y) * iz * iz)
    }
}

/// Everything fixed over a run.
pub(super) struct Prepared {
    /// Model points minus their centroid (object frame).
    pub(super) x: Vec<Vec3>,
    /// Object-frame unit normals (empty when unavailable).
    pub(super) normals: Vec<Vec3>,
    /// Fixed index over `x` (object frame).
    pub(super) model_index: ExactIndex3,
    pub(super) model_centroid: Vec3,
    /// Median model point spacing (object units).
    pub(super) spacing: f32,
    pub(super) target: Vec<Vec3>,
    /// Fixed index over `target` (camera frame).
    pub(super) target_index: ExactIndex3,
    pub(super) target_2d: Vec<Vec2>,
    pub(super) target_2d_index: Option<ExactIndex2>,
    /// kiddo trees over the same sets, with [`NnSearch::Kiddo`].
    pub(super) kiddo: Option<KiddoTrees>,
    /// Pixels that produced a target point (dilated by 1 px), when [`Occlusion`] is given.
    pub(super) observed: Option<Vec<bool>>,
    /// The same, not dilated (the refinement's visibility).
    pub(super) observed_strict: Option<Vec<bool>>,
    /// The refinement's 3D target and its index ([`RefineConfig::full_mask_target`]): every
    /// mask pixel with depth, not eroded or filtered, when [`Occlusion`] is given.
    pub(super) refine_target: Option<(Vec<Vec3>, ExactIndex3)>,
    /// The instance mask's pixels in 2D units and their index (refinement silhouette), when
    /// [`Occlusion`] is given and the refinement is on.
    pub(super) silhouette: Option<(Vec<Vec2>, ExactIndex2)>,
    /// The refinement's support ([`Occlusion::support`](super::problem::Occlusion::support)),
    /// when the refinement and its contact term are on.
    pub(super) support: Option<Support>,
    pub(super) proj: Projector,
    pub(super) camera: PinholeCamera,
    pub(super) t0: Vec3,
    pub(super) s0: f32,
}

/// Parameters optimised by Adam.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    pub translation: Vec3,
    pub rotation_increment: Vec3,
    pub rho: f32,
}

/// Loss parts at one evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LossParts {
    pub loss: f32,
    pub cd3d: ChamferTerms,
    pub cd2d: ChamferTerms,
}

/// Gradient of the loss with respect to [`Params`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ParamGrad {
    pub translation: Vec3,
    pub rotation_increment: Vec3,
    pub rho: f32,
}

/// Reusable buffers of one epoch.
pub(super) struct Scratch {
    pub(super) p: Vec<Vec3>,
    pub(super) g: Vec<Vec3>,
    pub(super) u: Vec<Vec2>,
    pub(super) u_valid_idx: Vec<u32>,
    pub(super) u_valid: Vec<Vec2>,
    /// Each query's neighbour at the previous iteration: the search hint (speed only, the
    /// answers are exact whatever the hint; see [`ExactIndex3`]).
    pub(super) nn_model_to_target: Vec<Neighbour>,
    pub(super) nn_target_to_model: Vec<Neighbour>,
    pub(super) nn_model_to_target_2d: Vec<Neighbour>,
    /// Indices into the valid projected model points (`u_valid`).
    pub(super) nn_target_to_model_2d: Vec<Neighbour>,
    /// Index over the projected model points, rebuilt at every 2D iteration.
    pub(super) model_2d_index: Option<ExactIndex2>,
    pub(super) raw_2d: Vec<[f32; 2]>,
}

impl Scratch {
    pub(super) fn new(n: usize, n_target: usize) -> Self {
        Self {
            p: vec![Vec3::ZERO; n],
            g: vec![Vec3::ZERO; n],
            u: vec![Vec2::ZERO; n],
            u_valid_idx: Vec::new(),
            u_valid: Vec::new(),
            nn_model_to_target: vec![NO_NEIGHBOUR; n],
            nn_target_to_model: vec![NO_NEIGHBOUR; n_target],
            nn_model_to_target_2d: vec![NO_NEIGHBOUR; n],
            nn_target_to_model_2d: vec![NO_NEIGHBOUR; n_target],
            model_2d_index: None,
            raw_2d: Vec::with_capacity(n),
        }
    }
}

/// Not yet resolved (no hint).
pub(super) const NO_NEIGHBOUR: Neighbour = Neighbour { index: usize::MAX, distance_sq: f32::INFINITY };

/// Queries per [`ExactIndex::nearest_batch`] call.
pub(super) const BATCH: usize = 32;

/// kiddo's trees over the fixed sets ([`NnSearch::Kiddo`]).
pub(super) struct KiddoTrees {
    pub(super) model: KdTree3,
    pub(super) target: KdTree3,
    pub(super) target_2d: Option<KdTree2>,
}

/// One query at a time against a kiddo tree (the reference search).
pub(super) trait ReferenceSearch<const K: usize> {
    fn nearest_one(&self, q: &[f32; K]) -> Neighbour;
}

impl ReferenceSearch<3> for KdTree3 {
    fn nearest_one(&self, q: &[f32; 3]) -> Neighbour {
        self.nearest(Vec3::from_array(*q))
    }
}

impl ReferenceSearch<2> for KdTree2 {
    fn nearest_one(&self, q: &[f32; 2]) -> Neighbour {
        self.nearest(Vec2::from_array(*q))
    }
}

/// Exact nearest neighbours in `index` of the queries `query(i)` (`None`: skipped), in batches
/// of consecutive entries of `order` (a spatially compact order of the query slots). `out[i]`
/// holds the previous answer of slot `i` on input (the search hint) and the answer on output.
/// With `reference` (kiddo), each query goes to it instead, one at a time.
fn nearest_in_batches<const K: usize>(
    index: &ExactIndex<K>,
    reference: Option<&dyn ReferenceSearch<K>>,
    order: &[u32],
    mut query: impl FnMut(usize) -> Option<[f32; K]>,
    out: &mut [Neighbour],
) {
    let mut qs = [[0.0f32; K]; MAX_BATCH];
    let mut res = [NO_NEIGHBOUR; MAX_BATCH];
    let mut slots = [0usize; MAX_BATCH];
    if let Some(tree) = reference {
        for (i, o) in out.iter_mut().enumerate() {
            if let Some(q) = query(i) {
                *o = tree.nearest_one(&q);
            }
        }
        return;
    }
    for chunk in order.chunks(BATCH) {
        let mut nb = 0;
        for &i in chunk {
            let i = i as usize;
            if let Some(q) = query(i) {
                qs[nb] = q;
                res[nb] = out[i];
                slots[nb] = i;
                nb += 1;
            }
        }
        index.nearest_batch(&qs[..nb], &mut res[..nb]);
        for b in 0..nb {
            out[slots[b]] = res[b];
        }
    }
}

/// Left Jacobian of SO(3) at `w`.
pub(super) fn so3_left_jacobian(w: Vec3) -> Mat3 {
    let theta = w.length();
    let k = Mat3::from_cols(Vec3::new(0.0, w.z, -w.y), Vec3::new(-w.z, 0.0, w.x), Vec3::new(w.y, -w.x, 0.0));
    let (a, b) = if theta < 1e-4 {
        (0.5 - theta * theta / 24.0, 1.0 / 6.0 - theta * theta / 120.0)
    } else {
        ((1.0 - theta.cos()) / (theta * theta), (theta - theta.sin()) / (theta * theta * theta))
    };
    Mat3::IDENTITY + k * a + k * k * b
}

/// Which terms an evaluation counts (the paper's, or the refinement's).
#[derive(Clone, Copy)]
pub(super) struct Terms<'a> {
    /// Model points counted in the 3D model-to-target half (`None`: all).
    pub(super) visible: Option<&'a [bool]>,
    /// Model points counted in the 2D model-to-target half (`None`: as `visible`).
    pub(super) visible_2d: Option<&'a [bool]>,
    pub(super) use_2d: bool,
    pub(super) l1: f32,
    pub(super) l2: f32,
    /// The 2D target and its index, instead of the projected target points.
    pub(super) target_2d: Option<(&'a [Vec2], &'a ExactIndex2)>,
    /// The 3D target and its index, instead of the layout's target points.
    pub(super) target_3d: Option<(&'a [Vec3], &'a ExactIndex3)>,
    /// Geman-McClure scale (metres) of the 3D target-to-model half: `f(d) = c^2 d^2 / (c^2 + d^2)`
    /// instead of `d^2` (`None`: the configured distance).
    pub(super) robust_3d: Option<f32>,
    /// See [`RefineConfig::behind_m`](super::config::RefineConfig::behind_m).
    pub(super) behind_3d: Option<f32>,
    /// The contact term and its weight ([`RefineConfig::support_weight`](super::config::RefineConfig::support_weight)).
    pub(super) support: Option<(&'a Support, f32)>,
}

/// Geman-McClure: value and gradient factor (of the difference vector) from `d^2`.
#[inline]
fn geman_mcclure(c: f32, distance_sq: f32) -> (f32, f32) {
    let c2 = c * c;
    let den = c2 + distance_sq;
    (c2 * distance_sq / den, 2.0 * c2 * c2 / (den * den))
}

impl Prepared {
    /// The refinement's 3D target points: [`Self::refine_target`]'s when there is one, else the
    /// layout's.
    pub(super) fn refine_points(&self) -> &[Vec3] {
        self.refine_target.as_ref().map_or(self.target.as_slice(), |(t, _)| t.as_slice())
    }

    pub(super) fn scale(&self, rho: f32, param: ScaleParam) -> f32 {
        match param {
            ScaleParam::Log => self.s0 * rho.exp(),
            ScaleParam::Linear => self.s0 * rho,
        }
    }

    pub(super) fn rotation(params: &Params, base: Quat) -> Quat {
        (Quat::from_scaled_axis(params.rotation_increment) * base).normalize()
    }

    /// `camera_from_object` for parameters.
    pub(super) fn similarity(&self, params: &Params, base: Quat, config: &LayoutConfig) -> Similarity {
        let r = Self::rotation(params, base);
        let s = self.scale(params.rho, config.scale_param);
        Similarity::new(r, params.translation - s * (r * self.model_centroid), s)
    }

    /// Loss and gradient at `params` with the paper's terms; `visible` restricts the
    /// model-to-target halves.
    pub(super) fn evaluate(
        &self,
        params: &Params,
        base: Quat,
        config: &LayoutConfig,
        visible: Option<&[bool]>,
        use_2d: bool,
        s: &mut Scratch,
    ) -> Result<(LossParts, ParamGrad), LayoutError> {
        let terms = Terms {
            visible,
            visible_2d: None,
            use_2d,
            l1: config.lambda_3d,
            l2: config.lambda_2d,
            target_2d: None,
            target_3d: None,
            robust_3d: None,
            behind_3d: None,
            support: None,
        };
        self.evaluate_terms(params, base, config, &terms, s)
    }

    /// Loss and gradient at `params` for the given [`Terms`].
    pub(super) fn evaluate_terms(
        &self,
        params: &Params,
        base: Quat,
        config: &LayoutConfig,
        terms: &Terms<'_>,
        s: &mut Scratch,
    ) -> Result<(LossParts, ParamGrad), LayoutError> {
        let (visible, use_2d) = (terms.visible, terms.use_2d);
        let rot = Self::rotation(params, base);
        let r = Mat3::from_quat(rot);
        let scale = self.scale(params.rho, config.scale_param);
        let t = params.translation;
        let kind = config.distance;
        let (l1, l2) = (terms.l1, terms.l2);
        for (pi, &xi) in s.p.iter_mut().zip(&self.x) {
            *pi = t + scale * (r * xi);
        }
        s.g.fill(Vec3::ZERO);
        let is_vis = |i: usize| visible.is_none_or(|v| v[i]);
        let n_vis = (0..self.x.len()).filter(|&i| is_vis(i)).count().max(1) as f32;
        let (target, target_index, target_kiddo): (&[Vec3], &ExactIndex3, Option<&KdTree3>) = match terms.target_3d {
            Some((t, index)) => (t, index, None),
            None => (&self.target, &self.target_index, self.kiddo.as_ref().map(|k| &k.target)),
        };
        if s.nn_target_to_model.len() != target.len() {
            s.nn_target_to_model = vec![NO_NEIGHBOUR; target.len()];
        }
        let nt = target.len() as f32;

        // 3D, model -> target (target tree fixed in the camera frame).
        let mut mt = 0.0f64;
        {
            let p = &s.p;
            nearest_in_batches(
                target_index,
                target_kiddo.map(|k| k as _),
                self.model_index.leaf_order(),
                |i| is_vis(i).then(|| p[i].to_array()),
                &mut s.nn_model_to_target,
            );
        }
        for i in 0..s.p.len() {
            if !is_vis(i) {
                continue;
            }
            let nn = s.nn_model_to_target[i];
            mt += f64::from(kind.value(nn.distance_sq));
            let v = s.p[i] - target[nn.index];
            s.g[i] += (l1 * kind.grad_factor(nn.distance_sq) / n_vis) * v;
        }
        // 3D, target -> model (model tree fixed in the object frame).
        let rt = r.transpose();
        let inv_s = 1.0 / scale;
        let mut tm = 0.0f64;
        nearest_in_batches(
            &self.model_index,
            self.kiddo.as_ref().map(|k| &k.model as _),
            target_index.leaf_order(),
            |j| Some((inv_s * (rt * (target[j] - t))).to_array()),
            &mut s.nn_target_to_model,
        );
        for (j, &q) in target.iter().enumerate() {
            let nn = s.nn_target_to_model[j];
            let d2 = scale * scale * nn.distance_sq;
            let v = s.p[nn.index] - q;
            // A target point more than `tau` behind its model point along the ray does not pull.
            let behind = terms.behind_3d.filter(|&tau| (-v).dot(q.normalize_or_zero()) > tau);
            let (value, factor) = match (behind, terms.robust_3d) {
                (Some(tau), _) => (kind.value(tau * tau), 0.0),
                (None, Some(c)) => geman_mcclure(c, d2),
                (None, None) => (kind.value(d2), kind.grad_factor(d2)),
            };
            tm += f64::from(value);
            s.g[nn.index] += (l1 * factor / nt) * v;
        }
        let cd3d = ChamferTerms { a_to_b: (mt / f64::from(n_vis)) as f32, b_to_a: (tm / f64::from(nt)) as f32 };
        let mut cd2d = ChamferTerms::default();

        let (target_2d, target_2d_index, target_2d_kiddo): (&[Vec2], Option<&ExactIndex2>, Option<&KdTree2>) =
            match terms.target_2d {
                Some((t2, index)) => (t2, Some(index), None),
                None => (
                    &self.target_2d,
                    self.target_2d_index.as_ref(),
                    self.kiddo.as_ref().and_then(|k| k.target_2d.as_ref()),
                ),
            };
        let is_vis_2d = |i: usize| terms.visible_2d.map_or_else(|| is_vis(i), |v| v[i]);
        if use_2d && l2 > 0.0 {
            if let Some(t2_index) = target_2d_index {
                if s.nn_target_to_model_2d.len() != target_2d.len() {
                    s.nn_target_to_model_2d = vec![NO_NEIGHBOUR; target_2d.len()];
                }
                s.u_valid.clear();
                s.u_valid_idx.clear();
                for i in 0..s.p.len() {
                    if s.p[i].z > MIN_DEPTH_M {
                        s.u[i] = self.proj.project(s.p[i]);
                        s.u_valid.push(s.u[i]);
                        s.u_valid_idx.push(i as u32);
                    }
                }
                if !s.u_valid.is_empty() {
                    let n2 = s.u_valid_idx.iter().filter(|&&i| is_vis_2d(i as usize)).count().max(1) as f32;
                    let mut mt2 = 0.0f64;
                    {
                        let (p, u) = (&s.p, &s.u);
                        let order = self.model_index.leaf_order();
                        nearest_in_batches(
                            t2_index,
                            target_2d_kiddo.map(|t| t as _),
                            order,
                            |i| (p[i].z > MIN_DEPTH_M && is_vis_2d(i)).then(|| u[i].to_array()),
                            &mut s.nn_model_to_target_2d,
                        );
                    }
                    for &i in &s.u_valid_idx {
                        let i = i as usize;
                        if !is_vis_2d(i) {
                            continue;
                        }
                        let nn = s.nn_model_to_target_2d[i];
                        mt2 += f64::from(kind.value(nn.distance_sq));
                        let gu = (l2 * kind.grad_factor(nn.distance_sq) / n2) * (s.u[i] - target_2d[nn.index]);
                        s.g[i] += self.proj.pull_back(s.p[i], gu);
                    }
                    s.raw_2d.clear();
                    s.raw_2d.extend(s.u_valid.iter().map(|u| u.to_array()));
                    let model_2d_index = match s.model_2d_index.take() {
                        Some(mut index) => {
                            index.rebuild(&s.raw_2d)?;
                            index
                        }
                        None => ExactIndex2::new(&s.raw_2d)?,
                    };
                    let model_2d_kiddo = if target_2d_kiddo.is_some() { Some(KdTree2::new(&s.u_valid)?) } else { None };
                    nearest_in_batches(
                        &model_2d_index,
                        model_2d_kiddo.as_ref().map(|t| t as _),
                        t2_index.leaf_order(),
                        |j| Some(target_2d[j].to_array()),
                        &mut s.nn_target_to_model_2d,
                    );
                    s.model_2d_index = Some(model_2d_index);
                    let nt2 = target_2d.len() as f32;
                    let mut tm2 = 0.0f64;
                    for (j, &q) in target_2d.iter().enumerate() {
                        let nn = s.nn_target_to_model_2d[j];
                        let i = s.u_valid_idx[nn.index] as usize;
                        tm2 += f64::from(kind.value(nn.distance_sq));
                        let gu = (l2 * kind.grad_factor(nn.distance_sq) / nt2) * (s.u[i] - q);
                        s.g[i] += self.proj.pull_back(s.p[i], gu);
                    }
                    cd2d = ChamferTerms { a_to_b: (mt2 / f64::from(n2)) as f32, b_to_a: (tm2 / f64::from(nt2)) as f32 };
                }
            }
        }

        let contact = terms.support.map_or(0.0, |(support, w)| support.term(w, &s.p, &mut s.g));

        let mut g_t = Vec3::ZERO;
        let mut torque = Vec3::ZERO;
        let mut g_s = 0.0f32;
        for (pi, gi) in s.p.iter().zip(&s.g) {
            let a = *pi - t;
            g_t += *gi;
            torque += a.cross(*gi);
            g_s += gi.dot(a);
        }
        g_s *= inv_s;
        let g_rho = match config.scale_param {
            ScaleParam::Log => scale * g_s,
            ScaleParam::Linear => self.s0 * g_s,
        };
        let g_w = so3_left_jacobian(params.rotation_increment).transpose() * torque;
        let loss = l1 * cd3d.total() + if use_2d { l2 * cd2d.total() } else { 0.0 } + contact;
        Ok((LossParts { loss, cd3d, cd2d }, ParamGrad { translation: g_t, rotation_increment: g_w, rho: g_rho }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn left_jacobian_matches_finite_differences() {
        let w = Vec3::new(0.4, -0.9, 1.3);
        let v = Vec3::new(0.2, 0.5, -0.7);
        let j = so3_left_jacobian(w);
        let rv = Quat::from_scaled_axis(w) * v;
        let h = 1e-3;
        for k in 0..3 {
            let mut d = Vec3::ZERO;
            d[k] = h;
            let fd = (Quat::from_scaled_axis(w + d) * v - Quat::from_scaled_axis(w - d) * v) / (2.0 * h);
            // d(exp(w) v)/dw_k = -[Rv]x J e_k = J e_k x Rv
            let expected = j.col(k).cross(rv);
            assert!((fd - expected).length() < 1e-3, "k={k}: {fd} vs {expected}");
        }
    }
}
