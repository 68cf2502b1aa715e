//! True bonds measured on a label grid.

use std::collections::HashMap;

use ndarray::Array3;
use rayon::prelude::*;
use snowpen_core::voxel::{edt, Outside, CROFTON_26};
use snowpen_core::{Bond, Volume};

#[derive(Default, Clone)]
struct Acc {
    /// Cut pairs per direction where the step `e` goes from grain `a` to grain `b`.
    forward: [u64; 13],
    /// … and where it goes from `b` to `a`.
    backward: [u64; 13],
    /// Σ (p + q) over cut pairs, `[x, y, z]` voxel indices (twice the midpoint).
    mid2: [i64; 3],
    /// max over cut pairs of min(d(p), d(q)) \[voxels\].
    neck: f32,
}

/// Bonds of a label grid: one per pair of labels ≥ 1 that have 26-neighbour voxel pairs.
///
/// - `area_m2`: Σ over those pairs of the Cauchy–Crofton weight of their direction
///   ([`CROFTON_26`]) × δ² (isotropic voxel δ = `voxel_size_m[0]`).
/// - `centroid_m`: mean of the midpoints of the pairs.
/// - `normal`: Crofton-weighted mean of the unit pair directions oriented from `a` to `b`,
///   normalised (if that cancels out, the direction between the two grains' voxel centroids).
/// - `neck_radius_m`: max over the pairs of min(d(p), d(q)), with d the Euclidean distance from a
///   voxel centre to the nearest non-ice voxel centre (outside the array counts as non-ice).
///
/// Counts are integers per direction, so the result does not depend on the thread count.
/// Bonds are sorted by `(a, b)`.
pub fn measure_bonds(labels: &Volume<u32>) -> Vec<Bond> {
    let lab = &labels.data;
    let (nz, ny, nx) = lab.dim();
    let voxel_m = labels.voxel_size_m[0];
    let ice = lab.mapv(|l| l > 0);
    let dist: Array3<f32> = edt(ice.view(), [1.0; 3], Outside::Background);
    let lab_std = lab.as_standard_layout();
    let flat = lab_std.as_slice().expect("standard layout is contiguous");
    let dflat = dist.as_slice().expect("fresh array is contiguous");
    let offs: Vec<isize> = CROFTON_26
        .iter()
        .map(|(o, _)| (o[0] * ny as isize + o[1]) * nx as isize + o[2])
        .collect();
    let per_slice: Vec<HashMap<(u32, u32), Acc>> = (0..nz)
        .into_par_iter()
        .map(|k| {
            let mut m: HashMap<(u32, u32), Acc> = HashMap::new();
            for j in 0..ny {
                let row = (k * ny + j) * nx;
                for i in 0..nx {
                    let p = row + i;
                    let la = flat[p];
                    if la == 0 {
                        continue;
                    }
                    for (d, (o, _)) in CROFTON_26.iter().enumerate() {
                        let (kk, jj, ii) =
                            (k as isize + o[0], j as isize + o[1], i as isize + o[2]);
                        if kk < 0
                            || kk >= nz as isize
                            || jj < 0
                            || ii < 0
                            || jj >= ny as isize
                            || ii >= nx as isize
                        {
                            continue;
                        }
                        let q = (p as isize + offs[d]) as usize;
                        let lb = flat[q];
                        if lb == 0 || lb == la {
                            continue;
                        }
                        let key = (la.min(lb), la.max(lb));
                        let acc = m.entry(key).or_default();
                        if la < lb {
                            acc.forward[d] += 1;
                        } else {
                            acc.backward[d] += 1;
                        }
                        acc.mid2[0] += (i as isize + ii) as i64;
                        acc.mid2[1] += (j as isize + jj) as i64;
                        acc.mid2[2] += (k as isize + kk) as i64;
                        acc.neck = acc.neck.max(dflat[p].min(dflat[q]));
                    }
                }
            }
            m
        })
        .collect();
    let mut total: HashMap<(u32, u32), Acc> = HashMap::new();
    for m in per_slice {
        for (key, a) in m {
            let t = total.entry(key).or_default();
            for d in 0..13 {
                t.forward[d] += a.forward[d];
                t.backward[d] += a.backward[d];
            }
            for c in 0..3 {
                t.mid2[c] += a.mid2[c];
            }
            t.neck = t.neck.max(a.neck);
        }
    }
    let mut keys: Vec<(u32, u32)> = total.keys().copied().collect();
    keys.sort_unstable();
    let mut centroids: Option<HashMap<u32, [f64; 3]>> = None;
    let mut bonds = Vec::with_capacity(keys.len());
    for key in keys {
        let acc = &total[&key];
        let mut area = 0.0;
        let mut pairs = 0u64;
        let mut nrm = [0.0f64; 3];
        for (d, (o, w)) in CROFTON_26.iter().enumerate() {
            let c = acc.forward[d] + acc.backward[d];
            pairs += c;
            area += c as f64 * w;
            let len = ((o[0] * o[0] + o[1] * o[1] + o[2] * o[2]) as f64).sqrt();
            let signed = (acc.forward[d] as f64 - acc.backward[d] as f64) * w / len;
            // o is (dz, dy, dx); the normal is [x, y, z].
            nrm[0] += signed * o[2] as f64;
            nrm[1] += signed * o[1] as f64;
            nrm[2] += signed * o[0] as f64;
        }
        let mut len = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]).sqrt();
        if len < 1e-9 {
            let cs = centroids.get_or_insert_with(|| label_centroids(lab));
            let (ca, cb) = (cs[&key.0], cs[&key.1]);
            nrm = [cb[0] - ca[0], cb[1] - ca[1], cb[2] - ca[2]];
            len = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2])
                .sqrt()
                .max(1e-300);
        }
        let centroid = [0, 1, 2].map(|c| {
            labels.origin_m[c]
                + (acc.mid2[c] as f64 / (2.0 * pairs as f64) + 0.5) * labels.voxel_size_m[c]
        });
        bonds.push(Bond {
            a: key.0,
            b: key.1,
            area_m2: area * voxel_m * voxel_m,
            centroid_m: centroid,
            normal: nrm.map(|c| c / len),
            neck_radius_m: acc.neck as f64 * voxel_m,
        });
    }
    bonds
}

