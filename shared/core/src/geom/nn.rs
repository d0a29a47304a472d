//! Nearest-neighbour search on fixed point sets (k-d trees from the `kiddo` crate).
//!
//! The trees are immutable: build once, query many times. The layout optimiser keeps its 3D
//! trees fixed for a whole run (see `layout`), so only queries sit in its inner loop.

use glam::{Vec2, Vec3, Vec4};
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

/// Points per leaf (cluster) of [`ExactIndex`]; leaves are padded to this size.
const LEAF: usize = 32;
/// Leaves per group (a second level of boxes, so that a batch tests few leaf boxes).
const GROUP: usize = 8;

/// Exact nearest-neighbour index for the layout optimiser's inner loop (K = 2 or 3), made for
/// the small fixed sets of the layout (a few thousand points) and batches of spatially compact
/// queries whose previous neighbours are known.
///
/// The points are split into leaves of at most [`LEAF`] points by median splits on the widest
/// axis (a k-d tree's leaves, without its stems); each leaf keeps the *tight* bounding box of its
/// points, and its coordinates in structure-of-arrays order, padded to [`LEAF`] with points at
/// infinity so that the distance loop has a fixed length (vectorised). A batch of queries
/// ([`ExactIndex::nearest_batch`]) starts from hints (each query's neighbour at the previous
/// iteration: their distances bound the search), tests every leaf box against the bounding box
/// of the batch (one pass over the flat box arrays, no branchy tree descent), and scans a
/// surviving leaf for each query whose own ball reaches it. Leaves whose box is farther than a
/// query's best distance cannot hold a nearer point (the box distance, rounding included, is a
/// lower bound), so the answer is exact and does not depend on the hints or the order: the point
/// with the smallest squared distance (computed as `(q - p) . (q - p)`, summed x, y, z, like
/// glam's `distance_squared`), the smallest index among exact ties.
///
/// kiddo's tree ([`KdTree3::nearest`]) is the reference; the tests check that both give the
/// same distance and, without ties, the same index. kiddo prunes with split planes (the
/// Arya-Mount distance to a node's *region*), which is weak for points on a surface queried from
/// off the surface, and descends one query at a time: measured 350 ns per query in the layout
/// loop against this index's (see BENCHMARKS.md).
#[derive(Clone)]
pub struct ExactIndex<const K: usize> {
    /// Bounding boxes of groups of [`GROUP`] consecutive leaves, one array per axis.
    group_lo: [Vec<f32>; K],
    group_hi: [Vec<f32>; K],
    /// Leaf bounding boxes, one array per axis.
    leaf_lo: [Vec<f32>; K],
    leaf_hi: [Vec<f32>; K],
    /// Coordinates of each leaf's points, padded, one array per axis.
    coords: [Vec<[Vec4; LEAF / 4]>; K],
    /// Original index of each leaf's points, ascending, then `u32::MAX` for padding.
    ids: Vec<[u32; LEAF]>,
    /// Original indices of the points in leaf order (no padding).
    order: Vec<u32>,
    /// Original points (for the hints' distances).
    points: Vec<[f32; K]>,
}

impl<const K: usize> std::fmt::Debug for ExactIndex<K> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExactIndex").field("len", &self.points.len()).field("leaves", &self.ids.len()).finish()
    }
}

#[inline]
fn dist_sq<const K: usize>(a: &[f32; K], b: &[f32; K]) -> f32 {
    let mut d = 0.0f32;
    for k in 0..K {
        let t = a[k] - b[k];
        d += t * t;
    }
    d
}

/// Most queries in one [`ExactIndex::nearest_batch`] call.
pub const MAX_BATCH: usize = 32;

impl<const K: usize> ExactIndex<K> {
    /// Builds the index over `points`.
    ///
    /// # Errors
    /// [`NnError`] when the set is empty, too large or has a non-finite point.
    pub fn new(points: &[[f32; K]]) -> Result<Self, NnError> {
        let mut index = Self {
            group_lo: std::array::from_fn(|_| Vec::new()),
            group_hi: std::array::from_fn(|_| Vec::new()),
            leaf_lo: std::array::from_fn(|_| Vec::new()),
            leaf_hi: std::array::from_fn(|_| Vec::new()),
            coords: std::array::from_fn(|_| Vec::new()),
            ids: Vec::new(),
            order: Vec::new(),
            points: Vec::new(),
        };
        index.rebuild(points)?;
        Ok(index)
    }

