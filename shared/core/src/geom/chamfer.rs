//! Chamfer distances between point sets, in 3D and in 2D (projected), with gradients.
//!
//! Definition used everywhere in this crate (the PyTorch3D `chamfer_distance` convention):
//! `CD(A, B) = mean_{a in A} f(min_b |a - b|) + mean_{b in B} f(min_a |a - b|)` where `f(d) = d^2`
//! for [`DistanceKind::Squared`] (the default, as PyTorch3D) or `f(d) = d` for
//! [`DistanceKind::Plain`]. Both halves are reported separately in [`ChamferTerms`].
//!
//! Gradients are with respect to the points of the first set `A` (the moving model points); the
//! nearest-neighbour assignment is treated as constant (it is piecewise constant almost
//! everywhere, as in autograd implementations).

use crate::geom::nn::{KdTree2, KdTree3, NnError};
use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// Squared or plain Euclidean distance inside the Chamfer means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistanceKind {
    /// `f(d) = d^2` (PyTorch3D's default).
    #[default]
    Squared,
    /// `f(d) = d`.
    Plain,
}

impl DistanceKind {
    /// `f(d)` from the squared distance.
    #[inline]
    pub fn value(self, distance_sq: f32) -> f32 {
        match self {
            Self::Squared => distance_sq,
            Self::Plain => distance_sq.sqrt(),
        }
    }

    /// `df/dv` for the difference vector `v` (with `|v|^2 = distance_sq`), as a factor of `v`:
    /// the gradient is `factor * v` (`2` for squared, `1/|v|` for plain, 0 at `v = 0`).
    #[inline]
    pub fn grad_factor(self, distance_sq: f32) -> f32 {
        match self {
            Self::Squared => 2.0,
            Self::Plain => {
                if distance_sq > 1e-20 {
                    1.0 / distance_sq.sqrt()
                } else {
                    0.0
                }
            }
        }
    }
}

/// The two halves of a Chamfer distance.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ChamferTerms {
    /// `mean_{a in A} f(min_b |a - b|)`.
    pub a_to_b: f32,
    /// `mean_{b in B} f(min_a |a - b|)`.
    pub b_to_a: f32,
}

impl ChamferTerms {
    pub fn total(&self) -> f32 {
        self.a_to_b + self.b_to_a
    }
}

/// Chamfer distance between two 3D sets.
///
/// # Errors
/// [`NnError`] when a set is empty or non-finite.
pub fn chamfer_3d(a: &[Vec3], b: &[Vec3], kind: DistanceKind) -> Result<ChamferTerms, NnError> {
    let ta = KdTree3::new(a)?;
    let tb = KdTree3::new(b)?;
    Ok(ChamferTerms { a_to_b: mean_to_tree3(a, &tb, kind), b_to_a: mean_to_tree3(b, &ta, kind) })
}

/// `mean_{p in points} f(min_q |p - q|)` against an indexed set.
pub fn mean_to_tree3(points: &[Vec3], tree: &KdTree3, kind: DistanceKind) -> f32 {
    if points.is_empty() {
        return 0.0;
    }
    let s: f64 = points.iter().map(|&p| f64::from(kind.value(tree.nearest(p).distance_sq))).sum();
    (s / points.len() as f64) as f32
}

/// Chamfer distance of 3D sets and its gradient with respect to each point of `a`
/// (`grad_a` is overwritten; it must have `a.len()` entries).
///
/// # Errors
/// [`NnError`] when a set is empty or non-finite.
pub fn chamfer_3d_with_grad(
    a: &[Vec3],
    b: &[Vec3],
    kind: DistanceKind,
    grad_a: &mut [Vec3],
) -> Result<ChamferTerms, NnError> {
    assert_eq!(grad_a.len(), a.len(), "grad_a must have one entry per point of a");
    let ta = KdTree3::new(a)?;
    let tb = KdTree3::new(b)?;
    grad_a.fill(Vec3::ZERO);
    let (na, nb) = (a.len() as f32, b.len() as f32);
    let mut terms = ChamferTerms::default();
    for (i, &p) in a.iter().enumerate() {
        let nn = tb.nearest(p);
        terms.a_to_b += kind.value(nn.distance_sq) / na;
        grad_a[i] += kind.grad_factor(nn.distance_sq) / na * (p - b[nn.index]);
    }
    for &q in b {
        let nn = ta.nearest(q);
        terms.b_to_a += kind.value(nn.distance_sq) / nb;
        grad_a[nn.index] += kind.grad_factor(nn.distance_sq) / nb * (a[nn.index] - q);
    }
    Ok(terms)
}

/// Chamfer distance between two 2D sets.
///
/// # Errors
/// [`NnError`] when a set is empty or non-finite.
pub fn chamfer_2d(a: &[Vec2], b: &[Vec2], kind: DistanceKind) -> Result<ChamferTerms, NnError> {
    let mut g = vec![Vec2::ZERO; a.len()];
    chamfer_2d_with_grad(a, b, kind, &mut g)
}

