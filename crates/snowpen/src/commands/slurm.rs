//! A sweep or a study as Slurm jobs over a shared run directory (`snowpen sweep --slurm`,
//! `snowpen study FILE --slurm`, docs/cluster.md). One writer, `write_jobs`, serves both;
//! [`write_array`] (a sweep) and [`write_study_array`] (a study: its shared job computes each
//! realisation's shared stages, its collect job is a plain `snowpen study FILE`) say what to run.
//!
//! [`write_array`] writes, into `<workdir>/sweeps/array-<id>/`, three `sbatch` scripts and a
//! `submit.sh` that submits them with Slurm's own dependencies:
//! 1. `shared.sbatch`: the stages every variant shares (`snowpen sweep --plan DIR --only shared`),
//!    left out when they are cached already;
//! 2. `variants.sbatch`: a job array, one task per variant or per batch of variants
//!    (`--only FIRST-LAST`), after the shared job succeeded (`afterok`), only for the variants
//!    with a stage still to compute (the cache decides; a re-submission runs what is missing);
//! 3. `collect.sbatch`: after every task ended (`afterany`), the table, plots and JSON a local
//!    sweep writes (`--collect`), with failed variants reported as such.
//!
//! Scheduling, queueing, retries and requeueing are Slurm's; snowpen only computes, through the
//! cache, whatever is missing when a task runs. `<id>` is a digest of the run record and the
//! `--set` lists, so the same sweep always maps to the same directory. [`array_status`] reads
//! the cache, the tasks' records and the job ids recorded by `submit.sh` (`jobs.tsv`); it lives in [`super::slurm_status`].

pub use super::slurm_status::{
    array_status, format_array_status, read_jobs, study_array_status, ArrayStatus, VariantLine,
    VariantState,
};
use super::sweep_parts::{sweep_layout, SweepLayout};
use crate::cache::Cache;
use crate::pipeline::RunRecord;
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Name of the plan file in an array directory.
pub const PLAN: &str = "plan.json";
/// Job ids recorded by `submit.sh`: `role<TAB>job id<TAB>UTC time`, one line per job.
pub const JOBS: &str = "jobs.tsv";

/// What the jobs of an array need to run the sweep: `<array dir>/plan.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ArrayPlan {
    /// Digest of `record` and `sets` (the directory is `sweeps/array-<id>`).
    pub id: String,
    /// The run record (source and configuration) the sweep is based on, as at submission.
    pub record: RunRecord,
    /// The `--set` lists of the sweep.
    pub sets: Vec<String>,
    /// Number of variants.
    pub variants: usize,
    /// Variants per array task.
    pub batch: usize,
    /// The run directory (absolute).
    pub workdir: PathBuf,
}

impl ArrayPlan {
    /// Reads `<dir>/plan.json`.
    pub fn load(dir: &Path) -> Result<Self> {
        let p = dir.join(PLAN);
        if !p.exists() {
            bail!(
                "{} is not a sweep array directory ({} missing; it is written by `snowpen sweep --slurm`)",
                dir.display(),
                p.display()
            );
        }
        crate::store::read_json(&p)
    }
}

/// The array directory id of a sweep: 12 hex digits of blake3(record, sets).
pub fn array_id(record: &RunRecord, sets: &[String]) -> Result<String> {
    let doc = serde_json::json!({ "record": record, "sets": sets });
    let text = crate::config::canonical_string(&doc);
    Ok(blake3::hash(text.as_bytes()).to_hex()[..12].to_string())
}

/// Options of [`write_array`].
#[derive(Debug, Clone, Default)]
pub struct SlurmOptions {
    /// Extra or overriding `sbatch` options, long form (`--partition=short`), for every job, or
    /// for one job with a `shared:`, `variants:` or `collect:` prefix. An option with the same
    /// name as a computed one (`--time`, `--mem`, `--cpus-per-task`, …) replaces it.
    pub opts: Vec<String>,
    /// Variants per array task (default 1; ignored with `auto_batch`).
    pub batch: Option<usize>,
    /// Choose the variants per task from the measured variant time ([`auto_batch`]).
    pub auto_batch: bool,
    /// Shell lines run by every job before snowpen (module loads, conda activation, …).
    pub setup: Option<String>,
    /// The snowpen executable the jobs run (default: this one).
    pub exe: Option<PathBuf>,
}

/// Resources of one job.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Resources {
    /// `--cpus-per-task`.
    pub cpus: usize,
    /// `--mem` [MiB].
    pub mem_mib: u64,
    /// `--time` [min].
    pub time_min: u64,
}

