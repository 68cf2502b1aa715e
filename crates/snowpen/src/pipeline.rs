//! The stage chain: which stages exist, what each consumes, and running them through the cache.
//!
//! The chain is `source → segment → grains → packing → dem → post`, where `source` is `import`
//! (a user volume) or `synth` (the demo's synthetic sample). Each step is a [`StepDef`]: a name,
//! the names of the steps it consumes, and a constructor that builds its [`Stage`] from the
//! configuration. Stages whose crate is not wired yet are simply absent, and the chain stops
//! before them.

use crate::cache::{Action, Cache, Freshness, Outcome, Resolved, Stage};
use crate::config::Config;
use crate::progress::BarProgress;
use crate::stages;
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where the volume comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Source {
    /// A user file or slice directory (`import` stage).
    File {
        /// Path of the file or directory.
        path: PathBuf,
    },
    /// A synthetic sample from the `[synth]` section (`synth` stage).
    Synth,
    /// An external packing (`snowpen penetrate`): the chain starts at the packing.
    Packing(crate::stages::external_packing::ExternalPackingSource),
}

/// What a run directory remembers of the last `run`/`demo`, so that `status`, `stage` and
/// `sweep` work without repeating the arguments (`<workdir>/run.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunRecord {
    /// The source of the volume.
    pub source: Source,
    /// The configuration as TOML (only the values the user set).
    pub config_toml: String,
}

/// File name of the [`RunRecord`] in a run directory.
pub const RUN_RECORD: &str = "run.json";

impl RunRecord {
    /// Reads the record of the last run in `workdir`.
    pub fn load(workdir: &Path) -> Result<Self> {
        let path = workdir.join(RUN_RECORD);
        if !path.exists() {
            bail!(
                "{} has no previous run ({} missing): start with `snowpen run INPUT` or `snowpen demo`",
                workdir.display(),
                path.display()
            );
        }
        crate::store::read_json(&path)
    }

    /// Saves it atomically.
    pub fn save(&self, workdir: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)?;
        crate::cache::write_atomic(&workdir.join(RUN_RECORD), text.as_bytes())
    }
}

/// Everything a stage constructor may look at.
pub struct BuildContext<'a> {
    /// The configuration.
    pub config: &'a Config,
    /// The volume source.
    pub source: &'a Source,
}

/// One step of the chain.
pub struct StepDef {
    /// Stage name.
    pub name: &'static str,
    /// Names of the steps whose outputs it consumes (`"source"` = the first step).
    pub inputs: &'static [&'static str],
    /// Builds the stage from the configuration.
    pub build: fn(&BuildContext) -> Result<Box<dyn Stage>>,
}

/// Configuration sections the driver knows (for typo detection).
pub fn known_sections() -> Vec<&'static str> {
    let mut v: Vec<&'static str> = stages::source_steps().iter().map(|s| s.name).collect();
    v.extend(stages::chain_steps().iter().map(|s| s.name));
    v.extend(stages::EXTRA_SECTIONS);
    v
}

/// The ordered steps for a source: the source step, then every wired stage after what it
/// provides (a volume source feeds `segment`; an external packing replaces `packing`).
pub fn steps_for(source: &Source) -> Vec<&'static StepDef> {
    // (the source step, the chain step it stands for: the chain goes on after that one)
    let (first, replaces) = match source {
        Source::File { .. } => ("import", None),
        Source::Synth => ("synth", None),
        Source::Packing(_) => ("packing", Some("packing")),
    };
    let mut out: Vec<&'static StepDef> = stages::source_steps()
        .iter()
        .filter(|s| s.name == first)
        .collect();
    let chain = stages::chain_steps();
    let from = replaces
        .and_then(|r| chain.iter().position(|s| s.name == r))
        .map_or(0, |i| i + 1);
    out.extend(chain[from..].iter());
    out
}

/// Report of one stage in a run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StageReport {
    /// Stage name.
    pub stage: String,
    /// Cache key used.
    pub key: String,
    /// Reused or computed.
    pub action: Action,
    /// Why it was computed (empty when reused).
    pub reasons: Vec<String>,
    /// Wall time of the computation [s] (of the original computation when reused).
    pub wall_time_s: f64,
    /// Peak resident memory during the computation [bytes], if known.
    pub peak_memory_bytes: Option<u64>,
    /// Its output directory.
    pub dir: PathBuf,
    /// Output files (relative to `dir`).
    pub outputs: Vec<String>,
    /// Stage summary numbers.
    pub info: serde_json::Value,
}

