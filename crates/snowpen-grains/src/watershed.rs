//! Marker-controlled watershed of the ice distance map (the over-segmentation).
//!
//! Markers are the maxima of the distance map whose **dynamic** exceeds h (the regional maxima
//! that survive an h-maxima filter); the flood is a priority flood on the distance map
//! restricted to ice, 26-connected. Both are done in one flood with linear memory:
//!
//! 1. **Regional maxima.** Raster scan; every plateau of equal distance without a strictly
//!    higher neighbour seeds a basin (basins numbered in raster order of their first voxel).
//! 2. **Priority flood** from all basins at once. A voxel takes the label of the neighbour that
//!    reached it first and is queued with priority = its own distance. **Tie-break:** the queue
//!    pops the highest distance first and, among equal distances, the voxel queued first
//!    (priority on (value, insertion order): a FIFO per level); seeds are queued in raster
//!    order, neighbours in the fixed raster order of the 26 offsets. On a plateau two floods
//!    therefore advance in lockstep and meet half-way; an odd middle voxel goes to the flood
//!    queued first.
//! 3. **h-maxima by dynamics.** When two floods meet (a popped voxel `p` of basin A next to a
//!    voxel `q` of basin B) the meeting level is `v = min(d(p), d(q))`, the saddle between them.
//!    If the lower of the two peaks is within h of it (`min(peak_A, peak_B) − v ≤ h`) the
//!    basins are united (union–find; the higher peak survives, ties: the basin first in raster
//!    order). Surviving basins are exactly the maxima of dynamic > h; a united basin's voxels all
//!    go to the basin it met first (at its highest saddle), instead of being shared out as a
//!    classical marker-controlled flood would.
//!
//! Memory: the labels (4 bytes/voxel, which also mark pore voxels during the flood) and the
//! flood front; the distance map is only read.

use std::collections::{HashSet, VecDeque};

use ndarray::{Array3, ArrayView3};
use rayon::prelude::*;

use crate::grid::Grid;

/// Ranks of the distinct squared-distance values of the ice voxels.
pub(crate) enum RankTable {
    /// All values are small integers (isotropic grid): `table[v as usize]` is the rank.
    Direct(Vec<u32>),
    /// General case: binary search in the sorted distinct bit patterns (positive f32 order).
    Search(Vec<u32>),
}

impl RankTable {
    fn build(d2: &[f32]) -> (Self, usize) {
        let distinct: Vec<u32> = {
            let sets: Vec<HashSet<u32>> = d2
                .par_chunks(1 << 18)
                .map(|c| {
                    let mut s = HashSet::new();
                    let mut last = u32::MAX;
                    for &v in c {
                        let b = v.to_bits();
                        if v > 0.0 && b != last {
                            s.insert(b);
                            last = b;
                        }
                    }
                    s
                })
                .collect();
            let mut all: HashSet<u32> = HashSet::new();
            for s in sets {
                all.extend(s);
            }
            let mut v: Vec<u32> = all.into_iter().collect();
            v.sort_unstable();
            v
        };
        let k = distinct.len();
        let integral = distinct.iter().all(|&b| {
            let v = f32::from_bits(b);
            v.fract() == 0.0 && v < (1 << 22) as f32
        });
        if integral && k > 0 {
            let max = f32::from_bits(*distinct.last().expect("k > 0")) as usize;
            let mut table = vec![u32::MAX; max + 1];
            for (r, &b) in distinct.iter().enumerate() {
                table[f32::from_bits(b) as usize] = r as u32;
            }
            (RankTable::Direct(table), k)
        } else {
            (RankTable::Search(distinct), k)
        }
    }

    /// Rank of a positive value that occurs in the map.
    #[inline]
    fn rank(&self, v: f32) -> usize {
        match self {
            RankTable::Direct(t) => t[v as usize] as usize,
            RankTable::Search(s) => s
                .binary_search(&v.to_bits())
                .expect("value present in the rank table"),
        }
    }
}

/// A bucket priority queue of voxels: pops the highest level first, FIFO within a level.
/// (Carrying the label in the entry would save a read per pop but doubles the front, which holds
/// a large share of the ice at its peak.)
struct BucketQueue {
    buckets: Vec<VecDeque<u32>>,
    top: usize,
    len: usize,
}

