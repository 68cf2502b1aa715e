//! `study`: speed against error of a run's knobs on an ensemble of samples.
//!
//! A study file ([`StudyFile`], docs/speed-vs-error.md) names the realisations (seeds of the
//! synthetic source, or volume files), the reference settings, the knobs with their values (any
//! configuration key; one at a time around the reference) and settings that change several keys
//! at once. Every (setting × realisation) run is one variant of the sweep machinery
//! ([`super::sweep`]: the stage cache, `--jobs`), so an interrupted study resumes where it
//! stopped and a finished one reruns from the cache. This module turns each run into its
//! measures and each setting into errors against the reference on the same realisations (mean
//! ± confidence interval over the realisations, beside the reference's own spread); the files
//! are [`super::study_report`]'s.

use super::study_report;
use super::sweep::{prepare_variants, run_shared, run_variants, variant_row, VariantStatus};
use crate::config::Config;
use crate::pipeline::{RunSummary, Source};
use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};
use snowpen_core::stats::{mean_ci, MeanCi};
use snowpen_penetration as scene;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A study file (TOML).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    /// Title of the study (table and figure).
    #[serde(default)]
    pub title: Option<String>,
    /// The realisations every setting runs on.
    pub sample: SampleSpec,
    /// The reference settings: configuration sections as in a `snowpen.toml`
    /// (`[reference.dem]`, `[reference.packing]`, …).
    #[serde(default)]
    pub reference: toml::Table,
    /// One-at-a-time knobs (`[[knob]]`): each value is a setting of its own.
    #[serde(default, rename = "knob")]
    pub knobs: Vec<KnobSpec>,
    /// Settings that change several keys at once (`[[combination]]`).
    #[serde(default, rename = "combination")]
    pub combinations: Vec<CombinationSpec>,
    /// How the measures are taken.
    #[serde(default)]
    pub measures: MeasureSpec,
}

/// `[sample]`: where the realisations come from.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampleSpec {
    /// `synth`: the reference's `[synth]` section, one realisation per seed; `volumes`: one
    /// realisation per volume file.
    pub source: SampleSource,
    /// Synth: the `synth.seed` of each realisation.
    #[serde(default)]
    pub seeds: Option<Vec<u64>>,
    /// Synth: this many realisations, seeds 1, 2, … (instead of `seeds`).
    #[serde(default)]
    pub realisations: Option<usize>,
    /// Volumes: the files (relative paths are relative to the study file).
    #[serde(default)]
    pub volumes: Option<Vec<PathBuf>>,
    /// Volumes: voxel edge [µm] when the files do not state it (`import.voxel_size_um`).
    #[serde(default)]
    pub voxel_size_um: Option<f64>,
}

/// Kind of sample source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SampleSource {
    /// Synthetic samples (`synth` stage), one per seed.
    Synth,
    /// Volume files (`import` stage), one per file.
    Volumes,
}

/// `[[knob]]`: one configuration key and the values it takes.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KnobSpec {
    /// `section.key`, e.g. `dem.time_step_safety`.
    pub key: String,
    /// Its values (each one setting, the other keys at the reference).
    pub values: Vec<toml::Value>,
    /// Name in tables and legends (default: the key).
    #[serde(default)]
    pub name: Option<String>,
}

/// `[[combination]]`: one setting changing several keys.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CombinationSpec {
    /// Name in tables and legends.
    pub name: String,
    /// The keys and values: `set = { "packing.deletion_rate" = 0.8, "dem.damping" = 0.2 }`.
    pub set: toml::Table,
}

/// `[measures]`: how the per-run measures are taken.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MeasureSpec {
    /// Shot-noise window [mm] (default: 100 samples at the run's `dem.smp_spacing_mm`). A
    /// window holding fewer than [`MIN_WINDOW_SAMPLES`] samples is refused unless
    /// `short_windows = true`.
    #[serde(default)]
    pub shot_noise_window_mm: Option<f64>,
    /// Accept shot-noise windows of fewer than [`MIN_WINDOW_SAMPLES`] samples (their λ, f₀, δ
    /// are then marked in the table as from short windows). Default false.
    #[serde(default)]
    pub short_windows: bool,
    /// Overlap of the shot-noise windows [%] (default 50).
    #[serde(default)]
    pub shot_noise_overlap_percent: Option<f64>,
    /// Confidence level of the intervals (default 0.95).
    #[serde(default)]
    pub confidence: Option<f64>,
    /// The cost measure on the Pareto figure's x axis: `cpu_time_s` (default),
    /// `dem_wall_time_s` or `sphere_steps`. Sphere-steps do not depend on the machine's load,
    /// so they are the axis to use when the runs shared the machine.
    #[serde(default)]
    pub pareto_cost: Option<String>,
}

/// Fewest binned samples a shot-noise window may hold (issue 16: the SMP's windows hold
/// hundreds; below about 100 the estimates of λ, f₀, δ are too noisy to compare settings).
pub const MIN_WINDOW_SAMPLES: f64 = 100.0;

/// One setting of a study: the reference, one knob value, or a combination.
#[derive(Debug, Clone, Serialize)]
pub struct Setting {
    /// Label in tables (`reference`, `dem.time_step_safety=0.8`, a combination's name).
    pub label: String,
    /// The knob's name (`reference`, the knob's name or key, `combination`).
    pub knob: String,
    /// The value as text (empty for the reference and combinations).
    pub value: String,
    /// Its overrides of the reference.
    #[serde(skip)]
    pub overrides: Vec<(String, toml::Value)>,
}

/// One realisation: a seed or a volume file.
#[derive(Debug, Clone, Serialize)]
pub struct Realisation {
    /// The seed or the file name.
    pub label: String,
    /// Its source.
    #[serde(skip)]
    pub source: Source,
    /// Its overrides (`synth.seed`).
    #[serde(skip)]
    pub overrides: Vec<(String, toml::Value)>,
}

/// A study file read and checked: the settings and realisations it expands to.
#[derive(Debug, Clone)]
pub struct StudyPlan {
    /// The file.
    pub file: PathBuf,
    /// Title.
    pub title: String,
    /// The reference configuration.
    pub reference: Config,
    /// Settings, reference first.
    pub settings: Vec<Setting>,
    /// Realisations.
    pub realisations: Vec<Realisation>,
    /// Measure options.
    pub measures: MeasureSpec,
    /// Confidence level of the intervals.
    pub confidence: f64,
}

/// The measures of a run, in the columns of the runs table. Those with `cost = true` are what
/// a setting costs; the others are what it computes.
pub const MEASURES: &[Measure] = &[
    Measure::new("mean_force_N", "mean F", false),
    Measure::new("std_force_N", "std F", false),
    Measure::new("corr_length_mm", "corr. length", false),
    Measure::new("shot_noise_lambda_per_mm", "λ", false),
    Measure::new("shot_noise_f0_N", "f₀", false),
    Measure::new("shot_noise_delta_mm", "δ", false),
    Measure::new("p2015_density_kg_m3", "P2015 ρ", false),
    Measure::new("broken_bonds_per_mm", "broken/mm", false),
    Measure::new("dem_wall_time_s", "DEM wall", true),
    Measure::new("cpu_time_s", "DEM CPU", true),
    Measure::new("sphere_steps", "sphere-steps", true),
];

/// Index of a measure in [`MEASURES`].
pub fn measure_index(column: &str) -> Option<usize> {
    MEASURES.iter().position(|m| m.column == column)
}

/// One measure: its CSV column (with unit), its short label and whether it is a cost.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Measure {
    /// CSV column, unit in the name.
    pub column: &'static str,
    /// Short label (table header, figure panel).
    pub label: &'static str,
    /// A cost (time, work) rather than a result.
    pub cost: bool,
}