impl StageReport {
    /// The report of one cache outcome.
    pub fn from_outcome(o: &Outcome) -> Self {
        let m = &o.resolved.manifest;
        Self {
            stage: o.resolved.stage.clone(),
            key: o.resolved.key.clone(),
            action: o.action,
            reasons: o.reasons.clone(),
            wall_time_s: m.wall_time_s,
            peak_memory_bytes: m.peak_memory_bytes,
            dir: o.resolved.dir.clone(),
            outputs: m.outputs.keys().cloned().collect(),
            info: m.info.clone(),
        }
    }
}

/// Summary of a `run`/`demo`/`stage` invocation (`--json` prints it).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunSummary {
    /// The run directory.
    pub workdir: PathBuf,
    /// Stages in order.
    pub stages: Vec<StageReport>,
    /// Stages that exist in the design but are not wired into this build yet.
    pub not_available: Vec<String>,
    /// Temporary directories of killed runs that were removed.
    pub cleaned_leftovers: Vec<PathBuf>,
    /// Wall time of this invocation [s].
    pub total_wall_time_s: f64,
}

/// Options of [`Pipeline::run`].
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop after this stage (inclusive); `None` runs the whole chain.
    pub until: Option<String>,
    /// Recompute this stage even if fresh.
    pub force: Option<String>,
    /// Hide progress bars.
    pub quiet: bool,
    /// Draw the bars in this shared set (several runs at once), each prefixed with `label`.
    pub bars: Option<SharedBars>,
    /// Leave `<workdir>/results/` alone (a sweep's variants are not "the" run of `run.json`).
    pub skip_result_links: bool,
    /// Report progress here instead of drawing bars (a library caller such as the Python
    /// bindings); every stage announces itself with `begin(stage, 0)` first.
    pub progress: Option<ExternalProgress>,
}

/// A caller's [`snowpen_core::Progress`] for [`RunOptions::progress`].
#[derive(Clone)]
pub struct ExternalProgress(pub std::sync::Arc<dyn snowpen_core::Progress + Send>);

impl std::fmt::Debug for ExternalProgress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ExternalProgress")
    }
}

/// Progress bars shared by concurrent runs (a parallel sweep): one bar per running stage.
#[derive(Debug, Clone)]
pub struct SharedBars {
    /// The set the bars are drawn in.
    pub multi: indicatif::MultiProgress,
    /// Prefix naming the run (e.g. `#3`).
    pub label: String,
}

/// A configured chain on a run directory.
pub struct Pipeline {
    /// The configuration.
    pub config: Config,
    /// The volume source.
    pub source: Source,
    /// Run directory.
    pub workdir: PathBuf,
    cache: Cache,
    cleaned: Vec<PathBuf>,
}

/// Stages of the design that are not wired in this build.
pub fn missing_stages() -> Vec<String> {
    let all = ["segment", "grains", "packing", "dem", "post"];
    let have: Vec<&str> = stages::chain_steps().iter().map(|s| s.name).collect();
    all.iter()
        .filter(|s| !have.contains(s))
        .map(|s| s.to_string())
        .collect()
}

impl Pipeline {
    /// Opens the run directory (cleaning leftovers of killed runs) and checks the configuration.
    pub fn new(config: Config, source: Source, workdir: &Path) -> Result<Self> {
        config.check_sections(&known_sections())?;
        let (cache, cleaned) = Cache::open(workdir)?;
        Ok(Self {
            config,
            source,
            workdir: workdir.to_path_buf(),
            cache,
            cleaned,
        })
    }

    /// The cache.
    pub fn cache(&self) -> &Cache {
        &self.cache
    }

    /// Builds every stage of the chain (validating all parameters before anything runs).
    pub fn build(&self) -> Result<Vec<(&'static StepDef, Box<dyn Stage>)>> {
        let ctx = BuildContext {
            config: &self.config,
            source: &self.source,
        };
        steps_for(&self.source)
            .into_iter()
            .map(|s| {
                Ok((
                    s,
                    (s.build)(&ctx).with_context(|| match &self.config.source {
                        Some(f) => format!("configuration of stage {} ({})", s.name, f.display()),
                        None => format!("configuration of stage {}", s.name),
                    })?,
                ))
            })
            .collect()
    }

    /// Runs the chain through the cache.
    pub fn run(&self, opts: &RunOptions) -> Result<RunSummary> {
        Ok(self.run_with(opts, &[])?.0)
    }

