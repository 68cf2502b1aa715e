//! Region adjacency graph of a label grid and the neck-driven merging of its regions.
//!
//! Pair statistics are integer counts (per direction, signed and unsigned), integer sums of pair
//! midpoints and a maximum, so they are exact and independent of the order (and thread count) in
//! which voxels are visited, and they add up exactly when regions merge.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

use ndarray::ArrayView3;
use petgraph::graphmap::UnGraphMap;
use rayon::prelude::*;

use snowpen_core::interfaces::{label_interfaces, InterfaceStats};

use crate::crofton::Directions;

/// Statistics of the interface between two regions `lo < hi` for the merging.
#[derive(Debug, Clone, Default)]
pub(crate) struct PairStats {
    /// Cut and rim pair counts, centroid sums and neck (`neck` = saddle: max over cut pairs of
    /// min(d²(p), d²(q)), squared distance units), measured by `snowpen_core::interfaces`.
    pub iface: InterfaceStats,
    /// Bumped whenever the pair changes (lazy invalidation of merge candidates).
    pub version: u32,
}

impl PairStats {
    fn add(&mut self, other: &PairStats, flip: bool) {
        self.iface.add(&other.iface, flip);
    }

    fn flipped(&self) -> PairStats {
        PairStats {
            iface: self.iface.flipped(),
            version: self.version,
        }
    }

    /// Saddle of the distance map: max over cut pairs of min(d²(p), d²(q)).
    pub fn saddle_d2(&self) -> f32 {
        self.iface.neck
    }

    /// Number of neighbour pairs.
    #[cfg(test)]
    pub fn pairs(&self) -> u64 {
        self.iface.cut_pairs()
    }

    /// Crofton area [m²].
    pub fn crofton_area_m2(&self, dirs: &Directions) -> f64 {
        self.iface.crofton_area(&dirs.weight_m2)
    }

    /// Crofton area with half-weighted rim pairs [m²].
    pub fn crofton_rim_area_m2(&self, dirs: &Directions) -> f64 {
        self.iface.crofton_rim_area(&dirs.weight_m2)
    }

    /// Norm of the signed face-pair area vector [m²] (face directions are k = 0, 1, 2: x, y, z).
    pub fn face_vector_area_m2(&self, voxel_m: [f64; 3]) -> f64 {
        let [dx, dy, dz] = voxel_m;
        let signed = &self.iface.cut_signed;
        let ax = signed[0] as f64 * dy * dz;
        let ay = signed[1] as f64 * dx * dz;
        let az = signed[2] as f64 * dx * dy;
        (ax * ax + ay * ay + az * az).sqrt()
    }

    /// Unit normal `[x, y, z]` from `lo` to `hi`: Crofton-weighted sum of oriented directions
    /// (cut pairs and half-weighted rim pairs).
    pub fn normal(&self, dirs: &Directions) -> [f64; 3] {
        let n = self.iface.area_vector(&dirs.weight_m2, &dirs.unit);
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len > 0.0 {
            [n[0] / len, n[1] / len, n[2] / len]
        } else {
            // A closed or perfectly symmetric interface has no mean orientation.
            [0.0; 3]
        }
    }

    /// Centroid in voxel index coordinates `[x, y, z]` (voxel (0,0,0) centre at 0).
    #[cfg(test)]
    pub fn centroid_index(&self) -> [f64; 3] {
        self.iface.centroid_index()
    }
}

/// Pair statistics and region peaks of a label grid.
pub(crate) struct Adjacency {
    /// Pairs `(lo, hi)` → statistics.
    pub pairs: HashMap<(u32, u32), PairStats>,
    /// Largest squared distance per region (index = label; entry 0 unused).
    pub peak_d2: Vec<f32>,
    /// Voxel count per region (index = label; entry 0 unused).
    pub voxels: Vec<u64>,
}

