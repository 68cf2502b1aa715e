//! `post` stage: SMP-style analysis of the simulated curve with `snowpen-smp` (the same
//! analysis `snowpen smp` runs on measured `.pnt` files): samples CSV, shot-noise CSV, P2015 and
//! CR2020 density/SSA CSVs and a profile plot, named `simulated_*`, and the curve as an SMP
//! `.pnt` file (`simulated.pnt`, see `snowpen_smp::pnt::write_simulated_pnt`).
//!
//! A simulated push is often shorter than the shot-noise window (2.5 mm by default); the stage
//! then writes what it can and says so in `post_report.json` (`analysis_error`) instead of
//! failing the whole run.

use super::{boxed, version};
use crate::cache::{Resolved, Stage, StageContext};
use crate::config::{canonical_value, Config};
use crate::pipeline::BuildContext;
use crate::store;
use anyhow::{Context, Result};
use serde_json::{json, Value};
use snowpen_penetration as scene;
use snowpen_smp::{AnalysisParams, Profile, ValidAnalysisParams};

/// The `[post]` parameters of a configuration.
pub fn params(config: &Config) -> Result<AnalysisParams> {
    config.section("post")
}

/// File name of the simulated curve in SMP format.
pub const SIMULATED_PNT: &str = "simulated.pnt";

/// Writes the simulated curve as `simulated.pnt`: probe speed from the dem stage's parameters
/// (its manifest), tip diameter from its summary (twice the probe radius), a comment naming the
/// dem stage output it came from.
fn write_pnt(inputs: &[Resolved], out_dir: &std::path::Path, profile: &Profile) -> Result<()> {
    let dem = &inputs[0];
    let manifest: Value = store::read_json(&dem.file(crate::cache::MANIFEST))?;
    let summary: Value = store::read_json(&dem.file(scene::run::files::SUMMARY))?;
    let speed_m_s = manifest["params"]["probe_speed_m_per_s"]
        .as_f64()
        .with_context(|| format!("{}: no params.probe_speed_m_per_s", dem.dir.display()))?;
    let radius_m = summary["probe_radius_m"]
        .as_f64()
        .with_context(|| format!("{}: no probe_radius_m in the summary", dem.dir.display()))?;
    let info = snowpen_smp::pnt::SimulatedPntInfo {
        speed_mm_per_s: (speed_m_s * 1e3) as f32,
        tip_diameter_um: (2.0 * radius_m * 1e6).round() as i32,
        comment: format!("snowpen simulation, dem {} (not a measurement)", dem.key),
    };
    snowpen_smp::pnt::write_simulated_pnt(
        &out_dir.join(SIMULATED_PNT),
        &profile.distance_mm,
        &profile.force_n,
        &info,
    )?;
    Ok(())
}

/// The post stage.
pub struct PostStage {
    params: AnalysisParams,
    valid: ValidAnalysisParams,
}

/// Builds the stage (parameters checked now).
pub fn build(ctx: &BuildContext) -> Result<Box<dyn Stage>> {
    let params = params(ctx.config)?;
    let valid = params.check().context("section [post]")?;
    boxed(PostStage { params, valid })
}

impl Stage for PostStage {
    fn name(&self) -> &str {
        "post"
    }
    fn version(&self) -> u32 {
        version(snowpen_smp::STAGE_VERSION)
    }
    fn params(&self) -> Value {
        canonical_value(&self.params).unwrap_or(Value::Null)
    }
    fn run(&self, inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let curve = inputs[0].file(scene::run::files::FORCE_BINNED);
        let loaded = Profile::from_csv(&curve)
            .with_context(|| format!("cannot read {}", curve.display()))?;
        let profile = Profile::from_samples("simulated", loaded.distance_mm, loaded.force_n)?;
        let info = match snowpen_smp::analyse::analyse_loaded(&profile, ctx.out_dir, &self.valid) {
            Ok(report) => {
                let mut v = serde_json::to_value(&report)?;
                if let Value::Object(m) = &mut v {
                    m.remove("files");
                    m.remove("input");
                }
                json!({ "analysis": v, "analysis_error": Value::Null })
            }
            Err(e) => {
                // Keep the samples at least, and say why the rest is missing.
                profile.write_samples_csv(&ctx.out_dir.join("simulated_samples.csv"))?;
                json!({ "analysis": Value::Null, "analysis_error": e.to_string() })
            }
        };
        write_pnt(inputs, ctx.out_dir, &profile)?;
        store::write_report(&ctx.out_dir.join("post_report.json"), &info)?;
        Ok(info)
    }
}
