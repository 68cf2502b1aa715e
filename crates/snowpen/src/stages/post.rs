//! `post` stage: SMP-style analysis of the simulated curve with `snowpen-smp` (the same
//! analysis `snowpen smp` runs on measured `.pnt` files): samples CSV, shot-noise CSV, P2015 and
//! CR2020 density/SSA CSVs and a profile plot, named `simulated_*`.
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
        store::write_report(&ctx.out_dir.join("post_report.json"), &info)?;
        Ok(info)
    }
}
