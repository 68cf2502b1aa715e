//! Adapters between the cache and the stage crates: each turns a configuration section into a
//! stage crate's `XxxParams`, reads its input artifacts from the cache, calls the crate's pure
//! `run`, and writes the artifacts.
//!
//! | step    | crate             | config section | files written                              |
//! |---------|-------------------|----------------|--------------------------------------------|
//! | import  | `snowpen-volume`  | `[import]`     | `volume.npy` + `volume.json`, `import.json`|
//! | synth   | `snowpen-synth`   | `[synth]`      | `volume.npy` (CT grey) + ground truth      |
//! | segment | `snowpen-segment` | `[segment]`    | `phases.npy` (u8) + `summary.json`         |
//! | grains  | `snowpen-grains`  | `[grains]`     | `grains.npy` (u32), `grain_props.json`, `bonds.json/.csv` |
//! | packing | `snowpen-packing` | `[packing]`    | `spheres.csv`, `bonds.csv`, `clumps.csv`, `bond_pairs.csv` |
//! | dem     | `snowpen-penetration` + `snowpen-dem` | `[dem]` | `probe_force_binned.csv` (`distance_mm,force_N`), `probe_force.bin`, plots, VTU + `.pvd` |
//! | post    | `snowpen-smp`     | `[post]`       | `simulated_{samples,shotnoise,P2015,CR2020}.csv`, profile plot |

use crate::cache::Stage;
use crate::config::Config;
use crate::pipeline::StepDef;
use anyhow::Result;

pub mod dem;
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

static SOURCE_STEPS: &[StepDef] = &[
    StepDef {
        name: "import",
        inputs: &[],
        build: import::build,
    },
    StepDef {
        name: "synth",
        inputs: &[],
        build: synth::build,
    },
];

static CHAIN_STEPS: &[StepDef] = &[
    StepDef {
        name: "segment",
        inputs: &["source"],
        build: segment::build,
    },
    StepDef {
        name: "grains",
        inputs: &["segment"],
        build: grains::build,
    },
    StepDef {
        name: "packing",
        inputs: &["grains"],
        build: packing::build,
    },
    StepDef {
        name: "dem",
        inputs: &["packing"],
        build: dem::build,
    },
    StepDef {
        name: "post",
        inputs: &["dem"],
        build: post::build,
    },
];

/// The possible first steps (`import` for a user file, `synth` for the demo).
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
pub fn full_config_toml(config: &Config) -> Result<String> {
    let mut out = String::from(
        "# snowpen configuration: every parameter with its default (units in the names).\n\
         # Use with `snowpen run INPUT --config snowpen.toml`; override with --set section.key=value.\n",
    );
    let sections: Vec<(&str, toml::Value)> = vec![
        ("import", toml::Value::try_from(import::params(config)?)?),
        ("synth", toml::Value::try_from(synth::params(config)?)?),
        ("segment", toml::Value::try_from(segment::params(config)?)?),
        ("grains", toml::Value::try_from(grains::params(config)?)?),
        ("packing", toml::Value::try_from(packing::params(config)?)?),
        ("dem", toml::Value::try_from(dem::params(config)?)?),
        ("post", toml::Value::try_from(post::params(config)?)?),
    ];
    for (name, value) in sections {
        let mut t = toml::Table::new();
        t.insert(name.to_string(), value);
        out.push('\n');
        out.push_str(toml::to_string(&t)?.trim_end());
        out.push('\n');
    }
    Ok(out)
}

/// Builds a stage box (helper for the step tables).
pub(crate) fn boxed<S: Stage + 'static>(s: S) -> Result<Box<dyn Stage>> {
    Ok(Box::new(s))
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
