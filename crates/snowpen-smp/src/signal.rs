//! Signal utilities for force–depth curves: moving average, binning to the SMP spacing,
//! summary statistics and plot decimation.

use crate::error::{Result, SmpError};
use serde::{Deserialize, Serialize};

/// Sample spacing of the SMP [mm] (0.004134 mm in the real files).
pub const SMP_SPACING_MM: f64 = 0.004134;

/// Centred moving average over `window` samples (odd or even; the window around sample i spans
/// `i − ⌊(w−1)/2⌋ ..= i + ⌊w/2⌋`), truncated at the ends (fewer samples averaged there).
/// Prefix sums in f64 make it O(n). `window = 0` or `1` returns a copy.
pub fn moving_average(values: &[f64], window: usize) -> Vec<f64> {
    let n = values.len();
    if window <= 1 || n == 0 {
        return values.to_vec();
    }
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0.0);
    let mut acc = 0.0;
    for v in values {
        acc += v;
        prefix.push(acc);
    }
    let before = (window - 1) / 2;
    let after = window / 2;
    (0..n)
        .map(|i| {
            let a = i.saturating_sub(before);
            let b = (i + after + 1).min(n);
            (prefix[b] - prefix[a]) / (b - a) as f64
        })
        .collect()
}

/// Fewest windows a plotted moving average fits into the curve: a wider window smears the curve
/// into a near-flat line (a 1 mm average over a 0.3 mm curve).
pub const PLOT_AVERAGE_MIN_WINDOWS: usize = 5;
/// Fewest samples a plotted moving average averages; below that it is the raw curve.
pub const PLOT_AVERAGE_MIN_SAMPLES: usize = 3;

/// The moving average a plot draws over a curve of a given length (see [`plot_average_window`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AverageWindow {
    /// Average over `samples`; `requested` is the asked-for window when it was narrowed to fit
    /// the curve (`None`: as asked).
    Samples {
        /// Window used [samples].
        samples: usize,
        /// Window asked for, when it did not fit [samples].
        requested: Option<usize>,
    },
    /// No moving average is drawn; the text says why.
    Omitted(String),
}

/// The window of the moving average a plot of `n_samples` draws when `requested` samples are
/// asked for: as asked when it fits [`PLOT_AVERAGE_MIN_WINDOWS`] times into the curve, else
/// narrowed to `n_samples / PLOT_AVERAGE_MIN_WINDOWS`, or omitted (with the reason) when that is
/// fewer than [`PLOT_AVERAGE_MIN_SAMPLES`] or `requested` ≤ 1 (no average asked for).
pub fn plot_average_window(requested: usize, n_samples: usize) -> AverageWindow {
    if requested <= 1 {
        return AverageWindow::Omitted(format!(
            "no moving average: a window of {requested} sample(s) was asked for"
        ));
    }
    let widest = n_samples / PLOT_AVERAGE_MIN_WINDOWS;
    if requested <= widest {
        AverageWindow::Samples {
            samples: requested,
            requested: None,
        }
    } else if widest >= PLOT_AVERAGE_MIN_SAMPLES {
        AverageWindow::Samples {
            samples: widest,
            requested: Some(requested),
        }
    } else {
        AverageWindow::Omitted(format!(
            "no moving average: {n_samples} samples are too few (a {PLOT_AVERAGE_MIN_SAMPLES}-sample \
             window {PLOT_AVERAGE_MIN_WINDOWS} times over the curve needs {})",
            PLOT_AVERAGE_MIN_SAMPLES * PLOT_AVERAGE_MIN_WINDOWS
        ))
    }
}

/// A force curve binned to a regular spacing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BinnedCurve {
    /// Bin start [mm]: bin k covers `[k·s, (k+1)·s)` and is reported at `k·s`, like an SMP
    /// sample index × spacing.
    pub distance_mm: Vec<f64>,
    /// Mean force of the raw samples in the bin [N].
    pub force_n: Vec<f64>,
    /// Number of raw samples averaged in each bin.
    pub count: Vec<u32>,
    /// Bins between the first and last sample that held no raw sample (left out of the curve).
    pub empty_bins: usize,
}

