//! Generator parameters (`SynthParams`, `CtParams`) and their validation.
//!
//! Linfa-style: build a [`SynthParams`] (serde, [`Default`] = rounded grains), call
//! [`SynthParams::check`] to get a [`ValidSynthParams`], pass that to [`crate::generate`].

use serde::{Deserialize, Serialize};
use snowpen_core::ICE_DENSITY_KG_M3;

use crate::SynthError;

/// Grain-shape family, loosely following the international snow classification.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Preset {
    /// Rounded grains: unions of 1–3 near-spherical ellipsoids (aspect ≤ 1.4), wide necks.
    #[serde(rename = "RG")]
    Rg,
    /// Decomposed / fragmented particles: smaller, elongated, branched unions of 2–4 prolate
    /// ellipsoids (aspect 1.8–3), narrow necks, low density.
    #[serde(rename = "DF")]
    Df,
    /// Faceted crystals: convex hexagonal plates and prisms (intersections of 8 half-spaces with
    /// jittered face distances), sharp edges.
    #[serde(rename = "FC")]
    Fc,
}

impl Preset {
    /// All presets, in a fixed order.
    pub const ALL: [Preset; 3] = [Preset::Rg, Preset::Df, Preset::Fc];

    /// Short name ("RG", "DF", "FC").
    pub fn name(self) -> &'static str {
        match self {
            Preset::Rg => "RG",
            Preset::Df => "DF",
            Preset::Fc => "FC",
        }
    }
}

/// Parameters of the CT forward model (grey levels, blur, noise, air bubbles).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CtParams {
    /// Grey level of the impregnation liquid (1-chloronaphthalene) in the pores. Default 40000.
    pub grey_liquid: u16,
    /// Grey level of ice. Default 25000 (between bubble and liquid, as in impregnated samples).
    pub grey_ice: u16,
    /// Grey level of trapped air bubbles. Default 8000.
    pub grey_bubble: u16,
    /// Standard deviation of the Gaussian point-spread function \[voxels\]; 0 = no blur. Default 1.0.
    pub psf_sigma_vox: f64,
    /// Signal-to-noise ratio `|grey_liquid − grey_ice| / σ_noise`, with σ_noise the standard
    /// deviation of the additive Gaussian noise (added after the blur, before rounding to u16).
    /// `None` = no noise. Default `Some(6.0)`.
    pub snr: Option<f64>,
    /// Target fraction of the pore volume occupied by air bubbles, in [0, 0.3]. Default 0.02.
    pub bubble_pore_fraction: f64,
    /// Mean bubble radius \[µm\] (log-normal, coefficient of variation 0.3). Default 40.
    pub mean_bubble_radius_um: f64,
    /// Minimum gap between a bubble and the ice \[voxels\] (bubbles lie strictly inside the
    /// pore space). Default 1.0.
    pub bubble_ice_gap_vox: f64,
}

impl Default for CtParams {
    fn default() -> Self {
        Self {
            grey_liquid: 40000,
            grey_ice: 25000,
            grey_bubble: 8000,
            psf_sigma_vox: 1.0,
            snr: Some(6.0),
            bubble_pore_fraction: 0.02,
            mean_bubble_radius_um: 40.0,
            bubble_ice_gap_vox: 1.0,
        }
    }
}