/// Interfaces of all touching region pairs of `labels` (0 = not ice; shared scan of
/// `snowpen_core::interfaces::label_interfaces`) and each region's largest `d2`.
pub(crate) fn adjacency(labels: ArrayView3<u32>, d2: ArrayView3<f32>, regions: u32) -> Adjacency {
    let pairs = label_interfaces(labels.view(), d2.view())
        .into_iter()
        .map(|(key, iface)| (key, PairStats { iface, version: 0 }))
        .collect();
    let n = regions as usize + 1;
    let empty = || (vec![0f32; n], vec![0u64; n]);
    let labels = labels.as_standard_layout();
    let d2 = d2.as_standard_layout();
    let lab = labels.as_slice().expect("standard layout");
    let dist = d2.as_slice().expect("standard layout");
    let slice = labels.dim().1 * labels.dim().2;
    let (peak_d2, voxels) = lab
        .par_chunks(slice.max(1))
        .zip(dist.par_chunks(slice.max(1)))
        .fold(empty, |(mut peak, mut count), (lab, dist)| {
            for (&a, &da) in lab.iter().zip(dist) {
                if a != 0 {
                    let pk = &mut peak[a as usize];
                    *pk = pk.max(da);
                    count[a as usize] += 1;
                }
            }
            (peak, count)
        })
        .reduce(empty, |(mut ka, mut ca), (kb, cb)| {
            ka.iter_mut().zip(kb).for_each(|(x, y)| *x = x.max(y));
            ca.iter_mut().zip(cb).for_each(|(x, y)| *x += y);
            (ka, ca)
        });
    Adjacency {
        pairs,
        peak_d2,
        voxels,
    }
}

/// Constriction ratio `neck / min(R_lo, R_hi)` (distances, not squared).
fn constriction(saddle_d2: f32, peak_a: f32, peak_b: f32) -> f64 {
    let m = peak_a.min(peak_b) as f64;
    if m <= 0.0 {
        return 1.0;
    }
    (saddle_d2 as f64 / m).sqrt()
}

/// When two adjacent regions merge.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MergeRule {
    /// c_t: pairs with constriction ratio ≥ this merge (unless the round-neck rule keeps them).
    pub max_ratio: f64,
    /// c_r: pairs with c_t ≤ ratio < c_r are kept if round (off if c_r ≤ c_t).
    pub round_max_ratio: f64,
    /// k: a neck is round if its rim-corrected area ≤ k · π r_n² (voxel units).
    pub round_max_area_ratio: f64,
    /// m: the round-neck rule keeps a pair only if each region's volume is at most m times the
    /// ball of its largest inscribed radius, (4/3) π R³ (∞: no volume condition).
    pub round_max_volume_ratio: f64,
    /// Volume of one voxel in cubed distance units.
    pub voxel_unit3: f64,
    /// Crofton weights of the 13 directions divided by the squared distance unit (so that the
    /// area comes out in squared distance units, like the saddle).
    pub weight_unit2: [f64; 13],
}

impl MergeRule {
    /// Plain constriction rule (no round-neck exception).
    #[cfg(test)]
    pub fn ratio_only(max_ratio: f64) -> Self {
        Self {
            max_ratio,
            round_max_ratio: 0.0,
            round_max_area_ratio: 1.0,
            round_max_volume_ratio: f64::INFINITY,
            voxel_unit3: 1.0,
            weight_unit2: [0.0; 13],
        }
    }

    /// The constriction ratio of the pair if it is to merge, else `None`; `a`, `b` are the two
    /// regions' (peak d², voxel count).
    fn merge_ratio(&self, st: &PairStats, a: (f32, u64), b: (f32, u64)) -> Option<f64> {
        let ratio = constriction(st.saddle_d2(), a.0, b.0);
        if ratio < self.max_ratio {
            return None;
        }
        if ratio < self.round_max_ratio {
            let pi = std::f64::consts::PI;
            let area = st.iface.crofton_rim_area(&self.weight_unit2);
            let round = area <= self.round_max_area_ratio * pi * st.saddle_d2() as f64;
            let compact = |(peak, voxels): (f32, u64)| {
                voxels as f64 * self.voxel_unit3
                    <= self.round_max_volume_ratio * 4.0 / 3.0 * pi * (peak as f64).powf(1.5)
            };
            if round && compact(a) && compact(b) {
                return None;
            }
        }
        Some(ratio)
    }
}

