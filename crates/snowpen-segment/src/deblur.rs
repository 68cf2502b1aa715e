//! Blur-aware data term: the width of the scanner's point-spread function (PSF) estimated from
//! the image itself, and a truncated deconvolution of the image the data term reads.
//!
//! **PSF model.** An isotropic Gaussian of standard deviation `s` [voxels] (sampled, radius
//! ⌈3s⌉, [`crate::filter::kernel`]): the image is `f = G_s * L + noise`, with `L` the piecewise
//! constant phase-level image (class means of the grey-level model).
//!
//! **Estimate (re-blur fit)** ([`estimate_psf_sigma_vox`]). On a central crop (at most
//! [`PSF_CROP_VOX`] per axis), provisional labels are the midpoint thresholds between adjacent
//! class means of a normalised Gaussian convolution of the *even* voxels of a checkerboard; the
//! level image `L` is blurred with trial widths `s` on a grid (0 to [`MAX_PSF_SIGMA_VOX`], step
//! 0.1) and the residual `Σ (f − a − b·G_s*L)²` (a, b by least squares, so small errors of the
//! class means do not bias `s`) is summed over the *odd* voxels of the crop's interior only,
//! away from provisional bubbles; the best grid point is refined by a parabola. With white
//! noise the prediction at a fitted voxel does not depend on that voxel's noise, so the fit
//! does not chase the noise. The label smoothing σ_L is taken from
//! [`LABEL_SMOOTHING_SIGMAS_VOX`] by the smallest residual. A sharpness pre-check returns `s = 0`
//! for images their own midpoint labels explain to within [`SHARP_RMS_FRACTION`] of the
//! contrast. No parameter of the synthetic generator is read: real data have no ground truth.
//! Measured accuracy (docs/segmentation.md): −10 … +17 % at SNR ≥ 4, up to +60 % at SNR 2.
//!
//! **Deconvolution (Van Cittert, truncated).** `u₀ = f`, `u_{n+1} = u_n + (f − G_s * u_n)`:
//! after `n` iterations the response to frequency `k` is `1 − (1 − Ĝ(k))^{n+1}` — the exact
//! inverse where the PSF passes the frequency (Ĝ ≈ 1), bounded by `n + 1` where it does not, so
//! the noise gain stays bounded ([`noise_gain`] computes it exactly). The data term is then
//! computed from `u` smoothed with `data_smoothing_sigma_vox` (automatic by default: the noise
//! left is at most [`crate::params::DATA_NOISE_TARGET_FRACTION`] of the contrast); the energy and
//! its proven global minimiser are unchanged (only the per-voxel costs `c_p` differ).

use ndarray::{s, Array3, ArrayView3, Zip};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::filter::gaussian_filter_in_place;
use crate::mixture::{ClassRole, GreyModel};
use snowpen_core::voxel::{edt, Outside};

/// Largest crop edge [voxels] used by the PSF estimate.
pub const PSF_CROP_VOX: usize = 96;

/// Gaussian σ [voxels] of the normalised convolutions that give the provisional labels; the
/// one whose labels explain the image best (smallest fit residual) is kept: little smoothing
/// for clean images, more for noisy ones.
pub const LABEL_SMOOTHING_SIGMAS_VOX: [f64; 3] = [0.5, 1.0, 1.5];

/// Sharpness pre-check threshold: RMS residual of the image against its own midpoint labels,
/// as a fraction of the class contrast, below which the image counts as sharp (σ = 0).
pub const SHARP_RMS_FRACTION: f64 = 0.02;

/// Fewest voxels a re-blur fit must use to count (smaller fits are skipped; with none left the
/// estimate is `None`).
pub const MIN_FIT_VOXELS: u64 = 1000;

/// Smallest estimated PSF width [voxels] treated as a blur (below: no deconvolution).
pub const MIN_PSF_SIGMA_VOX: f64 = 0.3;

/// Largest PSF width [voxels] the estimate searches.
pub const MAX_PSF_SIGMA_VOX: f64 = 3.0;

/// How the data term treats the scanner's point-spread function.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PsfSetting {
    /// Estimate the Gaussian PSF width from the image (module docs) and deblur with it.
    #[default]
    Auto,
    /// No deconvolution (the data term reads the image as it is).
    Off,
    /// Gaussian PSF of this standard deviation [voxels].
    SigmaVox(f64),
    /// Gaussian PSF of this standard deviation [µm] (converted with the voxel size).
    SigmaUm(f64),
}

