//! Simulated against measured SMP signals per µCT layer of SnowEx pit 2S7 (issue #22 item 5,
//! the scaffolding: it compares whatever simulated runs it is given).
//!
//! `cargo run --release -p snowpen-lab --example validation_compare -- --runs RUNS.csv
//! [--exponent N] [--docs DIR] [--name NAME]`
//!
//! `RUNS.csv` lists the simulated pushes, `ct_file,seed,probe_radius_mm,results_dir`: the
//! layer (its CTAn report, as in `DOCS/data/snowex_2s7_smp_layers.csv`), the seed of its
//! matched sample, the cone's base radius and a `snowpen` run's `results` directory (with
//! `dem/probe_force_binned.csv` and `post/simulated_{shotnoise,P2015}.csv`). Per run: the mean
//! and SD of the force from the depth where the cone is fully embedded (R / tan 30°) to the end,
//! the mean shot-noise f₀ and the mean P2015 density of the post stage (none when the post stage
//! wrote no `simulated_P2015.csv`: it writes none for a curve shorter than P2015's 2.5 mm
//! window). The mean force is scaled
//! to the SMP's 2.5 mm cone by (2.5 mm / R)^N (default N = 2: force ∝ projected area; the
//! measured exponent is in docs/validation-snowex.md). Writes `DOCS/data/snowex_2s7_comparison.csv`,
//! the figure `DOCS/img/validation_compare.{png,svg}` and the table between the
//! `validation_compare` markers of `DOCS/validation-snowex.md`. With `--name NAME` (letters,
//! digits, `_`, `-`): `snowex_2s7_comparison_NAME.csv`, `validation_compare_NAME.{png,svg}` and
//! the `validation_compare NAME` markers instead, so several sets of runs have their own table.

use anyhow::{bail, Context, Result};
use snowpen_viz::plot::{Chart, Figure, Series, PALETTE};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const SMP_RADIUS_MM: f64 = 2.5;

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

/// A CSV file as header → column of strings.
fn read_csv(path: &Path) -> Result<Vec<BTreeMap<String, String>>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .with_context(|| format!("{}: empty", path.display()))?
        .split(',')
        .map(str::to_string)
        .collect();
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        // The fields used here hold no quoted commas; a quoted note at the end is cut off.
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() < header.len() {
            bail!(
                "{}:{}: {} fields, expected {}",
                path.display(),
                i + 2,
                cells.len(),
                header.len()
            );
        }
        rows.push(
            header
                .iter()
                .cloned()
                .zip(cells.iter().map(|c| c.to_string()))
                .collect(),
        );
    }
    Ok(rows)
}

fn num(row: &BTreeMap<String, String>, key: &str, path: &Path) -> Result<Option<f64>> {
    match row.get(key).map(String::as_str) {
        None => bail!("{}: no column `{key}`", path.display()),
        Some("") => Ok(None),
        Some(v) => v
            .parse()
            .map(Some)
            .with_context(|| format!("{}: `{key}` = `{v}` is not a number", path.display())),
    }
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn range(v: &[f64]) -> (f64, f64) {
    v.iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)))
}

/// One simulated push.
struct Run {
    seed: u64,
    radius_mm: f64,
    mean_force_n: f64,
    sd_force_n: f64,
    f0_n: Option<f64>,
    p2015_density: Option<f64>,
}

