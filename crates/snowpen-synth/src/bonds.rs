//! True bonds measured on a label grid.

use std::collections::HashMap;

use ndarray::Array3;
use snowpen_core::interfaces::{direction_units, isotropic_weights_m2, label_interfaces};
use snowpen_core::voxel::{edt, Outside};
use snowpen_core::{Bond, Volume};

/// Bonds of a label grid: one per pair of labels ≥ 1 that have 26-neighbour voxel pairs.
///
/// The interface of each pair is measured by [`label_interfaces`] (the same scan the grains
/// stage uses):
/// - `area_m2`: rim-corrected Cauchy–Crofton area ([`InterfaceStats::crofton_rim_area`](snowpen_core::interfaces::InterfaceStats::crofton_rim_area)): cut
///   pairs with their [`CROFTON_26`](snowpen_core::voxel::CROFTON_26) weight, plus rim pairs
///   (one end in one grain, the other in the pore, a voxel of the other grain between them) at
///   half weight, × δ² (isotropic voxel δ = `voxel_size_m[0]`). Plain cut-pair counting reads
///   0.74–0.94 of πr² for disc-shaped necks of radius 3–6 voxels; this reads 0.92–1.03.
/// - `centroid_m`: mean of the midpoints of the cut pairs.
/// - `normal`: oriented area vector from `a` to `b` ([`InterfaceStats::area_vector`](snowpen_core::interfaces::InterfaceStats::area_vector), cut and
///   half-weighted rim pairs), normalised (if that cancels out, the direction between the two
///   grains' voxel centroids).
/// - `neck_radius_m`: max over the cut pairs of min(d(p), d(q)), with d the Euclidean distance
///   from a voxel centre to the nearest non-ice voxel centre (outside the array counts as
///   non-ice).
///
/// Counts are integers per direction, so the result does not depend on the thread count.
/// Bonds are sorted by `(a, b)`.
pub fn measure_bonds(labels: &Volume<u32>) -> Vec<Bond> {
    let lab = &labels.data;
    let voxel_m = labels.voxel_size_m[0];
    let ice = lab.mapv(|l| l > 0);
    let dist: Array3<f32> = edt(ice.view(), [1.0; 3], Outside::Background);
    drop(ice);
    let interfaces = label_interfaces(lab.view(), dist.view());
    let weight_m2 = isotropic_weights_m2(voxel_m);
    let unit = direction_units([1.0; 3]);
    let mut keys: Vec<(u32, u32)> = interfaces.keys().copied().collect();
    keys.sort_unstable();
    let mut centroids: Option<HashMap<u32, [f64; 3]>> = None;
    let mut bonds = Vec::with_capacity(keys.len());
    for key in keys {
        let st = &interfaces[&key];
        let area_m2 = st.crofton_rim_area(&weight_m2);
        let mut nrm = st.area_vector(&weight_m2, &unit);
        let mut len = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]).sqrt();
        if len <= 1e-9 * area_m2 {
            let cs = centroids.get_or_insert_with(|| label_centroids(lab));
            let (ca, cb) = (cs[&key.0], cs[&key.1]);
            nrm = [cb[0] - ca[0], cb[1] - ca[1], cb[2] - ca[2]];
            len = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2])
                .sqrt()
                .max(1e-300);
        }
        bonds.push(Bond {
            a: key.0,
            b: key.1,
            area_m2,
            centroid_m: st.centroid_m(labels.voxel_size_m, labels.origin_m),
            normal: nrm.map(|c| c / len),
            neck_radius_m: st.neck as f64 * voxel_m,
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
    use snowpen_core::voxel::CROFTON_26;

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
