//! Nearest-neighbour search on fixed point sets (k-d trees from the `kiddo` crate).
//!
//! The trees are immutable: build once, query many times. The layout optimiser keeps its 3D
//! trees fixed for a whole run (see `layout`), so only queries sit in its inner loop.

use glam::{Vec2, Vec3};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use std::num::NonZero;

/// Leaf bucket size of the trees (kiddo's default).
const BUCKET: usize = 32;

type Tree<const K: usize> = ImmutableKdTree<f32, u32, K, BUCKET>;

/// Errors of tree construction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NnError {
    #[error("cannot build a nearest-neighbour index on an empty point set")]
    Empty,
    #[error("point set has {0} points, more than the index supports (u32)")]
    TooMany(usize),
    #[error("point set has a non-finite coordinate")]
    NonFinite,
}

/// One neighbour: its index in the indexed set and the *squared* Euclidean distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    pub index: usize,
    pub distance_sq: f32,
}

fn check_len(n: usize) -> Result<(), NnError> {
    if n == 0 {
        return Err(NnError::Empty);
    }
    if n > u32::MAX as usize {
        return Err(NnError::TooMany(n));
    }
    Ok(())
}

/// A k-d tree over 3D points.
pub struct KdTree3 {
    tree: Tree<3>,
    len: usize,
}

impl std::fmt::Debug for KdTree3 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KdTree3").field("len", &self.len).finish()
    }
}

impl KdTree3 {
    /// Builds the tree.
    ///
    /// # Errors
    /// [`NnError`] when the set is empty, too large or has a non-finite point.
    pub fn new(points: &[Vec3]) -> Result<Self, NnError> {
        check_len(points.len())?;
        if points.iter().any(|p| !p.is_finite()) {
            return Err(NnError::NonFinite);
        }
        let raw: Vec<[f32; 3]> = points.iter().map(|p| p.to_array()).collect();
        Ok(Self { tree: Tree::<3>::new_from_slice(&raw), len: points.len() })
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nearest indexed point to `query`.
    #[inline]
    pub fn nearest(&self, query: Vec3) -> Neighbour {
        let nn = self.tree.nearest_one::<SquaredEuclidean>(&query.to_array());
        Neighbour { index: nn.item as usize, distance_sq: nn.distance }
    }

    /// The `k` nearest indexed points, closest first (fewer when the set is smaller).
    pub fn nearest_k(&self, query: Vec3, k: usize) -> Vec<Neighbour> {
        let Some(k) = NonZero::new(k.min(self.len)) else {
            return Vec::new();
        };
        self.tree
            .nearest_n::<SquaredEuclidean>(&query.to_array(), k)
            .into_iter()
            .map(|nn| Neighbour { index: nn.item as usize, distance_sq: nn.distance })
            .collect()
    }
}

/// A k-d tree over 2D points (projected point sets).
pub struct KdTree2 {
    tree: Tree<2>,
    len: usize,
}

impl std::fmt::Debug for KdTree2 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KdTree2").field("len", &self.len).finish()
    }
}

impl KdTree2 {
    /// Builds the tree.
    ///
    /// # Errors
    /// [`NnError`] when the set is empty, too large or has a non-finite point.
    pub fn new(points: &[Vec2]) -> Result<Self, NnError> {
        check_len(points.len())?;
        if points.iter().any(|p| !p.is_finite()) {
            return Err(NnError::NonFinite);
        }
        let raw: Vec<[f32; 2]> = points.iter().map(|p| p.to_array()).collect();
        Ok(Self { tree: Tree::<2>::new_from_slice(&raw), len: points.len() })
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    #[inline]
    pub fn nearest(&self, query: Vec2) -> Neighbour {
        let nn = self.tree.nearest_one::<SquaredEuclidean>(&query.to_array());
        Neighbour { index: nn.item as usize, distance_sq: nn.distance }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::rand_core::{RngCore, SeedableRng};

    fn random_points(n: usize, seed: u64) -> Vec<Vec3> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut u = || (rng.next_u32() as f32 / u32::MAX as f32) * 2.0 - 1.0;
        (0..n).map(|_| Vec3::new(u(), u(), u())).collect()
    }

    #[test]
    fn matches_brute_force() {
        let pts = random_points(500, 1);
        let queries = random_points(200, 2);
        let tree = KdTree3::new(&pts).unwrap();
        for q in queries {
            let nn = tree.nearest(q);
            let best = pts.iter().map(|p| p.distance_squared(q)).fold(f32::INFINITY, f32::min);
            assert!((nn.distance_sq - best).abs() < 1e-6);
            assert!((pts[nn.index].distance_squared(q) - best).abs() < 1e-6);
            let k = tree.nearest_k(q, 5);
            assert_eq!(k.len(), 5);
            assert!(k.windows(2).all(|w| w[0].distance_sq <= w[1].distance_sq));
        }
    }

    #[test]
    fn small_sets_and_errors() {
        assert_eq!(KdTree3::new(&[]).unwrap_err(), NnError::Empty);
        assert_eq!(KdTree3::new(&[Vec3::NAN]).unwrap_err(), NnError::NonFinite);
        let t = KdTree2::new(&[Vec2::new(1.0, 1.0)]).unwrap();
        assert_eq!(t.nearest(Vec2::ZERO).index, 0);
        assert!((t.nearest(Vec2::ZERO).distance_sq - 2.0).abs() < 1e-6);
    }
}