impl Measure {
    const fn new(column: &'static str, label: &'static str, cost: bool) -> Self {
        Self {
            column,
            label,
            cost,
        }
    }
}

/// One run of a study: a setting on a realisation.
#[derive(Debug, Clone, Serialize)]
pub struct StudyRun {
    /// Index into the settings.
    pub setting: usize,
    /// Index into the realisations.
    pub realisation: usize,
    /// `ok` or `failed`.
    pub status: VariantStatus,
    /// Why it failed.
    pub error: Option<String>,
    /// The measures, aligned with [`MEASURES`] (`None`: undefined for this run, e.g. no full
    /// shot-noise window).
    pub measures: Vec<Option<f64>>,
    /// Spheres in the scene.
    pub spheres: Option<u64>,
    /// DEM steps (settling + push).
    pub steps: Option<u64>,
    /// Sphere-pair bonds broken.
    pub broken_bonds: Option<u64>,
    /// Full shot-noise windows in the curve.
    pub shot_noise_windows: Option<usize>,
    /// Critical time step at the start of the DEM (after mass scaling, if any) [s].
    pub critical_time_step_s: Option<f64>,
    /// Time step at the end of the DEM [s].
    pub time_step_s: Option<f64>,
    /// Times the DEM lowered its step during the run.
    pub time_step_changes: Option<u64>,
    /// What mass scaling did (None: off or nothing scaled).
    pub mass_scaling: Option<MassScaling>,
    /// Whether the dem stage came from the cache.
    pub dem_reused: bool,
    /// The dem stage's output directory.
    pub dem_dir: Option<PathBuf>,
}

/// The dem report's `mass_scaling` (`dem.mass_scaling_time_step_s` or
/// `dem.mass_scaling_step_factor`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MassScaling {
    /// Clumps made heavier.
    pub clumps: u64,
    /// Fraction of the dynamic clumps' true mass the scaled clumps hold.
    pub scaled_mass_fraction: f64,
    /// Inertial mass added, as a fraction of the dynamic clumps' true mass.
    pub added_mass_fraction: f64,
    /// Largest factor.
    pub max_factor: f64,
}

impl MassScaling {
    /// From the dem report's `mass_scaling` object (None if absent or incomplete).
    fn from_report(v: &serde_json::Value) -> Option<Self> {
        Some(Self {
            clumps: v["clumps"].as_u64()?,
            scaled_mass_fraction: v["scaled_mass_fraction"].as_f64()?,
            added_mass_fraction: v["added_mass_fraction"].as_f64()?,
            max_factor: v["max_factor"].as_f64()?,
        })
    }
}

/// The statistics of one measure for one setting.
#[derive(Debug, Clone, Serialize)]
pub struct MeasureStats {
    /// Relative error against the reference on the same realisations, (x − x_ref)/|x_ref|:
    /// mean ± half width over the realisations where both are defined and x_ref ≠ 0.
    pub error: Option<MeanCi>,
    /// The setting's own values over the realisations (mean ± half width).
    pub value: Option<MeanCi>,
    /// The CI excludes 0 and |mean error| exceeds the reference's relative spread.
    pub significant: bool,
}

/// The statistics of one setting, per measure (aligned with [`MEASURES`]).
#[derive(Debug, Clone, Serialize)]
pub struct SettingStats {
    /// Index into the settings.
    pub setting: usize,
    /// Per measure.
    pub measures: Vec<MeasureStats>,
}

/// What the runs of one setting were (means ± CI over its realisations): their size, step and
/// mass scaling, and their speed-up over the reference on the same realisation.
#[derive(Debug, Clone, Serialize)]
pub struct SettingFacts {
    /// Index into the settings.
    pub setting: usize,
    /// Spheres.
    pub spheres: Option<MeanCi>,
    /// DEM steps (settling + push).
    pub steps: Option<MeanCi>,
    /// Critical time step at the start (after mass scaling) [s].
    pub critical_time_step_s: Option<MeanCi>,
    /// Time step at the end [s].
    pub time_step_s: Option<MeanCi>,
    /// Lowerings of the step during the run.
    pub time_step_changes: Option<MeanCi>,
    /// Speed-up in steps over the reference on the same realisation, steps_ref / steps.
    pub step_speedup: Option<MeanCi>,
    /// Speed-up in DEM CPU time over the reference on the same realisation.
    pub cpu_speedup: Option<MeanCi>,
    /// Mass scaling (None when no run of the setting scaled anything; a run that scaled
    /// nothing counts as 0 clumps, fractions 0 and factor 1).
    pub mass_scaled_clumps: Option<MeanCi>,
    /// Fraction of the true mass in scaled clumps.
    pub scaled_mass_fraction: Option<MeanCi>,
    /// Inertial mass added over the true mass.
    pub added_mass_fraction: Option<MeanCi>,
    /// Largest factor.
    pub max_mass_factor: Option<MeanCi>,
}

/// [`SettingFacts`] of every setting.
fn setting_facts(plan: &StudyPlan, runs: &[StudyRun]) -> Vec<SettingFacts> {
    let nr = plan.realisations.len();
    let c = plan.confidence;
    let ok = |s: usize, r: usize| -> Option<&StudyRun> {
        let run = &runs[s * nr + r];
        (run.status == VariantStatus::Ok).then_some(run)
    };
    let over = |s: usize, get: &dyn Fn(&StudyRun) -> Option<f64>| -> Option<MeanCi> {
        let v: Vec<f64> = (0..nr).filter_map(|r| ok(s, r).and_then(get)).collect();
        mean_ci(&v, c)
    };
    let speedup = |s: usize, get: &dyn Fn(&StudyRun) -> Option<f64>| -> Option<MeanCi> {
        let v: Vec<f64> = (0..nr)
            .filter_map(|r| match (ok(0, r).and_then(get), ok(s, r).and_then(get)) {
                (Some(a), Some(b)) if b > 0.0 => Some(a / b),
                _ => None,
            })
            .collect();
        mean_ci(&v, c)
    };
    let cpu = measure_index("cpu_time_s").expect("a measure");
    (0..plan.settings.len())
        .map(|s| {
            let scaled = (0..nr).any(|r| ok(s, r).is_some_and(|x| x.mass_scaling.is_some()));
            let ms = |get: fn(&MassScaling) -> f64, none: f64| -> Option<MeanCi> {
                if !scaled {
                    return None;
                }
                over(s, &|x| Some(x.mass_scaling.as_ref().map_or(none, get)))
            };
            SettingFacts {
                setting: s,
                spheres: over(s, &|x| x.spheres.map(|v| v as f64)),
                steps: over(s, &|x| x.steps.map(|v| v as f64)),
                critical_time_step_s: over(s, &|x| x.critical_time_step_s),
                time_step_s: over(s, &|x| x.time_step_s),
                time_step_changes: over(s, &|x| x.time_step_changes.map(|v| v as f64)),
                step_speedup: speedup(s, &|x| x.steps.map(|v| v as f64)),
                cpu_speedup: speedup(s, &|x| x.measures[cpu]),
                mass_scaled_clumps: ms(|m| m.clumps as f64, 0.0),
                scaled_mass_fraction: ms(|m| m.scaled_mass_fraction, 0.0),
                added_mass_fraction: ms(|m| m.added_mass_fraction, 0.0),
                max_mass_factor: ms(|m| m.max_factor, 1.0),
            }
        })
        .collect()
}

