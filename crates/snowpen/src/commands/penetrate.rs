//! `penetrate`: the chain `packing → dem → post` on an external packing (CSV form of
//! `snowpen-packing`), run by the pipeline with a [`Source::Packing`] source, through the cache.

use crate::config::Config;
use crate::pipeline::{Pipeline, RunOptions, RunSummary, Source};
use crate::stages::external_packing::ExternalPackingSource;
use anyhow::{Context, Result};
use std::path::Path;

/// Runs the penetration scene on an external packing through the cache; copies the force
/// curve, plots and summary into `out` if given. Returns the run summary.
/// Unless `allow_lost_bonds`, a listed bond that finds no sphere pair is an error.
#[allow(clippy::too_many_arguments)]
pub fn penetrate(
    config: &Config,
    spheres: &Path,
    bonds: Option<&Path>,
    tolerance_m: f64,
    allow_lost_bonds: bool,
    workdir: &Path,
    out: Option<&Path>,
    quiet: bool,
) -> Result<RunSummary> {
    // A full snowpen.toml is accepted; only [dem] and [post] matter here.
    let source = Source::Packing(ExternalPackingSource {
        spheres: spheres.to_path_buf(),
        bonds: bonds.map(Path::to_path_buf),
        bond_tolerance_m: tolerance_m,
        allow_lost_bonds,
    });
    let pipeline = Pipeline::new(config.clone(), source, workdir)?;
    let summary = pipeline.run(&RunOptions {
        quiet,
        ..Default::default()
    })?;
    if let Some(out) = out {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        for r in &summary.stages[1..] {
            for f in &r.outputs {
                if f.ends_with(".csv")
                    || f.ends_with(".pnt")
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
    Ok(summary)
}
