//! `sweep`: every variant of a cartesian product of `--set` overrides run through the cache,
//! the stages the variants share once, the rest in parallel; the table and plots are
//! [`super::sweep_report`]'s.

use super::run_parallel;
use super::sweep_report::{overlay_plot, sweep_csv, trend_plot};
use crate::cache::{Action, Outcome};
use crate::config::{canonical_string, parse_sweep, Config};
use crate::pipeline::{Pipeline, RunOptions, RunSummary, SharedBars, Source, StageReport};
use anyhow::{bail, Context, Result};
use indicatif::MultiProgress;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One variant of a sweep and what it gave.
#[derive(Debug, Clone, Serialize, Deserialize)]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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
pub(super) struct Prepared {
    /// The variant's pipeline.
    pub(super) pipeline: Pipeline,
    /// Per step: name, version and canonical parameters (equal signatures = shared stage).
    signature: Vec<String>,
}

/// A sweep configured and checked: its variants, and the stages they share.
pub(super) struct SweepPrep {
    /// The `--set` values of each variant.
    pub(super) variants: Vec<Vec<(String, toml::Value)>>,
    /// Each variant's pipeline, or why it is invalid.
    pub(super) prepared: Vec<std::result::Result<Prepared, String>>,
    /// Number of leading stages every valid variant shares.
    pub(super) split: usize,
    /// Stage names of the chain.
    pub(super) step_names: Vec<String>,
}

impl SweepPrep {
    /// The valid variants: (variant index, prepared run).
    fn valid(&self) -> Vec<(usize, &Prepared)> {
        self.prepared
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.as_ref().ok().map(|p| (i, p)))
            .collect()
    }
}

/// Configures and checks every variant (step 1 of [`sweep`]) and finds the shared stages.
pub(super) fn prepare(
    base: &Config,
    source: &Source,
    workdir: &Path,
    sets: &[String],
) -> Result<SweepPrep> {
    let variants = expand_sweep(sets)?;
    let sources = vec![source.clone(); variants.len()];
    prepare_variants(base, workdir, variants, &sources)
}

/// [`prepare`] for any list of variants, each with its overrides of `base` and its own source
/// (a study's realisations: seeds of the synthetic source, or volume files).
pub(super) fn prepare_variants(
    base: &Config,
    workdir: &Path,
    variants: Vec<Vec<(String, toml::Value)>>,
    sources: &[Source],
) -> Result<SweepPrep> {
    if variants.is_empty() || sources.len() != variants.len() {
        bail!(
            "internal error: {} variants with {} sources",
            variants.len(),
            sources.len()
        );
    }
    let mut prepared: Vec<std::result::Result<Prepared, String>> = Vec::new();
    for (v, source) in variants.iter().zip(sources) {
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
    let mut prep = SweepPrep {
        variants,
        prepared,
        split: 0,
        step_names: Vec::new(),
    };
    let valid = prep.valid();
    let Some(&(_, first)) = valid.first() else {
        let e = prep.prepared[0].as_ref().err().cloned().unwrap_or_default();
        bail!(
            "no variant of the sweep is valid ({} variants); variant #1 ({}): {e}",
            prep.variants.len(),
            describe(&prep.variants[0])
        );
    };
    // The leading stages every valid variant shares. A stage is shared while its name, version
    // and parameters (a source step's include its input) are equal in every variant and no swept key belongs to its section (a
    // swept run-control key such as dem.stop_after_steps is not in the stage's key but must
    // still run per variant).
    let step_names: Vec<String> = first
        .signature
        .iter()
        .map(|s| s.split(':').next().unwrap_or_default().to_string())
        .collect();
    let swept_sections: Vec<&str> = prep
        .variants
        .iter()
        .flatten()
        .map(|(k, _)| k.split('.').next().unwrap_or_default())
        .collect();
    let split = (0..step_names.len())
        .find(|&k| {
            swept_sections.contains(&step_names[k].as_str())
                || valid
                    .iter()
                    .any(|(_, p)| p.signature[k] != first.signature[k])
        })
        .unwrap_or(step_names.len());
    prep.split = split;
    prep.step_names = step_names;
    Ok(prep)
}

/// Computes or reuses the stages every variant shares (step 2 of [`sweep`]), with every core.
pub(super) fn run_shared(prep: &SweepPrep, quiet: bool) -> Result<Vec<Outcome>> {
    if prep.split == 0 {
        return Ok(Vec::new());
    }
    let (_, first) = prep.valid()[0];
    let until = prep.step_names[prep.split - 1].clone();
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
    Ok(outcomes)
}

/// Runs the own stages of the variants `which` (indices into `prep.variants`, all valid),
/// `jobs` at a time with `threads` threads each (step 3 of [`sweep`]). Results in `which` order.
pub(super) fn run_variants(
    prep: &SweepPrep,
    shared: &[Outcome],
    which: &[usize],
    jobs: usize,
    threads: usize,
    quiet: bool,
) -> Result<Vec<Result<(RunSummary, f64)>>> {
    let multi = if quiet {
        MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::hidden())
    } else {
        MultiProgress::new()
    };
    let total = prep.variants.len();
    let split = prep.split;
    let say = |line: String| {
        if !quiet {
            multi.suspend(|| eprintln!("{line}"));
        }
    };
    run_parallel(which.len(), jobs, threads, |slot| {
        let i = which[slot];
        let prep_i = prep.prepared[i]
            .as_ref()
            .map_err(|e| anyhow::anyhow!("invalid parameters: {e}"))?;
        let name = describe(&prep.variants[i]);
        let label = format!("#{}/{total}", i + 1);
        say(format!("{label} {name}: started"));
        let t = Instant::now();
        let r = prep_i.pipeline.run_with(
            &RunOptions {
                quiet,
                bars: Some(SharedBars {
                    multi: multi.clone(),
                    label: label.clone(),
                }),
                skip_result_links: true,
                ..Default::default()
            },
            shared,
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
    })
}

/// The table row of variant `i` (0-based) from its configuration check and run result.
pub(super) fn variant_row(
    prep: &SweepPrep,
    i: usize,
    result: Option<Result<(RunSummary, f64)>>,
) -> (SweepRow, Option<RunSummary>) {
    let overrides = prep.variants[i]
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
    let mut run = None;
    let failure = match (&prep.prepared[i], result) {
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
            run = Some(s);
            None
        }
        (Ok(_), Some(Err(e))) => Some(format!("{e:#}")),
        (Ok(_), None) => Some("not run".into()),
    };
    if let Some(e) = failure {
        row.error = Some(e);
        run = None;
    }
    if row.status == VariantStatus::Ok && row.error.is_some() {
        row.status = VariantStatus::Failed;
        run = None;
    }
    (row, run)
}