/// Result of a study.
#[derive(Debug, Clone, Serialize)]
pub struct StudySummary {
    /// The study file.
    pub file: PathBuf,
    /// Title.
    pub title: String,
    /// Settings, reference first.
    pub settings: Vec<Setting>,
    /// Realisations.
    pub realisations: Vec<Realisation>,
    /// Every run, setting-major.
    pub runs: Vec<StudyRun>,
    /// Per setting.
    pub stats: Vec<SettingStats>,
    /// Per setting: its runs' size, step, mass scaling and speed-up.
    pub facts: Vec<SettingFacts>,
    /// The shot-noise window of each setting [mm] and the binned samples it holds.
    pub shot_noise_windows: Vec<(f64, f64)>,
    /// The reference's relative realisation-to-realisation spread per measure: sample standard
    /// deviation over the realisations / |mean| (`None` if undefined).
    pub reference_spread: Vec<Option<f64>>,
    /// Confidence level of the intervals.
    pub confidence: f64,
    /// The measure options used.
    pub measures: MeasureSpec,
    /// Runs whose dem stage was computed in this invocation.
    pub dem_computed: usize,
    /// Runs whose dem stage came from the cache.
    pub dem_reused: usize,
    /// Failed runs.
    pub failed: usize,
    /// Runs at once, and threads of each.
    pub jobs: usize,
    /// Rayon threads of each running variant.
    pub threads_per_job: usize,
    /// Wall time of the whole study [s].
    pub wall_time_s: f64,
    /// The output directory.
    pub out_dir: PathBuf,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Options of [`study`].
#[derive(Debug, Clone, Default)]
pub struct StudyOptions {
    /// Runs at once (default: min(runs, cores)).
    pub jobs: Option<usize>,
    /// No progress lines.
    pub quiet: bool,
    /// Output directory (default `<workdir>/studies/<file stem>`).
    pub out: Option<PathBuf>,
}

/// Flattens a table of dotted or nested keys into `section.key` → value pairs (in key order).
fn flatten_table(prefix: &str, t: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(sub) => flatten_table(&key, sub, out),
            v => out.push((key, v.clone())),
        }
    }
}

/// Value as it reads in a label (strings without quotes).
fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        v => v.to_string(),
    }
}

/// Reads and checks a study file: every error names the file and the field.
pub fn load_study(file: &Path) -> Result<StudyPlan> {
    let text = std::fs::read_to_string(file)
        .with_context(|| format!("cannot read study file {}", file.display()))?;
    parse_study(&text, file)
}

/// [`load_study`] of a study file's text (`file` names it in errors and anchors its relative
/// volume paths).
pub fn parse_study(text: &str, file: &Path) -> Result<StudyPlan> {
    let spec: StudyFile = toml::from_str(text).map_err(|e| {
        anyhow!(
            "study file {}: {}",
            file.display(),
            e.to_string().trim_end()
        )
    })?;
    plan_study(spec, file)
}

/// Expands a parsed study file into its settings and realisations.
pub fn plan_study(spec: StudyFile, file: &Path) -> Result<StudyPlan> {
    let f = file.display();
    let reference = Config::from_table(
        spec.reference.clone(),
        Some(file.to_path_buf()),
        &format!("study file {f}: [reference]"),
    )?;
    let s = &spec.sample;
    // Realisations.
    let realisations: Vec<Realisation> = match s.source {
        SampleSource::Synth => {
            if s.volumes.is_some() || s.voxel_size_um.is_some() {
                bail!("study file {f}: [sample] volumes/voxel_size_um belong to source = \"volumes\", not \"synth\"");
            }
            if reference.get("synth.seed").is_some() {
                bail!("study file {f}: [reference.synth] seed: the seeds are the realisations; list them in [sample] seeds");
            }
            let seeds: Vec<u64> = match (&s.seeds, s.realisations) {
                (Some(_), Some(_)) => bail!(
                    "study file {f}: [sample] give either seeds or realisations, not both"
                ),
                (Some(v), None) => v.clone(),
                (None, Some(n)) => (1..=n as u64).collect(),
                (None, None) => bail!(
                    "study file {f}: [sample] needs seeds = [1, 2, …] or realisations = N for source = \"synth\""
                ),
            };
            for (i, x) in seeds.iter().enumerate() {
                if seeds[..i].contains(x) {
                    bail!("study file {f}: [sample] seeds: seed {x} is listed twice");
                }
            }
            seeds
                .iter()
                .map(|&seed| {
                    Ok(Realisation {
                        label: seed.to_string(),
                        source: Source::Synth,
                        overrides: vec![(
                            "synth.seed".into(),
                            toml::Value::Integer(i64::try_from(seed).map_err(|_| {
                                anyhow!("study file {f}: [sample] seeds: {seed} is too large")
                            })?),
                        )],
                    })
                })
                .collect::<Result<_>>()?
        }
        SampleSource::Volumes => {
            if s.seeds.is_some() || s.realisations.is_some() {
                bail!("study file {f}: [sample] seeds/realisations belong to source = \"synth\"; volumes are listed in volumes = [...]");
            }
            let Some(vols) = &s.volumes else {
                bail!("study file {f}: [sample] needs volumes = [\"a.tif\", …] for source = \"volumes\"");
            };
            if let Some(v) = s.voxel_size_um {
                if !(v.is_finite() && v > 0.0) {
                    bail!("study file {f}: [sample] voxel_size_um must be a positive number of micrometres, got {v}");
                }
            }
            let base = file.parent().unwrap_or(Path::new("."));
            let mut out = Vec::new();
            for v in vols {
                let p = if v.is_absolute() {
                    v.clone()
                } else {
                    base.join(v)
                };
                let path = p.canonicalize().with_context(|| {
                    format!(
                        "study file {f}: [sample] volumes: {} does not exist",
                        p.display()
                    )
                })?;
                if out
                    .iter()
                    .any(|r: &Realisation| r.source == Source::File { path: path.clone() })
                {
                    bail!(
                        "study file {f}: [sample] volumes: {} is listed twice",
                        v.display()
                    );
                }
                out.push(Realisation {
                    label: v.display().to_string(),
                    source: Source::File { path },
                    overrides: Vec::new(),
                });
            }
            out
        }
    };
    if realisations.len() < 2 {
        bail!(
            "study file {f}: [sample] needs at least 2 realisations for a confidence interval, got {}",
            realisations.len()
        );
    }
    let mut reference = reference;
    if let Some(v) = s.voxel_size_um {
        reference.set_value("import.voxel_size_um", toml::Value::Float(v))?;
    }
    // Settings.
    let mut settings = vec![Setting {
        label: "reference".into(),
        knob: "reference".into(),
        value: String::new(),
        overrides: Vec::new(),
    }];
    let check_key = |what: &str, key: &str| -> Result<()> {
        let parts: Vec<&str> = key.split('.').collect();
        if parts.len() < 2 || parts.iter().any(|p| p.is_empty()) {
            bail!("study file {f}: {what}: `{key}` is not of the form section.key (e.g. dem.time_step_safety)");
        }
        if key == "synth.seed" {
            bail!("study file {f}: {what}: synth.seed is the realisation; list the seeds in [sample] seeds");
        }
        Ok(())
    };
    for (i, k) in spec.knobs.iter().enumerate() {
        let what = format!("[[knob]] #{} ({})", i + 1, k.key);
        check_key(&what, &k.key)?;
        if k.values.is_empty() {
            bail!("study file {f}: {what}: values is empty");
        }
        if spec.knobs[..i].iter().any(|o| o.key == k.key) {
            bail!("study file {f}: {what}: the key is a knob already; put all its values in one [[knob]]");
        }
        for (j, v) in k.values.iter().enumerate() {
            if k.values[..j].contains(v) {
                bail!("study file {f}: {what}: value {v} is listed twice");
            }
            settings.push(Setting {
                label: format!("{}={}", k.name.as_deref().unwrap_or(&k.key), value_text(v)),
                knob: k.name.clone().unwrap_or_else(|| k.key.clone()),
                value: value_text(v),
                overrides: vec![(k.key.clone(), v.clone())],
            });
        }
    }
    for (i, c) in spec.combinations.iter().enumerate() {
        let what = format!("[[combination]] #{} ({})", i + 1, c.name);
        let mut set = Vec::new();
        flatten_table("", &c.set, &mut set);
        if set.is_empty() {
            bail!("study file {f}: {what}: set is empty");
        }
        for (j, (k, _)) in set.iter().enumerate() {
            check_key(&what, k)?;
            if set[..j].iter().any(|(o, _)| o == k) {
                bail!("study file {f}: {what}: {k} is set twice");
            }
        }
        if settings.iter().any(|s| s.label == c.name) {
            bail!("study file {f}: {what}: the name is taken by another setting");
        }
        settings.push(Setting {
            label: c.name.clone(),
            knob: "combination".into(),
            value: String::new(),
            overrides: set,
        });
    }
    if settings.len() < 2 {
        bail!(
            "study file {f}: no [[knob]] or [[combination]]: nothing to compare with the reference"
        );
    }
    let m = &spec.measures;
    if let Some(w) = m.shot_noise_window_mm {
        if !(w.is_finite() && w > 0.0) {
            bail!("study file {f}: [measures] shot_noise_window_mm must be > 0 mm, got {w}");
        }
    }
    if let Some(o) = m.shot_noise_overlap_percent {
        if !(0.0..100.0).contains(&o) {
            bail!("study file {f}: [measures] shot_noise_overlap_percent must be in [0, 100), got {o}");
        }
    }
    let confidence = m.confidence.unwrap_or(0.95);
    if !(confidence > 0.0 && confidence < 1.0) {
        bail!("study file {f}: [measures] confidence must be in (0, 1), got {confidence}");
    }
    let plan = StudyPlan {
        file: file.to_path_buf(),
        title: spec.title.clone().unwrap_or_else(|| {
            file.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "study".into())
        }),
        reference,
        settings,
        realisations,
        measures: spec.measures.clone(),
        confidence,
    };
    if let Some(c) = &m.pareto_cost {
        if !MEASURES.iter().any(|x| x.cost && x.column == c.as_str()) {
            let costs: Vec<&str> = MEASURES
                .iter()
                .filter(|x| x.cost)
                .map(|x| x.column)
                .collect();
            bail!(
                "study file {f}: [measures] pareto_cost = \"{c}\" is not a cost measure; expected one of {}",
                costs.join(", ")
            );
        }
    }
    if !m.short_windows {
        for (i, set) in plan.settings.iter().enumerate() {
            let (window_mm, spacing_mm) = plan.shot_noise_window_mm(i)?;
            let samples = window_mm / spacing_mm;
            if samples < MIN_WINDOW_SAMPLES * (1.0 - 1e-9) {
                bail!(
                    "study file {f}: [measures] shot_noise_window_mm = {window_mm} mm holds {samples:.1} samples at dem.smp_spacing_mm = {spacing_mm} mm (setting `{}`); a shot-noise window needs ≥ {MIN_WINDOW_SAMPLES} samples ({} mm, and a push at least that long): lengthen it, or set short_windows = true to accept noisy estimates",
                    set.label,
                    (MIN_WINDOW_SAMPLES * spacing_mm * 1e6).round() / 1e6
                );
            }
        }
    }
    Ok(plan)
}

