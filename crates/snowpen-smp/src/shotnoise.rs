//! Poisson shot-noise estimates of the SMP signal (Löwe & van Herwijnen 2012), windowed as
//! snowmicropyn does, with the linear detrending of Proksch et al. 2015.
//!
//! Model: the force is a superposition of elastic-brittle ruptures at a Poisson point process of
//! intensity λ [mm⁻¹]; each loads linearly over a deflection δ [mm] up to a rupture force f₀ [N].
//! Per window of n samples with spacing Δz = median(diff(z)) over the whole profile:
//! - k₁ = mean(F), k₂ = population variance of F;
//! - F′ = linear least-squares detrend of F − k₁ (fit against the sample index);
//! - C₀ = Σ F′ᵢ², C₁ = Σ F′ᵢ F′ᵢ₊₁ (lags 0 and 1 of the unnormalised autocorrelation);
//! - δ = −(3/2) C₀/(C₁ − C₀) Δz, λ = (4/3) k₁²/(k₂ δ), f₀ = (3/2) k₂/k₁, L = (A/λ)^{1/3},
//!   A = cone projected area (19.635 mm² for the 5 mm SMP cone).
//!
//! Windows (snowmicropyn `windowing.chunkup`): the centre starts at the first distance and
//! advances by `window·(1 − overlap/100)` (accumulated by repeated addition) while it is below
//! the last distance; a window holds the samples with `centre − w/2 ≤ z < centre + w/2`.

use crate::error::{Result, SmpError};
use serde::{Deserialize, Serialize};

/// Projected area of the 5 mm SMP cone [mm²] = π (2.5 mm)².
pub const SMP_CONE_AREA_MM2: f64 = 2.5 * 2.5 * std::f64::consts::PI;

/// Windowing and model parameters of the shot-noise analysis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ShotNoiseParams {
    /// Window length [mm]. Default 2.5 (Proksch 2015).
    pub window_mm: f64,
    /// Window overlap [%], in (0, 100). Default 50.
    pub overlap_percent: f64,
    /// Projected cone area A [mm²] in L = (A/λ)^{1/3}. Default [`SMP_CONE_AREA_MM2`].
    pub cone_area_mm2: f64,
}

impl Default for ShotNoiseParams {
    fn default() -> Self {
        ShotNoiseParams {
            window_mm: 2.5,
            overlap_percent: 50.0,
            cone_area_mm2: SMP_CONE_AREA_MM2,
        }
    }
}

/// Checked [`ShotNoiseParams`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidShotNoiseParams(ShotNoiseParams);

impl ValidShotNoiseParams {
    /// The checked parameters.
    pub fn get(&self) -> &ShotNoiseParams {
        &self.0
    }
}

impl ShotNoiseParams {
    /// Checks ranges. Overlap 100 % is refused (the window would never advance).
    pub fn check(&self) -> Result<ValidShotNoiseParams> {
        if !(self.window_mm.is_finite() && self.window_mm > 0.0) {
            return Err(SmpError::BadParam {
                field: "window_mm",
                message: format!("must be finite and > 0, got {}", self.window_mm),
            });
        }
        if !(self.overlap_percent > 0.0 && self.overlap_percent < 100.0) {
            return Err(SmpError::BadParam {
                field: "overlap_percent",
                message: format!("must lie in (0, 100), got {}", self.overlap_percent),
            });
        }
        if !(self.cone_area_mm2.is_finite() && self.cone_area_mm2 > 0.0) {
            return Err(SmpError::BadParam {
                field: "cone_area_mm2",
                message: format!("must be finite and > 0, got {}", self.cone_area_mm2),
            });
        }
        Ok(ValidShotNoiseParams(*self))
    }
}

/// Shot-noise estimates of one window; the estimate fields are `None` when the window has
/// fewer than 3 samples or the formula gives a non-finite value (e.g. a constant signal).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShotNoiseWindow {
    /// Window centre [mm].
    pub distance_mm: f64,
    /// Number of samples in the window.
    pub sample_count: usize,
    /// Median force in the window [N] (`None` if the window is empty).
    pub force_median_n: Option<f64>,
    /// Intensity λ of the rupture process [mm⁻¹].
    pub lambda_per_mm: Option<f64>,
    /// Mean rupture force f₀ [N].
    pub f0_n: Option<f64>,
    /// Deflection at rupture δ [mm].
    pub delta_mm: Option<f64>,
    /// Element size L [mm].
    pub element_size_mm: Option<f64>,
}

/// Most shot-noise windows one analysis may produce; more means a window far too small for the
/// recorded length (or a damaged distance column), and is refused before anything is allocated.
pub const MAX_SHOT_NOISE_WINDOWS: usize = 10_000_000;