#[derive(PartialEq)]
struct Candidate {
    ratio: f64,
    lo: u32,
    hi: u32,
    version: u32,
}
impl Eq for Candidate {}
impl Ord for Candidate {
    fn cmp(&self, o: &Self) -> Ordering {
        // Highest ratio first; among equal ratios the smallest (lo, hi) first.
        self.ratio
            .total_cmp(&o.ratio)
            .then_with(|| (o.lo, o.hi).cmp(&(self.lo, self.hi)))
    }
}
impl PartialOrd for Candidate {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// The merged region graph.
pub(crate) struct Merged {
    /// For each region label (index), the label of the region it was merged into (itself if it
    /// survived). Index 0 unused.
    pub representative: Vec<u32>,
    /// Surviving pairs `(lo, hi)` (representative labels) with their statistics.
    pub pairs: Vec<((u32, u32), PairStats)>,
    /// Number of merges performed.
    pub merges: u32,
}

/// Greedy merging: while some adjacent pair is to merge under `rule` (constriction ratio ≥ c_t
/// and not a round neck below c_r), merge the pair with the highest ratio (ties: smallest
/// `(lo, hi)`); the merged region keeps the smaller label, its peak is the larger peak and its
/// interfaces are the sums of the merged ones.
pub(crate) fn merge_regions(adj: Adjacency, rule: &MergeRule) -> Merged {
    let Adjacency {
        pairs,
        mut peak_d2,
        mut voxels,
    } = adj;
    let n = peak_d2.len();
    let mut keys: Vec<(u32, u32)> = pairs.keys().copied().collect();
    keys.sort_unstable();
    let mut stats: Vec<PairStats> = Vec::with_capacity(keys.len());
    let mut graph: UnGraphMap<u32, usize> = UnGraphMap::new();
    for r in 1..n as u32 {
        graph.add_node(r);
    }
    let mut pairs = pairs;
    for key in &keys {
        let st = pairs.remove(key).expect("key from the map");
        graph.add_edge(key.0, key.1, stats.len());
        stats.push(st);
    }
    let mut heap = BinaryHeap::new();
    for &(lo, hi) in &keys {
        let st = &stats[*graph.edge_weight(lo, hi).expect("edge")];
        if let Some(ratio) = rule.merge_ratio(
            st,
            (peak_d2[lo as usize], voxels[lo as usize]),
            (peak_d2[hi as usize], voxels[hi as usize]),
        ) {
            heap.push(Candidate {
                ratio,
                lo,
                hi,
                version: st.version,
            });
        }
    }
    let mut representative: Vec<u32> = (0..n as u32).collect();
    let mut merges = 0u32;
    while let Some(c) = heap.pop() {
        let Some(&e) = graph.edge_weight(c.lo, c.hi) else {
            continue;
        };
        if stats[e].version != c.version {
            continue;
        }
        let (keep, gone) = (c.lo, c.hi);
        merges += 1;
        representative[gone as usize] = keep;
        peak_d2[keep as usize] = peak_d2[keep as usize].max(peak_d2[gone as usize]);
        voxels[keep as usize] += voxels[gone as usize];
        graph.remove_edge(keep, gone);
        let mut nbrs: Vec<u32> = graph.neighbors(gone).collect();
        nbrs.sort_unstable();
        for m in nbrs {
            let eg = *graph.edge_weight(gone, m).expect("edge to neighbour");
            // Stats of (gone, m) are oriented min → max; re-orient for (keep, m).
            let flip = (gone < m) != (keep < m);
            let moved = if flip {
                stats[eg].flipped()
            } else {
                stats[eg].clone()
            };
            match graph.edge_weight(keep, m).copied() {
                Some(ek) => stats[ek].add(&moved, false),
                None => {
                    graph.add_edge(keep, m, eg);
                    stats[eg] = moved;
                }
            }
        }
        graph.remove_node(gone);
        let mut nbrs: Vec<u32> = graph.neighbors(keep).collect();
        nbrs.sort_unstable();
        for m in nbrs {
            let ek = *graph.edge_weight(keep, m).expect("edge");
            stats[ek].version += 1;
            let (lo, hi) = (keep.min(m), keep.max(m));
            if let Some(ratio) = rule.merge_ratio(
                &stats[ek],
                (peak_d2[lo as usize], voxels[lo as usize]),
                (peak_d2[hi as usize], voxels[hi as usize]),
            ) {
                heap.push(Candidate {
                    ratio,
                    lo,
                    hi,
                    version: stats[ek].version,
                });
            }
        }
    }
    // Path-compress representatives (a region merged into one that merged later).
    for r in 0..n {
        let mut x = r;
        while representative[x] as usize != x {
            x = representative[x] as usize;
        }
        representative[r] = x as u32;
    }
    let mut out: Vec<((u32, u32), PairStats)> = graph
        .all_edges()
        .map(|(a, b, &e)| ((a.min(b), a.max(b)), stats[e].clone()))
        .collect();
    out.sort_unstable_by_key(|p| p.0);
    Merged {
        representative,
        pairs: out,
        merges,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    /// Two labels split a digital cylinder of radius `r` by the plane through `c` normal to its
    /// axis `dir`.
    fn cut_cylinder(r: f64, dir: [f64; 3]) -> Array3<u32> {
        let n = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
        let u = dir.map(|v| v / n);
        let c = 20.3;
        Array3::from_shape_fn((40, 40, 40), |(k, j, i)| {
            let p = [i as f64 - c, j as f64 - c, k as f64 - c];
            let t = p[0] * u[0] + p[1] * u[1] + p[2] * u[2];
            let q = [p[0] - t * u[0], p[1] - t * u[1], p[2] - t * u[2]];
            let rr = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
            match (rr <= r && t.abs() < 15.0, t < 0.0) {
                (false, _) => 0,
                (true, true) => 1,
                (true, false) => 2,
            }
        })
    }

    fn stats(lab: &Array3<u32>) -> PairStats {
        let d2 = lab.mapv(|l| if l > 0 { 1.0f32 } else { 0.0 });
        adjacency(lab.view(), d2.view(), 2).pairs[&(1, 2)].clone()
    }

    #[test]
    fn rim_pairs_correct_the_area_of_flat_cuts() {
        let dirs = Directions::new([1.0; 3]);
        for (r, dir) in [
            (4.0, [1.0, 0.0, 0.0]),
            (4.0, [1.0, 1.0, 0.0]),
            (4.0, [1.0, 1.0, 1.0]),
            (6.0, [1.0, 1.0, 0.0]),
            (4.0, [1.0, 2.0, 3.0]),
        ] {
            let st = stats(&cut_cylinder(r, dir));
            let a0 = std::f64::consts::PI * r * r;
            let rim = st.crofton_rim_area_m2(&dirs) / a0;
            let plain = st.crofton_area_m2(&dirs) / a0;
            assert!(
                (rim - 1.0).abs() < 0.10,
                "r {r} {dir:?}: rim estimate {rim}"
            );
            assert!(
                plain < rim - 0.08,
                "r {r} {dir:?}: plain {plain} vs rim {rim}"
            );
            // Normal along the axis, oriented from label 1 (t < 0) to label 2.
            let nv = st.normal(&dirs);
            let len = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
            let cos = (0..3).map(|a| nv[a] * dir[a] / len).sum::<f64>();
            assert!(cos > 0.99, "normal {nv:?}");
        }
    }

    #[test]
    fn single_face_contact_counts_about_one_face() {
        let mut lab = Array3::<u32>::zeros((5, 5, 6));
        lab[[2, 2, 2]] = 1;
        lab[[2, 2, 3]] = 2;
        let st = stats(&lab);
        let dirs = Directions::new([1.0; 3]);
        // 1 face pair + 16 rim pairs (8 edge, 8 corner) at half weight.
        assert_eq!(st.pairs(), 1);
        let a = st.crofton_rim_area_m2(&dirs);
        let want = 0.18331 + 0.5 * (8.0 * 0.10452 + 8.0 * 0.08128);
        assert!((a - want).abs() < 1e-12, "{a} vs {want}");
        assert_eq!(st.normal(&dirs), [1.0, 0.0, 0.0]);
        assert_eq!(st.centroid_index(), [2.5, 2.0, 2.0]);
    }

    #[test]
    fn merging_keeps_a_neck_and_merges_a_convex_split() {
        // Three regions in a row: 1–2 meet at a wide saddle (ratio 0.95), 2–3 at a narrow one.
        let mut pairs = HashMap::new();
        let wide_iface = InterfaceStats {
            cut: [10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
            cut_signed: [10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
            neck: 0.95f32 * 0.95 * 100.0,
            ..Default::default()
        };
        let narrow = PairStats {
            iface: InterfaceStats {
                neck: 0.3f32 * 0.3 * 100.0,
                ..wide_iface.clone()
            },
            version: 0,
        };
        let wide = PairStats {
            iface: wide_iface,
            version: 0,
        };
        pairs.insert((1, 2), wide);
        pairs.insert((2, 3), narrow);
        let adj = Adjacency {
            pairs,
            peak_d2: vec![0.0, 100.0, 100.0, 100.0],
            voxels: vec![0, 1000, 1000, 1000],
        };
        let m = merge_regions(adj, &MergeRule::ratio_only(0.9));
        assert_eq!(m.merges, 1);
        assert_eq!(m.representative, vec![0, 1, 1, 3]);
        assert_eq!(m.pairs.len(), 1);
        assert_eq!(m.pairs[0].0, (1, 3));
        // The surviving interface is the 2–3 one, re-oriented for (1, 3): 2 < 3 and 1 < 3, so
        // no flip.
        assert_eq!(m.pairs[0].1.iface.cut_signed[0], 10);
    }
}
