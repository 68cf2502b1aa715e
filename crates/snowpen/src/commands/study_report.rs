//! The outputs of a study ([`super::study`]): the CSV of every run, the Markdown table of the
//! errors with their confidence intervals, the Pareto figure (cost against error, one panel per
//! measure) and the JSON summary.

use super::study::{StudySummary, MEASURES};
use super::sweep::VariantStatus;
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// File names in a study's output directory.
pub mod files {
    /// Every run: setting, realisation, measures.
    pub const RUNS_CSV: &str = "study_runs.csv";
    /// The errors per setting and measure.
    pub const TABLE_MD: &str = "study_table.md";
    /// Stem of the Pareto figure (`.png`, `.svg`).
    pub const PARETO: &str = "study_pareto";
    /// The whole summary.
    pub const SUMMARY_JSON: &str = "study_summary.json";
}

/// Writes the CSV, table, figure and JSON into `out` (each file atomically); returns the paths.
pub fn write_outputs(s: &StudySummary, out: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut written = Vec::new();
    let csv_path = out.join(files::RUNS_CSV);
    crate::cache::write_atomic(&csv_path, runs_csv(s)?.as_bytes())?;
    written.push(csv_path);
    let md_path = out.join(files::TABLE_MD);
    crate::cache::write_atomic(&md_path, markdown(s).as_bytes())?;
    written.push(md_path);
    written.extend(pareto_figure(s, &out.join(files::PARETO))?);
    let json_path = out.join(files::SUMMARY_JSON);
    written.push(json_path.clone());
    let mut with_files = s.clone();
    with_files.files = written.clone();
    crate::store::write_json(&json_path, &with_files)?;
    Ok(written)
}

