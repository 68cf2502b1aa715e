//! Experiments on synthetic rounded grains (RG): a baseline penetration and the parameter
//! trends of the reference study (cohesion, friction, displacement range). Run one with
//! `cargo run --release -p snowpen-lab --example penetration_experiments -- NAME` (NAME:
//! `rg_baseline_and_trends`, `rg_control_without_probe_contact`, `rg_single_run`,
//! `rg_displacement_field`, `rg_trends_field`; several names run in turn).
//!
//! Environment: `SNOWPEN_EXP_OUT` (output directory, default `/tmp/snowpen-exp`),
//! `SNOWPEN_EXP_VOX` (grid edge in voxels, default 80), `SNOWPEN_EXP_DEPTH_MM` (push depth,
//! default 0.8), `SNOWPEN_EXP_SPEED` (probe speed m/s, default 0.1), `SNOWPEN_EXP_E_PA`
//! (Young's modulus, default 1e8 Pa). No gravity in the 80³ runs; the wider displacement-field
//! and trend experiments (`rg_displacement_field`, `rg_trends_field`) have gravity, E = 1e9 Pa and
//! their own knobs (see their docs). Results: docs/penetration.md.

use snowpen_core::{NoProgress, Packing};
use snowpen_penetration::run::files;
use snowpen_penetration::{assemble, run_penetration, PenetrationSummary, RunControl, SceneParams};
use snowpen_viz::plot::{Chart, Figure, Series, PALETTE};
use std::path::PathBuf;

