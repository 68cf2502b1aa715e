//! Synthetic sintered snow with ground truth, and a three-phase CT forward model.
//!
//! Every image stage of snowpen measures its accuracy against this crate's ground truth, and the
//! `demo` command runs on its samples. One call, [`generate`], gives:
//! - the **microstructure** ([`Microstructure`]): ice mask, grain labels (every ice voxel
//!   labelled, each grain one 26-connected component), the true bonds (grain pairs with their
//!   neck area measured on the label interface with the rim-corrected Cauchy–Crofton estimator
//!   of `snowpen_core::interfaces`, the same one the grains stage uses);
//! - a **CT scan** ([`CtScan`]): the true phase grid (0 pore liquid, 1 ice, 2 air bubble) and a
//!   u16 grey image with Gaussian PSF blur and Gaussian noise at a chosen SNR.
//!
//! Grains are random rounded bodies (unions of 1–4 ellipsoids) or faceted plates/prisms, placed
//! by random sequential addition so that each new grain is sintered to a neighbour through a
//! neck narrower than the grains ([`microstructure`] explains the algorithm, `docs/synth.md`
//! the model and its measured statistics). Everything is deterministic from
//! [`SynthParams::seed`] (ChaCha8 streams) and independent of the rayon thread count.
//!
//! ```
//! use snowpen_synth::{generate, Preset, SynthParams};
//! let mut p = SynthParams::preset(Preset::Rg);
//! p.shape_zyx_vox = [48, 48, 48];
//! p.mean_grain_radius_um = 80.0;
//! let sample = generate(&p.check()?, &snowpen_core::NoProgress)?;
//! assert_eq!(sample.ct.grey.shape(), [48, 48, 48]);
//! assert!(sample.micro.grains.len() > 5);
//! # Ok::<(), snowpen_synth::SynthError>(())
//! ```
#![warn(missing_docs)]

mod blur;
pub mod bonds;
pub mod ct;
mod error;
pub mod microstructure;
mod params;
mod shape;
pub mod stats;

pub use blur::gaussian_blur;
pub use bonds::measure_bonds;
pub use ct::{simulate_ct, Bubble, CtReport, CtScan};
pub use error::SynthError;
pub use microstructure::{generate_microstructure, GenerationReport, Microstructure, TrueGrain};
pub use params::{CtParams, Preset, SynthParams, ValidSynthParams};
pub use stats::SampleStats;

use snowpen_core::Progress;

/// Version of the generator's output; bump whenever the same parameters give different bytes.
pub const STAGE_VERSION: u32 = 2;

/// A synthetic sample: ground-truth microstructure and its simulated CT scan.
#[derive(Debug, Clone)]
pub struct SynthSample {
    /// The parameters it was generated from.
    pub params: SynthParams,
    /// Ice mask, grain labels, grains and true bonds.
    pub micro: Microstructure,
    /// True phases and grey image.
    pub ct: CtScan,
}

/// Generates a microstructure and its CT scan (same as [`generate_microstructure`] followed by
/// [`simulate_ct`]).
pub fn generate(
    params: &ValidSynthParams,
    progress: &dyn Progress,
) -> Result<SynthSample, SynthError> {
    let micro = generate_microstructure(params, progress)?;
    progress.begin("synth: CT forward model", 0);
    let ct = simulate_ct(&micro, params)?;
    Ok(SynthSample {
        params: params.params().clone(),
        micro,
        ct,
    })
}

/// Parameters of the committed fixture `fixtures/synth64/`: 64³ rounded grains, voxel 10 µm,
/// 300 kg/m³, mean grain radius 60 µm, seed 2026, default CT model (SNR 6, PSF σ 1 voxel,
/// 2 % of the pore volume in air bubbles of mean radius 40 µm).
pub fn synth64_params() -> SynthParams {
    let mut p = SynthParams::preset(Preset::Rg);
    p.shape_zyx_vox = [64, 64, 64];
    p.mean_grain_radius_um = 60.0;
    p.seed = 2026;
    p
}
