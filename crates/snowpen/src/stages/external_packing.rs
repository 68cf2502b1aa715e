//! The packing step of `snowpen penetrate`: imports an external packing (the CSV form of
//! `snowpen-packing`: `spheres.csv` and optionally `bonds.csv`) into the cache as the packing
//! artifact, so that the dem and post stages run on it as on our own. It is the source of the
//! chain `packing → dem → post` ([`crate::pipeline::Source::Packing`]).

use super::StageDecl;
use crate::artifacts;
use crate::cache::{Resolved, StageContext};
use crate::pipeline::{BuildContext, Source};
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::path::PathBuf;

/// Where the external packing is and how its bonds are matched (the `penetrate` options).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ExternalPackingSource {
    /// The spheres CSV.
    pub spheres: PathBuf,
    /// The bonds CSV, if any.
    pub bonds: Option<PathBuf>,
    /// Gap [m] up to which a listed bond's grains count as touching (`--bond-tolerance-m`).
    pub bond_tolerance_m: f64,
    /// Run without the listed bonds that find no sphere pair, instead of refusing.
    pub allow_lost_bonds: bool,
}

/// Not read from a configuration section (the `penetrate` options give it), but a stage's params.
impl crate::config::SectionKeys for ExternalPackingSource {
    const UNSET_KEYS: &'static [(&'static str, &'static str)] = &[("bonds", "no bonds")];
}

/// The external packing step.
pub struct ExternalPacking;

/// Version of the external import (bump when what it writes changes).
pub const EXTERNAL_PACKING_VERSION: u32 = 2;

/// The checked import: the source and the blake3 digest of its files.
pub struct ExternalJob {
    source: ExternalPackingSource,
    digest: String,
}

impl StageDecl for ExternalPacking {
    const NAME: &'static str = "packing";
    const INPUTS: &'static [&'static str] = &[];
    const OUTPUTS: &'static [&'static str] = &["spheres.csv", "bonds.csv", "clumps.csv"];
    type Params = ExternalPackingSource;
    type Valid = ExternalJob;
    /// Its own version: what it writes depends on `snowpen_packing::io` only, not on the
    /// packing stage's parameters (2 = the packing version it had when the two were one).
    fn crate_version() -> u32 {
        EXTERNAL_PACKING_VERSION
    }
    fn params(ctx: &BuildContext) -> Result<ExternalPackingSource> {
        match ctx.source {
            Source::Packing(p) => Ok(p.clone()),
            _ => bail!("the external packing step needs a packing source (`snowpen penetrate`)"),
        }
    }
    /// Digests the files now (edits invalidate the cache).
    fn check(p: &ExternalPackingSource, _: &BuildContext) -> Result<ExternalJob> {
        let tolerance_m = p.bond_tolerance_m;
        if !(tolerance_m.is_finite() && tolerance_m >= 0.0) {
            bail!("--bond-tolerance-m must be ≥ 0, got {tolerance_m}");
        }
        let mut h = blake3::Hasher::new();
        for f in std::iter::once(&p.spheres).chain(&p.bonds) {
            let bytes = std::fs::read(f).with_context(|| format!("cannot read {}", f.display()))?;
            h.update(&(bytes.len() as u64).to_le_bytes());
            h.update(&bytes);
        }
        Ok(ExternalJob {
            source: p.clone(),
            digest: h.finalize().to_hex().to_string(),
        })
    }
    fn key(p: &ExternalPackingSource, job: &ExternalJob) -> Value {
        json!({
            "external_csv_blake3": job.digest,
            "bond_tolerance_m": p.bond_tolerance_m,
            "bond_round_off_ulps": snowpen_packing::io::ROUND_OFF_ULPS,
            "allow_lost_bonds": p.allow_lost_bonds,
        })
    }
    /// Unless `allow_lost_bonds`, a listed bond that finds no sphere pair is an error.
    fn run(job: &ExternalJob, _inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let s = &job.source;
        let packing =
            snowpen_packing::read_external_csv(&s.spheres, s.bonds.as_deref(), s.bond_tolerance_m)?;
        if let (false, Some(b)) = (s.allow_lost_bonds, &s.bonds) {
            if let Err(e) = snowpen_packing::require_all_bonds(&packing, b) {
                bail!(
                    "{e}; raise --bond-tolerance-m, or pass --allow-lost-bonds to run without them"
                );
            }
        }
        artifacts::packing::write(ctx.out_dir, &packing)?;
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
            "source_spheres_csv": s.spheres,
            "source_bonds_csv": s.bonds,
        }))
    }
}
