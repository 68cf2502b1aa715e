//! Energy-based segmentation of grey-level snow µCT into pore liquid, ice and air bubbles
//! (the `segment` stage).
//!
//! Pipeline of [`run`] (method and rules: `docs/segmentation.md`, science.md §1):
//! 1. **Grey-level model** ([`mixture`]): Gaussian mixture fitted by EM to the histogram, two
//!    (dry) or three (impregnated: bubble, ice, liquid) classes, class roles by a documented rule.
//! 2. **Blur-aware data term** ([`deblur`]): the Gaussian PSF width estimated from the image
//!    (or given, or off), a truncated Van Cittert deconvolution and an automatic smoothing set
//!    by the estimated noise; per voxel `c_p = D_p(ice) − D_p(pore)` [nats] from the grey-level
//!    model of that image.
//! 3. **Bubbles** ([`bubbles`], impregnated samples): bubble cores, and the partial-volume rule
//!    that stops bubble/liquid mixture voxels (which have the ice grey level) from becoming ice.
//! 4. **Global minimisation** ([`tv`]) of `Σ c_p x_p + β · area(x)`, area measured with the
//!    26-neighbour Cauchy–Crofton weights; β set from the effective resolution
//!    (`min_feature_radius_um`): `β = r_min · ΔD / 2`. The default r_min is 0 (no area prior:
//!    the decision is voxel-wise on the smoothed, corrected data image, which gives the same
//!    misclassification on the synthetic benchmark as r_min 0.25 voxel and a 1.6–2.1 % more
//!    accurate SSA on DF and FC; `docs/segmentation.md` §4); set r_min to remove features below
//!    a chosen size.
//! 5. **Phases** (0 pore liquid/air, 1 ice, 2 bubble) and a [`SegmentSummary`] (phase fractions,
//!    density, SSA from the Crofton area of the ice surface, the fitted model, the PSF and
//!    smoothing used, solver stats).
//!
//! [`otsu_baseline`] is the classical Gaussian filter + Otsu threshold for comparison.
#![warn(missing_docs)]

pub mod bubbles;
pub mod curvature;
pub mod deblur;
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
use snowpen_core::{Phase, Progress, Volume, VolumeView, ICE_DENSITY_KG_M3};

pub use deblur::PsfSetting;
pub use error::SegmentError;
pub use grey::GreyValue;
pub use mixture::{ClassDecision, ClassRole, GreyClass, GreyModel};
pub use otsu::{otsu_baseline, OtsuOutput, OtsuParams};
pub use params::{SampleKind, SegmentParams, ValidSegmentParams};
pub use tv::{binary_energy, minimise_binary_tv, TvOptions, TvStats};

/// Version of the stage's outputs; bump when the same inputs give different outputs.
pub const STAGE_VERSION: u32 = 4;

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
    /// The fitted grey-level model (of the image the data term reads).
    pub grey_model: GreyModel,
    /// The point-spread function the blur-aware data term used (estimated or given).
    pub psf: PsfUsed,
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

/// What the blur-aware data term used (reported in the summary).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PsfUsed {
    /// Gaussian PSF standard deviation the data term deblurred with [voxels]; `None` when no
    /// deconvolution was done (setting `off`, `deblur_iterations = 0`, or an estimate below
    /// [`deblur::MIN_PSF_SIGMA_VOX`]).
    pub sigma_vox: Option<f64>,
    /// Estimated width [voxels] when the setting is `auto` (even when too small to be used).
    pub estimated_sigma_vox: Option<f64>,
    /// RMS residual of the re-blur fit [grey units] (≈ noise level) when estimated.
    pub fit_rms_residual: Option<f64>,
    /// Where the width came from: "estimated from the image", "user (voxels)", "user (µm)",
    /// "off".
    pub source: String,
    /// Van Cittert iterations applied.
    pub deblur_iterations: u32,
    /// Gaussian σ [voxels] of the smoothing applied after the deconvolution (user value or the
    /// automatic rule, [`params::DATA_NOISE_TARGET_FRACTION`], or
    /// [`params::DATA_NOISE_TARGET_FRACTION_CORRECTED`] with the curvature correction).
    pub data_smoothing_sigma_vox: f64,
    /// Ice/pore contrast over the noise standard deviation of the raw image, from the
    /// grey-level model (`None` when the model has no noise).
    pub estimated_snr: Option<f64>,
    /// The smoothing-bias correction applied ([`curvature`]); `None` when not applied (off, or
    /// no smoothing to undo).
    #[serde(default)]
    pub curvature_correction: Option<CurvatureCorrectionUsed>,
}

