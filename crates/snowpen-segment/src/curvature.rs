//! Curvature correction of the smoothing bias of the data image.
//!
//! Smoothing an image with a Gaussian of variance `m₂` moves every curved interface: by the heat
//! equation the smoothed image is `u ≈ u₀ + (m₂/2) Δu₀`, and at an interface the normal part of
//! the Laplacian vanishes (the edge profile has its inflection there), leaving the *tangential*
//! Laplacian `Δ_T u = Δu − u_nn = −2H |∇u|` (H the mean curvature of the level set, positive
//! where the brighter phase is convex). The mid-level surface of the smoothed image is therefore
//! displaced by `m₂ H` towards the concave side — a ball of radius R shrinks by `m₂/R`, a pore
//! channel widens — which biases density and surface area and misplaces a band of boundary
//! voxels whose width grows with the smoothing, whatever the noise.
//!
//! [`correct_smoothing_bias`] adds `−(m₂/2) Δ_T u` back, with the tangential Laplacian measured
//! on a copy smoothed further by `curvature_sigma_vox` (curvature is a property of the surface on
//! the scale of the grains, so it can be measured from a smoother image than the one the data
//! term reads; the gradient there is lower by the edge-width ratio, which is undone). Only the
//! tangential part is added back, so unlike a deconvolution step the correction does not sharpen
//! the edge profile and amplifies the noise far less. Planar interfaces are left unchanged.

use ndarray::{Array3, Axis};
use rayon::prelude::*;

use crate::filter::gaussian_filter_in_place;

/// Adds `−(m₂/2) · Δ_T u` to `data` (module docs): `m₂ = displacement_variance_vox2` [voxels²]
/// is the variance of the smoothing whose interface displacement `m₂ H` is undone (the isotropic
/// smoothing not undone by a deconvolution), and `Δ_T` the tangential
/// Laplacian of `data` smoothed by a further `curvature_sigma_vox` [voxels], rescaled to the edge
/// gradient of `data`, whose edges have a Gaussian width of variance `edge_variance_vox2`
/// (at least 0.25 voxel² is assumed: a digital edge). Central differences, borders replicated;
/// the same bits for any thread count (each voxel is a function of the smoothed copy only).
pub fn correct_smoothing_bias(
    data: &mut Array3<f32>,
    displacement_variance_vox2: f64,
    edge_variance_vox2: f64,
    curvature_sigma_vox: f64,
) {
    if displacement_variance_vox2 <= 0.0 || data.is_empty() {
        return;
    }
    if !data.is_standard_layout() {
        *data = data.as_standard_layout().into_owned();
    }
    let mut smooth = data.clone();
    gaussian_filter_in_place(&mut smooth, curvature_sigma_vox);
    // Edge gradient of a Gaussian-blurred step ∝ 1/σ_edge: the smoothed copy's is lower by
    // √(e₂/(e₂ + σ_c²)).
    let e2 = edge_variance_vox2.max(0.25);
    let c2 = curvature_sigma_vox.max(0.0).powi(2);
    let gradient_ratio = ((e2 + c2) / e2).sqrt();
    let scale = (-0.5 * displacement_variance_vox2 * gradient_ratio) as f32;
    let (nz, ny, nx) = smooth.dim();
    let plane = ny * nx;
    let src = smooth.as_slice().expect("contiguous");
    data.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(k, mut out)| {
            let out = out.as_slice_mut().expect("contiguous plane");
            let (km, kp) = (k.saturating_sub(1), (k + 1).min(nz - 1));
            let planes = [
                &src[km * plane..(km + 1) * plane],
                &src[k * plane..(k + 1) * plane],
                &src[kp * plane..(kp + 1) * plane],
            ];
            for j in 0..ny {
                let rows = [j.saturating_sub(1), j, (j + 1).min(ny - 1)];
                for i in 0..nx {
                    let cols = [i.saturating_sub(1), i, (i + 1).min(nx - 1)];
                    // v(dz, dy, dx) with offsets −1, 0, +1 → indices 0, 1, 2.
                    let v = |a: usize, b: usize, c: usize| planes[a][rows[b] * nx + cols[c]];
                    if let Some(t) = tangential_laplacian(&v) {
                        out[j * nx + i] += scale * t;
                    }
                }
            }
        });
}