/// Mean voxel index `[x, y, z]` of each label.
fn label_centroids(lab: &Array3<u32>) -> HashMap<u32, [f64; 3]> {
    let mut sums: HashMap<u32, ([f64; 3], f64)> = HashMap::new();
    for ((k, j, i), &l) in lab.indexed_iter() {
        if l > 0 {
            let e = sums.entry(l).or_insert(([0.0; 3], 0.0));
            e.0[0] += i as f64;
            e.0[1] += j as f64;
            e.0[2] += k as f64;
            e.1 += 1.0;
        }
    }
    sums.into_iter()
        .map(|(l, (s, n))| (l, s.map(|c| c / n)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_interface_area_and_normal() {
        // Two slabs meeting at the plane x = 10 (between voxels 9 and 10); area of the cut inside
        // a 20×20 cross-section = 20·20 δ² in the interior (border pairs are excluded on y/z).
        let mut lab = Array3::<u32>::zeros((20, 20, 20));
        for ((_, _, i), v) in lab.indexed_iter_mut() {
            *v = if i < 10 { 1 } else { 2 };
        }
        let vol = Volume::new(lab, 1e-5).unwrap();
        let b = measure_bonds(&vol);
        assert_eq!(b.len(), 1);
        let w = CROFTON_26.iter().map(|e| e.1).collect::<Vec<_>>();
        // Face pairs: 400; edge pairs crossing x: (dy or dz) ± → 4 directions × 19·20; corners 4 × 19·19.
        let expect = 400.0 * w[0] + 4.0 * 380.0 * w[3] + 4.0 * 361.0 * w[9];
        assert!((b[0].area_m2 / 1e-10 - expect).abs() < 1e-9);
        assert!((b[0].normal[0] - 1.0).abs() < 1e-12);
        assert!((b[0].centroid_m[0] - 10.0e-5).abs() < 1e-12);
    }
}
