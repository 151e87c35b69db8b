//! Exact nearest-neighbour search over 3-D points: a KD-tree shared by outlier removal
//! ([`super::outliers`]) and Euclidean clustering ([`super::clusters`]).
//!
//! Results are exact (no approximation, unlike FLANN's randomised trees) and reproducible: they
//! are sorted by (squared distance, index), so equidistant points, duplicates included, come out
//! lowest index first. Distances are computed in `f64` from the `f32` coordinates, always by the
//! same expression ([`dist2`]), so a brute-force scan using it gives bit-identical results.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Points per leaf. Small enough to prune well, large enough that the tree stays shallow.
const LEAF_SIZE: usize = 12;

/// Squared Euclidean distance between `a` and `b` (units of the coordinates, squared), computed in
/// `f64`. Every search in this module uses exactly this expression.
pub fn dist2(a: [f32; 3], b: [f32; 3]) -> f64 {
    let dx = f64::from(a[0]) - f64::from(b[0]);
    let dy = f64::from(a[1]) - f64::from(b[1]);
    let dz = f64::from(a[2]) - f64::from(b[2]);
    dx * dx + dy * dy + dz * dz
}

fn is_finite(p: [f32; 3]) -> bool {
    p.iter().all(|c| c.is_finite())
}

#[derive(Clone, Copy, Debug)]
enum Node {
    /// Points `start..end` of the tree order.
    Leaf { start: usize, end: usize },
    /// Points in `left` have `coord[axis] <= split`, points in `right` have `coord[axis] >= split`.
    Split {
        axis: usize,
        split: f32,
        left: usize,
        right: usize,
    },
}

/// A KD-tree over a slice of 3-D points, for exact k-nearest-neighbour and radius queries.
///
/// Built in O(n log n) by median splits on the widest axis of each cell (so the depth is about
/// log2(n / 12) whatever the data, duplicates included). The tree keeps its own copy of the
/// points; indices returned are indices into the slice given to [`KdTree::new`]. Points with a
/// non-finite coordinate are left out of the tree and never returned.
#[derive(Clone, Debug)]
pub struct KdTree {
    /// Points in tree order.
    pts: Vec<[f32; 3]>,
    /// Original index of each point in tree order.
    ids: Vec<usize>,
    nodes: Vec<Node>,
}

/// A (squared distance, index) pair ordered lexicographically; distances are finite.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Cand(f64, usize);

impl Eq for Cand {}

impl PartialOrd for Cand {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Cand {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0.total_cmp(&other.0).then(self.1.cmp(&other.1))
    }
}

impl KdTree {
    /// Builds the tree over `points` (any units; distances come back in the same units, squared
    /// for [`KdTree::knn`]). Non-finite points are skipped.
    pub fn new(points: &[[f32; 3]]) -> KdTree {
        let mut order: Vec<(usize, [f32; 3])> = points
            .iter()
            .copied()
            .enumerate()
            .filter(|&(_, p)| is_finite(p))
            .collect();
        let mut nodes = Vec::new();
        if !order.is_empty() {
            let n = order.len();
            build(&mut order, 0, n, &mut nodes);
        }
        KdTree {
            pts: order.iter().map(|&(_, p)| p).collect(),
            ids: order.iter().map(|&(i, _)| i).collect(),
            nodes,
        }
    }

    /// Number of points held (the finite ones).
    pub fn len(&self) -> usize {
        self.pts.len()
    }

    /// True when the tree holds no point.
    pub fn is_empty(&self) -> bool {
        self.pts.is_empty()
    }

    /// The `k` nearest neighbours of `query`, written to `out` (cleared first) as
    /// `(index, squared distance)` sorted by (squared distance, index): ties go to the lower
    /// index. A point equal to `query` is returned like any other, at distance 0. Fewer than `k`
    /// results when the tree holds fewer points; none when `k == 0` or `query` is not finite.
    pub fn knn(&self, query: [f32; 3], k: usize, out: &mut Vec<(usize, f64)>) {
        out.clear();
        if k == 0 || self.nodes.is_empty() || !is_finite(query) {
            return;
        }
        let mut heap: BinaryHeap<Cand> = BinaryHeap::with_capacity(k.min(self.len()) + 1);
        self.knn_node(0, query, k, &mut heap);
        let mut v = heap.into_vec();
        v.sort_unstable();
        out.extend(v.into_iter().map(|Cand(d, i)| (i, d)));
    }

    /// Indices of the points whose squared distance to `query` is at most `r * r` (inclusive;
    /// `r` in the units of the coordinates), written to `out` (cleared first) sorted by
    /// (squared distance, index). Empty when `r` is negative or NaN or `query` is not finite.
    pub fn radius(&self, query: [f32; 3], r: f64, out: &mut Vec<usize>) {
        out.clear();
        if r.is_nan() || r < 0.0 {
            return;
        }
        let mut found = Vec::new();
        self.radius_visit(query, r * r, false, |i, d| found.push(Cand(d, i)));
        found.sort_unstable();
        out.extend(found.into_iter().map(|Cand(_, i)| i));
    }

