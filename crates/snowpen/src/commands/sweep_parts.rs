//! A sweep in parts, for a batch system (see [`super::slurm`]): `--only shared` computes the
//! stages every variant shares, `--only 3,5-7` runs some variants (each recording a
//! [`TaskRecord`]), `--collect` gathers the parts into the same table as a local sweep; plus the
//! layout and plan of a sweep before anything runs.

use super::sweep::{
    expand_sweep, open_sweeps_dir, prepare, run_shared, run_variants, variant_row, write_sweep_dir,
    SweepRow, SweepSummary, VariantStatus,
};
use crate::config::Config;
use crate::pipeline::{Pipeline, RunOptions, RunSummary, Source, StageReport};
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Which part of a sweep one process runs: the pieces of a sweep split into jobs
/// (`snowpen sweep --only …`, `--collect`; see [`super::slurm`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SweepPart {
    /// Only the stages every variant shares (`--only shared`).
    Shared,
    /// The shared stages (reused) and these variants (1-based numbers), one after another.
    Variants(Vec<usize>),
}

/// Parses `--only`: `shared`, or variant numbers and ranges (`3`, `1-4`, `2,5,7-9`; 1-based).
pub fn parse_part(text: &str, variants: usize) -> Result<SweepPart> {
    let text = text.trim();
    if text == "shared" {
        return Ok(SweepPart::Shared);
    }
    let mut out = Vec::new();
    for piece in text.split(',') {
        let piece = piece.trim();
        let num = |s: &str| -> Result<usize> {
            let n: usize = s.trim().parse().map_err(|_| {
                anyhow::anyhow!(
                    "--only `{text}`: `{s}` is not a variant number (expected `shared`, or numbers and ranges such as 1-4,7)"
                )
            })?;
            if n == 0 || n > variants {
                bail!("--only `{text}`: variant {n} does not exist (the sweep has variants 1–{variants})");
            }
            Ok(n)
        };
        let (a, b) = match piece.split_once('-') {
            Some((a, b)) => (num(a)?, num(b)?),
            None => (num(piece)?, num(piece)?),
        };
        if a > b {
            bail!("--only `{text}`: range {a}-{b} is empty");
        }
        for n in a..=b {
            if !out.contains(&n) {
                out.push(n);
            }
        }
    }
    Ok(SweepPart::Variants(out))
}

/// What one array task left for the collect job: `<array dir>/tasks/<variant>.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TaskRecord {
    /// The variant's table row, exactly as a local sweep makes it.
    pub row: SweepRow,
    /// Its full run summary (`None` if it failed).
    pub run: Option<RunSummary>,
    /// `SLURM_JOB_ID` (and array job and task) of the process that ran it, if any.
    pub slurm_job: Option<String>,
    /// Host it ran on.
    pub host: String,
    /// When it finished (UTC).
    pub finished_utc: String,
}

/// File names inside an array directory written by [`super::slurm`].
pub mod array_files {
    /// Per-variant records of the tasks ([`super::TaskRecord`]).
    pub const TASKS: &str = "tasks";
    /// The shared job's stage reports (what it computed or reused).
    pub const SHARED: &str = "shared.json";
}

fn task_record_path(array_dir: &Path, variant: usize) -> PathBuf {
    array_dir
        .join(array_files::TASKS)
        .join(format!("{variant}.json"))
}

/// Reads the record variant `variant` (1-based) left in `array_dir`, if any.
pub fn read_task_record(array_dir: &Path, variant: usize) -> Result<Option<TaskRecord>> {
    let p = task_record_path(array_dir, variant);
    if !p.exists() {
        return Ok(None);
    }
    crate::store::read_json(&p).map(Some)
}