/// Parameters of the synthetic microstructure and its CT image.
///
/// Defaults ([`SynthParams::default`] = [`SynthParams::preset`]`(Preset::Rg)`):
///
/// | field                  | RG    | DF    | FC    |
/// |------------------------|-------|-------|-------|
/// | `shape_zyx_vox`        | 128³  | 128³  | 128³  |
/// | `voxel_size_um`        | 10    | 10    | 10    |
/// | `density_kg_m3`        | 300   | 150   | 280   |
/// | `mean_grain_radius_um` | 100   | 60    | 110   |
/// | `grain_radius_cv`      | 0.25  | 0.3   | 0.25  |
/// | `neck_radius_ratio`    | 0.45  | 0.35  | 0.4   |
/// | `max_overlap_fraction` | 0.08  | 0.08  | 0.08  |
/// | `smoothing_sigma_vox`  | 1.0   | 0.7   | 0.0   |
/// | `seed`                 | 1     | 1     | 1     |
/// | `ct`                   | [`CtParams::default`] |||
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthParams {
    /// Grain-shape family.
    pub preset: Preset,
    /// Grid shape `[nz, ny, nx]` \[voxels\].
    pub shape_zyx_vox: [usize; 3],
    /// Voxel edge \[µm\] (isotropic).
    pub voxel_size_um: f64,
    /// Snow density \[kg m⁻³\] = ice volume fraction × 917. Supported 50–500 (tested 100–450).
    pub density_kg_m3: f64,
    /// Mean equivalent-sphere radius of the grain bodies \[µm\] (radius of the sphere of the same
    /// volume, before the overlaps with neighbours are shared out).
    pub mean_grain_radius_um: f64,
    /// Coefficient of variation of the (log-normal) equivalent radius, in [0, 1].
    pub grain_radius_cv: f64,
    /// Mean ratio of the neck radius to the smaller grain's extent towards its neighbour at the
    /// attachment, in (0, 0.9]; jittered ±25 % per bond.
    pub neck_radius_ratio: f64,
    /// Largest fraction of a new grain's volume that may overlap grains already placed, in
    /// (0, 0.5]; relaxed automatically (×1.25, up to 0.5) when placement stalls at high density.
    pub max_overlap_fraction: f64,
    /// Neck rounding: Gaussian blur σ \[voxels\] of the ice indicator, re-thresholded so that the
    /// ice volume equals the requested one exactly; 0 = no smoothing.
    pub smoothing_sigma_vox: f64,
    /// Seed of all random streams (ChaCha8).
    pub seed: u64,
    /// CT forward model.
    pub ct: CtParams,
}

impl Default for SynthParams {
    fn default() -> Self {
        Self::preset(Preset::Rg)
    }
}

impl SynthParams {
    /// Default parameters of a preset (table in the type docs).
    pub fn preset(preset: Preset) -> Self {
        let (density, radius, cv, neck, smooth) = match preset {
            Preset::Rg => (300.0, 100.0, 0.25, 0.45, 1.0),
            Preset::Df => (150.0, 60.0, 0.3, 0.35, 0.7),
            Preset::Fc => (280.0, 110.0, 0.25, 0.4, 0.0),
        };
        Self {
            preset,
            shape_zyx_vox: [128, 128, 128],
            voxel_size_um: 10.0,
            density_kg_m3: density,
            mean_grain_radius_um: radius,
            grain_radius_cv: cv,
            neck_radius_ratio: neck,
            max_overlap_fraction: 0.08,
            smoothing_sigma_vox: smooth,
            seed: 1,
            ct: CtParams::default(),
        }
    }

