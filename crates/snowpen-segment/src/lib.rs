//! Energy-based segmentation of grey-level snow µCT into pore liquid, ice and air bubbles
//! (the `segment` stage).
//!
//! Pipeline of [`run`] (method and rules: `docs/segmentation.md`, science.md §1):
//! 1. **Grey-level model** ([`mixture`]): Gaussian mixture fitted by EM to the histogram, two
//!    (dry) or three (impregnated: bubble, ice, liquid) classes, class roles by a documented rule.
//! 2. **Data term** per voxel `c_p = D_p(ice) − D_p(pore)` [nats] from the model.
//! 3. **Bubbles** ([`bubbles`], impregnated samples): bubble cores, and the partial-volume rule
//!    that stops bubble/liquid mixture voxels (which have the ice grey level) from becoming ice.
//! 4. **Global minimisation** ([`tv`]) of `Σ c_p x_p + β · area(x)`, area measured with the
//!    26-neighbour Cauchy–Crofton weights; β set from the effective resolution
//!    (`min_feature_radius_um`): `β = r_min · ΔD / 2`.
//! 5. **Phases** (0 pore liquid/air, 1 ice, 2 bubble) and a [`SegmentSummary`] (phase fractions,
//!    density, SSA from the Crofton area of the ice surface, the fitted model, solver stats).
//!
//! [`otsu_baseline`] is the classical Gaussian filter + Otsu threshold for comparison.
#![warn(missing_docs)]

pub mod bubbles;
pub mod error;
pub mod eval;
pub mod filter;
pub mod grey;
pub mod mixture;
pub mod otsu;
pub mod params;
pub mod tv;

use ndarray::{Array3, Zip};
use serde::{Deserialize, Serialize};
use snowpen_core::voxel::{boundary_area_m2, label_components, Connectivity};
use snowpen_core::{Phase, Progress, Volume, ICE_DENSITY_KG_M3};

pub use error::SegmentError;
pub use grey::GreyValue;
pub use mixture::{ClassDecision, ClassRole, GreyClass, GreyModel};
pub use otsu::{otsu_baseline, OtsuOutput, OtsuParams};
pub use params::{SampleKind, SegmentParams, ValidSegmentParams};
pub use tv::{binary_energy, minimise_binary_tv, TvOptions, TvStats};

/// Version of the stage's outputs; bump when the same inputs give different outputs.
pub const STAGE_VERSION: u32 = 1;

/// Summary of a segmentation (serde; written next to the `phases` artifact).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentSummary {
    /// [`STAGE_VERSION`] that produced it.
    pub stage_version: u32,
    /// Shape `(z, y, x)`.
    pub shape: [usize; 3],
    /// Voxel edge [m].
    pub voxel_size_m: f64,
    /// Fraction of voxels in phase 0 (pore liquid; pore air in dry samples).
    pub fraction_pore: f64,
    /// Fraction of voxels in phase 1 (ice).
    pub fraction_ice: f64,
    /// Fraction of voxels in phase 2 (air bubble).
    pub fraction_bubble: f64,
    /// Snow density = ice fraction × 917 [kg m⁻³].
    pub density_kg_m3: f64,
    /// Area of the ice surface inside the volume (Cauchy–Crofton estimate) [m²].
    pub ice_surface_area_m2: f64,
    /// Specific surface area = ice surface area / ice mass [m² kg⁻¹]; `None` without ice.
    pub ssa_m2_per_kg: Option<f64>,
    /// Number of 26-connected ice components.
    pub ice_components_26: u32,
    /// Number of bubble cores kept (0 for dry samples).
    pub bubbles: u32,
    /// Voxels whose data term the partial-volume rule switched to "pore".
    pub partial_volume_voxels: u64,
    /// Ice components lying entirely within `partial_volume_gap_vox` of a bubble core, removed
    /// as bubble-shell remnants.
    pub shell_remnants_removed: u32,
    /// Effective resolution used [µm] (smallest feature radius kept).
    pub min_feature_radius_um: f64,
    /// Same in voxels.
    pub min_feature_radius_vox: f64,
    /// Typical per-voxel data contrast ΔD [nats per voxel].
    pub typical_contrast_nats: f64,
    /// β = r_min·ΔD/2 [nats per δ² of interface].
    pub beta_nats_per_voxel_area: f64,
    /// The fitted grey-level model.
    pub grey_model: GreyModel,
    /// What the minimiser did.
    pub solver: TvStats,
}

