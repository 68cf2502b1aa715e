//! Shared fixtures of the DEM integration tests: a 1 mm ice sphere and the contact parameters
//! the analytic cases use.
#![allow(dead_code)]

use snowpen_dem::DemParams;
use std::f64::consts::PI;

/// Sphere radius of the analytic cases [m].
pub const R: f64 = 1e-3;
/// Ice density [kg m⁻³].
pub const RHO: f64 = 917.0;
/// Young's modulus [Pa].
pub const E: f64 = 1e9;

/// Mass of one sphere of radius [`R`] and density [`RHO`] [kg].
pub fn mass() -> f64 {
    4.0 / 3.0 * PI * R.powi(3) * RHO
}

/// Parameters with E = [`E`], no gravity, the given Cundall damping and Coulomb friction.
pub fn params(damping: f64, friction: f64) -> DemParams {
    DemParams {
        young_modulus_pa: E,
        damping,
        gravity_m_per_s2: [0.0; 3],
        friction_coefficient: friction,
        ..DemParams::default()
    }
}
