//! `packing` stage: `snowpen_packing::run` on the grains stage's labels, grain table and bonds.
//!
//! Writes the packing artifact (the directory form of `snowpen_packing::write_packing`:
//! `spheres.csv`, `bonds.csv`, `clumps.csv`, `bond_pairs.csv`, `lost_bonds.csv`; exact round
//! trip) and `report.json`.

use super::StageDecl;
use crate::artifacts;
use crate::cache::{Resolved, StageContext};
use crate::config::Config;
use crate::pipeline::BuildContext;
use crate::store;
use anyhow::{Context, Result};
use serde_json::Value;
use snowpen_packing::{PackingInput, PackingParams, ValidPackingParams};

/// The `[packing]` parameters of a configuration.
pub fn params(config: &Config) -> Result<PackingParams> {
    super::section_params::<PackingStage>(config)
}

impl crate::config::SectionKeys for PackingParams {
    const UNSET_KEYS: &'static [(&'static str, &'static str)] = &[(
        "min_grain_volume_vox",
        "the volume of a ball of radius r_min_vox, 4/3·π·r_min_vox³; 0 = off",
    )];
}

/// The packing stage.
pub struct PackingStage;

impl StageDecl for PackingStage {
    const NAME: &'static str = "packing";
    const INPUTS: &'static [&'static str] = &["grains"];
    const OUTPUTS: &'static [&'static str] = &[
        "spheres.csv",
        "bonds.csv",
        "clumps.csv",
        "bond_pairs.csv",
        "report.json",
    ];
    type Params = PackingParams;
    type Valid = ValidPackingParams;
    fn crate_version() -> u32 {
        snowpen_packing::STAGE_VERSION
    }
    fn check(params: &PackingParams, _: &BuildContext) -> Result<ValidPackingParams> {
        params.check().context("section [packing]")
    }
    fn run(valid: &ValidPackingParams, inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let g = &inputs[0].dir;
        let labels = artifacts::grains::read_labels(g)?;
        let grains = artifacts::grains::read_grain_props(g)?;
        let bonds = artifacts::grains::read_bonds(g)?;
        let input = PackingInput {
            labels: &labels,
            grains: &grains,
            bonds: &bonds,
        };
        let out = snowpen_packing::run(&input, valid, ctx.progress)?;
        artifacts::packing::write(ctx.out_dir, &out.packing)?;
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