fn env_f64(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn out_dir() -> PathBuf {
    PathBuf::from(std::env::var("SNOWPEN_EXP_OUT").unwrap_or_else(|_| "/tmp/snowpen-exp".into()))
}

/// Synthetic RG sample (20 µm voxels, 300 kg/m³, mean grain radius 100 µm) → packing with
/// the nested rule, D = 0.8, R_min = 3 voxels (env `SNOWPEN_EXP_D`, `SNOWPEN_EXP_RMIN_VOX`),
/// medial margin 0, lost bonds re-inserted (pinned, so the figures do not move with the packing
/// defaults, and coarse enough for minutes-long runs).
fn rg_packing(n_vox: usize, seed: u64) -> Packing {
    rg_packing_shape([n_vox; 3], seed)
}

/// [`rg_packing`] on a `[nz, ny, nx]` grid.
fn rg_packing_shape(shape_zyx_vox: [usize; 3], seed: u64) -> Packing {
    let mut sp = snowpen_synth::SynthParams::preset(snowpen_synth::Preset::Rg);
    sp.shape_zyx_vox = shape_zyx_vox;
    sp.voxel_size_um = 20.0;
    sp.seed = seed;
    let valid = sp.check().expect("valid synth parameters");
    let micro =
        snowpen_synth::generate_microstructure(&valid, &NoProgress).expect("synthetic sample");
    let grains = snowpen_packing::rigid::grain_props_from_labels(&micro.labels).expect("isotropic");
    let input = snowpen_packing::PackingInput {
        labels: &micro.labels,
        grains: &grains,
        bonds: &micro.bonds,
    };
    let pp = snowpen_packing::PackingParams {
        deletion_rate: env_f64("SNOWPEN_EXP_D", 0.8),
        r_min_vox: env_f64("SNOWPEN_EXP_RMIN_VOX", 3.0),
        rule: snowpen_packing::DeletionRule::Nested,
        medial_margin_vox: 0.0,
        keep_bonds: true,
        ..Default::default()
    }
    .check()
    .expect("valid packing parameters");
    snowpen_packing::run(&input, &pp, &NoProgress)
        .expect("packing")
        .packing
}

fn base_params() -> SceneParams {
    SceneParams {
        young_modulus_pa: env_f64("SNOWPEN_EXP_E_PA", 1e8),
        // No gravity: unbonded fragments would fall during the short push and blur the
        // displacement field the probe causes (the synthetic sample is not settled).
        gravity_m_per_s2: [0.0; 3],
        // snowpen-dem's energy watchdog fires on 1e-32 J noise at the start of this scene
        // (reported to the DEM owner); the runs below are checked by their outputs instead.
        watchdog_interval_steps: 0,
        probe_speed_m_per_s: env_f64("SNOWPEN_EXP_SPEED", 0.1),
        target_depth_m: Some(env_f64("SNOWPEN_EXP_DEPTH_MM", 0.8) * 1e-3),
        snapshot_count: 4,
        moving_average_samples: 30,
        run: RunControl {
            checkpoint_interval_s: 0.0,
            ..RunControl::default()
        },
        ..SceneParams::default()
    }
}

fn row(label: &str, s: &PenetrationSummary) -> String {
    let f = s.force.unwrap();
    format!(
        "| {label} | {:.4} | {:.4} | {:.4} | {} / {} | {} | {:.1} | {} |",
        f.mean_n,
        f.std_n,
        f.peak_n,
        s.broken_bonds,
        s.bonds,
        s.push_steps,
        s.wall_time_s,
        s.displacement_decay_radius_probe_radii
            .map(|r| format!("{r:.1}"))
            .unwrap_or_else(|| "–".into())
    )
}

const HEADER: &str = "| run | mean F [N] | std F [N] | peak F [N] | broken / bonds | steps | wall [s] | displacement < 5 % beyond [probe radii] |\n|---|---|---|---|---|---|---|---|";

fn overlay(title: &str, runs: &[(String, PathBuf)], stem: &std::path::Path) {
    let mut chart = Chart {
        title: title.into(),
        x_label: "depth below surface [mm]".into(),
        y_label: "force, moving average [N]".into(),
        ..Default::default()
    };
    for (k, (label, dir)) in runs.iter().enumerate() {
        let p = snowpen_smp::Profile::from_csv(&dir.join(files::FORCE_BINNED)).unwrap();
        let ma = snowpen_smp::signal::moving_average(&p.force_n, 30);
        chart.series.push(Series::line(
            label,
            p.distance_mm.iter().copied().zip(ma).collect(),
            PALETTE[k % PALETTE.len()],
        ));
    }
    Figure::single(chart).render(stem).unwrap();
}

fn rg_baseline_and_trends() {
    let n = env_f64("SNOWPEN_EXP_VOX", 80.0) as usize;
    let t0 = std::time::Instant::now();
    let packing = rg_packing(n, 7);
    println!(
        "RG {n}³ × 20 µm: {} grains, {} spheres, {} bonds ({} sphere pairs), packing in {:.1} s",
        packing.clumps.len(),
        packing.spheres.len(),
        packing.bonds.len(),
        packing
            .bonds
            .iter()
            .map(|b| b.sphere_pairs.len())
            .sum::<usize>(),
        t0.elapsed().as_secs_f64()
    );
    let out = out_dir();
    let mut lines = vec![HEADER.to_string()];
    let mut cohesion_runs = Vec::new();
    for sigma in [1e5, 1e6, 1e7] {
        let dir = out.join(format!("cohesion_{sigma:e}"));
        let p = SceneParams {
            cohesion_pa: sigma,
            ..base_params()
        }
        .check()
        .unwrap();
        let s = run_penetration(&packing, &p, &dir, &NoProgress).unwrap();
        let label = format!("σ = {sigma:e} Pa, μ = 0.2");
        println!("{}", row(&label, &s));
        lines.push(row(&label, &s));
        cohesion_runs.push((label, dir));
    }
    let mut friction_runs = Vec::new();
    for mu in [0.1, 0.2, 0.4, 0.8] {
        // μ = 0.2 with σ = 1 MPa is the cohesion series' middle run: reuse it.
        let dir = if mu == 0.2 {
            cohesion_runs[1].1.clone()
        } else {
            out.join(format!("friction_{mu}"))
        };
        let p = SceneParams {
            friction_coefficient: mu,
            ..base_params()
        }
        .check()
        .unwrap();
        let s = if mu == 0.2 {
            serde_json::from_str(&std::fs::read_to_string(dir.join(files::SUMMARY)).unwrap())
                .unwrap()
        } else {
            run_penetration(&packing, &p, &dir, &NoProgress).unwrap()
        };
        let label = format!("σ = 1e6 Pa, μ = {mu}");
        println!("{}", row(&label, &s));
        lines.push(row(&label, &s));
        friction_runs.push((label, dir));
    }
    overlay(
        "cohesion (μ = 0.2)",
        &cohesion_runs,
        &out.join("penetration_sweep_cohesion"),
    );
    overlay(
        "friction (σ = 1 MPa)",
        &friction_runs,
        &out.join("penetration_sweep_friction"),
    );
    std::fs::write(out.join("sweep.md"), lines.join("\n") + "\n").unwrap();
    // Superposition of the baseline (σ = 1 MPa, μ = 0.2) on the measured S37M0876 profile
    // below its surface marker.
    let pnt = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/snowmicropyn/S37M0876.pnt");
    if pnt.exists() {
        let measured = snowpen_smp::Profile::from_pnt(&pnt).unwrap();
        let sim =
            snowpen_smp::Profile::from_csv(&cohesion_runs[1].1.join(files::FORCE_BINNED)).unwrap();
        snowpen_penetration::analysis::plot_superposition(
            &sim,
            &measured,
            measured.surface_mm.unwrap_or(0.0),
            30,
            &out.join("penetration_superposition"),
        )
        .unwrap();
    }
}

/// Control run: the same RG scene without contact with the probe (it stays 1 mm above the
/// top). Any bond breaking or grain motion here comes from the initial state (overlaps of
/// non-bonded sphere pairs), not from the penetration.
fn rg_control_without_probe_contact() {
    let n = env_f64("SNOWPEN_EXP_VOX", 80.0) as usize;
    let steps = env_f64("SNOWPEN_EXP_STEPS", 50_000.0) as u64;
    let packing = rg_packing(n, 7);
    let params = SceneParams {
        start_gap_m: Some(1e-3),
        ..base_params()
    }
    .check()
    .unwrap();
    let mut scene = assemble(&packing, &params).unwrap();
    let mut solver = snowpen_dem::Solver::new(params.dem());
    solver.prepare(&mut scene.state).unwrap();
    let x0: Vec<_> = scene.state.clumps.position_m.clone();
    // Initial overlaps of sphere pairs from different clumps that are not bonded.
    let st = &scene.state;
    let mut overlapping = 0;
    let mut max_overlap: f64 = 0.0;
    for k in 0..st.contacts.len() {
        let (i, j) = (st.contacts.body1[k] as usize, st.contacts.body2[k] as usize);
        if st.contacts.state[k].flags & snowpen_dem::FLAG_BONDED != 0 {
            continue;
        }
        let d = (st.spheres.position_m[i] - st.spheres.position_m[j]).norm();
        let ov = st.spheres.radius_m[i] + st.spheres.radius_m[j] - d;
        if ov > 0.0 {
            overlapping += 1;
            max_overlap = max_overlap.max(ov / st.spheres.radius_m[i].min(st.spheres.radius_m[j]));
        }
    }
    solver.run(&mut scene.state, steps).unwrap();
    let moved = scene
        .state
        .clumps
        .position_m
        .iter()
        .zip(&x0)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    println!(
        "control: {} non-bonded overlapping pairs at t=0 (max overlap {:.3} of the smaller radius); after {steps} steps: {} of {} bonds broken, max grain displacement {:.2} µm, probe force {:?}",
        overlapping,
        max_overlap,
        scene.state.bond_breaks.len(),
        scene.bond_pairs.len(),
        moved * 1e6,
        scene.state.probe.unwrap().force_n
    );
}

/// One baseline run (σ = 1 MPa, μ = 0.2) for the displacement field and the figures.
fn rg_single_run() {
    let n = env_f64("SNOWPEN_EXP_VOX", 80.0) as usize;
    let packing = rg_packing(n, 7);
    let dir = out_dir().join("single");
    let p = base_params().check().unwrap();
    let s = run_penetration(&packing, &p, &dir, &NoProgress).unwrap();
    println!(
        "{HEADER}\n{}",
        row(
            &format!("E = {:e} Pa, σ = 1e6 Pa, μ = 0.2", p.get().young_modulus_pa),
            &s
        )
    );
    println!(
        "dt = {:e} s, probe radius {:e} m",
        s.time_step_s, s.probe_radius_m
    );
}

/// Scene of the displacement-field and anchored-trend experiments: E = 1e9 Pa (env
/// `SNOWPEN_EXP_E_PA`), gravity on, probe radius `SNOWPEN_EXP_PROBE_MM` (0.25 mm), push
/// `SNOWPEN_EXP_DEPTH_MM` (0.5 mm), side walls or lateral periodic boundaries, anchored layers.
fn field_params() -> SceneParams {
    let periodic = env_f64("SNOWPEN_EXP_PERIODIC", 0.0) > 0.5;
    SceneParams {
        young_modulus_pa: env_f64("SNOWPEN_EXP_E_PA", 1e9),
        gravity_m_per_s2: [0.0, 0.0, -9.81],
        probe_radius_m: Some(env_f64("SNOWPEN_EXP_PROBE_MM", 0.25) * 1e-3),
        target_depth_m: Some(env_f64("SNOWPEN_EXP_DEPTH_MM", 0.5) * 1e-3),
        lateral_periodic: periodic,
        side_walls: !periodic,
        anchor_bottom_layer_m: env_f64("SNOWPEN_EXP_ANCHOR_BOTTOM_MM", 0.0) * 1e-3,
        anchor_side_layer_m: env_f64("SNOWPEN_EXP_ANCHOR_SIDE_MM", 0.0) * 1e-3,
        ..base_params()
    }
}

/// Median of a vector (empty → NaN, for the tables).
fn median(v: Vec<f64>) -> f64 {
    snowpen_core::median(&v).unwrap_or(f64::NAN)
}

/// Displacement field caused by the probe, separated from everything else that moves.
///
/// Gravity is on and the synthetic sample is not settled, so grains not held by bonds fall
/// during the push. The experiment therefore runs the scene twice from the same assembled
/// state for the same number of steps: once with the probe pushing (`run_penetration`) and once
/// with the probe removed (control). The DEM is deterministic, so the difference of the two final
/// grain positions is the displacement the probe caused. Reported per radial band of the initial
/// distance from the axis, for the grains initially above the final tip level (as the reference
/// study's figures 14–15) and for all grains.
///
/// Environment (besides those of the module): `SNOWPEN_EXP_NXY` / `SNOWPEN_EXP_NZ` (grid,
/// default 150 × 150 × 75 voxels of 20 µm), `SNOWPEN_EXP_PROBE_MM` (probe radius, default 0.25),
/// `SNOWPEN_EXP_PERIODIC` (1 = lateral periodic boundaries instead of side walls),
/// `SNOWPEN_EXP_ANCHOR_BOTTOM_MM` / `SNOWPEN_EXP_ANCHOR_SIDE_MM` (anchored boundary layers,
/// default 0).
fn rg_displacement_field() {
    let nxy = env_f64("SNOWPEN_EXP_NXY", 150.0) as usize;
    let nz = env_f64("SNOWPEN_EXP_NZ", 75.0) as usize;
    let t0 = std::time::Instant::now();
    let packing = rg_packing_shape([nz, nxy, nxy], 7);
    println!(
        "RG {nxy}×{nxy}×{nz} × 20 µm: {} grains, {} spheres, {} bonds ({} sphere pairs), packing in {:.1} s",
        packing.clumps.len(),
        packing.spheres.len(),
        packing.bonds.len(),
        packing.bonds.iter().map(|b| b.sphere_pairs.len()).sum::<usize>(),
        t0.elapsed().as_secs_f64()
    );
    let params = field_params().check().unwrap();
    let dir = out_dir().join("displacement_field");
    let t1 = std::time::Instant::now();
    let s = run_penetration(&packing, &params, &dir, &NoProgress).unwrap();
    println!("{HEADER}\n{}", row("probe run", &s));
    println!(
        "dt = {:e} s, probe radius {:e} m, push {:.1} s wall",
        s.time_step_s,
        s.probe_radius_m,
        t1.elapsed().as_secs_f64()
    );

    // Control: same assembled state, probe removed, same number of steps.
    let mut scene = assemble(&packing, &params).unwrap();
    let axis = scene.axis_xy_m;
    let surface_z = scene.surface_z_m;
    scene.state.probe = None;
    let mut solver = snowpen_dem::Solver::new(params.dem());
    solver.prepare(&mut scene.state).unwrap();
    let x0: Vec<[f64; 3]> = scene
        .state
        .clumps
        .position_m
        .iter()
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    solver.run(&mut scene.state, s.push_steps).unwrap();
    let x_control: Vec<[f64; 3]> = scene
        .state
        .clumps
        .position_m
        .iter()
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let control = snowpen_penetration::analysis::radial_displacements(&x0, &x_control, axis);

    // Probe run displacements, from its CSV (same clump order as the assembled scene).
    let text = std::fs::read_to_string(dir.join(files::DISPLACEMENT)).unwrap();
    let probe: Vec<(f64, f64, f64, f64)> = text
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
            (f[2], f[3], f[4], f[5])
        })
        .collect();
    assert_eq!(probe.len(), control.len());
    let rp = s.probe_radius_m;
    let tip_final_z = surface_z - s.reached_depth_m;
    let mut table = vec![
        "| band [probe radii] | grains (above tip / all) | median \\|Δu\\| above tip [µm] | median radial Δ above tip [µm] | median vertical Δ above tip [µm] | median \\|Δu\\| all [µm] | median \\|u\\| control above tip / all [µm] | above tip: moving in control (\\|u\\| ≥ 1 µm) | median \\|Δu\\| above tip, at rest in control [µm] |".to_string(),
        "|---|---|---|---|---|---|---|---|---|".to_string(),
    ];
    let edges = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 100.0];
    for w in edges.windows(2) {
        let mut above = (Vec::new(), Vec::new(), Vec::new());
        let mut all = Vec::new();
        let mut ctrl = Vec::new();
        let mut ctrl_above = Vec::new();
        let mut at_rest_above = Vec::new();
        for (k, c) in control.iter().enumerate() {
            let (r, z, ur, uz) = probe[k];
            let b = r / rp;
            if b < w[0] || b >= w[1] {
                continue;
            }
            let (dr, dz) = (ur - c.radial_m, uz - c.vertical_m);
            let mag = dr.hypot(dz) * 1e6;
            all.push(mag);
            ctrl.push(c.radial_m.hypot(c.vertical_m) * 1e6);
            if z > tip_final_z {
                let uc = c.radial_m.hypot(c.vertical_m) * 1e6;
                ctrl_above.push(uc);
                if uc < 1.0 {
                    at_rest_above.push(mag);
                }
                above.0.push(mag);
                above.1.push(dr * 1e6);
                above.2.push(dz * 1e6);
            }
        }
        if all.is_empty() {
            continue;
        }
        table.push(format!(
            "| {}–{} | {} / {} | {:.2} | {:+.2} | {:+.2} | {:.2} | {:.2} / {:.2} | {} | {:.2} |",
            w[0],
            if w[1] > 50.0 {
                "∞".to_string()
            } else {
                w[1].to_string()
            },
            above.0.len(),
            all.len(),
            median(above.0),
            median(above.1),
            median(above.2),
            median(all),
            median(ctrl_above.clone()),
            median(ctrl),
            ctrl_above.len() - at_rest_above.len(),
            median(at_rest_above)
        ));
    }
    let table = table.join("\n");
    println!("{table}");
    // Per grain, for further analysis: probe run and control run displacements.
    let mut csv = String::from(
        "r_m,z_m,probe_radial_m,probe_vertical_m,control_radial_m,control_vertical_m\n",
    );
    for (k, c) in control.iter().enumerate() {
        let (r, z, ur, uz) = probe[k];
        csv += &format!("{r},{z},{ur},{uz},{},{}\n", c.radial_m, c.vertical_m);
    }
    std::fs::write(dir.join("probe_vs_control.csv"), csv).unwrap();
    // Figure: probe-caused displacement (probe run − control) of the grains above the final
    // tip level against their initial distance from the axis, in probe radii.
    // Grains already moving in the control run (loose grains falling or rolling under
    // gravity) are drawn apart: their difference is sensitivity to small perturbations, not
    // displacement caused by the probe.
    let mut pts = [[Vec::new(), Vec::new()], [Vec::new(), Vec::new()]];
    for (k, c) in control.iter().enumerate() {
        let (r, z, ur, uz) = probe[k];
        if z > tip_final_z {
            let moving = usize::from(c.radial_m.hypot(c.vertical_m) >= 1e-6);
            pts[0][moving].push((r / rp, (ur - c.radial_m) * 1e6));
            pts[1][moving].push((r / rp, (uz - c.vertical_m) * 1e6));
        }
    }
    let [radial, vertical] = pts;
    let panel = |title: &str, y: &str, [rest, moving]: [Vec<(f64, f64)>; 2], color| Chart {
        title: title.into(),
        x_label: "initial distance from the probe axis [probe radii]".into(),
        y_label: y.into(),
        series: vec![
            Series::points("moving in the control run too", moving, (170, 170, 170), 3),
            Series::points("at rest in the control run", rest, color, 3),
        ],
        ..Default::default()
    };
    Figure {
        panels: vec![
            panel(
                "grains above the final tip: outward radial displacement caused by the probe",
                "radial Δu [µm]",
                radial,
                PALETTE[0],
            ),
            panel(
                "grains above the final tip: vertical displacement caused by the probe",
                "vertical Δu [µm] (+ up)",
                vertical,
                PALETTE[1],
            ),
        ],
        rows: 1,
        cols: 2,
        width: 1500,
        height: 560,
    }
    .render(&dir.join("displacement_field_probe_minus_control"))
    .unwrap();
    std::fs::write(dir.join("displacement_bands.md"), table + "\n").unwrap();
}