impl BucketQueue {
    fn new(levels: usize) -> Self {
        Self {
            buckets: (0..levels).map(|_| VecDeque::new()).collect(),
            top: 0,
            len: 0,
        }
    }
    #[inline]
    fn push(&mut self, level: usize, p: u32) {
        self.buckets[level].push_back(p);
        self.top = self.top.max(level);
        self.len += 1;
    }
    #[inline]
    fn pop(&mut self) -> Option<u32> {
        if self.len == 0 {
            return None;
        }
        while self.buckets[self.top].is_empty() {
            self.top -= 1;
        }
        self.len -= 1;
        self.buckets[self.top].pop_front()
    }
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let gp = parent[parent[x as usize] as usize];
        parent[x as usize] = gp;
        x = gp;
    }
    x
}

/// The over-segmentation: one region per marker.
#[derive(Debug, Clone)]
pub struct Watershed {
    /// Region label per voxel, 1..=`regions` on ice, 0 elsewhere.
    pub labels: Array3<u32>,
    /// Number of regions (= markers).
    pub regions: u32,
}

/// Label of pore voxels during the flood.
const PORE: u32 = u32::MAX;
/// Label of unlabelled ice voxels that are known not to belong to a regional maximum.
const NOT_MAX: u32 = u32::MAX - 1;
/// Label of the voxels of the plateau being examined.
const VISITING: u32 = u32::MAX - 2;