/// How the variant tasks' resources were estimated.
#[derive(Debug, Clone, Serialize)]
pub struct Estimate {
    /// Spheres of the shared packing, if it is cached.
    pub spheres: Option<u64>,
    /// Longest DEM + post wall time measured on this packing in the cache [s], if any.
    pub measured_variant_s: Option<f64>,
    /// Largest DEM peak memory measured on this packing [bytes], if any.
    pub measured_peak_bytes: Option<u64>,
    /// Per array task.
    pub task: Resources,
    /// For the shared job and the collect job.
    pub shared: Resources,
    /// For the collect job.
    pub collect: Resources,
    /// What the estimate could not measure (printed for the user).
    pub notes: Vec<String>,
}

/// Time limit margin over the measured wall time of a variant (×).
pub const TIME_MARGIN: f64 = 3.0;
/// Memory margin over the measured peak (×), plus [`MEM_BASE_MIB`].
pub const MEM_MARGIN: f64 = 1.5;
/// Memory added to every estimate [MiB] (the process, the reads of the packing).
pub const MEM_BASE_MIB: u64 = 256;
/// Spheres per CPU of an array task: below this the DEM's second thread gains too little to
/// be worth a core that another task could use (docs/BENCHMARKS.md: 2 threads at 5k spheres
/// take 0.7× the wall time of one, i.e. 1.4× the node time).
pub const SPHERES_PER_CPU: u64 = 50_000;

/// Least measured work per array task that `--slurm-batch auto` aims for when the tasks run in
/// waves [s]: a CPU freed by a task waits for Slurm's next scheduling pass before the next task
/// starts on it (on a default configuration up to `batch_sched_delay`, 3 s; docs/BENCHMARKS.md),
/// which then stays under 5 % of the task.
pub const AUTO_TASK_S: f64 = 60.0;

/// Variants per task of `--slurm-batch auto` for `variants` variants of `variant_s` seconds
/// each (the longest DEM + post measured on the packing) on `slots` tasks at once (the
/// partition's CPUs / the task's CPUs, if known):
/// - every variant in a task of its own if they all run at once (`variants ≤ slots`): one wave,
///   no task waits for another's CPU;
/// - otherwise enough per task that a task runs [`AUTO_TASK_S`] or more, but no fewer tasks than
///   `slots` (an idle CPU costs more than a wait): ⌈AUTO_TASK_S / t⌉ capped at ⌈N / slots⌉;
/// - then the variants spread evenly over the tasks this gives: T = ⌈N / B⌉ tasks of ⌈N / T⌉.
///
/// 1 when nothing is measured (a variant may take hours).
pub fn auto_batch(variants: usize, variant_s: Option<f64>, slots: Option<usize>) -> usize {
    let Some(t) = variant_s.filter(|t| t.is_finite() && *t > 0.0) else {
        return 1;
    };
    if variants == 0 || slots.is_some_and(|p| variants <= p) {
        return 1;
    }
    let mut b = ((AUTO_TASK_S / t).ceil().min(variants as f64) as usize).max(1);
    if let Some(p) = slots.filter(|p| *p > 0) {
        b = b.min(variants.div_ceil(p));
    }
    let tasks = variants.div_ceil(b);
    variants.div_ceil(tasks)
}

/// How many tasks of `cpus` CPUs Slurm can run at once in the partition of `opts` (or the
/// default ones): the largest partition's CPU count (`sinfo -o %C`, the total) / `cpus`. `None`
/// if sinfo does not answer (no Slurm here).
fn partition_slots(opts: &SlurmOptions, cpus: usize) -> Option<usize> {
    let partition = opts.opts.iter().rev().find_map(|o| {
        let o = o.strip_prefix("variants:").unwrap_or(o);
        o.strip_prefix("--partition=").map(str::to_string)
    });
    let mut cmd = std::process::Command::new("sinfo");
    cmd.args(["-h", "-o", "%C"]);
    if let Some(p) = &partition {
        cmd.args(["-p", p]);
    }
    let out = cmd.stderr(std::process::Stdio::null()).output().ok()?;
    if !out.status.success() {
        return None;
    }
    // Lines `allocated/idle/other/total`, one per partition.
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.trim().rsplit('/').next()?.parse::<usize>().ok())
        .max()
        .filter(|&total| total > 0)
        .map(|total| (total / cpus.max(1)).max(1))
}

