//! Grey-level input types and the histogram the grey-level model is fitted to.

use ndarray::ArrayView3;
use rayon::prelude::*;

use crate::SegmentError;

/// A voxel type the segmentation accepts (u8, u16, f32).
pub trait GreyValue: Copy + Send + Sync + 'static {
    /// The value as f32 (exact for u8 and u16).
    fn to_f32(self) -> f32;
    /// True for integer types (histogram bins then fall on whole grey values).
    const INTEGER: bool;
}

impl GreyValue for u8 {
    fn to_f32(self) -> f32 {
        self as f32
    }
    const INTEGER: bool = true;
}

impl GreyValue for u16 {
    fn to_f32(self) -> f32 {
        self as f32
    }
    const INTEGER: bool = true;
}

impl GreyValue for f32 {
    fn to_f32(self) -> f32 {
        self
    }
    const INTEGER: bool = false;
}

/// A histogram with equal bins on `[lo, lo + bins·width)` (grey units).
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    /// Lower edge of bin 0.
    pub lo: f64,
    /// Bin width (grey units).
    pub width: f64,
    /// Voxel count per bin.
    pub counts: Vec<u64>,
}

impl Histogram {
    /// Centre of bin `b` (grey units).
    pub fn centre(&self, b: usize) -> f64 {
        self.lo + (b as f64 + 0.5) * self.width
    }

    /// Total count.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// Bin index of a grey value (clamped to the range).
    pub fn bin_of(&self, x: f64) -> usize {
        let b = ((x - self.lo) / self.width).floor();
        (b.max(0.0) as usize).min(self.counts.len() - 1)
    }

    /// Smallest grey value (bin centre) at which the cumulative fraction reaches `q` ∈ [0, 1].
    pub fn quantile(&self, q: f64) -> f64 {
        let total = self.total() as f64;
        let mut acc = 0.0;
        for (b, &c) in self.counts.iter().enumerate() {
            acc += c as f64;
            if acc >= q * total {
                return self.centre(b);
            }
        }
        self.centre(self.counts.len() - 1)
    }
}

/// Finite minimum and maximum of a volume; errors on empty volumes and non-finite values.
pub fn value_range<T: GreyValue>(data: ArrayView3<T>) -> Result<(f32, f32), SegmentError> {
    let (nz, ny, nx) = data.dim();
    if data.is_empty() {
        return Err(SegmentError::EmptyVolume {
            shape: [nz, ny, nx],
        });
    }
    let per_plane: Vec<Result<(f32, f32), SegmentError>> = (0..nz)
        .into_par_iter()
        .map(|k| {
            let mut lo = f32::INFINITY;
            let mut hi = f32::NEG_INFINITY;
            for j in 0..ny {
                for i in 0..nx {
                    let v = data[[k, j, i]].to_f32();
                    if !v.is_finite() {
                        return Err(SegmentError::NonFiniteGrey {
                            value: v,
                            index: [k, j, i],
                        });
                    }
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
            Ok((lo, hi))
        })
        .collect();
    let mut lo = f32::INFINITY;
    let mut hi = f32::NEG_INFINITY;
    for r in per_plane {
        let (a, b) = r?;
        lo = lo.min(a);
        hi = hi.max(b);
    }
    Ok((lo, hi))
}

/// Histogram of at most `max_bins` bins over `[lo, hi]`. For integer types the bin width is a
/// whole number of grey values, so every bin holds the same set of integers.
pub fn histogram<T: GreyValue>(
    data: ArrayView3<T>,
    lo: f32,
    hi: f32,
    max_bins: usize,
) -> Histogram {
    let max_bins = max_bins.max(2);
    let (start, width, bins) = if T::INTEGER {
        let span = (hi - lo) as f64 + 1.0;
        let width = (span / max_bins as f64).ceil().max(1.0);
        let bins = (span / width).ceil() as usize;
        (lo as f64 - 0.5, width, bins)
    } else {
        let span = ((hi - lo) as f64).max(f64::MIN_POSITIVE);
        let width = span / max_bins as f64 * (1.0 + 1e-9);
        (lo as f64, width, max_bins)
    };
    let (nz, ny, nx) = data.dim();
    let counts = (0..nz)
        .into_par_iter()
        .map(|k| {
            let mut c = vec![0u64; bins];
            for j in 0..ny {
                for i in 0..nx {
                    let x = data[[k, j, i]].to_f32() as f64;
                    let b = (((x - start) / width).floor().max(0.0) as usize).min(bins - 1);
                    c[b] += 1;
                }
            }
            c
        })
        .reduce(
            || vec![0u64; bins],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                a
            },
        );
    Histogram {
        lo: start,
        width,
        counts,
    }
}
