//! Parameters of the `segment` stage (linfa style: `SegmentParams` → `check()` → valid params).

use serde::{Deserialize, Serialize};

use crate::deblur::PsfSetting;
use crate::mixture::ClassDecision;
use crate::tv::TvOptions;
use crate::SegmentError;

/// Effective resolution used when `min_feature_radius_um` is not set [voxels]: 0, no area prior
/// (v4). On the 256³ synthetic benchmark (RG, DF, FC × SNR 2, 4, 8) r_min 0 and 0.25 voxel
/// misclassify the same mean fraction (1.58 vs 1.57 %), and r_min 0 keeps 1.6–2.1 % more of the
/// DF and FC surface area (SSA error at SNR 4 −3.7 / −4.3 % instead of −5.5 / −6.4 %):
/// the smoothing of the data image is already the noise regulariser (docs/segmentation.md §4).
pub const DEFAULT_MIN_FEATURE_RADIUS_VOX: f64 = 0.0;

/// Automatic data smoothing: target standard deviation of the noise left in the image the data
/// term reads, as a fraction of the ice/pore grey contrast (chosen on the 128³ synthetic sweeps
/// at SNR 2, 4, 8: it gives σ ≈ 1.3, 0.9 and 0.7 voxel there after a 2-step deconvolution).
pub const DATA_NOISE_TARGET_FRACTION: f64 = 1.0 / 12.0;

/// The same target when the curvature correction will undo the smoothing's displacement: with
/// the bias gone more smoothing pays (128³ sweeps of v3 at SNR 4 and 8, targets 1/12, 1/13,
/// 1/14, 1/16: 1/14 gives σ ≈ 1.0 and 0.75 voxel and misclassifies 3–7 % fewer voxels on RG
/// and FC, DF ±0.7 %; docs/segmentation.md §7). Without the correction (SNR < 3 with an
/// estimated PSF) more smoothing only shrinks more, and [`DATA_NOISE_TARGET_FRACTION`] stays.
pub const DATA_NOISE_TARGET_FRACTION_CORRECTED: f64 = 1.0 / 14.0;

/// With the PSF estimated from the image (`psf = "auto"`), the curvature correction is applied
/// only at an estimated SNR of at least this: below it the PSF estimate runs high (30–60 % at
/// SNR 2, docs/segmentation.md §2), the too-wide deconvolution already pushes curved interfaces
/// outwards by `(σ_est² − σ_true²) H`, and undoing the smoothing's inward shift on top of it
/// swelled convex ice (DF 256³ at SNR 2: density +5.0 % with the correction, −0.8 % without).
pub const CURVATURE_CORRECTION_MIN_SNR: f64 = 3.0;

/// What fills the pores (decides which main grey class is ice; see [`crate::mixture`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SampleKind {
    /// Ice is the minority main class (valid below ~460 kg m⁻³): darker minority → impregnated,
    /// brighter minority → dry.
    #[default]
    Auto,
    /// Pores filled with a liquid brighter than ice (and air bubbles darker than ice).
    Impregnated,
    /// Pores filled with air, darker than ice: two classes.
    Dry,
}

