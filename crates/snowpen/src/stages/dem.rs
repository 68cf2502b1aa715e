//! `dem` stage: the cone-penetration scene (`snowpen-penetration`) on the packing stage's output.
//!
//! The scene writes its outputs (force log, binned `distance_mm,force_N` curve, broken bonds,
//! displacements, plots, VTU series, summary) and its checkpoints into the stage's scratch
//! directory (`.partial-<key>/`, which survives an interrupted run), so a killed DEM resumes from
//! its last checkpoint; once it completes, the outputs (not the checkpoint) move into the
//! stage's output directory and are committed.

use super::{Adapter, StageDecl};
use crate::artifacts;
use crate::cache::{Resolved, StageContext};
use crate::config::{canonical_value, Config};
use crate::pipeline::{BuildContext, Source};
use crate::store;
use anyhow::{bail, Context, Result};
use serde_json::Value;
use snowpen_core::cpu::pool_cpu_time_s;
use snowpen_core::Packing;
use snowpen_penetration::{self as scene, SceneParams, ValidSceneParams};
use std::path::Path;

/// The `[dem]` parameters of a configuration.
pub fn params(config: &Config) -> Result<SceneParams> {
    super::section_params::<Dem>(config)
}

impl crate::config::SectionKeys for SceneParams {
    const UNSET_KEYS: &'static [(&'static str, &'static str)] = &[
        (
            "probe_radius_m",
            "min(2.5 mm, ¼ of the sample's smaller lateral half-width)",
        ),
        ("probe_apex_radius_m", "1/1000 of the mean sphere radius"),
        ("start_gap_m", "0.05 × the mean sphere radius"),
        ("target_depth_m", "half the (stacked) sample height"),
        (
            "periodic_cell_m",
            "the sphere lateral extents, with lateral_periodic",
        ),
        (
            "active_zone_radius_m",
            "active_zone_radius_factor × the probe radius",
        ),
        (
            "sleep_speed_m_per_s",
            "the DEM's default, 1e-3 × the fastest prescribed speed",
        ),
        (
            "sleep_force_n",
            "the DEM's default, 0.1 × the clump's weight",
        ),
        ("sleep_steps", "the DEM's default, 50"),
        ("sleep_displacement_m", "the force rule (sleep_force_n)"),
        ("mass_scaling_time_step_s", "no mass scaling"),
        ("mass_scaling_step_factor", "no mass scaling"),
        ("verlet_skin_fraction", "the DEM's default, 0.2"),
        ("time_step_s", "time_step_safety × the critical step"),
        (
            "watchdog_max_speed_m_per_s",
            "the DEM's default, 100 × the largest prescribed speed, at least 1 m/s",
        ),
        ("avoid_granular_ratcheting", "the DEM's default, true"),
        (
            "broken_bonds_keep_reference_overlap",
            "the DEM's default, true",
        ),
        ("moment_law", "the DEM's default, false"),
        ("rolling_stiffness_factor", "the DEM's default, 2"),
        ("twisting_stiffness_factor", "the DEM's default, 2"),
        ("stop_after_steps", "run to the end"),
    ];
}

/// The dem stage.
pub struct Dem;

/// Creates the stage from parameters directly (tests, library callers).
pub fn from_params(params: SceneParams) -> Result<Adapter<Dem>> {
    Adapter::new(
        params,
        &BuildContext {
            config: &Config::new(),
            source: &Source::Synth,
        },
    )
}

/// Runs the penetration of `packing` into `ctx`.
/// Returns the manifest's info and the CPU time [s] of the earlier parts' steps of a resumed
/// run (0 when not resumed; None when unknown).
fn penetrate(
    packing: &Packing,
    valid: &ValidSceneParams,
    ctx: &StageContext,
) -> Result<(Value, Option<f64>)> {
    let work = ctx.scratch_dir;
    let summary = scene::run_penetration(packing, valid, work, ctx.progress)?;
    if !summary.completed {
        bail!(
            "the penetration stopped after {} push steps (dem.stop_after_steps); its checkpoint is kept, rerun to continue",
            summary.push_steps
        );
    }
    move_outputs(work, ctx.out_dir)?;
    let mut summary = summary;
    // The files moved: record their names, not their scratch paths.
    for f in &mut summary.files {
        if let Ok(rel) = f.strip_prefix(work) {
            *f = rel.to_path_buf();
        }
    }
    let mut info = store::write_report(&ctx.out_dir.join(scene::run::files::SUMMARY), &summary)?;
    // The manifest (not the deterministic report) keeps the wall time of the DEM steps alone,
    // without assembly and outputs: what a benchmark compares with another code's stepping loop.
    if let Value::Object(m) = &mut info {
        m.insert(STEPS_WALL_TIME_KEY.into(), summary.wall_time_s.into());
    }
    Ok((info, summary.earlier_parts_cpu_time_s))
}

