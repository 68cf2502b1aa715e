//! Analysis and plots of simulated penetration runs: force–depth with moving average, the
//! superposition of a simulated and a measured profile, broken bonds vs depth, grain
//! displacement vs radial distance from the probe axis, and a slice view before/after.
//!
//! Coordinates are `[x, y, z]` in metres, +z up, the probe axis vertical through `axis_xy_m`.

use serde::{Deserialize, Serialize};
use snowpen_smp::profile::Profile;
use snowpen_smp::signal::{decimate_min_max, moving_average, plot_average_window, AverageWindow};
use snowpen_viz::plot::{colormap, Chart, Figure, Series, SeriesKind, PALETTE};
use snowpen_viz::Result;
use std::path::{Path, PathBuf};

/// Displacement of one grain relative to the probe axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RadialDisplacement {
    /// Initial horizontal distance from the probe axis [m].
    pub r_m: f64,
    /// Initial height [m].
    pub z_m: f64,
    /// Horizontal displacement along the outward radial direction [m] (positive = away from
    /// the axis).
    pub radial_m: f64,
    /// Vertical displacement [m] (positive = up).
    pub vertical_m: f64,
}

/// Displacements of grains from their initial to their final centre, in cylindrical
/// coordinates about the vertical axis through `axis_xy_m`. Grains exactly on the axis get a
/// radial component equal to their horizontal displacement magnitude.
pub fn radial_displacements(
    initial_m: &[[f64; 3]],
    final_m: &[[f64; 3]],
    axis_xy_m: [f64; 2],
) -> Vec<RadialDisplacement> {
    initial_m
        .iter()
        .zip(final_m)
        .map(|(a, b)| {
            let (dx, dy) = (a[0] - axis_xy_m[0], a[1] - axis_xy_m[1]);
            let r = dx.hypot(dy);
            let (ux, uy) = (b[0] - a[0], b[1] - a[1]);
            let radial = if r > 0.0 {
                (ux * dx + uy * dy) / r
            } else {
                ux.hypot(uy)
            };
            RadialDisplacement {
                r_m: r,
                z_m: a[2],
                radial_m: radial,
                vertical_m: b[2] - a[2],
            }
        })
        .collect()
}

/// Mean displacements in radial bins of width `bin_m`: `(bin centre r [m], mean radial [m],
/// mean vertical [m], count)`; empty bins are left out.
pub fn bin_by_radius(d: &[RadialDisplacement], bin_m: f64) -> Vec<(f64, f64, f64, usize)> {
    if bin_m.is_nan() || bin_m <= 0.0 {
        return Vec::new();
    }
    let mut acc: Vec<(f64, f64, usize)> = Vec::new();
    for s in d {
        let k = (s.r_m / bin_m).floor() as usize;
        if k >= acc.len() {
            acc.resize(k + 1, (0.0, 0.0, 0));
        }
        acc[k].0 += s.radial_m;
        acc[k].1 += s.vertical_m;
        acc[k].2 += 1;
    }
    acc.iter()
        .enumerate()
        .filter(|(_, a)| a.2 > 0)
        .map(|(k, a)| {
            (
                (k as f64 + 0.5) * bin_m,
                a.0 / a.2 as f64,
                a.1 / a.2 as f64,
                a.2,
            )
        })
        .collect()
}

/// Radius (in probe radii) beyond which the binned mean displacement magnitude stays below
/// `fraction` of its maximum; `None` if it never does.
pub fn decay_radius(
    binned: &[(f64, f64, f64, usize)],
    probe_radius_m: f64,
    fraction: f64,
) -> Option<f64> {
    let mag: Vec<f64> = binned.iter().map(|b| b.1.hypot(b.2)).collect();
    let max = mag.iter().copied().fold(0.0, f64::max);
    if max <= 0.0 {
        return None;
    }
    let last_above = mag.iter().rposition(|&m| m > fraction * max)?;
    binned.get(last_above + 1).map(|b| b.0 / probe_radius_m)
}