    /// Validates every field; returns the parameters the generator accepts.
    pub fn check(&self) -> Result<ValidSynthParams, SynthError> {
        fn bad(name: &'static str, expected: &str, found: impl std::fmt::Debug) -> SynthError {
            SynthError::InvalidParameter {
                name,
                expected: expected.to_string(),
                found: format!("{found:?}"),
            }
        }
        let in_range = |v: f64, lo: f64, hi: f64| v.is_finite() && v >= lo && v <= hi;
        let s = self.shape_zyx_vox;
        if s.iter().any(|&n| !(8..=2048).contains(&n)) {
            return Err(bad("shape_zyx_vox", "every axis in 8..=2048 voxels", s));
        }
        if !in_range(self.voxel_size_um, 1e-3, 1e5) {
            return Err(bad(
                "voxel_size_um",
                "a finite value in [0.001, 1e5] µm",
                self.voxel_size_um,
            ));
        }
        if !in_range(self.density_kg_m3, 50.0, 500.0) {
            return Err(bad(
                "density_kg_m3",
                "a value in [50, 500] kg/m³",
                self.density_kg_m3,
            ));
        }
        let r_vox = self.mean_grain_radius_um / self.voxel_size_um;
        let min_side = *s.iter().min().unwrap() as f64;
        if !(r_vox.is_finite() && r_vox >= 2.0 && r_vox <= min_side / 3.0) {
            return Err(bad(
                "mean_grain_radius_um",
                &format!(
                    "between 2 voxels and a third of the smallest side ({:.1}–{:.1} µm)",
                    2.0 * self.voxel_size_um,
                    min_side / 3.0 * self.voxel_size_um
                ),
                self.mean_grain_radius_um,
            ));
        }
        if !in_range(self.grain_radius_cv, 0.0, 1.0) {
            return Err(bad(
                "grain_radius_cv",
                "a value in [0, 1]",
                self.grain_radius_cv,
            ));
        }
        if !(self.neck_radius_ratio.is_finite()
            && self.neck_radius_ratio > 0.0
            && self.neck_radius_ratio <= 0.9)
        {
            return Err(bad(
                "neck_radius_ratio",
                "a value in (0, 0.9]",
                self.neck_radius_ratio,
            ));
        }
        if !(self.max_overlap_fraction.is_finite()
            && self.max_overlap_fraction > 0.0
            && self.max_overlap_fraction <= 0.5)
        {
            return Err(bad(
                "max_overlap_fraction",
                "a value in (0, 0.5]",
                self.max_overlap_fraction,
            ));
        }
        if !in_range(self.smoothing_sigma_vox, 0.0, 5.0) {
            return Err(bad(
                "smoothing_sigma_vox",
                "a value in [0, 5] voxels (0 = off)",
                self.smoothing_sigma_vox,
            ));
        }
        let ct = &self.ct;
        if !in_range(ct.psf_sigma_vox, 0.0, 5.0) {
            return Err(bad(
                "ct.psf_sigma_vox",
                "a value in [0, 5] voxels",
                ct.psf_sigma_vox,
            ));
        }
        if let Some(snr) = ct.snr {
            if !(snr.is_finite() && snr > 0.0) {
                return Err(bad(
                    "ct.snr",
                    "a finite value > 0 (or none for no noise)",
                    snr,
                ));
            }
            if ct.grey_liquid == ct.grey_ice {
                return Err(bad(
                    "ct.grey_liquid",
                    "a level different from ct.grey_ice (the SNR is defined by their contrast)",
                    ct.grey_liquid,
                ));
            }
        }
        if !in_range(ct.bubble_pore_fraction, 0.0, 0.3) {
            return Err(bad(
                "ct.bubble_pore_fraction",
                "a value in [0, 0.3]",
                ct.bubble_pore_fraction,
            ));
        }
        let rb = ct.mean_bubble_radius_um / self.voxel_size_um;
        if ct.bubble_pore_fraction > 0.0 && !(rb.is_finite() && rb >= 1.0 && rb <= min_side / 4.0) {
            return Err(bad(
                "ct.mean_bubble_radius_um",
                "between 1 voxel and a quarter of the smallest side",
                ct.mean_bubble_radius_um,
            ));
        }
        if !in_range(ct.bubble_ice_gap_vox, 0.0, 10.0) {
            return Err(bad(
                "ct.bubble_ice_gap_vox",
                "a value in [0, 10] voxels",
                ct.bubble_ice_gap_vox,
            ));
        }
        Ok(ValidSynthParams(self.clone()))
    }
}

/// Parameters that passed [`SynthParams::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidSynthParams(SynthParams);

impl ValidSynthParams {
    /// The checked parameters.
    pub fn params(&self) -> &SynthParams {
        &self.0
    }

    /// Voxel edge \[m\].
    pub fn voxel_m(&self) -> f64 {
        self.0.voxel_size_um * 1e-6
    }

    /// Requested ice volume fraction (density / 917).
    pub fn ice_fraction(&self) -> f64 {
        self.0.density_kg_m3 / ICE_DENSITY_KG_M3
    }

    /// Mean grain equivalent radius \[voxels\].
    pub fn mean_grain_radius_vox(&self) -> f64 {
        self.0.mean_grain_radius_um / self.0.voxel_size_um
    }
}

impl std::ops::Deref for ValidSynthParams {
    type Target = SynthParams;
    fn deref(&self) -> &SynthParams {
        &self.0
    }
}