/// Writes the record of variant `variant` (1-based; a study's run) into `array_dir/tasks/`,
/// with this process's Slurm job, host and time.
pub(super) fn write_task_record(
    array_dir: &Path,
    variant: usize,
    row: SweepRow,
    run: Option<RunSummary>,
) -> Result<()> {
    let record = TaskRecord {
        row,
        run,
        slurm_job: slurm_job_env(),
        host: host_name(),
        finished_utc: crate::cache::utc_now_rfc3339(),
    };
    let tasks = array_dir.join(array_files::TASKS);
    std::fs::create_dir_all(&tasks)
        .with_context(|| format!("cannot create {}", tasks.display()))?;
    crate::cache::write_atomic(
        &task_record_path(array_dir, variant),
        serde_json::to_string_pretty(&record)?.as_bytes(),
    )
}

fn slurm_job_env() -> Option<String> {
    let get = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
    match (get("SLURM_ARRAY_JOB_ID"), get("SLURM_ARRAY_TASK_ID")) {
        (Some(a), Some(t)) => Some(format!("{a}_{t}")),
        _ => get("SLURM_JOB_ID"),
    }
}

/// Host name of this machine (for the task records).
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

/// What [`sweep_part`] did: per variant run, its number and whether it finished.
#[derive(Debug, Clone, Serialize)]
pub struct PartSummary {
    /// The shared stages (as run or reused by this process).
    pub shared_stages: Vec<StageReport>,
    /// Variant numbers (1-based) run and their status.
    pub variants: Vec<(usize, VariantStatus)>,
}

/// Runs one part of a sweep (an array task, or the shared job) in `workdir` and leaves records
/// in `array_dir` for [`sweep_collect`]:
/// - [`SweepPart::Shared`]: computes or reuses the shared stages, records what it did;
/// - [`SweepPart::Variants`]: reuses the shared stages (reported as the shared job did them, so
///   the collected table is the one a local sweep writes), then runs each listed variant
///   with every core of this process, writing `tasks/<variant>.json` after each.
///
/// Cached stages are reused, so a re-run (a requeued task, a re-submission) computes only what
/// is missing, and an interrupted DEM resumes from its checkpoint.
pub fn sweep_part(
    base: &Config,
    source: &Source,
    workdir: &Path,
    sets: &[String],
    array_dir: &Path,
    part: &SweepPart,
    quiet: bool,
) -> Result<PartSummary> {
    let prep = prepare(base, source, workdir, sets)?;
    let mut shared = run_shared(&prep, quiet)?;
    let shared_path = array_dir.join(array_files::SHARED);
    let which = match part {
        SweepPart::Shared => {
            let reports: Vec<StageReport> = shared.iter().map(StageReport::from_outcome).collect();
            crate::cache::write_atomic(
                &shared_path,
                serde_json::to_string_pretty(&reports)?.as_bytes(),
            )?;
            return Ok(PartSummary {
                shared_stages: reports,
                variants: Vec::new(),
            });
        }
        SweepPart::Variants(v) => v,
    };
    // Report the shared stages as the shared job did them (computed there, reused here).
    if shared_path.exists() {
        let by_job: Vec<StageReport> = crate::store::read_json(&shared_path)?;
        for o in &mut shared {
            if let Some(r) = by_job
                .iter()
                .find(|r| r.stage == o.resolved.stage && r.key == o.resolved.key)
            {
                o.action = r.action;
                o.reasons = r.reasons.clone();
            }
        }
    }
    let threads = rayon::current_num_threads().max(1);
    let mut done = Vec::new();
    for &n in which {
        let i = n - 1;
        let result = if prep.prepared[i].is_ok() {
            run_variants(&prep, &shared, &[i], 1, threads, quiet)?.pop()
        } else {
            None
        };
        let (row, run) = variant_row(&prep, i, result);
        let status = row.status;
        write_task_record(array_dir, n, row, run)?;
        done.push((n, status));
    }
    Ok(PartSummary {
        shared_stages: shared.iter().map(StageReport::from_outcome).collect(),
        variants: done,
    })
}