/// Plot: horizontal (radial) and vertical grain displacement [µm] vs radial distance from the
/// axis in probe radii (scatter + binned means). Writes `<stem>.png/.svg`.
pub fn plot_displacement(
    d: &[RadialDisplacement],
    probe_radius_m: f64,
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    let binned = bin_by_radius(d, 0.5 * probe_radius_m);
    let mk = |title: &str,
              pick: fn(&RadialDisplacement) -> f64,
              pick_bin: fn(&(f64, f64, f64, usize)) -> f64| Chart {
        title: title.into(),
        x_label: "radial distance from probe axis [probe radii]".into(),
        y_label: "displacement [µm]".into(),
        series: vec![
            Series::points(
                "",
                d.iter()
                    .map(|s| (s.r_m / probe_radius_m, pick(s) * 1e6))
                    .collect(),
                PALETTE[5],
                2,
            ),
            Series::line(
                "mean per 0.5 radius",
                binned
                    .iter()
                    .map(|b| (b.0 / probe_radius_m, pick_bin(b) * 1e6))
                    .collect(),
                PALETTE[1],
            ),
        ],
        ..Default::default()
    };
    Figure {
        panels: vec![
            mk(
                "horizontal (outward radial) displacement",
                |s| s.radial_m,
                |b| b.1,
            ),
            mk("vertical displacement (up > 0)", |s| s.vertical_m, |b| b.2),
        ],
        rows: 1,
        cols: 2,
        width: 1400,
        height: 560,
    }
    .render(stem)
}

/// Cumulative number of broken bonds vs probe depth [mm], from the depths at which each broke.
pub fn cumulative_breaks(break_depths_mm: &[f64]) -> Vec<(f64, f64)> {
    let mut d: Vec<f64> = break_depths_mm
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    d.sort_by(f64::total_cmp);
    d.iter()
        .enumerate()
        .map(|(i, &z)| (z, (i + 1) as f64))
        .collect()
}

/// Plot: cumulative broken bonds vs depth. Writes `<stem>.png/.svg`.
pub fn plot_broken_bonds(
    break_depths_mm: &[f64],
    max_depth_mm: f64,
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    let mut pts = vec![(0.0, 0.0)];
    pts.extend(cumulative_breaks(break_depths_mm));
    if let Some(&(_, n)) = pts.last() {
        pts.push((max_depth_mm.max(pts.last().map(|p| p.0).unwrap_or(0.0)), n));
    }
    Figure::single(Chart {
        title: "broken bonds vs probe depth".into(),
        x_label: "probe depth [mm]".into(),
        y_label: "broken sphere-pair bonds (cumulative)".into(),
        series: vec![Series::line("", pts, PALETTE[1])],
        ..Default::default()
    })
    .render(stem)
}

/// The force–depth chart: the raw curve and its centred moving average over `window_samples`,
/// narrowed to fit the curve or omitted, with a note saying so
/// ([`snowpen_smp::signal::plot_average_window`]).
pub fn force_depth_chart(
    depth_mm: &[f64],
    force_n: &[f64],
    window_samples: usize,
    title: &str,
) -> Chart {
    let mut chart = Chart {
        title: title.into(),
        x_label: "depth [mm]".into(),
        y_label: "force [N]".into(),
        series: vec![Series::line(
            "raw",
            decimate_min_max(depth_mm, force_n, 1500),
            (170, 190, 215),
        )],
        ..Default::default()
    };
    let n = force_n.len();
    match plot_average_window(window_samples, n) {
        AverageWindow::Samples { samples, requested } => {
            let ma = moving_average(force_n, samples);
            chart.series.push(Series::line(
                &format!("moving average ({samples} samples)"),
                decimate_min_max(depth_mm, &ma, 1500),
                PALETTE[1],
            ));
            if let Some(asked) = requested {
                chart.note = Some(format!(
                    "moving average narrowed from {asked} to {samples} samples: the curve has \
                     {n} samples"
                ));
            }
        }
        AverageWindow::Omitted(why) => chart.note = Some(why),
    }
    chart
}

/// Plot: [`force_depth_chart`] to `<stem>.png` and `.svg`.
pub fn plot_force_depth(
    depth_mm: &[f64],
    force_n: &[f64],
    window_samples: usize,
    title: &str,
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    Figure::single(force_depth_chart(depth_mm, force_n, window_samples, title)).render(stem)
}

