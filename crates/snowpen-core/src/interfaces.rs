//! Interfaces between labelled regions of a voxel grid: what the bond area, normal, centroid and
//! neck of two touching grains are measured from.
//!
//! One scan of a label grid ([`label_interfaces`]) gives, for each pair of touching labels
//! `lo < hi`, integer counts per direction of [`CROFTON_26`]:
//! - **cut pairs**: 26-neighbour voxel pairs with one voxel in each region;
//! - **rim pairs**: diagonal 26-neighbour pairs `(p, q)` with `p` in one region, `q` in the pore
//!   (label 0) and a voxel of the other region on a lattice path between them.
//!
//! Where a disc-shaped interface meets the pore, the diagonal lines through its rim end in the
//! pore instead of in the other region, so plain Cauchy–Crofton counting of cut pairs reads only
//! 0.74–0.94 of πr² for necks of radius 3–6 voxels. Counting rim pairs at half weight
//! ([`RIM_WEIGHT`], [`InterfaceStats::crofton_rim_area`]) restores 0.92–1.03 of πr² in any
//! orientation (tests below and in `snowpen-grains`).
//!
//! All statistics are integer sums and maxima, so they do not depend on the visiting order or the
//! thread count, and the statistics of two interfaces add up exactly ([`InterfaceStats::add`]).

use std::collections::HashMap;

use ndarray::ArrayView3;
use rayon::prelude::*;

use crate::voxel::{Connectivity, CROFTON_26};

/// Weight of a rim pair relative to a cut pair of the same direction.
pub const RIM_WEIGHT: f64 = 0.5;

/// Statistics of the interface between two regions `lo < hi` (directions in [`CROFTON_26`] order).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct InterfaceStats {
    /// Cut pairs per direction: 26-neighbour pairs with one voxel in each region.
    pub cut: [u64; 13],
    /// Same, signed: +1 when the voxel of `lo` is at `p` and that of `hi` at `p + offset`.
    pub cut_signed: [i64; 13],
    /// Rim pairs per direction: one end in one region, the other in the pore (label 0), with a
    /// voxel of the other region on a lattice path between them.
    pub rim: [u64; 13],
    /// Same, signed like `cut_signed` (+1 when the ice end is in `lo` and the step from it to the
    /// pore end is `+offset`, or the ice end is in `hi` and the step is `−offset`).
    pub rim_signed: [i64; 13],
    /// Σ over cut pairs of `(p + q)` voxel indices `[x, y, z]` (twice the sum of midpoints).
    pub mid2: [i64; 3],
    /// Neck: max over cut pairs of min(distance(p), distance(q)), in the units of the distance
    /// map given to [`label_interfaces`].
    pub neck: f32,
}

impl InterfaceStats {
    /// Adds the statistics of another interface; `flip` if `other` is oriented the other way
    /// (its `lo` is this one's `hi`).
    pub fn add(&mut self, other: &InterfaceStats, flip: bool) {
        let s = if flip { -1 } else { 1 };
        for k in 0..13 {
            self.cut[k] += other.cut[k];
            self.cut_signed[k] += s * other.cut_signed[k];
            self.rim[k] += other.rim[k];
            self.rim_signed[k] += s * other.rim_signed[k];
        }
        for a in 0..3 {
            self.mid2[a] += other.mid2[a];
        }
        self.neck = self.neck.max(other.neck);
    }

    /// The same interface oriented the other way (signed counts negated).
    pub fn flipped(&self) -> InterfaceStats {
        let mut p = self.clone();
        p.cut_signed.iter_mut().for_each(|s| *s = -*s);
        p.rim_signed.iter_mut().for_each(|s| *s = -*s);
        p
    }

    /// Number of cut pairs (all directions).
    pub fn cut_pairs(&self) -> u64 {
        self.cut.iter().sum()
    }

    /// Plain Cauchy–Crofton area: Σ_k cut_k · weight_k, in the units of `weight` (e.g. m² per
    /// pair, or δ² with the isotropic weights of [`CROFTON_26`]).
    pub fn crofton_area(&self, weight: &[f64; 13]) -> f64 {
        (0..13).map(|k| self.cut[k] as f64 * weight[k]).sum()
    }