/// Output of [`run`].
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentOutput {
    /// Phase codes per voxel (0 pore liquid/air, 1 ice, 2 air bubble), same geometry as the input.
    pub phases: Volume<u8>,
    /// Numbers describing the result.
    pub summary: SegmentSummary,
}

/// The grey-level model and the per-voxel data cost `D(ice) − D(pore)` [nats] (steps 1–2 of the
/// pipeline), plus the pre-smoothed volume (σ = `bubble_smoothing_sigma_vox`) when the sample is
/// impregnated (it is needed for the bubble rules). Exposed for benchmarks and tests.
#[allow(clippy::type_complexity)]
pub fn data_term<T: GreyValue>(
    volume: &Volume<T>,
    params: &ValidSegmentParams,
) -> Result<(GreyModel, Array3<f32>, Option<Array3<f32>>), SegmentError> {
    let p = params.get();
    let (lo, hi) = grey::value_range(volume.data.view())?;
    if lo == hi {
        return Err(SegmentError::ConstantVolume { value: lo as f64 });
    }
    let smoothed = filter::gaussian_filter(volume.data.view(), p.bubble_smoothing_sigma_vox);
    let (slo, shi) = grey::value_range(smoothed.view())?;
    let h_smoothed = grey::histogram(smoothed.view(), slo, shi.max(slo + 1e-3), p.histogram_bins);
    let mut cost = Array3::<f32>::zeros(volume.data.dim());
    let model = if p.data_smoothing_sigma_vox > 0.0 {
        // Data term on a lightly smoothed image; its own histogram gives the class widths.
        let data = filter::gaussian_filter(volume.data.view(), p.data_smoothing_sigma_vox);
        let (dlo, dhi) = grey::value_range(data.view())?;
        let h_data = grey::histogram(data.view(), dlo, dhi.max(dlo + 1e-3), p.histogram_bins);
        let model =
            mixture::fit_grey_model(&h_smoothed, &h_data, p.sample_kind, &p.class_decision)?;
        Zip::from(&mut cost)
            .and(&data)
            .par_for_each(|c, &g| *c = model.ice_cost(g as f64) as f32);
        model
    } else {
        let h_raw = grey::histogram(volume.data.view(), lo, hi, p.histogram_bins);
        let model = mixture::fit_grey_model(&h_smoothed, &h_raw, p.sample_kind, &p.class_decision)?;
        if T::INTEGER {
            let n = (hi - lo) as usize + 1;
            let lut: Vec<f32> = (0..n)
                .map(|v| model.ice_cost(lo as f64 + v as f64) as f32)
                .collect();
            Zip::from(&mut cost)
                .and(&volume.data)
                .par_for_each(|c, &g| *c = lut[(g.to_f32() - lo) as usize]);
        } else {
            Zip::from(&mut cost)
                .and(&volume.data)
                .par_for_each(|c, &g| *c = model.ice_cost(g.to_f32() as f64) as f32);
        }
        model
    };
    let smoothed = model.impregnated.then_some(smoothed);
    Ok((model, cost, smoothed))
}

