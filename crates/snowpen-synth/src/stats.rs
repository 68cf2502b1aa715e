//! Statistics of a generated microstructure, compared with what was requested.

use serde::{Deserialize, Serialize};
use snowpen_core::ICE_DENSITY_KG_M3;

use crate::Microstructure;

/// Measured statistics of a microstructure (from its ground-truth grids, not its parameters).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleStats {
    /// Ice voxels / all voxels.
    pub ice_fraction: f64,
    /// Density \[kg m⁻³\] = ice fraction × 917.
    pub density_kg_m3: f64,
    /// Number of grains (labels).
    pub grain_count: u32,
    /// Grains not touching the volume border.
    pub interior_grain_count: u32,
    /// Mean equivalent-sphere radius \[µm\] of the labelled voxels of interior grains, with the
    /// Miles–Lantuéjoul weight `1 / Π_a (L_a − w_a)` (`L` box side, `w` grain bounding-box side,
    /// voxels) that removes the bias against large grains that border exclusion causes.
    pub mean_equivalent_radius_um: f64,
    /// Coefficient of variation of that radius (same weights).
    pub equivalent_radius_cv: f64,
    /// Mean equivalent radius \[µm\] of the generating bodies (before overlaps), over all grains
    /// that come from a body.
    pub mean_nominal_radius_um: f64,
    /// Number of bonds.
    pub bond_count: u32,
    /// Mean coordination number 2 × bonds / grains.
    pub mean_coordination: f64,
    /// Median bond area \[µm²\].
    pub median_bond_area_um2: f64,
    /// Median over bonds of neck radius / smaller grain equivalent radius.
    pub median_neck_to_grain_radius: f64,
}

impl SampleStats {
    /// Measures a microstructure.
    pub fn measure(micro: &Microstructure) -> Self {
        let shape = micro.labels.shape();
        let n = micro.labels.len() as f64;
        let ice = micro.ice.data.iter().filter(|&&v| v > 0).count() as f64;
        let (mut sw, mut swr, mut swr2) = (0.0, 0.0, 0.0);
        let mut interior = 0u32;
        for g in micro.grains.iter().filter(|g| !g.touches_boundary) {
            interior += 1;
            let mut w = 1.0;
            for (a, &side) in shape.iter().enumerate() {
                let extent = (g.bbox_max_zyx[a] - g.bbox_min_zyx[a] + 1) as f64;
                w /= (side as f64 - extent).max(1.0);
            }
            let r = g.equivalent_radius_m * 1e6;
            sw += w;
            swr += w * r;
            swr2 += w * r * r;
        }
        let mean_r = if sw > 0.0 { swr / sw } else { f64::NAN };
        let var_r = if sw > 0.0 {
            (swr2 / sw - mean_r * mean_r).max(0.0)
        } else {
            f64::NAN
        };
        let nominal: Vec<f64> = micro
            .grains
            .iter()
            .filter(|g| g.source_body.is_some())
            .map(|g| g.nominal_equivalent_radius_m * 1e6)
            .collect();
        let areas: Vec<f64> = micro.bonds.iter().map(|b| b.area_m2 * 1e12).collect();
        let necks: Vec<f64> = micro
            .bonds
            .iter()
            .map(|b| {
                let ra = micro.grains[(b.a - 1) as usize].equivalent_radius_m;
                let rb = micro.grains[(b.b - 1) as usize].equivalent_radius_m;
                b.neck_radius_m / ra.min(rb)
            })
            .collect();
        let grain_count = micro.grains.len() as u32;
        Self {
            ice_fraction: ice / n,
            density_kg_m3: ice / n * ICE_DENSITY_KG_M3,
            grain_count,
            interior_grain_count: interior,
            mean_equivalent_radius_um: mean_r,
            equivalent_radius_cv: var_r.sqrt() / mean_r,
            mean_nominal_radius_um: nominal.iter().sum::<f64>() / nominal.len().max(1) as f64,
            bond_count: micro.bonds.len() as u32,
            mean_coordination: 2.0 * micro.bonds.len() as f64 / grain_count.max(1) as f64,
            median_bond_area_um2: snowpen_core::median(&areas).unwrap_or(f64::NAN),
            median_neck_to_grain_radius: snowpen_core::median(&necks).unwrap_or(f64::NAN),
        }
    }
}
