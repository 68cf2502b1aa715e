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
use crate::signal::{decimate_min_max, force_stats, moving_average, ForceStats};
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
        let diffs: Vec<f64> = profile
            .distance_mm
            .windows(2)
            .map(|w| w[1] - w[0])
            .collect();
        let spacing = crate::shotnoise::median(&diffs).unwrap_or(1.0).max(1e-12);
        let win = (p.moving_average_mm / spacing).round() as usize;
        let ma = moving_average(&profile.force_n, win);
        let force_chart = Chart {
            title: format!("{name}: force"),
            x_label: "distance [mm]".into(),
            y_label: "force [N]".into(),
            series: vec![
                Series::line(
                    "raw",
                    decimate_min_max(&profile.distance_mm, &profile.force_n, 1500),
                    (170, 190, 215),
                ),
                Series::line(
                    &format!("moving average {} mm", p.moving_average_mm),
                    decimate_min_max(&profile.distance_mm, &ma, 1500),
                    PALETTE[1],
                ),
            ],
            ..Default::default()
        };
        let mut density = Chart {
            title: "density".into(),
            x_label: "distance [mm]".into(),
            y_label: "density [kg/m³]".into(),
            ..Default::default()
        };
        let mut ssa = Chart {
            title: "specific surface area".into(),
            x_label: "distance [mm]".into(),
            y_label: "SSA [m²/kg]".into(),
            ..Default::default()
        };
        for (k, (par, rows)) in param_rows.iter().enumerate() {
            density.series.push(Series::line(
                par.short_name(),
                rows.iter()
                    .filter_map(|r| r.density_kg_m3.map(|v| (r.distance_mm, v)))
                    .collect(),
                PALETTE[k],
            ));
            ssa.series.push(Series::line(
                par.short_name(),
                rows.iter()
                    .filter_map(|r| r.ssa_m2_per_kg.map(|v| (r.distance_mm, v)))
                    .collect(),
                PALETTE[k],
            ));
        }
        let fig = Figure {
            panels: vec![force_chart, density, ssa],
            rows: 3,
            cols: 1,
            width: 1000,
            height: 1100,
        };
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