impl StudyPlan {
    /// Runs in setting-major order: (setting, realisation).
    pub fn runs(&self) -> Vec<(usize, usize)> {
        (0..self.settings.len())
            .flat_map(|s| (0..self.realisations.len()).map(move |r| (s, r)))
            .collect()
    }

    /// The configuration of a run (reference + realisation + setting overrides).
    fn config(&self, setting: usize, realisation: usize) -> Result<Config> {
        let mut c = self.reference.clone();
        for (k, v) in self.overrides(setting, realisation) {
            c.set_value(&k, v)?;
        }
        Ok(c)
    }

    /// A setting's shot-noise window and its curve's sample spacing [mm] (on the first
    /// realisation: the spacing is a `[dem]` key, not a sample's).
    pub fn shot_noise_window_mm(&self, setting: usize) -> Result<(f64, f64)> {
        let config = self.config(setting, 0)?;
        let spacing_mm = crate::stages::dem::params(&config)
            .with_context(|| {
                format!(
                    "study file {}: setting `{}`",
                    self.file.display(),
                    self.settings[setting].label
                )
            })?
            .smp_spacing_mm;
        let window_mm = self
            .measures
            .shot_noise_window_mm
            .unwrap_or(MIN_WINDOW_SAMPLES * spacing_mm);
        Ok((window_mm, spacing_mm))
    }

    fn overrides(&self, setting: usize, realisation: usize) -> Vec<(String, toml::Value)> {
        let mut v = self.realisations[realisation].overrides.clone();
        v.extend(self.settings[setting].overrides.iter().cloned());
        v
    }
}

/// What a study would do, computing nothing: per run (setting-major), which stages are cached
/// and which would be computed (the lines of `snowpen sweep --dry-run`).
pub fn study_plan(file: &Path, workdir: &Path) -> Result<Vec<super::SweepPlanLine>> {
    let plan = load_study(file)?;
    let runs = plan.runs();
    let variants: Vec<Vec<(String, toml::Value)>> =
        runs.iter().map(|&(s, r)| plan.overrides(s, r)).collect();
    let sources: Vec<Source> = runs
        .iter()
        .map(|&(_, r)| plan.realisations[r].source.clone())
        .collect();
    super::sweep_parts::variants_plan(&plan.reference, workdir, &variants, &sources)
        .with_context(|| format!("study file {}", file.display()))
}

/// A study's plan, its runs (setting, realisation) and their sweep variants.
type PreparedStudy = (StudyPlan, Vec<(usize, usize)>, super::sweep::SweepPrep);

/// The study's plan, its runs (setting, realisation) and their sweep variants, every one
/// checked: a study compares settings on the same realisations, so an invalid run is an error
/// of the study file.
fn prepare_study(file: &Path, workdir: &Path) -> Result<PreparedStudy> {
    prepare_plan(load_study(file)?, workdir)
}

/// [`prepare_study`] of a study already read.
fn prepare_plan(plan: StudyPlan, workdir: &Path) -> Result<PreparedStudy> {
    let file = plan.file.clone();
    let f = file.display();
    let runs = plan.runs();
    let variants: Vec<Vec<(String, toml::Value)>> =
        runs.iter().map(|&(s, r)| plan.overrides(s, r)).collect();
    let sources: Vec<Source> = runs
        .iter()
        .map(|&(_, r)| plan.realisations[r].source.clone())
        .collect();
    std::fs::create_dir_all(workdir)
        .with_context(|| format!("cannot create {}", workdir.display()))?;
    let prep = prepare_variants(&plan.reference, workdir, variants, &sources)
        .with_context(|| format!("study file {f}"))?;
    for (i, p) in prep.prepared.iter().enumerate() {
        if let Err(e) = p {
            let (s, r) = runs[i];
            bail!(
                "study file {f}: setting `{}` on realisation {}: {e}",
                plan.settings[s].label,
                plan.realisations[r].label
            );
        }
    }
    Ok((plan, runs, prep))
}

/// Each realisation's runs prepared on their own (the realisation's overrides in the base, the
/// settings' as the variants), so that their shared stages are the ones every setting shares on
/// that realisation (its sample, segmentation, grains and, for DEM-only knobs, its packing).
fn realisation_preps(plan: &StudyPlan, workdir: &Path) -> Result<Vec<super::sweep::SweepPrep>> {
    plan.realisations
        .iter()
        .map(|real| {
            let mut base = plan.reference.clone();
            for (k, v) in &real.overrides {
                base.set_value(k, v.clone())?;
            }
            let variants: Vec<Vec<(String, toml::Value)>> =
                plan.settings.iter().map(|s| s.overrides.clone()).collect();
            let sources = vec![real.source.clone(); variants.len()];
            prepare_variants(&base, workdir, variants, &sources).with_context(|| {
                format!(
                    "study file {}: realisation {}",
                    plan.file.display(),
                    real.label
                )
            })
        })
        .collect()
}

