//! `segment` stage: `snowpen_segment::run` on the source volume (u8, u16 or f32 grey levels).
//!
//! Writes `phases.npy` (u8: 0 pore, 1 ice, 2 bubble) + `phases.json` (geometry) and
//! `summary.json` (phase fractions, density, grey-level model, solver statistics) and
//! `segment_slice.png` (the middle z-slice: grey image, and the phases drawn on it).

use super::{boxed, version};
use crate::cache::{Resolved, Stage, StageContext};
use crate::config::{canonical_value, Config};
use crate::pipeline::BuildContext;
use crate::store;
use anyhow::{bail, Context, Result};
use serde_json::Value;
use snowpen_core::Volume;
use snowpen_segment::{GreyValue, SegmentOutput, SegmentParams, ValidSegmentParams};
use std::path::Path;

/// File name of the stage's slice figure (grey image and phases of the middle z-slice).
pub const SLICE_FIGURE: &str = "segment_slice.png";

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

impl SegmentStage {
    /// Segments `volume`; also returns its middle z-slice (row-major y, x) as f32 for the figure.
    fn segment<T: GreyValue>(
        &self,
        volume: &Volume<T>,
        ctx: &StageContext,
    ) -> Result<(SegmentOutput, Vec<f32>)> {
        let out = snowpen_segment::run(volume, &self.valid, ctx.progress)?;
        let slice = super::middle_z_slice(&volume.data).1;
        Ok((out, slice.into_iter().map(|v| v.to_f32()).collect()))
    }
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
        let (out, grey_slice) = match meta.dtype.as_str() {
            "uint8" => self.segment(&store::read_grid::<u8>(src, "volume", "uint8")?, ctx)?,
            "uint16" => self.segment(&store::read_grid::<u16>(src, "volume", "uint16")?, ctx)?,
            "float32" => self.segment(&store::read_grid::<f32>(src, "volume", "float32")?, ctx)?,
            other => bail!(
                "{}: volume dtype {other} is not supported by segment",
                src.display()
            ),
        };
        store::write_grid(ctx.out_dir, "phases", &out.phases, "uint8")?;
        store::write_report(&ctx.out_dir.join("summary.json"), &out.summary)?;
        let (k, phase_slice, (nz, ny, nx)) = super::middle_z_slice(&out.phases.data);
        snowpen_viz::plot::phase_slice_png(
            &ctx.out_dir.join(SLICE_FIGURE),
            &grey_slice,
            &phase_slice,
            nx,
            ny,
            &format!("segment: slice z = {k} of {nz}; right: ice outline red, air bubbles blue"),
        )?;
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