/// The variants per task of `opts` for `layout` (`--slurm-batch N`, or `auto` from what the cache
/// measured), with a note for the user when the choice was made or looks costly.
fn choose_batch(
    opts: &SlurmOptions,
    cache: &Cache,
    layout: &SweepLayout,
    noun: &str,
) -> Result<(usize, Option<String>)> {
    let n = layout.variants.len();
    let one = noun.trim_end_matches('s');
    let est = estimate(cache, layout, 1);
    let measured = est.measured_variant_s;
    if opts.auto_batch {
        let slots = measured.and_then(|_| partition_slots(opts, est.task.cpus));
        let b = auto_batch(n, measured, slots);
        let note = match measured {
            Some(t) => format!(
                "--slurm-batch auto: {b} {noun} per task ({} tasks of about {:.0} s: a {one} took {t:.2} s here; {}; aim: one wave, or tasks of {AUTO_TASK_S:.0} s or more)",
                n.div_ceil(b),
                b as f64 * t,
                match slots {
                    Some(p) => format!("{p} tasks at once in the partition"),
                    None => "the partition's size unknown (no sinfo)".into(),
                }
            ),
            None => format!(
                "--slurm-batch auto: 1 {one} per task (no DEM of this packing is cached, nothing to go by)"
            ),
        };
        return Ok((b, Some(note)));
    }
    let b = batch_of(opts)?;
    let note = match measured {
        Some(t) if b == 1 && n > 1 && t < AUTO_TASK_S / 2.0 => Some(format!(
            "a {one} took {t:.2} s here: if the tasks run in waves, much of the node's time goes to waiting for Slurm's scheduler (up to batch_sched_delay, 3 s by default, per task; docs/cluster.md); consider --slurm-batch auto"
        )),
        _ => None,
    };
    Ok((b, note))
}

/// Estimates the resources of the jobs from what the cache measured (docs/cluster.md):
/// - task time: [`TIME_MARGIN`] × batch × the longest DEM + post wall time cached on this
///   packing, + 5 min start-up, at least 10 min; 4 h per variant when nothing is measured;
/// - task memory: [`MEM_MARGIN`] × the largest DEM peak on this packing + [`MEM_BASE_MIB`];
///   4 GiB when nothing is measured;
/// - task CPUs: 1 per [`SPHERES_PER_CPU`] spheres (1–8).
pub fn estimate(cache: &Cache, layout: &SweepLayout, batch: usize) -> Estimate {
    let mut notes = Vec::new();
    let first = layout.variants.iter().flatten().next();
    let packing_key = first.and_then(|lines| {
        lines
            .iter()
            .find(|l| l.stage == "packing" && l.fresh)
            .and_then(|l| l.key.clone())
    });
    let spheres = packing_key.as_ref().and_then(|k| {
        cache
            .manifests("packing")
            .into_iter()
            .find(|m| &m.key == k)
            .and_then(|m| m.info["spheres"].as_u64())
    });
    let dems: Vec<_> = cache
        .manifests("dem")
        .into_iter()
        .filter(|m| {
            packing_key.is_some() && m.inputs.get("packing").map(|r| &r.key) == packing_key.as_ref()
        })
        .collect();
    let post_s = cache
        .manifests("post")
        .iter()
        .map(|m| m.wall_time_s)
        .fold(0.0, f64::max);
    let measured_variant_s = dems
        .iter()
        .map(|m| m.wall_time_s)
        .reduce(f64::max)
        .map(|d| d + post_s);
    let measured_peak_bytes = dems.iter().filter_map(|m| m.peak_memory_bytes).max();
    let time_min = match measured_variant_s {
        Some(t) => ((TIME_MARGIN * batch as f64 * t + 300.0) / 60.0)
            .ceil()
            .max(10.0) as u64,
        None => {
            notes.push(
                "no DEM of this packing is cached yet: time limit 4 h per variant (run one variant locally first, or give --slurm-opt=variants:--time=…)"
                    .into(),
            );
            240 * batch as u64
        }
    };
    let mem_mib = match measured_peak_bytes {
        Some(b) => {
            let mib = (MEM_MARGIN * b as f64 / 1048576.0).ceil() as u64 + MEM_BASE_MIB;
            mib.div_ceil(64) * 64
        }
        None => {
            notes.push(
                "no DEM peak memory measured on this packing: 4096 MiB per task (give --slurm-opt=variants:--mem=…)"
                    .into(),
            );
            4096
        }
    };
    let cpus = spheres
        .map(|s| s.div_ceil(SPHERES_PER_CPU).clamp(1, 8) as usize)
        .unwrap_or(1);
    let n = layout.variants.len() as u64;
    Estimate {
        spheres,
        measured_variant_s,
        measured_peak_bytes,
        task: Resources {
            cpus,
            mem_mib,
            time_min,
        },
        shared: Resources {
            cpus: 2,
            mem_mib: 4096,
            time_min: 120,
        },
        collect: Resources {
            cpus: 1,
            mem_mib: 1024,
            time_min: 10 + n.div_ceil(60),
        },
        notes,
    }
}