/// Result of the PSF estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PsfEstimate {
    /// Estimated Gaussian σ [voxels].
    pub sigma_vox: f64,
    /// Root-mean-square residual of the re-blur fit [grey units] (≈ the noise level).
    pub rms_residual: f64,
    /// Voxels of the crop's interior used by the fit.
    pub voxels_used: u64,
}

/// Level image: each voxel gets the mean of the class whose midpoint interval contains its
/// value in `image` (`means` sorted increasing).
fn level_image(image: ArrayView3<f32>, means: &[f64]) -> Array3<f32> {
    let mids: Vec<f32> = means
        .windows(2)
        .map(|w| (0.5 * (w[0] + w[1])) as f32)
        .collect();
    let levels: Vec<f32> = means.iter().map(|&m| m as f32).collect();
    let mut out = Array3::<f32>::zeros(image.dim());
    Zip::from(&mut out).and(image).par_for_each(|o, &g| {
        let c = mids.iter().filter(|&&m| g >= m).count();
        *o = levels[c];
    });
    out
}

/// Residual sum of squares of `f ≈ a + b·(G_s * L)` over the voxels where `use_voxel` is true,
/// with `a`, `b` by least squares; f64 sums per z-plane added in plane order.
fn reblur_residual(
    f: &Array3<f32>,
    levels: &Array3<f32>,
    use_voxel: &Array3<bool>,
    s: f64,
) -> (f64, u64) {
    let mut p = levels.clone();
    gaussian_filter_in_place(&mut p, s);
    let (nz, ny, nx) = f.dim();
    let sums: Vec<[f64; 6]> = (0..nz)
        .into_par_iter()
        .map(|k| {
            let mut acc = [0.0f64; 6];
            for j in 0..ny {
                for i in 0..nx {
                    if !use_voxel[[k, j, i]] {
                        continue;
                    }
                    let x = p[[k, j, i]] as f64;
                    let y = f[[k, j, i]] as f64;
                    acc[0] += 1.0;
                    acc[1] += x;
                    acc[2] += y;
                    acc[3] += x * x;
                    acc[4] += x * y;
                    acc[5] += y * y;
                }
            }
            acc
        })
        .collect();
    let mut t = [0.0f64; 6];
    for a in &sums {
        for (ti, ai) in t.iter_mut().zip(a) {
            *ti += ai;
        }
    }
    let [n, sx, sy, sxx, sxy, syy] = t;
    if n < 2.0 {
        return (0.0, 0);
    }
    let vx = sxx - sx * sx / n;
    let cxy = sxy - sx * sy / n;
    let vy = syy - sy * sy / n;
    let rss = if vx > 0.0 { vy - cxy * cxy / vx } else { vy };
    (rss.max(0.0), n as u64)
}

/// Re-blur fit of `f` against the level image `levels`: grid over `s` (step 0.1 voxel) then a
/// parabola through the three best points.
fn fit_sigma(f: &Array3<f32>, levels: &Array3<f32>, use_voxel: &Array3<bool>) -> PsfEstimate {
    let grid: Vec<f64> = (0..=((MAX_PSF_SIGMA_VOX / 0.1).round() as usize))
        .map(|i| i as f64 * 0.1)
        .collect();
    let res: Vec<(f64, u64)> = grid
        .iter()
        .map(|&s| reblur_residual(f, levels, use_voxel, s))
        .collect();
    let (best, _) = res
        .iter()
        .enumerate()
        .min_by(|a, b| a.1 .0.total_cmp(&b.1 .0))
        .expect("non-empty grid");
    let mut sigma = grid[best];
    if best > 0 && best + 1 < grid.len() {
        let (r0, r1, r2) = (res[best - 1].0, res[best].0, res[best + 1].0);
        let den = r0 - 2.0 * r1 + r2;
        if den > 0.0 {
            sigma += 0.1 * (0.5 * (r0 - r2) / den).clamp(-0.5, 0.5);
        }
    }
    let n = res[best].1.max(1);
    PsfEstimate {
        sigma_vox: sigma,
        rms_residual: (res[best].0 / n as f64).sqrt(),
        voxels_used: res[best].1,
    }
}

