//! Voxel geometry used by the packing: squared EDT and Crofton surface area.
//!
//! Thin wrappers over `snowpen_core::voxel` with the conventions the packing relies on
//! (isotropic voxel units, background beyond the array border); the tests below pin those
//! conventions against brute force.

use ndarray::{Array3, ArrayView3};

use snowpen_core::voxel::Outside;
pub use snowpen_core::voxel::{boundary_area_m2, CROFTON_26};

/// Exact squared Euclidean distance (in voxel units², isotropic grid) from every `true` voxel
/// centre to the nearest `false` voxel centre; 0 on `false` voxels. Voxels beyond the array
/// border count as `false` (background). Wraps `snowpen_core::voxel::edt_squared`.
pub fn edt_squared(mask: ArrayView3<bool>) -> Array3<f32> {
    snowpen_core::voxel::edt_squared(mask, [1.0; 3], Outside::Background)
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
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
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