/// Chamfer distance of 2D sets and its gradient with respect to each point of `a`.
///
/// # Errors
/// [`NnError`] when a set is empty or non-finite.
pub fn chamfer_2d_with_grad(
    a: &[Vec2],
    b: &[Vec2],
    kind: DistanceKind,
    grad_a: &mut [Vec2],
) -> Result<ChamferTerms, NnError> {
    assert_eq!(grad_a.len(), a.len(), "grad_a must have one entry per point of a");
    let ta = KdTree2::new(a)?;
    let tb = KdTree2::new(b)?;
    grad_a.fill(Vec2::ZERO);
    let (na, nb) = (a.len() as f32, b.len() as f32);
    let mut terms = ChamferTerms::default();
    for (i, &p) in a.iter().enumerate() {
        let nn = tb.nearest(p);
        terms.a_to_b += kind.value(nn.distance_sq) / na;
        grad_a[i] += kind.grad_factor(nn.distance_sq) / na * (p - b[nn.index]);
    }
    for &q in b {
        let nn = ta.nearest(q);
        terms.b_to_a += kind.value(nn.distance_sq) / nb;
        grad_a[nn.index] += kind.grad_factor(nn.distance_sq) / nb * (a[nn.index] - q);
    }
    Ok(terms)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::rand_core::{RngCore, SeedableRng};

    fn random3(n: usize, seed: u64) -> Vec<Vec3> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut u = || (rng.next_u32() as f32 / u32::MAX as f32) * 2.0 - 1.0;
        (0..n).map(|_| Vec3::new(u(), u(), u())).collect()
    }

    #[test]
    fn symmetric_and_zero_on_identical_sets() {
        let a = random3(300, 1);
        let b = random3(500, 2);
        for kind in [DistanceKind::Squared, DistanceKind::Plain] {
            let ab = chamfer_3d(&a, &b, kind).unwrap();
            let ba = chamfer_3d(&b, &a, kind).unwrap();
            assert!((ab.total() - ba.total()).abs() < 1e-6);
            assert!((ab.a_to_b - ba.b_to_a).abs() < 1e-6);
            assert!(ab.total() > 0.0);
            assert_eq!(chamfer_3d(&a, &a, kind).unwrap().total(), 0.0);
            let a2: Vec<Vec2> = a.iter().map(|p| p.truncate()).collect();
            let b2: Vec<Vec2> = b.iter().map(|p| p.truncate()).collect();
            let ab2 = chamfer_2d(&a2, &b2, kind).unwrap();
            let ba2 = chamfer_2d(&b2, &a2, kind).unwrap();
            assert!((ab2.total() - ba2.total()).abs() < 1e-6);
            assert_eq!(chamfer_2d(&a2, &a2, kind).unwrap().total(), 0.0);
        }
    }

    #[test]
    fn known_value() {
        let a = [Vec3::ZERO];
        let b = [Vec3::new(3.0, 4.0, 0.0), Vec3::new(0.0, 0.0, 10.0)];
        let sq = chamfer_3d(&a, &b, DistanceKind::Squared).unwrap();
        assert!((sq.a_to_b - 25.0).abs() < 1e-5 && (sq.b_to_a - 62.5).abs() < 1e-4);
        let pl = chamfer_3d(&a, &b, DistanceKind::Plain).unwrap();
        assert!((pl.a_to_b - 5.0).abs() < 1e-5 && (pl.b_to_a - 7.5).abs() < 1e-5);
    }

    /// Central finite differences in f64-friendly step sizes; the NN assignment must not change
    /// within the step, which holds for random sets and a small step almost surely.
    #[test]
    fn gradients_match_finite_differences() {
        let a = random3(40, 3);
        let b = random3(60, 4);
        for kind in [DistanceKind::Squared, DistanceKind::Plain] {
            let mut g = vec![Vec3::ZERO; a.len()];
            chamfer_3d_with_grad(&a, &b, kind, &mut g).unwrap();
            let h = 1e-3f32;
            for i in [0usize, 7, 19, 39] {
                for axis in 0..3 {
                    let mut ap = a.clone();
                    let mut am = a.clone();
                    ap[i][axis] += h;
                    am[i][axis] -= h;
                    let fd = (chamfer_3d(&ap, &b, kind).unwrap().total() - chamfer_3d(&am, &b, kind).unwrap().total())
                        / (2.0 * h);
                    assert!(
                        (fd - g[i][axis]).abs() < 2e-3 * (1.0 + fd.abs()),
                        "{kind:?} i={i} axis={axis}: fd {fd} vs {}",
                        g[i][axis]
                    );
                }
            }
            let a2: Vec<Vec2> = a.iter().map(|p| p.truncate()).collect();
            let b2: Vec<Vec2> = b.iter().map(|p| p.truncate()).collect();
            let mut g2 = vec![Vec2::ZERO; a2.len()];
            chamfer_2d_with_grad(&a2, &b2, kind, &mut g2).unwrap();
            for i in [1usize, 11, 23] {
                for axis in 0..2 {
                    let mut ap = a2.clone();
                    let mut am = a2.clone();
                    ap[i][axis] += h;
                    am[i][axis] -= h;
                    let fd = (chamfer_2d(&ap, &b2, kind).unwrap().total()
                        - chamfer_2d(&am, &b2, kind).unwrap().total())
                        / (2.0 * h);
                    assert!(
                        (fd - g2[i][axis]).abs() < 2e-3 * (1.0 + fd.abs()),
                        "2D {kind:?} i={i}: fd {fd} vs {}",
                        g2[i][axis]
                    );
                }
            }
        }
    }
}