/// The scripts of an array, written or to be written.
#[derive(Debug, Clone, Serialize)]
pub struct ArrayScripts {
    /// `sweep` or `study`.
    pub kind: &'static str,
    /// The array directory.
    pub dir: PathBuf,
    /// The array's id (digest of what it runs).
    pub id: String,
    /// Number of variants (runs of a study).
    pub variant_count: usize,
    /// Variants per array task.
    pub batch: usize,
    /// `shared.sbatch`, if the shared stages are not all cached.
    pub shared: Option<String>,
    /// `variants.sbatch`, if some variant has a stage to compute.
    #[serde(rename = "variants")]
    pub variants_script: Option<String>,
    /// Array task indices submitted (batches with a variant to compute).
    pub tasks: Vec<usize>,
    /// `collect.sbatch`.
    pub collect: String,
    /// `submit.sh`.
    pub submit: String,
    /// The resource estimate.
    pub estimate: Estimate,
}

/// Quotes `s` for a POSIX shell (single quotes).
fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

fn sh_path(p: &Path) -> String {
    sh_quote(&p.display().to_string())
}

/// `1-4,7,9-10` from sorted numbers.
fn ranges(v: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < v.len() {
        let mut j = i;
        while j + 1 < v.len() && v[j + 1] == v[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            v[i].to_string()
        } else {
            format!("{}-{}", v[i], v[j])
        });
        i = j + 1;
    }
    out.join(",")
}

/// The `#SBATCH` lines of one job: the computed ones, overridden or extended by `opts` that
/// apply to `job` (unprefixed, or prefixed `job:`).
fn sbatch_lines(job: &str, computed: &[(&str, String)], opts: &[String]) -> Result<String> {
    let mut lines: Vec<(String, String)> = computed
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    for o in opts {
        let (target, opt) = match o.split_once(':') {
            Some((t, rest)) if ["shared", "variants", "collect"].contains(&t) => (Some(t), rest),
            _ => (None, o.as_str()),
        };
        if target.is_some_and(|t| t != job) {
            continue;
        }
        if !opt.starts_with("--") || opt.contains('\n') || opt.contains('\r') {
            bail!(
                "--slurm-opt `{o}`: expected one long sbatch option such as --partition=short or variants:--time=02:00:00 (short forms like -p are not accepted)"
            );
        }
        let (name, value) = match opt.split_once('=') {
            Some((n, v)) => (n.to_string(), v.to_string()),
            None => (opt.to_string(), String::new()),
        };
        if [
            "--array",
            "--dependency",
            "--output",
            "--error",
            "--parsable",
        ]
        .contains(&name.as_str())
        {
            bail!("--slurm-opt `{o}`: {name} is set by snowpen (the array, dependencies and logs follow the sweep or study)");
        }
        match lines.iter_mut().find(|(k, _)| *k == name) {
            Some(l) => l.1 = value,
            None => lines.push((name, value)),
        }
    }
    let mut out = String::new();
    for (k, v) in lines {
        if v.is_empty() {
            let _ = writeln!(out, "#SBATCH {k}");
        } else {
            let _ = writeln!(out, "#SBATCH {k}={v}");
        }
    }
    Ok(out)
}

fn hhmm(min: u64) -> String {
    format!("{:02}:{:02}:00", min / 60, min % 60)
}

fn resource_lines(r: &Resources) -> Vec<(&'static str, String)> {
    vec![
        ("--cpus-per-task", r.cpus.to_string()),
        ("--mem", format!("{}M", r.mem_mib)),
        ("--time", hhmm(r.time_min)),
    ]
}

/// Builds (and unless `dry_run` writes) the array directory of a sweep of `record` in
/// `workdir`: plan, scripts and `submit.sh`. Nothing is submitted.
pub fn write_array(
    record: &RunRecord,
    workdir: &Path,
    sets: &[String],
    opts: &SlurmOptions,
    dry_run: bool,
) -> Result<ArrayScripts> {
    let workdir = absolute(workdir)?;
    let config = crate::config::Config::from_toml_str(&record.config_toml)?;
    let layout = sweep_layout(&config, &record.source, &workdir, sets)?;
    let (cache, _) = Cache::open(&workdir)?;
    let (batch, batch_note) = choose_batch(opts, &cache, &layout, "variants")?;
    let id = array_id(record, sets)?;
    let dir = workdir.join("sweeps").join(format!("array-{id}"));
    let plan = ArrayPlan {
        id: id.clone(),
        record: record.clone(),
        sets: sets.to_vec(),
        variants: layout.variants.len(),
        batch,
        workdir: workdir.clone(),
    };
    let mut estimate = estimate(&cache, &layout, batch);
    estimate.notes.extend(batch_note);
    let shared = (layout.shared > 0 && !layout.shared_fresh())
        .then(|| layout.stages[..layout.shared].join(", "));
    let spec = ArraySpec {
        kind: "sweep",
        id,
        dir: dir.clone(),
        command: format!(
            "{} --workdir {} sweep --plan {}",
            sh_path(&exe_of(opts)?),
            sh_path(&workdir),
            sh_path(&dir)
        ),
        collect_args: " --collect",
        batch,
        variants: layout.variants.len(),
        missing: layout.missing(),
        shared,
        estimate,
        files: vec![(PLAN, serde_json::to_string_pretty(&plan)?)],
    };
    write_jobs(spec, opts, dry_run)
}