/// A study's shape and cache state, computing nothing (what its Slurm scripts are written from).
#[derive(Debug, Clone)]
pub struct StudyLayout {
    /// Every run (setting-major) as a sweep variant; no stage is shared by all runs.
    pub runs: super::SweepLayout,
    /// Per realisation (label): the stages every setting shares on it, and whether they are
    /// all cached.
    pub shared: Vec<(String, Vec<String>, bool)>,
}

/// The [`StudyLayout`] of a study file in `workdir`, every run checked.
pub fn study_layout(file: &Path, workdir: &Path) -> Result<StudyLayout> {
    let (plan, _, prep) = prepare_study(file, workdir)?;
    let runs = super::sweep_parts::layout_of(&prep)?;
    let mut shared = Vec::new();
    for (real, p) in plan
        .realisations
        .iter()
        .zip(realisation_preps(&plan, workdir)?)
    {
        let l = super::sweep_parts::layout_of(&p)?;
        let fresh = l.shared == 0 || l.shared_fresh();
        shared.push((real.label.clone(), l.stages[..l.shared].to_vec(), fresh));
    }
    Ok(StudyLayout { runs, shared })
}

/// Every run of a study (setting-major) as a sweep variant with its cache state, computing
/// nothing: what `snowpen status` reads for a study array.
pub fn study_runs_layout(plan: StudyPlan, workdir: &Path) -> Result<super::SweepLayout> {
    let (_, _, prep) = prepare_plan(plan, workdir)?;
    super::sweep_parts::layout_of(&prep)
}

/// Computes or reuses, realisation after realisation with every core, the stages every setting
/// shares on it (`snowpen study FILE --only shared`: the shared job of a study on a cluster).
/// Returns per realisation its label and the stages' reports.
pub fn study_shared(
    file: &Path,
    workdir: &Path,
    quiet: bool,
) -> Result<Vec<(String, Vec<crate::pipeline::StageReport>)>> {
    let (plan, _, _) = prepare_study(file, workdir)?;
    let mut out = Vec::new();
    for (real, p) in plan
        .realisations
        .iter()
        .zip(realisation_preps(&plan, workdir)?)
    {
        let outcomes =
            run_shared(&p, quiet).with_context(|| format!("realisation {}", real.label))?;
        out.push((
            real.label.clone(),
            outcomes
                .iter()
                .map(crate::pipeline::StageReport::from_outcome)
                .collect(),
        ));
    }
    Ok(out)
}

/// Runs at once (default min(runs, cores)) and rayon threads for each.
fn jobs_and_threads(jobs: Option<usize>, runs: usize) -> (usize, usize) {
    let cores = rayon::current_num_threads().max(1);
    let jobs = jobs
        .unwrap_or_else(|| runs.min(cores))
        .clamp(1, runs.max(1));
    (jobs, (cores / jobs).max(1))
}

/// What `snowpen study FILE --only …` did for one run.
#[derive(Debug, Clone, Serialize)]
pub struct StudyPartLine {
    /// The run's number (1-based, setting-major: the order of the runs CSV).
    pub run: usize,
    /// Its setting's label.
    pub setting: String,
    /// Its realisation's label.
    pub realisation: String,
    /// `ok` or `failed`.
    pub status: VariantStatus,
    /// Why it failed.
    pub error: Option<String>,
    /// Whether its dem stage came from the cache.
    pub dem_reused: bool,
}

/// Runs only some of a study's runs (`only`: run numbers and ranges, `3`, `1-4,7`; 1-based,
/// setting-major) through the cache and writes no outputs: one array task of a study on a
/// cluster. `snowpen study FILE` afterwards reuses them and writes the outputs.
pub fn study_part(
    file: &Path,
    workdir: &Path,
    only: &str,
    opts: &StudyOptions,
) -> Result<Vec<StudyPartLine>> {
    let (plan, runs, prep) = prepare_study(file, workdir)?;
    let which: Vec<usize> = match super::parse_part(only, runs.len())? {
        super::SweepPart::Variants(v) => v.into_iter().map(|n| n - 1).collect(),
        super::SweepPart::Shared => {
            bail!("study_part runs run numbers; the shared stages are study_shared's (`--only shared`)")
        }
    };
    let shared = run_shared(&prep, opts.quiet)?;
    let (jobs, threads) = jobs_and_threads(opts.jobs, which.len());
    let results = run_variants(&prep, &shared, &which, jobs, threads, opts.quiet)?;
    // Written by `study --slurm`: leave each run's record there, as a sweep's task does, for
    // `snowpen status` (failures, job ids).
    let array_dir = super::slurm::study_array_dir(file, workdir)?;
    let records = array_dir.join(super::slurm::PLAN).exists();
    let mut lines = Vec::new();
    for (&i, r) in which.iter().zip(results) {
        let (row, run) = variant_row(&prep, i, Some(r));
        let (s, real) = runs[i];
        lines.push(StudyPartLine {
            run: i + 1,
            setting: plan.settings[s].label.clone(),
            realisation: plan.realisations[real].label.clone(),
            status: row.status,
            error: row.error.clone(),
            dem_reused: row.dem_reused,
        });
        if records {
            super::sweep_parts::write_task_record(&array_dir, i + 1, row, run)?;
        }
    }
    Ok(lines)
}

/// Runs a study: every (setting × realisation) through the stage cache, `jobs` at a time; then
/// the measures, statistics, runs CSV, Markdown table, Pareto figure and JSON summary in the
/// output directory.
pub fn study(file: &Path, workdir: &Path, opts: &StudyOptions) -> Result<StudySummary> {
    let t0 = Instant::now();
    if opts.jobs == Some(0) {
        bail!("--jobs must be ≥ 1");
    }
    let (plan, runs, prep) = prepare_study(file, workdir)?;
    let quiet = opts.quiet;
    let shared = run_shared(&prep, quiet)?;
    let all: Vec<usize> = (0..runs.len()).collect();
    let (jobs, threads_per_job) = jobs_and_threads(opts.jobs, runs.len());
    if !quiet {
        eprintln!(
            "study {}: {} settings × {} realisations = {} runs, {jobs} at a time × {threads_per_job} thread{} each",
            plan.title,
            plan.settings.len(),
            plan.realisations.len(),
            runs.len(),
            if threads_per_job == 1 { "" } else { "s" }
        );
    }
    let results = run_variants(&prep, &shared, &all, jobs, threads_per_job, quiet)?;
    let mut study_runs = Vec::new();
    for (i, r) in results.into_iter().enumerate() {
        let (row, run) = variant_row(&prep, i, Some(r));
        let (s, real) = runs[i];
        let mut sr = StudyRun {
            setting: s,
            realisation: real,
            status: row.status,
            error: row.error.clone(),
            measures: vec![None; MEASURES.len()],
            spheres: None,
            steps: None,
            broken_bonds: row.broken_bonds,
            shot_noise_windows: None,
            critical_time_step_s: None,
            time_step_s: None,
            time_step_changes: None,
            mass_scaling: None,
            dem_reused: row.dem_reused,
            dem_dir: row.dem_dir.clone(),
        };
        if let Some(run) = &run {
            let config = plan.config(s, real)?;
            if let Err(e) = measure_run(&mut sr, run, &config, &plan.measures) {
                sr.status = VariantStatus::Failed;
                sr.error = Some(format!("measures: {e:#}"));
            }
        }
        study_runs.push(sr);
    }
    let (stats, reference_spread) = statistics(&plan, &study_runs);
    let facts = setting_facts(&plan, &study_runs);
    let shot_noise_windows = (0..plan.settings.len())
        .map(|s| plan.shot_noise_window_mm(s).map(|(w, d)| (w, w / d)))
        .collect::<Result<Vec<_>>>()?;
    let failed = study_runs
        .iter()
        .filter(|r| r.status == VariantStatus::Failed)
        .count();
    let dem_reused = study_runs
        .iter()
        .filter(|r| r.status == VariantStatus::Ok && r.dem_reused)
        .count();
    let out_dir = opts.out.clone().unwrap_or_else(|| {
        let stem = file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "study".into());
        workdir.join("studies").join(stem)
    });
    let mut summary = StudySummary {
        file: file.to_path_buf(),
        title: plan.title.clone(),
        settings: plan.settings.clone(),
        realisations: plan.realisations.clone(),
        runs: study_runs,
        stats,
        facts,
        shot_noise_windows,
        reference_spread,
        confidence: plan.confidence,
        measures: plan.measures.clone(),
        dem_computed: runs.len() - failed - dem_reused,
        dem_reused,
        failed,
        jobs,
        threads_per_job,
        wall_time_s: 0.0,
        out_dir: out_dir.clone(),
        files: Vec::new(),
    };
    summary.files = study_report::write_outputs(&summary, &out_dir)?;
    summary.wall_time_s = t0.elapsed().as_secs_f64();
    Ok(summary)
}