/// The curvature correction applied to the data image (reported in the summary).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvatureCorrectionUsed {
    /// Extra smoothing σ_c [voxels] of the copy the curvature was measured on.
    pub curvature_sigma_vox: f64,
    /// Variance [voxels²] of the blur whose interface displacement was undone.
    pub blur_variance_vox2: f64,
}

/// Output of [`data_term`].
#[derive(Debug, Clone)]
pub struct DataTerm {
    /// The grey-level model of the image the data term reads.
    pub model: GreyModel,
    /// Per-voxel cost `D(ice) − D(pore)` [nats].
    pub cost: Array3<f32>,
    /// The volume pre-smoothed with σ = `bubble_smoothing_sigma_vox` (impregnated samples only;
    /// the bubble rules need it).
    pub smoothed: Option<Array3<f32>>,
    /// The PSF handling.
    pub psf: PsfUsed,
    /// True when `smoothed` is the pre-smoothed deblurred image (bubble cores taken there).
    pub cores_from_deblurred: bool,
}

/// Steps 1–2 of the pipeline: grey-level model, PSF (estimated or given), deconvolution, and the
/// per-voxel data cost. Exposed for benchmarks and tests.
pub fn data_term<T: GreyValue>(
    volume: &Volume<T>,
    params: &ValidSegmentParams,
    progress: &dyn Progress,
) -> Result<DataTerm, SegmentError> {
    data_term_view(&volume.view(), params, progress)
}

