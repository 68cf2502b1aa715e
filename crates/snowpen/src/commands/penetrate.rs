//! `penetrate`: the penetration scene on an external packing (CSV form of `snowpen-packing`),
//! through the cache.

use crate::cache::{Cache, Resolved, Stage, StageContext};
use crate::config::Config;
use crate::pipeline::{RunSummary, Source};
use crate::progress::BarProgress;
use crate::stages::{self, dem};
use anyhow::{bail, Context, Result};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// The `packing` stage of `penetrate`: imports an external packing (CSV form of
/// `snowpen-packing`) into the cache, so that the dem stage runs on it as on our own.
pub struct ExternalPacking {
    spheres: PathBuf,
    bonds: Option<PathBuf>,
    tolerance_m: f64,
    allow_lost_bonds: bool,
    digest: String,
}

impl ExternalPacking {
    /// Digests the files now (edits invalidate the cache).
    /// Unless `allow_lost_bonds`, a listed bond that finds no sphere pair is an error.
    pub fn new(
        spheres: &Path,
        bonds: Option<&Path>,
        tolerance_m: f64,
        allow_lost_bonds: bool,
    ) -> Result<Self> {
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
            allow_lost_bonds,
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
        json!({
            "external_csv_blake3": self.digest,
            "bond_tolerance_m": self.tolerance_m,
            "bond_round_off_ulps": snowpen_packing::io::ROUND_OFF_ULPS,
            "allow_lost_bonds": self.allow_lost_bonds,
        })
    }
    fn run(&self, _inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let packing = snowpen_packing::read_external_csv(
            &self.spheres,
            self.bonds.as_deref(),
            self.tolerance_m,
        )?;
        if let (false, Some(b)) = (self.allow_lost_bonds, &self.bonds) {
            if let Err(e) = snowpen_packing::require_all_bonds(&packing, b) {
                bail!(
                    "{e}; raise --bond-tolerance-m, or pass --allow-lost-bonds to run without them"
                );
            }
        }
        snowpen_packing::write_packing(ctx.out_dir, &packing)?;
        let c = snowpen_packing::BondCounts::of(&packing);
        Ok(json!({
            "spheres": packing.spheres.len(),
            "clumps": packing.clumps.len(),
            "bonds": packing.bonds.len(),
            "bonds_listed": c.listed,
            "bonds_kept": c.kept,
            "bonds_lost": c.lost,
            "bond_contacts": c.contacts,
            "contacts_per_bond": c.contacts_per_bond,
            "source_spheres_csv": self.spheres,
            "source_bonds_csv": self.bonds,
        }))
    }
}

/// Runs the penetration scene on an external packing through the cache; copies the force
/// curve, plots and summary into `out` if given. Returns the run summary.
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
    let t0 = std::time::Instant::now();
    // A full snowpen.toml is accepted; only [dem] and [post] matter here.
    config.check_sections(&crate::pipeline::known_sections())?;
    let (cache, cleaned) = Cache::open(workdir)?;
    let ext = ExternalPacking::new(spheres, bonds, tolerance_m, allow_lost_bonds)?;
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