/// Estimates the Gaussian PSF width of `image` (module docs) given its grey-level model.
/// Needs at least 16 voxels along every axis and [`MIN_FIT_VOXELS`] usable fit voxels
/// (otherwise `None`).
///
/// Noise independence: the provisional labels are computed from the *even* voxels of a
/// checkerboard only (normalised Gaussian convolution, σ = 1 voxel) and the fit uses the *odd*
/// voxels only, so with white noise the prediction at a fitted voxel does not depend on that
/// voxel's noise (otherwise the fit chases the noise and the width comes out too small).
/// Voxels within 4 voxels of a provisional bubble voxel are left out of the fit: the midpoint
/// labels put a false ice layer on bubble/liquid interfaces.
pub fn estimate_psf_sigma_vox<T: crate::GreyValue>(
    image: ArrayView3<T>,
    model: &GreyModel,
) -> Option<PsfEstimate> {
    let (nz, ny, nx) = image.dim();
    if nz.min(ny).min(nx) < 16 {
        return None;
    }
    let c = |n: usize| {
        let m = n.min(PSF_CROP_VOX);
        let a = (n - m) / 2;
        a..a + m
    };
    let crop = image.slice(s![c(nz), c(ny), c(nx)]);
    let f = Array3::from_shape_vec(
        crop.dim(),
        crop.iter().map(|v| v.to_f32()).collect::<Vec<f32>>(),
    )
    .expect("shape");
    let even = |k: usize, j: usize, i: usize| (k + j + i).is_multiple_of(2);
    let means: Vec<f64> = model.classes.iter().map(|c| c.mean).collect();
    let bubble_level = model.class(ClassRole::AirBubble).map(|b| b.mean as f32);
    let (cz, cy, cx) = f.dim();
    let margin = ((3.0 * MAX_PSF_SIGMA_VOX).ceil() as usize).min(cz.min(cy).min(cx) / 4);
    // Sharpness pre-check: an image that its own midpoint labels explain to within
    // SHARP_RMS_FRACTION of the class contrast (no blur, little noise) has no PSF to remove.
    let contrast = means.last().unwrap_or(&0.0) - means.first().unwrap_or(&0.0);
    let all_inside = Array3::from_shape_fn(f.dim(), |(k, j, i)| {
        k >= margin
            && j >= margin
            && i >= margin
            && k + margin < cz
            && j + margin < cy
            && i + margin < cx
    });
    let (rss0, n0) = reblur_residual(&f, &level_image(f.view(), &means), &all_inside, 0.0);
    let rms0 = (rss0 / n0.max(1) as f64).sqrt();
    if rms0 <= SHARP_RMS_FRACTION * contrast {
        return Some(PsfEstimate {
            sigma_vox: 0.0,
            rms_residual: rms0,
            voxels_used: n0,
        });
    }
    let mut best: Option<PsfEstimate> = None;
    for label_sigma in LABEL_SMOOTHING_SIGMAS_VOX {
        let mut num =
            Array3::from_shape_fn(
                f.dim(),
                |(k, j, i)| {
                    if even(k, j, i) {
                        f[[k, j, i]]
                    } else {
                        0.0
                    }
                },
            );
        let mut den = Array3::from_shape_fn(f.dim(), |(k, j, i)| even(k, j, i) as u8 as f32);
        gaussian_filter_in_place(&mut num, label_sigma);
        gaussian_filter_in_place(&mut den, label_sigma);
        Zip::from(&mut num).and(&den).par_for_each(|a, &d| *a /= d);
        let levels = level_image(num.view(), &means);
        drop((num, den));
        // Fit mask: odd voxels, inside the margin, away from provisional bubbles.
        let near_bubble = bubble_level.map(|b| {
            let not_bubble = levels.mapv(|l| l != b);
            edt(not_bubble.view(), [1.0; 3], Outside::Foreground).mapv(|d| d <= 4.0)
        });
        let use_voxel = Array3::from_shape_fn(f.dim(), |(k, j, i)| {
            let inside = k >= margin
                && j >= margin
                && i >= margin
                && k + margin < cz
                && j + margin < cy
                && i + margin < cx;
            inside && !even(k, j, i) && near_bubble.as_ref().is_none_or(|m| !m[[k, j, i]])
        });
        let e = fit_sigma(&f, &levels, &use_voxel);
        if e.voxels_used < MIN_FIT_VOXELS {
            continue;
        }
        if best
            .as_ref()
            .is_none_or(|b| e.rms_residual < b.rms_residual)
        {
            best = Some(e);
        }
    }
    best
}

