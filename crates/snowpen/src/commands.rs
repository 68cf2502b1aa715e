//! The commands beyond a plain run: parameter sweeps on the cached packing, penetration of an
//! external packing, and SMP analysis of `.pnt` (or simulated CSV) files.

use crate::cache::{Cache, Resolved, Stage, StageContext};
use crate::config::{parse_sweep, Config};
use crate::pipeline::{Pipeline, RunOptions, RunSummary, Source};
use crate::progress::BarProgress;
use crate::scene;
use crate::stages::{self, dem};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One variant of a sweep and what it gave.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    /// The overrides of this variant (`section.key` → value).
    pub overrides: Vec<(String, String)>,
    /// Mean binned probe force over the push [N].
    pub mean_force_n: Option<f64>,
    /// Standard deviation of the binned force [N].
    pub std_force_n: Option<f64>,
    /// Peak binned force [N].
    pub peak_force_n: Option<f64>,
    /// Sphere-pair bonds broken.
    pub broken_bonds: Option<u64>,
    /// Wall time of the dem stage [s] (of its original computation when reused).
    pub dem_wall_time_s: f64,
    /// Whether the dem stage was reused from the cache.
    pub dem_reused: bool,
    /// Whether the packing was reused from the cache.
    pub packing_reused: bool,
    /// The dem output directory.
    pub dem_dir: PathBuf,
}

/// Result of a sweep.
#[derive(Debug, Clone, Serialize)]
pub struct SweepSummary {
    /// One row per variant, in order (cartesian product, last `--set` varying fastest).
    pub rows: Vec<SweepRow>,
    /// Summary table (CSV) and overlay plots written.
    pub files: Vec<PathBuf>,
    /// Full run summaries of each variant.
    pub runs: Vec<RunSummary>,
}

