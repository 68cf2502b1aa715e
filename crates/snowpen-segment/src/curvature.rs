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

use ndarray::{Array3, Zip};

use crate::filter::gaussian_filter_in_place;

/// Adds `−(m₂/2) · Δ_T u` to `data` (module docs): `m₂ = displacement_variance_vox2` [voxels²]
/// is the variance of the smoothing whose interface displacement `m₂ H` is undone (isotropic
/// smoothing not undone by a deconvolution, plus tangential smoothing), and `Δ_T` the tangential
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
    let mut smooth = data.clone();
    gaussian_filter_in_place(&mut smooth, curvature_sigma_vox);
    // Edge gradient of a Gaussian-blurred step ∝ 1/σ_edge: the smoothed copy's is lower by
    // √(e₂/(e₂ + σ_c²)).
    let e2 = edge_variance_vox2.max(0.25);
    let c2 = curvature_sigma_vox.max(0.0).powi(2);
    let gradient_ratio = ((e2 + c2) / e2).sqrt();
    let scale = (-0.5 * displacement_variance_vox2 * gradient_ratio) as f32;
    let s = &smooth;
    Zip::indexed(data).par_for_each(|(k, j, i), d| {
        if let Some((tangential, _)) = tangential_laplacian(s, k, j, i, 0.0) {
            *d += scale * tangential;
        }
    });
}

/// Largest explicit time step of [`tangential_diffusion`] [voxels²] (stable below 1/6).
const TANGENTIAL_STEP_VOX2: f64 = 0.15;

/// Smooths `data` along its level sets only: `u_t = Δu − u_nn` (level-set mean-curvature
/// motion) for a time `sigma_vox²/2`, so an interface is averaged over a tangential Gaussian of
/// standard deviation `sigma_vox` [voxels] without widening its edge profile; every level set
/// moves by `σ² H` (undone by [`correct_smoothing_bias`]). Where the gradient is below
/// `flat_gradient` [data units per voxel] (no interface) the normal direction is blended out and
/// the step is an ordinary diffusion. Explicit steps of at most 0.15 voxel², borders replicated;
/// the same bits for any thread count.
pub fn tangential_diffusion(data: &mut Array3<f32>, sigma_vox: f64, flat_gradient: f32) {
    let time = 0.5 * sigma_vox.max(0.0).powi(2);
    if time <= 0.0 || data.is_empty() {
        return;
    }
    let steps = (time / TANGENTIAL_STEP_VOX2).ceil() as usize;
    let dt = (time / steps as f64) as f32;
    let eps2 = flat_gradient * flat_gradient;
    let mut next = data.clone();
    for _ in 0..steps {
        let src = &*data;
        Zip::indexed(&mut next).par_for_each(|(k, j, i), n| {
            let v = src[[k, j, i]];
            *n = match tangential_laplacian(src, k, j, i, eps2) {
                Some((t, _)) => v + dt * t,
                None => v,
            };
        });
        std::mem::swap(data, &mut next);
    }
}

