//! `packing` stage: `snowpen_packing::run` on the grains stage's labels, grain table and bonds.
//!
//! Writes the packing directory form of `snowpen_packing::write_packing` (`spheres.csv`,
//! `bonds.csv`, `clumps.csv`, `bond_pairs.csv`, `lost_bonds.csv`; exact round trip) and
//! `report.json`.

use super::{boxed, version};
use crate::cache::{Resolved, Stage, StageContext};
use crate::config::{canonical_value, Config};
use crate::pipeline::BuildContext;
use crate::store;
use anyhow::{Context, Result};
use serde_json::Value;
use snowpen_core::Packing;
use snowpen_packing::{PackingInput, PackingParams, ValidPackingParams};
use std::path::Path;

/// The `[packing]` parameters of a configuration.
pub fn params(config: &Config) -> Result<PackingParams> {
    config.section("packing")
}

/// The packing stage.
pub struct PackingStage {
    params: PackingParams,
    valid: ValidPackingParams,
}

/// Builds the stage (parameters checked now).
pub fn build(ctx: &BuildContext) -> Result<Box<dyn Stage>> {
    let params = params(ctx.config)?;
    let valid = params.check().context("section [packing]")?;
    boxed(PackingStage { params, valid })
}

/// Reads the packing stored by this stage (or by `penetrate`'s external import).
pub fn read(dir: &Path) -> Result<Packing> {
    snowpen_packing::read_packing(dir)
        .with_context(|| format!("cannot read the packing in {}", dir.display()))
}

impl Stage for PackingStage {
    fn name(&self) -> &str {
        "packing"
    }
    fn version(&self) -> u32 {
        version(snowpen_packing::STAGE_VERSION)
    }
    fn params(&self) -> Value {
        canonical_value(&self.params).unwrap_or(Value::Null)
    }
    fn run(&self, inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let g = &inputs[0].dir;
        let labels = super::grains::read_labels(g)?;
        let grains = super::grains::read_grain_props(g)?;
        let bonds = super::grains::read_bonds(g)?;
        let input = PackingInput {
            labels: &labels,
            grains: &grains,
            bonds: &bonds,
        };
        let out = snowpen_packing::run(&input, &self.valid, ctx.progress)?;
        snowpen_packing::write_packing(ctx.out_dir, &out.packing)?;
        store::write_report(&ctx.out_dir.join("report.json"), &out.report)?;
        let r = &out.report;
        Ok(serde_json::json!({
            "spheres": r.sphere_count,
            "clumps": out.packing.clumps.len(),
            "bonds": out.packing.bonds.len(),
            "lost_bonds": out.packing.lost_bonds.len(),
        }))
    }
}
