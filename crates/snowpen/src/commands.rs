//! The commands beyond a plain run: parameter sweeps on the cached packing, penetration of an
//! external packing, and SMP analysis of `.pnt` (or simulated CSV) files.

use crate::cache::{Action, Cache, Outcome, Resolved, Stage, StageContext};
use crate::config::{canonical_string, parse_sweep, Config};
use crate::pipeline::{Pipeline, RunOptions, RunSummary, SharedBars, Source, StageReport};
use crate::progress::BarProgress;
use crate::scene;
use crate::stages::{self, dem};
use anyhow::{bail, Context, Result};
use indicatif::MultiProgress;
use serde::Serialize;
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// One variant of a sweep and what it gave.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    /// Position of the variant in the sweep (1-based, cartesian-product order).
    pub variant: usize,
    /// The overrides of this variant (`section.key` → value).
    pub overrides: Vec<(String, String)>,
    /// `ok` or `failed`.
    pub status: VariantStatus,
    /// Why it failed (with the variant's parameters), if it did.
    pub error: Option<String>,
    /// Mean binned probe force over the push [N].
    pub mean_force_n: Option<f64>,
    /// Standard deviation of the binned force [N].
    pub std_force_n: Option<f64>,
    /// Peak binned force [N].
    pub peak_force_n: Option<f64>,
    /// Sphere-pair bonds broken.
    pub broken_bonds: Option<u64>,
    /// Wall time of the dem stage [s] (of its original computation when reused).
    pub dem_wall_time_s: Option<f64>,
    /// Wall time of this variant in this sweep [s] (its stages after the shared ones,
    /// including waiting for a cache entry another variant was computing).
    pub variant_wall_time_s: f64,
    /// Whether the dem stage was reused from the cache.
    pub dem_reused: bool,
    /// Whether the packing was reused from the cache (not computed by this sweep).
    pub packing_reused: bool,
    /// The dem output directory.
    pub dem_dir: Option<PathBuf>,
    /// The post (SMP analysis) output directory.
    pub post_dir: Option<PathBuf>,
}

/// Outcome of one sweep variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum VariantStatus {
    /// Every stage of the variant finished.
    Ok,
    /// Its parameters were invalid or one of its stages failed.
    Failed,
}

/// Result of a sweep.
#[derive(Debug, Clone, Serialize)]
pub struct SweepSummary {
    /// One row per variant, in variant order (cartesian product, last `--set` varying fastest),
    /// whatever order they finished in.
    pub rows: Vec<SweepRow>,
    /// Number of failed variants.
    pub failed: usize,
    /// The stages every variant shares, computed or reused once before the variants ran.
    pub shared_stages: Vec<crate::pipeline::StageReport>,
    /// Variants run at once.
    pub jobs: usize,
    /// Rayon threads of each running variant (its DEM, packing, …).
    pub threads_per_job: usize,
    /// Wall time of the whole sweep [s].
    pub wall_time_s: f64,
    /// The sweep's output directory (`<workdir>/sweeps/<time>`).
    pub dir: PathBuf,
    /// Summary table (CSV, JSON) and overlay plots written.
    pub files: Vec<PathBuf>,
    /// Full run summary of each variant, aligned with `rows` (`null` for a failed variant).
    pub runs: Vec<Option<RunSummary>>,
}

/// Options of [`sweep`].
#[derive(Debug, Clone, Default)]
pub struct SweepOptions {
    /// Variants run at once. `None`: min(variants, cores), where cores is the size of rayon's
    /// global pool (`RAYON_NUM_THREADS`, else the available cores).
    pub jobs: Option<usize>,
    /// No progress bars or progress lines.
    pub quiet: bool,
}

/// Most variants one sweep accepts (a guard against a mistyped cartesian product).
pub const MAX_SWEEP_VARIANTS: usize = 10_000;

/// Expands `--set a=1,2 --set b=x,y` into the cartesian product of overrides (the last `--set`
/// varies fastest). A key given twice, or a value repeated within one `--set`, is refused.
pub fn expand_sweep(sets: &[String]) -> Result<Vec<Vec<(String, toml::Value)>>> {
    if sets.is_empty() {
        bail!(
            "sweep needs at least one --set section.key=v1,v2,… (e.g. dem.cohesion_pa=1e5,1e6,1e7)"
        );
    }
    let mut variants: Vec<Vec<(String, toml::Value)>> = vec![vec![]];
    let mut keys: Vec<String> = Vec::new();
    for s in sets {
        let (key, values) = parse_sweep(s)?;
        if keys.contains(&key) {
            bail!("--set {key}=… is given twice; put all its values in one list (--set {key}=v1,v2,…)");
        }
        for (i, v) in values.iter().enumerate() {
            if values[..i].contains(v) {
                bail!("--set `{s}`: value {v} is listed twice (each variant must differ)");
            }
        }
        keys.push(key.clone());
        if variants.len().saturating_mul(values.len()) > MAX_SWEEP_VARIANTS {
            bail!(
                "the sweep would have more than {MAX_SWEEP_VARIANTS} variants; split it into smaller sweeps"
            );
        }
        let mut next = Vec::new();
        for v in &variants {
            for val in &values {
                let mut w = v.clone();
                w.push((key.clone(), val.clone()));
                next.push(w);
            }
        }
        variants = next;
    }
    Ok(variants)
}