/// Builds (and unless `dry_run` writes) the array directory of a study (`snowpen study FILE
/// --slurm`), `<workdir>/studies/array-<id>/` with `<id>` a digest of the study file's path and
/// text: a shared job computing, realisation after realisation, the stages every setting shares
/// on it (`study FILE --only shared`; left out when cached), an array of the runs still to
/// compute (`--only FIRST-LAST`, 1-based in the order of `study_runs.csv`), and a collect job
/// (`study FILE`, which computes whatever is still missing, so it gets a task's resources).
pub fn write_study_array(
    file: &Path,
    workdir: &Path,
    opts: &SlurmOptions,
    dry_run: bool,
) -> Result<ArrayScripts> {
    let workdir = absolute(workdir)?;
    let file = absolute(file)?;
    let layout = super::study_layout(&file, &workdir)?;
    let (cache, _) = Cache::open(&workdir)?;
    let (batch, batch_note) = choose_batch(opts, &cache, &layout.runs, "runs")?;
    let (dir, id, text) = study_array(&file, &workdir)?;
    let plan = StudyArrayPlan {
        id: id.clone(),
        file: file.clone(),
        text,
        runs: layout.runs.variants.len(),
        batch,
        workdir: workdir.clone(),
    };
    let mut estimate = estimate(&cache, &layout.runs, batch);
    estimate.notes.extend(batch_note);
    estimate.collect = estimate.task.clone();
    let to_do: Vec<&(String, Vec<String>, bool)> = layout
        .shared
        .iter()
        .filter(|(_, _, fresh)| !fresh)
        .collect();
    let shared = (!to_do.is_empty()).then(|| {
        format!(
            "{} of {} realisation{}",
            to_do[0].1.join(", "),
            to_do.len(),
            if to_do.len() == 1 { "" } else { "s" }
        )
    });
    let spec = ArraySpec {
        kind: "study",
        id,
        dir,
        command: format!(
            "{} --workdir {} study {}",
            sh_path(&exe_of(opts)?),
            sh_path(&workdir),
            sh_path(&file)
        ),
        collect_args: "",
        batch,
        variants: layout.runs.variants.len(),
        missing: layout.runs.missing(),
        shared,
        estimate,
        files: vec![(PLAN, serde_json::to_string_pretty(&plan)?)],
    };
    write_jobs(spec, opts, dry_run)
}

/// What `snowpen status` needs of a study array: `<workdir>/studies/array-<id>/plan.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyArrayPlan {
    /// Digest of the study file's absolute path and text.
    pub id: String,
    /// The study file (absolute).
    pub file: PathBuf,
    /// Its text when the array was written (the tasks read the file itself, which has this
    /// text as long as the directory's name is right).
    pub text: String,
    /// Number of runs.
    pub runs: usize,
    /// Runs per array task.
    pub batch: usize,
    /// The run directory (absolute).
    pub workdir: PathBuf,
}

impl StudyArrayPlan {
    /// Reads `<dir>/plan.json`.
    pub fn load(dir: &Path) -> Result<Self> {
        crate::store::read_json(&dir.join(PLAN)).with_context(|| {
            format!(
                "{} is not a study array directory (written by `snowpen study FILE --slurm`)",
                dir.display()
            )
        })
    }
}

/// A study's array directory, id and text: `<workdir>/studies/array-<id>`, `<id>` 12 hex digits
/// of blake3(the file's absolute path, its text).
fn study_array(file: &Path, workdir: &Path) -> Result<(PathBuf, String, String)> {
    let file = absolute(file)?;
    let text = std::fs::read_to_string(&file)
        .with_context(|| format!("cannot read study file {}", file.display()))?;
    let doc = serde_json::json!({ "study": file, "text": text });
    let id =
        blake3::hash(crate::config::canonical_string(&doc).as_bytes()).to_hex()[..12].to_string();
    let dir = absolute(workdir)?
        .join("studies")
        .join(format!("array-{id}"));
    Ok((dir, id, text))
}

/// The array directory `snowpen study FILE --slurm` writes for this study file (whether or not
/// it exists).
pub fn study_array_dir(file: &Path, workdir: &Path) -> Result<PathBuf> {
    study_array(file, workdir).map(|(dir, _, _)| dir)
}