    /// Rebuilds the index over new points, reusing the buffers (no allocation once they are
    /// large enough).
    ///
    /// # Errors
    /// As [`ExactIndex::new`]; the index is then empty and must not be queried.
    pub fn rebuild(&mut self, points: &[[f32; K]]) -> Result<(), NnError> {
        for v in self
            .group_lo
            .iter_mut()
            .chain(self.group_hi.iter_mut())
            .chain(self.leaf_lo.iter_mut())
            .chain(self.leaf_hi.iter_mut())
        {
            v.clear();
        }
        for c in &mut self.coords {
            c.clear();
        }
        self.ids.clear();
        self.points.clear();
        self.order.clear();
        check_len(points.len())?;
        if points.iter().any(|p| p.iter().any(|c| !c.is_finite())) {
            return Err(NnError::NonFinite);
        }
        self.points.extend_from_slice(points);
        self.order.extend(0..points.len() as u32);
        let mut order = std::mem::take(&mut self.order);
        self.split(&mut order);
        self.order = order;
        let n_leaves = self.leaf_lo[0].len();
        for g in (0..n_leaves).step_by(GROUP) {
            let end = (g + GROUP).min(n_leaves);
            for k in 0..K {
                let lo = self.leaf_lo[k][g..end].iter().fold(f32::INFINITY, |a, &b| a.min(b));
                let hi = self.leaf_hi[k][g..end].iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
                self.group_lo[k].push(lo);
                self.group_hi[k].push(hi);
            }
        }
        Ok(())
    }