fn data_term_view<T: GreyValue>(
    volume: &VolumeView<'_, T>,
    params: &ValidSegmentParams,
    progress: &dyn Progress,
) -> Result<DataTerm, SegmentError> {
    let p = params.get();
    let (lo, hi) = grey::value_range(volume.data.view())?;
    if lo == hi {
        return Err(SegmentError::ConstantVolume { value: lo as f64 });
    }
    let mut smoothed = filter::gaussian_filter(volume.data.view(), p.bubble_smoothing_sigma_vox);
    let (slo, shi) = grey::value_range(smoothed.view())?;
    let h_smoothed = grey::histogram(smoothed.view(), slo, shi.max(slo + 1e-3), p.histogram_bins);
    let h_raw = grey::histogram(volume.data.view(), lo, hi, p.histogram_bins);
    // PSF width: user value, or estimated with the model of the raw image.
    let voxel_m = volume.voxel_size_m[0];
    let iters = p.deblur_iterations;
    let mut psf = PsfUsed {
        sigma_vox: None,
        estimated_sigma_vox: None,
        fit_rms_residual: None,
        source: "off".into(),
        deblur_iterations: 0,
        data_smoothing_sigma_vox: 0.0,
        estimated_snr: None,
        curvature_correction: None,
    };
    // Raw-image model: class means for the PSF estimate, noise level for the smoothing rule.
    let raw_model = mixture::fit_grey_model(&h_smoothed, &h_raw, p.sample_kind, &p.class_decision)?;
    let wanted = match p.psf {
        deblur::PsfSetting::Off => None,
        deblur::PsfSetting::SigmaVox(v) => {
            psf.source = "user (voxels)".into();
            Some(v)
        }
        deblur::PsfSetting::SigmaUm(um) => {
            psf.source = "user (µm)".into();
            Some(um * 1e-6 / voxel_m)
        }
        deblur::PsfSetting::Auto => {
            progress.begin("segment: PSF estimate", 0);
            match deblur::estimate_psf_sigma_vox(volume.data.view(), &raw_model) {
                Some(e) => {
                    psf.source = "estimated from the image".into();
                    psf.estimated_sigma_vox = Some(e.sigma_vox);
                    psf.fit_rms_residual = Some(e.rms_residual);
                    Some(e.sigma_vox)
                }
                None => {
                    psf.source = "not estimated (volume smaller than 16 voxels along an axis, \
                                  or fewer than 1000 voxels usable for the fit)"
                        .into();
                    None
                }
            }
        }
    };
    let deblur_sigma = wanted.filter(|&s| s >= deblur::MIN_PSF_SIGMA_VOX && iters > 0);
    if let Some(s) = deblur_sigma {
        psf.sigma_vox = Some(s);
        psf.deblur_iterations = iters;
    }
    // Noise level and contrast of the raw image (tied σ of the model; ice vs heaviest pore class).
    let noise = raw_model.classes.first().map(|c| c.std).unwrap_or(0.0);
    let contrast_grey = raw_model
        .class(ClassRole::Ice)
        .zip(
            raw_model
                .classes
                .iter()
                .filter(|c| c.role != ClassRole::Ice)
                .max_by(|a, b| a.weight.total_cmp(&b.weight)),
        )
        .map(|(i, q)| (i.mean - q.mean).abs())
        .unwrap_or(0.0);
    psf.estimated_snr = (noise > 0.0).then(|| contrast_grey / noise);
    // The curvature correction needs a trustworthy PSF: with an estimated one, SNR ≥ 3.
    let psf_trusted = !matches!(p.psf, deblur::PsfSetting::Auto)
        || deblur_sigma.is_none()
        || psf
            .estimated_snr
            .is_some_and(|snr| snr >= params::CURVATURE_CORRECTION_MIN_SNR);
    let correct_curvature = p.curvature_correction && psf_trusted;
    let smoothing = match p.data_smoothing_sigma_vox {
        Some(ds) => ds,
        None => {
            let fraction = if correct_curvature {
                params::DATA_NOISE_TARGET_FRACTION_CORRECTED
            } else {
                params::DATA_NOISE_TARGET_FRACTION
            };
            let target = fraction * contrast_grey / noise.max(1e-12);
            let (s, i) = (deblur_sigma.unwrap_or(0.0), psf.deblur_iterations);
            (0..=60)
                .map(|k| k as f64 * 0.05)
                .find(|&ds| deblur::noise_gain(s, i, ds) <= target)
                .unwrap_or(3.0)
        }
    };
    psf.data_smoothing_sigma_vox = smoothing;
    let mut model;
    let cores_from_deblurred =
        p.bubble_cores_from_deblurred && deblur_sigma.is_some() && psf_trusted;
    let cost = if deblur_sigma.is_some() || smoothing > 0.0 {
        // Data term on the deblurred (and/or lightly smoothed) image; its own histogram gives
        // the class widths. The image is turned into the cost in place.
        progress.begin("segment: deblur and data term", 0);
        let mut data = match deblur_sigma {
            Some(s) => deblur::van_cittert(volume.data.view(), s, iters),
            None => filter::gaussian_filter(volume.data.view(), 0.0),
        };
        filter::gaussian_filter_in_place(&mut data, smoothing);
        if correct_curvature {
            // Blur left in `data`: the smoothing, plus a PSF that was not deconvolved.
            let undeconvolved = match deblur_sigma {
                Some(_) => 0.0,
                None => wanted.unwrap_or(0.0),
            };
            let m2 = smoothing * smoothing + undeconvolved * undeconvolved;
            if m2 > 0.0 {
                progress.begin("segment: curvature correction", 0);
                curvature::correct_smoothing_bias(&mut data, m2, m2, p.curvature_sigma_vox);
                psf.curvature_correction = Some(CurvatureCorrectionUsed {
                    curvature_sigma_vox: p.curvature_sigma_vox,
                    blur_variance_vox2: m2,
                });
            }
        }
        if cores_from_deblurred {
            // Bubble and liquid cores from the pre-smoothed deblurred and corrected image, where
            // small bubbles reach their true darkness (the models keep the raw pre-smoothed
            // histogram). The correction also darkens the flat-bottomed centres of dark ice
            // grains a little, so cores must lie deeper below the ice mean there
            // (`bubbles::DEBLURRED_CORE_MIN_DEPTH_FRACTION`).
            smoothed.assign(&data);
            filter::gaussian_filter_in_place(&mut smoothed, p.bubble_smoothing_sigma_vox);
        }
        let (dlo, dhi) = grey::value_range(data.view())?;
        let h_data = grey::histogram(data.view(), dlo, dhi.max(dlo + 1e-3), p.histogram_bins);
        model = mixture::fit_grey_model(&h_smoothed, &h_data, p.sample_kind, &p.class_decision)?;
        if cores_from_deblurred {
            // The bubble-core threshold is in units of the noise of the image the cores are found
            // on: deconvolution, data smoothing and pre-smoothing, composed exactly.
            let s = deblur_sigma.unwrap_or(0.0);
            let pre = (smoothing * smoothing + p.bubble_smoothing_sigma_vox.powi(2)).sqrt();
            model.smoothed_std = noise * deblur::noise_gain(s, psf.deblur_iterations, pre);
        }
        apply_cost_table(&mut data, &model, dlo, dhi);
        data
    } else {
        model = mixture::fit_grey_model(&h_smoothed, &h_raw, p.sample_kind, &p.class_decision)?;
        let mut cost = Array3::<f32>::zeros(volume.data.dim());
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
        cost
    };
    let smoothed = model.impregnated.then_some(smoothed);
    Ok(DataTerm {
        model,
        cost,
        smoothed,
        psf,
        cores_from_deblurred,
    })
}