/// Plot: a simulated profile over a measured one. `measured_offset_mm` is subtracted from the
/// measured distances (e.g. its surface marker) so both start at the snow surface; the x range
/// covers the simulated depth (× 1.5).
pub fn plot_superposition(
    sim: &Profile,
    measured: &Profile,
    measured_offset_mm: f64,
    window_samples: usize,
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    let sim_max = sim.distance_mm.last().copied().unwrap_or(1.0).max(1e-3);
    let x_hi = 1.5 * sim_max;
    let (md, mf): (Vec<f64>, Vec<f64>) = measured
        .distance_mm
        .iter()
        .zip(&measured.force_n)
        .map(|(d, f)| (d - measured_offset_mm, *f))
        .filter(|(d, _)| *d >= 0.0 && *d <= x_hi)
        .unzip();
    let mma = moving_average(&mf, window_samples);
    let sma = moving_average(&sim.force_n, window_samples);
    Figure::single(Chart {
        title: format!("simulated {} vs measured {}", sim.name, measured.name),
        x_label: "depth below surface [mm]".into(),
        y_label: "force [N]".into(),
        series: vec![
            Series::line(
                &format!("measured {}", measured.name),
                decimate_min_max(&md, &mf, 1500),
                (170, 190, 215),
            ),
            Series::line(
                "measured, moving avg",
                decimate_min_max(&md, &mma, 1500),
                PALETTE[0],
            ),
            Series::line(
                &format!("simulated {}", sim.name),
                decimate_min_max(&sim.distance_mm, &sim.force_n, 1500),
                (240, 170, 170),
            ),
            Series::line(
                "simulated, moving avg",
                decimate_min_max(&sim.distance_mm, &sma, 1500),
                PALETTE[1],
            ),
        ],
        x_range: Some((0.0, x_hi)),
        ..Default::default()
    })
    .render(stem)
}