/// The window centres and sample ranges `(centre_mm, first_index, end_index)` of a sorted
/// distance series: centres `first + k · step` (step = window × (1 − overlap)) for every k with
/// a centre before the last distance.
///
/// The number of windows is computed up front and the loop runs over that integer count, so
/// no input can make it spin: a count above [`MAX_SHOT_NOISE_WINDOWS`], or a step too small to
/// move the centre at the magnitude of the distances, is an error.
pub fn windows(
    distance_mm: &[f64],
    window_mm: f64,
    overlap_percent: f64,
) -> Result<Vec<(f64, usize, usize)>> {
    let (Some(&first), Some(&last)) = (distance_mm.first(), distance_mm.last()) else {
        return Ok(Vec::new());
    };
    let step = window_mm - window_mm * overlap_percent / 100.0;
    let bad = |message: String| SmpError::BadSignal {
        what: "shot-noise windows".into(),
        message,
    };
    if !(first.is_finite() && last.is_finite() && step.is_finite() && step > 0.0) {
        return Err(bad(format!(
            "distances {first}..{last} mm with a step of {step} mm: need finite distances \
             and a positive step"
        )));
    }
    if first + step == first || last + step == last {
        return Err(bad(format!(
            "a window step of {step} mm does not move a centre at {} mm (distances too large \
             for the window)",
            first.abs().max(last.abs())
        )));
    }
    let centre = |k: usize| first + k as f64 * step;
    // Estimate, then fix the count so that exactly the centres `< last` are kept.
    let estimate = ((last - first) / step).ceil();
    if estimate.is_nan() || estimate > MAX_SHOT_NOISE_WINDOWS as f64 {
        return Err(bad(format!(
            "{estimate} windows of {window_mm} mm (step {step} mm) over {first}..{last} mm; \
             at most {MAX_SHOT_NOISE_WINDOWS} are allowed"
        )));
    }
    let mut count = estimate.max(0.0) as usize;
    while count > 0 && centre(count - 1) >= last {
        count -= 1;
    }
    while count < MAX_SHOT_NOISE_WINDOWS && centre(count) < last {
        count += 1;
    }
    Ok((0..count)
        .map(|k| {
            let c = centre(k);
            let i0 = distance_mm.partition_point(|&d| d < c - window_mm / 2.0);
            let i1 = distance_mm.partition_point(|&d| d < c + window_mm / 2.0);
            (c, i0, i1)
        })
        .collect())
}

// The workspace's median (`None` for an empty slice), re-exported where the shot-noise code and
// its users have always found it.
pub use snowpen_core::median;

/// Shot-noise estimates `(λ [mm⁻¹], f₀ [N], δ [mm], L [mm])` of one window of forces with sample
/// spacing `spacing_mm`; `None` entries where the estimate is undefined (see
/// [`ShotNoiseWindow`]).
pub fn estimate_window(spacing_mm: f64, forces_n: &[f64], cone_area_mm2: f64) -> [Option<f64>; 4] {
    let n = forces_n.len();
    if n < 3 {
        return [None; 4];
    }
    let nf = n as f64;
    let k1 = forces_n.iter().sum::<f64>() / nf;
    let k2 = forces_n.iter().map(|f| (f - k1) * (f - k1)).sum::<f64>() / nf;
    // Linear least-squares detrend of (F - k1) against the index.
    let centred: Vec<f64> = forces_n.iter().map(|f| f - k1).collect();
    let imean = (nf - 1.0) / 2.0;
    let ymean = centred.iter().sum::<f64>() / nf;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (i, y) in centred.iter().enumerate() {
        let dx = i as f64 - imean;
        sxy += dx * (y - ymean);
        sxx += dx * dx;
    }
    let slope = sxy / sxx;
    let detrended: Vec<f64> = centred
        .iter()
        .enumerate()
        .map(|(i, y)| y - (ymean + slope * (i as f64 - imean)))
        .collect();
    let c0: f64 = detrended.iter().map(|x| x * x).sum();
    let c1: f64 = detrended.windows(2).map(|w| w[0] * w[1]).sum();
    let finite = |v: f64| v.is_finite().then_some(v);
    let delta = -1.5 * c0 / (c1 - c0) * spacing_mm;
    let lambda = 4.0 / 3.0 * k1 * k1 / k2 / delta;
    let f0 = 1.5 * k2 / k1;
    let l = (cone_area_mm2 / lambda).powf(1.0 / 3.0);
    [finite(lambda), finite(f0), finite(delta), finite(l)]
}

