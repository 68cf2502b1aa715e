//! `grains` stage: `snowpen_grains::run` on the `phases` grid of the segment stage.
//!
//! Writes `grains.npy` (u32 labels) + `grains.json` (geometry), `grain_props.json`
//! (`Vec<GrainProps>`), `bonds.json` (`Vec<Bond>`), `bonds.csv` (the same, for people),
//! `summary.json` and `grains_slice.png` (the labels of the middle z-slice).

use super::{boxed, version};
use crate::cache::{Resolved, Stage, StageContext};
use crate::config::{canonical_value, Config};
use crate::pipeline::BuildContext;
use crate::store;
use anyhow::{Context, Result};
use serde_json::Value;
use snowpen_core::{Bond, GrainProps, Volume};
use snowpen_grains::{GrainsParams, ValidGrainsParams};
use std::fmt::Write as _;
use std::path::Path;

/// File name of the stage's slice figure (grain labels of the middle z-slice).
pub const SLICE_FIGURE: &str = "grains_slice.png";

/// The `[grains]` parameters of a configuration.
pub fn params(config: &Config) -> Result<GrainsParams> {
    config.section("grains")
}

/// The grains stage.
pub struct GrainsStage {
    params: GrainsParams,
    valid: ValidGrainsParams,
}

/// Builds the stage (parameters checked now).
pub fn build(ctx: &BuildContext) -> Result<Box<dyn Stage>> {
    let params = params(ctx.config)?;
    let valid = params.check().context("section [grains]")?;
    boxed(GrainsStage { params, valid })
}

/// Reads the grain labels stored by this stage.
pub fn read_labels(dir: &Path) -> Result<Volume<u32>> {
    store::read_grid(dir, "grains", "uint32")
}

/// Reads the grain table stored by this stage.
pub fn read_grain_props(dir: &Path) -> Result<Vec<GrainProps>> {
    store::read_json(&dir.join("grain_props.json"))
}

/// Reads the bond table stored by this stage.
pub fn read_bonds(dir: &Path) -> Result<Vec<Bond>> {
    store::read_json(&dir.join("bonds.json"))
}

/// The bond table as CSV (units in the column names).
pub fn bonds_csv(bonds: &[Bond]) -> String {
    let mut s = String::from(
        "a,b,area_m2,centroid_x_m,centroid_y_m,centroid_z_m,normal_x,normal_y,normal_z,neck_radius_m\n",
    );
    for b in bonds {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{}",
            b.a,
            b.b,
            b.area_m2,
            b.centroid_m[0],
            b.centroid_m[1],
            b.centroid_m[2],
            b.normal[0],
            b.normal[1],
            b.normal[2],
            b.neck_radius_m
        );
    }
    s
}

impl Stage for GrainsStage {
    fn name(&self) -> &str {
        "grains"
    }
    fn version(&self) -> u32 {
        version(snowpen_grains::STAGE_VERSION)
    }
    fn params(&self) -> Value {
        canonical_value(&self.params).unwrap_or(Value::Null)
    }
    fn run(&self, inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let phases = super::segment::read_phases(&inputs[0].dir)?;
        let out = snowpen_grains::run(&phases, &self.valid, ctx.progress)?;
        let dir = ctx.out_dir;
        store::write_grid(dir, "grains", &out.labels, "uint32")?;
        store::write_json(&dir.join("grain_props.json"), &out.grains)?;
        store::write_json(&dir.join("bonds.json"), &out.bonds)?;
        std::fs::write(dir.join("bonds.csv"), bonds_csv(&out.bonds))
            .with_context(|| format!("cannot write {}", dir.join("bonds.csv").display()))?;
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
