//! Batch analysis of SMP profiles (`snowpen smp FILE… [--out DIR]`).
//!
//! Per input (`.pnt`, or `.csv` with distance and force columns — a simulated curve) it writes
//! into `out_dir`:
//! - `<name>_samples.csv` — `distance_mm,force_N`;
//! - `<name>_shotnoise.csv` — shot-noise estimates with the shot-noise window (default 2.5 mm,
//!   50 %);
//! - `<name>_P2015.csv`, `<name>_CR2020.csv` — `distance,<P>_density,<P>_ssa`, each with its own
//!   calibrated window;
//! - `<name>_profile.png/.svg` — force with moving average, density and SSA panels.
//!
//! A failing input gives an `Err` in its slot; the other inputs are still analysed.

use crate::error::{Result, SmpError};
use crate::output::{write_density_ssa_csv, write_shot_noise_csv};
use crate::parameterization::Parameterization;
use crate::profile::Profile;
use crate::shotnoise::{shot_noise, ShotNoiseParams};
use crate::signal::{
    decimate_min_max, force_stats, moving_average, plot_average_window, AverageWindow, ForceStats,
};
use serde::{Deserialize, Serialize};
use snowpen_viz::plot::{Chart, Figure, Series, PALETTE};
use std::path::{Path, PathBuf};

/// Parameters of [`analyse_profiles`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AnalysisParams {
    /// Window of the stand-alone shot-noise table. Default 2.5 mm, 50 % overlap, SMP cone area.
    pub shot_noise: ShotNoiseParams,
    /// Moving-average window for the force plot [mm]. Default 1.0.
    pub moving_average_mm: f64,
    /// Write PNG/SVG plots. Default true.
    pub plots: bool,
}

impl Default for AnalysisParams {
    fn default() -> Self {
        AnalysisParams {
            shot_noise: ShotNoiseParams::default(),
            moving_average_mm: 1.0,
            plots: true,
        }
    }
}

/// Checked [`AnalysisParams`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidAnalysisParams(AnalysisParams);

impl AnalysisParams {
    /// Checks every field.
    pub fn check(&self) -> Result<ValidAnalysisParams> {
        self.shot_noise.check()?;
        if !(self.moving_average_mm.is_finite() && self.moving_average_mm >= 0.0) {
            return Err(SmpError::BadParam {
                field: "moving_average_mm",
                message: format!("must be finite and ≥ 0, got {}", self.moving_average_mm),
            });
        }
        Ok(ValidAnalysisParams(self.clone()))
    }
}

/// What was done for one profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProfileReport {
    /// Input file.
    pub input: PathBuf,
    /// Profile name (file stem).
    pub name: String,
    /// Number of force samples.
    pub sample_count: usize,
    /// Recorded length [mm] (last − first distance).
    pub length_mm: f64,
    /// Force statistics over the whole profile.
    pub force: ForceStats,
    /// Number of shot-noise windows written.
    pub shot_noise_windows: usize,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Analyses one already-loaded profile into `out_dir`.
pub fn analyse_loaded(
    profile: &Profile,
    out_dir: &Path,
    params: &ValidAnalysisParams,
) -> Result<ProfileReport> {
    let p = &params.0;
    profile.check()?;
    std::fs::create_dir_all(out_dir).map_err(|e| SmpError::io(out_dir, e))?;
    let name = &profile.name;
    let mut files = Vec::new();

    let samples = out_dir.join(format!("{name}_samples.csv"));
    profile.write_samples_csv(&samples)?;
    files.push(samples);

    let sn = shot_noise(
        &profile.distance_mm,
        &profile.force_n,
        &p.shot_noise.check()?,
    )?;
    let sn_path = out_dir.join(format!("{name}_shotnoise.csv"));
    write_shot_noise_csv(&sn_path, &sn)?;
    files.push(sn_path);

    let mut param_rows = Vec::new();
    for par in Parameterization::ALL {
        let rows = par.compute(&profile.distance_mm, &profile.force_n)?;
        let path = out_dir.join(format!("{name}_{}.csv", par.short_name()));
        write_density_ssa_csv(&path, par, &rows)?;
        files.push(path);
        param_rows.push((par, rows));
    }

    if p.plots {
        let fig = profile_figure(profile, p.moving_average_mm, &param_rows);
        files.extend(fig.render(&out_dir.join(format!("{name}_profile")))?);
    }

    Ok(ProfileReport {
        input: profile.path.clone(),
        name: name.clone(),
        sample_count: profile.len(),
        length_mm: profile.distance_mm.last().unwrap_or(&0.0)
            - profile.distance_mm.first().unwrap_or(&0.0),
        force: force_stats(&profile.force_n).expect("checked non-empty"),
        shot_noise_windows: sn.len(),
        files,
    })
}

