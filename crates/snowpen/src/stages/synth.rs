//! `synth` stage (the demo's source): a synthetic sintered-snow sample from `snowpen-synth`.
//!
//! Writes the CT grey image as the grey volume artifact (u16, the same files as `import`, so
//! later stages do not care where the volume came from) and the ground truth:
//! `truth_phases.npy`, `truth_labels.npy` (+ `.json` geometry) and `truth_bonds.json`.

use super::StageDecl;
use crate::artifacts;
use crate::cache::{Resolved, StageContext};
use crate::config::Config;
use crate::pipeline::BuildContext;
use anyhow::{Context, Result};
use serde_json::{json, Value};
use snowpen_synth::{SynthParams, ValidSynthParams};

/// The `[synth]` parameters of a configuration.
pub fn params(config: &Config) -> Result<SynthParams> {
    super::section_params::<Synth>(config)
}

impl crate::config::SectionKeys for SynthParams {
    const UNSET_KEYS: &'static [(&'static str, &'static str)] = &[];
}

/// The synth stage.
pub struct Synth;

impl StageDecl for Synth {
    const NAME: &'static str = "synth";
    const INPUTS: &'static [&'static str] = &[];
    const OUTPUTS: &'static [&'static str] = &[
        "volume.npy",
        "truth_phases.npy",
        "truth_labels.npy",
        "truth_bonds.json",
    ];
    type Params = SynthParams;
    type Valid = ValidSynthParams;
    fn crate_version() -> u32 {
        snowpen_synth::STAGE_VERSION
    }
    fn check(params: &SynthParams, _: &BuildContext) -> Result<ValidSynthParams> {
        params.check().context("section [synth]")
    }
    fn run(valid: &ValidSynthParams, _inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let sample = snowpen_synth::generate(valid, ctx.progress)?;
        let dir = ctx.out_dir;
        artifacts::volume::write(dir, &sample.ct.grey)?;
        artifacts::truth::write(
            dir,
            &sample.ct.phases,
            &sample.micro.labels,
            &sample.micro.bonds,
        )?;
        Ok(json!({
            "shape_zyx": sample.ct.grey.shape(),
            "voxel_size_m": sample.ct.grey.voxel_size_m,
            "grains": sample.micro.grains.len(),
            "bonds": sample.micro.bonds.len(),
            "bubbles": sample.ct.bubbles.len(),
        }))
    }
}