/// Fills a run's measures from its dem stage's report and binned force curve.
fn measure_run(
    sr: &mut StudyRun,
    run: &RunSummary,
    config: &Config,
    spec: &MeasureSpec,
) -> Result<()> {
    let dem = run
        .stages
        .iter()
        .find(|s| s.stage == "dem")
        .ok_or_else(|| anyhow!("the chain has no dem stage"))?;
    let info = &dem.info;
    let set = |sr: &mut StudyRun, col: &str, v: Option<f64>| {
        if let Some(i) = measure_index(col) {
            sr.measures[i] = v.filter(|x| x.is_finite());
        }
    };
    set(sr, "mean_force_N", info["force"]["mean_n"].as_f64());
    set(sr, "std_force_N", info["force"]["std_n"].as_f64());
    let spheres = info["spheres"].as_u64();
    let steps = match (info["settle_steps"].as_u64(), info["push_steps"].as_u64()) {
        (Some(a), Some(b)) => Some(a + b),
        _ => None,
    };
    sr.spheres = spheres;
    sr.steps = steps;
    sr.critical_time_step_s = info["critical_time_step_s"].as_f64();
    sr.time_step_s = info["time_step_s"].as_f64();
    sr.time_step_changes = info["time_step_changes"].as_array().map(|a| a.len() as u64);
    sr.mass_scaling = MassScaling::from_report(&info["mass_scaling"]);
    set(
        sr,
        "sphere_steps",
        spheres.zip(steps).map(|(a, b)| a as f64 * b as f64),
    );
    set(
        sr,
        "dem_wall_time_s",
        info[crate::stages::dem::STEPS_WALL_TIME_KEY].as_f64(),
    );
    set(
        sr,
        "cpu_time_s",
        info[crate::stages::dem::CPU_TIME_KEY].as_f64(),
    );
    let reached_mm = info["reached_depth_m"].as_f64().map(|d| d * 1e3);
    set(
        sr,
        "broken_bonds_per_mm",
        match (sr.broken_bonds, reached_mm) {
            (Some(b), Some(d)) if d > 0.0 => Some(b as f64 / d),
            _ => None,
        },
    );
    // The binned curve: correlation length and shot noise.
    let scene_params = crate::stages::dem::params(config)?;
    let spacing_mm = scene_params.smp_spacing_mm;
    let curve = dem.dir.join(scene::run::files::FORCE_BINNED);
    let p = snowpen_smp::Profile::from_csv(&curve)
        .with_context(|| format!("cannot read {}", curve.display()))?;
    set(
        sr,
        "corr_length_mm",
        snowpen_smp::signal::correlation_length_mm(&p.force_n, spacing_mm),
    );
    let window_mm = spec
        .shot_noise_window_mm
        .unwrap_or(MIN_WINDOW_SAMPLES * spacing_mm);
    let r_mm = info["probe_radius_m"]
        .as_f64()
        .ok_or_else(|| anyhow!("the dem report has no probe_radius_m"))?
        * 1e3;
    let sn = snowpen_smp::ShotNoiseParams {
        window_mm,
        overlap_percent: spec.shot_noise_overlap_percent.unwrap_or(50.0),
        cone_area_mm2: std::f64::consts::PI * r_mm * r_mm,
    }
    .check()?;
    let last = p.distance_mm.last().copied().unwrap_or(0.0);
    let full: Vec<snowpen_smp::ShotNoiseWindow> = if p.distance_mm.len() >= 2 {
        snowpen_smp::shotnoise::shot_noise(&p.distance_mm, &p.force_n, &sn)?
            .into_iter()
            .filter(|w| {
                w.distance_mm - window_mm / 2.0 >= -1e-9
                    && w.distance_mm + window_mm / 2.0 <= last + 1e-9
            })
            .collect()
    } else {
        Vec::new()
    };
    sr.shot_noise_windows = Some(full.len());
    // The median over the full windows, if every one has an estimate.
    let med = |get: &dyn Fn(&snowpen_smp::ShotNoiseWindow) -> Option<f64>| {
        let v: Vec<f64> = full
            .iter()
            .filter_map(get)
            .filter(|x| x.is_finite())
            .collect();
        if !v.is_empty() && v.len() == full.len() {
            snowpen_core::median(&v)
        } else {
            None
        }
    };
    set(sr, "shot_noise_lambda_per_mm", med(&|w| w.lambda_per_mm));
    set(sr, "shot_noise_f0_N", med(&|w| w.f0_n));
    set(sr, "shot_noise_delta_mm", med(&|w| w.delta_mm));
    let p2015 = snowpen_smp::parameterization::Parameterization::P2015;
    set(
        sr,
        "p2015_density_kg_m3",
        med(&|w| match (w.force_median_n, w.element_size_mm) {
            (Some(fm), Some(l)) if fm > 0.0 && l > 0.0 => Some(p2015.density_kg_m3(fm, l)),
            _ => None,
        }),
    );
    Ok(())
}