/// Marker-controlled watershed of a squared distance map (see the module docs).
///
/// `d2`: squared distance of each ice voxel to the pore (any positive unit), 0 outside the ice
/// (the output of `snowpen_core::voxel::edt_squared`). `h`: h-maxima height in the units of the
/// distance (not squared). Every voxel with `d2 > 0` is labelled 1..=`regions` (numbered in
/// raster order of each region's first voxel); each region is 26-connected.
/// Panics if `d2` has `u32::MAX − 3` voxels or more (the stage checks this first).
pub fn watershed(d2: ArrayView3<f32>, h: f64) -> Watershed {
    let shape = {
        let s = d2.shape();
        [s[0], s[1], s[2]]
    };
    let grid = Grid::new(shape);
    let owned;
    let flat: &[f32] = match d2.as_slice() {
        Some(s) => s,
        None => {
            owned = d2.as_standard_layout().to_owned();
            owned.as_slice().expect("standard layout")
        }
    };
    assert!(
        flat.len() < VISITING as usize,
        "watershed: too many voxels for u32 indices"
    );
    let mut labels = Array3::<u32>::zeros(shape);
    let (ranks, levels) = RankTable::build(flat);
    if levels == 0 {
        return Watershed { labels, regions: 0 };
    }
    let lab = labels.as_slice_mut().expect("fresh array is contiguous");
    lab.par_iter_mut()
        .zip(flat.par_iter())
        .for_each(|(l, &v)| *l = if v > 0.0 { 0 } else { PORE });

    // --- 1. regional maxima plateaus seed the basins. First (in parallel, per z-slice) every
    // ice voxel with a strictly higher neighbour is marked NOT_MAX; the remaining candidates are
    // grouped into plateaus of equal value in raster order; a plateau touching a NOT_MAX voxel of
    // its own value is not a maximum.
    let plane = shape[1] * shape[2];
    lab.par_chunks_mut(plane.max(1))
        .enumerate()
        .for_each(|(k, slice)| {
            for (o, l) in slice.iter_mut().enumerate() {
                if *l != 0 {
                    continue;
                }
                let p = k * plane + o;
                let v = flat[p];
                let mut higher = false;
                grid.for_each_neighbour(p, |q| higher |= flat[q] > v);
                if higher {
                    *l = NOT_MAX;
                }
            }
        });
    let mut queue = BucketQueue::new(levels);
    let mut parent: Vec<u32> = Vec::new();
    let mut peak: Vec<f32> = Vec::new();
    let mut plateau: Vec<u32> = Vec::new();
    for p in 0..flat.len() {
        if lab[p] != 0 {
            continue;
        }
        let v = flat[p];
        let bits = v.to_bits();
        plateau.clear();
        plateau.push(p as u32);
        lab[p] = VISITING;
        let mut head = 0;
        let mut is_max = true;
        while head < plateau.len() {
            let x = plateau[head] as usize;
            head += 1;
            grid.for_each_neighbour(x, |q| {
                if flat[q].to_bits() == bits {
                    match lab[q] {
                        0 => {
                            lab[q] = VISITING;
                            plateau.push(q as u32);
                        }
                        NOT_MAX => is_max = false,
                        _ => {}
                    }
                }
            });
        }
        if is_max {
            let basin = parent.len() as u32;
            parent.push(basin);
            peak.push(v.sqrt());
            let level = ranks.rank(v);
            for &x in &plateau {
                lab[x as usize] = basin + 1;
                queue.push(level, x);
            }
        } else {
            for &x in &plateau {
                lab[x as usize] = NOT_MAX;
            }
        }
    }
    drop(plateau);

    // --- 2. priority flood, uniting basins of dynamic ≤ h where they meet.
    while let Some(p) = queue.pop() {
        let label = lab[p as usize];
        grid.for_each_neighbour(p as usize, |q| {
            let l = lab[q];
            if l == 0 || l == NOT_MAX {
                lab[q] = label;
                queue.push(ranks.rank(flat[q]), q as u32);
            } else if l != PORE && l != label {
                let ra = find(&mut parent, label - 1);
                let rb = find(&mut parent, l - 1);
                if ra != rb {
                    let saddle = (flat[p as usize].min(flat[q]) as f64).sqrt();
                    let (pa, pb) = (peak[ra as usize], peak[rb as usize]);
                    if pa.min(pb) as f64 - saddle <= h {
                        // The higher peak survives; ties: the basin found first.
                        let a_wins = pa > pb || (pa == pb && ra < rb);
                        let (keep, gone) = if a_wins { (ra, rb) } else { (rb, ra) };
                        parent[gone as usize] = keep;
                    }
                }
            }
        });
    }

    // --- 3. number the surviving basins in raster order of their first voxel.
    let mut new_id = vec![0u32; parent.len()];
    let mut regions = 0u32;
    for l in lab.iter_mut() {
        if *l == PORE {
            *l = 0;
        } else {
            let r = find(&mut parent, *l - 1) as usize;
            if new_id[r] == 0 {
                regions += 1;
                new_id[r] = regions;
            }
            *l = new_id[r];
        }
    }
    Watershed { labels, regions }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(values: &[f32]) -> Array3<f32> {
        Array3::from_shape_vec((1, 1, values.len()), values.to_vec()).unwrap()
    }

    #[test]
    fn plateau_split_half_way_odd_middle_to_first_queued_marker() {
        // Two peaks (d = 3) joined by a plateau of five voxels at d = 1.
        let d2 = line(&[9.0, 4.0, 1.0, 1.0, 1.0, 1.0, 1.0, 4.0, 9.0]);
        let w = watershed(d2.view(), 1.0);
        assert_eq!(w.regions, 2);
        let got: Vec<u32> = w.labels.iter().copied().collect();
        assert_eq!(got, vec![1, 1, 1, 1, 1, 2, 2, 2, 2]);
    }

    #[test]
    fn even_plateau_splits_exactly_in_the_middle() {
        let d2 = line(&[9.0, 1.0, 1.0, 1.0, 1.0, 9.0]);
        let w = watershed(d2.view(), 1.0);
        let got: Vec<u32> = w.labels.iter().copied().collect();
        assert_eq!(got, vec![1, 1, 1, 2, 2, 2]);
    }

    #[test]
    fn shallow_maximum_is_absorbed_deep_one_kept() {
        // Peak 3 and peak sqrt(5) ≈ 2.236 meeting at d = 2: dynamic 0.236 ≤ h = 1 → one region.
        let d2 = line(&[9.0, 4.0, 4.0, 5.0, 4.0]);
        assert_eq!(watershed(d2.view(), 1.0).regions, 1);
        // Same with h = 0.1: the small maximum has dynamic 0.236 > 0.1 → its own region.
        let w = watershed(d2.view(), 0.1);
        assert_eq!(w.regions, 2);
        let got: Vec<u32> = w.labels.iter().copied().collect();
        assert_eq!(got, vec![1, 1, 2, 2, 2]);
    }

    #[test]
    fn background_stays_zero_and_components_get_own_markers() {
        let d2 = line(&[1.0, 0.0, 1.0, 4.0, 1.0, 0.0, 0.0, 1.0]);
        let w = watershed(d2.view(), 1.0);
        let got: Vec<u32> = w.labels.iter().copied().collect();
        assert_eq!(got, vec![1, 0, 2, 2, 2, 0, 0, 3]);
        assert_eq!(w.regions, 3);
    }

    #[test]
    fn non_integral_values_use_the_search_table() {
        let d2 = line(&[2.25, 1.5, 0.5, 1.5, 2.25]);
        let w = watershed(d2.view(), 0.1);
        assert_eq!(w.regions, 2);
        let got: Vec<u32> = w.labels.iter().copied().collect();
        assert_eq!(got, vec![1, 1, 1, 2, 2]);
    }
}