/// Truncated Van Cittert deconvolution (module docs): `iterations` steps with a Gaussian PSF of
/// `sigma_vox` [voxels]. Returns a new f32 array (one more f32 array is held while iterating).
pub fn van_cittert<T: crate::GreyValue>(
    f: ArrayView3<T>,
    sigma_vox: f64,
    iterations: u32,
) -> Array3<f32> {
    let mut u = Array3::from_shape_vec(f.dim(), f.iter().map(|v| v.to_f32()).collect::<Vec<f32>>())
        .expect("shape");
    if sigma_vox <= 0.0 || iterations == 0 {
        return u;
    }
    let mut hu = Array3::<f32>::zeros(f.dim());
    for _ in 0..iterations {
        hu.assign(&u);
        gaussian_filter_in_place(&mut hu, sigma_vox);
        Zip::from(&mut u)
            .and(f)
            .and(&hu)
            .par_for_each(|u, &f, &h| *u += f.to_f32() - h);
    }
    u
}

/// Noise gain (root of the sum of squared coefficients) of the linear filter "Van Cittert with
/// `iterations` steps of σ = `psf_sigma_vox`, then a Gaussian of `smoothing_sigma_vox`",
/// computed by filtering a unit impulse: white noise of standard deviation `s` comes out with
/// standard deviation `s × gain`.
pub fn noise_gain(psf_sigma_vox: f64, iterations: u32, smoothing_sigma_vox: f64) -> f64 {
    let r = (3.0 * psf_sigma_vox.max(0.0)).ceil() as usize * (iterations as usize)
        + (3.0 * smoothing_sigma_vox.max(0.0)).ceil() as usize
        + 2;
    let n = 2 * r + 1;
    let mut delta = Array3::<f32>::zeros((n, n, n));
    delta[[r, r, r]] = 1.0;
    let mut u = van_cittert(delta.view(), psf_sigma_vox, iterations);
    gaussian_filter_in_place(&mut u, smoothing_sigma_vox);
    u.iter()
        .map(|&v| (v as f64) * (v as f64))
        .sum::<f64>()
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn van_cittert_brings_a_blurred_slab_back_towards_the_step() {
        // A slab (thickness 6 voxels) of level 1 in 0, blurred by σ = 1: two iterations must
        // reduce the L2 distance to the sharp slab by more than 25 % (measured 29 %), more
        // iterations further, and keep the sign of (value − ½) right on every voxel.
        let sharp =
            Array3::from_shape_fn((4, 4, 32), |(_, _, i)| (13..19).contains(&i) as u8 as f32);
        let mut blurred = sharp.clone();
        gaussian_filter_in_place(&mut blurred, 1.0);
        let u = van_cittert(blurred.view(), 1.0, 2);
        let d = |a: &Array3<f32>| -> f64 {
            a.iter()
                .zip(sharp.iter())
                .map(|(x, y)| ((x - y) as f64).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        assert!(d(&u) < 0.75 * d(&blurred), "{} vs {}", d(&u), d(&blurred));
        let u6 = van_cittert(blurred.view(), 1.0, 6);
        assert!(d(&u6) < d(&u), "{} vs {}", d(&u6), d(&u));
        for (x, y) in u.iter().zip(sharp.iter()) {
            assert_eq!(*x > 0.5, *y > 0.5);
        }
        // No PSF or no iteration: the image unchanged.
        assert_eq!(van_cittert(blurred.view(), 0.0, 2), blurred);
        assert_eq!(van_cittert(blurred.view(), 1.0, 0), blurred);
    }

    #[test]
    fn noise_gain_of_a_gaussian_is_the_root_of_its_squared_weights() {
        for sigma in [0.7, 1.3] {
            let k = crate::filter::kernel(sigma);
            let s2: f64 = k.iter().map(|&w| (w as f64).powi(2)).sum();
            let g = noise_gain(0.0, 0, sigma);
            assert!((g - s2.powf(1.5)).abs() < 1e-6, "{g} vs {}", s2.powf(1.5));
        }
        assert!((noise_gain(1.0, 0, 0.0) - 1.0).abs() < 1e-9);
        // Deconvolution amplifies the noise, smoothing reduces it.
        assert!(noise_gain(1.0, 2, 0.0) > 2.0);
        assert!(noise_gain(1.0, 2, 1.0) < noise_gain(1.0, 2, 0.5));
        for ds in [0.0, 0.5, 0.7, 0.85, 1.0, 1.2, 1.4] {
            eprintln!(
                "gain VC2 σ1 ds {ds}: {:.4}; VC0 ds {ds}: {:.4}",
                noise_gain(1.0, 2, ds),
                noise_gain(0.0, 0, ds)
            );
        }
    }
}
