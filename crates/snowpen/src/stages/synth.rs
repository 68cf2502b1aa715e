//! `synth` stage (the demo's source): a synthetic sintered-snow sample from `snowpen-synth`.
//!
//! Writes the CT grey image as `volume.npy` (u16) + `volume.json` (the same files as `import`, so
//! later stages do not care where the volume came from) and the ground truth:
//! `truth_phases.npy`, `truth_labels.npy` (+ `.json` geometry) and `truth_bonds.json`.

use super::{boxed, version};
use crate::cache::{Resolved, Stage, StageContext};
use crate::config::{canonical_value, Config};
use crate::pipeline::BuildContext;
use crate::store;
use anyhow::{Context, Result};
use serde_json::{json, Value};
use snowpen_synth::{SynthParams, ValidSynthParams};

/// The `[synth]` parameters of a configuration.
pub fn params(config: &Config) -> Result<SynthParams> {
    config.section("synth")
}

/// The synth stage.
pub struct SynthStage {
    params: SynthParams,
    valid: ValidSynthParams,
}

/// Builds the stage (parameters checked now).
pub fn build(ctx: &BuildContext) -> Result<Box<dyn Stage>> {
    let params = params(ctx.config)?;
    let valid = params.check().context("section [synth]")?;
    boxed(SynthStage { params, valid })
}

impl Stage for SynthStage {
    fn name(&self) -> &str {
        "synth"
    }
    fn version(&self) -> u32 {
        version(snowpen_synth::STAGE_VERSION)
    }
    fn params(&self) -> Value {
        canonical_value(&self.params).unwrap_or(Value::Null)
    }
    fn run(&self, _inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let sample = snowpen_synth::generate(&self.valid, ctx.progress)?;
        let dir = ctx.out_dir;
        store::write_grid(dir, "volume", &sample.ct.grey, "uint16")?;
        store::write_grid(dir, "truth_phases", &sample.ct.phases, "uint8")?;
        store::write_grid(dir, "truth_labels", &sample.micro.labels, "uint32")?;
        store::write_json(&dir.join("truth_bonds.json"), &sample.micro.bonds)?;
        Ok(json!({
            "shape_zyx": sample.ct.grey.shape(),
            "voxel_size_m": sample.ct.grey.voxel_size_m,
            "grains": sample.micro.grains.len(),
            "bonds": sample.micro.bonds.len(),
            "bubbles": sample.ct.bubbles.len(),
        }))
    }
}