/// The directory an array is written from, made absolute (the jobs may start elsewhere).
pub(super) fn absolute(p: &Path) -> Result<PathBuf> {
    std::path::absolute(p).with_context(|| format!("cannot resolve {}", p.display()))
}

/// `--slurm-batch`, checked (default 1).
pub(super) fn batch_of(opts: &SlurmOptions) -> Result<usize> {
    match opts.batch.unwrap_or(1) {
        0 => bail!("--slurm-batch must be ≥ 1"),
        b => Ok(b),
    }
}

/// The snowpen executable the jobs run.
pub(super) fn exe_of(opts: &SlurmOptions) -> Result<PathBuf> {
    match &opts.exe {
        Some(p) => Ok(p.clone()),
        None => std::env::current_exe().context("cannot find the path of this snowpen"),
    }
}

/// What [`write_jobs`] needs to know of a sweep or a study.
pub(super) struct ArraySpec {
    /// `sweep` or `study` (in comments and messages).
    pub kind: &'static str,
    /// Digest naming the array (`array-<id>`).
    pub id: String,
    /// The array directory.
    pub dir: PathBuf,
    /// Shell command every job runs, before ` --only shared`, ` --only "$first-$last"` or
    /// `collect_args`.
    pub command: String,
    /// Arguments of the collect job after `command`.
    pub collect_args: &'static str,
    /// Variants per array task.
    pub batch: usize,
    /// Number of variants (runs of a study).
    pub variants: usize,
    /// Variant numbers (1-based) with a stage still to compute.
    pub missing: Vec<usize>,
    /// The shared stages still to compute (`None`: no shared job).
    pub shared: Option<String>,
    /// The resource estimate.
    pub estimate: Estimate,
    /// Further files of the array directory (name, text).
    pub files: Vec<(&'static str, String)>,
}

/// Builds (and unless `dry_run` writes) the scripts and `submit.sh` of an array: the shared
/// job (if any), the array of variant tasks still to compute, and the collect job.
pub(super) fn write_jobs(
    spec: ArraySpec,
    opts: &SlurmOptions,
    dry_run: bool,
) -> Result<ArrayScripts> {
    let ArraySpec {
        kind,
        id,
        dir,
        command: snowpen,
        collect_args,
        batch,
        variants: n,
        missing,
        shared: shared_stages,
        estimate,
        files,
    } = spec;
    let noun = if kind == "study" { "runs" } else { "variants" };
    let setup = opts.setup.clone().unwrap_or_default();
    let logs = dir.join("logs");
    let short = &id[..8];
    let header = |job: &str, what: &str, res: &Resources, extra: Vec<(&str, String)>| {
        let mut computed = vec![
            ("--job-name", format!("snowpen-{short}-{job}")),
            (
                "--output",
                if job == "variants" {
                    format!("{}/variants-%A_%a.out", logs.display())
                } else {
                    format!("{}/{job}-%j.out", logs.display())
                },
            ),
            ("--open-mode", "append".to_string()),
        ];
        computed.extend(resource_lines(res));
        computed.extend(extra);
        sbatch_lines(job, &computed, &opts.opts).map(|lines| {
            format!(
                "#!/bin/bash\n# snowpen {kind} array {id}: {what}\n# Written by `snowpen {kind} --slurm` (docs/cluster.md); submit all jobs with submit.sh.\n{lines}set -euo pipefail\n{setup}{}export RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-1}}\"\n",
                if setup.is_empty() || setup.ends_with('\n') { "" } else { "\n" }
            )
        })
    };

    let shared = match &shared_stages {
        Some(stages) => Some(format!(
            "{}echo \"snowpen shared stages ({stages}) on $(hostname), job ${{SLURM_JOB_ID:-}}\"\nexec {snowpen} --only shared\n",
            header("shared", &format!("the shared stages ({stages})"), &estimate.shared, vec![])?
        )),
        None => None,
    };
    let mut tasks: Vec<usize> = missing.iter().map(|v| (v - 1) / batch + 1).collect();
    tasks.dedup();
    let variants = if tasks.is_empty() {
        None
    } else {
        Some(format!(
            "{}batch={batch}\nvariants={n}\nfirst=$(( (SLURM_ARRAY_TASK_ID - 1) * batch + 1 ))\nlast=$(( first + batch - 1 ))\nif [ \"$last\" -gt \"$variants\" ]; then last=$variants; fi\necho \"snowpen task ${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}} (restart ${{SLURM_RESTART_COUNT:-0}}) on $(hostname): {noun} $first-$last\"\nexec {snowpen} --only \"$first-$last\"\n",
            header(
                "variants",
                &format!("the {noun}, {batch} per array task"),
                &estimate.task,
                vec![("--array", ranges(&tasks)), ("--requeue", String::new())]
            )?
        ))
    };
    let collect = format!(
        "{}exec {snowpen}{collect_args}\n",
        header(
            "collect",
            "the summary table, plots and JSON",
            &estimate.collect,
            vec![]
        )?
    );
    let mut submit = format!(
        "#!/bin/bash\n# Submits the jobs of this {kind} array (written by `snowpen {kind} --slurm`) and records\n# their ids in jobs.tsv. Run from anywhere: bash submit.sh\nset -euo pipefail\ncd \"$(dirname \"$0\")\"\nmkdir -p logs\nrecord() {{ printf '%s\\t%s\\t%s\\n' \"$1\" \"$2\" \"$(date -u +%Y-%m-%dT%H:%M:%SZ)\" >> jobs.tsv; echo \"$1 job $2\"; }}\nsubmit() {{ local id; id=$(sbatch --parsable \"$@\"); echo \"${{id%%;*}}\"; }}\n",
    );
    let mut after = String::new();
    let mut collect_dep = String::new();
    if shared.is_some() {
        submit.push_str("shared=$(submit shared.sbatch)\nrecord shared \"$shared\"\n");
        after = " --dependency=afterok:$shared --kill-on-invalid-dep=yes".into();
        collect_dep = " --dependency=afterany:$shared".into();
    }
    if variants.is_some() {
        let _ = writeln!(
            submit,
            "variants=$(submit{after} variants.sbatch)\nrecord variants \"$variants\""
        );
        collect_dep = " --dependency=afterany:$variants".into();
    }
    let _ = writeln!(
        submit,
        "collect=$(submit{collect_dep} collect.sbatch)\nrecord collect \"$collect\""
    );

    let scripts = ArrayScripts {
        kind,
        dir: dir.clone(),
        id,
        variant_count: n,
        batch,
        shared,
        variants_script: variants,
        tasks,
        collect,
        submit,
        estimate,
    };
    if !dry_run {
        std::fs::create_dir_all(&logs)
            .with_context(|| format!("cannot create {}", logs.display()))?;
        let w =
            |name: &str, text: &str| crate::cache::write_atomic(&dir.join(name), text.as_bytes());
        for (name, text) in &files {
            w(name, text)?;
        }
        for (name, text) in [
            ("shared.sbatch", &scripts.shared),
            ("variants.sbatch", &scripts.variants_script),
        ] {
            match text {
                Some(t) => w(name, t)?,
                None => {
                    let p = dir.join(name);
                    if p.exists() {
                        std::fs::remove_file(&p)
                            .with_context(|| format!("cannot remove {}", p.display()))?;
                    }
                }
            }
        }
        w("collect.sbatch", &scripts.collect)?;
        w("submit.sh", &scripts.submit)?;
    }
    Ok(scripts)
}

/// Human-readable account of [`write_array`] (or, with `dry_run`, the scripts themselves).
pub fn format_array(s: &ArrayScripts, dry_run: bool) -> String {
    let mut out = String::new();
    let e = &s.estimate;
    if dry_run {
        for (name, text) in [
            ("shared.sbatch", s.shared.as_deref()),
            ("variants.sbatch", s.variants_script.as_deref()),
            ("collect.sbatch", Some(s.collect.as_str())),
            ("submit.sh", Some(s.submit.as_str())),
        ] {
            if let Some(t) = text {
                let _ = writeln!(out, "==> {} <==\n{t}", s.dir.join(name).display());
            }
        }
    }
    let _ = writeln!(
        out,
        "{} array {}: {} {}; shared job: {}; {} array task{} ({} {} each, {} CPU, {} MiB, {} min); collect job",
        s.kind,
        s.dir.display(),
        s.variant_count,
        if s.kind == "study" { "runs" } else { "variants" },
        if s.shared.is_some() { "yes" } else { "no (cached)" },
        s.tasks.len(),
        if s.tasks.len() == 1 { "" } else { "s" },
        s.batch,
        match (s.kind == "study", s.batch == 1) {
            (true, true) => "run",
            (true, false) => "runs",
            (false, true) => "variant",
            (false, false) => "variants",
        },
        e.task.cpus,
        e.task.mem_mib,
        e.task.time_min,
    );
    for n in &e.notes {
        let _ = writeln!(out, "note: {n}");
    }
    if !dry_run {
        let _ = writeln!(
            out,
            "submit with: bash {}",
            s.dir.join("submit.sh").display()
        );
    }
    out
}

/// Submits the jobs of a written array directory (runs its `submit.sh`); returns its output.
pub fn submit(dir: &Path) -> Result<String> {
    let out = std::process::Command::new("bash")
        .arg(dir.join("submit.sh"))
        .output()
        .with_context(|| format!("cannot run bash {}", dir.join("submit.sh").display()))?;
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    if !out.status.success() {
        bail!(
            "submitting {} failed ({}): {}{}",
            dir.join("submit.sh").display(),
            out.status,
            stdout,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(stdout)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_compress_runs() {
        assert_eq!(ranges(&[1, 2, 3, 5, 7, 8]), "1-3,5,7-8");
        assert_eq!(ranges(&[4]), "4");
        assert_eq!(ranges(&[]), "");
    }

    #[test]
    fn slurm_opts_override_extend_and_target_one_job() {
        let computed = vec![
            ("--time", "00:10:00".to_string()),
            ("--mem", "512M".to_string()),
        ];
        let opts = vec![
            "--partition=short".to_string(),
            "variants:--time=02:00:00".to_string(),
            "collect:--mem=2G".to_string(),
            "--exclusive".to_string(),
        ];
        let v = sbatch_lines("variants", &computed, &opts).unwrap();
        assert_eq!(
            v,
            "#SBATCH --time=02:00:00\n#SBATCH --mem=512M\n#SBATCH --partition=short\n#SBATCH --exclusive\n"
        );
        let c = sbatch_lines("collect", &computed, &opts).unwrap();
        assert!(
            c.contains("--time=00:10:00\n") && c.contains("--mem=2G\n"),
            "{c}"
        );
        for bad in [
            "-p short",
            "--array=1-3",
            "variants:--dependency=afterok:1",
            "--x\n#SBATCH --y",
        ] {
            let e = sbatch_lines("variants", &computed, &[bad.to_string()]).unwrap_err();
            assert!(e.to_string().contains("--slurm-opt"), "{bad}: {e}");
        }
    }

    #[test]
    fn auto_batch_runs_one_wave_or_tasks_of_a_minute_and_spreads_the_variants_evenly() {
        // 100 variants of 0.9 s on 2 CPUs: ⌈60 / 0.9⌉ = 67 capped at ⌈100 / 2⌉ = 50: 2 tasks.
        assert_eq!(auto_batch(100, Some(0.9), Some(2)), 50);
        // Partition size unknown: 67 a task, so 2 tasks, evened out to 50 each (not 67 + 33).
        assert_eq!(auto_batch(100, Some(0.9), None), 50);
        // On 16 slots: 67 capped at ⌈100 / 16⌉ = 7: 15 tasks of 7 (the last of 2).
        assert_eq!(auto_batch(100, Some(0.9), Some(16)), 7);
        // All in one wave: one per task whatever their length.
        assert_eq!(auto_batch(100, Some(0.9), Some(100)), 1);
        assert_eq!(auto_batch(100, Some(0.9), Some(5000)), 1);
        // 100 of 20 s on 8 slots: ⌈60 / 20⌉ = 3 (under ⌈100 / 8⌉ = 13): 34 tasks, 100 / 34 → 3.
        assert_eq!(auto_batch(100, Some(20.0), Some(8)), 3);
        // A minute or more each: one per task.
        assert_eq!(auto_batch(100, Some(60.0), Some(8)), 1);
        assert_eq!(auto_batch(100, Some(3600.0), None), 1);
        // Fewer variants than a task's worth, size unknown: all in one.
        assert_eq!(auto_batch(4, Some(1.0), None), 4);
        // Nothing measured, or nonsense: one per task.
        assert_eq!(auto_batch(100, None, Some(2)), 1);
        assert_eq!(auto_batch(100, Some(f64::NAN), None), 1);
        assert_eq!(auto_batch(100, Some(0.0), None), 1);
        for n in [1usize, 7, 100, 1000] {
            for t in [0.01, 0.9, 13.0, 200.0] {
                for slots in [None, Some(1), Some(2), Some(16), Some(10_000)] {
                    let b = auto_batch(n, Some(t), slots);
                    let tasks = n.div_ceil(b);
                    assert!((1..=n).contains(&b), "{n} {t} {slots:?}: {b}");
                    // Never so many per task that the slots are left with less than a wave.
                    let cap = slots.map(|p| n.div_ceil(p));
                    if let Some(c) = cap {
                        assert!(b <= c, "{n} {t} {slots:?}: {b}");
                    }
                    // Tasks in waves, not capped by the slots: at least half a minute each.
                    let wanted = (AUTO_TASK_S / t).ceil() as usize;
                    if tasks > 1 && slots.is_none_or(|p| n > p) && cap.is_none_or(|c| wanted <= c) {
                        assert!(b as f64 * t >= AUTO_TASK_S * 0.5, "{n} {t} {slots:?}: {b}");
                    }
                }
            }
        }
    }

    #[test]
    fn shell_quoting_survives_quotes() {
        assert_eq!(sh_quote("a b"), "'a b'");
        assert_eq!(sh_quote("it's"), "'it'\\''s'");
    }
}