    /// Splits `perm` at the median of its widest axis until a part fits a leaf, then appends it.
    fn split(&mut self, perm: &mut [u32]) {
        let mut lo = [f32::INFINITY; K];
        let mut hi = [f32::NEG_INFINITY; K];
        for &i in perm.iter() {
            let p = &self.points[i as usize];
            for k in 0..K {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if perm.len() <= LEAF {
            // Ascending ids: the first of equal distances in a leaf is the smallest index.
            perm.sort_unstable();
            let mut ids = [u32::MAX; LEAF];
            ids[..perm.len()].copy_from_slice(perm);
            for k in 0..K {
                self.leaf_lo[k].push(lo[k]);
                self.leaf_hi[k].push(hi[k]);
                let mut c = [f32::INFINITY; LEAF];
                for (slot, &i) in c.iter_mut().zip(perm.iter()) {
                    *slot = self.points[i as usize][k];
                }
                self.coords[k].push(std::array::from_fn(|v| Vec4::from_slice(&c[4 * v..4 * v + 4])));
            }
            self.ids.push(ids);
            return;
        }
        let mut axis = 0;
        for k in 1..K {
            if hi[k] - lo[k] > hi[axis] - lo[axis] {
                axis = k;
            }
        }
        let mid = perm.len() / 2;
        let points = &self.points;
        perm.select_nth_unstable_by(mid, |&a, &b| points[a as usize][axis].total_cmp(&points[b as usize][axis]));
        let (left, right) = perm.split_at_mut(mid);
        self.split(left);
        self.split(right);
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The indexed points, in their original order.
    pub fn points(&self) -> &[[f32; K]] {
        &self.points
    }

    /// The point indices in leaf order: consecutive runs are spatially compact, so chunks of this
    /// order make good batches for [`ExactIndex::nearest_batch`] when the query points are a
    /// similarity (or projection) of this set's points.
    pub fn leaf_order(&self) -> &[u32] {
        &self.order
    }

    /// The nearest indexed point to `query` (exact; see the type docs). `hint`, when it is a
    /// valid index, only speeds the search up.
    #[inline]
    pub fn nearest(&self, query: &[f32; K], hint: Option<usize>) -> Neighbour {
        let mut r = [Neighbour { index: hint.unwrap_or(usize::MAX), distance_sq: f32::INFINITY }];
        self.nearest_batch(std::slice::from_ref(query), &mut r);
        r[0]
    }

    /// Exact nearest neighbours of up to [`MAX_BATCH`] queries (see the type docs). On input,
    /// `result[b].index` is query `b`'s hint (ignored when out of range); it is overwritten by
    /// the answer, which equals [`ExactIndex::nearest`]'s. The batch is faster the more compact
    /// the queries are and the closer the hints are to the answers.
    ///
    /// # Panics
    /// When `queries.len() != result.len()` or the batch exceeds [`MAX_BATCH`].
    pub fn nearest_batch(&self, queries: &[[f32; K]], result: &mut [Neighbour]) {
        let nb = queries.len();
        assert!(nb == result.len() && nb <= MAX_BATCH, "batch of {nb} queries, {} results", result.len());
        let mut best_d = [f32::INFINITY; MAX_BATCH];
        let mut best_i = [u32::MAX; MAX_BATCH];
        let mut lo = [f32::INFINITY; K];
        let mut hi = [f32::NEG_INFINITY; K];
        // The queries by axis, 4 per vector (padding at infinity: never scanned).
        let mut qt = [[f32::INFINITY; MAX_BATCH]; K];
        for b in 0..nb {
            let q = &queries[b];
            for k in 0..K {
                qt[k][b] = q[k];
                lo[k] = lo[k].min(q[k]);
                hi[k] = hi[k].max(q[k]);
            }
            let h = result[b].index;
            if h < self.points.len() {
                best_d[b] = dist_sq(q, &self.points[h]);
                best_i[b] = h as u32;
            }
        }
        let nv = nb.div_ceil(4);
        // Padding slots never bound the search (and are masked out of the scans).
        for d in &mut best_d[nb..] {
            *d = 0.0;
        }
        let max_of = |d: &[f32; MAX_BATCH]| {
            let mut m = Vec4::ZERO;
            for v in 0..nv {
                m = m.max(Vec4::from_slice(&d[4 * v..4 * v + 4]));
            }
            m.max_element()
        };
        let mut bound = max_of(&best_d);
        let batch_mask: u32 = if nb == 32 { u32::MAX } else { (1u32 << nb) - 1 };
        let box_to_batch = |l: &[Vec<f32>; K], h: &[Vec<f32>; K], i: usize| {
            let mut d = 0.0f32;
            for k in 0..K {
                let t = (l[k][i] - hi[k]).max(lo[k] - h[k][i]).max(0.0);
                d += t * t;
            }
            d
        };
        let n_leaves = self.ids.len();
        for group in 0..self.group_lo[0].len() {
            if box_to_batch(&self.group_lo, &self.group_hi, group) > bound {
                continue;
            }
            for leaf in group * GROUP..((group + 1) * GROUP).min(n_leaves) {
                if box_to_batch(&self.leaf_lo, &self.leaf_hi, leaf) > bound {
                    continue;
                }
                // The queries whose ball reaches the leaf's box (box distances 4 queries at a
                // time), as a bit mask.
                let mut reach = 0u32;
                for v in 0..nv {
                    let mut acc = Vec4::ZERO;
                    for (k, qk) in qt.iter().enumerate() {
                        let (l, h) = (Vec4::splat(self.leaf_lo[k][leaf]), Vec4::splat(self.leaf_hi[k][leaf]));
                        let q = Vec4::from_slice(&qk[4 * v..4 * v + 4]);
                        let t = (l - q).max(q - h).max(Vec4::ZERO);
                        acc += t * t;
                    }
                    reach |= acc.cmple(Vec4::from_slice(&best_d[4 * v..4 * v + 4])).bitmask() << (4 * v);
                }
                reach &= batch_mask;
                let ids = &self.ids[leaf];
                let mut improved = false;
                while reach != 0 {
                    let b = reach.trailing_zeros() as usize;
                    reach &= reach - 1;
                    // Squared distances to the leaf's points, 4 at a time: ((x^2 + y^2) + z^2),
                    // the same sum as `dist_sq`.
                    let q = &queries[b];
                    let mut d = [Vec4::ZERO; LEAF / 4];
                    for (k, &qc) in q.iter().enumerate() {
                        let qk = Vec4::splat(qc);
                        let c = &self.coords[k][leaf];
                        for v in 0..LEAF / 4 {
                            let t = qk - c[v];
                            d[v] = if k == 0 { t * t } else { d[v] + t * t };
                        }
                    }
                    let mut lanes = d[0];
                    for dv in &d[1..] {
                        lanes = lanes.min(*dv);
                    }
                    let m = lanes.min_element();
                    if m <= best_d[b] {
                        // Ids ascend in a leaf: the first position of the minimum is its smallest id.
                        let mv = Vec4::splat(m);
                        let mut id = u32::MAX;
                        for (v, dv) in d.iter().enumerate() {
                            let mask = dv.cmpeq(mv).bitmask();
                            if mask != 0 {
                                id = ids[4 * v + mask.trailing_zeros() as usize];
                                break;
                            }
                        }
                        if m < best_d[b] {
                            best_d[b] = m;
                            best_i[b] = id;
                            improved = true;
                        } else if id < best_i[b] {
                            best_i[b] = id;
                        }
                    }
                }
                if improved {
                    bound = max_of(&best_d);
                }
            }
        }
        for b in 0..nb {
            result[b] = if best_i[b] == u32::MAX {
                // Only for a non-finite query: no distance compares below infinity.
                Neighbour { index: 0, distance_sq: f32::INFINITY }
            } else {
                Neighbour { index: best_i[b] as usize, distance_sq: best_d[b] }
            };
        }
    }
}

/// [`ExactIndex`] over 3D points.
pub type ExactIndex3 = ExactIndex<3>;
/// [`ExactIndex`] over 2D points.
pub type ExactIndex2 = ExactIndex<2>;

impl ExactIndex<3> {
    /// Builds the index over glam points.
    ///
    /// # Errors
    /// As [`ExactIndex::new`].
    pub fn from_vec3(points: &[Vec3]) -> Result<Self, NnError> {
        let raw: Vec<[f32; 3]> = points.iter().map(|p| p.to_array()).collect();
        Self::new(&raw)
    }

    #[inline]
    pub fn nearest_vec3(&self, query: Vec3, hint: Option<usize>) -> Neighbour {
        self.nearest(&query.to_array(), hint)
    }
}

impl ExactIndex<2> {
    /// Builds the index over glam points.
    ///
    /// # Errors
    /// As [`ExactIndex::new`].
    pub fn from_vec2(points: &[Vec2]) -> Result<Self, NnError> {
        let raw: Vec<[f32; 2]> = points.iter().map(|p| p.to_array()).collect();
        Self::new(&raw)
    }

    #[inline]
    pub fn nearest_vec2(&self, query: Vec2, hint: Option<usize>) -> Neighbour {
        self.nearest(&query.to_array(), hint)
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

    /// Brute force with the index's tie rule (smallest distance, then smallest index).
    fn brute<const K: usize>(pts: &[[f32; K]], q: &[f32; K]) -> Neighbour {
        let mut best = Neighbour { index: usize::MAX, distance_sq: f32::INFINITY };
        for (i, p) in pts.iter().enumerate() {
            let d = dist_sq(q, p);
            if d < best.distance_sq {
                best = Neighbour { index: i, distance_sq: d };
            }
        }
        best
    }

    /// Point sets like the layout's: surface samples of a box (whole faces share a coordinate,
    /// hard for split-plane trees) and random clouds, with queries near and far.
    fn cases() -> Vec<(Vec<Vec3>, Vec<Vec3>)> {
        let boxy = crate::geom::sampling::sample_surface(
            &crate::geom::mesh::Mesh::cuboid(Vec3::new(0.08, 0.05, 0.03)),
            2048,
            3,
        )
        .unwrap()
        .points;
        let partial: Vec<Vec3> = boxy.iter().copied().filter(|p| p.z > 0.0 || p.x > 0.07).collect();
        let queries_near: Vec<Vec3> =
            boxy.iter().zip(random_points(boxy.len(), 9)).map(|(&p, r)| p + 0.004 * r).collect();
        let queries_far: Vec<Vec3> = random_points(2000, 10).into_iter().map(|r| 0.2 * r).collect();
        let cloud = random_points(4096, 11);
        vec![
            (boxy.clone(), queries_near.clone()),
            (boxy, queries_far.clone()),
            (partial.clone(), queries_near),
            (partial, queries_far),
            (cloud, random_points(3000, 12).into_iter().map(|r| 1.3 * r).collect()),
        ]
    }

    /// The fast index equals kiddo's tree (the reference) and brute force: same squared distance
    /// bit for bit, same index (no exact ties in these sets), with and without hints, single
    /// queries and batches.
    #[test]
    fn exact_index_equals_kiddo_and_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(77);
        for (case, (pts, queries)) in cases().into_iter().enumerate() {
            let kiddo = KdTree3::new(&pts).unwrap();
            let index = ExactIndex3::from_vec3(&pts).unwrap();
            let raw: Vec<[f32; 3]> = pts.iter().map(|p| p.to_array()).collect();
            let mut mismatches_kiddo = 0;
            for chunk in queries.chunks(MAX_BATCH) {
                let qs: Vec<[f32; 3]> = chunk.iter().map(|q| q.to_array()).collect();
                // Hints: none, random, or a point near the answer.
                let mut res: Vec<Neighbour> = (0..qs.len())
                    .map(|_| Neighbour { index: (rng.next_u32() as usize) % (pts.len() + 100), distance_sq: 0.0 })
                    .collect();
                index.nearest_batch(&qs, &mut res);
                for (b, q) in qs.iter().enumerate() {
                    let bf = brute(&raw, q);
                    assert_eq!(res[b], bf, "case {case}: batch answer vs brute force");
                    assert_eq!(index.nearest(q, None), bf, "case {case}: single, no hint");
                    assert_eq!(index.nearest(q, Some(bf.index ^ 1)), bf, "case {case}: single, near hint");
                    let k = kiddo.nearest(Vec3::from_array(*q));
                    assert_eq!(k.distance_sq, bf.distance_sq, "case {case}: kiddo distance");
                    if k.index != bf.index {
                        mismatches_kiddo += 1;
                        assert_eq!(
                            dist_sq(q, &raw[k.index]),
                            bf.distance_sq,
                            "case {case}: kiddo's point is not a tie"
                        );
                    }
                }
            }
            assert_eq!(mismatches_kiddo, 0, "case {case}: ties between kiddo and the index");
        }
    }

    /// 2D sets like the projected target: pixel-grid points (many equal coordinates).
    #[test]
    fn exact_index_equals_kiddo_on_pixel_grids_2d() {
        let mut grid = Vec::new();
        for y in 0..60 {
            for x in 0..70 {
                if (x - 35) * (x - 35) + (y - 30) * (y - 30) < 900 {
                    grid.push(Vec2::new((x as f32 - 320.0) / 240.0, (y as f32 - 240.0) / 240.0));
                }
            }
        }
        let queries: Vec<Vec2> =
            random_points(3000, 21).into_iter().map(|r| Vec2::new(-1.2 + 0.2 * r.x, -0.85 + 0.2 * r.y)).collect();
        let kiddo = KdTree2::new(&grid).unwrap();
        let index = ExactIndex2::from_vec2(&grid).unwrap();
        let raw: Vec<[f32; 2]> = grid.iter().map(|p| p.to_array()).collect();
        let mut kiddo_wrong = 0;
        for q in &queries {
            let bf = brute(&raw, &q.to_array());
            assert_eq!(index.nearest_vec2(*q, None), bf);
            let k = kiddo.nearest(*q);
            if k.distance_sq != bf.distance_sq {
                kiddo_wrong += 1;
            }
        }
        assert_eq!(kiddo_wrong, 0, "kiddo answers differing from brute force");
    }

    /// Exact ties go to the smallest index, whatever the hint and the batch.
    #[test]
    fn ties_go_to_the_smallest_index() {
        let pts = [[1.0f32, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]];
        let index = ExactIndex2::new(&pts).unwrap();
        for hint in [None, Some(0), Some(3), Some(4), Some(99)] {
            assert_eq!(index.nearest(&[0.0, 0.0], hint), Neighbour { index: 0, distance_sq: 1.0 });
            assert_eq!(index.nearest(&[2.0, 0.0], hint), Neighbour { index: 0, distance_sq: 1.0 });
        }
        let mut res = [Neighbour { index: 4, distance_sq: 0.0 }, Neighbour { index: 2, distance_sq: 0.0 }];
        index.nearest_batch(&[[0.5, 0.5], [-0.5, -0.5]], &mut res);
        assert_eq!(res[0], Neighbour { index: 0, distance_sq: 0.5 });
        assert_eq!(res[1], Neighbour { index: 2, distance_sq: 0.5 });
        let mut index = index;
        index.rebuild(&[[3.0, 3.0]]).unwrap();
        assert_eq!(index.nearest(&[0.0, 0.0], Some(4)), Neighbour { index: 0, distance_sq: 18.0 });
        assert_eq!(index.rebuild(&[]).unwrap_err(), NnError::Empty);
        assert_eq!(ExactIndex2::new(&[[f32::NAN, 0.0]]).unwrap_err(), NnError::NonFinite);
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