/// Expands `--set a=1,2 --set b=x,y` into the cartesian product of overrides.
pub fn expand_sweep(sets: &[String]) -> Result<Vec<Vec<(String, toml::Value)>>> {
    if sets.is_empty() {
        bail!(
            "sweep needs at least one --set section.key=v1,v2,… (e.g. dem.cohesion_pa=1e5,1e6,1e7)"
        );
    }
    let mut variants: Vec<Vec<(String, toml::Value)>> = vec![vec![]];
    for s in sets {
        let (key, values) = parse_sweep(s)?;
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

/// Runs every variant through the cache (variants share every stage their parameters do not
/// touch: a dem-only sweep reuses the packing) and writes the table and overlay plots into
/// `<workdir>/sweeps/<timestamp>/`.
pub fn sweep(
    base: &Config,
    source: &Source,
    workdir: &Path,
    sets: &[String],
    quiet: bool,
) -> Result<SweepSummary> {
    let variants = expand_sweep(sets)?;
    // Check every variant's configuration before running any.
    let mut pipelines = Vec::new();
    for v in &variants {
        let mut c = base.clone();
        for (k, val) in v {
            c.set_value(k, val.clone())?;
        }
        let p = Pipeline::new(c, source.clone(), workdir)?;
        p.build()
            .with_context(|| format!("sweep variant {}", describe(v)))?;
        pipelines.push(p);
    }
    let mut rows = Vec::new();
    let mut runs = Vec::new();
    for (v, p) in variants.iter().zip(&pipelines) {
        if !quiet {
            eprintln!("sweep variant {}", describe(v));
        }
        let s = p.run(&RunOptions {
            until: Some("dem".into()),
            force: None,
            quiet,
        })?;
        let dem = s
            .stages
            .iter()
            .find(|r| r.stage == "dem")
            .context("the chain has no dem stage")?;
        let packing_reused = s
            .stages
            .iter()
            .find(|r| r.stage == "packing")
            .map(|r| r.action == crate::cache::Action::Reused)
            .unwrap_or(false);
        let f = &dem.info["force"];
        rows.push(SweepRow {
            overrides: v
                .iter()
                .map(|(k, val)| (k.clone(), val.to_string()))
                .collect(),
            mean_force_n: f["mean_n"].as_f64(),
            std_force_n: f["std_n"].as_f64(),
            peak_force_n: f["peak_n"].as_f64(),
            broken_bonds: dem.info["broken_bonds"].as_u64(),
            dem_wall_time_s: dem.wall_time_s,
            dem_reused: dem.action == crate::cache::Action::Reused,
            packing_reused,
            dem_dir: dem.dir.clone(),
        });
        runs.push(s);
    }
    let out = workdir
        .join("sweeps")
        .join(crate::cache::utc_now_rfc3339().replace(':', ""));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut files = Vec::new();
    let csv = out.join("sweep_summary.csv");
    std::fs::write(&csv, sweep_csv(&rows))
        .with_context(|| format!("cannot write {}", csv.display()))?;
    files.push(csv);
    files.extend(overlay_plot(&rows, &out.join("sweep_force_overlay"))?);
    Ok(SweepSummary { rows, files, runs })
}

fn describe(v: &[(String, toml::Value)]) -> String {
    v.iter()
        .map(|(k, val)| format!("{k}={val}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The sweep table as CSV (one column per swept key, then the results with units).
pub fn sweep_csv(rows: &[SweepRow]) -> String {
    let mut s = String::new();
    if let Some(first) = rows.first() {
        for (k, _) in &first.overrides {
            let _ = write!(s, "{k},");
        }
    }
    s.push_str("mean_force_N,std_force_N,peak_force_N,broken_bonds,dem_wall_time_s,dem_reused,packing_reused\n");
    let opt = |x: Option<f64>| x.map(|v| v.to_string()).unwrap_or_default();
    for r in rows {
        for (_, v) in &r.overrides {
            let _ = write!(s, "{v},");
        }
        let _ = writeln!(
            s,
            "{},{},{},{},{:.3},{},{}",
            opt(r.mean_force_n),
            opt(r.std_force_n),
            opt(r.peak_force_n),
            r.broken_bonds.map(|b| b.to_string()).unwrap_or_default(),
            r.dem_wall_time_s,
            r.dem_reused,
            r.packing_reused
        );
    }
    s
}

/// Human-readable sweep table.
pub fn format_sweep(s: &SweepSummary) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<40} {:>12} {:>12} {:>12} {:>8} {:>9}  cache",
        "variant", "mean F [N]", "std F [N]", "peak F [N]", "broken", "dem [s]"
    );
    let f = |x: Option<f64>| x.map(|v| format!("{v:.4e}")).unwrap_or_else(|| "-".into());
    for r in &s.rows {
        let name = r
            .overrides
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(" ");
        let cache = format!(
            "packing {}, dem {}",
            if r.packing_reused {
                "reused"
            } else {
                "computed"
            },
            if r.dem_reused { "reused" } else { "computed" }
        );
        let _ = writeln!(
            out,
            "{:<40} {:>12} {:>12} {:>12} {:>8} {:>9.2}  {cache}",
            name,
            f(r.mean_force_n),
            f(r.std_force_n),
            f(r.peak_force_n),
            r.broken_bonds
                .map(|b| b.to_string())
                .unwrap_or_else(|| "-".into()),
            r.dem_wall_time_s
        );
    }
    for p in &s.files {
        let _ = writeln!(out, "wrote {}", p.display());
    }
    out
}

fn overlay_plot(rows: &[SweepRow], stem: &Path) -> Result<Vec<PathBuf>> {
    use snowpen_post::plot::{Chart, Figure, Series, PALETTE};
    let mut chart = Chart {
        title: "sweep: probe force vs depth (moving average)".into(),
        x_label: "depth [mm]".into(),
        y_label: "force [N]".into(),
        ..Default::default()
    };
    for (i, r) in rows.iter().enumerate() {
        let curve = r.dem_dir.join(scene::run::files::FORCE_BINNED);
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

/// Analyses SMP files (`.pnt`, or `distance_mm,force_N` CSV) into `out`; one line per file.
/// A bad file is reported and the batch goes on. Returns (reports as JSON, number of failures).
pub fn smp(config: &Config, files: &[PathBuf], out: &Path) -> Result<(Vec<Value>, usize)> {
    config.check_sections(&crate::pipeline::known_sections())?;
    let params = stages::post::params(config)?;
    let valid = params.check().context("section [post]")?;
    let results = snowpen_post::analyse_profiles(files, out, &valid);
    let mut failures = 0;
    let mut lines = Vec::new();
    for (f, r) in files.iter().zip(results) {
        match r {
            Ok(rep) => lines.push(json!({ "input": f, "ok": true, "report": rep })),
            Err(e) => {
                failures += 1;
                lines.push(json!({ "input": f, "ok": false, "error": e.to_string() }));
            }
        }
    }
    Ok((lines, failures))
}