    /// Runs the chain through the cache, taking any stage whose (name, key) is among `known`
    /// as already resolved (outcomes of this process, verified moments ago: they are neither
    /// verified nor computed again, and are reported with their original action). Returns the
    /// summary and the outcome of every stage of the chain run.
    pub fn run_with(
        &self,
        opts: &RunOptions,
        known: &[Outcome],
    ) -> Result<(RunSummary, Vec<Outcome>)> {
        let t0 = std::time::Instant::now();
        let built = self.build()?;
        if let Some(u) = &opts.until {
            if !built.iter().any(|(s, _)| s.name == u) {
                bail!(
                    "unknown stage `{u}` (stages: {})",
                    built
                        .iter()
                        .map(|(s, _)| s.name)
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
        }
        let mut done: BTreeMap<&str, Resolved> = BTreeMap::new();
        let mut reports = Vec::new();
        let mut outcomes = Vec::new();
        let first = built.first().map(|(s, _)| s.name).unwrap_or("import");
        for (step, stage) in &built {
            let inputs = resolve_inputs(step, first, &done)?;
            let force = opts.force.as_deref() == Some(step.name);
            let key = Cache::key(stage.as_ref(), &inputs);
            let seen = known
                .iter()
                .find(|o| o.resolved.stage == step.name && o.resolved.key == key);
            let outcome = match seen {
                Some(o) if !force => o.clone(),
                _ if opts.progress.is_some() => {
                    let progress = &opts.progress.as_ref().expect("checked").0;
                    progress.begin(step.name, 0);
                    self.cache
                        .ensure(stage.as_ref(), &inputs, progress.as_ref(), force)?
                }
                _ => {
                    let bar = match &opts.bars {
                        Some(b) => BarProgress::in_set(
                            &b.multi,
                            &format!("{} {}", b.label, step.name),
                            step.name,
                            opts.quiet,
                        ),
                        None => BarProgress::new(step.name, opts.quiet),
                    };
                    let outcome = self.cache.ensure(stage.as_ref(), &inputs, &bar, force);
                    bar.finish();
                    outcome?
                }
            };
            if !opts.skip_result_links {
                link_result(&self.workdir, &outcome.resolved)?;
            }
            reports.push(StageReport::from_outcome(&outcome));
            done.insert(step.name, outcome.resolved.clone());
            outcomes.push(outcome);
            if opts.until.as_deref() == Some(step.name) {
                break;
            }
        }
        let summary = RunSummary {
            workdir: self.workdir.clone(),
            stages: reports,
            not_available: if opts.until.is_some() {
                Vec::new()
            } else {
                missing_stages()
            },
            cleaned_leftovers: self.cleaned.clone(),
            total_wall_time_s: t0.elapsed().as_secs_f64(),
        };
        Ok((summary, outcomes))
    }

    /// Freshness of every stage of the chain, without computing anything.
    pub fn status(&self) -> Result<Vec<StatusLine>> {
        let built = self.build()?;
        let mut done: BTreeMap<&str, Resolved> = BTreeMap::new();
        let mut lines = Vec::new();
        let first = built.first().map(|(s, _)| s.name).unwrap_or("import");
        for (step, stage) in &built {
            let wanted: Vec<&str> = step
                .inputs
                .iter()
                .map(|i| if *i == "source" { first } else { i })
                .collect();
            let missing: Vec<&str> = wanted
                .iter()
                .copied()
                .filter(|w| !done.contains_key(w))
                .collect();
            if !missing.is_empty() {
                lines.push(StatusLine {
                    stage: step.name.to_string(),
                    key: None,
                    fresh: false,
                    reasons: vec![format!("waits for {}", missing.join(", "))],
                });
                continue;
            }
            let inputs: Vec<Resolved> = wanted.iter().map(|w| done[w].clone()).collect();
            let key = Cache::key(stage.as_ref(), &inputs);
            match self.cache.check(stage.as_ref(), &inputs)? {
                Freshness::Fresh(r) => {
                    lines.push(StatusLine {
                        stage: step.name.to_string(),
                        key: Some(key),
                        fresh: true,
                        reasons: vec![],
                    });
                    done.insert(step.name, *r);
                }
                Freshness::Stale(reasons) => {
                    lines.push(StatusLine {
                        stage: step.name.to_string(),
                        key: Some(key),
                        fresh: false,
                        reasons,
                    });
                }
            }
        }
        Ok(lines)
    }
}

/// What `snowpen run`/`import`/`demo` do: validates every stage's parameters, records the run
/// (`run.json`, read by `stage`, `status` and `sweep`), then runs the chain through the cache.
pub fn run_recorded(
    config: Config,
    source: Source,
    workdir: &Path,
    opts: &RunOptions,
) -> Result<RunSummary> {
    let record = RunRecord {
        source: source.clone(),
        config_toml: config.to_toml_string(),
    };
    let pipeline = Pipeline::new(config, source, workdir)?;
    // Validate every stage's parameters before recording or running anything.
    pipeline.build()?;
    record.save(workdir)?;
    pipeline.run(opts)
}

/// Points `<workdir>/results/<stage>` at the stage output used by this run.
pub fn link_result(workdir: &Path, r: &Resolved) -> Result<()> {
    let results = workdir.join("results");
    std::fs::create_dir_all(&results)
        .with_context(|| format!("cannot create {}", results.display()))?;
    let link = results.join(&r.stage);
    let target = Path::new("..").join("stages").join(&r.stage).join(&r.key);
    #[cfg(unix)]
    {
        let tmp = results.join(format!(".{}-{}", r.stage, crate::cache::unique_suffix()));
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&target, &tmp)
            .with_context(|| format!("cannot create link {}", tmp.display()))?;
        crate::interrupt::critical(|| std::fs::rename(&tmp, &link))
            .with_context(|| format!("cannot update {}", link.display()))?;
    }
    #[cfg(not(unix))]
    {
        let _ = (link, target);
    }
    Ok(())
}

fn resolve_inputs(
    step: &StepDef,
    first: &str,
    done: &BTreeMap<&str, Resolved>,
) -> Result<Vec<Resolved>> {
    step.inputs
        .iter()
        .map(|i| {
            let name = if *i == "source" { first } else { i };
            done.get(name).cloned().with_context(|| {
                format!(
                    "stage {} needs {name}, which is not in the chain",
                    step.name
                )
            })
        })
        .collect()
}

/// Freshness of one stage (for `snowpen status`).
#[derive(Debug, Clone, Serialize)]
pub struct StatusLine {
    /// Stage name.
    pub stage: String,
    /// The key it would have with the current configuration (if its inputs are known).
    pub key: Option<String>,
    /// Cached and verified.
    pub fresh: bool,
    /// Why not.
    pub reasons: Vec<String>,
}

/// Human-readable summary (what ran, what was reused and why, time, memory, outputs).
pub fn format_summary(s: &RunSummary) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    for p in &s.cleaned_leftovers {
        let _ = writeln!(
            out,
            "removed leftover temporary directory {} (interrupted run)",
            p.display()
        );
    }
    let _ = writeln!(
        out,
        "{:<9} {:<17} {:<9} {:>9} {:>10}  notes",
        "stage", "key", "action", "wall [s]", "peak mem"
    );
    for r in &s.stages {
        let mem = r
            .peak_memory_bytes
            .map(|b| format!("{:.0} MiB", b as f64 / 1048576.0))
            .unwrap_or_else(|| "?".into());
        let note = match r.action {
            Action::Reused => "fresh, reused".to_string(),
            Action::Computed => r.reasons.join("; "),
        };
        let action = match r.action {
            Action::Reused => "reused",
            Action::Computed => "computed",
        };
        let _ = writeln!(
            out,
            "{:<9} {:<17} {:<9} {:>9.2} {:>10}  {}",
            r.stage, r.key, action, r.wall_time_s, mem, note
        );
    }
    if !s.not_available.is_empty() {
        let _ = writeln!(
            out,
            "not available in this build yet: {}",
            s.not_available.join(", ")
        );
    }
    for r in &s.stages {
        let key: Vec<&String> = r
            .outputs
            .iter()
            .filter(|f| match r.stage.as_str() {
                "dem" => f.ends_with(".csv") || f.ends_with(".pvd") || f.ends_with("force.png"),
                "post" => f.ends_with(".csv") || f.ends_with(".png"),
                _ => false,
            })
            .collect();
        if !key.is_empty() {
            let _ = writeln!(out, "{} outputs in {}:", r.stage, r.dir.display());
            for f in key {
                let _ = writeln!(out, "  {f}");
            }
        }
    }
    if let Some(last) = s.stages.last() {
        if !matches!(last.stage.as_str(), "dem" | "post") {
            let _ = writeln!(
                out,
                "outputs of {} in {}: {}",
                last.stage,
                last.dir.display(),
                last.outputs.join(", ")
            );
        }
    }
    let _ = writeln!(
        out,
        "total {:.2} s; results linked under {}",
        s.total_wall_time_s,
        s.workdir.join("results").display()
    );
    out
}
