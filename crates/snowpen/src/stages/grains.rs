//! `grains` stage: `snowpen_grains::run` on the segment stage's phases.
//!
//! Writes the grain labels (`grains.npy`, u32, + geometry), the grain table
//! (`grain_props.json`), the bond table (`bonds.json`, and `bonds.csv` for people),
//! `summary.json` and `grains_slice.png` (the labels of the middle z-slice).

use super::StageDecl;
use crate::artifacts;
use crate::cache::{Resolved, StageContext};
use crate::config::Config;
use crate::pipeline::BuildContext;
use crate::store;
use anyhow::{Context, Result};
use serde_json::Value;
use snowpen_grains::{GrainsParams, ValidGrainsParams};

/// File name of the stage's slice figure (grain labels of the middle z-slice).
pub const SLICE_FIGURE: &str = "grains_slice.png";

/// The `[grains]` parameters of a configuration.
pub fn params(config: &Config) -> Result<GrainsParams> {
    super::section_params::<Grains>(config)
}

impl crate::config::SectionKeys for GrainsParams {
    const UNSET_KEYS: &'static [(&'static str, &'static str)] = &[];
}

/// The grains stage.
pub struct Grains;

impl StageDecl for Grains {
    const NAME: &'static str = "grains";
    const INPUTS: &'static [&'static str] = &["segment"];
    const OUTPUTS: &'static [&'static str] = &[
        "grains.npy",
        artifacts::grains::GRAIN_PROPS,
        artifacts::grains::BONDS_JSON,
        artifacts::grains::BONDS_CSV,
        "summary.json",
        SLICE_FIGURE,
    ];
    type Params = GrainsParams;
    type Valid = ValidGrainsParams;
    fn crate_version() -> u32 {
        snowpen_grains::STAGE_VERSION
    }
    fn check(params: &GrainsParams, _: &BuildContext) -> Result<ValidGrainsParams> {
        params.check().context("section [grains]")
    }
    fn run(valid: &ValidGrainsParams, inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let phases = artifacts::phases::read(&inputs[0].dir)?;
        let out = snowpen_grains::run(&phases, valid, ctx.progress)?;
        let dir = ctx.out_dir;
        artifacts::grains::write(dir, &out.labels, &out.grains, &out.bonds)?;
        let (k, slice, (nz, ny, nx)) = super::middle_z_slice(&out.labels.data);
        snowpen_viz::plot::grain_slice_png(
            &dir.join(SLICE_FIGURE),
            &slice,
            nx,
            ny,
            &format!(
                "grains: z = {k} of {nz}, {} grains; split faces black",
                out.grains.len()
            ),
        )?;
        store::write_report(&dir.join("summary.json"), &out.summary)?;
        Ok(serde_json::to_value(&out.summary)?)
    }
}