    /// Rim-corrected Cauchy–Crofton area: Σ_k (cut_k + [`RIM_WEIGHT`] · rim_k) · weight_k, in the
    /// units of `weight`.
    pub fn crofton_rim_area(&self, weight: &[f64; 13]) -> f64 {
        (0..13)
            .map(|k| (self.cut[k] as f64 + RIM_WEIGHT * self.rim[k] as f64) * weight[k])
            .sum()
    }

    /// Oriented area vector `[x, y, z]` from `lo` to `hi`: Σ_k (cut_signed_k + [`RIM_WEIGHT`] ·
    /// rim_signed_k) · weight_k · unit_k, with `unit` the physical unit vectors of the directions
    /// ([`direction_units`]). Not normalised; zero for a closed or symmetric interface.
    pub fn area_vector(&self, weight: &[f64; 13], unit: &[[f64; 3]; 13]) -> [f64; 3] {
        let mut n = [0.0; 3];
        for k in 0..13 {
            for (a, na) in n.iter_mut().enumerate() {
                let s = self.cut_signed[k] as f64 + RIM_WEIGHT * self.rim_signed[k] as f64;
                *na += s * weight[k] * unit[k][a];
            }
        }
        n
    }

    /// Mean of the cut-pair midpoints in voxel index coordinates `[x, y, z]` (voxel (0,0,0)
    /// centre at 0). NaN without cut pairs (never the case for [`label_interfaces`] output).
    pub fn centroid_index(&self) -> [f64; 3] {
        let n = 2.0 * self.cut_pairs() as f64;
        [
            self.mid2[0] as f64 / n,
            self.mid2[1] as f64 / n,
            self.mid2[2] as f64 / n,
        ]
    }

    /// [`Self::centroid_index`] in metres for a grid of voxel edges `voxel_size_m` and origin
    /// `origin_m` (both `[x, y, z]`, as in [`crate::Volume`]).
    pub fn centroid_m(&self, voxel_size_m: [f64; 3], origin_m: [f64; 3]) -> [f64; 3] {
        let c = self.centroid_index();
        [0, 1, 2].map(|a| origin_m[a] + (c[a] + 0.5) * voxel_size_m[a])
    }
}

/// Physical unit vectors `[x, y, z]` of the [`CROFTON_26`] directions on a grid of voxel edges
/// `voxel_size_m = [δx, δy, δz]` (any positive length unit).
pub fn direction_units(voxel_size_m: [f64; 3]) -> [[f64; 3]; 13] {
    std::array::from_fn(|k| {
        let o = CROFTON_26[k].0;
        let v = [
            o[2] as f64 * voxel_size_m[0],
            o[1] as f64 * voxel_size_m[1],
            o[0] as f64 * voxel_size_m[2],
        ];
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / n, v[1] / n, v[2] / n]
    })
}

/// The [`CROFTON_26`] weights in m² per pair on an isotropic grid of edge `voxel_m` [m].
pub fn isotropic_weights_m2(voxel_m: f64) -> [f64; 13] {
    std::array::from_fn(|k| CROFTON_26[k].1 * voxel_m * voxel_m)
}

/// Interface statistics per label pair `(lo, hi)`.
type PairMap = HashMap<(u32, u32), InterfaceStats>;

/// A diagonal step of the 26-neighbourhood with the voxels on lattice paths between its ends.
struct RimStep {
    offset: [isize; 3],
    /// Index of the undirected direction in `CROFTON_26` order.
    dir: usize,
    /// +1 if `offset` is that direction, −1 if its opposite.
    sign: i64,
    /// Linear index offset of `offset`.
    lin: isize,
    /// Linear offsets of the voxels `m ≠ 0, offset` whose every component is 0 or `offset`'s,
    /// in the order of the bit mask (bit 0: z, bit 1: y, bit 2: x) from 1 to 6.
    between_lin: Vec<isize>,
}

fn rim_steps(ny: usize, nx: usize) -> Vec<RimStep> {
    let lin = |o: [isize; 3]| (o[0] * ny as isize + o[1]) * nx as isize + o[2];
    let mut out = Vec::new();
    for (dir, (e, _)) in CROFTON_26.iter().enumerate() {
        for sign in [1isize, -1] {
            let offset = e.map(|c| c * sign);
            let mut between = Vec::new();
            for mask in 1..7u8 {
                let m: [isize; 3] =
                    std::array::from_fn(|a| if mask >> a & 1 == 1 { offset[a] } else { 0 });
                if m != [0; 3] && m != offset && !between.contains(&m) {
                    between.push(m);
                }
            }
            if !between.is_empty() {
                out.push(RimStep {
                    offset,
                    dir,
                    sign: sign as i64,
                    lin: lin(offset),
                    between_lin: between.into_iter().map(lin).collect(),
                });
            }
        }
    }
    out
}