/// Windowed shot-noise analysis of a sorted profile. The spacing Δz is the median of the
/// distance differences over the whole profile (snowmicropyn convention).
pub fn shot_noise(
    distance_mm: &[f64],
    force_n: &[f64],
    params: &ValidShotNoiseParams,
) -> Result<Vec<ShotNoiseWindow>> {
    if distance_mm.len() != force_n.len() || distance_mm.len() < 2 {
        return Err(SmpError::BadSignal {
            what: "shot-noise input".into(),
            message: format!(
                "need ≥ 2 samples with one force per distance, got {} distances and {} forces",
                distance_mm.len(),
                force_n.len()
            ),
        });
    }
    let p = params.get();
    let diffs: Vec<f64> = distance_mm.windows(2).map(|w| w[1] - w[0]).collect();
    let spacing = median(&diffs).expect("at least one difference");
    if spacing.is_nan() || spacing <= 0.0 {
        return Err(SmpError::BadSignal {
            what: "shot-noise input".into(),
            message: format!("median sample spacing is {spacing} mm; must be > 0"),
        });
    }
    Ok(windows(distance_mm, p.window_mm, p.overlap_percent)?
        .into_iter()
        .map(|(centre, i0, i1)| {
            let f = &force_n[i0..i1];
            let [lambda_per_mm, f0_n, delta_mm, element_size_mm] =
                estimate_window(spacing, f, p.cone_area_mm2);
            ShotNoiseWindow {
                distance_mm: centre,
                sample_count: f.len(),
                force_median_n: median(f),
                lambda_per_mm,
                f0_n,
                delta_mm,
                element_size_mm,
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic LCG in [0, 1) (no external RNG needed for this test).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// Simulates the shot-noise model itself (ramps of height f0 over δ at Poisson positions)
    /// and checks the estimator recovers λ, f0 and δ (science.md §6.2 derivation).
    #[test]
    fn recovers_parameters_of_a_simulated_shot_noise_signal() {
        let (lambda, f0, delta, dz) = (20.0, 0.05, 0.1, 0.001);
        let n = 400_000usize; // 400 mm
        let mut force = vec![0.0; n];
        let mut rng = Lcg(7);
        let mut z = 0.0;
        loop {
            z += -(1.0 - rng.next()).ln() / lambda;
            if z >= n as f64 * dz {
                break;
            }
            // The element's force rises linearly from 0 at z to f0 at z + δ, then drops.
            let i0 = (z / dz).ceil() as usize;
            let i1 = (((z + delta) / dz).ceil() as usize).min(n);
            for (i, f) in force.iter_mut().enumerate().take(i1).skip(i0) {
                *f += f0 * (i as f64 * dz - z) / delta;
            }
        }
        let d: Vec<f64> = (0..n).map(|i| i as f64 * dz).collect();
        let p = ShotNoiseParams {
            window_mm: 400.0,
            overlap_percent: 50.0,
            cone_area_mm2: SMP_CONE_AREA_MM2,
        }
        .check()
        .unwrap();
        // One window centred at 200 mm covers the whole signal.
        let w = estimate_window(dz, &force, SMP_CONE_AREA_MM2);
        let (l, f, dl) = (w[0].unwrap(), w[1].unwrap(), w[2].unwrap());
        assert!((l - lambda).abs() / lambda < 0.05, "lambda {l}");
        assert!((f - f0).abs() / f0 < 0.05, "f0 {f}");
        assert!((dl - delta).abs() / delta < 0.05, "delta {dl}");
        let all = shot_noise(&d, &force, &p).unwrap();
        assert_eq!(all.len(), 2); // centres 0 and 200 mm
    }

    #[test]
    fn windows_follow_snowmicropyn_rules() {
        let d: Vec<f64> = (0..11).map(|i| i as f64 * 0.5).collect(); // 0..5 mm
        let w = windows(&d, 2.0, 50.0).unwrap();
        let centres: Vec<f64> = w.iter().map(|x| x.0).collect();
        assert_eq!(centres, vec![0.0, 1.0, 2.0, 3.0, 4.0]);
        // centre 0: [-1, 1) → samples 0, 0.5; centre 2: [1, 3) → 1, 1.5, 2, 2.5.
        assert_eq!((w[0].1, w[0].2), (0, 2));
        assert_eq!((w[2].1, w[2].2), (2, 6));
    }

    #[test]
    fn constant_signal_gives_none_not_nan_and_bad_params_are_refused() {
        let d: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
        let f = vec![1.0; 100];
        let p = ShotNoiseParams::default().check().unwrap();
        let w = shot_noise(&d, &f, &p).unwrap();
        assert!(w
            .iter()
            .all(|w| w.lambda_per_mm.is_none() && w.force_median_n == Some(1.0)));
        for bad in [
            ShotNoiseParams {
                overlap_percent: 100.0,
                ..Default::default()
            },
            ShotNoiseParams {
                overlap_percent: 0.0,
                ..Default::default()
            },
            ShotNoiseParams {
                window_mm: -1.0,
                ..Default::default()
            },
            ShotNoiseParams {
                cone_area_mm2: f64::NAN,
                ..Default::default()
            },
        ] {
            assert!(bad.check().is_err());
        }
    }
}