/// Tangential Laplacian `Δu − u_nn`, `u_nn = ∇uᵀ H ∇u / |∇u|²`, from the 3×3×3 neighbourhood
/// `v(dz, dy, dx)` (indices 0, 1, 2 for offsets −1, 0, +1; central differences); `None` where
/// the gradient vanishes.
fn tangential_laplacian(v: &impl Fn(usize, usize, usize) -> f32) -> Option<f32> {
    let c = v(1, 1, 1);
    let (gx, gy, gz) = (
        0.5 * (v(1, 1, 2) - v(1, 1, 0)),
        0.5 * (v(1, 2, 1) - v(1, 0, 1)),
        0.5 * (v(2, 1, 1) - v(0, 1, 1)),
    );
    let g2 = gx * gx + gy * gy + gz * gz;
    if g2 <= f32::MIN_POSITIVE {
        return None;
    }
    let hxx = v(1, 1, 2) - 2.0 * c + v(1, 1, 0);
    let hyy = v(1, 2, 1) - 2.0 * c + v(1, 0, 1);
    let hzz = v(2, 1, 1) - 2.0 * c + v(0, 1, 1);
    let hxy = 0.25 * (v(1, 2, 2) - v(1, 2, 0) - v(1, 0, 2) + v(1, 0, 0));
    let hxz = 0.25 * (v(2, 1, 2) - v(2, 1, 0) - v(0, 1, 2) + v(0, 1, 0));
    let hyz = 0.25 * (v(2, 2, 1) - v(2, 0, 1) - v(0, 2, 1) + v(0, 0, 1));
    let unn = (gx * gx * hxx
        + gy * gy * hyy
        + gz * gz * hzz
        + 2.0 * (gx * gy * hxy + gx * gz * hxz + gy * gz * hyz))
        / g2;
    Some(hxx + hyy + hzz - unn)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Voxels whose centre lies within `r` of the centre of an `n`³ grid, as 1.0 / 0.0.
    fn ball(n: usize, r: f64) -> Array3<f32> {
        let c = (n as f64 - 1.0) / 2.0;
        Array3::from_shape_fn((n, n, n), |(k, j, i)| {
            let d2 = (k as f64 - c).powi(2) + (j as f64 - c).powi(2) + (i as f64 - c).powi(2);
            (d2 <= r * r) as u8 as f32
        })
    }

    fn count_above_half(a: &Array3<f32>) -> i64 {
        a.iter().filter(|&&v| v > 0.5).count() as i64
    }

    #[test]
    fn smoothed_ball_keeps_its_volume_after_the_correction() {
        // A ball of radius 8 blurred by σ = 1.2: the ½-level set shrinks by ≈ σ²/R = 0.18 voxel
        // (≈ 7 % of the volume); the correction must bring the ½-level volume back to within
        // 1.5 % of the sharp ball's, for curvature scales 0.5–1.5.
        let sharp = ball(40, 8.0);
        let v0 = count_above_half(&sharp);
        let mut blurred = sharp.clone();
        gaussian_filter_in_place(&mut blurred, 1.2);
        let vb = count_above_half(&blurred);
        assert!(
            ((v0 - vb) as f64) > 0.04 * v0 as f64,
            "blur must shrink the ball: {vb} vs {v0}"
        );
        for cs in [0.5, 1.0, 1.5] {
            let mut corrected = blurred.clone();
            correct_smoothing_bias(&mut corrected, 1.2 * 1.2, 1.2 * 1.2, cs);
            let vc = count_above_half(&corrected);
            let rel = (vc - v0) as f64 / v0 as f64;
            assert!(
                rel.abs() < 0.015,
                "σ_c {cs}: corrected {vc} vs sharp {v0} ({:+.2} %; blurred {vb})",
                100.0 * rel
            );
        }
    }

    #[test]
    fn planar_interface_is_unchanged() {
        let mut slab = Array3::from_shape_fn((12, 12, 24), |(_, _, i)| (i < 11) as u8 as f32);
        gaussian_filter_in_place(&mut slab, 1.0);
        let before = slab.clone();
        correct_smoothing_bias(&mut slab, 1.0, 1.0, 1.0);
        for (a, b) in slab.iter().zip(before.iter()) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn permuted_layout_gives_the_same_result() {
        let mut blurred = ball(20, 5.0);
        gaussian_filter_in_place(&mut blurred, 1.0);
        let mut a = blurred.clone();
        correct_smoothing_bias(&mut a, 1.0, 1.0, 1.5);
        // Same values stored x-major: permute, correct, permute back.
        let mut b = blurred.permuted_axes([2, 1, 0]).to_owned();
        assert!(!b.is_standard_layout());
        correct_smoothing_bias(&mut b, 1.0, 1.0, 1.5);
        let b = b.permuted_axes([2, 1, 0]);
        for (x, y) in a.iter().zip(b.iter()) {
            assert!((x - y).abs() < 1e-5, "{x} vs {y}");
        }
    }

    #[test]
    fn no_blur_variance_means_no_change() {
        let mut a = ball(12, 3.0);
        let b = a.clone();
        correct_smoothing_bias(&mut a, 0.0, 1.0, 1.0);
        assert_eq!(a, b);
    }
}