/// Parameters of [`crate::run`]. Every field has a documented default (`SegmentParams::default()`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentParams {
    /// Effective resolution [µm]: radius of the thinnest ice cylinder (neck, branch) — and of
    /// the thinnest pore channel — the segmentation keeps; smaller ones are removed by the area
    /// prior. Sets β = r_min·ΔD/2 (science.md §1.2; `docs/segmentation.md`). Default `None` =
    /// [`DEFAULT_MIN_FEATURE_RADIUS_VOX`] (0: no area prior, voxel-wise decision).
    pub min_feature_radius_um: Option<f64>,
    /// What fills the pores (user hint for the class roles). Default `Auto`.
    pub sample_kind: SampleKind,
    /// Class-count decision thresholds and EM cap (defaults in [`ClassDecision`]).
    pub class_decision: ClassDecision,
    /// Gaussian σ [voxels] of the smoothing of the image the data term is computed from
    /// (0 = none), applied after the deconvolution. Default `None` = automatic: the smallest σ
    /// (step 0.05 voxel) for which the noise left in the filtered image is at most
    /// [`DATA_NOISE_TARGET_FRACTION`] of the ice/pore contrast ([`DATA_NOISE_TARGET_FRACTION_CORRECTED`]
    /// when the curvature correction applies; noise level from the grey-level
    /// model; noise gain of deconvolution + smoothing by [`crate::deblur::noise_gain`]).
    pub data_smoothing_sigma_vox: Option<f64>,
    /// Undo the interface displacement of the data smoothing ([`crate::curvature`]): the
    /// smoothed image is corrected by `−(σ_ds²/2)·Δ_T u`, with the tangential Laplacian `Δ_T`
    /// measured on a copy smoothed by a further `curvature_sigma_vox`, so curved ice is neither
    /// shrunk nor swollen by the smoothing (density and SSA unbiased). Skipped with an estimated
    /// PSF below [`CURVATURE_CORRECTION_MIN_SNR`]. Default true.
    pub curvature_correction: bool,
    /// Extra Gaussian smoothing [voxels] of the copy the curvature correction measures the
    /// level-set curvature on (the curvature of the grains, not of the noise). Default 1.5.
    pub curvature_sigma_vox: f64,
    /// Point-spread function of the scanner for the blur-aware data term
    /// ([`crate::deblur`]): `"auto"` (estimate the Gaussian width from the image), `"off"`,
    /// `{ sigma_vox = … }` or `{ sigma_um = … }`. Default `Auto`.
    pub psf: PsfSetting,
    /// Van Cittert iterations of the deconvolution the data term reads (0 = no deconvolution).
    /// Default 2.
    pub deblur_iterations: u32,
    /// Histogram bins for the fit (integer types: whole grey values per bin). Default 1024.
    pub histogram_bins: usize,
    /// Gaussian pre-smoothing [voxels] of the volume used to decide the classes and their means,
    /// and to find bubble and liquid cores (the data term reads the deblurred image). Default 1.0.
    pub bubble_smoothing_sigma_vox: f64,
    /// Find the bubble and liquid cores on the pre-smoothed *deblurred* (and curvature-corrected)
    /// image instead of the pre-smoothed raw one, when a deconvolution was applied with a PSF
    /// that is trusted (as for the curvature correction: given, or estimated at SNR ≥
    /// [`CURVATURE_CORRECTION_MIN_SNR`]; at SNR 2 the over-sharpened noisy image gave worse cores,
    /// RG 256³ 1.89 → 2.10 % misclassified): small bubbles
    /// reach their true darkness there, so fewer partial-volume shells around them survive as
    /// false ice (128³ SNR 4: errors within 3 voxels of a bubble 0.11 → 0.03–0.05 % of the
    /// voxels, ice components halved). Default true.
    pub bubble_cores_from_deblurred: bool,
    /// Bubble-core threshold: smoothed grey below ice mean − this × smoothed std. Default 3.0.
    pub bubble_core_threshold_std: f64,
    /// Bubble cores (26-connected) smaller than this many voxels are noise, not bubbles. Default 27.
    pub bubble_min_voxels: u32,
    /// Pore voxels within this distance [voxels] of a bubble core are bubble (phase 2). Default
    /// `None` = automatic: 1.0 when the cores come from the deblurred image
    /// (`bubble_cores_from_deblurred`; they are then nearly the whole bubble: 128³ SNR 4,
    /// three-phase misclassification 2.10 / 2.80 / 2.62 % with 1.5, 1.55 / 2.12 / 2.06 % with
    /// 1.0 on RG / DF / FC, bubble recall 0.98 either way, 0.5 drops it to 0.77), else 1.5 (the
    /// v1–v2 value for cores on the blurred image). A plain number sets it.
    pub bubble_dilation_vox: Option<f64>,
    /// Partial-volume rule: a voxel with a bubble core at distance `d_b`, a liquid core at
    /// `d_l` on the opposite side (angle > 135°) and `d_b + d_l ≤` this [voxels] is a
    /// bubble/liquid mixture, not ice: its data term is set to favour pore. 0 disables. Default 3.5.
    pub partial_volume_gap_vox: f64,
    /// Primal–dual solver options (defaults in [`TvOptions`]).
    pub solver: TvOptions,
}

impl Default for SegmentParams {
    fn default() -> Self {
        Self {
            min_feature_radius_um: None,
            sample_kind: SampleKind::Auto,
            class_decision: ClassDecision::default(),
            data_smoothing_sigma_vox: None,
            curvature_correction: true,
            curvature_sigma_vox: 1.5,
            psf: PsfSetting::Auto,
            deblur_iterations: 2,
            histogram_bins: 1024,
            bubble_smoothing_sigma_vox: 1.0,
            bubble_cores_from_deblurred: true,
            bubble_core_threshold_std: 3.0,
            bubble_min_voxels: 27,
            bubble_dilation_vox: None,
            partial_volume_gap_vox: 3.5,
            solver: TvOptions::default(),
        }
    }
}

/// Parameters that passed [`SegmentParams::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidSegmentParams(pub(crate) SegmentParams);

impl ValidSegmentParams {
    /// The checked parameters.
    pub fn get(&self) -> &SegmentParams {
        &self.0
    }
}

fn bad(name: &'static str, problem: String) -> SegmentError {
    SegmentError::BadParameter { name, problem }
}

