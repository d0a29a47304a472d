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

/// Neighbours per point in the k-nearest-neighbour graph of a fixed index.
pub const GRAPH_K: usize = 16;

/// Most greedy steps on the neighbour graph before a query falls back to the tree.
const MAX_WALK: usize = 8;

/// Walks start only from a previous neighbour within this many half ring radii of the query.
const WALK_REACH: f32 = 3.0;

/// Half-gaps, graph rows and half ring radii from each point's `k + 1` nearest points
/// (`knn(i, k)`, the point itself among them).
fn build_graph(n: usize, mut knn: impl FnMut(usize, usize) -> Vec<Neighbour>) -> (Vec<f32>, Vec<u32>, Vec<f32>) {
    let mut half_gap = Vec::with_capacity(n);
    let mut graph = Vec::with_capacity(n * GRAPH_K);
    let mut half_ring = Vec::with_capacity(n);
    let want = (GRAPH_K + 1).min(n);
    for i in 0..n {
        let nn = knn(i, want);
        // The point itself may come anywhere among exact duplicates (distance 0): drop exactly
        // one entry, the one with index i (or the first, a duplicate at distance 0).
        let self_pos = nn.iter().position(|m| m.index == i).unwrap_or(0);
        let others: Vec<Neighbour> = nn.iter().enumerate().filter(|&(k, _)| k != self_pos).map(|(_, m)| *m).collect();
        half_gap.push(0.5 * others.first().map_or(f32::INFINITY, |m| m.distance_sq.sqrt()));
        let holds_all = others.len() + 1 >= n;
        half_ring.push(if holds_all { f32::INFINITY } else { 0.5 * others.last().map_or(f32::INFINITY, |m| m.distance_sq.sqrt()) });
        graph.extend((0..GRAPH_K).map(|k| others.get(k).map_or(i as u32, |m| m.index as u32)));
    }
    (half_gap, graph, half_ring)
}

/// A fixed 3D point set with its tree and, per point: half the distance to its nearest other
/// point (the radius of a ball around the point that lies inside its Voronoi cell), its
/// [`GRAPH_K`] nearest other points, and half the distance to the farthest of those.
pub struct FixedIndex3 {
    pub tree: KdTree3,
    pub points: Vec<Vec3>,
    pub half_gap: Vec<f32>,
    /// [`GRAPH_K`] neighbour indices per point, nearest first (padded with the point itself in
    /// sets of at most `GRAPH_K` points).
    pub graph: Vec<u32>,
    /// Half the distance to the farthest graph neighbour (`INFINITY` when the row holds every
    /// other point).
    pub half_ring: Vec<f32>,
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
        let (half_gap, graph, half_ring) = build_graph(points.len(), |i, k| tree.nearest_k(points[i], k));
        Ok(Self { tree, points, half_gap, graph, half_ring })
    }

    /// Exact nearest point by a greedy walk on the neighbour graph from `start` (at squared
    /// distance `d_sq` from `query`), or `None` when the walk cannot certify its answer.
    ///
    /// The walk stops at a point `c` none of whose graph neighbours is closer to `q`. Any point
    /// `p_k` outside `c`'s row has `|p_k - p_c| >= 2 half_ring[c]`, so
    /// `|q - p_k| >= 2 half_ring[c] - |q - p_c|`, which is `> |q - p_c|` when
    /// `|q - p_c| < half_ring[c]`: then, unless a row point is exactly as close (a tie, left to
    /// the tree so that ties resolve as in [`KdTree3::nearest`]), `c` is the unique nearest
    /// point of the whole set.
    #[inline]
    fn walk(&self, query: Vec3, start: usize, d_sq: f32) -> Option<Neighbour> {
        let (mut c, mut dc) = (start, d_sq);
        for _ in 0..MAX_WALK {
            let (mut best, mut best_d) = (c, dc);
            let mut tie = false;
            for &k in &self.graph[c * GRAPH_K..(c + 1) * GRAPH_K] {
                let k = k as usize;
                if k == c {
                    continue;
                }
                let d = query.distance_squared(self.points[k]);
                tie |= d == dc;
                if d < best_d {
                    best_d = d;
                    best = k;
                }
            }
            if best == c {
                // Strict: `c` is then the unique nearest point, which the tree returns too.
                let r = self.half_ring[c];
                return (!tie && dc < r * r).then_some(Neighbour { index: c, distance_sq: dc });
            }
            (c, dc) = (best, best_d);
        }
        None
    }
}

