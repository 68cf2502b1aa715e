//! Baseline: Gaussian filter + Otsu threshold(s) (the classical "sequential" segmentation).
//!
//! One Otsu threshold `t` on the histogram of the filtered volume separates the two main classes;
//! ice is the minority side (the same physical rule as the energy method, `crate::mixture`).
//! Optionally (`bubble_threshold`), filtered values below a given grey level are air bubbles —
//! Otsu itself cannot place that threshold: with bubbles at ~1 % of the voxels, both the joint
//! two-threshold Otsu and a second Otsu inside the dark side split the big classes instead. No
//! spatial prior and no partial-volume handling: this is the classical baseline.

use ndarray::Zip;
use serde::{Deserialize, Serialize};
use snowpen_core::{Phase, Volume};

use crate::filter::gaussian_filter;
use crate::grey::{histogram, value_range, GreyValue, Histogram};
use crate::SegmentError;

/// Parameters of [`otsu_baseline`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OtsuParams {
    /// Gaussian pre-filter σ [voxels]. Default 1.0.
    pub smoothing_sigma_vox: f64,
    /// Filtered grey level below which a voxel on the ice side is an air bubble (impregnated
    /// samples). Default `None` (no bubble phase).
    pub bubble_threshold: Option<f64>,
    /// Histogram bins of the filtered volume. Default 1024.
    pub histogram_bins: usize,
}

impl Default for OtsuParams {
    fn default() -> Self {
        Self {
            smoothing_sigma_vox: 1.0,
            bubble_threshold: None,
            histogram_bins: 1024,
        }
    }
}

/// Result of [`otsu_baseline`].
#[derive(Debug, Clone, PartialEq)]
pub struct OtsuOutput {
    /// Phase codes (0 pore liquid/air, 1 ice, 2 bubble).
    pub phases: Volume<u8>,
    /// Thresholds on the filtered grey values, increasing (bubble threshold first if given).
    pub thresholds: Vec<f64>,
}

/// Otsu threshold of bins `[a, b)` of a histogram (maximal between-class variance); returns the
/// bin index `t` (classes `[a, t)` and `[t, b)`).
fn otsu_bin(h: &Histogram, a: usize, b: usize) -> usize {
    let mut w = 0.0f64;
    let mut m = 0.0f64;
    let (mut wt, mut mt) = (0.0f64, 0.0f64);
    for bin in a..b {
        wt += h.counts[bin] as f64;
        mt += h.counts[bin] as f64 * h.centre(bin);
    }
    let mut best = (f64::NEG_INFINITY, a + 1);
    for t in a + 1..b {
        w += h.counts[t - 1] as f64;
        m += h.counts[t - 1] as f64 * h.centre(t - 1);
        let w2 = wt - w;
        if w > 0.0 && w2 > 0.0 {
            let m2 = mt - m;
            let score = m * m / w + m2 * m2 / w2;
            if score > best.0 {
                best = (score, t);
            }
        }
    }
    best.1
}

/// The Otsu threshold of a histogram (grey units) and whether ice is the darker side
/// (the darker side holds at most half the voxels).
pub fn otsu_threshold(h: &Histogram) -> (f64, bool) {
    let n = h.counts.len();
    let t = otsu_bin(h, 0, n);
    let below: u64 = h.counts[..t].iter().sum();
    let above: u64 = h.counts[t..].iter().sum();
    (h.lo + t as f64 * h.width, below <= above)
}

/// Gaussian filter + Otsu threshold(s) (module docs). Same errors as [`crate::run`] for empty,
/// constant or non-finite volumes.
pub fn otsu_baseline<T: GreyValue>(
    volume: &Volume<T>,
    params: &OtsuParams,
) -> Result<OtsuOutput, SegmentError> {
    if let Some(b) = params.bubble_threshold {
        if !b.is_finite() {
            return Err(SegmentError::BadParameter {
                name: "bubble_threshold",
                problem: format!("expected a finite grey value, got {b}"),
            });
        }
    }
    if !(params.smoothing_sigma_vox.is_finite() && params.smoothing_sigma_vox >= 0.0) {
        return Err(SegmentError::BadParameter {
            name: "smoothing_sigma_vox",
            problem: format!(
                "expected a finite value ≥ 0, got {}",
                params.smoothing_sigma_vox
            ),
        });
    }
    let (lo, hi) = value_range(volume.data.view())?;
    if lo == hi {
        return Err(SegmentError::ConstantVolume { value: lo as f64 });
    }
    let f = gaussian_filter(volume.data.view(), params.smoothing_sigma_vox);
    let (flo, fhi) = value_range(f.view())?;
    let h = histogram(
        f.view(),
        flo,
        fhi.max(flo + f32::EPSILON),
        params.histogram_bins.clamp(16, 65536),
    );
    let (t, ice_darker) = otsu_threshold(&h);
    let mut phases = ndarray::Array3::<u8>::zeros(f.dim());
    let t_main = t as f32;
    let t_low = params.bubble_threshold.map(|b| b as f32);
    Zip::from(&mut phases).and(&f).par_for_each(|p, &x| {
        let ice_side = if ice_darker { x < t_main } else { x >= t_main };
        *p = if !ice_side {
            Phase::Pore.code()
        } else if t_low.is_some_and(|tl| x < tl) {
            Phase::Bubble.code()
        } else {
            Phase::Ice.code()
        };
    });
    let mut thresholds = vec![t];
    if let Some(b) = params.bubble_threshold {
        thresholds.insert(0, b);
    }
    Ok(OtsuOutput {
        phases: volume.map_like(phases)?,
        thresholds,
    })
}
