//! `post` stage: SMP-style analysis of the simulated curve with `snowpen-smp` (the same
//! analysis `snowpen smp` runs on measured `.pnt` files): samples CSV, shot-noise CSV, P2015 and
//! CR2020 density/SSA CSVs and a profile plot, named `simulated_*`, and the curve as an SMP
//! `.pnt` file (`simulated.pnt`, see `snowpen_smp::pnt::write_simulated_pnt`).
//!
//! A simulated push is often shorter than the shot-noise window (2.5 mm by default); the stage
//! then writes what it can and says so in `post_report.json` (`analysis_error`) instead of
//! failing the whole run. A push shorter than one SMP spacing (one binned sample) gets no
//! `simulated.pnt`, and the report says why (`pnt_error`).

use super::StageDecl;
use crate::artifacts;
use crate::cache::{Resolved, StageContext};
use crate::config::Config;
use crate::pipeline::BuildContext;
use crate::store;
use anyhow::{Context, Result};
use serde_json::{json, Value};
use snowpen_penetration as scene;
use snowpen_smp::{AnalysisParams, Profile, ValidAnalysisParams};

/// The `[post]` parameters of a configuration.
pub fn params(config: &Config) -> Result<AnalysisParams> {
    super::section_params::<Post>(config)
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

impl crate::config::SectionKeys for AnalysisParams {
    const UNSET_KEYS: &'static [(&'static str, &'static str)] = &[];
}

/// The post stage.
pub struct Post;

impl StageDecl for Post {
    const NAME: &'static str = "post";
    const INPUTS: &'static [&'static str] = &["dem"];
    // `simulated.pnt` is not among them: a push shorter than one SMP spacing has none.
    const OUTPUTS: &'static [&'static str] = &["simulated_samples.csv", "post_report.json"];
    type Params = AnalysisParams;
    type Valid = ValidAnalysisParams;
    fn crate_version() -> u32 {
        snowpen_smp::STAGE_VERSION
    }
    fn check(params: &AnalysisParams, _: &BuildContext) -> Result<ValidAnalysisParams> {
        params.check().context("section [post]")
    }
    fn run(valid: &ValidAnalysisParams, inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let profile = artifacts::force_curve::read(&inputs[0].dir, "simulated")?;
        let info = match snowpen_smp::analyse::analyse_loaded(&profile, ctx.out_dir, valid) {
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
        let mut info = info;
        if profile.distance_mm.len() >= 2 {
            write_pnt(inputs, ctx.out_dir, &profile)?;
        } else {
            // A push shorter than one SMP spacing: an SMP file needs two samples. The run
            // stands; the report says why the file is missing.
            info["pnt_error"] = Value::String(format!(
                "{SIMULATED_PNT} not written: the binned curve has {} sample(s), an SMP .pnt needs at least 2 (push deeper than one smp_spacing_mm)",
                profile.distance_mm.len()
            ));
        }
        store::write_report(&ctx.out_dir.join("post_report.json"), &info)?;
        Ok(info)
    }
}
