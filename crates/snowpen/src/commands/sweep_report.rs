//! The report of a sweep: its table (CSV and terminal text) and its overlay and trend plots.

use super::sweep::{action_word, SweepRow, SweepSummary, VariantStatus};
use anyhow::{Context, Result};
use snowpen_penetration as scene;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The sweep table as CSV: one column per swept key, then the results with units, then
/// `status` and `error` (one row per variant, in variant order).
pub fn sweep_csv(rows: &[SweepRow]) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<String> = rows
        .first()
        .map(|r| r.overrides.iter().map(|(k, _)| k.clone()).collect())
        .unwrap_or_default();
    header.extend(
        [
            "mean_force_N",
            "std_force_N",
            "peak_force_N",
            "broken_bonds",
            "dem_wall_time_s",
            "variant_wall_time_s",
            "dem_reused",
            "packing_reused",
            "status",
            "error",
        ]
        .map(String::from),
    );
    w.write_record(&header)?;
    let opt = |x: Option<f64>| x.map(|v| v.to_string()).unwrap_or_default();
    for r in rows {
        let mut rec: Vec<String> = r.overrides.iter().map(|(_, v)| v.clone()).collect();
        rec.extend([
            opt(r.mean_force_n),
            opt(r.std_force_n),
            opt(r.peak_force_n),
            r.broken_bonds.map(|b| b.to_string()).unwrap_or_default(),
            r.dem_wall_time_s
                .map(|t| format!("{t:.3}"))
                .unwrap_or_default(),
            format!("{:.3}", r.variant_wall_time_s),
            r.dem_reused.to_string(),
            r.packing_reused.to_string(),
            match r.status {
                VariantStatus::Ok => "ok".into(),
                VariantStatus::Failed => "failed".into(),
            },
            r.error.clone().unwrap_or_default(),
        ]);
        w.write_record(&rec)?;
    }
    let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(String::from_utf8(bytes)?)
}

