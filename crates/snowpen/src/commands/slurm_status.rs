//! The status of the Slurm arrays of a run directory (`snowpen status`), sweeps' and studies'
//! alike: each variant's (run's) state from the cache, its task record and the queue (`squeue`,
//! when there is one).

use super::slurm::*;
use super::sweep::VariantStatus;
use super::sweep_parts::{read_task_record, sweep_layout, SweepLayout};
use crate::cache::Cache;
use anyhow::{Context, Result};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// State of one variant of an array, read from the cache, the task records and the queue.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum VariantState {
    /// Every stage cached and fresh.
    Done,
    /// A process (on any machine sharing the workdir) holds the lock of one of its stages, or
    /// its array task is running.
    Running,
    /// Its array task is waiting in the queue.
    Queued,
    /// Its task ran and recorded a failure.
    Failed,
    /// Stopped before the end (killed, time limit): a DEM checkpoint is kept; a rerun resumes.
    Interrupted,
    /// Invalid parameters (never runs).
    Invalid,
    /// Not run yet.
    Missing,
}

/// One variant's line of `snowpen status`.
#[derive(Debug, Clone, Serialize)]
pub struct VariantLine {
    /// 1-based variant number (a study's run number: its row in `study_runs.csv`).
    pub variant: usize,
    /// The state.
    pub state: VariantState,
    /// The Slurm job (array job_task) that ran or runs it, if known.
    pub job: Option<String>,
    /// Error of a failed or invalid variant.
    pub error: Option<String>,
    /// The kept checkpoint directory of an unfinished stage, if there is one.
    pub checkpoint: Option<PathBuf>,
}

/// One array of `snowpen status`.
#[derive(Debug, Clone, Serialize)]
pub struct ArrayStatus {
    /// `sweep` or `study`.
    pub kind: &'static str,
    /// The array directory.
    pub dir: PathBuf,
    /// The recorded jobs (role, id, submission time).
    pub jobs: Vec<(String, String, String)>,
    /// Per variant (per run of a study).
    pub variants: Vec<VariantLine>,
}

/// Recorded jobs of an array directory.
pub fn read_jobs(dir: &Path) -> Result<Vec<(String, String, String)>> {
    let p = dir.join(JOBS);
    if !p.exists() {
        return Ok(Vec::new());
    }
    let text =
        std::fs::read_to_string(&p).with_context(|| format!("cannot read {}", p.display()))?;
    Ok(text
        .lines()
        .filter_map(|l| {
            let mut f = l.split('\t');
            Some((
                f.next()?.to_string(),
                f.next()?.to_string(),
                f.next().unwrap_or_default().to_string(),
            ))
        })
        .collect())
}

/// Array task states in the queue (`squeue`), by task index: `None` if squeue is not available.
fn queued_tasks(job: &str) -> Option<Vec<(usize, String)>> {
    let out = std::process::Command::new("squeue")
        .args(["-h", "-r", "-j", job, "-o", "%K %t"])
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    Some(
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| {
                let (k, t) = l.trim().split_once(' ')?;
                Some((k.parse().ok()?, t.to_string()))
            })
            .collect(),
    )
}

/// The array directories (`array-*` holding a plan) under `parent`, sorted.
fn array_dirs(parent: &Path) -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = match std::fs::read_dir(parent) {
        Ok(rd) => rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("array-"))
                    && p.join(PLAN).exists()
            })
            .collect(),
        Err(_) => Vec::new(),
    };
    dirs.sort();
    dirs
}

/// The state of every sweep array of `workdir` (`sweeps/array-*`; `snowpen status`).
pub fn array_status(workdir: &Path) -> Result<Vec<ArrayStatus>> {
    let dirs = array_dirs(&workdir.join("sweeps"));
    if dirs.is_empty() {
        return Ok(Vec::new());
    }
    let (cache, _) = Cache::open(workdir)?;
    let mut out = Vec::new();
    for dir in dirs {
        let plan = ArrayPlan::load(&dir)?;
        let config = crate::config::Config::from_toml_str(&plan.record.config_toml)?;
        let layout = sweep_layout(&config, &plan.record.source, workdir, &plan.sets)?;
        out.push(status_of("sweep", dir, &layout, plan.batch, &cache)?);
    }
    Ok(out)
}

/// The state of every study array of `workdir` (`studies/array-*`; `snowpen status`): per run
/// (setting-major, the rows of `study_runs.csv`), read as for a sweep's variants from the
/// cache, the tasks' records and the queue. The study is the text recorded when the array was
/// written, so editing the file afterwards does not change what is reported.
pub fn study_array_status(workdir: &Path) -> Result<Vec<ArrayStatus>> {
    let dirs = array_dirs(&workdir.join("studies"));
    if dirs.is_empty() {
        return Ok(Vec::new());
    }
    let (cache, _) = Cache::open(workdir)?;
    let mut out = Vec::new();
    for dir in dirs {
        let plan = StudyArrayPlan::load(&dir)?;
        let study = super::study::parse_study(&plan.text, &plan.file)
            .with_context(|| format!("study array {}", dir.display()))?;
        let layout = super::study::study_runs_layout(study, workdir)
            .with_context(|| format!("study array {}", dir.display()))?;
        out.push(status_of("study", dir, &layout, plan.batch, &cache)?);
    }
    Ok(out)
}