/// Why a parameterisation has nothing to show for a curve `length_mm` long: `None` when the curve
/// is at least as long as the window the regression was calibrated with, else the reason (a
/// window hanging mostly over no data would give a number, but not one the regression was made
/// for). The CSVs keep every window, as snowmicropyn computes them.
pub fn parameterization_gap(par: Parameterization, length_mm: f64) -> Option<String> {
    let window_mm = par.shot_noise_params().window_mm;
    (length_mm < window_mm).then(|| {
        format!(
            "{}: the curve is {} mm long, shorter than its {window_mm} mm calibration window",
            par.short_name(),
            round_sig(length_mm, 2)
        )
    })
}

/// `v` rounded to `digits` significant digits (for labels).
fn round_sig(v: f64, digits: i32) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let scale = 10f64.powi(digits - 1 - v.abs().log10().floor() as i32);
    (v * scale).round() / scale
}

/// Density/SSA series with at most this many windows are drawn with markers as well as a line.
const MARKED_WINDOWS: usize = 30;

/// The profile figure: force with its moving average, then density and SSA per parameterisation
/// (each panel says what it cannot show and why).
fn profile_figure(
    profile: &Profile,
    moving_average_mm: f64,
    param_rows: &[(Parameterization, Vec<crate::parameterization::DensitySsa>)],
) -> Figure {
    let name = &profile.name;
    let d = &profile.distance_mm;
    let (first, last) = (
        d.first().copied().unwrap_or(0.0),
        d.last().copied().unwrap_or(0.0),
    );
    let length_mm = last - first;
    let x_range = (last > first).then_some((first, last));
    let diffs: Vec<f64> = d.windows(2).map(|w| w[1] - w[0]).collect();
    let spacing = crate::shotnoise::median(&diffs).unwrap_or(1.0).max(1e-12);
    let requested = (moving_average_mm / spacing).round() as usize;
    let mut force_chart = Chart {
        title: format!("{name}: force"),
        x_label: "distance [mm]".into(),
        y_label: "force [N]".into(),
        series: vec![Series::line(
            "raw",
            decimate_min_max(d, &profile.force_n, 1500),
            (170, 190, 215),
        )],
        x_range,
        ..Default::default()
    };
    match plot_average_window(requested, profile.len()) {
        AverageWindow::Samples { samples, requested } => {
            let mm = round_sig(samples as f64 * spacing, 2);
            let label = format!("moving average {mm} mm");
            if requested.is_some() {
                force_chart.note = Some(format!(
                    "moving average narrowed from {moving_average_mm} mm to {mm} mm \
                     ({samples} samples): the curve is {} mm long",
                    round_sig(length_mm, 2)
                ));
            }
            let ma = moving_average(&profile.force_n, samples);
            force_chart.series.push(Series::line(
                &label,
                decimate_min_max(d, &ma, 1500),
                PALETTE[1],
            ));
        }
        AverageWindow::Omitted(why) => force_chart.note = Some(why),
    }
    let mut density = Chart {
        title: "density".into(),
        x_label: "distance [mm]".into(),
        y_label: "density [kg/m³]".into(),
        x_range,
        ..Default::default()
    };
    let mut ssa = Chart {
        title: "specific surface area".into(),
        x_label: "distance [mm]".into(),
        y_label: "SSA [m²/kg]".into(),
        x_range,
        ..Default::default()
    };
    let mut gaps = Vec::new();
    for (k, (par, rows)) in param_rows.iter().enumerate() {
        if let Some(why) = parameterization_gap(*par, length_mm) {
            gaps.push(why);
            continue;
        }
        let dens: Vec<(f64, f64)> = rows
            .iter()
            .filter_map(|r| r.density_kg_m3.map(|v| (r.distance_mm, v)))
            .collect();
        let s: Vec<(f64, f64)> = rows
            .iter()
            .filter_map(|r| r.ssa_m2_per_kg.map(|v| (r.distance_mm, v)))
            .collect();
        if dens.is_empty() {
            gaps.push(format!(
                "{}: no window has a positive median force",
                par.short_name()
            ));
        }
        // Markers too when there are few windows (a curve a few windows long), so that one or
        // two points are seen.
        for (chart, pts) in [(&mut density, dens), (&mut ssa, s)] {
            if pts.len() <= MARKED_WINDOWS {
                chart
                    .series
                    .push(Series::points("", pts.clone(), PALETTE[k], 3));
            }
            chart
                .series
                .push(Series::line(par.short_name(), pts, PALETTE[k]));
        }
    }
    if !gaps.is_empty() {
        density.note = Some(gaps.join("; "));
        ssa.note = density.note.clone();
    }
    // Panels with only a note are a third as tall (snowpen_viz::plot::Figure).
    let notes_only = [&density, &ssa]
        .iter()
        .filter(|c| c.series.iter().all(|s| s.points.is_empty()))
        .count() as u32;
    Figure {
        panels: vec![force_chart, density, ssa],
        rows: 3,
        cols: 1,
        width: 1000,
        height: 1100 - 100 * notes_only,
    }
}

