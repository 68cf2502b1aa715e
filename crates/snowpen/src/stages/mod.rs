//! The stage adapter: one trait, [`StageDecl`], that every stage declares once (its name, the
//! versions, its section's parameters → their checked form, the artifacts it reads and writes,
//! and its run), and one generic [`Adapter`] that turns a declaration into a cache [`Stage`].
//! Artifact files are read and written by [`crate::artifacts`] only.
//!
//! | step    | crate             | config section | reads          | files written                |
//! |---------|-------------------|----------------|----------------|------------------------------|
//! | import  | `snowpen-volume`  | `[import]`     | the user file  | grey volume, `import.json`   |
//! | synth   | `snowpen-synth`   | `[synth]`      | —              | grey volume (CT) + ground truth |
//! | segment | `snowpen-segment` | `[segment]`    | grey volume    | phases, `summary.json`, `segment_slice.png` |
//! | grains  | `snowpen-grains`  | `[grains]`     | phases         | labels, grain and bond tables, `summary.json`, `grains_slice.png` |
//! | packing | `snowpen-packing` | `[packing]`    | grains         | packing, `report.json`       |
//! | packing (`penetrate`) | `snowpen-packing` | CLI options | external CSV | packing |
//! | dem     | `snowpen-penetration` + `snowpen-dem` | `[dem]` | packing | `probe_force_binned.csv` (`distance_mm,force_N`), `probe_force.bin`, plots, VTU + `.pvd` |
//! | post    | `snowpen-smp`     | `[post]`       | force curve    | `simulated_{samples,shotnoise,P2015,CR2020}.csv`, profile plot, `simulated.pnt` |

use crate::cache::{Resolved, Stage, StageContext};
use crate::config::{canonical_value, Config, SectionKeys};
use crate::pipeline::{BuildContext, StepDef};
use anyhow::{bail, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::Value;

pub mod dem;
pub mod external_packing;
pub mod grains;
pub mod import;
pub mod packing;
pub mod post;
pub mod segment;
pub mod synth;

/// Version of the driver's storage layout, combined into every stage's version.
pub const STORAGE_VERSION: u32 = 1;

/// Combines a stage crate's `STAGE_VERSION` with [`STORAGE_VERSION`].
pub const fn version(stage_version: u32) -> u32 {
    stage_version * 1000 + STORAGE_VERSION
}

/// Sections read by the driver that are not stages.
pub const EXTRA_SECTIONS: &[&str] = &[];

/// One stage, declared once. The generic [`Adapter`] does the rest: building from the
/// configuration (parameters checked before anything runs), the cache key, and checking after
/// a run that every declared output exists.
pub trait StageDecl: Sized + 'static {
    /// Stage name: its directory under `stages/` and its configuration section.
    const NAME: &'static str;
    /// The steps whose outputs it reads (`"source"` = the first step of the chain).
    const INPUTS: &'static [&'static str];
    /// The files every run writes (others, such as snapshots, may come with them).
    const OUTPUTS: &'static [&'static str];
    /// Its parameters, as the configuration gives them.
    type Params: Serialize + DeserializeOwned + Default + Sync + SectionKeys;
    /// Their checked form, what `run` gets.
    type Valid: Sync;
    /// The stage crate's `STAGE_VERSION`; the adapter combines it with [`STORAGE_VERSION`].
    fn crate_version() -> u32;
    /// Its parameters from the configuration (by default: the `[NAME]` section).
    fn params(ctx: &BuildContext) -> Result<Self::Params> {
        ctx.config.section(Self::NAME)
    }
    /// Checks the parameters (the stage crate's `check()`); may look at the source.
    fn check(params: &Self::Params, ctx: &BuildContext) -> Result<Self::Valid>;
    /// What of it enters the cache key (by default: every parameter, keys sorted).
    fn key(params: &Self::Params, _valid: &Self::Valid) -> Value {
        canonical_value(params).unwrap_or(Value::Null)
    }
    /// Reads the input artifacts, runs the stage crate, writes the output artifacts into
    /// `ctx.out_dir`; returns the small summary kept in the manifest.
    fn run(valid: &Self::Valid, inputs: &[Resolved], ctx: &StageContext) -> Result<Value>;
}

/// A declared stage with its parameters checked: the cache's [`Stage`].
pub struct Adapter<D: StageDecl> {
    params: D::Params,
    valid: D::Valid,
}

impl<D: StageDecl> Adapter<D> {
    /// Checks `params` (with the build context) into a runnable stage.
    pub fn new(params: D::Params, ctx: &BuildContext) -> Result<Self> {
        let valid = D::check(&params, ctx)?;
        Ok(Self { params, valid })
    }

    /// Builds the stage from the configuration.
    pub fn from_context(ctx: &BuildContext) -> Result<Self> {
        Self::new(D::params(ctx)?, ctx)
    }

    /// The parameters as given.
    pub fn params(&self) -> &D::Params {
        &self.params
    }

    /// The checked parameters.
    pub fn valid(&self) -> &D::Valid {
        &self.valid
    }
}

impl<D: StageDecl> Stage for Adapter<D> {
    fn name(&self) -> &str {
        D::NAME
    }
    fn version(&self) -> u32 {
        version(D::crate_version())
    }
    fn params(&self) -> Value {
        D::key(&self.params, &self.valid)
    }
    fn run(&self, inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        if inputs.len() != D::INPUTS.len() {
            bail!(
                "stage {} reads {} input(s) ({}), got {}",
                D::NAME,
                D::INPUTS.len(),
                D::INPUTS.join(", "),
                inputs.len()
            );
        }
        let info = D::run(&self.valid, inputs, ctx)?;
        let missing: Vec<&str> = D::OUTPUTS
            .iter()
            .copied()
            .filter(|f| !ctx.out_dir.join(f).exists())
            .collect();
        if !missing.is_empty() {
            bail!(
                "stage {} did not write {} (a bug in its run)",
                D::NAME,
                missing.join(", ")
            );
        }
        Ok(info)
    }
}