/// Every run as CSV: setting, knob, value, realisation, then each measure of [`MEASURES`]
/// (unit in the column name; empty = undefined), spheres, steps, broken bonds, shot-noise
/// windows, status, error. Setting-major order. Timing columns come from the cache manifests
/// (the original computation), so a rerun from the cache writes the same bytes.
pub fn runs_csv(s: &StudySummary) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<String> = ["setting", "knob", "value", "realisation"]
        .map(String::from)
        .to_vec();
    header.extend(MEASURES.iter().map(|m| m.column.to_string()));
    header.extend(
        [
            "spheres",
            "steps",
            "broken_bonds",
            "shot_noise_windows",
            "critical_time_step_s",
            "time_step_s",
            "time_step_changes",
            "mass_scaled_clumps",
            "scaled_mass_fraction",
            "added_mass_fraction",
            "max_mass_factor",
            "status",
            "error",
        ]
        .map(String::from),
    );
    w.write_record(&header)?;
    let opt_u = |x: Option<u64>| x.map(|v| v.to_string()).unwrap_or_default();
    let opt_f = |x: Option<f64>| x.map(|v| format!("{v:e}")).unwrap_or_default();
    for r in &s.runs {
        let set = &s.settings[r.setting];
        let mut rec = vec![
            set.label.clone(),
            set.knob.clone(),
            set.value.clone(),
            s.realisations[r.realisation].label.clone(),
        ];
        rec.extend(
            r.measures
                .iter()
                .map(|v| v.map(|x| format!("{x:e}")).unwrap_or_default()),
        );
        rec.extend([
            opt_u(r.spheres),
            opt_u(r.steps),
            opt_u(r.broken_bonds),
            r.shot_noise_windows
                .map(|n| n.to_string())
                .unwrap_or_default(),
            opt_f(r.critical_time_step_s),
            opt_f(r.time_step_s),
            opt_u(r.time_step_changes),
            opt_u(r.mass_scaling.map(|m| m.clumps)),
            opt_f(r.mass_scaling.map(|m| m.scaled_mass_fraction)),
            opt_f(r.mass_scaling.map(|m| m.added_mass_fraction)),
            opt_f(r.mass_scaling.map(|m| m.max_factor)),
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

/// A value in 4 significant digits.
fn num(x: f64) -> String {
    if x == 0.0 || (1e-3..1e5).contains(&x.abs()) {
        format!("{:.4}", x)
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    } else {
        format!("{x:.3e}")
    }
}

/// The Markdown table: the reference's values (mean ± CI, relative spread), then per setting
/// the error of each measure in % (mean ± CI half width; **bold** = significant, *italic* = the
/// CI excludes 0 but the effect is below the reference's spread) and its cost.
pub fn markdown(s: &StudySummary) -> String {
    let mut o = String::new();
    let conf = s.confidence * 100.0;
    let _ = writeln!(o, "## Study: {}\n", s.title);
    let _ = writeln!(
        o,
        "Study file `{}`; {} settings × {} realisations ({}). Errors are (x − x_ref)/|x_ref| against the reference on the same realisation, in %, as mean ± {conf:.0} % CI half width (Student t over the realisations); **bold**: significant, the CI excludes 0 and |mean| exceeds the reference's realisation-to-realisation spread; *italic*: the CI excludes 0 but the effect is smaller than that spread (not significant); plain: the CI holds 0. \"–\": undefined (see the runs CSV).\n",
        s.file.display(),
        s.settings.len(),
        s.realisations.len(),
        s.realisations
            .iter()
            .map(|r| r.label.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    // Reference values.
    let _ = writeln!(
        o,
        "| reference | {} |",
        MEASURES
            .iter()
            .map(|m| m.column)
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(o, "|---|{}", "---|".repeat(MEASURES.len()));
    let refs = &s.stats[0];
    let _ = writeln!(
        o,
        "| mean ± {conf:.0} % CI | {} |",
        refs.measures
            .iter()
            .map(|m| m
                .value
                .map(|v| format!("{} ± {}", num(v.mean), num(v.half_width)))
                .unwrap_or_else(|| "–".into()))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(
        o,
        "| spread (std/mean) | {} |\n",
        s.reference_spread
            .iter()
            .map(|v| v
                .map(|x| format!("{:.1} %", 100.0 * x))
                .unwrap_or_else(|| "–".into()))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    // Errors per setting.
    let _ = writeln!(
        o,
        "| setting | n | {} |",
        MEASURES
            .iter()
            .map(|m| format!("{} [%]", m.label))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(o, "|---|---|{}", "---|".repeat(MEASURES.len()));
    for st in s.stats.iter().skip(1) {
        let n = st
            .measures
            .first()
            .and_then(|m| m.error)
            .map(|e| e.n.to_string())
            .unwrap_or_else(|| "–".into());
        let cells: Vec<String> = st
            .measures
            .iter()
            .map(|m| match m.error {
                Some(e) => {
                    let t = format!("{:+.1} ± {:.1}", 100.0 * e.mean, 100.0 * e.half_width);
                    if m.significant {
                        format!("**{t}**")
                    } else if e.mean.abs() > e.half_width {
                        format!("*{t}*")
                    } else {
                        t
                    }
                }
                None => "–".into(),
            })
            .collect();
        let _ = writeln!(
            o,
            "| {} | {n} | {} |",
            s.settings[st.setting].label,
            cells.join(" | ")
        );
    }
    facts_table(s, &mut o);
    let ok = s
        .runs
        .iter()
        .filter(|r| r.status == VariantStatus::Ok)
        .count();
    let _ = writeln!(
        o,
        "\n{} runs ({} ok, {} failed); dem stage computed in {} and reused from the cache in {}.",
        s.runs.len(),
        ok,
        s.failed,
        s.dem_computed,
        s.dem_reused
    );
    o
}

/// A value in 3 significant digits (plain between 1e-3 and 1e5, else exponent form).
fn sig(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let e = x.abs().log10().floor() as i32;
    if (-3..5).contains(&e) {
        format!("{:.*}", (2 - e).max(0) as usize, x)
    } else {
        format!("{x:.2e}")
    }
}

/// The second table: per setting, its runs' size and step, their speed-up over the reference
/// (ratios on the same realisation), mass scaling when a setting scaled anything; then the
/// shot-noise windows.
fn facts_table(s: &StudySummary, o: &mut String) {
    let conf = s.confidence * 100.0;
    let ci = |v: Option<snowpen_core::stats::MeanCi>| {
        v.map(|v| format!("{} ± {}", sig(v.mean), sig(v.half_width)))
            .unwrap_or_else(|| "–".into())
    };
    let mass = s.facts.iter().any(|f| f.scaled_mass_fraction.is_some());
    let _ = write!(
        o,
        "
Per setting, mean ± {conf:.0} % CI over the realisations; speed-ups are reference / setting on the same realisation.

| setting | spheres | steps | critical step at start [s] | step at end [s] | step lowerings | speed-up, steps | speed-up, DEM CPU |"
    );
    if mass {
        let _ = write!(
            o,
            " mass-scaled clumps | scaled mass fraction | added mass fraction | largest factor |"
        );
    }
    let _ = writeln!(
        o,
        "
|---|---|---|---|---|---|---|---|{}",
        if mass { "---|---|---|---|" } else { "" }
    );
    for f in &s.facts {
        let _ = write!(
            o,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            s.settings[f.setting].label,
            ci(f.spheres),
            ci(f.steps),
            ci(f.critical_time_step_s),
            ci(f.time_step_s),
            ci(f.time_step_changes),
            if f.setting == 0 {
                "1".into()
            } else {
                ci(f.step_speedup)
            },
            if f.setting == 0 {
                "1".into()
            } else {
                ci(f.cpu_speedup)
            },
        );
        if mass {
            let _ = write!(
                o,
                " {} | {} | {} | {} |",
                ci(f.mass_scaled_clumps),
                ci(f.scaled_mass_fraction),
                ci(f.added_mass_fraction),
                ci(f.max_mass_factor)
            );
        }
        let _ = writeln!(o);
    }
    // The shot-noise windows: one line if every setting has the same.
    let mut windows: Vec<(f64, f64)> = Vec::new();
    for w in &s.shot_noise_windows {
        if !windows.contains(w) {
            windows.push(*w);
        }
    }
    let full: Vec<usize> = s.runs.iter().filter_map(|r| r.shot_noise_windows).collect();
    let short = windows
        .iter()
        .any(|w| w.1 < super::study::MIN_WINDOW_SAMPLES * (1.0 - 1e-9));
    let _ = writeln!(
        o,
        "
Shot-noise windows: {} ({} % overlap); full windows per run {}.{}",
        windows
            .iter()
            .map(|(mm, n)| format!("{} mm = {n:.0} samples", num(*mm)))
            .collect::<Vec<_>>()
            .join(", "),
        num(s.measures.shot_noise_overlap_percent.unwrap_or(50.0)),
        match (full.iter().min(), full.iter().max()) {
            (Some(a), Some(b)) if a == b => a.to_string(),
            (Some(a), Some(b)) => format!("{a}–{b}"),
            _ => "–".into(),
        },
        if short {
            format!(
                " **Shorter than {} samples (`short_windows = true`): λ, f₀, δ and the P2015 density are indicative only.**",
                super::study::MIN_WINDOW_SAMPLES
            )
        } else {
            String::new()
        }
    );
}

/// Colours of the knobs in the figure (distinct for up to 12 knobs; then repeated).
const KNOB_COLOURS: [(u8, u8, u8); 12] = [
    (31, 119, 180),
    (214, 39, 40),
    (44, 160, 44),
    (255, 127, 14),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (23, 190, 207),
    (188, 189, 34),
    (127, 127, 127),
    (0, 0, 128),
    (128, 0, 0),
];

/// The cost measure of the figure's x axis unless the study file names one.
const COST: &str = "cpu_time_s";

/// The x-axis label of a cost measure.
fn cost_axis_label(column: &str) -> &'static str {
    match column {
        "sphere_steps" => "sphere-steps",
        "dem_wall_time_s" => "DEM wall time [s]",
        _ => "DEM CPU time [s]",
    }
}

/// The Pareto figure: per result measure, |mean error| [%] with its CI of each setting against
/// log10 of the setting's mean cost (`[measures] pareto_cost`, default DEM CPU time); the reference's spread as a grey line (below it:
/// not significant); the front of the settings no other beats in both cost and error in black;
/// combinations drawn large. A measure no setting has an error for gets no panel; nothing is
/// written if none has.
pub fn pareto_figure(s: &StudySummary, stem: &Path) -> Result<Vec<PathBuf>> {
    use snowpen_viz::plot::{Chart, Figure, Series};
    let cost_column = s.measures.pareto_cost.as_deref().unwrap_or(COST);
    let Some(cost_i) = super::study::measure_index(cost_column) else {
        return Ok(Vec::new());
    };
    let cost: Vec<Option<f64>> = s
        .stats
        .iter()
        .map(|st| {
            st.measures[cost_i]
                .value
                .map(|v| v.mean)
                .filter(|c| *c > 0.0)
        })
        .collect();
    // Colour per knob, in order of first appearance.
    let mut knobs: Vec<&str> = Vec::new();
    for set in s.settings.iter().skip(1) {
        if !knobs.contains(&set.knob.as_str()) {
            knobs.push(&set.knob);
        }
    }
    let mut panels = Vec::new();
    for (m, meas) in MEASURES.iter().enumerate().filter(|(_, m)| !m.cost) {
        // The legend in the first panel only (the same in every panel).
        let legend = |label: &str| {
            if panels.is_empty() {
                label.to_string()
            } else {
                String::new()
            }
        };
        let mut chart = Chart {
            title: format!("{} ({})", meas.label, meas.column),
            x_label: format!(
                "log10 {} (mean over realisations)",
                cost_axis_label(cost_column)
            ),
            y_label: format!("|error| [%], {:.0} % CI", 100.0 * s.confidence),
            ..Default::default()
        };
        // (x, |err| %, setting)
        let mut pts: Vec<(f64, f64, usize)> = Vec::new();
        for (k, knob) in knobs.iter().enumerate() {
            let color = KNOB_COLOURS[k % KNOB_COLOURS.len()];
            let mut mine = Vec::new();
            for (si, st) in s.stats.iter().enumerate().skip(1) {
                let set = &s.settings[si];
                if set.knob != *knob {
                    continue;
                }
                let (Some(c), Some(e)) = (cost[si], st.measures[m].error) else {
                    continue;
                };
                let (x, y, h) = (c.log10(), 100.0 * e.mean.abs(), 100.0 * e.half_width);
                chart.series.push(Series::line(
                    "",
                    vec![(x, (y - h).max(0.0)), (x, y + h)],
                    color,
                ));
                mine.push((x, y));
                pts.push((x, y, si));
            }
            if !mine.is_empty() {
                let size = if *knob == "combination" { 9 } else { 5 };
                chart
                    .series
                    .push(Series::points(&legend(knob), mine, color, size));
            }
        }
        if pts.is_empty() {
            continue; // no setting has this measure on both sides: nothing to compare
        }
        if let Some(c0) = cost[0] {
            pts.push((c0.log10(), 0.0, 0));
            chart.series.push(Series::points(
                &legend("reference"),
                vec![(c0.log10(), 0.0)],
                (0, 0, 0),
                7,
            ));
        }
        if let Some(spread) = s.reference_spread[m] {
            let lo = pts.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
            let hi = pts.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
            let pad = ((hi - lo) * 0.05).max(0.05);
            chart.series.push(Series::line(
                &legend("reference spread"),
                vec![(lo - pad, 100.0 * spread), (hi + pad, 100.0 * spread)],
                (150, 150, 150),
            ));
        }
        // The front: by cost, each point whose error is below every cheaper one's.
        pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        let mut front = Vec::new();
        let mut best = f64::INFINITY;
        for p in &pts {
            if p.1 < best {
                front.push((p.0, p.1));
                best = p.1;
            }
        }
        if front.len() >= 2 {
            chart
                .series
                .push(Series::line(&legend("front"), front, (0, 0, 0)));
        }
        panels.push(chart);
    }
    if panels.is_empty() {
        return Ok(Vec::new());
    }
    let n = panels.len();
    let cols = if n > 1 { 2 } else { 1 };
    let rows = n.div_ceil(cols);
    let fig = Figure {
        panels,
        rows,
        cols,
        width: 650 * cols as u32,
        height: 420 * rows as u32,
    };
    Ok(fig.render(stem)?)
}

/// The terminal report: the Markdown table and the files written.
pub fn format_study(s: &StudySummary) -> String {
    let mut o = markdown(s);
    let _ = writeln!(
        o,
        "{} at a time × {} thread{}; study wall time {:.2} s",
        s.jobs,
        s.threads_per_job,
        if s.threads_per_job == 1 { "" } else { "s" },
        s.wall_time_s
    );
    for f in &s.files {
        let _ = writeln!(o, "wrote {}", f.display());
    }
    o
}