fn read_run(dir: &Path, seed: u64, radius_mm: f64) -> Result<Run> {
    let curve = dir.join("dem/probe_force_binned.csv");
    let rows = read_csv(&curve)?;
    let embed_mm = radius_mm / 30f64.to_radians().tan();
    let mut f = Vec::new();
    for r in &rows {
        let (Some(z), Some(v)) = (num(r, "distance_mm", &curve)?, num(r, "force_N", &curve)?)
        else {
            bail!("{}: empty cell", curve.display());
        };
        if z >= embed_mm {
            f.push(v);
        }
    }
    if f.len() < 2 {
        bail!(
            "{}: fewer than 2 bins below the full-embedding depth {embed_mm:.3} mm",
            curve.display()
        );
    }
    let m = mean(&f).expect("non-empty");
    let sd = (f.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (f.len() - 1) as f64).sqrt();
    let col_mean = |file: &str, key: &str, optional: bool| -> Result<Option<f64>> {
        let p = dir.join("post").join(file);
        if optional && !p.exists() {
            return Ok(None);
        }
        let mut v = Vec::new();
        for r in &read_csv(&p)? {
            v.extend(num(r, key, &p)?);
        }
        Ok(mean(&v))
    };
    Ok(Run {
        seed,
        radius_mm,
        mean_force_n: m,
        sd_force_n: sd,
        f0_n: col_mean("simulated_shotnoise.csv", "L2012_f0", false)?,
        p2015_density: col_mean("simulated_P2015.csv", "P2015_density", true)?,
    })
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let runs_path = PathBuf::from(arg(&args, "--runs").context("--runs RUNS.csv is required")?);
    let exponent: f64 = arg(&args, "--exponent").map_or(Ok(2.0), |s| s.parse())?;
    if !exponent.is_finite() {
        bail!("--exponent must be finite");
    }
    let docs = PathBuf::from(arg(&args, "--docs").unwrap_or_else(|| "docs".into()));
    let name = arg(&args, "--name");
    if let Some(n) = &name {
        if n.is_empty()
            || !n
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            bail!("--name must be letters, digits, `_` or `-`, got `{n}`");
        }
    }
    let (marker, suffix) = match &name {
        Some(n) => (format!("validation_compare {n}"), format!("_{n}")),
        None => ("validation_compare".to_string(), String::new()),
    };
    let begin = format!("<!-- generated by {marker}: begin -->");
    let end = format!("<!-- generated by {marker}: end -->");
    let img = format!("validation_compare{suffix}");
    let base = runs_path.parent().unwrap_or(Path::new("."));

    // Measured: per layer, the three profiles.
    let smp_path = docs.join("data/snowex_2s7_smp_layers.csv");
    let ct_path = docs.join("data/snowex_2s7_ct_layers.csv");
    let smp = read_csv(&smp_path)?;
    let ct = read_csv(&ct_path)?;

    // Simulated: per layer, its runs.
    let mut by_layer: BTreeMap<String, Vec<Run>> = BTreeMap::new();
    for r in read_csv(&runs_path)? {
        let file = r
            .get("ct_file")
            .context("RUNS.csv: no column `ct_file`")?
            .clone();
        let seed = num(&r, "seed", &runs_path)?.context("RUNS.csv: empty seed")? as u64;
        let radius = num(&r, "probe_radius_mm", &runs_path)?.context("RUNS.csv: empty radius")?;
        if !radius.is_finite() || radius <= 0.0 {
            bail!("RUNS.csv: probe_radius_mm must be finite and > 0, got {radius}");
        }
        let dir = base.join(
            r.get("results_dir")
                .context("RUNS.csv: no column `results_dir`")?,
        );
        if !ct.iter().any(|c| c.get("file") == Some(&file)) {
            bail!("RUNS.csv: `{file}` is not a report of the layer table");
        }
        by_layer
            .entry(file)
            .or_default()
            .push(read_run(&dir, seed, radius)?);
    }
    if by_layer.is_empty() {
        bail!("{}: no run", runs_path.display());
    }

    let mut csv = String::from(
        "ct_file,top_cm,bottom_cm,ct_density_kg_m3,seed,probe_radius_mm,mean_force_N,sd_force_N,\
         mean_force_5mm_N,f0_N,P2015_density_kg_m3,measured_mean_force_N,measured_f0_N,\
         measured_P2015_density_kg_m3,force_ratio,f0_ratio,P2015_to_ct_density\n",
    );
    let mut md = format!(
        "{begin}\n\nSimulated mean force scaled to the 2.5 mm cone by (2.5 mm / R)^{exponent}; \
         measured: mean over the profiles with data in the layer; ratio = simulated / measured.\n\n\
         | span [cm] | µCT ρ | runs (R [mm]) | measured mean F [N] | simulated F at R [N] | \
         scaled to 5 mm [N] | F ratio | measured f₀ [N] | simulated f₀ [N] | f₀ ratio | \
         simulated P2015 ρ | / µCT ρ |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    let (mut f_meas_pts, mut f_sim_pts, mut bars) = (Vec::new(), Vec::new(), Vec::new());
    let (mut rho_ct_pts, mut rho_sim_pts, mut rho_meas_pts) = (Vec::new(), Vec::new(), Vec::new());
    for (file, runs) in &by_layer {
        let c = ct
            .iter()
            .find(|c| c.get("file") == Some(file))
            .expect("checked");
        let top = num(c, "top_cm", &ct_path)?.context("top_cm")?;
        let bottom = num(c, "bottom_cm", &ct_path)?.context("bottom_cm")?;
        let rho_ct = num(c, "density_kg_m3", &ct_path)?.context("density")?;
        let h = 0.5 * (top + bottom);
        let (mut mf, mut mf0, mut mrho) = (Vec::new(), Vec::new(), Vec::new());
        for s in smp.iter().filter(|s| s.get("ct_file") == Some(file)) {
            if let Some(v) = num(s, "mean_force_N", &smp_path)? {
                mf.push(v);
                f_meas_pts.push((v.log10(), h));
            }
            mf0.extend(num(s, "f0_N", &smp_path)?);
            mrho.extend(num(s, "P2015_density_kg_m3", &smp_path)?);
        }
        let (meas_f, meas_f0, meas_rho) = (mean(&mf), mean(&mf0), mean(&mrho));
        let scaled: Vec<f64> = runs
            .iter()
            .map(|r| r.mean_force_n * (SMP_RADIUS_MM / r.radius_mm).powf(exponent))
            .collect();
        for (r, s) in runs.iter().zip(&scaled) {
            let ratio = |a: Option<f64>, b: Option<f64>| match (a, b) {
                (Some(a), Some(b)) if b != 0.0 => format!("{}", a / b),
                _ => String::new(),
            };
            let o = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
            csv.push_str(&format!(
                "{file},{top},{bottom},{rho_ct},{},{},{},{},{s},{},{},{},{},{},{},{},{}\n",
                r.seed,
                r.radius_mm,
                r.mean_force_n,
                r.sd_force_n,
                o(r.f0_n),
                o(r.p2015_density),
                o(meas_f),
                o(meas_f0),
                o(meas_rho),
                ratio(Some(*s), meas_f),
                ratio(r.f0_n, meas_f0),
                ratio(r.p2015_density, Some(rho_ct)),
            ));
        }
        let sm = mean(&scaled).expect("a run");
        let (slo, shi) = range(&scaled);
        f_sim_pts.push((sm.log10(), h));
        bars.push(Series::line(
            "",
            vec![(slo.log10(), h), (shi.log10(), h)],
            (150, 150, 150),
        ));
        rho_ct_pts.push((rho_ct, h));
        if let Some(v) = meas_rho {
            rho_meas_pts.push((v, h));
        }
        let sim_f0: Vec<f64> = runs.iter().filter_map(|r| r.f0_n).collect();
        let sim_rho: Vec<f64> = runs.iter().filter_map(|r| r.p2015_density).collect();
        for &v in &sim_rho {
            rho_sim_pts.push((v, h));
        }
        let radii: Vec<String> = runs.iter().map(|r| format!("{}", r.radius_mm)).collect();
        let raw: Vec<f64> = runs.iter().map(|r| r.mean_force_n).collect();
        let (rlo, rhi) = range(&raw);
        let fmt = |v: Option<f64>, d: usize| v.map_or("–".into(), |x| format!("{x:.d$}"));
        let div = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) if b != 0.0 => format!("{:.3}", a / b),
            _ => "–".into(),
        };
        md.push_str(&format!(
            "| {top}–{bottom} | {rho_ct:.1} | {} ({}) | {} | {:.2e} ({rlo:.2e}–{rhi:.2e}) | {sm:.4} ({slo:.4}–{shi:.4}) | {} | {} | {} | {} | {} | {} |\n",
            runs.len(),
            radii.join(", "),
            fmt(meas_f, 3),
            mean(&raw).expect("a run"),
            div(Some(sm), meas_f),
            fmt(meas_f0, 4),
            fmt(mean(&sim_f0), 5),
            div(mean(&sim_f0), meas_f0),
            fmt(mean(&sim_rho), 0),
            div(mean(&sim_rho), Some(rho_ct)),
        ));
    }
    md.push_str(&format!("\n![comparison](img/{img}.png)\n\n{end}"));
    let out_csv = docs.join(format!("data/snowex_2s7_comparison{suffix}.csv"));
    std::fs::write(&out_csv, csv).with_context(|| format!("writing {}", out_csv.display()))?;
    let doc = docs.join("validation-snowex.md");
    let old =
        std::fs::read_to_string(&doc).with_context(|| format!("reading {}", doc.display()))?;
    let new = match (old.find(&begin), old.find(&end)) {
        (Some(a), Some(b)) if b > a => format!("{}{}{}", &old[..a], md, &old[b + end.len()..]),
        _ => bail!("{} has no `{begin}` … `{end}` block", doc.display()),
    };
    std::fs::write(&doc, new)?;

    let mut force_series = bars;
    force_series.push(Series::points(
        "measured (each profile, layer mean)",
        f_meas_pts,
        PALETTE[0],
        4,
    ));
    force_series.push(Series::points(
        &format!("simulated, scaled (2.5 mm / R)^{exponent} (mean; bar: min–max)"),
        f_sim_pts,
        PALETTE[1],
        5,
    ));
    let fig = Figure {
        panels: vec![
            Chart {
                title: "SnowEx 2S7: mean force".into(),
                x_label: "log₁₀ mean force [N]".into(),
                y_label: "height above ground [cm]".into(),
                series: force_series,
                y_range: Some((0.0, 82.0)),
                ..Chart::default()
            },
            Chart {
                title: "SnowEx 2S7: density".into(),
                x_label: "density [kg/m³]".into(),
                y_label: "height above ground [cm]".into(),
                series: vec![
                    Series::points("µCT", rho_ct_pts, PALETTE[0], 4),
                    Series::points(
                        "P2015 of the measured profiles (mean)",
                        rho_meas_pts,
                        PALETTE[2],
                        4,
                    ),
                    Series::points("P2015 of the simulated curves", rho_sim_pts, PALETTE[1], 5),
                ],
                y_range: Some((0.0, 82.0)),
                ..Chart::default()
            },
        ],
        rows: 1,
        cols: 2,
        width: 1300,
        height: 600,
    };
    fig.render(&docs.join("img").join(&img))?;
    println!(
        "{} layers, {} runs; wrote {}, {}, {}",
        by_layer.len(),
        by_layer.values().map(Vec::len).sum::<usize>(),
        out_csv.display(),
        docs.join("img").join(format!("{img}.png")).display(),
        doc.display()
    );
    Ok(())
}
