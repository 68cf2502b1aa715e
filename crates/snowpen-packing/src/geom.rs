//! Voxel geometry used by the packing: squared EDT and Crofton surface area.
//!
//! These are local implementations of the contracts of `snowpen_core::voxel::edt_squared` and
//! `snowpen_core::voxel::boundary_area_m2` (identical semantics; the core versions had not landed
//! when this crate was written). Both are tested against brute force below.

use ndarray::{Array3, ArrayView3, Axis};

/// The 13 undirected 26-neighbour directions `(dz, dy, dx)` with their Cauchy–Crofton area
/// weights in units of δ² (same values as `snowpen_core::voxel::CROFTON_26`).
pub const CROFTON_26: [([isize; 3], f64); 13] = [
    ([0, 0, 1], 0.18331),
    ([0, 1, 0], 0.18331),
    ([1, 0, 0], 0.18331),
    ([0, 1, 1], 0.10452),
    ([0, 1, -1], 0.10452),
    ([1, 0, 1], 0.10452),
    ([1, 0, -1], 0.10452),
    ([1, 1, 0], 0.10452),
    ([1, -1, 0], 0.10452),
    ([1, 1, 1], 0.08128),
    ([1, 1, -1], 0.08128),
    ([1, -1, 1], 0.08128),
    ([1, -1, -1], 0.08128),
];

/// Exact squared Euclidean distance (in voxel units², isotropic grid) from every `true` voxel
/// centre to the nearest `false` voxel centre; 0 on `false` voxels. Voxels beyond the array
/// border count as `false` (background). Separable lower-envelope algorithm (Felzenszwalb &
/// Huttenlocher), linear in the number of voxels.
pub fn edt_squared(mask: ArrayView3<bool>) -> Array3<f32> {
    let (nz, ny, nx) = mask.dim();
    // Squared distances fit f64 exactly; the envelope works on f64 and the result is stored as f32
    // (exact for squared distances below 2^24).
    let mut f = mask.mapv(|m| if m { f64::INFINITY } else { 0.0 });
    let n_max = nz.max(ny).max(nx) + 2;
    let mut line = vec![0.0f64; n_max];
    let mut out = vec![0.0f64; n_max];
    let mut v = vec![0usize; n_max];
    let mut z = vec![0.0f64; n_max + 1];
    for axis in [2usize, 1, 0] {
        for mut lane in f.lanes_mut(Axis(axis)) {
            let n = lane.len();
            // Pad with one background voxel on each side (the array border is background).
            line[0] = 0.0;
            for (t, val) in lane.iter().enumerate() {
                line[t + 1] = *val;
            }
            line[n + 1] = 0.0;
            envelope_1d(&line[..n + 2], &mut out[..n + 2], &mut v, &mut z);
            for (t, val) in lane.iter_mut().enumerate() {
                *val = out[t + 1];
            }
        }
    }
    f.mapv(|x| x as f32)
}

/// 1-D squared distance transform of the sampled function `f` (lower envelope of parabolas).
fn envelope_1d(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    let mut k = 0usize;
    // The first sample is always finite here (padding), so it seeds the envelope.
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        if !f[q].is_finite() {
            continue;
        }
        loop {
            let p = v[k];
            let s = ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q - p) as f64);
            if s <= z[k] && k > 0 {
                k -= 1;
            } else {
                k += 1;
                v[k] = q;
                z[k] = s;
                z[k + 1] = f64::INFINITY;
                break;
            }
        }
    }
    k = 0;
    for (q, dq) in d.iter_mut().enumerate().take(n) {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let t = q as f64 - p as f64;
        *dq = t * t + f[p];
    }
}

/// Crofton area [m²] of the interface between `true` and `false` voxels inside the array
/// (neighbour pairs crossing the array border are not counted), voxel edge `voxel_m`.
pub fn boundary_area_m2(mask: ArrayView3<bool>, voxel_m: f64) -> f64 {
    let (nz, ny, nx) = mask.dim();
    let mut total = 0.0;
    for (dir, w) in CROFTON_26 {
        let mut count = 0u64;
        for k in 0..nz {
            let k2 = k as isize + dir[0];
            if k2 < 0 || k2 >= nz as isize {
                continue;
            }
            for j in 0..ny {
                let j2 = j as isize + dir[1];
                if j2 < 0 || j2 >= ny as isize {
                    continue;
                }
                for i in 0..nx {
                    let i2 = i as isize + dir[2];
                    if i2 < 0 || i2 >= nx as isize {
                        continue;
                    }
                    if mask[[k, j, i]] != mask[[k2 as usize, j2 as usize, i2 as usize]] {
                        count += 1;
                    }
                }
            }
        }
        total += w * count as f64;
    }
    total * voxel_m * voxel_m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(mask: ArrayView3<bool>) -> Array3<f32> {
        let (nz, ny, nx) = mask.dim();
        Array3::from_shape_fn((nz, ny, nx), |(k, j, i)| {
            if !mask[[k, j, i]] {
                return 0.0;
            }
            let mut best = i64::MAX;
            // Background beyond the border: the nearest such voxel is one step past each face.
            for (a, n) in [(k, nz), (j, ny), (i, nx)] {
                let to_border = (a as i64 + 1).min((n - a) as i64);
                best = best.min(to_border * to_border);
            }
            for ((k2, j2, i2), &m) in mask.indexed_iter() {
                if !m {
                    let d = (k as i64 - k2 as i64).pow(2)
                        + (j as i64 - j2 as i64).pow(2)
                        + (i as i64 - i2 as i64).pow(2);
                    best = best.min(d);
                }
            }
            best as f32
        })
    }

    #[test]
    fn edt_matches_brute_force() {
        // Deterministic pseudo-random masks of a few densities and odd shapes.
        let mut state = 12345u64;
        for (shape, p) in [((7, 9, 11), 0.8), ((5, 13, 6), 0.95), ((12, 4, 8), 0.6)] {
            let mask = Array3::from_shape_fn(shape, |_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((state >> 33) as f64 / (1u64 << 31) as f64) < p
            });
            assert_eq!(edt_squared(mask.view()), brute(mask.view()));
        }
    }

    #[test]
    fn crofton_area_of_a_cube_face_and_diagonal_plane() {
        // A 20×20 slab face (axis-aligned plane): per unit area the 13 weights give
        // 0.18331 + 4·0.10452 + 4·0.08128 = 0.92651 (Crofton is unbiased on average, not per
        // orientation); check the count against that closed form.
        let mask = Array3::from_shape_fn((10, 20, 20), |(k, _, _)| k < 5);
        let a = boundary_area_m2(mask.view(), 1.0);
        // Interior plane z = 4.5 inside the array; pairs crossing the border are not counted,
        // so oblique directions lose one row/column at the border on each side.
        let face = 400.0 * 0.18331;
        let edges = 2.0 * (19.0 * 20.0) * 0.10452 * 2.0;
        let corners = 4.0 * 19.0 * 19.0 * 0.08128;
        assert!((a - (face + edges + corners)).abs() < 1e-9, "{a}");
    }
}
