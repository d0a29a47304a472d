//! Nearest-neighbour search on fixed point sets (k-d trees from the `kiddo` crate).
//!
//! The trees are immutable: build once, query many times. The layout optimiser keeps its 3D
//! trees fixed for a whole run (see `layout`), so only queries sit in its inner loop.

use glam::{Vec2, Vec3};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use std::num::NonZero;

/// Leaf bucket size of the trees (kiddo's default).
const BUCKET: usize = 8;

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

/// A fixed 3D point set with its tree and, per point, half the distance to its nearest other
/// point (the radius of a ball around the point that lies inside its Voronoi cell).
pub struct FixedIndex3 {
    pub tree: KdTree3,
    pub points: Vec<Vec3>,
    pub half_gap: Vec<f32>,
}

impl std::fmt::Debug for FixedIndex3 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FixedIndex3").field("len", &self.points.len()).finish()
    }
}

impl FixedIndex3 {
    /// # Errors
    /// As [`KdTree3::new`].
    pub fn new(points: Vec<Vec3>) -> Result<Self, NnError> {
        let tree = KdTree3::new(&points)?;
        let half_gap = points
            .iter()
            .map(|&p| 0.5 * tree.nearest_k(p, 2).get(1).map_or(f32::INFINITY, |n| n.distance_sq.sqrt()))
            .collect();
        Ok(Self { tree, points, half_gap })
    }
}

/// Exact nearest-neighbour queries for slowly moving query points against a [`FixedIndex3`].
///
/// Each query slot remembers its last nearest point `j`. If the query is now within
/// `half_gap[j]` of `p_j`, then `p_j` is still its nearest point: for any other point `k`,
/// `|q - p_k| >= |p_k - p_j| - |q - p_j| >= 2 half_gap[j] - |q - p_j| >= |q - p_j|`. Then no
/// tree query is needed; otherwise the tree answers. Results equal [`KdTree3::nearest`] (up to
/// ties).
#[derive(Debug, Clone, Default)]
pub struct CoherentNn {
    index: Vec<u32>,
    /// Tree queries made / total queries (statistics).
    pub refreshes: u64,
    pub queries: u64,
}

impl CoherentNn {
    /// Slots for `n` query points (all start unresolved).
    pub fn new(n: usize) -> Self {
        Self { index: vec![u32::MAX; n], refreshes: 0, queries: 0 }
    }

    /// Nearest point of `index` to `query` for slot `slot`.
    #[inline]
    pub fn nearest(&mut self, index: &FixedIndex3, slot: usize, query: Vec3) -> Neighbour {
        self.queries += 1;
        let j = self.index[slot];
        if j != u32::MAX {
            let j = j as usize;
            let d_sq = query.distance_squared(index.points[j]);
            let r = index.half_gap[j];
            if d_sq <= r * r {
                return Neighbour { index: j, distance_sq: d_sq };
            }
        }
        self.refreshes += 1;
        let nn = index.tree.nearest(query);
        self.index[slot] = nn.index as u32;
        nn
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

/// [`FixedIndex3`] in 2D.
pub struct FixedIndex2 {
    pub tree: KdTree2,
    pub points: Vec<Vec2>,
    pub half_gap: Vec<f32>,
}

impl std::fmt::Debug for FixedIndex2 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FixedIndex2").field("len", &self.points.len()).finish()
    }
}

impl FixedIndex2 {
    /// # Errors
    /// As [`KdTree2::new`].
    pub fn new(points: Vec<Vec2>) -> Result<Self, NnError> {
        let tree = KdTree2::new(&points)?;
        let half_gap = points
            .iter()
            .map(|&p| {
                let k = NonZero::new(2usize.min(points.len())).map(|k| tree.tree.nearest_n::<SquaredEuclidean>(&p.to_array(), k));
                0.5 * k.and_then(|v| v.get(1).map(|n| n.distance.sqrt())).unwrap_or(f32::INFINITY)
            })
            .collect();
        Ok(Self { tree, points, half_gap })
    }
}

/// [`CoherentNn`] for 2D queries against a [`FixedIndex2`].
#[derive(Debug, Clone, Default)]
pub struct CoherentNn2 {
    index: Vec<u32>,
    pub refreshes: u64,
    pub queries: u64,
}

impl CoherentNn2 {
    pub fn new(n: usize) -> Self {
        Self { index: vec![u32::MAX; n], refreshes: 0, queries: 0 }
    }

    #[inline]
    pub fn nearest(&mut self, index: &FixedIndex2, slot: usize, query: Vec2) -> Neighbour {
        self.queries += 1;
        let j = self.index[slot];
        if j != u32::MAX {
            let j = j as usize;
            let d_sq = query.distance_squared(index.points[j]);
            let r = index.half_gap[j];
            if d_sq <= r * r {
                return Neighbour { index: j, distance_sq: d_sq };
            }
        }
        self.refreshes += 1;
        let nn = index.tree.nearest(query);
        self.index[slot] = nn.index as u32;
        nn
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
    fn coherent_queries_equal_tree_queries() {
        let pts = random_points(400, 5);
        let index = FixedIndex3::new(pts.clone()).unwrap();
        let tree = &index.tree;
        let mut cache = CoherentNn::new(50);
        // Queries near the indexed points (as in a converging fit).
        let base: Vec<Vec3> = pts[..50].iter().map(|&p| p + Vec3::splat(0.001)).collect();
        for step in 0..200 {
            let shift = Vec3::new(0.0002 * step as f32, -0.0001 * step as f32, 0.0005 * (step as f32).sin());
            for (slot, &b) in base.iter().enumerate() {
                let q = b + shift;
                let exact = tree.nearest(q);
                let got = cache.nearest(&index, slot, q);
                assert!((got.distance_sq - exact.distance_sq).abs() <= 1e-6 * (1.0 + exact.distance_sq), "step {step} slot {slot}");
            }
        }
        assert!(cache.refreshes < cache.queries / 2, "{} of {}", cache.refreshes, cache.queries);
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