/// The collect job of a sweep split into jobs: writes the same `sweeps/<time>/` table, plots
/// and JSON as a local [`sweep`], from the tasks' records in `array_dir`. Computes nothing: a
/// variant without a record is taken from the cache if every stage of it is cached and fresh
/// (reused), and is otherwise a failed row saying what is missing.
pub fn sweep_collect(
    base: &Config,
    source: &Source,
    workdir: &Path,
    sets: &[String],
    array_dir: &Path,
    quiet: bool,
) -> Result<SweepSummary> {
    let t0 = Instant::now();
    open_sweeps_dir(workdir)?;
    let prep = prepare(base, source, workdir, sets)?;
    let shared_path = array_dir.join(array_files::SHARED);
    let shared_stages: Vec<StageReport> = if shared_path.exists() {
        crate::store::read_json(&shared_path)?
    } else {
        Vec::new()
    };
    let mut rows = Vec::new();
    let mut runs = Vec::new();
    for i in 0..prep.variants.len() {
        if let Some(rec) = read_task_record(array_dir, i + 1)? {
            rows.push(rec.row);
            runs.push(rec.run);
            continue;
        }
        let result = match &prep.prepared[i] {
            Err(_) => None,
            Ok(p) => {
                let missing: Vec<String> = p
                    .pipeline
                    .status()?
                    .into_iter()
                    .filter(|l| !l.fresh)
                    .map(|l| l.stage)
                    .collect();
                if missing.is_empty() {
                    Some(
                        p.pipeline
                            .run_with(
                                &RunOptions {
                                    quiet: true,
                                    skip_result_links: true,
                                    ..Default::default()
                                },
                                &[],
                            )
                            .map(|(s, _)| (s, 0.0)),
                    )
                } else {
                    Some(Err(anyhow::anyhow!(
                        "its array task left no record and {} {} not cached (the task failed, was cancelled or has not run: see `snowpen status` and the task's log in {})",
                        missing.join(", "),
                        if missing.len() == 1 { "is" } else { "are" },
                        array_dir.join("logs").display()
                    )))
                }
            }
        };
        let (row, run) = variant_row(&prep, i, result);
        rows.push(row);
        runs.push(run);
    }
    if !quiet {
        eprintln!(
            "sweep collect: {} variants from {}",
            rows.len(),
            array_dir.display()
        );
    }
    write_sweep_dir(workdir, rows, runs, shared_stages, 1, 1, t0)
}

/// The shape of a sweep and its cache state, without computing anything (what the Slurm
/// scripts are written from).
#[derive(Debug, Clone, Serialize)]
pub struct SweepLayout {
    /// Stage names of the chain.
    pub stages: Vec<String>,
    /// Number of leading stages every variant shares.
    pub shared: usize,
    /// Per variant (in order): its stages' freshness, or why its parameters are invalid.
    pub variants: Vec<std::result::Result<Vec<crate::pipeline::StatusLine>, String>>,
}

impl SweepLayout {
    /// Whether every shared stage is cached and fresh.
    pub fn shared_fresh(&self) -> bool {
        self.variants
            .iter()
            .flatten()
            .next()
            .is_some_and(|lines| lines.iter().take(self.shared).all(|l| l.fresh))
    }

    /// Variant numbers (1-based) with a stage still to compute (invalid variants excluded).
    pub fn missing(&self) -> Vec<usize> {
        self.variants
            .iter()
            .enumerate()
            .filter(|(_, v)| v.as_ref().is_ok_and(|l| l.iter().any(|l| !l.fresh)))
            .map(|(i, _)| i + 1)
            .collect()
    }
}

/// Checks every variant and tells which stages they share and which are cached.
pub fn sweep_layout(
    base: &Config,
    source: &Source,
    workdir: &Path,
    sets: &[String],
) -> Result<SweepLayout> {
    layout_of(&prepare(base, source, workdir, sets)?)
}

/// [`sweep_layout`] of prepared variants (a sweep's, or a study's runs).
pub(super) fn layout_of(prep: &super::sweep::SweepPrep) -> Result<SweepLayout> {
    let variants = prep
        .prepared
        .iter()
        .map(|p| match p {
            Ok(p) => p.pipeline.status().map_err(|e| format!("{e:#}")),
            Err(e) => Err(e.clone()),
        })
        .collect();
    Ok(SweepLayout {
        stages: prep.step_names.clone(),
        shared: prep.split,
        variants,
    })
}