    /// Calls `f(index, squared distance)` for every point with squared distance `<= r2`
    /// (`< r2` when `strict`), in tree order, unsorted.
    pub(crate) fn radius_visit(
        &self,
        query: [f32; 3],
        r2: f64,
        strict: bool,
        mut f: impl FnMut(usize, f64),
    ) {
        if self.nodes.is_empty() || !is_finite(query) || r2.is_nan() || r2 < 0.0 {
            return;
        }
        self.radius_node(0, query, r2, strict, &mut f);
    }

    fn knn_node(&self, node: usize, q: [f32; 3], k: usize, heap: &mut BinaryHeap<Cand>) {
        match self.nodes.get(node).copied() {
            Some(Node::Leaf { start, end }) => {
                for t in start..end {
                    let c = Cand(dist2(q, self.pts[t]), self.ids[t]);
                    if heap.len() < k {
                        heap.push(c);
                    } else if heap.peek().is_some_and(|w| c < *w) {
                        heap.pop();
                        heap.push(c);
                    }
                }
            }
            Some(Node::Split {
                axis,
                split,
                left,
                right,
            }) => {
                let diff = f64::from(q[axis]) - f64::from(split);
                let (near, far) = if diff <= 0.0 {
                    (left, right)
                } else {
                    (right, left)
                };
                self.knn_node(near, q, k, heap);
                // Every point on the far side is at least |diff| away along `axis`; the rounded
                // f64 arithmetic is monotonic, so this bound also holds for `dist2`. `<=` and
                // not `<`: an equidistant point with a lower index must still be found.
                let bound = diff * diff;
                let visit = heap.len() < k || heap.peek().is_some_and(|w| bound <= w.0);
                if visit {
                    self.knn_node(far, q, k, heap);
                }
            }
            None => {}
        }
    }

    fn radius_node(
        &self,
        node: usize,
        q: [f32; 3],
        r2: f64,
        strict: bool,
        f: &mut impl FnMut(usize, f64),
    ) {
        match self.nodes.get(node).copied() {
            Some(Node::Leaf { start, end }) => {
                for t in start..end {
                    let d = dist2(q, self.pts[t]);
                    if d < r2 || (!strict && d == r2) {
                        f(self.ids[t], d);
                    }
                }
            }
            Some(Node::Split {
                axis,
                split,
                left,
                right,
            }) => {
                let diff = f64::from(q[axis]) - f64::from(split);
                let bound = diff * diff;
                if diff <= 0.0 {
                    self.radius_node(left, q, r2, strict, f);
                    if bound <= r2 {
                        self.radius_node(right, q, r2, strict, f);
                    }
                } else {
                    self.radius_node(right, q, r2, strict, f);
                    if bound <= r2 {
                        self.radius_node(left, q, r2, strict, f);
                    }
                }
            }
            None => {}
        }
    }
}