/// Interfaces of every pair of touching labels `(lo, hi)`, `lo < hi`, of a label grid (0 = pore,
/// labels ≥ 1 = regions), in one parallel scan over z-slices.
///
/// - Cut pairs `(p, p + e)` over the 13 directions `e` of [`CROFTON_26`], both ends inside the
///   array, labels `a ≠ b`, both ≥ 1.
/// - Rim pairs: for each region voxel `p` (label `a`) and each diagonal step `s` (both signs of
///   the 10 edge and corner directions) with `q = p + s` inside the array and of label 0, the first
///   voxel `m` of label `b ∉ {0, a}` among those with every component of `m − p` equal to 0 or
///   `s`'s (in the order: z, y, zy, x, zx, yx) makes `(p, q)` a rim pair of `(a, b)`.
///   Such an `m` is a 26-neighbour of `p`, so every rim pair belongs to a pair that has cut pairs.
/// - `distance`: any map whose maximum of pair minima is the wanted neck measure (e.g. the
///   distance or squared distance to the pore); same shape as `labels`.
///
/// # Panics
/// If `distance` and `labels` differ in shape (a programming error).
pub fn label_interfaces(
    labels: ArrayView3<u32>,
    distance: ArrayView3<f32>,
) -> HashMap<(u32, u32), InterfaceStats> {
    assert_eq!(
        labels.dim(),
        distance.dim(),
        "label_interfaces: label grid and distance map differ in shape"
    );
    let (nz, ny, nx) = labels.dim();
    let labels = labels.as_standard_layout();
    let distance = distance.as_standard_layout();
    let lab = labels.as_slice().expect("standard layout");
    let dist = distance.as_slice().expect("standard layout");
    let rim_steps = rim_steps(ny, nx);
    let lin = |o: &[isize; 3]| (o[0] * ny as isize + o[1]) * nx as isize + o[2];
    let fwd: Vec<isize> = CROFTON_26.iter().map(|(o, _)| lin(o)).collect();
    let all26: Vec<([isize; 3], isize)> = Connectivity::TwentySix
        .offsets()
        .into_iter()
        .map(|o| (o, lin(&o)))
        .collect();
    let inside = |k: usize, j: usize, i: usize, o: &[isize; 3]| {
        let (kk, jj, ii) = (k as isize + o[0], j as isize + o[1], i as isize + o[2]);
        kk >= 0 && jj >= 0 && ii >= 0 && kk < nz as isize && jj < ny as isize && ii < nx as isize
    };
    (0..nz)
        .into_par_iter()
        .fold(PairMap::new, |mut pairs, k| {
            for j in 0..ny {
                for i in 0..nx {
                    let p = (k * ny + j) * nx + i;
                    let a = lab[p];
                    if a == 0 {
                        continue;
                    }
                    let interior =
                        k > 0 && j > 0 && i > 0 && k + 1 < nz && j + 1 < ny && i + 1 < nx;
                    let (mut near_other, mut near_pore) = (false, false);
                    for (o, l) in &all26 {
                        if interior || inside(k, j, i, o) {
                            let b = lab[(p as isize + l) as usize];
                            near_pore |= b == 0;
                            near_other |= b != 0 && b != a;
                        }
                    }
                    if !near_other {
                        continue;
                    }
                    for (dir, (o, _)) in CROFTON_26.iter().enumerate() {
                        if !(interior || inside(k, j, i, o)) {
                            continue;
                        }
                        let q = (p as isize + fwd[dir]) as usize;
                        let b = lab[q];
                        if b == 0 || b == a {
                            continue;
                        }
                        let st = pairs.entry((a.min(b), a.max(b))).or_default();
                        st.cut[dir] += 1;
                        st.cut_signed[dir] += if a < b { 1 } else { -1 };
                        st.mid2[0] += (2 * i as isize + o[2]) as i64;
                        st.mid2[1] += (2 * j as isize + o[1]) as i64;
                        st.mid2[2] += (2 * k as isize + o[0]) as i64;
                        st.neck = st.neck.max(dist[p].min(dist[q]));
                    }
                    if !near_pore {
                        continue;
                    }
                    for step in &rim_steps {
                        if !(interior || inside(k, j, i, &step.offset)) {
                            continue;
                        }
                        if lab[(p as isize + step.lin) as usize] != 0 {
                            continue;
                        }
                        // The intermediates lie inside the box spanned by p and q: in bounds.
                        let other = step.between_lin.iter().find_map(|m| {
                            let b = lab[(p as isize + m) as usize];
                            (b != 0 && b != a).then_some(b)
                        });
                        if let Some(b) = other {
                            let st = pairs.entry((a.min(b), a.max(b))).or_default();
                            st.rim[step.dir] += 1;
                            let lo_first = if a < b { 1 } else { -1 };
                            st.rim_signed[step.dir] += lo_first * step.sign;
                        }
                    }
                }
            }
            pairs
        })
        .reduce(PairMap::new, |mut pa, pb| {
            for (key, st) in pb {
                pa.entry(key).or_default().add(&st, false);
            }
            pa
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    /// A digital cylinder of radius `r` [voxels] along `dir` (`[x, y, z]`), split into labels 1
    /// (behind the plane through the centre normal to `dir`) and 2; 0 elsewhere.
    fn cut_cylinder(n: usize, r: f64, dir: [f64; 3]) -> Array3<u32> {
        let len = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
        let u = dir.map(|v| v / len);
        let c = n as f64 / 2.0 + 0.3;
        Array3::from_shape_fn((n, n, n), |(k, j, i)| {
            let p = [i as f64 - c, j as f64 - c, k as f64 - c];
            let t = p[0] * u[0] + p[1] * u[1] + p[2] * u[2];
            let q = [p[0] - t * u[0], p[1] - t * u[1], p[2] - t * u[2]];
            let rr = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
            match (rr <= r && t.abs() < 0.4 * n as f64, t < 0.0) {
                (false, _) => 0,
                (true, true) => 1,
                (true, false) => 2,
            }
        })
    }

    /// Brute force over every voxel and all 26 neighbour steps: cut and rim pair counts per
    /// undirected direction, as (pair → (cut, rim)).
    #[allow(clippy::type_complexity)]
    fn brute(lab: &Array3<u32>) -> HashMap<(u32, u32), ([u64; 13], [u64; 13])> {
        let (nz, ny, nx) = lab.dim();
        let get = |k: isize, j: isize, i: isize| -> Option<u32> {
            (k >= 0 && j >= 0 && i >= 0 && k < nz as isize && j < ny as isize && i < nx as isize)
                .then(|| lab[[k as usize, j as usize, i as usize]])
        };
        let mut out: HashMap<(u32, u32), ([u64; 13], [u64; 13])> = HashMap::new();
        for ((k, j, i), &a) in lab.indexed_iter() {
            if a == 0 {
                continue;
            }
            let (k, j, i) = (k as isize, j as isize, i as isize);
            for (d, (e, _)) in CROFTON_26.iter().enumerate() {
                for sign in [1, -1] {
                    let s = e.map(|c| c * sign);
                    let Some(b) = get(k + s[0], j + s[1], i + s[2]) else {
                        continue;
                    };
                    // Cut pairs are seen from both ends: count them from the `+e` end only.
                    if sign == 1 && b != 0 && b != a {
                        out.entry((a.min(b), a.max(b))).or_default().0[d] += 1;
                    }
                    if b != 0 {
                        continue;
                    }
                    for mask in 1..7u8 {
                        let m: [isize; 3] =
                            std::array::from_fn(|x| if mask >> x & 1 == 1 { s[x] } else { 0 });
                        if m == s || m == [0; 3] {
                            continue;
                        }
                        let c = get(k + m[0], j + m[1], i + m[2]).expect("between p and q");
                        if c != 0 && c != a {
                            out.entry((a.min(c), a.max(c))).or_default().1[d] += 1;
                            break;
                        }
                    }
                }
            }
        }
        out
    }

    #[test]
    fn counts_match_brute_force() {
        // Three labels in an irregular arrangement with pore in between, touching the border.
        let lab = Array3::from_shape_fn((9, 10, 11), |(k, j, i)| {
            let h = (k * 7 + j * 13 + i * 5 + k * j * i) % 11;
            match h {
                0..=2 => 0,
                3..=5 => 1,
                6..=8 => 2,
                _ => 3,
            }
        });
        let dist = Array3::<f32>::zeros(lab.dim());
        let fast = label_interfaces(lab.view(), dist.view());
        let slow = brute(&lab);
        assert_eq!(fast.len(), slow.len());
        assert!(fast.len() >= 3);
        for (key, (cut, rim)) in &slow {
            assert_eq!(&fast[key].cut, cut, "{key:?}");
            assert_eq!(&fast[key].rim, rim, "{key:?}");
        }
        // Signed counts cannot exceed counts, and orientations flip consistently.
        for st in fast.values() {
            for k in 0..13 {
                assert!(st.cut_signed[k].unsigned_abs() <= st.cut[k]);
                assert!(st.rim_signed[k].unsigned_abs() <= st.rim[k]);
            }
            let mut sum = st.clone();
            sum.add(&st.flipped(), true);
            assert_eq!(sum.cut_signed, st.cut_signed.map(|s| 2 * s));
        }
    }

    #[test]
    fn rim_corrected_area_of_planar_disc_cuts_is_pi_r_squared() {
        let w: [f64; 13] = std::array::from_fn(|k| CROFTON_26[k].1);
        for (r, dir) in [
            (3.0, [0.0, 0.0, 1.0]),
            (5.0, [1.0, 0.0, 0.0]),
            (5.0, [1.0, 1.0, 0.0]),
            (5.0, [1.0, 1.0, 1.0]),
            (6.0, [1.0, 2.0, 3.0]),
        ] {
            let lab = cut_cylinder(32, r, dir);
            let dist = lab.mapv(|l| l as f32);
            let all = label_interfaces(lab.view(), dist.view());
            assert_eq!(all.len(), 1);
            let st = &all[&(1, 2)];
            let slow = &brute(&lab)[&(1, 2)];
            assert_eq!((&st.cut, &st.rim), (&slow.0, &slow.1));
            let truth = std::f64::consts::PI * r * r;
            let rim = st.crofton_rim_area(&w) / truth;
            let plain = st.crofton_area(&w) / truth;
            assert!((rim - 1.0).abs() < 0.10, "r {r} {dir:?}: rim {rim}");
            assert!(
                plain < rim - 0.05,
                "r {r} {dir:?}: plain {plain}, rim {rim}"
            );
            // Normal along the axis from label 1 to 2; centroid on the axis at the cut.
            let n = st.area_vector(&w, &direction_units([1.0; 3]));
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            let dl = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
            let cos: f64 = (0..3).map(|a| n[a] * dir[a]).sum::<f64>() / (len * dl);
            assert!(cos > 0.99, "r {r} {dir:?}: normal {n:?}");
            let c = st.centroid_index();
            assert!(c.iter().all(|&x| (x - 16.3).abs() < 0.5), "centroid {c:?}");
            // Neck: both sides have distance ≥ 1 here, so min over a cut pair is 1.
            assert_eq!(st.neck, 1.0);
        }
    }

    #[test]
    fn isolated_face_contact() {
        let mut lab = Array3::<u32>::zeros((5, 5, 6));
        lab[[2, 2, 2]] = 1;
        lab[[2, 2, 3]] = 2;
        let dist = Array3::<f32>::zeros(lab.dim());
        let st = &label_interfaces(lab.view(), dist.view())[&(1, 2)];
        let w: [f64; 13] = std::array::from_fn(|k| CROFTON_26[k].1);
        // 1 face pair; from each voxel 4 edge and 4 corner steps into the pore pass the other.
        assert_eq!(st.cut_pairs(), 1);
        assert_eq!(st.rim.iter().sum::<u64>(), 16);
        let want = 0.18331 + 0.5 * (8.0 * 0.10452 + 8.0 * 0.08128);
        assert!((st.crofton_rim_area(&w) - want).abs() < 1e-12);
        let n = st.area_vector(&w, &direction_units([1.0; 3]));
        assert!(
            n[0] > 0.0 && n[1].abs() < 1e-15 && n[2].abs() < 1e-15,
            "{n:?}"
        );
        assert_eq!(st.centroid_index(), [2.5, 2.0, 2.0]);
        assert_eq!(st.centroid_m([2.0; 3], [1.0; 3]), [7.0, 6.0, 6.0]);
    }

    #[test]
    fn independent_of_thread_count() {
        let lab = cut_cylinder(24, 5.0, [1.0, 2.0, 3.0]);
        let dist = lab.mapv(|l| l as f32 * 0.5);
        let run = |t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| label_interfaces(lab.view(), dist.view()))
        };
        assert_eq!(run(1), run(2));
    }
}