/// What a sweep would do, per variant (`snowpen sweep --dry-run`).
#[derive(Debug, Clone, Serialize)]
pub struct SweepPlanLine {
    /// Position of the variant (1-based).
    pub variant: usize,
    /// Its overrides (`section.key` → value).
    pub overrides: Vec<(String, String)>,
    /// Why its parameters are invalid, if they are.
    pub error: Option<String>,
    /// Freshness of each stage for this variant (empty if invalid).
    pub stages: Vec<crate::pipeline::StatusLine>,
}

/// Checks every variant and tells, without computing anything, which of its stages are cached
/// and fresh and which would be computed (and why).
pub fn sweep_plan(
    base: &Config,
    source: &Source,
    workdir: &Path,
    sets: &[String],
) -> Result<Vec<SweepPlanLine>> {
    let variants = expand_sweep(sets)?;
    let sources = vec![source.clone(); variants.len()];
    variants_plan(base, workdir, &variants, &sources)
}

/// [`sweep_plan`] for any list of variants, each with its own source (a study's runs).
pub(super) fn variants_plan(
    base: &Config,
    workdir: &Path,
    variants: &[Vec<(String, toml::Value)>],
    sources: &[Source],
) -> Result<Vec<SweepPlanLine>> {
    let mut lines = Vec::new();
    for (i, (v, source)) in variants.iter().zip(sources).enumerate() {
        let mut c = base.clone();
        for (k, val) in v {
            c.set_value(k, val.clone())?;
        }
        let pipeline = Pipeline::new(c, source.clone(), workdir)?;
        let (error, stages) = match pipeline.status() {
            Ok(st) => (None, st),
            Err(e) => (Some(format!("{e:#}")), Vec::new()),
        };
        lines.push(SweepPlanLine {
            variant: i + 1,
            overrides: v
                .iter()
                .map(|(k, val)| (k.clone(), val.to_string()))
                .collect(),
            error,
            stages,
        });
    }
    Ok(lines)
}

/// Human-readable form of a [`sweep_plan`].
pub fn format_sweep_plan(plan: &[SweepPlanLine]) -> String {
    let mut out = String::new();
    for l in plan {
        let name: Vec<String> = l
            .overrides
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        let what = match &l.error {
            Some(e) => format!("invalid: {e}"),
            None => l
                .stages
                .iter()
                .map(|s| {
                    let why: Vec<&str> = s
                        .reasons
                        .iter()
                        .map(String::as_str)
                        .filter(|r| !r.starts_with("waits for"))
                        .collect();
                    if s.fresh {
                        format!("{} cached", s.stage)
                    } else if why.is_empty() {
                        format!("{} to compute", s.stage)
                    } else {
                        format!("{} to compute ({})", s.stage, why.join("; "))
                    }
                })
                .collect::<Vec<_>>()
                .join(", "),
        };
        let _ = writeln!(out, "#{} {}: {what}", l.variant, name.join(" "));
    }
    let computing = plan
        .iter()
        .filter(|l| l.error.is_none() && l.stages.iter().any(|s| !s.fresh))
        .count();
    let invalid = plan.iter().filter(|l| l.error.is_some()).count();
    let _ = writeln!(
        out,
        "{} variants: {computing} with stages to compute, {} fully cached, {invalid} invalid (nothing was run)",
        plan.len(),
        plan.len() - computing - invalid
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_part_takes_shared_numbers_and_ranges_and_refuses_the_rest() {
        assert_eq!(parse_part("shared", 3).unwrap(), SweepPart::Shared);
        assert_eq!(
            parse_part("3,1-2,2", 5).unwrap(),
            SweepPart::Variants(vec![3, 1, 2])
        );
        for (bad, why) in [
            ("0", "does not exist"),
            ("6", "does not exist"),
            ("4-2", "empty"),
            ("x", "not a variant number"),
            ("", "not a variant number"),
        ] {
            let e = parse_part(bad, 5).unwrap_err().to_string();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }
}