/// Plot: the sphere sections cut by the vertical plane `y = y_m` (x horizontal, z up, mm),
/// before (left, grey) and after (right, coloured by the sphere's displacement magnitude,
/// blue 0 → red max). `before` and `after` list `(centre [m], radius [m])` of the same spheres
/// in the same order.
pub fn plot_slice(
    before: &[([f64; 3], f64)],
    after: &[([f64; 3], f64)],
    y_m: f64,
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    let disp: Vec<f64> = before
        .iter()
        .zip(after)
        .map(|(a, b)| {
            ((b.0[0] - a.0[0]).powi(2) + (b.0[1] - a.0[1]).powi(2) + (b.0[2] - a.0[2]).powi(2))
                .sqrt()
        })
        .collect();
    let dmax = disp.iter().copied().fold(0.0, f64::max);
    let section = |set: &[([f64; 3], f64)], coloured: bool| {
        let mut pts = Vec::new();
        let mut radii = Vec::new();
        let mut cols = Vec::new();
        for (i, (c, r)) in set.iter().enumerate() {
            let dy = c[1] - y_m;
            if dy.abs() < *r {
                pts.push((c[0] * 1e3, c[2] * 1e3));
                radii.push((r * r - dy * dy).sqrt() * 1e3);
                cols.push(if coloured && dmax > 0.0 {
                    colormap(disp[i] / dmax)
                } else {
                    (150, 160, 175)
                });
            }
        }
        Series {
            label: String::new(),
            points: pts,
            kind: SeriesKind::Discs(radii),
            color: (150, 160, 175),
            point_colors: Some(cols),
        }
    };
    let all: Vec<([f64; 3], f64)> = before.iter().chain(after).copied().collect();
    let xr = snowpen_viz::plot::Chart {
        series: vec![section(&all, false)],
        ..Default::default()
    };
    let bounds = |pick: fn(&(f64, f64)) -> f64| {
        let s = &xr.series[0];
        let r = match &s.kind {
            SeriesKind::Discs(r) => r.clone(),
            _ => unreachable!(),
        };
        let lo = s
            .points
            .iter()
            .zip(&r)
            .map(|(p, r)| pick(p) - r)
            .fold(f64::INFINITY, f64::min);
        let hi = s
            .points
            .iter()
            .zip(&r)
            .map(|(p, r)| pick(p) + r)
            .fold(f64::NEG_INFINITY, f64::max);
        if lo.is_finite() {
            (lo, hi)
        } else {
            (0.0, 1.0)
        }
    };
    let (x_range, z_range) = (bounds(|p| p.0), bounds(|p| p.1));
    let panel = |title: String, s: Series| Chart {
        title,
        x_label: "x [mm]".into(),
        y_label: "z [mm]".into(),
        series: vec![s],
        x_range: Some(x_range),
        y_range: Some(z_range),
        note: None,
    };
    // Keep the aspect ratio of the data so discs stay round.
    let aspect = (z_range.1 - z_range.0) / (x_range.1 - x_range.0).max(1e-12);
    let w = 1400u32;
    let h = ((w as f64 / 2.0) * aspect).clamp(300.0, 1400.0) as u32 + 60;
    Figure {
        panels: vec![
            panel(
                format!("before (section y = {:.3} mm)", y_m * 1e3),
                section(before, false),
            ),
            panel(
                format!("after (colour: displacement, max {:.1} µm)", dmax * 1e6),
                section(after, true),
            ),
        ],
        rows: 1,
        cols: 2,
        width: w,
        height: h,
    }
    .render(stem)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn radial_decomposition_of_known_displacements() {
        let init = [[1.0, 0.0, 0.0], [0.0, 2.0, 1.0], [0.0, 0.0, 0.0]];
        let fin = [[1.5, 0.3, -0.2], [0.0, 1.0, 1.5], [0.3, 0.4, 0.0]];
        let d = radial_displacements(&init, &fin, [0.0, 0.0]);
        assert_eq!(d[0].r_m, 1.0);
        assert_eq!(d[0].radial_m, 0.5);
        assert_eq!(d[0].vertical_m, -0.2);
        assert_eq!(d[1].radial_m, -1.0); // towards the axis
        assert_eq!(d[1].vertical_m, 0.5);
        assert!((d[2].radial_m - 0.5).abs() < 1e-15);
        let b = bin_by_radius(&d, 1.0);
        assert_eq!(b.len(), 3);
        assert_eq!(b[0], (0.5, d[2].radial_m, 0.0, 1));
    }

    #[test]
    fn force_chart_average_fits_the_curve() {
        let depth: Vec<f64> = (0..73).map(|i| i as f64 * 0.004134).collect();
        let force: Vec<f64> = depth.iter().map(|d| 1.0 + d).collect();
        // The demo's push: 300 asked for over 73 bins → 14, said in a note.
        let c = force_depth_chart(&depth, &force, 300, "t");
        assert_eq!(c.series[1].label, "moving average (14 samples)");
        let note = c.note.unwrap();
        assert!(
            note.contains("300") && note.contains("73 samples"),
            "{note}"
        );
        // The average over 14 samples of a linear ramp is the ramp away from the ends.
        let mid = c.series[1].points.iter().find(|p| p.0 > 0.1).unwrap();
        assert!(
            (mid.1 - (1.0 + mid.0 + 0.5 * 0.004134)).abs() < 1e-9,
            "{mid:?}"
        );
        // Fits: as asked, no note.
        let c = force_depth_chart(&depth, &force, 10, "t");
        assert_eq!(c.series[1].label, "moving average (10 samples)");
        assert_eq!(c.note, None);
        // Too short: raw curve only, and why.
        let c = force_depth_chart(&depth[..12], &force[..12], 300, "t");
        assert_eq!(c.series.len(), 1);
        assert!(c.note.unwrap().contains("12 samples"));
    }

    #[test]
    fn superposition_and_slice_plots_render() {
        let dir = tempfile::tempdir().unwrap();
        let sim = Profile::from_samples("sim", vec![0.0, 0.1, 0.2], vec![0.0, 0.5, 0.2]).unwrap();
        let meas = Profile::from_samples(
            "meas",
            (0..100).map(|i| i as f64 * 0.01).collect(),
            vec![0.3; 100],
        )
        .unwrap();
        let f = plot_superposition(&sim, &meas, 0.05, 3, &dir.path().join("sup")).unwrap();
        let svg = std::fs::read_to_string(&f[1]).unwrap();
        assert!(svg.contains("simulated sim") && svg.contains("measured meas"));
        let before = [
            ([0.0, 0.0, 0.0], 1.0),
            ([2.0, 0.5, 0.0], 1.0),
            ([0.0, 5.0, 0.0], 1.0),
        ];
        let after = [
            ([0.0, 0.0, -0.5], 1.0),
            ([2.0, 0.5, 0.0], 1.0),
            ([0.0, 5.0, 0.0], 1.0),
        ];
        let f = plot_slice(&before, &after, 0.0, &dir.path().join("slice")).unwrap();
        let svg = std::fs::read_to_string(&f[1]).unwrap();
        // Two spheres cut by y = 0 in each panel (the third lies 5 away): 4 discs.
        assert_eq!(svg.matches("<polygon").count(), 4, "{svg}");
    }

    #[test]
    fn decay_radius_finds_the_edge_of_the_disturbed_zone() {
        let d: Vec<RadialDisplacement> = (0..100)
            .map(|i| {
                let r = i as f64 * 0.1;
                RadialDisplacement {
                    r_m: r,
                    z_m: 0.0,
                    radial_m: if r < 4.0 { 1.0 / (1.0 + r) } else { 0.0 },
                    vertical_m: 0.0,
                }
            })
            .collect();
        let b = bin_by_radius(&d, 0.5);
        assert_eq!(decay_radius(&b, 1.0, 0.05), Some(4.25));
        assert_eq!(
            cumulative_breaks(&[2.0, 1.0, f64::NAN]),
            vec![(1.0, 1.0), (2.0, 2.0)]
        );
    }
}