impl SegmentParams {
    /// Checks every range; the error names the field, the expected range and the value found.
    pub fn check(&self) -> Result<ValidSegmentParams, SegmentError> {
        if let Some(r) = self.min_feature_radius_um {
            if !(r.is_finite() && r >= 0.0) {
                return Err(bad(
                    "min_feature_radius_um",
                    format!("expected a finite value ≥ 0 µm, got {r}"),
                ));
            }
        }
        let d = &self.class_decision;
        if !(d.min_peak_prominence.is_finite() && (0.0..=1.0).contains(&d.min_peak_prominence)) {
            return Err(bad(
                "class_decision.min_peak_prominence",
                format!("expected 0..=1, got {}", d.min_peak_prominence),
            ));
        }
        if !(d.min_bubble_weight.is_finite() && (0.0..0.5).contains(&d.min_bubble_weight)) {
            return Err(bad(
                "class_decision.min_bubble_weight",
                format!("expected 0 ≤ w < 0.5, got {}", d.min_bubble_weight),
            ));
        }
        if !(d.min_bubble_separation_std.is_finite() && d.min_bubble_separation_std >= 0.0) {
            return Err(bad(
                "class_decision.min_bubble_separation_std",
                format!("expected ≥ 0, got {}", d.min_bubble_separation_std),
            ));
        }
        if d.em_max_iterations == 0 {
            return Err(bad(
                "class_decision.em_max_iterations",
                "expected ≥ 1, got 0".into(),
            ));
        }
        if !(16..=65536).contains(&self.histogram_bins) {
            return Err(bad(
                "histogram_bins",
                format!("expected 16..=65536, got {}", self.histogram_bins),
            ));
        }
        if !(self.bubble_smoothing_sigma_vox.is_finite()
            && (0.0..=10.0).contains(&self.bubble_smoothing_sigma_vox))
        {
            return Err(bad(
                "bubble_smoothing_sigma_vox",
                format!(
                    "expected 0..=10 voxels, got {}",
                    self.bubble_smoothing_sigma_vox
                ),
            ));
        }
        if let Some(ds) = self.data_smoothing_sigma_vox {
            if !(ds.is_finite() && (0.0..=5.0).contains(&ds)) {
                return Err(bad(
                    "data_smoothing_sigma_vox",
                    format!("expected 0..=5 voxels, got {ds}"),
                ));
            }
        }
        if !(self.curvature_sigma_vox.is_finite()
            && (0.0..=5.0).contains(&self.curvature_sigma_vox))
        {
            return Err(bad(
                "curvature_sigma_vox",
                format!("expected 0..=5 voxels, got {}", self.curvature_sigma_vox),
            ));
        }
        if !(self.bubble_core_threshold_std.is_finite() && self.bubble_core_threshold_std >= 0.0) {
            return Err(bad(
                "bubble_core_threshold_std",
                format!(
                    "expected a finite value ≥ 0, got {}",
                    self.bubble_core_threshold_std
                ),
            ));
        }
        if let Some(d) = self.bubble_dilation_vox {
            if !(d.is_finite() && (0.0..=10.0).contains(&d)) {
                return Err(bad(
                    "bubble_dilation_vox",
                    format!("expected 0..=10 voxels, got {d}"),
                ));
            }
        }
        if !(self.partial_volume_gap_vox.is_finite()
            && (0.0..=10.0).contains(&self.partial_volume_gap_vox))
        {
            return Err(bad(
                "partial_volume_gap_vox",
                format!(
                    "expected 0..=10 voxels, got {}",
                    self.partial_volume_gap_vox
                ),
            ));
        }
        match self.psf {
            PsfSetting::SigmaVox(v) | PsfSetting::SigmaUm(v) if !(v.is_finite() && v >= 0.0) => {
                return Err(bad(
                    "psf",
                    format!("expected a finite PSF standard deviation ≥ 0, got {v}"),
                ));
            }
            PsfSetting::SigmaVox(v) if v > crate::deblur::MAX_PSF_SIGMA_VOX => {
                return Err(bad(
                    "psf",
                    format!(
                        "expected sigma_vox ≤ {} voxels, got {v}",
                        crate::deblur::MAX_PSF_SIGMA_VOX
                    ),
                ));
            }
            _ => {}
        }
        if self.deblur_iterations > 50 {
            return Err(bad(
                "deblur_iterations",
                format!("expected 0..=50, got {}", self.deblur_iterations),
            ));
        }
        let s = &self.solver;
        if s.max_iterations == 0 {
            return Err(bad("solver.max_iterations", "expected ≥ 1, got 0".into()));
        }
        if s.check_every == 0 {
            return Err(bad("solver.check_every", "expected ≥ 1, got 0".into()));
        }
        if !(s.gap_tolerance.is_finite() && s.gap_tolerance >= 0.0) {
            return Err(bad(
                "solver.gap_tolerance",
                format!("expected a finite value ≥ 0, got {}", s.gap_tolerance),
            ));
        }
        if !(s.initial_primal_step.is_finite() && s.initial_primal_step > 0.0) {
            return Err(bad(
                "solver.initial_primal_step",
                format!("expected a finite value > 0, got {}", s.initial_primal_step),
            ));
        }
        if s.block_core_vox < 8 {
            return Err(bad(
                "solver.block_core_vox",
                format!("expected ≥ 8 voxels, got {}", s.block_core_vox),
            ));
        }
        Ok(ValidSegmentParams(self.clone()))
    }
}