/// Tangential Laplacian `Δu − u_nn` and gradient magnitude of `s` at voxel `(k, j, i)` (central
/// differences, borders replicated), with `u_nn = ∇uᵀ H ∇u / (|∇u|² + eps2)`; `None` where the
/// gradient and `eps2` both vanish.
fn tangential_laplacian(
    s: &Array3<f32>,
    k: usize,
    j: usize,
    i: usize,
    eps2: f32,
) -> Option<(f32, f32)> {
    let (nz, ny, nx) = s.dim();
    let clamp = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    let at = |dk: isize, dj: isize, di: isize| {
        s[[
            clamp(k as isize + dk, nz),
            clamp(j as isize + dj, ny),
            clamp(i as isize + di, nx),
        ]]
    };
    let c = at(0, 0, 0);
    let (gx, gy, gz) = (
        0.5 * (at(0, 0, 1) - at(0, 0, -1)),
        0.5 * (at(0, 1, 0) - at(0, -1, 0)),
        0.5 * (at(1, 0, 0) - at(-1, 0, 0)),
    );
    let g2 = gx * gx + gy * gy + gz * gz;
    if g2 + eps2 <= f32::MIN_POSITIVE {
        return None;
    }
    let hxx = at(0, 0, 1) - 2.0 * c + at(0, 0, -1);
    let hyy = at(0, 1, 0) - 2.0 * c + at(0, -1, 0);
    let hzz = at(1, 0, 0) - 2.0 * c + at(-1, 0, 0);
    let hxy = 0.25 * (at(0, 1, 1) - at(0, 1, -1) - at(0, -1, 1) + at(0, -1, -1));
    let hxz = 0.25 * (at(1, 0, 1) - at(1, 0, -1) - at(-1, 0, 1) + at(-1, 0, -1));
    let hyz = 0.25 * (at(1, 1, 0) - at(1, -1, 0) - at(-1, 1, 0) + at(-1, -1, 0));
    let laplacian = hxx + hyy + hzz;
    let unn = (gx * gx * hxx
        + gy * gy * hyy
        + gz * gz * hzz
        + 2.0 * (gx * gy * hxy + gx * gz * hxz + gy * gz * hyz))
        / (g2 + eps2);
    Some((laplacian - unn, g2.sqrt()))
}

/// Sum of the principal curvatures `κ₁ + κ₂ = 2H` [1/voxel] of the level sets of `phi` smoothed
/// by `sigma_vox`, positive where the phase with the higher `phi` is convex; 0 where the
/// smoothed gradient is below `min_gradient` [`phi` units per voxel] (no interface near), and
/// clamped to ±`max_abs_per_vox`.
pub fn curvature_sum(
    phi: &Array3<f32>,
    sigma_vox: f64,
    min_gradient: f32,
    max_abs_per_vox: f32,
) -> Array3<f32> {
    let mut smooth = phi.clone();
    gaussian_filter_in_place(&mut smooth, sigma_vox);
    let mut out = Array3::<f32>::zeros(phi.dim());
    let s = &smooth;
    Zip::indexed(&mut out).par_for_each(|(k, j, i), o| {
        if let Some((tangential, g)) = tangential_laplacian(s, k, j, i, 0.0) {
            if g >= min_gradient {
                *o = (-tangential / g).clamp(-max_abs_per_vox, max_abs_per_vox);
            }
        }
    });
    out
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
    fn curvature_sum_of_a_ball_is_two_over_its_radius() {
        // Ball of radius 10 (1 inside, 0 outside): at voxels within half a voxel of the sphere
        // κ₁ + κ₂ = 2/R = 0.2 per voxel; the mean over them must be within 10 %, and a pore
        // (inverted ball) gives the opposite sign.
        let n = 40;
        let r = 10.0;
        let b = ball(n, r);
        let kappa = curvature_sum(&b, 1.5, 0.02, 2.0);
        let inverted = b.mapv(|v| 1.0 - v);
        let kappa_inv = curvature_sum(&inverted, 1.5, 0.02, 2.0);
        let c = (n as f64 - 1.0) / 2.0;
        let (mut sum, mut sum_inv, mut count) = (0.0, 0.0, 0);
        for ((k, j, i), &v) in kappa.indexed_iter() {
            let d = ((k as f64 - c).powi(2) + (j as f64 - c).powi(2) + (i as f64 - c).powi(2))
                .sqrt();
            if (d - r).abs() < 0.5 {
                sum += v as f64;
                sum_inv += kappa_inv[[k, j, i]] as f64;
                count += 1;
            }
        }
        let mean = sum / count as f64;
        assert!((mean - 0.2).abs() < 0.02, "mean κ₁+κ₂ {mean} (expected 0.2)");
        assert!((sum_inv / count as f64 + mean).abs() < 1e-6);
    }

    #[test]
    fn no_blur_variance_means_no_change() {
        let mut a = ball(12, 3.0);
        let b = a.clone();
        correct_smoothing_bias(&mut a, 0.0, 1.0, 1.0);
        assert_eq!(a, b);
    }
}
