//! SMP science: measured and simulated SnowMicroPen force–distance signals.
//!
//! - [`pnt`]: reader for SnowMicroPen `.pnt` files; [`profile`]: a force–distance profile and
//!   its `distance_mm,force_N` CSV form;
//! - [`shotnoise`]: windowed Poisson shot-noise estimates (λ, f₀, δ, L; Löwe & van Herwijnen
//!   2012, detrended as in Proksch 2015); [`parameterization`]: P2015 and CR2020 density/SSA;
//!   these reproduce snowmicropyn's golden outputs to 1e-6;
//! - [`markers`]: surface and ground of a profile without markers (snowmicropyn's rules);
//! - [`signal`]: moving average, binning of simulated forces to the SMP spacing, summary stats;
//! - [`output`]: the shot-noise and density/SSA CSV tables;
//! - [`analyse`]: the batch entry point [`analyse_profiles`] behind `snowpen smp` (its figures
//!   are drawn with `snowpen-viz`).
//!
//! Figures and VTK output live in `snowpen-viz`, which knows nothing of this crate; the
//! analysis of simulated penetration runs lives in `snowpen-penetration`.
#![warn(missing_docs)]

pub mod analyse;
pub mod error;
pub mod markers;
pub mod output;
pub mod parameterization;
pub mod pnt;
pub mod profile;
pub mod shotnoise;
pub mod signal;

pub use analyse::{
    analyse_profile, analyse_profiles, AnalysisParams, ProfileReport, ValidAnalysisParams,
};
pub use error::{Result, SmpError};
pub use parameterization::{DensitySsa, Parameterization};
pub use profile::Profile;
pub use shotnoise::{ShotNoiseParams, ShotNoiseWindow};

/// Version of this stage's outputs; bump when any written file changes.
pub const STAGE_VERSION: u32 = 2;