/// A variant ready to run, or why it cannot.
struct Prepared {
    pipeline: Pipeline,
    /// Per step: name, version and canonical parameters (equal signatures = shared stage).
    signature: Vec<String>,
}

/// Runs every variant of a sweep through the cache and writes the table and overlay plots
/// into `<workdir>/sweeps/<time>/`.
///
/// 1. Every variant's configuration is checked first; an invalid variant is reported (with its
///    parameters) and the others still run. If none is valid, the first error is returned.
/// 2. The leading stages all variants share (for a `dem.*` sweep: source → packing) are
///    computed or reused once, with every core.
/// 3. The remaining stages of the variants (dem, post) run `jobs` at a time, each variant in its
///    own rayon pool of `max(1, cores / jobs)` threads. The stages are deterministic for any
///    thread count, so the results do not depend on `jobs`. A failing variant is reported and
///    the others finish.
///
/// Nothing is half-written on an interruption: stage outputs are committed atomically by the
/// cache, and the sweep directory is written under a temporary name and renamed when complete.
pub fn sweep(
    base: &Config,
    source: &Source,
    workdir: &Path,
    sets: &[String],
    opts: &SweepOptions,
) -> Result<SweepSummary> {
    let t0 = Instant::now();
    let quiet = opts.quiet;
    if opts.jobs == Some(0) {
        bail!("--jobs must be ≥ 1");
    }
    let variants = expand_sweep(sets)?;
    let sweeps_dir = workdir.join("sweeps");
    std::fs::create_dir_all(&sweeps_dir)
        .with_context(|| format!("cannot create {}", sweeps_dir.display()))?;
    clean_sweep_leftovers(&sweeps_dir)?;

    // 1. Configure and check every variant before running any.
    let mut prepared: Vec<std::result::Result<Prepared, String>> = Vec::new();
    for v in &variants {
        let mut c = base.clone();
        for (k, val) in v {
            c.set_value(k, val.clone())?;
        }
        // A section typo is the same for every variant: an error of the whole sweep.
        let pipeline = Pipeline::new(c, source.clone(), workdir)?;
        let built = match pipeline.build() {
            Ok(b) => b,
            Err(e) => {
                prepared.push(Err(format!("{e:#}")));
                continue;
            }
        };
        let signature = built
            .iter()
            .map(|(step, stage)| {
                format!(
                    "{}:{}:{}",
                    step.name,
                    stage.version(),
                    canonical_string(&stage.params())
                )
            })
            .collect();
        prepared.push(Ok(Prepared {
            pipeline,
            signature,
        }));
    }
    // The valid variants: (variant index, prepared run).
    let valid: Vec<(usize, &Prepared)> = prepared
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.as_ref().ok().map(|p| (i, p)))
        .collect();
    let Some(&(_, first)) = valid.first() else {
        let e = prepared[0].as_ref().err().cloned().unwrap_or_default();
        bail!(
            "no variant of the sweep is valid ({} variants); variant #1 ({}): {e}",
            variants.len(),
            describe(&variants[0])
        );
    };

    // 2. The leading stages every valid variant shares: computed or reused once.
    // A stage is shared while its name, version and parameters are equal in every variant and
    // no swept key belongs to its section (a swept run-control key such as
    // dem.stop_after_steps is not in the stage's key but must still run per variant).
    let step_names: Vec<&str> = first
        .signature
        .iter()
        .map(|s| s.split(':').next().unwrap_or_default())
        .collect();
    let swept_sections: Vec<&str> = variants[0]
        .iter()
        .map(|(k, _)| k.split('.').next().unwrap_or_default())
        .collect();
    let split = (0..step_names.len())
        .find(|&k| {
            swept_sections.contains(&step_names[k])
                || valid
                    .iter()
                    .any(|(_, p)| p.signature[k] != first.signature[k])
        })
        .unwrap_or(step_names.len());
    let mut shared: Vec<Outcome> = Vec::new();
    if split > 0 {
        let until = step_names[split - 1].to_string();
        let (_, outcomes) = first
            .pipeline
            .run_with(
                &RunOptions {
                    until: Some(until),
                    quiet,
                    skip_result_links: true,
                    ..Default::default()
                },
                &[],
            )
            .context("the stages shared by every variant of the sweep")?;
        shared = outcomes;
    }

    // 3. The variants' own stages, `jobs` at a time.
    let cores = rayon::current_num_threads().max(1);
    let jobs = opts
        .jobs
        .unwrap_or_else(|| valid.len().min(cores))
        .clamp(1, valid.len());
    let threads_per_job = (cores / jobs).max(1);
    let multi = if quiet {
        MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::hidden())
    } else {
        MultiProgress::new()
    };
    let total = variants.len();
    let say = |line: String| {
        if !quiet {
            multi.suspend(|| eprintln!("{line}"));
        }
    };
    say(format!(
        "sweep: {} variants ({} valid), {jobs} at a time × {threads_per_job} thread{} each",
        total,
        valid.len(),
        if threads_per_job == 1 { "" } else { "s" }
    ));
    let results = run_parallel(valid.len(), jobs, threads_per_job, |slot| {
        let (i, prep) = valid[slot];
        let name = describe(&variants[i]);
        let label = format!("#{}/{total}", i + 1);
        say(format!("{label} {name}: started"));
        let t = Instant::now();
        let r = prep.pipeline.run_with(
            &RunOptions {
                quiet,
                bars: Some(SharedBars {
                    multi: multi.clone(),
                    label: label.clone(),
                }),
                skip_result_links: true,
                ..Default::default()
            },
            &shared,
        );
        let wall = t.elapsed().as_secs_f64();
        match &r {
            Ok((s, _)) => say(format!(
                "{label} {name}: done in {wall:.2} s ({})",
                s.stages
                    .iter()
                    .skip(split)
                    .map(|st| format!("{} {}", st.stage, action_word(st.action)))
                    .collect::<Vec<_>>()
                    .join(", ")
            )),
            Err(e) => say(format!("{label} {name}: FAILED after {wall:.2} s: {e:#}")),
        }
        r.map(|(s, _)| (s, wall))
    })?;
    let mut by_variant: Vec<Option<Result<(RunSummary, f64)>>> = (0..total).map(|_| None).collect();
    for (slot, r) in results.into_iter().enumerate() {
        by_variant[valid[slot].0] = Some(r);
    }

    // Rows in variant order.
    let mut rows = Vec::new();
    let mut runs = Vec::new();
    for (i, v) in variants.iter().enumerate() {
        let overrides = v
            .iter()
            .map(|(k, val)| (k.clone(), val.to_string()))
            .collect();
        let mut row = SweepRow {
            variant: i + 1,
            overrides,
            status: VariantStatus::Failed,
            error: None,
            mean_force_n: None,
            std_force_n: None,
            peak_force_n: None,
            broken_bonds: None,
            dem_wall_time_s: None,
            variant_wall_time_s: 0.0,
            dem_reused: false,
            packing_reused: false,
            dem_dir: None,
            post_dir: None,
        };
        let failure = match (&prepared[i], by_variant[i].take()) {
            (Err(e), _) => Some(format!("invalid parameters: {e}")),
            (Ok(_), Some(Ok((s, wall)))) => {
                row.variant_wall_time_s = wall;
                let report = |name: &str| s.stages.iter().find(|r| r.stage == name);
                match report("dem") {
                    Some(dem) => {
                        let f = &dem.info["force"];
                        row.status = VariantStatus::Ok;
                        row.mean_force_n = f["mean_n"].as_f64();
                        row.std_force_n = f["std_n"].as_f64();
                        row.peak_force_n = f["peak_n"].as_f64();
                        row.broken_bonds = dem.info["broken_bonds"].as_u64();
                        row.dem_wall_time_s = Some(dem.wall_time_s);
                        row.dem_reused = dem.action == Action::Reused;
                        row.dem_dir = Some(dem.dir.clone());
                    }
                    None => row.error = Some("the chain has no dem stage".into()),
                }
                row.packing_reused = report("packing").is_some_and(|r| r.action == Action::Reused);
                row.post_dir = report("post").map(|r| r.dir.clone());
                runs.push(Some(s));
                None
            }
            (Ok(_), Some(Err(e))) => Some(format!("{e:#}")),
            (Ok(_), None) => Some("not run".into()),
        };
        if let Some(e) = failure {
            row.error = Some(e);
            runs.push(None);
        }
        if row.status == VariantStatus::Ok && row.error.is_some() {
            row.status = VariantStatus::Failed;
        }
        rows.push(row);
    }
    let failed = rows
        .iter()
        .filter(|r| r.status == VariantStatus::Failed)
        .count();

    // The sweep directory: written under a temporary name, renamed when complete.
    let stamp = crate::cache::utc_now_rfc3339().replace(':', "");
    let mut out = sweeps_dir.join(&stamp);
    let mut k = 2;
    while out.exists() {
        out = sweeps_dir.join(format!("{stamp}-{k}"));
        k += 1;
    }
    let tmp = sweeps_dir.join(format!(".tmp-{}", crate::cache::unique_suffix()));
    std::fs::create_dir_all(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    let csv_name = "sweep_summary.csv";
    std::fs::write(tmp.join(csv_name), sweep_csv(&rows)?)
        .with_context(|| format!("cannot write {}", tmp.join(csv_name).display()))?;
    let mut files = vec![out.join(csv_name)];
    let mut plotted = overlay_plot(&rows, &tmp.join("sweep_force_overlay"))?;
    plotted.extend(trend_plot(&rows, &tmp.join("sweep_mean_force"))?);
    files.extend(
        plotted
            .iter()
            .filter_map(|p| p.file_name())
            .map(|n| out.join(n)),
    );
    files.push(out.join("sweep_summary.json"));
    let summary = SweepSummary {
        rows,
        failed,
        shared_stages: shared.iter().map(StageReport::from_outcome).collect(),
        jobs,
        threads_per_job,
        wall_time_s: t0.elapsed().as_secs_f64(),
        dir: out.clone(),
        files,
        runs,
    };
    crate::store::write_json(&tmp.join("sweep_summary.json"), &summary)?;
    crate::interrupt::critical(|| std::fs::rename(&tmp, &out))
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), out.display()))?;
    Ok(summary)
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
    let mut lines = Vec::new();
    for (i, v) in variants.iter().enumerate() {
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

/// Runs `f(0..n)` on `jobs` worker threads, each with its own rayon pool of `threads` threads
/// (so that whatever `f` runs in parallel stays within its share of the cores). Results come
/// back in index order; a panic in `f` becomes that index's error.
pub fn run_parallel<T: Send>(
    n: usize,
    jobs: usize,
    threads: usize,
    f: impl Fn(usize) -> Result<T> + Sync,
) -> Result<Vec<Result<T>>> {
    let slots: Vec<Mutex<Option<Result<T>>>> = (0..n).map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    let pools = (0..jobs.clamp(1, n.max(1)))
        .map(|w| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads.max(1))
                .thread_name(move |t| format!("sweep-{w}-{t}"))
                .build()
                .context("cannot start a thread pool for the sweep")
        })
        .collect::<Result<Vec<_>>>()?;
    std::thread::scope(|scope| {
        for pool in &pools {
            let (slots, next, f) = (&slots, &next, &f);
            scope.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= n {
                    break;
                }
                let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    pool.install(|| f(i))
                }))
                .unwrap_or_else(|p| {
                    let msg = p
                        .downcast_ref::<String>()
                        .cloned()
                        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                        .unwrap_or_else(|| "unknown panic".into());
                    Err(anyhow::anyhow!("internal error (panic): {msg}"))
                });
                *slots[i].lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
            });
        }
    });
    Ok(slots
        .into_iter()
        .map(|m| {
            m.into_inner()
                .unwrap_or_else(|p| p.into_inner())
                .unwrap_or_else(|| Err(anyhow::anyhow!("not run")))
        })
        .collect())
}

