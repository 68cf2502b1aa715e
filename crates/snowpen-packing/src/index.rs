//! Thin wrapper over kiddo k-d trees for the neighbour queries of the packing.
//!
//! Voxel-grid points share coordinates massively, which k-d trees with fixed buckets handle
//! badly; every point is therefore stored with a tiny deterministic jitter (≤ 1e-7 of a unit)
//! and queries are widened by [`SLACK`]. Callers always re-test candidates with exact distances
//! on the true coordinates, so results do not depend on the jitter.

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;

/// Query widening (coordinate units) covering the jitter.
pub const SLACK: f64 = 1e-6;

fn jitter(i: usize, axis: usize) -> f64 {
    // SplitMix64-style hash → [0, 1e-7).
    let mut x = (i as u64)
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((axis as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9));
    x ^= x >> 31;
    x = x.wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^= x >> 29;
    (x >> 11) as f64 / (1u64 << 53) as f64 * 1e-7
}

/// Points in K dimensions with radius queries (3-D) and nearest queries (any K).
pub struct PointIndex<const K: usize> {
    tree: Option<ImmutableKdTree<f64, u32, K, 32>>,
}

impl<const K: usize> PointIndex<K> {
    /// Builds the index; item `i` is `points[i]`.
    pub fn new(points: &[[f64; K]]) -> Self {
        if points.is_empty() {
            return Self { tree: None };
        }
        let jittered: Vec<[f64; K]> = points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let mut q = *p;
                for (a, v) in q.iter_mut().enumerate() {
                    *v += jitter(i, a);
                }
                q
            })
            .collect();
        Self {
            tree: Some(ImmutableKdTree::new_from_slice(&jittered)),
        }
    }

    /// Indices of all points within Euclidean distance `radius` (+ [`SLACK`]) of `q`, ascending.
    /// A superset of the exact answer; callers re-test.
    pub fn within(&self, q: &[f64; K], radius: f64) -> Vec<u32> {
        let Some(tree) = &self.tree else {
            return Vec::new();
        };
        let r = radius.max(0.0) + SLACK;
        let mut out: Vec<u32> = tree
            .within_unsorted::<SquaredEuclidean>(q, r * r)
            .into_iter()
            .map(|n| n.item)
            .collect();
        out.sort_unstable();
        out
    }

    /// Index of the (approximately, up to the jitter) nearest point, if any.
    pub fn nearest(&self, q: &[f64; K]) -> Option<u32> {
        self.tree
            .as_ref()
            .map(|t| t.nearest_one::<SquaredEuclidean>(q).item)
    }
}