/// The step-table constructor of a declared stage.
pub fn build<D: StageDecl>(ctx: &BuildContext) -> Result<Box<dyn Stage>> {
    Ok(Box::new(Adapter::<D>::from_context(ctx)?))
}

/// The step of a declared stage.
const fn step<D: StageDecl>() -> StepDef {
    StepDef {
        name: D::NAME,
        inputs: D::INPUTS,
        build: build::<D>,
    }
}

/// The parameters of `D`'s section in a configuration (defaults filled in, unknown keys refused).
pub fn section_params<D: StageDecl>(config: &Config) -> Result<D::Params> {
    config.section(D::NAME)
}

static SOURCE_STEPS: &[StepDef] = &[
    step::<import::Import>(),
    step::<synth::Synth>(),
    step::<external_packing::ExternalPacking>(),
];

static CHAIN_STEPS: &[StepDef] = &[
    step::<segment::Segment>(),
    step::<grains::Grains>(),
    step::<packing::PackingStage>(),
    step::<dem::Dem>(),
    step::<post::Post>(),
];

/// The possible first steps (`import` for a user file, `synth` for the demo, the external
/// packing of `penetrate`).
pub fn source_steps() -> &'static [StepDef] {
    SOURCE_STEPS
}

/// The steps after the source, in order (only those wired in this build).
pub fn chain_steps() -> &'static [StepDef] {
    CHAIN_STEPS
}

/// Parameters `snowpen demo` uses unless the user sets them: a 64³ sample of rounded grains and
/// a short, speed-scaled push, so that the whole chain runs in well under 2 minutes on 2 cores.
pub const DEMO_DEFAULTS: &[(&str, &str)] = &[
    ("synth.shape_zyx_vox", "[64, 64, 64]"),
    ("synth.mean_grain_radius_um", "60.0"),
    ("synth.seed", "2026"),
    ("packing.r_min_vox", "3.0"),
    ("dem.probe_speed_m_per_s", "0.5"),
    ("dem.target_depth_m", "3.0e-4"),
    ("dem.snapshot_count", "4"),
];

/// Applies [`DEMO_DEFAULTS`] where the user has not set a value.
pub fn apply_demo_defaults(config: &mut Config) -> Result<()> {
    for (key, value) in DEMO_DEFAULTS {
        if config.get(key).is_none() {
            config.set_value(key, crate::config::parse_value(value))?;
        }
    }
    Ok(())
}

/// The full configuration (every section with every default, the user's values applied) as TOML.
/// Keys unset by default ([`SectionKeys::UNSET_KEYS`]) are comments saying what unset means.
pub fn full_config_toml(config: &Config) -> Result<String> {
    let mut out = String::from(
        "# snowpen configuration: every parameter with its default (units in the names).\n\
         # Use with `snowpen run INPUT --config snowpen.toml`; override with --set section.key=value.\n\
         # Commented keys are unset by default; uncomment one and give a value to set it.\n",
    );
    let sections = [
        section_toml("import", &import::params(config)?)?,
        section_toml("synth", &synth::params(config)?)?,
        section_toml("segment", &segment::params(config)?)?,
        section_toml("grains", &grains::params(config)?)?,
        section_toml("packing", &packing::params(config)?)?,
        section_toml("dem", &dem::params(config)?)?,
        section_toml("post", &post::params(config)?)?,
    ];
    for text in sections {
        out.push('\n');
        out.push_str(&text);
    }
    Ok(out)
}

/// Section `name` as TOML: `params`' values, then in each (sub-)table a comment
/// `# key = (unset: what that means)` for each of its unset keys that `params` leaves unset.
fn section_toml<P: Serialize + SectionKeys>(name: &str, params: &P) -> Result<String> {
    let value = toml::Value::try_from(params)?;
    let mut t = toml::Table::new();
    t.insert(name.to_string(), value.clone());
    let text = toml::to_string(&t)?;
    // The tables of the text, each its header and its lines (blank lines dropped).
    let mut tables: Vec<(String, Vec<&str>)> = Vec::new();
    for line in text.lines() {
        if let Some(header) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            tables.push((header.to_string(), vec![line]));
        } else if let Some((_, lines)) = tables.last_mut() {
            if !line.trim().is_empty() {
                lines.push(line);
            }
        }
    }
    let mut out = String::new();
    for (header, lines) in &tables {
        for line in lines {
            out.push_str(line);
            out.push('\n');
        }
        for (dotted, meaning) in P::UNSET_KEYS {
            let (table, key) = match dotted.rsplit_once('.') {
                Some((sub, key)) => (format!("{name}.{sub}"), key),
                None => (name.to_string(), *dotted),
            };
            let set = dotted
                .split('.')
                .try_fold(&value, |v, p| v.get(p))
                .is_some();
            if table == *header && !set {
                out.push_str(&format!("# {key} = (unset: {meaning})\n"));
            }
        }
        out.push('\n');
    }
    out.pop();
    Ok(out)
}

/// The middle z-slice of a grid for a stage's slice figure: (its index k, the values of plane k
/// in row-major (y, x) order, (nz, ny, nx)).
pub fn middle_z_slice<T: Copy>(
    grid: &ndarray::Array3<T>,
) -> (usize, Vec<T>, (usize, usize, usize)) {
    let k = grid.dim().0 / 2;
    let plane = grid
        .index_axis(ndarray::Axis(0), k)
        .iter()
        .copied()
        .collect();
    (k, plane, grid.dim())
}
