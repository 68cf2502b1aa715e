//! `segment` stage: `snowpen_segment::run` on the grey volume (u8, u16 or f32 grey levels).
//!
//! Writes the phases artifact (`phases.npy`, u8: 0 pore, 1 ice, 2 bubble, + geometry),
//! `summary.json` (phase fractions, density, grey-level model, solver statistics) and
//! `segment_slice.png` (the middle z-slice: grey image, and the phases drawn on it).

use super::StageDecl;
use crate::artifacts;
use crate::cache::{Resolved, StageContext};
use crate::config::Config;
use crate::pipeline::BuildContext;
use crate::store;
use anyhow::{Context, Result};
use serde_json::Value;
use snowpen_core::Volume;
use snowpen_segment::{GreyValue, SegmentOutput, SegmentParams, ValidSegmentParams};
use snowpen_volume::AnyVolume;

/// File name of the stage's slice figure (grey image and phases of the middle z-slice).
pub const SLICE_FIGURE: &str = "segment_slice.png";

/// The `[segment]` parameters of a configuration.
pub fn params(config: &Config) -> Result<SegmentParams> {
    super::section_params::<Segment>(config)
}

impl crate::config::SectionKeys for SegmentParams {
    const UNSET_KEYS: &'static [(&'static str, &'static str)] = &[
        (
            "min_feature_radius_um",
            "0 voxels: no area prior, a voxel-wise decision",
        ),
        (
            "data_smoothing_sigma_vox",
            "automatic: the smallest σ that brings the data term's noise to its target",
        ),
        (
            "bubble_dilation_vox",
            "automatic: 1.0 with cores from the deblurred image, else 1.5",
        ),
    ];
}

/// The segment stage.
pub struct Segment;

/// Segments `volume`; also returns its middle z-slice (row-major y, x) as f32 for the figure.
fn segment<T: GreyValue>(
    volume: &Volume<T>,
    valid: &ValidSegmentParams,
    ctx: &StageContext,
) -> Result<(SegmentOutput, Vec<f32>)> {
    let out = snowpen_segment::run(volume, valid, ctx.progress)?;
    let slice = super::middle_z_slice(&volume.data).1;
    Ok((out, slice.into_iter().map(|v| v.to_f32()).collect()))
}

impl StageDecl for Segment {
    const NAME: &'static str = "segment";
    const INPUTS: &'static [&'static str] = &["source"];
    const OUTPUTS: &'static [&'static str] = &["phases.npy", "summary.json", SLICE_FIGURE];
    type Params = SegmentParams;
    type Valid = ValidSegmentParams;
    fn crate_version() -> u32 {
        snowpen_segment::STAGE_VERSION
    }
    fn check(params: &SegmentParams, _: &BuildContext) -> Result<ValidSegmentParams> {
        params.check().context("section [segment]")
    }
    fn run(valid: &ValidSegmentParams, inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let (out, grey_slice) = match artifacts::volume::read(&inputs[0].dir)? {
            AnyVolume::U8(v) => segment(&v, valid, ctx)?,
            AnyVolume::U16(v) => segment(&v, valid, ctx)?,
            AnyVolume::F32(v) => segment(&v, valid, ctx)?,
        };
        artifacts::phases::write(ctx.out_dir, &out.phases)?;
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
