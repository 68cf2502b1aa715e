//! Accuracy of a phase grid against ground truth (used by tests and the benchmark).

use ndarray::{ArrayView3, Zip};
use serde::{Deserialize, Serialize};
use snowpen_core::voxel::{boundary_area_m2, label_components, Connectivity};
use snowpen_core::{Phase, ICE_DENSITY_KG_M3};

/// Errors of a segmentation against ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Accuracy {
    /// Fraction of voxels whose ice/non-ice label is wrong.
    pub misclassified_ice_fraction: f64,
    /// Fraction of voxels whose phase (pore liquid, ice, bubble) is wrong.
    pub misclassified_phase_fraction: f64,
    /// (ρ_seg − ρ_true)/ρ_true with ρ = ice fraction × 917.
    pub density_rel_error: f64,
    /// (SSA_seg − SSA_true)/SSA_true, both from the Crofton area of the ice surface.
    pub ssa_rel_error: f64,
    /// True density [kg m⁻³].
    pub density_true_kg_m3: f64,
    /// True SSA [m² kg⁻¹].
    pub ssa_true_m2_per_kg: f64,
    /// 26-connected ice components in the segmentation.
    pub ice_components: u32,
    /// 26-connected ice components in the truth.
    pub ice_components_true: u32,
    /// Fraction of true bubble voxels labelled bubble (NaN-free: 1 when there is none).
    pub bubble_recall: f64,
}

fn density_ssa(ice: ArrayView3<bool>, voxel_m: f64) -> (f64, f64) {
    let n_ice = ice.iter().filter(|&&b| b).count() as f64;
    let rho = n_ice / ice.len() as f64 * ICE_DENSITY_KG_M3;
    let area = boundary_area_m2(ice, voxel_m);
    let ssa = if n_ice > 0.0 {
        area / (n_ice * voxel_m.powi(3) * ICE_DENSITY_KG_M3)
    } else {
        0.0
    };
    (rho, ssa)
}

/// Compares phase grids (same shape; codes 0/1/2) with voxel edge `voxel_m` [m].
pub fn compare(seg: ArrayView3<u8>, truth: ArrayView3<u8>, voxel_m: f64) -> Accuracy {
    assert_eq!(
        seg.dim(),
        truth.dim(),
        "segmentation and truth shapes differ"
    );
    let ice = Phase::Ice.code();
    let bubble = Phase::Bubble.code();
    let seg_ice = seg.mapv(|p| p == ice);
    let true_ice = truth.mapv(|p| p == ice);
    let mut wrong_ice = 0u64;
    let mut wrong_phase = 0u64;
    let mut true_b = 0u64;
    let mut found_b = 0u64;
    Zip::from(&seg).and(&truth).for_each(|&s, &t| {
        wrong_ice += ((s == ice) != (t == ice)) as u64;
        wrong_phase += (s != t) as u64;
        if t == bubble {
            true_b += 1;
            found_b += (s == bubble) as u64;
        }
    });
    let n = seg.len() as f64;
    let (rho_s, ssa_s) = density_ssa(seg_ice.view(), voxel_m);
    let (rho_t, ssa_t) = density_ssa(true_ice.view(), voxel_m);
    let rel = |a: f64, b: f64| if b != 0.0 { (a - b) / b } else { a - b };
    Accuracy {
        misclassified_ice_fraction: wrong_ice as f64 / n,
        misclassified_phase_fraction: wrong_phase as f64 / n,
        density_rel_error: rel(rho_s, rho_t),
        ssa_rel_error: rel(ssa_s, ssa_t),
        density_true_kg_m3: rho_t,
        ssa_true_m2_per_kg: ssa_t,
        ice_components: label_components(seg_ice.view(), Connectivity::TwentySix).1,
        ice_components_true: label_components(true_ice.view(), Connectivity::TwentySix).1,
        bubble_recall: if true_b > 0 {
            found_b as f64 / true_b as f64
        } else {
            1.0
        },
    }
}