/// Most bins [`bin_to_spacing`] makes; a depth range needing more is refused before allocating.
pub const MAX_BINS: usize = 10_000_000;

/// Bins `(depth_mm, force_n)` samples (depth ≥ 0, any order) into bins of `spacing_mm`, averaging
/// the force in each bin. Samples at negative depth (before contact) are ignored.
pub fn bin_to_spacing(depth_mm: &[f64], force_n: &[f64], spacing_mm: f64) -> Result<BinnedCurve> {
    if !(spacing_mm.is_finite() && spacing_mm > 0.0) {
        return Err(SmpError::BadParam {
            field: "spacing_mm",
            message: format!("must be finite and > 0, got {spacing_mm}"),
        });
    }
    if depth_mm.len() != force_n.len() {
        return Err(SmpError::BadSignal {
            what: "binning".into(),
            message: format!("{} depths but {} forces", depth_mm.len(), force_n.len()),
        });
    }
    let mut sums: Vec<f64> = Vec::new();
    let mut counts: Vec<u32> = Vec::new();
    for (&d, &f) in depth_mm.iter().zip(force_n) {
        if !(d.is_finite() && f.is_finite()) {
            return Err(SmpError::BadSignal {
                what: "binning".into(),
                message: format!("non-finite sample (depth {d} mm, force {f} N)"),
            });
        }
        if d < 0.0 {
            continue;
        }
        let k = (d / spacing_mm).floor();
        if k.is_nan() || k >= MAX_BINS as f64 {
            return Err(SmpError::BadSignal {
                what: "binning".into(),
                message: format!(
                    "depth {d} mm at a spacing of {spacing_mm} mm needs bin {k}; at most \
                     {MAX_BINS} bins are allowed"
                ),
            });
        }
        let k = k as usize;
        if k >= sums.len() {
            sums.resize(k + 1, 0.0);
            counts.resize(k + 1, 0);
        }
        sums[k] += f;
        counts[k] += 1;
    }
    let mut out = BinnedCurve {
        distance_mm: Vec::new(),
        force_n: Vec::new(),
        count: Vec::new(),
        empty_bins: 0,
    };
    let first = counts.iter().position(|&c| c > 0).unwrap_or(counts.len());
    for (k, (&s, &c)) in sums.iter().zip(&counts).enumerate().skip(first) {
        if c == 0 {
            out.empty_bins += 1;
            continue;
        }
        out.distance_mm.push(k as f64 * spacing_mm);
        out.force_n.push(s / c as f64);
        out.count.push(c);
    }
    Ok(out)
}

/// Summary statistics of a force series.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ForceStats {
    /// Number of samples.
    pub count: usize,
    /// Mean force [N].
    pub mean_n: f64,
    /// Population standard deviation [N].
    pub std_n: f64,
    /// Largest force [N].
    pub peak_n: f64,
}

/// Mean, standard deviation and peak (two-pass, fixed order); `None` for an empty series.
pub fn force_stats(force_n: &[f64]) -> Option<ForceStats> {
    if force_n.is_empty() {
        return None;
    }
    let n = force_n.len() as f64;
    let mean = force_n.iter().sum::<f64>() / n;
    let var = force_n.iter().map(|f| (f - mean) * (f - mean)).sum::<f64>() / n;
    Some(ForceStats {
        count: force_n.len(),
        mean_n: mean,
        std_n: var.sqrt(),
        peak_n: force_n.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    })
}