/// Entries of the tabulated data cost (linear interpolation between them).
const COST_TABLE_ENTRIES: usize = 1 << 16;

/// Replaces every grey value `g ∈ [lo, hi]` by `model.ice_cost(g)`, tabulated on
/// [`COST_TABLE_ENTRIES`] points and interpolated linearly (the cost is a smooth function of the
/// grey value; the interpolation error is below 1e-4 nats for σ ≥ 30 grey units over a 65 536
/// unit range), instead of one logarithm and exponential per voxel.
fn apply_cost_table(data: &mut Array3<f32>, model: &GreyModel, lo: f32, hi: f32) {
    let (lo, hi) = (lo as f64, (hi as f64).max(lo as f64 + 1e-3));
    let step = (hi - lo) / (COST_TABLE_ENTRIES - 1) as f64;
    let table: Vec<f32> = (0..COST_TABLE_ENTRIES)
        .map(|i| model.ice_cost(lo + i as f64 * step) as f32)
        .collect();
    let inv = (1.0 / step) as f32;
    let lo = lo as f32;
    let last = COST_TABLE_ENTRIES - 2;
    data.par_mapv_inplace(|g| {
        let x = ((g - lo) * inv).max(0.0);
        let i = (x as usize).min(last);
        let t = (x - i as f32).min(1.0);
        table[i] + t * (table[i + 1] - table[i])
    });
}

/// Runs the `segment` stage on a grey-level volume (u8, u16 or f32; isotropic voxels).
///
/// Errors: empty, constant or non-finite volumes, anisotropic voxels. Deterministic: same bits for any thread count.
pub fn run<T: GreyValue>(
    volume: &Volume<T>,
    params: &ValidSegmentParams,
    progress: &dyn Progress,
) -> Result<SegmentOutput, SegmentError> {
    run_view(&volume.view(), params, progress)
}

/// [`run`] on borrowed grey levels (e.g. a numpy array, without a copy). Any strides work;
/// C order (`(z, y, x)`, x fastest) is the fast one.
pub fn run_view<T: GreyValue>(
    volume: &VolumeView<'_, T>,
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
    let DataTerm {
        model,
        mut cost,
        smoothed,
        psf,
        cores_from_deblurred,
    } = data_term_view(volume, params, progress)?;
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
        let min_depth_fraction = if cores_from_deblurred {
            bubbles::DEBLURRED_CORE_MIN_DEPTH_FRACTION
        } else {
            bubbles::BUBBLE_CORE_MIN_DEPTH_FRACTION
        };
        let cores = bubbles::find_cores(
            smoothed,
            &model,
            p.bubble_min_voxels,
            p.bubble_core_threshold_std,
            min_depth_fraction,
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
            progress.begin("segment: bubble distance", 0);
            let d = bubbles::bubble_distance(&cores);
            progress.begin("segment: partial-volume rule", 0);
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
    progress.begin("segment: shell remnants", 0);
    let mut shell_components = 0;
    let mut components = None;
    if let Some(d) = &bubble_dist {
        let (removed, left) = bubbles::remove_shell_remnants(&mut ice, d, p.partial_volume_gap_vox);
        shell_components = removed;
        components = Some(left);
    }
    progress.begin("segment: phases and summary", 0);
    let mut phases = Array3::<u8>::zeros((nz, ny, nx));
    let dil = p
        .bubble_dilation_vox
        .unwrap_or(if cores_from_deblurred { 1.0 } else { 1.5 }) as f32;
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
        &phases, &ice, components, voxel_m, model, stats, n_bubbles, n_pv, r_min_vox, contrast,
        beta,
    );
    summary.shell_remnants_removed = shell_components;
    summary.psf = psf;
    Ok(SegmentOutput {
        phases: volume.map_like(phases)?,
        summary,
    })
}

#[allow(clippy::too_many_arguments)]
fn summarise(
    phases: &Array3<u8>,
    ice: &Array3<bool>,
    components: Option<u32>,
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
    let components =
        components.unwrap_or_else(|| label_components(ice.view(), Connectivity::TwentySix).1);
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
        psf: PsfUsed {
            sigma_vox: None,
            estimated_sigma_vox: None,
            fit_rms_residual: None,
            source: String::new(),
            deblur_iterations: 0,
            data_smoothing_sigma_vox: 0.0,
            estimated_snr: None,
            curvature_correction: None,
        },
        solver,
    }
}
