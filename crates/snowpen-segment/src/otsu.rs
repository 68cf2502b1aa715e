//! Baseline: Gaussian filter + Otsu threshold(s) (the classical "sequential" segmentation).
//!
//! Two classes: one Otsu threshold, ice above it. Three classes (impregnated): the two-threshold
//! Otsu (maximal between-class variance over all threshold pairs), ice in the middle band, bubble
//! below, liquid above. No spatial prior and no partial-volume handling: this is the reference the
//! energy method is compared with.

use ndarray::Zip;
use serde::{Deserialize, Serialize};
use snowpen_core::{Phase, Volume};

use crate::grey::{histogram, value_range, GreyValue, Histogram};
use crate::filter::gaussian_filter;
use crate::SegmentError;

/// Parameters of [`otsu_baseline`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OtsuParams {
    /// Gaussian pre-filter σ [voxels]. Default 1.0.
    pub smoothing_sigma_vox: f64,
    /// 2 (dry: pore/ice) or 3 (impregnated: bubble/ice/liquid). Default 3.
    pub classes: u8,
    /// Histogram bins of the filtered volume. Default 1024.
    pub histogram_bins: usize,
}

impl Default for OtsuParams {
    fn default() -> Self {
        Self {
            smoothing_sigma_vox: 1.0,
            classes: 3,
            histogram_bins: 1024,
        }
    }
}

/// Result of [`otsu_baseline`].
#[derive(Debug, Clone, PartialEq)]
pub struct OtsuOutput {
    /// Phase codes (0 pore liquid/air, 1 ice, 2 bubble).
    pub phases: Volume<u8>,
    /// Threshold(s) on the filtered grey values, increasing.
    pub thresholds: Vec<f64>,
}

/// Otsu thresholds (1 or 2) maximising the between-class variance of a histogram.
pub fn otsu_thresholds(h: &Histogram, classes: u8) -> Vec<f64> {
    let n = h.counts.len();
    let mut w = vec![0.0f64; n + 1];
    let mut m = vec![0.0f64; n + 1];
    for b in 0..n {
        w[b + 1] = w[b] + h.counts[b] as f64;
        m[b + 1] = m[b] + h.counts[b] as f64 * h.centre(b);
    }
    // Between-class score of bins [a, b): (Σx)²/Σw (the constant terms drop out).
    let score = |a: usize, b: usize| {
        let ww = w[b] - w[a];
        if ww > 0.0 {
            let mm = m[b] - m[a];
            mm * mm / ww
        } else {
            0.0
        }
    };
    let edge = |b: usize| h.lo + b as f64 * h.width;
    if classes == 2 {
        let best = (1..n)
            .map(|t| (score(0, t) + score(t, n), t))
            .fold((f64::NEG_INFINITY, 1), |a, b| if b.0 > a.0 { b } else { a });
        vec![edge(best.1)]
    } else {
        let mut best = (f64::NEG_INFINITY, 1, 2);
        for t1 in 1..n.saturating_sub(1) {
            for t2 in t1 + 1..n {
                let s = score(0, t1) + score(t1, t2) + score(t2, n);
                if s > best.0 {
                    best = (s, t1, t2);
                }
            }
        }
        vec![edge(best.1), edge(best.2)]
    }
}

/// Gaussian filter + Otsu threshold(s) (module docs). Same errors as [`crate::run`] for empty,
/// constant or non-finite volumes.
pub fn otsu_baseline<T: GreyValue>(
    volume: &Volume<T>,
    params: &OtsuParams,
) -> Result<OtsuOutput, SegmentError> {
    if !(params.classes == 2 || params.classes == 3) {
        return Err(SegmentError::BadParameter {
            name: "classes",
            problem: format!("expected 2 or 3, got {}", params.classes),
        });
    }
    if !(params.smoothing_sigma_vox.is_finite() && params.smoothing_sigma_vox >= 0.0) {
        return Err(SegmentError::BadParameter {
            name: "smoothing_sigma_vox",
            problem: format!("expected a finite value ≥ 0, got {}", params.smoothing_sigma_vox),
        });
    }
    let (lo, hi) = value_range(volume.data.view())?;
    if lo == hi {
        return Err(SegmentError::ConstantVolume { value: lo as f64 });
    }
    let f = gaussian_filter(volume.data.view(), params.smoothing_sigma_vox);
    let (flo, fhi) = value_range(f.view())?;
    let h = histogram(f.view(), flo, fhi.max(flo + f32::EPSILON), params.histogram_bins.clamp(16, 65536));
    let t = otsu_thresholds(&h, params.classes);
    let mut phases = ndarray::Array3::<u8>::zeros(f.dim());
    let t1 = t[0] as f32;
    let t2 = t.get(1).map(|&x| x as f32);
    Zip::from(&mut phases).and(&f).par_for_each(|p, &x| {
        *p = match t2 {
            None => {
                if x >= t1 {
                    Phase::Ice.code()
                } else {
                    Phase::Pore.code()
                }
            }
            Some(t2) => {
                if x < t1 {
                    Phase::Bubble.code()
                } else if x < t2 {
                    Phase::Ice.code()
                } else {
                    Phase::Pore.code()
                }
            }
        }
    });
    Ok(OtsuOutput {
        phases: volume.map_like(phases)?,
        thresholds: t,
    })
}