/// Builds the subtree over `order[start..end]` and returns its node index.
fn build(
    order: &mut [(usize, [f32; 3])],
    start: usize,
    end: usize,
    nodes: &mut Vec<Node>,
) -> usize {
    let me = nodes.len();
    if end - start <= LEAF_SIZE {
        nodes.push(Node::Leaf { start, end });
        return me;
    }
    // Widest axis of the cell's bounding box; ties to the lower axis.
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for &(_, p) in &order[start..end] {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let mut axis = 0;
    for a in 1..3 {
        if f64::from(hi[a]) - f64::from(lo[a]) > f64::from(hi[axis]) - f64::from(lo[axis]) {
            axis = a;
        }
    }
    let mid = start + (end - start) / 2;
    // Total order (coordinate, index): the partition does not depend on the sort's internals.
    order[start..end].select_nth_unstable_by(mid - start, |a, b| {
        a.1[axis].total_cmp(&b.1[axis]).then(a.0.cmp(&b.0))
    });
    let split = order[mid].1[axis];
    nodes.push(Node::Leaf { start, end }); // placeholder, replaced below
    let left = build(order, start, mid, nodes);
    let right = build(order, mid, end, nodes);
    nodes[me] = Node::Split {
        axis,
        split,
        left,
        right,
    };
    me
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    use crate::fallback::rng::SplitMix64 as Rng;

    fn brute_knn(pts: &[[f32; 3]], q: [f32; 3], k: usize) -> Vec<(usize, f64)> {
        let mut all: Vec<Cand> = pts
            .iter()
            .enumerate()
            .filter(|(_, p)| is_finite(**p))
            .map(|(i, &p)| Cand(dist2(q, p), i))
            .collect();
        all.sort();
        all.truncate(k);
        all.into_iter().map(|Cand(d, i)| (i, d)).collect()
    }

    fn brute_radius(pts: &[[f32; 3]], q: [f32; 3], r: f64) -> Vec<usize> {
        let mut all: Vec<Cand> = pts
            .iter()
            .enumerate()
            .filter(|(_, p)| is_finite(**p))
            .map(|(i, &p)| Cand(dist2(q, p), i))
            .filter(|c| c.0 <= r * r)
            .collect();
        all.sort();
        all.into_iter().map(|c| c.1).collect()
    }

    /// A random cloud with many exact duplicates and points on a coarse grid (equal distances).
    fn cloud(rng: &mut Rng, n: usize) -> Vec<[f32; 3]> {
        let mut pts = Vec::with_capacity(n);
        for _ in 0..n {
            let p = match rng.below(4) {
                0 if !pts.is_empty() => pts[rng.below(pts.len() as u64) as usize],
                1 => [
                    rng.below(5) as f32 * 0.25,
                    rng.below(5) as f32 * 0.25,
                    rng.below(3) as f32 * 0.25,
                ],
                _ => [rng.unit(), rng.unit(), rng.unit() * 0.3],
            };
            pts.push(p);
        }
        pts
    }

    #[test]
    fn knn_and_radius_match_brute_force() {
        let mut rng = Rng(7);
        let mut got = Vec::new();
        let mut got_r = Vec::new();
        for round in 0..40 {
            let n = [0, 1, 2, 5, 13, 50, 300, 1000][round % 8];
            let pts = cloud(&mut rng, n);
            let tree = KdTree::new(&pts);
            assert_eq!(tree.len(), n);
            for _ in 0..30 {
                let q = if !pts.is_empty() && rng.below(2) == 0 {
                    pts[rng.below(n as u64) as usize]
                } else {
                    [rng.unit(), rng.unit(), rng.unit() * 0.3]
                };
                for k in [0, 1, 2, 7, 21, n + 3] {
                    tree.knn(q, k, &mut got);
                    assert_eq!(got, brute_knn(&pts, q, k), "n={n} k={k} q={q:?}");
                }
                for r in [0.0, 0.05, 0.25, 0.5, 2.0] {
                    tree.radius(q, r, &mut got_r);
                    assert_eq!(got_r, brute_radius(&pts, q, r), "n={n} r={r} q={q:?}");
                }
            }
        }
    }

    #[test]
    fn all_duplicates() {
        let pts = vec![[0.5f32, -1.0, 2.0]; 100];
        let tree = KdTree::new(&pts);
        let mut got = Vec::new();
        tree.knn([0.5, -1.0, 2.0], 5, &mut got);
        assert_eq!(got, (0..5).map(|i| (i, 0.0)).collect::<Vec<_>>());
        let mut r = Vec::new();
        tree.radius([0.5, -1.0, 2.0], 0.0, &mut r);
        assert_eq!(r, (0..100).collect::<Vec<_>>());
    }

    #[test]
    fn non_finite_points_and_queries_are_ignored() {
        let pts = vec![
            [0.0, 0.0, 0.0],
            [f32::NAN, 0.0, 0.0],
            [1.0, 0.0, f32::INFINITY],
            [1.0, 0.0, 0.0],
        ];
        let tree = KdTree::new(&pts);
        assert_eq!(tree.len(), 2);
        let mut got = Vec::new();
        tree.knn([0.9, 0.0, 0.0], 10, &mut got);
        assert_eq!(got.iter().map(|x| x.0).collect::<Vec<_>>(), vec![3, 0]);
        tree.knn([f32::NAN, 0.0, 0.0], 10, &mut got);
        assert!(got.is_empty());
        let mut r = Vec::new();
        tree.radius([0.0, 0.0, 0.0], f64::NAN, &mut r);
        assert!(r.is_empty());
        tree.radius([0.0, 0.0, 0.0], -1.0, &mut r);
        assert!(r.is_empty());
    }

    #[test]
    fn strict_radius_excludes_the_boundary() {
        let pts = vec![[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.25, 0.0, 0.0]];
        let tree = KdTree::new(&pts);
        let mut inclusive = Vec::new();
        tree.radius_visit([0.0; 3], 0.25, false, |i, _| inclusive.push(i));
        inclusive.sort();
        assert_eq!(inclusive, vec![0, 1, 2]);
        let mut strict = Vec::new();
        tree.radius_visit([0.0; 3], 0.25, true, |i, _| strict.push(i));
        strict.sort();
        assert_eq!(strict, vec![0, 2]);
    }

    proptest! {
        #[test]
        fn knn_matches_brute_force_prop(
            pts in prop::collection::vec(
                prop::array::uniform3(-4i8..4).prop_map(|a| a.map(|v| f32::from(v) * 0.5)),
                0..200,
            ),
            q in prop::array::uniform3(-5i8..5).prop_map(|a| a.map(|v| f32::from(v) * 0.5)),
            k in 0usize..40,
            r in 0.0f64..3.0,
        ) {
            let tree = KdTree::new(&pts);
            let mut got = Vec::new();
            tree.knn(q, k, &mut got);
            prop_assert_eq!(&got, &brute_knn(&pts, q, k));
            let mut got_r = Vec::new();
            tree.radius(q, r, &mut got_r);
            prop_assert_eq!(&got_r, &brute_radius(&pts, q, r));
        }
    }
}
