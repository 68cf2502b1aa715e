//! Experiment (not part of the library): the PSF width from the image's autocovariance at small
//! lags (a Porod-law fit), against the library's re-blur estimate and the generator's PSF.
//!
//! ```text
//! cargo run --release -p snowpen-lab --example diag_psf_cov -- [--size 96] [--snr 2,4,8] [--presets rg,df,fc] [--psf 0.6,1,1.5] [--max-lag 4]
//! ```
//! For a piecewise-constant image with smooth interfaces the autocovariance is linear at small
//! lags (Debye/Porod: `C_L(r) ≈ C₀ − (S_v Δ²/4)|r|` per interface, its quadratic term vanishing).
//! Blurring by a Gaussian PSF of σ convolves C with a Gaussian of variance `s² = 2σ²` per axis,
//! so `C_f(r) = A − B·g_s(r)` with `g_s(r) = E|r·e + X|`, X ~ N(0, s² I₃), in closed form
//! `g_s(r) = s[√(2/π) e^{−ρ²/2} + (ρ + 1/ρ) erf(ρ/√2)]`, ρ = r/s. White noise adds only at
//! lag 0, which is not used: the fit sees the noise as scatter, not as bias. The lags 1 ≤ |r| ≤
//! `--max-lag` (all offsets, averaged per |r|²) give (A, B) by least squares for each trial σ on
//! a grid (0–3 voxels, step 0.01); the smallest residual wins.

use ndarray::Array3;
use rayon::prelude::*;
use snowpen_core::NoProgress;
use snowpen_segment::{data_term, SegmentParams};
use snowpen_synth::{generate, SynthParams};

use snowpen_lab::segment::{arg, numbers, preset_named};

/// Abramowitz–Stegun 7.1.26 erf (|error| < 1.5e-7).
fn erf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let y = 1.0
        - (((((1.061_405_429 * t - 1.453_152_027) * t) + 1.421_413_741) * t - 0.284_496_736) * t
            + 0.254_829_592)
            * t
            * (-x * x).exp();
    if x >= 0.0 {
        y
    } else {
        -y
    }
}

/// `E|r·e + X|`, X ~ N(0, s² I₃).
fn mean_distance(r: f64, s: f64) -> f64 {
    if s <= 1e-9 {
        return r;
    }
    let rho = r / s;
    if rho < 1e-6 {
        return 2.0 * s * (2.0 / std::f64::consts::PI).sqrt();
    }
    s * ((2.0 / std::f64::consts::PI).sqrt() * (-0.5 * rho * rho).exp()
        + (rho + 1.0 / rho) * erf(rho / std::f64::consts::SQRT_2))
}

/// Autocovariance of `f` averaged over the offsets of each |r|² in 1..=max_lag², as
/// (|r|, covariance, number of offsets).
fn radial_autocovariance(f: &Array3<f32>, max_lag: i64) -> Vec<(f64, f64, usize)> {
    let (nz, ny, nx) = f.dim();
    let mean = f.iter().map(|&v| v as f64).sum::<f64>() / f.len() as f64;
    let g = f.mapv(|v| v as f64 - mean);
    let mut offsets = Vec::new();
    for dz in 0..=max_lag {
        for dy in -max_lag..=max_lag {
            for dx in -max_lag..=max_lag {
                // Half space: one of each ±o pair.
                let first = (dz, dy, dx) > (0, 0, 0);
                let r2 = dz * dz + dy * dy + dx * dx;
                if first && r2 <= max_lag * max_lag {
                    offsets.push((dz, dy, dx, r2));
                }
            }
        }
    }
    let cov: Vec<(i64, f64)> = offsets
        .par_iter()
        .map(|&(dz, dy, dx, r2)| {
            let (mut sum, mut n) = (0.0, 0u64);
            for k in 0..nz as i64 - dz {
                for j in 0.max(-dy)..(ny as i64).min(ny as i64 - dy) {
                    for i in 0.max(-dx)..(nx as i64).min(nx as i64 - dx) {
                        let a = g[[k as usize, j as usize, i as usize]];
                        let b = g[[(k + dz) as usize, (j + dy) as usize, (i + dx) as usize]];
                        sum += a * b;
                        n += 1;
                    }
                }
            }
            (r2, sum / n as f64)
        })
        .collect();
    let mut shells: Vec<(f64, f64, usize)> = Vec::new();
    for r2 in 1..=max_lag * max_lag {
        let v: Vec<f64> = cov.iter().filter(|c| c.0 == r2).map(|c| c.1).collect();
        if !v.is_empty() {
            shells.push((
                (r2 as f64).sqrt(),
                v.iter().sum::<f64>() / v.len() as f64,
                v.len(),
            ));
        }
    }
    shells
}