/// Exact nearest-neighbour queries for slowly moving query points against a [`FixedIndex3`].
///
/// Each query slot remembers its last nearest point `j`. If the query is now within
/// `half_gap[j]` of `p_j`, then `p_j` is still its nearest point: for any other point `k`,
/// `|q - p_k| >= |p_k - p_j| - |q - p_j| >= 2 half_gap[j] - |q - p_j| >= |q - p_j|`. Else a
/// greedy walk on the neighbour graph from `j` looks for a point it can certify the same way
/// with its whole graph row (see `FixedIndex3::walk`). Only when neither holds does the tree
/// answer. Results equal [`KdTree3::nearest`] (up to ties).
#[derive(Debug, Clone, Default)]
pub struct CoherentNn {
    index: Vec<u32>,
    /// Tree queries made / answers certified by a graph walk / total queries (statistics).
    pub refreshes: u64,
    pub walks: u64,
    pub queries: u64,
}

impl CoherentNn {
    /// Slots for `n` query points (all start unresolved).
    pub fn new(n: usize) -> Self {
        Self { index: vec![u32::MAX; n], refreshes: 0, walks: 0, queries: 0 }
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
            // A query far from its last neighbour (in units of that point's ring) is rarely
            // certified by a walk: go to the tree at once (a speed choice only; both are exact).
            let reach = WALK_REACH * index.half_ring[j];
            if d_sq <= reach * reach {
                if let Some(nn) = index.walk(query, j, d_sq) {
                    self.walks += 1;
                    self.index[slot] = nn.index as u32;
                    return nn;
                }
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

    /// The `k` nearest indexed points, closest first (fewer when the set is smaller).
    pub fn nearest_k(&self, query: Vec2, k: usize) -> Vec<Neighbour> {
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

/// A fixed 2D point set with its tree and, per point: half the distance to its nearest other
/// point (the radius of a ball around the point that lies inside its Voronoi cell), its
/// [`GRAPH_K`] nearest other points, and half the distance to the farthest of those.
pub struct FixedIndex2 {
    pub tree: KdTree2,
    pub points: Vec<Vec2>,
    pub half_gap: Vec<f32>,
    /// [`GRAPH_K`] neighbour indices per point, nearest first (padded with the point itself in
    /// sets of at most `GRAPH_K` points).
    pub graph: Vec<u32>,
    /// Half the distance to the farthest graph neighbour (`INFINITY` when the row holds every
    /// other point).
    pub half_ring: Vec<f32>,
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
        let (half_gap, graph, half_ring) = build_graph(points.len(), |i, k| tree.nearest_k(points[i], k));
        Ok(Self { tree, points, half_gap, graph, half_ring })
    }

    /// Exact nearest point by a greedy walk on the neighbour graph from `start` (at squared
    /// distance `d_sq` from `query`), or `None` when the walk cannot certify its answer.
    ///
    /// The walk stops at a point `c` none of whose graph neighbours is closer to `q`. Any point
    /// `p_k` outside `c`'s row has `|p_k - p_c| >= 2 half_ring[c]`, so
    /// `|q - p_k| >= 2 half_ring[c] - |q - p_c|`, which is `> |q - p_c|` when
    /// `|q - p_c| < half_ring[c]`: then, unless a row point is exactly as close (a tie, left to
    /// the tree so that ties resolve as in [`KdTree2::nearest`]), `c` is the unique nearest
    /// point of the whole set.
    #[inline]
    fn walk(&self, query: Vec2, start: usize, d_sq: f32) -> Option<Neighbour> {
        let (mut c, mut dc) = (start, d_sq);
        for _ in 0..MAX_WALK {
            let (mut best, mut best_d) = (c, dc);
            let mut tie = false;
            for &k in &self.graph[c * GRAPH_K..(c + 1) * GRAPH_K] {
                let k = k as usize;
                if k == c {
                    continue;
                }
                let d = query.distance_squared(self.points[k]);
                tie |= d == dc;
                if d < best_d {
                    best_d = d;
                    best = k;
                }
            }
            if best == c {
                // Strict: `c` is then the unique nearest point, which the tree returns too.
                let r = self.half_ring[c];
                return (!tie && dc < r * r).then_some(Neighbour { index: c, distance_sq: dc });
            }
            (c, dc) = (best, best_d);
        }
        None
    }
}

/// [`CoherentNn`] for 2D queries against a [`FixedIndex2`].
#[derive(Debug, Clone, Default)]
pub struct CoherentNn2 {
    index: Vec<u32>,
    /// Tree queries made / answers certified by a graph walk / total queries (statistics).
    pub refreshes: u64,
    pub walks: u64,
    pub queries: u64,
}

impl CoherentNn2 {
    /// Slots for `n` query points (all start unresolved).
    pub fn new(n: usize) -> Self {
        Self { index: vec![u32::MAX; n], refreshes: 0, walks: 0, queries: 0 }
    }

    /// Nearest point of `index` to `query` for slot `slot`.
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
            // A query far from its last neighbour (in units of that point's ring) is rarely
            // certified by a walk: go to the tree at once (a speed choice only; both are exact).
            let reach = WALK_REACH * index.half_ring[j];
            if d_sq <= reach * reach {
                if let Some(nn) = index.walk(query, j, d_sq) {
                    self.walks += 1;
                    self.index[slot] = nn.index as u32;
                    return nn;
                }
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

    /// Steps larger than the half-gaps: answers then come from graph walks, and must equal the
    /// tree's (same index, so ties too) and brute force.
    #[test]
    fn graph_walk_answers_equal_tree_queries() {
        let pts = random_points(600, 8);
        let index = FixedIndex3::new(pts.clone()).unwrap();
        let mut cache = CoherentNn::new(80);
        let pts2: Vec<Vec2> = pts.iter().map(|p| p.truncate()).collect();
        let index2 = FixedIndex2::new(pts2.clone()).unwrap();
        let mut cache2 = CoherentNn2::new(80);
        let base: Vec<Vec3> = pts[..80].iter().map(|&p| p + Vec3::new(0.01, -0.02, 0.015)).collect();
        for step in 0..100 {
            let shift = Vec3::new(0.004 * step as f32, -0.003 * step as f32, 0.02 * (step as f32 * 0.3).sin());
            for (slot, &b) in base.iter().enumerate() {
                let q = b + shift;
                let got = cache.nearest(&index, slot, q);
                let exact = index.tree.nearest(q);
                assert_eq!(got.index, exact.index, "3D step {step} slot {slot}");
                assert_eq!(got.distance_sq, exact.distance_sq);
                let best = pts.iter().map(|p| p.distance_squared(q)).fold(f32::INFINITY, f32::min);
                assert!((got.distance_sq - best).abs() <= 1e-6 * (1.0 + best));
                let q2 = q.truncate();
                let got2 = cache2.nearest(&index2, slot, q2);
                assert_eq!(got2.index, index2.tree.nearest(q2).index, "2D step {step} slot {slot}");
            }
        }
        assert!(cache.walks > cache.queries / 10, "walks {} of {}", cache.walks, cache.queries);
        assert!(cache2.walks > cache2.queries / 10, "2D walks {} of {}", cache2.walks, cache2.queries);
    }

    #[test]
    fn graph_rows_of_small_sets() {
        let pts = random_points(5, 9);
        let index = FixedIndex3::new(pts.clone()).unwrap();
        // Every row holds all 4 other points (padded with the point itself).
        assert!(index.half_ring.iter().all(|r| r.is_infinite()));
        for i in 0..5 {
            let row = &index.graph[i * GRAPH_K..(i + 1) * GRAPH_K];
            for k in (0..5).filter(|&k| k != i) {
                assert!(row.contains(&(k as u32)));
            }
        }
        let mut cache = CoherentNn::new(1);
        for q in random_points(50, 10) {
            assert_eq!(cache.nearest(&index, 0, q).index, index.tree.nearest(q).index);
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