/// Writes the table, plots and JSON of a finished sweep into a new `<workdir>/sweeps/<time>/`
/// (under a temporary name, renamed when complete).
pub(super) fn write_sweep_dir(
    workdir: &Path,
    rows: Vec<SweepRow>,
    runs: Vec<Option<RunSummary>>,
    shared_stages: Vec<StageReport>,
    jobs: usize,
    threads_per_job: usize,
    t0: Instant,
) -> Result<SweepSummary> {
    let sweeps_dir = workdir.join("sweeps");
    let failed = rows
        .iter()
        .filter(|r| r.status == VariantStatus::Failed)
        .count();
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
        shared_stages,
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

/// Creates `<workdir>/sweeps/` and removes what killed sweeps left there.
pub(super) fn open_sweeps_dir(workdir: &Path) -> Result<()> {
    let sweeps_dir = workdir.join("sweeps");
    std::fs::create_dir_all(&sweeps_dir)
        .with_context(|| format!("cannot create {}", sweeps_dir.display()))?;
    clean_sweep_leftovers(&sweeps_dir)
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
    open_sweeps_dir(workdir)?;
    let prep = prepare(base, source, workdir, sets)?;
    let shared = run_shared(&prep, quiet)?;
    let valid: Vec<usize> = prep.valid().iter().map(|(i, _)| *i).collect();
    let cores = rayon::current_num_threads().max(1);
    let jobs = opts
        .jobs
        .unwrap_or_else(|| valid.len().min(cores))
        .clamp(1, valid.len());
    let threads_per_job = (cores / jobs).max(1);
    if !quiet {
        eprintln!(
            "sweep: {} variants ({} valid), {jobs} at a time × {threads_per_job} thread{} each",
            prep.variants.len(),
            valid.len(),
            if threads_per_job == 1 { "" } else { "s" }
        );
    }
    let results = run_variants(&prep, &shared, &valid, jobs, threads_per_job, quiet)?;
    let mut by_variant: Vec<Option<Result<(RunSummary, f64)>>> =
        (0..prep.variants.len()).map(|_| None).collect();
    for (slot, r) in results.into_iter().enumerate() {
        by_variant[valid[slot]] = Some(r);
    }
    let (rows, runs) = (0..prep.variants.len())
        .map(|i| variant_row(&prep, i, by_variant[i].take()))
        .unzip();
    write_sweep_dir(
        workdir,
        rows,
        runs,
        shared.iter().map(StageReport::from_outcome).collect(),
        jobs,
        threads_per_job,
        t0,
    )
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

pub(super) fn action_word(a: Action) -> &'static str {
    match a {
        Action::Reused => "reused",
        Action::Computed => "computed",
    }
}

pub(super) fn describe(v: &[(String, toml::Value)]) -> String {
    v.iter()
        .map(|(k, val)| format!("{k}={val}"))
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