/// The σ [voxels] whose model `A − B·g_{√2σ}(r)` fits the shells best (weighted by offsets).
fn fit_sigma(shells: &[(f64, f64, usize)]) -> (f64, f64) {
    let residual = |sigma: f64| {
        let s = std::f64::consts::SQRT_2 * sigma;
        // Weighted least squares for (A, B) with model A − B·x, x = g_s(r).
        let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for &(r, c, n) in shells {
            let (w, x) = (n as f64, mean_distance(r, s));
            sw += w;
            sx += w * x;
            sy += w * c;
            sxx += w * x * x;
            sxy += w * x * c;
        }
        let slope = (sw * sxy - sx * sy) / (sw * sxx - sx * sx);
        let icpt = (sy - slope * sx) / sw;
        shells
            .iter()
            .map(|&(r, c, n)| n as f64 * (c - icpt - slope * mean_distance(r, s)).powi(2))
            .sum::<f64>()
    };
    best_on_grid(0.01, residual)
}

/// The σ on the grid 0, `step`, …, 3 voxels with the smallest `residual`, and that residual.
fn best_on_grid(step: f64, residual: impl Fn(f64) -> f64) -> (f64, f64) {
    (0..=(3.0 / step).round() as usize)
        .map(|k| {
            let s = k as f64 * step;
            (s, residual(s))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("non-empty grid")
}

/// `E[h(|r·e + X|)]`, X ~ N(0, s² I₃), by quadrature over the density of |r·e + X|
/// `f(t) = t/(r s √(2π)) · [e^{−(t−r)²/2s²} − e^{−(t+r)²/2s²}]` (r > 0).
fn blurred_radial(h: impl Fn(f64) -> f64, r: f64, s: f64) -> f64 {
    if s <= 1e-9 {
        return h(r);
    }
    let hi = r + 8.0 * s;
    let steps = 800;
    let dt = hi / steps as f64;
    let norm = 1.0 / (r * s * (2.0 * std::f64::consts::PI).sqrt());
    (0..steps)
        .map(|k| {
            let t = (k as f64 + 0.5) * dt;
            let d =
                (-(t - r).powi(2) / (2.0 * s * s)).exp() - (-(t + r).powi(2) / (2.0 * s * s)).exp();
            h(t) * t * norm * d * dt
        })
        .sum()
}

/// The σ [voxels] whose model `A − B·⟨|v|⟩ + D·⟨|v|³⟩` (blurred Porod expansion with its
/// curvature term) fits the shells best (weighted by offsets); least squares for (A, B, D).
fn fit_sigma_cubic(shells: &[(f64, f64, usize)]) -> f64 {
    let residual = |sigma: f64| {
        let s = std::f64::consts::SQRT_2 * sigma;
        let rows: Vec<([f64; 3], f64, f64)> = shells
            .iter()
            .map(|&(r, c, n)| {
                (
                    [
                        1.0,
                        blurred_radial(|t| t, r, s),
                        blurred_radial(|t| t * t * t, r, s),
                    ],
                    c,
                    n as f64,
                )
            })
            .collect();
        let mut ata = nalgebra::Matrix3::<f64>::zeros();
        let mut aty = nalgebra::Vector3::<f64>::zeros();
        for (x, y, w) in &rows {
            let xv = nalgebra::Vector3::from_column_slice(x);
            ata += *w * xv * xv.transpose();
            aty += *w * *y * xv;
        }
        let Some(coef) = ata.lu().solve(&aty) else {
            return f64::INFINITY;
        };
        rows.iter()
            .map(|(x, y, w)| w * (y - coef[0] * x[0] - coef[1] * x[1] - coef[2] * x[2]).powi(2))
            .sum::<f64>()
    };
    best_on_grid(0.02, residual).0
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = arg(&args, "--size").map_or(96, |s| s.parse().expect("--size"));
    let snrs = numbers(&arg(&args, "--snr").unwrap_or("2,4,8".into()));
    let psfs = numbers(&arg(&args, "--psf").unwrap_or("0.6,1,1.5".into()));
    let max_lag: i64 = arg(&args, "--max-lag").map_or(4, |s| s.parse().expect("--max-lag"));
    let presets = arg(&args, "--presets").unwrap_or("rg,df,fc".into());
    println!("| preset | true PSF σ | SNR | re-blur estimate (library) | covariance fit, lags ≤ {max_lag} | with the cubic term |");
    println!("|---|---|---|---|---|---|");
    for p in presets.split(',') {
        for &psf in &psfs {
            for &snr in &snrs {
                let mut sp = SynthParams::preset(preset_named(p));
                sp.shape_zyx_vox = [n; 3];
                sp.ct.snr = Some(snr);
                sp.ct.psf_sigma_vox = psf;
                sp.seed = 1;
                let smp = generate(&sp.check().unwrap(), &NoProgress).unwrap();
                let dt = data_term(
                    &smp.ct.grey,
                    &SegmentParams::default().check().unwrap(),
                    &NoProgress,
                )
                .unwrap();
                let f = smp.ct.grey.data.mapv(|v| v as f32);
                let shells = radial_autocovariance(&f, max_lag);
                let (sigma, _) = fit_sigma(&shells);
                let sigma3 = fit_sigma_cubic(&shells);
                println!(
                    "| {p} | {psf} | {snr} | {:.3} | {sigma:.3} | {sigma3:.3} |",
                    dt.psf.estimated_sigma_vox.unwrap_or(f64::NAN)
                );
            }
        }
    }
}