/// The reference study's cohesion and friction series on the displacement-field scene (same
/// environment as [`rg_displacement_field`]; anchored layers recommended):
/// σ = 1e5, 1e6, 1e7 Pa at μ = 0.2 and μ = 0.1, 0.4, 0.8 at σ = 1 MPa. `SNOWPEN_EXP_SEED`
/// (default 7) picks the synthetic sample, `SNOWPEN_EXP_SERIES` = `friction` / `cohesion` runs
/// one series only.
fn rg_trends_field() {
    let nxy = env_f64("SNOWPEN_EXP_NXY", 150.0) as usize;
    let nz = env_f64("SNOWPEN_EXP_NZ", 75.0) as usize;
    let seed = env_f64("SNOWPEN_EXP_SEED", 7.0) as u64;
    let packing = rg_packing_shape([nz, nxy, nxy], seed);
    let out = out_dir();
    let mut lines = vec![HEADER.to_string()];
    let mut cohesion_runs = Vec::new();
    let mut friction_runs = Vec::new();
    let series = std::env::var("SNOWPEN_EXP_SERIES").unwrap_or_else(|_| "all".into());
    let runs: Vec<(f64, f64)> = [
        (1e6, 0.2),
        (1e5, 0.2),
        (1e7, 0.2),
        (1e6, 0.1),
        (1e6, 0.4),
        (1e6, 0.8),
    ]
    .into_iter()
    .filter(|&(sigma, mu)| match series.as_str() {
        "friction" => sigma == 1e6,
        "cohesion" => mu == 0.2,
        _ => true,
    })
    .collect();
    for (sigma, mu) in runs {
        let dir = out.join(format!("sigma_{sigma:e}_mu_{mu}"));
        let p = SceneParams {
            cohesion_pa: sigma,
            friction_coefficient: mu,
            ..field_params()
        }
        .check()
        .unwrap();
        let s = run_penetration(&packing, &p, &dir, &NoProgress).unwrap();
        let label = format!("σ = {sigma:e} Pa, μ = {mu}");
        println!("{}", row(&label, &s));
        lines.push(row(&label, &s));
        if mu == 0.2 {
            cohesion_runs.push((sigma, label.clone(), dir.clone()));
        }
        if sigma == 1e6 {
            friction_runs.push((mu, label, dir));
        }
        std::fs::write(out.join("trends.md"), lines.join("\n") + "\n").unwrap();
    }
    cohesion_runs.sort_by(|a, b| a.0.total_cmp(&b.0));
    friction_runs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let strip =
        |v: Vec<(f64, String, PathBuf)>| v.into_iter().map(|(_, l, d)| (l, d)).collect::<Vec<_>>();
    overlay(
        "cohesion (μ = 0.2)",
        &strip(cohesion_runs),
        &out.join("penetration_sweep_cohesion"),
    );
    overlay(
        "friction (σ = 1 MPa)",
        &strip(friction_runs),
        &out.join("penetration_sweep_friction"),
    );
}

/// The experiments by name.
const EXPERIMENTS: &[(&str, fn())] = &[
    ("rg_baseline_and_trends", rg_baseline_and_trends),
    (
        "rg_control_without_probe_contact",
        rg_control_without_probe_contact,
    ),
    ("rg_single_run", rg_single_run),
    ("rg_displacement_field", rg_displacement_field),
    ("rg_trends_field", rg_trends_field),
];

fn main() {
    let names: Vec<String> = std::env::args().skip(1).collect();
    let known = || {
        EXPERIMENTS
            .iter()
            .map(|e| e.0)
            .collect::<Vec<_>>()
            .join(", ")
    };
    if names.is_empty() {
        eprintln!("usage: penetration_experiments NAME… ({})", known());
        std::process::exit(2);
    }
    for name in &names {
        match EXPERIMENTS.iter().find(|e| e.0 == name) {
            Some((_, run)) => run(),
            None => {
                eprintln!("unknown experiment {name} (known: {})", known());
                std::process::exit(2);
            }
        }
    }
}