/// Reads and analyses one file (`.pnt` or `.csv`) into `out_dir`.
pub fn analyse_profile(
    path: &Path,
    out_dir: &Path,
    params: &ValidAnalysisParams,
) -> Result<ProfileReport> {
    let profile = Profile::read(path)?;
    analyse_loaded(&profile, out_dir, params)
}

/// Analyses every file; one result per input, in order. A bad file does not stop the batch.
pub fn analyse_profiles<P: AsRef<Path>>(
    paths: &[P],
    out_dir: &Path,
    params: &ValidAnalysisParams,
) -> Vec<Result<ProfileReport>> {
    paths
        .iter()
        .map(|p| analyse_profile(p.as_ref(), out_dir, params))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use snowpen_viz::plot::SeriesKind;

    /// A synthetic profile `length_mm` long at the SMP spacing.
    fn profile(length_mm: f64) -> Profile {
        let n = (length_mm / crate::signal::SMP_SPACING_MM).round() as usize + 1;
        let distance_mm: Vec<f64> = (0..n)
            .map(|i| i as f64 * crate::signal::SMP_SPACING_MM)
            .collect();
        let force_n = (0..n).map(|i| 0.2 + 0.1 * ((i * 37) % 11) as f64).collect();
        Profile::from_samples("t", distance_mm, force_n).unwrap()
    }

    fn rows(p: &Profile) -> Vec<(Parameterization, Vec<crate::parameterization::DensitySsa>)> {
        Parameterization::ALL
            .iter()
            .map(|&par| (par, par.compute(&p.distance_mm, &p.force_n).unwrap()))
            .collect()
    }

    #[test]
    fn parameterization_gap_names_the_window() {
        let why = parameterization_gap(Parameterization::P2015, 0.3).unwrap();
        assert!(why.contains("0.3 mm") && why.contains("2.5 mm"), "{why}");
        let why = parameterization_gap(Parameterization::CR2020, 0.3).unwrap();
        assert!(why.contains("1 mm"), "{why}");
        assert!(parameterization_gap(Parameterization::P2015, 1.5).is_some());
        assert_eq!(parameterization_gap(Parameterization::CR2020, 1.5), None);
        assert_eq!(parameterization_gap(Parameterization::P2015, 2.5), None);
    }

    #[test]
    fn a_short_push_gives_notes_instead_of_empty_or_flat_series() {
        // The demo's case: 0.3 mm, 74 samples; the windows compute (as snowmicropyn would) but
        // the figure shows none of them, and narrows the 1 mm average.
        let p = profile(0.3);
        let r = rows(&p);
        assert!(r.iter().all(|(_, rows)| !rows.is_empty()));
        let fig = profile_figure(&p, 1.0, &r);
        let [force, density, ssa] = &fig.panels[..] else {
            panic!("3 panels")
        };
        for chart in [density, ssa] {
            assert!(chart.series.iter().all(|s| s.points.is_empty()));
            let note = chart.note.as_deref().unwrap();
            assert!(note.contains("P2015") && note.contains("CR2020"), "{note}");
        }
        assert_eq!(force.series.len(), 2);
        let note = force.note.as_deref().unwrap();
        // 74 samples / 5 = 14 samples of 4.134 µm = 0.058 mm.
        assert!(
            note.contains("0.058 mm") && note.contains("14 samples"),
            "{note}"
        );
        assert_eq!(force.series[1].label, "moving average 0.058 mm");
        assert_eq!(
            density.x_range,
            Some((0.0, 73.0 * crate::signal::SMP_SPACING_MM))
        );
    }

    #[test]
    fn a_long_profile_draws_every_panel_as_asked() {
        let p = profile(6.0);
        let fig = profile_figure(&p, 1.0, &rows(&p));
        assert!(fig.panels.iter().all(|c| c.note.is_none()));
        assert_eq!(fig.panels[0].series[1].label, "moving average 1 mm");
        for chart in &fig.panels[1..] {
            // Points and line per parameterisation, each with ≥ 2 windows.
            assert_eq!(chart.series.len(), 4);
            assert!(chart.series.iter().all(|s| s.points.len() >= 2));
        }
        // A long profile: lines only.
        let p = profile(100.0);
        let fig = profile_figure(&p, 1.0, &rows(&p));
        for chart in &fig.panels[1..] {
            assert_eq!(chart.series.len(), 2);
            assert!(chart.series.iter().all(|s| s.kind == SeriesKind::Line));
            assert!(chart.series.iter().all(|s| s.points.len() > MARKED_WINDOWS));
        }
        // Between the windows: CR2020 only.
        let p = profile(1.5);
        let fig = profile_figure(&p, 1.0, &rows(&p));
        let note = fig.panels[1].note.as_deref().unwrap();
        assert!(note.contains("P2015") && !note.contains("CR2020"), "{note}");
        assert_eq!(fig.panels[1].series[1].label, "CR2020");
    }
}