/// Correlation length [mm] of the fluctuations of an evenly spaced force series: the lag at
/// which the autocorrelation of the series, after removing its least-squares straight line,
/// first falls below 1/e (linear interpolation between lags; the autocovariance at lag k is the
/// sum over the n − k overlapping pairs divided by the lag-0 sum). `None` with fewer than 8
/// samples, no fluctuation left after the line, a spacing that is not positive, or no crossing
/// within half the series.
pub fn correlation_length_mm(force_n: &[f64], spacing_mm: f64) -> Option<f64> {
    let n = force_n.len();
    if n < 8 || !(spacing_mm > 0.0 && spacing_mm.is_finite()) {
        return None;
    }
    let x_mean = (n as f64 - 1.0) / 2.0;
    let y_mean = force_n.iter().sum::<f64>() / n as f64;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (i, y) in force_n.iter().enumerate() {
        let dx = i as f64 - x_mean;
        sxy += dx * (y - y_mean);
        sxx += dx * dx;
    }
    let slope = sxy / sxx;
    let resid: Vec<f64> = force_n
        .iter()
        .enumerate()
        .map(|(i, y)| y - y_mean - slope * (i as f64 - x_mean))
        .collect();
    let c0: f64 = resid.iter().map(|r| r * r).sum();
    // Residuals of a straight line are round-off: no fluctuation.
    let spread: f64 = force_n.iter().map(|y| (y - y_mean) * (y - y_mean)).sum();
    if !(c0 > 1e-20 * spread && c0.is_finite()) {
        return None;
    }
    let level = (-1.0f64).exp();
    let mut before = 1.0;
    for lag in 1..n / 2 {
        let c = resid[..n - lag]
            .iter()
            .zip(&resid[lag..])
            .map(|(a, b)| a * b)
            .sum::<f64>()
            / c0;
        if c < level {
            let frac = (before - level) / (before - c);
            return Some((lag as f64 - 1.0 + frac) * spacing_mm);
        }
        before = c;
    }
    None
}