/// Runs the `segment` stage on a grey-level volume (u8, u16 or f32; isotropic voxels).
///
/// Errors: empty, constant or non-finite volumes, anisotropic voxels. Deterministic: same bits for any thread count.
pub fn run<T: GreyValue>(
    volume: &Volume<T>,
    params: &ValidSegmentParams,
    progress: &dyn Progress,
) -> Result<SegmentOutput, SegmentError> {
    let p = params.get();
    let [nz, ny, nx] = volume.shape();
    if volume.is_empty() {
        return Err(SegmentError::EmptyVolume {
            shape: [nz, ny, nx],
        });
    }
    let voxel_m = volume
        .isotropic_voxel_m()
        .ok_or(SegmentError::AnisotropicVoxels(volume.voxel_size_m))?;
    progress.begin("segment: grey-level model", 0);
    let (model, mut cost, smoothed) = data_term(volume, params)?;
    let r_min_vox = p
        .min_feature_radius_um
        .map(|um| um * 1e-6 / voxel_m)
        .unwrap_or(params::DEFAULT_MIN_FEATURE_RADIUS_VOX);
    let contrast = model.typical_contrast_nats();
    let beta = r_min_vox * contrast / 2.0;

    let mut bubble_dist: Option<Array3<f32>> = None;
    let mut n_bubbles = 0;
    let mut n_pv = 0;
    if let Some(smoothed) = smoothed {
        progress.begin("segment: bubbles", 0);
        let cores = bubbles::find_cores(
            smoothed,
            &model,
            p.bubble_min_voxels,
            p.bubble_core_threshold_std,
        );
        n_bubbles = cores.n_bubbles;
        if n_bubbles > 0 {
            let pore_cost = contrast as f32;
            Zip::from(&mut cost)
                .and(&cores.bubble)
                .par_for_each(|c, &b| {
                    if b {
                        *c = pore_cost;
                    }
                });
            let d = bubbles::bubble_distance(&cores);
            n_pv = bubbles::mark_partial_volume(
                &mut cost,
                &cores,
                &d,
                p.partial_volume_gap_vox,
                contrast as f32,
            );
            bubble_dist = Some(d);
        }
    }

    let (mut ice, stats) = tv::minimise_binary_tv(cost.view(), beta as f32, &p.solver, progress);
    drop(cost);
    let mut shell_components = 0;
    if let Some(d) = &bubble_dist {
        shell_components = bubbles::remove_shell_remnants(&mut ice, d, p.partial_volume_gap_vox);
    }
    let mut phases = Array3::<u8>::zeros((nz, ny, nx));
    let dil = p.bubble_dilation_vox as f32;
    match &bubble_dist {
        Some(d) => Zip::from(&mut phases)
            .and(&ice)
            .and(d)
            .par_for_each(|ph, &is_ice, &db| {
                *ph = if is_ice {
                    Phase::Ice.code()
                } else if db <= dil {
                    Phase::Bubble.code()
                } else {
                    Phase::Pore.code()
                }
            }),
        None => Zip::from(&mut phases)
            .and(&ice)
            .par_for_each(|ph, &is_ice| {
                *ph = if is_ice {
                    Phase::Ice.code()
                } else {
                    Phase::Pore.code()
                }
            }),
    }
    let mut summary = summarise(
        &phases, &ice, voxel_m, model, stats, n_bubbles, n_pv, r_min_vox, contrast, beta,
    );
    summary.shell_remnants_removed = shell_components;
    Ok(SegmentOutput {
        phases: volume.map_like(phases)?,
        summary,
    })
}

#[allow(clippy::too_many_arguments)]
fn summarise(
    phases: &Array3<u8>,
    ice: &Array3<bool>,
    voxel_m: f64,
    grey_model: GreyModel,
    solver: TvStats,
    bubbles: u32,
    partial_volume_voxels: u64,
    r_min_vox: f64,
    contrast: f64,
    beta: f64,
) -> SegmentSummary {
    let mut counts = [0u64; 3];
    for &p in phases.iter() {
        counts[p as usize] += 1;
    }
    let n = phases.len() as f64;
    let area = boundary_area_m2(ice.view(), voxel_m);
    let ice_mass = counts[1] as f64 * voxel_m.powi(3) * ICE_DENSITY_KG_M3;
    let (_, components) = label_components(ice.view(), Connectivity::TwentySix);
    let s = phases.shape();
    SegmentSummary {
        stage_version: STAGE_VERSION,
        shape: [s[0], s[1], s[2]],
        voxel_size_m: voxel_m,
        fraction_pore: counts[0] as f64 / n,
        fraction_ice: counts[1] as f64 / n,
        fraction_bubble: counts[2] as f64 / n,
        density_kg_m3: counts[1] as f64 / n * ICE_DENSITY_KG_M3,
        ice_surface_area_m2: area,
        ssa_m2_per_kg: (counts[1] > 0).then(|| area / ice_mass),
        ice_components_26: components,
        bubbles,
        partial_volume_voxels,
        shell_remnants_removed: 0,
        min_feature_radius_um: r_min_vox * voxel_m * 1e6,
        min_feature_radius_vox: r_min_vox,
        typical_contrast_nats: contrast,
        beta_nats_per_voxel_area: beta,
        grey_model,
        solver,
    }
}