/// Per setting and measure: the error against the reference on the same realisations and the
/// setting's values (mean ± CI); and the reference's relative spread per measure.
fn statistics(plan: &StudyPlan, runs: &[StudyRun]) -> (Vec<SettingStats>, Vec<Option<f64>>) {
    let nr = plan.realisations.len();
    let value = |s: usize, r: usize, m: usize| -> Option<f64> {
        let run = &runs[s * nr + r];
        (run.status == VariantStatus::Ok)
            .then_some(run.measures[m])
            .flatten()
    };
    let c = plan.confidence;
    let reference_spread: Vec<Option<f64>> = (0..MEASURES.len())
        .map(|m| {
            let v: Vec<f64> = (0..nr).filter_map(|r| value(0, r, m)).collect();
            mean_ci(&v, c)
                .filter(|ci| ci.mean != 0.0)
                .map(|ci| ci.std / ci.mean.abs())
        })
        .collect();
    let stats = (0..plan.settings.len())
        .map(|s| SettingStats {
            setting: s,
            measures: (0..MEASURES.len())
                .map(|m| {
                    let errors: Vec<f64> = (0..nr)
                        .filter_map(|r| match (value(s, r, m), value(0, r, m)) {
                            (Some(x), Some(x0)) if x0 != 0.0 => Some((x - x0) / x0.abs()),
                            _ => None,
                        })
                        .collect();
                    let vals: Vec<f64> = (0..nr).filter_map(|r| value(s, r, m)).collect();
                    let error = if s == 0 { None } else { mean_ci(&errors, c) };
                    let significant = match (error, reference_spread[m]) {
                        (Some(e), Some(spread)) => {
                            e.mean.abs() > e.half_width && e.mean.abs() > spread
                        }
                        _ => false,
                    };
                    MeasureStats {
                        error,
                        value: mean_ci(&vals, c),
                        significant,
                    }
                })
                .collect(),
        })
        .collect();
    (stats, reference_spread)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(text: &str) -> Result<StudyPlan> {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.toml");
        std::fs::write(&p, text).unwrap();
        load_study(&p)
    }

    const GOOD: &str = r#"
[sample]
source = "synth"
seeds = [3, 4]
[reference.dem]
target_depth_m = 1e-4
[[knob]]
key = "dem.time_step_safety"
values = [0.3, 0.8]
[[combination]]
name = "coarse"
set = { "packing.deletion_rate" = 0.8, packing = { r_min_vox = 4.0 } }
"#;

    #[test]
    fn a_study_file_expands_to_settings_times_realisations() {
        let p = plan(GOOD).unwrap();
        let labels: Vec<&str> = p.settings.iter().map(|s| s.label.as_str()).collect();
        assert_eq!(
            labels,
            [
                "reference",
                "dem.time_step_safety=0.3",
                "dem.time_step_safety=0.8",
                "coarse"
            ]
        );
        assert_eq!(p.runs().len(), 8);
        assert_eq!(
            p.overrides(3, 1),
            vec![
                ("synth.seed".to_string(), toml::Value::Integer(4)),
                ("packing.r_min_vox".to_string(), toml::Value::Float(4.0)),
                ("packing.deletion_rate".to_string(), toml::Value::Float(0.8)),
            ]
        );
        let c = p.config(1, 0).unwrap();
        assert_eq!(
            c.get("dem.time_step_safety"),
            Some(&toml::Value::Float(0.3))
        );
        assert_eq!(c.get("dem.target_depth_m"), Some(&toml::Value::Float(1e-4)));
        assert_eq!(c.get("synth.seed"), Some(&toml::Value::Integer(3)));
    }

    /// The study files shipped in docs/studies plan to the settings their text lists, and every
    /// run of them builds a valid chain (every stage's parameters checked), so a renamed key or
    /// a bad value in a documented study fails here rather than in a user's hour-long run.
    #[test]
    fn the_bundled_study_files_plan_and_build() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/studies");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        files.sort();
        assert!(
            files.len() >= 3,
            "study files in {}: {files:?}",
            dir.display()
        );
        let work = tempfile::tempdir().unwrap();
        for f in &files {
            let p = load_study(f).unwrap_or_else(|e| panic!("{}: {e:#}", f.display()));
            // The expected count from the raw TOML: reference + every knob value + combinations.
            let raw: toml::Table = toml::from_str(&std::fs::read_to_string(f).unwrap()).unwrap();
            let count = |k: &str| raw.get(k).and_then(|v| v.as_array()).map_or(0, |a| a.len());
            let values: usize = raw.get("knob").and_then(|v| v.as_array()).map_or(0, |a| {
                a.iter()
                    .map(|k| k["values"].as_array().unwrap().len())
                    .sum()
            });
            assert_eq!(
                p.settings.len(),
                1 + values + count("combination"),
                "{}",
                f.display()
            );
            assert_eq!(p.settings[0].label, "reference");
            assert!(p.realisations.len() >= 2, "{}", f.display());
            for (s, r) in p.runs() {
                let c = p.config(s, r).unwrap();
                let pipe = crate::pipeline::Pipeline::new(c, Source::Synth, work.path())
                    .unwrap_or_else(|e| panic!("{} run ({s}, {r}): {e:#}", f.display()));
                if let Err(e) = pipe.build() {
                    panic!("{} setting {}: {e:#}", f.display(), p.settings[s].label);
                }
            }
        }
    }

    #[test]
    fn bad_study_files_name_the_file_and_the_field() {
        let cases = [
            (GOOD.replace("seeds = [3, 4]", "seedz = [3, 4]"), "seedz"),
            (
                GOOD.replace("seeds = [3, 4]", "seeds = [3]"),
                "at least 2 realisations",
            ),
            (
                GOOD.replace("seeds = [3, 4]", "seeds = [3, 3]"),
                "seed 3 is listed twice",
            ),
            (
                GOOD.replace("values = [0.3, 0.8]", "values = []"),
                "values is empty",
            ),
            (
                GOOD.replace("\"dem.time_step_safety\"", "\"time_step_safety\""),
                "not of the form section.key",
            ),
            (
                GOOD.replace("\"dem.time_step_safety\"", "\"synth.seed\""),
                "synth.seed is the realisation",
            ),
            (GOOD.replace("source = \"synth\"", "source = \"ct\""), "ct"),
            (
                GOOD.replace("[reference.dem]", "reference = 3\n[reference.dem]"),
                "reference",
            ),
            (GOOD.replace("[[combination]]", "[[combo]]"), "combo"),
        ];
        for (text, field) in cases {
            match plan(&text) {
                Ok(_) => panic!("accepted a study file with a bad {field}"),
                Err(e) => {
                    let e = format!("{e:#}");
                    assert!(e.contains("s.toml") && e.contains(field), "{field}: {e}");
                }
            }
        }
    }

    #[test]
    fn volume_realisations_resolve_against_the_study_file() {
        let dir = tempfile::tempdir().unwrap();
        for f in ["a.tif", "b.tif"] {
            std::fs::write(dir.path().join(f), b"x").unwrap();
        }
        let p = dir.path().join("v.toml");
        let text = |vols: &str| {
            format!(
                "[sample]\nsource = \"volumes\"\nvolumes = {vols}\nvoxel_size_um = 10.0\n[[knob]]\nkey = \"dem.damping\"\nvalues = [0.1]\n"
            )
        };
        std::fs::write(&p, text(r#"["a.tif", "b.tif"]"#)).unwrap();
        let plan = load_study(&p).unwrap();
        let want = |f: &str| Source::File {
            path: dir.path().join(f).canonicalize().unwrap(),
        };
        assert_eq!(plan.realisations[0].source, want("a.tif"));
        assert_eq!(plan.realisations[1].source, want("b.tif"));
        assert_eq!(plan.realisations[1].label, "b.tif");
        assert_eq!(
            plan.reference.get("import.voxel_size_um"),
            Some(&toml::Value::Float(10.0))
        );
        for (vols, says) in [
            (r#"["a.tif", "c.tif"]"#, "c.tif does not exist"),
            (r#"["a.tif", "./a.tif"]"#, "listed twice"),
        ] {
            std::fs::write(&p, text(vols)).unwrap();
            let e = format!("{:#}", load_study(&p).unwrap_err());
            assert!(e.contains("v.toml") && e.contains(says), "{e}");
        }
    }

    #[test]
    fn the_pareto_cost_must_be_a_cost_measure() {
        let p = plan(&format!(
            "{GOOD}[measures]\npareto_cost = \"sphere_steps\"\n"
        ))
        .unwrap();
        assert_eq!(p.measures.pareto_cost.as_deref(), Some("sphere_steps"));
        let e = format!(
            "{:#}",
            plan(&format!(
                "{GOOD}[measures]\npareto_cost = \"mean_force_N\"\n"
            ))
            .unwrap_err()
        );
        assert!(
            e.contains("s.toml")
                && e.contains("pareto_cost = \"mean_force_N\" is not a cost measure")
                && e.contains("sphere_steps"),
            "{e}"
        );
    }

    #[test]
    fn shot_noise_windows_shorter_than_100_samples_are_refused_unless_asked_for() {
        // 0.1 mm at the SMP's spacing 0.004134 mm holds 24.2 samples; 100 need 0.4134 mm.
        let short = format!("{GOOD}[measures]\nshot_noise_window_mm = 0.1\n");
        let e = format!("{:#}", plan(&short).unwrap_err());
        assert!(
            e.contains("s.toml")
                && e.contains("24.2 samples")
                && e.contains("(0.4134 mm")
                && e.contains("short_windows = true"),
            "{e}"
        );
        plan(&format!("{short}short_windows = true\n")).unwrap();
        // The default window is 100 samples of each setting's own spacing.
        let p = plan(GOOD).unwrap();
        for s in 0..p.settings.len() {
            let (w, d) = p.shot_noise_window_mm(s).unwrap();
            assert!((w - 0.4134).abs() < 1e-12 && (w / d - 100.0).abs() < 1e-9);
        }
        // A fixed 0.5 mm window is long enough at the SMP's spacing (121 samples) but not for
        // a setting that bins at 0.01 mm (50 samples): that setting is named.
        let coarse = format!(
            "{GOOD}[[knob]]\nkey = \"dem.smp_spacing_mm\"\nvalues = [0.01]\n[measures]\nshot_noise_window_mm = 0.5\n"
        );
        let e = format!("{:#}", plan(&coarse).unwrap_err());
        assert!(
            e.contains("50.0 samples") && e.contains("setting `dem.smp_spacing_mm=0.01`"),
            "{e}"
        );
    }

    /// The dem report's `mass_scaling` as the penetration writes it reads back field by field.
    #[test]
    fn mass_scaling_reads_the_penetration_report() {
        let r = scene::run::MassScalingReport {
            clumps: 7,
            scaled_mass_fraction: 0.25,
            added_mass_fraction: 0.5,
            max_factor: 3.5,
        };
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(
            MassScaling::from_report(&v),
            Some(MassScaling {
                clumps: 7,
                scaled_mass_fraction: 0.25,
                added_mass_fraction: 0.5,
                max_factor: 3.5
            })
        );
        assert_eq!(MassScaling::from_report(&serde_json::Value::Null), None);
    }

    /// Speed-ups are paired ratios reference / setting; within a setting that scaled masses on
    /// some realisations, a realisation that scaled nothing counts as 0 (factor 1).
    #[test]
    fn setting_facts_pair_the_speed_up_and_fill_unscaled_runs() {
        let p = plan(GOOD).unwrap();
        let cpu = measure_index("cpu_time_s").unwrap();
        let mut runs = Vec::new();
        // (setting, realisation): steps, CPU [s].
        let cases = [
            (1000, 10.0),
            (2000, 20.0),
            (500, 5.0),
            (1000, 10.0),
            (250, 2.0),
            (1000, 10.0),
            (1000, 10.0),
            (2000, 20.0),
        ];
        for (i, (steps, t)) in cases.iter().enumerate() {
            let mut r = run(i / 2, i % 2, &[]);
            r.steps = Some(*steps);
            r.measures[cpu] = Some(*t);
            runs.push(r);
        }
        runs[4].mass_scaling = Some(MassScaling {
            clumps: 10,
            scaled_mass_fraction: 0.4,
            added_mass_fraction: 0.6,
            max_factor: 5.0,
        });
        let f = setting_facts(&p, &runs);
        let s1 = f[1].step_speedup.unwrap();
        assert!((s1.mean - 2.0).abs() < 1e-12 && s1.half_width < 1e-12);
        // Setting 2: step ratios 4 and 2 (mean 3, std √2, t(0.975, 1) = 12.7062); CPU 5 and 2.
        let s2 = f[2].step_speedup.unwrap();
        assert!((s2.mean - 3.0).abs() < 1e-12);
        assert!((s2.half_width - 12.7062).abs() < 1e-3, "{s2:?}");
        assert!((f[2].cpu_speedup.unwrap().mean - 3.5).abs() < 1e-12);
        assert!((f[2].steps.unwrap().mean - 625.0).abs() < 1e-12);
        let mean = |v: Option<MeanCi>| v.unwrap().mean;
        assert!((mean(f[2].mass_scaled_clumps) - 5.0).abs() < 1e-12);
        assert!((mean(f[2].scaled_mass_fraction) - 0.2).abs() < 1e-12);
        assert!((mean(f[2].added_mass_fraction) - 0.3).abs() < 1e-12);
        assert!((mean(f[2].max_mass_factor) - 3.0).abs() < 1e-12);
        assert!(f[1].scaled_mass_fraction.is_none() && f[0].max_mass_factor.is_none());
        assert!((f[0].step_speedup.unwrap().mean - 1.0).abs() < 1e-12);
    }

    fn run(setting: usize, realisation: usize, values: &[Option<f64>]) -> StudyRun {
        let mut measures = vec![None; MEASURES.len()];
        measures[..values.len()].copy_from_slice(values);
        StudyRun {
            setting,
            realisation,
            status: VariantStatus::Ok,
            error: None,
            measures,
            spheres: None,
            steps: None,
            broken_bonds: None,
            shot_noise_windows: None,
            critical_time_step_s: None,
            time_step_s: None,
            time_step_changes: None,
            mass_scaling: None,
            dem_reused: false,
            dem_dir: None,
        }
    }

    #[test]
    fn errors_are_paired_by_realisation_and_judged_against_the_reference_spread() {
        let mut p = plan(GOOD).unwrap();
        p.realisations.push(p.realisations[0].clone());
        // Measure 0 (mean force) on 3 realisations; reference 1.0, 1.1, 0.9 (spread 10 %).
        // Setting 1: +20 % on each (significant); setting 2: +5 %, −5 %, +3 % (inside the
        // spread); setting 3: 2.0, 1.2, 1.1 (each paired with its own realisation's reference).
        // Measure 1: the reference is 0 on realisation 0, so only realisations 1 and 2 pair.
        let refs = [1.0, 1.1, 0.9];
        let mut runs = Vec::new();
        for (r, x) in refs.iter().enumerate() {
            runs.push(run(0, r, &[Some(*x)]));
        }
        for (r, x) in refs.iter().enumerate() {
            runs.push(run(1, r, &[Some(x * 1.2)]));
        }
        for (r, (x, e)) in refs.iter().zip([0.05, -0.05, 0.03]).enumerate() {
            runs.push(run(2, r, &[Some(x * (1.0 + e))]));
        }
        for (r, x) in refs.iter().enumerate() {
            runs.push(run(3, r, &[Some(x + 0.1 * r as f64)]));
        }
        runs[9].measures[0] = Some(2.0);
        for (r, run) in runs.iter_mut().enumerate() {
            run.measures[1] = Some(match (r / 3, r % 3) {
                (0, 0) => 0.0,
                (0, _) => 1.0,
                _ => 1.5,
            });
        }
        let (stats, spread) = statistics(&p, &runs);
        assert!((spread[0].unwrap() - 0.1).abs() < 1e-12, "{spread:?}");
        let e1 = stats[1].measures[0].error.unwrap();
        assert!(
            (e1.mean - 0.2).abs() < 1e-12 && e1.half_width < 1e-12,
            "{e1:?}"
        );
        assert!(stats[1].measures[0].significant);
        let e2 = stats[2].measures[0].error.unwrap();
        assert!((e2.mean - 0.01).abs() < 1e-12);
        assert!(!stats[2].measures[0].significant);
        // Setting 3: errors (2 − 1)/1 = 1, (1.2 − 1.1)/1.1, (1.1 − 0.9)/0.9.
        let e3 = stats[3].measures[0].error.unwrap();
        let want = (1.0 + 0.1 / 1.1 + 0.2 / 0.9) / 3.0;
        assert_eq!(e3.n, 3);
        assert!((e3.mean - want).abs() < 1e-12, "{e3:?}");
        let e = stats[1].measures[1].error.unwrap();
        assert_eq!((e.n, e.mean), (2, 0.5));
        // A measure the runs do not have: no statistics, not significant.
        assert!(stats[1].measures[2].error.is_none() && !stats[1].measures[2].significant);
        assert!(stats[0].measures[0].error.is_none());
    }
}