/// Reduces a long series for plotting to at most `2·buckets` points, keeping each bucket's
/// minimum and maximum (in their original order) so spikes stay visible.
pub fn decimate_min_max(x: &[f64], y: &[f64], buckets: usize) -> Vec<(f64, f64)> {
    let n = x.len().min(y.len());
    if buckets == 0 || n <= 2 * buckets {
        return x.iter().copied().zip(y.iter().copied()).take(n).collect();
    }
    let mut out = Vec::with_capacity(2 * buckets);
    for b in 0..buckets {
        let i0 = b * n / buckets;
        let i1 = ((b + 1) * n / buckets).max(i0 + 1);
        let (mut imin, mut imax) = (i0, i0);
        for i in i0..i1 {
            if y[i] < y[imin] {
                imin = i;
            }
            if y[i] > y[imax] {
                imax = i;
            }
        }
        let (a, c) = if imin <= imax {
            (imin, imax)
        } else {
            (imax, imin)
        };
        out.push((x[a], y[a]));
        if c != a {
            out.push((x[c], y[c]));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plot_average_window_fits_the_curve_or_says_why() {
        // Fits 5 times: as asked.
        assert_eq!(
            plot_average_window(20, 100),
            AverageWindow::Samples {
                samples: 20,
                requested: None
            }
        );
        // The demo's case: 300 bins asked for over a 73-bin push → 73 / 5 = 14.
        assert_eq!(
            plot_average_window(300, 73),
            AverageWindow::Samples {
                samples: 14,
                requested: Some(300)
            }
        );
        // An average over the whole curve is never drawn.
        match plot_average_window(73, 73) {
            AverageWindow::Samples { samples, .. } => assert!(samples * 5 <= 73),
            other => panic!("{other:?}"),
        }
        // 14 samples: 14 / 5 = 2 < 3, omitted with the number needed.
        match plot_average_window(300, 14) {
            AverageWindow::Omitted(why) => {
                assert!(
                    why.contains("14 samples") && why.contains("needs 15"),
                    "{why}"
                )
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(
            plot_average_window(3, 15),
            AverageWindow::Samples {
                samples: 3,
                requested: None
            }
        );
        assert!(matches!(
            plot_average_window(0, 1000),
            AverageWindow::Omitted(_)
        ));
    }

    #[test]
    fn moving_average_matches_brute_force() {
        let v: Vec<f64> = (0..37).map(|i| ((i * 7919) % 23) as f64).collect();
        for w in [1usize, 2, 3, 4, 9, 50] {
            let m = moving_average(&v, w);
            for (i, mi) in m.iter().enumerate() {
                let (a, b) = if w <= 1 {
                    (i, i + 1)
                } else {
                    (i.saturating_sub((w - 1) / 2), (i + w / 2 + 1).min(v.len()))
                };
                let expect: f64 = v[a..b].iter().sum::<f64>() / (b - a) as f64;
                assert!((mi - expect).abs() < 1e-12, "w {w} i {i}");
            }
        }
    }

    #[test]
    fn binning_averages_per_bin_and_counts_gaps() {
        let d = [-0.1, 0.0, 0.5, 1.2, 1.9, 3.5];
        let f = [9.0, 1.0, 3.0, 10.0, 20.0, 7.0];
        let b = bin_to_spacing(&d, &f, 1.0).unwrap();
        assert_eq!(b.distance_mm, vec![0.0, 1.0, 3.0]);
        assert_eq!(b.force_n, vec![2.0, 15.0, 7.0]);
        assert_eq!(b.count, vec![2, 2, 1]);
        assert_eq!(b.empty_bins, 1);
        assert!(bin_to_spacing(&d, &f, 0.0).is_err());
        assert!(bin_to_spacing(&[f64::NAN], &[1.0], 1.0).is_err());
    }

    #[test]
    fn stats_and_decimation() {
        let s = force_stats(&[1.0, 2.0, 3.0, 6.0]).unwrap();
        assert_eq!(s.mean_n, 3.0);
        assert!((s.std_n - 3.5f64.sqrt()).abs() < 1e-15);
        assert_eq!(s.peak_n, 6.0);
        assert!(force_stats(&[]).is_none());
        let x: Vec<f64> = (0..10_000).map(|i| i as f64).collect();
        let mut y = vec![0.0; 10_000];
        y[5_123] = 42.0;
        let d = decimate_min_max(&x, &y, 100);
        assert!(d.len() <= 200);
        assert!(d.contains(&(5123.0, 42.0)));
    }

    #[test]
    fn correlation_length_of_a_cosine_and_of_white_noise() {
        // cos(2π i / P) on a long series: autocorrelation ≈ (1 − k/n) cos(2π k / P), which
        // falls below 1/e at k ≈ P·acos(1/e)/(2π) (the (1 − k/n) factor moves it by < 0.1 %).
        let (n, period) = (20_000usize, 200.0);
        let f: Vec<f64> = (0..n)
            .map(|i| 3.0 + 1e-3 * i as f64 + (2.0 * std::f64::consts::PI * i as f64 / period).cos())
            .collect();
        let got = correlation_length_mm(&f, 0.5).unwrap();
        let want = 0.5 * period * (-1.0f64).exp().acos() / (2.0 * std::f64::consts::PI);
        assert!((got - want).abs() < 2e-3 * want, "{got} vs {want}");
        // Independent samples: the autocorrelation drops at the first lag, so the length is
        // below one spacing.
        let mut state = 12345u64;
        let noise: Vec<f64> = (0..4096)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (state >> 11) as f64 / (1u64 << 53) as f64
            })
            .collect();
        let white = correlation_length_mm(&noise, 1.0).unwrap();
        assert!(white > 0.0 && white < 1.0, "{white}");
        // A straight line has no fluctuation; too short a series has no length.
        let line: Vec<f64> = (0..100).map(|i| 2.0 * i as f64).collect();
        assert_eq!(correlation_length_mm(&line, 1.0), None);
        assert_eq!(correlation_length_mm(&[1.0, 2.0, 1.0], 1.0), None);
        assert_eq!(correlation_length_mm(&noise, 0.0), None);
    }
}