/// Key of the manifest's `info` holding the wall time of the DEM steps [s] (all resumed parts).
pub const STEPS_WALL_TIME_KEY: &str = "steps_wall_time_s";

/// Key of the manifest's `info` holding the CPU time [s] of the stage, summed over the threads
/// that ran it: this computation (assembly, steps, outputs) plus, for a DEM resumed from a
/// checkpoint, the steps of the earlier parts. Absent when a part's CPU time is unknown (a
/// checkpoint written before it was recorded, or no thread CPU clock).
pub const CPU_TIME_KEY: &str = "cpu_time_s";

/// Moves every file and directory of `from` except the checkpoint into `to`.
fn move_outputs(from: &Path, to: &Path) -> Result<()> {
    for e in std::fs::read_dir(from).with_context(|| format!("cannot list {}", from.display()))? {
        let e = e?;
        let name = e.file_name();
        if name == scene::run::files::CHECKPOINT_DIR {
            continue;
        }
        let dst = to.join(&name);
        std::fs::rename(e.path(), &dst)
            .with_context(|| format!("cannot move {} to {}", e.path().display(), dst.display()))?;
    }
    Ok(())
}

impl StageDecl for Dem {
    const NAME: &'static str = "dem";
    const INPUTS: &'static [&'static str] = &["packing"];
    const OUTPUTS: &'static [&'static str] = &[
        scene::run::files::FORCE_LOG,
        scene::run::files::FORCE_BINNED,
        scene::run::files::SUMMARY,
    ];
    type Params = SceneParams;
    type Valid = ValidSceneParams;
    /// The scene's version and the DEM's: `SCENE_VERSION × 100 + snowpen_dem::STAGE_VERSION`.
    fn crate_version() -> u32 {
        scene::SCENE_VERSION * 100 + snowpen_dem::STAGE_VERSION
    }
    fn check(params: &SceneParams, _: &BuildContext) -> Result<ValidSceneParams> {
        params.check().context("section [dem]")
    }
    /// Run control (`SceneParams::run`) is not part of the key.
    fn key(params: &SceneParams, _: &ValidSceneParams) -> Value {
        canonical_value(&params.key_value()).unwrap_or(Value::Null)
    }
    fn run(valid: &ValidSceneParams, inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let packing = artifacts::packing::read(&inputs[0].dir)?;
        let cpu0 = pool_cpu_time_s();
        let (mut info, earlier) = penetrate(&packing, valid, ctx)?;
        if let (Some(a), Some(b), Some(e), Value::Object(m)) =
            (cpu0, pool_cpu_time_s(), earlier, &mut info)
        {
            m.insert(CPU_TIME_KEY.into(), (b - a + e).into());
        }
        Ok(info)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cache::Stage;

    /// The DEM knobs are reachable from `[dem]`, change the stage's key, and the run control
    /// does not; a misspelt key is still refused.
    #[test]
    fn dem_section_reaches_the_dem_knobs_and_keys_without_run_control() {
        let stage = |text: &str| {
            let p = params(&Config::from_toml_str(text).unwrap()).unwrap();
            from_params(p).unwrap()
        };
        let base = stage("[dem]\n");
        let knobs =
            stage("[dem]\nverlet_skin_fraction = 0.3\nmoment_law = true\nsleep_steps = 9\n");
        let dem = knobs.valid().dem();
        assert_eq!(dem.verlet_skin_fraction, 0.3);
        assert!(dem.moment_law);
        assert_eq!(dem.sleep_steps, 9);
        assert_ne!(Stage::params(&knobs), Stage::params(&base));
        let run = stage("[dem]\ncheckpoint_interval_s = 5\nstop_after_steps = 10\n");
        assert_eq!(run.params().run.stop_after_steps, Some(10));
        assert_eq!(Stage::params(&run), Stage::params(&base));
        let e = params(&Config::from_toml_str("[dem]\nverlet_skin = 0.3\n").unwrap()).unwrap_err();
        assert!(
            e.to_string().contains(
                "unknown key `dem.verlet_skin` (did you mean `dem.verlet_skin_fraction`?)"
            ),
            "{e}"
        );
    }
}
