//! `segment` stage: `snowpen_segment::run` on the source volume (u8, u16 or f32 grey levels).
//!
//! Writes `phases.npy` (u8: 0 pore, 1 ice, 2 bubble) + `phases.json` (geometry) and
//! `summary.json` (phase fractions, density, grey-level model, solver statistics).

use super::{boxed, version};
use crate::cache::{Resolved, Stage, StageContext};
use crate::config::{canonical_value, Config};
use crate::pipeline::BuildContext;
use crate::store;
use anyhow::{bail, Context, Result};
use serde_json::Value;
use snowpen_core::Volume;
use snowpen_segment::{SegmentParams, ValidSegmentParams};
use std::path::Path;

/// The `[segment]` parameters of a configuration.
pub fn params(config: &Config) -> Result<SegmentParams> {
    config.section("segment")
}

/// The segment stage.
pub struct SegmentStage {
    params: SegmentParams,
    valid: ValidSegmentParams,
}

/// Builds the stage (parameters checked now).
pub fn build(ctx: &BuildContext) -> Result<Box<dyn Stage>> {
    let params = params(ctx.config)?;
    let valid = params.check().context("section [segment]")?;
    boxed(SegmentStage { params, valid })
}

/// Reads the phase grid stored by this stage.
pub fn read_phases(dir: &Path) -> Result<Volume<u8>> {
    store::read_grid(dir, "phases", "uint8")
}

impl Stage for SegmentStage {
    fn name(&self) -> &str {
        "segment"
    }
    fn version(&self) -> u32 {
        version(snowpen_segment::STAGE_VERSION)
    }
    fn params(&self) -> Value {
        canonical_value(&self.params).unwrap_or(Value::Null)
    }
    fn run(&self, inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let src = &inputs[0].dir;
        let meta = store::read_grid_meta(src, "volume")?;
        let out = match meta.dtype.as_str() {
            "uint8" => snowpen_segment::run(
                &store::read_grid::<u8>(src, "volume", "uint8")?,
                &self.valid,
                ctx.progress,
            )?,
            "uint16" => snowpen_segment::run(
                &store::read_grid::<u16>(src, "volume", "uint16")?,
                &self.valid,
                ctx.progress,
            )?,
            "float32" => snowpen_segment::run(
                &store::read_grid::<f32>(src, "volume", "float32")?,
                &self.valid,
                ctx.progress,
            )?,
            other => bail!(
                "{}: volume dtype {other} is not supported by segment",
                src.display()
            ),
        };
        store::write_grid(ctx.out_dir, "phases", &out.phases, "uint8")?;
        store::write_report(&ctx.out_dir.join("summary.json"), &out.summary)?;
        let s = &out.summary;
        Ok(serde_json::json!({
            "fraction_ice": s.fraction_ice,
            "fraction_pore": s.fraction_pore,
            "fraction_bubble": s.fraction_bubble,
            "density_kg_m3": s.density_kg_m3,
            "ssa_m2_per_kg": s.ssa_m2_per_kg,
            "bubbles": s.bubbles,
        }))
    }
}