/// Removes `sweeps/.tmp-*` directories of sweeps whose process is gone.
fn clean_sweep_leftovers(sweeps: &Path) -> Result<()> {
    for e in
        std::fs::read_dir(sweeps).with_context(|| format!("cannot list {}", sweeps.display()))?
    {
        let e = e?;
        let name = e.file_name().to_string_lossy().into_owned();
        if !name.starts_with(".tmp-") {
            continue;
        }
        let pid = name.rsplit('-').next().and_then(|p| p.parse::<u32>().ok());
        let alive = pid
            .is_some_and(|p| p == std::process::id() || Path::new(&format!("/proc/{p}")).exists());
        if !alive {
            std::fs::remove_dir_all(e.path())
                .with_context(|| format!("cannot remove {}", e.path().display()))?;
        }
    }
    Ok(())
}

fn action_word(a: Action) -> &'static str {
    match a {
        Action::Reused => "reused",
        Action::Computed => "computed",
    }
}

fn describe(v: &[(String, toml::Value)]) -> String {
    v.iter()
        .map(|(k, val)| format!("{k}={val}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The sweep table as CSV: one column per swept key, then the results with units, then
/// `status` and `error` (one row per variant, in variant order).
pub fn sweep_csv(rows: &[SweepRow]) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<String> = rows
        .first()
        .map(|r| r.overrides.iter().map(|(k, _)| k.clone()).collect())
        .unwrap_or_default();
    header.extend(
        [
            "mean_force_N",
            "std_force_N",
            "peak_force_N",
            "broken_bonds",
            "dem_wall_time_s",
            "variant_wall_time_s",
            "dem_reused",
            "packing_reused",
            "status",
            "error",
        ]
        .map(String::from),
    );
    w.write_record(&header)?;
    let opt = |x: Option<f64>| x.map(|v| v.to_string()).unwrap_or_default();
    for r in rows {
        let mut rec: Vec<String> = r.overrides.iter().map(|(_, v)| v.clone()).collect();
        rec.extend([
            opt(r.mean_force_n),
            opt(r.std_force_n),
            opt(r.peak_force_n),
            r.broken_bonds.map(|b| b.to_string()).unwrap_or_default(),
            r.dem_wall_time_s
                .map(|t| format!("{t:.3}"))
                .unwrap_or_default(),
            format!("{:.3}", r.variant_wall_time_s),
            r.dem_reused.to_string(),
            r.packing_reused.to_string(),
            match r.status {
                VariantStatus::Ok => "ok".into(),
                VariantStatus::Failed => "failed".into(),
            },
            r.error.clone().unwrap_or_default(),
        ]);
        w.write_record(&rec)?;
    }
    let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(String::from_utf8(bytes)?)
}

/// Human-readable sweep table (variant order) and the sweep's totals (the CLI prints each
/// failure's message on stderr).
pub fn format_sweep(s: &SweepSummary) -> String {
    let mut out = String::new();
    let names: Vec<String> = s
        .rows
        .iter()
        .map(|r| {
            r.overrides
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect();
    let width = names
        .iter()
        .map(|n| n.chars().count())
        .max()
        .unwrap_or(0)
        .max(7);
    let _ = writeln!(
        out,
        "{:>3} {:<width$} {:>6} {:>11} {:>11} {:>11} {:>7} {:>8} {:>8}  cache",
        "#",
        "variant",
        "status",
        "mean F [N]",
        "std F [N]",
        "peak F [N]",
        "broken",
        "dem [s]",
        "wall [s]"
    );
    let f = |x: Option<f64>| x.map(|v| format!("{v:.4e}")).unwrap_or_else(|| "-".into());
    for (r, name) in s.rows.iter().zip(&names) {
        let (status, cache) = match r.status {
            VariantStatus::Ok => (
                "ok",
                format!(
                    "packing {}, dem {}",
                    if r.packing_reused {
                        "reused"
                    } else {
                        "computed"
                    },
                    if r.dem_reused { "reused" } else { "computed" }
                ),
            ),
            VariantStatus::Failed => ("FAILED", "-".to_string()),
        };
        let _ = writeln!(
            out,
            "{:>3} {:<width$} {:>6} {:>11} {:>11} {:>11} {:>7} {:>8} {:>8.2}  {cache}",
            r.variant,
            name,
            status,
            f(r.mean_force_n),
            f(r.std_force_n),
            f(r.peak_force_n),
            r.broken_bonds
                .map(|b| b.to_string())
                .unwrap_or_else(|| "-".into()),
            r.dem_wall_time_s
                .map(|t| format!("{t:.2}"))
                .unwrap_or_else(|| "-".into()),
            r.variant_wall_time_s
        );
    }
    let shared = s
        .shared_stages
        .iter()
        .map(|st| format!("{} {}", st.stage, action_word(st.action)))
        .collect::<Vec<_>>()
        .join(", ");
    let _ = writeln!(
        out,
        "{} variants: {} ok, {} failed; {} at a time × {} thread{}; shared stages: {}; sweep wall time {:.2} s",
        s.rows.len(),
        s.rows.len() - s.failed,
        s.failed,
        s.jobs,
        s.threads_per_job,
        if s.threads_per_job == 1 { "" } else { "s" },
        if shared.is_empty() { "none".to_string() } else { shared },
        s.wall_time_s
    );
    for p in &s.files {
        let _ = writeln!(out, "wrote {}", p.display());
    }
    out
}

/// Mean force against each numeric swept key (one panel per key; one line per combination of
/// the other keys' values), from the successful variants. A key whose positive values span
/// ≥ 100× is plotted against log10 of its value. Nothing is drawn if no key is numeric or no
/// variant succeeded.
fn trend_plot(rows: &[SweepRow], stem: &Path) -> Result<Vec<PathBuf>> {
    use snowpen_post::plot::{Chart, Figure, Series, PALETTE};
    let ok: Vec<&SweepRow> = rows
        .iter()
        .filter(|r| r.status == VariantStatus::Ok && r.mean_force_n.is_some())
        .collect();
    let Some(first) = ok.first() else {
        return Ok(Vec::new());
    };
    let number = |r: &SweepRow, k: usize| {
        r.overrides[k]
            .1
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
    };
    let mut panels = Vec::new();
    for k in 0..first.overrides.len() {
        let Some(values) = ok
            .iter()
            .map(|r| number(r, k))
            .collect::<Option<Vec<f64>>>()
        else {
            continue; // not a numeric key
        };
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let log = lo > 0.0 && hi / lo >= 100.0;
        let key = &first.overrides[k].0;
        // Group by the other keys' values, in order of first appearance.
        let mut groups: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
        for (r, x) in ok.iter().zip(&values) {
            let others = r
                .overrides
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != k)
                .map(|(_, (kk, v))| format!("{kk}={v}"))
                .collect::<Vec<_>>()
                .join(" ");
            let x = if log { x.log10() } else { *x };
            let point = (x, r.mean_force_n.unwrap_or(f64::NAN));
            match groups.iter_mut().find(|(g, _)| *g == others) {
                Some((_, pts)) => pts.push(point),
                None => groups.push((others, vec![point])),
            }
        }
        let mut chart = Chart {
            title: format!("sweep: mean probe force vs {key}"),
            x_label: if log {
                format!("log10({key})")
            } else {
                key.clone()
            },
            y_label: "mean force [N]".into(),
            ..Default::default()
        };
        for (i, (label, mut pts)) in groups.into_iter().enumerate() {
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let color = PALETTE[i % PALETTE.len()];
            let label = if label.is_empty() {
                "mean force".to_string()
            } else {
                label
            };
            chart.series.push(Series::line(&label, pts.clone(), color));
            chart.series.push(Series::points("", pts, color, 4));
        }
        panels.push(chart);
    }
    if panels.is_empty() {
        return Ok(Vec::new());
    }
    let n = panels.len();
    let fig = Figure {
        panels,
        rows: n,
        cols: 1,
        width: 900,
        height: 420 * n as u32,
    };
    Ok(fig.render(stem)?)
}

/// Overlay of the successful variants' moving-average force curves (colour by variant number).
fn overlay_plot(rows: &[SweepRow], stem: &Path) -> Result<Vec<PathBuf>> {
    if rows.iter().all(|r| r.dem_dir.is_none()) {
        return Ok(Vec::new());
    }
    use snowpen_post::plot::{Chart, Figure, Series, PALETTE};
    let mut chart = Chart {
        title: "sweep: probe force vs depth (moving average)".into(),
        x_label: "depth [mm]".into(),
        y_label: "force [N]".into(),
        ..Default::default()
    };
    for (i, r) in rows.iter().enumerate() {
        let Some(dem_dir) = &r.dem_dir else {
            continue;
        };
        let curve = dem_dir.join(scene::run::files::FORCE_BINNED);
        let p = snowpen_post::Profile::from_csv(&curve)
            .with_context(|| format!("cannot read {}", curve.display()))?;
        let window = (p.force_n.len() / 10).max(1);
        let ma = snowpen_post::signal::moving_average(&p.force_n, window);
        let label = r
            .overrides
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(" ");
        let points = p.distance_mm.iter().copied().zip(ma).collect();
        chart
            .series
            .push(Series::line(&label, points, PALETTE[i % PALETTE.len()]));
    }
    Ok(Figure::single(chart).render(stem)?)
}

/// The `packing` stage of `penetrate`: imports an external packing (CSV form of
/// `snowpen-packing`) into the cache, so that the dem stage runs on it as on our own.
pub struct ExternalPacking {
    spheres: PathBuf,
    bonds: Option<PathBuf>,
    tolerance_m: f64,
    digest: String,
}

impl ExternalPacking {
    /// Digests the files now (edits invalidate the cache).
    pub fn new(spheres: &Path, bonds: Option<&Path>, tolerance_m: f64) -> Result<Self> {
        if !(tolerance_m.is_finite() && tolerance_m >= 0.0) {
            bail!("--bond-tolerance-m must be ≥ 0, got {tolerance_m}");
        }
        let mut h = blake3::Hasher::new();
        for f in std::iter::once(spheres).chain(bonds) {
            let bytes = std::fs::read(f).with_context(|| format!("cannot read {}", f.display()))?;
            h.update(&(bytes.len() as u64).to_le_bytes());
            h.update(&bytes);
        }
        Ok(Self {
            spheres: spheres.to_path_buf(),
            bonds: bonds.map(Path::to_path_buf),
            tolerance_m,
            digest: h.finalize().to_hex().to_string(),
        })
    }
}

impl Stage for ExternalPacking {
    fn name(&self) -> &str {
        "packing"
    }
    fn version(&self) -> u32 {
        stages::version(snowpen_packing::STAGE_VERSION)
    }
    fn params(&self) -> Value {
        json!({ "external_csv_blake3": self.digest, "bond_tolerance_m": self.tolerance_m })
    }
    fn run(&self, _inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let packing = snowpen_packing::read_external_csv(
            &self.spheres,
            self.bonds.as_deref(),
            self.tolerance_m,
        )?;
        snowpen_packing::write_packing(ctx.out_dir, &packing)?;
        Ok(json!({
            "spheres": packing.spheres.len(),
            "clumps": packing.clumps.len(),
            "bonds": packing.bonds.len(),
            "source_spheres_csv": self.spheres,
            "source_bonds_csv": self.bonds,
        }))
    }
}

/// Runs the penetration scene on an external packing through the cache; copies the force
/// curve, plots and summary into `out` if given. Returns the run summary.
pub fn penetrate(
    config: &Config,
    spheres: &Path,
    bonds: Option<&Path>,
    tolerance_m: f64,
    workdir: &Path,
    out: Option<&Path>,
    quiet: bool,
) -> Result<RunSummary> {
    let t0 = std::time::Instant::now();
    // A full snowpen.toml is accepted; only [dem] and [post] matter here.
    config.check_sections(&crate::pipeline::known_sections())?;
    let (cache, cleaned) = Cache::open(workdir)?;
    let ext = ExternalPacking::new(spheres, bonds, tolerance_m)?;
    let dem_stage = dem::from_params(dem::params(config)?)?;
    let post_stage = stages::post::build(&crate::pipeline::BuildContext {
        config,
        source: &Source::Synth,
    })?;
    let mut reports = Vec::new();
    let mut prev: Vec<Resolved> = Vec::new();
    let chain: [&dyn Stage; 3] = [&ext, &dem_stage, post_stage.as_ref()];
    for st in chain {
        let bar = BarProgress::new(st.name(), quiet);
        let o = cache.ensure(st, &prev, &bar, false)?;
        bar.finish();
        crate::pipeline::link_result(workdir, &o.resolved)?;
        reports.push(crate::pipeline::StageReport::from_outcome(&o));
        prev = vec![o.resolved];
    }
    if let Some(out) = out {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        for r in &reports[1..] {
            for f in &r.outputs {
                if f.ends_with(".csv")
                    || f.ends_with(".png")
                    || f.ends_with(".svg")
                    || f.ends_with(".json")
                {
                    let dst = out.join(f);
                    std::fs::copy(r.dir.join(f), &dst)
                        .with_context(|| format!("cannot write {}", dst.display()))?;
                }
            }
        }
    }
    Ok(RunSummary {
        workdir: workdir.to_path_buf(),
        stages: reports,
        not_available: vec![],
        cleaned_leftovers: cleaned,
        total_wall_time_s: t0.elapsed().as_secs_f64(),
    })
}

/// Output names of an `smp` batch, one per input, in order: the file stem; an input whose stem
/// an earlier input of the batch already took gets the first free `<stem>-2`, `<stem>-3`, …
/// (so `a/S1.pnt b/S1.pnt S1.csv` → `S1`, `S1-2`, `S1-3`). Names are compared without regard to
/// case, so the outputs stay distinct on case-insensitive file systems. Outputs are
/// `<name>_samples.csv` etc.
pub fn smp_output_names(files: &[PathBuf]) -> Vec<String> {
    let mut taken: std::collections::BTreeSet<String> = Default::default();
    files
        .iter()
        .map(|f| {
            let stem = f
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "profile".into());
            let mut name = stem.clone();
            let mut k = 2;
            while taken.contains(&name.to_lowercase()) {
                name = format!("{stem}-{k}");
                k += 1;
            }
            taken.insert(name.to_lowercase());
            name
        })
        .collect()
}

/// Analyses SMP files (`.pnt`, or `distance_mm,force_N` CSV) into `out`; one line per file
/// (`input`, `name` = output prefix per [`smp_output_names`], `ok`, `report` or `error`).
/// A bad file is reported and the batch goes on. Returns (reports as JSON, number of failures).
pub fn smp(config: &Config, files: &[PathBuf], out: &Path) -> Result<(Vec<Value>, usize)> {
    config.check_sections(&crate::pipeline::known_sections())?;
    let params = stages::post::params(config)?;
    let valid = params.check().context("section [post]")?;
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create the output directory {}", out.display()))?;
    let files = expand_smp_inputs(files)?;
    let names = smp_output_names(&files);
    // Files are independent and write distinct names: analyse them in parallel, report in order.
    use rayon::prelude::*;
    let results: Vec<std::result::Result<_, String>> = files
        .par_iter()
        .zip(&names)
        .map(|(f, name)| {
            if f.is_dir() {
                return Err(format!(
                    "{}: a directory with no .pnt or .csv file in it",
                    f.display()
                ));
            }
            snowpen_post::Profile::read(f)
                .and_then(|mut p| {
                    p.name = name.clone();
                    snowpen_post::analyse::analyse_loaded(&p, out, &valid)
                })
                .map_err(|e| e.to_string())
        })
        .collect();
    let mut failures = 0;
    let mut lines = Vec::new();
    for ((f, name), r) in files.iter().zip(&names).zip(results) {
        match r {
            Ok(rep) => lines.push(json!({ "input": f, "name": name, "ok": true, "report": rep })),
            Err(e) => {
                failures += 1;
                lines.push(json!({ "input": f, "name": name, "ok": false, "error": e }));
            }
        }
    }
    Ok((lines, failures))
}

/// The inputs of `smp` with each directory replaced by its `.pnt` and `.csv` files (any case,
/// not recursive, sorted by name). A directory without any stays in the list (and is reported).
pub fn expand_smp_inputs(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if !p.is_dir() {
            out.push(p.clone());
            continue;
        }
        let mut found: Vec<PathBuf> = std::fs::read_dir(p)
            .with_context(|| format!("cannot list {}", p.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|f| {
                f.is_file()
                    && f.extension().is_some_and(|x| {
                        let x = x.to_string_lossy().to_ascii_lowercase();
                        x == "pnt" || x == "csv"
                    })
            })
            .collect();
        found.sort();
        if found.is_empty() {
            out.push(p.clone());
        }
        out.extend(found);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_parallel_keeps_order_isolates_failures_and_sizes_pools() {
        let r = run_parallel(6, 2, 1, |i| {
            if i == 2 {
                bail!("bad variant {i}");
            }
            if i == 4 {
                panic!("boom in {i}");
            }
            Ok((i, rayon::current_num_threads()))
        })
        .unwrap();
        assert_eq!(r.len(), 6);
        for (i, x) in r.iter().enumerate() {
            match i {
                2 => assert!(format!("{:#}", x.as_ref().unwrap_err()).contains("bad variant 2")),
                4 => {
                    let e = format!("{:#}", x.as_ref().unwrap_err());
                    assert!(e.contains("panic") && e.contains("boom in 4"), "{e}");
                }
                _ => assert_eq!(x.as_ref().unwrap(), &(i, 1), "slot {i}"),
            }
        }
        // Each job's work sees its own pool of the requested size.
        let r = run_parallel(3, 1, 2, |_| Ok(rayon::current_num_threads())).unwrap();
        assert!(r.iter().all(|x| *x.as_ref().unwrap() == 2));
    }

    #[test]
    fn expand_sweep_is_a_cartesian_product_and_refuses_repeats() {
        let v = expand_sweep(&["dem.a=1,2".into(), "dem.b=x,y,z".into()]).unwrap();
        assert_eq!(v.len(), 6);
        assert_eq!(describe(&v[0]), "dem.a=1 dem.b=\"x\"");
        assert_eq!(describe(&v[5]), "dem.a=2 dem.b=\"z\"");
        let e = expand_sweep(&["dem.a=1".into(), "dem.a=2".into()]).unwrap_err();
        assert!(e.to_string().contains("given twice"), "{e}");
        let e = expand_sweep(&["dem.a=1,2,1".into()]).unwrap_err();
        assert!(e.to_string().contains("listed twice"), "{e}");
        let big = ["a.a", "a.b", "a.c", "a.d", "a.e"]
            .map(|k| format!("{k}=0,1,2,3,4,5,6,7,8,9"))
            .to_vec();
        assert!(expand_sweep(&big)
            .unwrap_err()
            .to_string()
            .contains("10000"));
    }

    #[test]
    fn smp_names_are_unique_and_predictable() {
        let files: Vec<PathBuf> = ["a/S1.pnt", "b/S1.pnt", "S1.csv", "S1-2.pnt", "x/S2.pnt"]
            .iter()
            .map(PathBuf::from)
            .collect();
        assert_eq!(
            smp_output_names(&files),
            ["S1", "S1-2", "S1-3", "S1-2-2", "S2"]
        );
        // Case-insensitive comparison: S1.pnt and s1.pnt cannot overwrite each other.
        let files: Vec<PathBuf> = ["S1.pnt", "s1.PNT"].iter().map(PathBuf::from).collect();
        assert_eq!(smp_output_names(&files), ["S1", "s1-2"]);
        // A lone file keeps its stem.
        assert_eq!(
            smp_output_names(&[PathBuf::from("d/S37M0876.pnt")]),
            ["S37M0876"]
        );
    }
}