/// Human-readable sweep table (variant order) and the sweep's totals (the CLI prints each
/// failure's message on stderr).
pub fn format_sweep(s: &SweepSummary) -> String {
    let mut out = String::new();
    let names: Vec<String> = s
        .rows
        .iter()
        .map(|r| {
            r.overrides
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect();
    let width = names
        .iter()
        .map(|n| n.chars().count())
        .max()
        .unwrap_or(0)
        .max(7);
    let _ = writeln!(
        out,
        "{:>3} {:<width$} {:>6} {:>11} {:>11} {:>11} {:>7} {:>8} {:>8}  cache",
        "#",
        "variant",
        "status",
        "mean F [N]",
        "std F [N]",
        "peak F [N]",
        "broken",
        "dem [s]",
        "wall [s]"
    );
    let f = |x: Option<f64>| x.map(|v| format!("{v:.4e}")).unwrap_or_else(|| "-".into());
    for (r, name) in s.rows.iter().zip(&names) {
        let (status, cache) = match r.status {
            VariantStatus::Ok => (
                "ok",
                format!(
                    "packing {}, dem {}",
                    if r.packing_reused {
                        "reused"
                    } else {
                        "computed"
                    },
                    if r.dem_reused { "reused" } else { "computed" }
                ),
            ),
            VariantStatus::Failed => ("FAILED", "-".to_string()),
        };
        let _ = writeln!(
            out,
            "{:>3} {:<width$} {:>6} {:>11} {:>11} {:>11} {:>7} {:>8} {:>8.2}  {cache}",
            r.variant,
            name,
            status,
            f(r.mean_force_n),
            f(r.std_force_n),
            f(r.peak_force_n),
            r.broken_bonds
                .map(|b| b.to_string())
                .unwrap_or_else(|| "-".into()),
            r.dem_wall_time_s
                .map(|t| format!("{t:.2}"))
                .unwrap_or_else(|| "-".into()),
            r.variant_wall_time_s
        );
    }
    let shared = s
        .shared_stages
        .iter()
        .map(|st| format!("{} {}", st.stage, action_word(st.action)))
        .collect::<Vec<_>>()
        .join(", ");
    let _ = writeln!(
        out,
        "{} variants: {} ok, {} failed; {} at a time × {} thread{}; shared stages: {}; sweep wall time {:.2} s",
        s.rows.len(),
        s.rows.len() - s.failed,
        s.failed,
        s.jobs,
        s.threads_per_job,
        if s.threads_per_job == 1 { "" } else { "s" },
        if shared.is_empty() { "none".to_string() } else { shared },
        s.wall_time_s
    );
    for p in &s.files {
        let _ = writeln!(out, "wrote {}", p.display());
    }
    out
}

/// Mean force against each numeric swept key (one panel per key; one line per combination of
/// the other keys' values), from the successful variants. A key whose positive values span
/// ≥ 100× is plotted against log10 of its value. Nothing is drawn if no key is numeric or no
/// variant succeeded.
pub(super) fn trend_plot(rows: &[SweepRow], stem: &Path) -> Result<Vec<PathBuf>> {
    use snowpen_viz::plot::{Chart, Figure, Series, PALETTE};
    let ok: Vec<&SweepRow> = rows
        .iter()
        .filter(|r| r.status == VariantStatus::Ok && r.mean_force_n.is_some())
        .collect();
    let Some(first) = ok.first() else {
        return Ok(Vec::new());
    };
    let number = |r: &SweepRow, k: usize| {
        r.overrides[k]
            .1
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
    };
    let mut panels = Vec::new();
    for k in 0..first.overrides.len() {
        let Some(values) = ok
            .iter()
            .map(|r| number(r, k))
            .collect::<Option<Vec<f64>>>()
        else {
            continue; // not a numeric key
        };
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let log = lo > 0.0 && hi / lo >= 100.0;
        let key = &first.overrides[k].0;
        // Group by the other keys' values, in order of first appearance.
        let mut groups: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
        for (r, x) in ok.iter().zip(&values) {
            let others = r
                .overrides
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != k)
                .map(|(_, (kk, v))| format!("{kk}={v}"))
                .collect::<Vec<_>>()
                .join(" ");
            let x = if log { x.log10() } else { *x };
            let point = (x, r.mean_force_n.unwrap_or(f64::NAN));
            match groups.iter_mut().find(|(g, _)| *g == others) {
                Some((_, pts)) => pts.push(point),
                None => groups.push((others, vec![point])),
            }
        }
        let mut chart = Chart {
            title: format!("sweep: mean probe force vs {key}"),
            x_label: if log {
                format!("log10({key})")
            } else {
                key.clone()
            },
            y_label: "mean force [N]".into(),
            ..Default::default()
        };
        for (i, (label, mut pts)) in groups.into_iter().enumerate() {
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let color = PALETTE[i % PALETTE.len()];
            let label = if label.is_empty() {
                "mean force".to_string()
            } else {
                label
            };
            chart.series.push(Series::line(&label, pts.clone(), color));
            chart.series.push(Series::points("", pts, color, 4));
        }
        panels.push(chart);
    }
    if panels.is_empty() {
        return Ok(Vec::new());
    }
    let n = panels.len();
    let fig = Figure {
        panels,
        rows: n,
        cols: 1,
        width: 900,
        height: 420 * n as u32,
    };
    Ok(fig.render(stem)?)
}

/// Overlay of the successful variants' moving-average force curves (colour by variant number).
pub(super) fn overlay_plot(rows: &[SweepRow], stem: &Path) -> Result<Vec<PathBuf>> {
    if rows.iter().all(|r| r.dem_dir.is_none()) {
        return Ok(Vec::new());
    }
    use snowpen_viz::plot::{Chart, Figure, Series, PALETTE};
    let mut chart = Chart {
        title: "sweep: probe force vs depth (moving average)".into(),
        x_label: "depth [mm]".into(),
        y_label: "force [N]".into(),
        ..Default::default()
    };
    for (i, r) in rows.iter().enumerate() {
        let Some(dem_dir) = &r.dem_dir else {
            continue;
        };
        let curve = dem_dir.join(scene::run::files::FORCE_BINNED);
        let p = snowpen_smp::Profile::from_csv(&curve)
            .with_context(|| format!("cannot read {}", curve.display()))?;
        let window = (p.force_n.len() / 10).max(1);
        let ma = snowpen_smp::signal::moving_average(&p.force_n, window);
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
