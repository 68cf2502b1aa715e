//! Density and SSA regressions on the shot-noise estimates (as in snowmicropyn's
//! `parameterizations`), each with its own window.
//!
//! Inputs per window: F_m = median force [N], L = element size [mm]; `ln` is the natural log.
//! - **P2015** (Proksch et al. 2015; window 2.5 mm, overlap 50 %):
//!   ρ = 420.47 + 102.47 ln F_m − 121.15 ln F_m · L − 169.96 L [kg m⁻³];
//!   l_c = 0.131 + 0.355 L + 0.0291 ln F_m [mm]; SSA = 4 (1 − ρ/917) / l_c × 1000/917 [m² kg⁻¹].
//! - **CR2020** (Calonne, Richter et al. 2020; window 1 mm, overlap 50 %):
//!   ρ = 295.8 + 65.1 ln F_m − 43.2 ln F_m · L + 47.1 L; SSA = 0.57 − 18.56 ln L − 3.66 ln F_m.
//!
//! Windows with a non-positive median force or an undefined L give `None` (an empty CSV field,
//! as pandas writes NaN) instead of a NaN.

use crate::error::Result;
use crate::shotnoise::{shot_noise, ShotNoiseParams, ShotNoiseWindow, SMP_CONE_AREA_MM2};
use serde::{Deserialize, Serialize};

/// Ice density used by the regressions [kg m⁻³].
pub const ICE_DENSITY_KG_M3: f64 = 917.0;

/// A density/SSA parameterisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Parameterization {
    /// Proksch, Löwe & Schneebeli 2015 (JGR Earth Surface 120).
    P2015,
    /// Calonne, Richter et al. 2020 (The Cryosphere 14).
    CR2020,
}

/// Density and SSA of one window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DensitySsa {
    /// Window centre [mm].
    pub distance_mm: f64,
    /// Density [kg m⁻³].
    pub density_kg_m3: Option<f64>,
    /// Specific surface area [m² kg⁻¹].
    pub ssa_m2_per_kg: Option<f64>,
}

impl Parameterization {
    /// All implemented parameterisations.
    pub const ALL: [Parameterization; 2] = [Parameterization::P2015, Parameterization::CR2020];

    /// Short name used in file and column names (`P2015`, `CR2020`).
    pub fn short_name(self) -> &'static str {
        match self {
            Parameterization::P2015 => "P2015",
            Parameterization::CR2020 => "CR2020",
        }
    }

    /// The window the regression was calibrated with.
    pub fn shot_noise_params(self) -> ShotNoiseParams {
        let window_mm = match self {
            Parameterization::P2015 => 2.5,
            Parameterization::CR2020 => 1.0,
        };
        ShotNoiseParams {
            window_mm,
            overlap_percent: 50.0,
            cone_area_mm2: SMP_CONE_AREA_MM2,
        }
    }

    /// Density [kg m⁻³] from the median force [N] and element size [mm].
    pub fn density_kg_m3(self, force_median_n: f64, element_size_mm: f64) -> f64 {
        let (lf, l) = (force_median_n.ln(), element_size_mm);
        match self {
            Parameterization::P2015 => 420.47 + 102.47 * lf - 121.15 * lf * l - 169.96 * l,
            Parameterization::CR2020 => 295.8 + 65.1 * lf - 43.2 * lf * l + 47.1 * l,
        }
    }

    /// SSA [m² kg⁻¹] from density [kg m⁻³], median force [N] and element size [mm].
    pub fn ssa_m2_per_kg(
        self,
        density_kg_m3: f64,
        force_median_n: f64,
        element_size_mm: f64,
    ) -> f64 {
        let (lf, l) = (force_median_n.ln(), element_size_mm);
        match self {
            Parameterization::P2015 => {
                let lc_mm = 0.131 + 0.355 * l + 0.0291 * lf;
                4.0 * (1.0 - density_kg_m3 / ICE_DENSITY_KG_M3) / lc_mm * 1000.0 / ICE_DENSITY_KG_M3
            }
            Parameterization::CR2020 => 0.57 - 18.56 * l.ln() - 3.66 * lf,
        }
    }

    /// Applies the regression to shot-noise windows (computed with [`Self::shot_noise_params`]).
    pub fn apply(self, windows: &[ShotNoiseWindow]) -> Vec<DensitySsa> {
        let finite = |v: f64| v.is_finite().then_some(v);
        windows
            .iter()
            .map(|w| {
                let (density, ssa) = match (w.force_median_n, w.element_size_mm) {
                    (Some(fm), Some(l)) if fm > 0.0 => {
                        let rho = self.density_kg_m3(fm, l);
                        (finite(rho), finite(self.ssa_m2_per_kg(rho, fm, l)))
                    }
                    _ => (None, None),
                };
                DensitySsa {
                    distance_mm: w.distance_mm,
                    density_kg_m3: density,
                    ssa_m2_per_kg: ssa,
                }
            })
            .collect()
    }

    /// Shot-noise windows with this parameterisation's window, then density and SSA.
    pub fn compute(self, distance_mm: &[f64], force_n: &[f64]) -> Result<Vec<DensitySsa>> {
        let p = self.shot_noise_params().check()?;
        Ok(self.apply(&shot_noise(distance_mm, force_n, &p)?))
    }
}