/// The state of each variant (run) of one array, `batch` variants per task: from the cache
/// (fresh stages: done; a held stage lock: running; a kept checkpoint: interrupted), the task
/// records in `dir/tasks/` (failed, the job that ran it) and the queue of the last recorded
/// array job (queued, running).
fn status_of(
    kind: &'static str,
    dir: PathBuf,
    layout: &SweepLayout,
    batch: usize,
    cache: &Cache,
) -> Result<ArrayStatus> {
    let jobs = read_jobs(&dir)?;
    let queue = jobs
        .iter()
        .rev()
        .find(|(r, _, _)| r == "variants")
        .and_then(|(_, id, _)| queued_tasks(id).map(|q| (id.clone(), q)));
    let mut variants = Vec::new();
    for (i, v) in layout.variants.iter().enumerate() {
        let n = i + 1;
        let record = read_task_record(&dir, n)?;
        let task = (n - 1) / batch.max(1) + 1;
        let in_queue = queue
            .as_ref()
            .and_then(|(id, q)| q.iter().find(|(k, _)| *k == task).map(|(_, t)| (id, t)));
        let mut line = VariantLine {
            variant: n,
            state: VariantState::Missing,
            job: record.as_ref().and_then(|r| r.slurm_job.clone()),
            error: None,
            checkpoint: None,
        };
        match v {
            Err(e) => {
                line.state = VariantState::Invalid;
                line.error = Some(e.clone());
            }
            Ok(lines) if lines.iter().all(|l| l.fresh) => line.state = VariantState::Done,
            Ok(lines) => {
                let locked = lines.iter().filter(|l| !l.fresh).any(|l| {
                    l.key
                        .as_ref()
                        .is_some_and(|k| cache.is_locked(&l.stage, k).unwrap_or(false))
                });
                line.checkpoint = lines.iter().find_map(|l| {
                    let dir = cache.partial_dir(&l.stage, l.key.as_ref()?);
                    let ck = dir.join(snowpen_penetration::run::files::CHECKPOINT_DIR);
                    std::fs::read_dir(&ck)
                        .is_ok_and(|mut d| d.next().is_some())
                        .then_some(dir)
                });
                let checkpoint = line.checkpoint.is_some();
                if let Some((id, t)) = in_queue {
                    line.job = Some(format!("{id}_{task}"));
                    line.state = if t == "R" || t == "CG" {
                        VariantState::Running
                    } else {
                        VariantState::Queued
                    };
                }
                if locked {
                    line.state = VariantState::Running;
                } else if line.state == VariantState::Missing {
                    if let Some(r) = record
                        .as_ref()
                        .filter(|r| r.row.status == VariantStatus::Failed)
                    {
                        line.state = VariantState::Failed;
                        line.error = r.row.error.clone();
                    } else if checkpoint {
                        line.state = VariantState::Interrupted;
                    }
                }
            }
        }
        variants.push(line);
    }
    Ok(ArrayStatus {
        kind,
        dir,
        jobs,
        variants,
    })
}

/// Human-readable form of [`array_status`].
pub fn format_array_status(arrays: &[ArrayStatus]) -> String {
    let mut out = String::new();
    for a in arrays {
        let count = |s: VariantState| a.variants.iter().filter(|v| v.state == s).count();
        let _ = writeln!(
            out,
            "{} array {}: {} {}: {} done, {} running, {} queued, {} failed, {} interrupted, {} not run, {} invalid",
            a.kind,
            a.dir.display(),
            a.variants.len(),
            if a.kind == "study" { "runs" } else { "variants" },
            count(VariantState::Done),
            count(VariantState::Running),
            count(VariantState::Queued),
            count(VariantState::Failed),
            count(VariantState::Interrupted),
            count(VariantState::Missing),
            count(VariantState::Invalid),
        );
        for (role, id, t) in &a.jobs {
            let _ = writeln!(out, "  job {role:<8} {id:<10} submitted {t}");
        }
        for v in &a.variants {
            let state = serde_json::to_value(v.state)
                .ok()
                .and_then(|s| s.as_str().map(String::from))
                .unwrap_or_default();
            let _ = writeln!(
                out,
                "  #{:<4} {state:<11} {}{}{}",
                v.variant,
                v.job.as_deref().unwrap_or("-"),
                v.checkpoint
                    .as_deref()
                    .map(|c| format!("  checkpoint {}", c.display()))
                    .unwrap_or_default(),
                v.error
                    .as_deref()
                    .map(|e| format!("  {e}"))
                    .unwrap_or_default()
            );
        }
    }
    out
}
