//! Speed against error of the penetration's modelling and numerical knobs (`cargo xtask study`).
//!
//! One small synthetic rounded-grain (RG) sample with ground-truth grain labels and bonds; one
//! reference run with the finest settings; every other run changes one knob (or, for the
//! "combined" runs, a few) and is compared with the reference: relative error of the mean force,
//! of the force standard deviation, of the correlation length of the force fluctuations and of
//! the shot-noise parameters (short windows, see the docs). Writes `docs/img/study_runs.csv`,
//! `docs/img/study_pareto.{png,svg}` and `docs/img/study_curves.{png,svg}` and prints a Markdown
//! table with machine, command and date.
//!
//! The push is `snowpen_penetration::Push`, the driver of `run_penetration` (same scene
//! assembly, same depth and force definitions, same stop criterion), observed in memory
//! without files, plots and checkpoints, so the runtime measured is the DEM's.
//!
//! Options (environment): `STUDY_OUT` (output dir, default `docs/img` of the workspace),
//! `STUDY_ONLY` (comma-separated run labels to run, for iterating), `STUDY_VOX` (grid edge,
//! default 48), `STUDY_DEPTH_MM` (push depth below the top, default 0.2), `STUDY_E_PA`
//! (Young's modulus, default 1e8).

use snowpen_core::{NoProgress, Packing};
use snowpen_penetration::forcelog::ForceRecord;
use snowpen_penetration::{assemble, Push, PushObserver, RunControl, SceneError, SceneParams};
use snowpen_smp::shotnoise::{median, shot_noise, ShotNoiseParams};
use snowpen_smp::signal::{bin_to_spacing, force_stats, moving_average};
use snowpen_viz::plot::{Chart, Figure, Series, PALETTE};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// Reference probe speed [m/s] (SMP: 20 mm/s).
const SMP_SPEED_M_S: f64 = 0.02;
/// Shot-noise window [mm]: the SMP's 2.5 mm does not fit a sub-millimetre push.
const SHOT_WINDOW_MM: f64 = 0.08;

/// One configuration of the knobs.
#[derive(Debug, Clone, PartialEq)]
struct Knobs {
    d: f64,
    r_min_vox: f64,
    bond_tolerance_vox: f64,
    safety: f64,
    damping: f64,
    speed_factor: f64,
    mass_factor: f64,
    active_zone: bool,
}

impl Knobs {
    fn reference() -> Knobs {
        Knobs {
            d: 0.5,
            r_min_vox: 2.0,
            bond_tolerance_vox: 0.5,
            safety: 0.3,
            damping: 0.2,
            speed_factor: 10.0,
            mass_factor: 1.0,
            active_zone: false,
        }
    }
}

/// A run to do: its label, the knob it varies and the settings.
struct Case {
    label: String,
    knob: &'static str,
    knobs: Knobs,
}

/// What a run measured.
#[derive(Debug, Clone)]
struct Outcome {
    spheres: usize,
    clumps: usize,
    bond_pairs: usize,
    broken: usize,
    steps: u64,
    dt_s: f64,
    packing_s: f64,
    wall_s: f64,
    cpu_s: f64,
    mean_n: f64,
    std_n: f64,
    corr_len_mm: Option<f64>,
    shot: [Option<f64>; 3],
    windows: usize,
    curve: (Vec<f64>, Vec<f64>),
}

/// Process CPU time (user + system) [s] from `/proc/self/stat` (Linux, USER_HZ = 100).
fn cpu_time_s() -> f64 {
    let Ok(text) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the command name (which is in parentheses and may hold spaces).
    let Some(rest) = text.rsplit_once(')').map(|(_, r)| r) else {
        return f64::NAN;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    // rest[0] is field 3 (state); utime = field 14, stime = field 15.
    let ticks = |i: usize| f.get(i - 3).and_then(|v| v.parse::<f64>().ok());
    match (ticks(14), ticks(15)) {
        (Some(u), Some(s)) => (u + s) / 100.0,
        _ => f64::NAN,
    }
}

fn env_f64(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Ground-truth sample: labels, grain table, bonds.
struct Sample {
    labels: snowpen_core::Volume<u32>,
    grains: Vec<snowpen_core::GrainProps>,
    bonds: Vec<snowpen_core::Bond>,
}

fn sample(n_vox: usize, seed: u64) -> Sample {
    let mut sp = snowpen_synth::synth64_params();
    sp.shape_zyx_vox = [n_vox; 3];
    sp.seed = seed;
    let valid = sp.check().expect("valid synth parameters");
    let micro =
        snowpen_synth::generate_microstructure(&valid, &NoProgress).expect("synthetic sample");
    let grains =
        snowpen_packing::rigid::grain_props_from_labels(&micro.labels).expect("isotropic voxels");
    Sample {
        labels: micro.labels,
        grains,
        bonds: micro.bonds,
    }
}

fn packing(s: &Sample, k: &Knobs) -> Packing {
    let input = snowpen_packing::PackingInput {
        labels: &s.labels,
        grains: &s.grains,
        bonds: &s.bonds,
    };
    let pp = snowpen_packing::PackingParams {
        deletion_rate: k.d,
        r_min_vox: k.r_min_vox,
        bond_tolerance_vox: k.bond_tolerance_vox,
        compute_metrics: false,
        ..Default::default()
    }
    .check()
    .expect("valid packing parameters");
    let mut p = snowpen_packing::run(&input, &pp, &NoProgress)
        .expect("packing")
        .packing;
    for c in &mut p.clumps {
        c.mass_kg *= k.mass_factor;
        for m in &mut c.principal_moments_kg_m2 {
            *m *= k.mass_factor;
        }
    }
    p
}

/// Correlation length [mm] of the fluctuations: lag where the autocorrelation of the linearly
/// detrended binned force first drops below 1/e (linear interpolation between lags).
fn correlation_length_mm(f: &[f64], spacing_mm: f64) -> Option<f64> {
    let n = f.len();
    if n < 8 {
        return None;
    }
    let nf = n as f64;
    let xm = (nf - 1.0) / 2.0;
    let ym = f.iter().sum::<f64>() / nf;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (i, y) in f.iter().enumerate() {
        sxy += (i as f64 - xm) * (y - ym);
        sxx += (i as f64 - xm) * (i as f64 - xm);
    }
    let slope = sxy / sxx;
    let r: Vec<f64> = f
        .iter()
        .enumerate()
        .map(|(i, y)| y - ym - slope * (i as f64 - xm))
        .collect();
    let c0: f64 = r.iter().map(|x| x * x).sum();
    if c0 <= 0.0 {
        return None;
    }
    let target = (-1.0f64).exp();
    let mut prev = 1.0;
    for lag in 1..n / 2 {
        let c: f64 = r[..n - lag]
            .iter()
            .zip(&r[lag..])
            .map(|(a, b)| a * b)
            .sum::<f64>()
            / c0;
        if c < target {
            let frac = (prev - target) / (prev - c);
            return Some((lag as f64 - 1.0 + frac) * spacing_mm);
        }
        prev = c;
    }
    None
}

/// The force curve of a push, in memory: tip depth [mm] and F_z [N] (the f32 of the force
/// log) of every push step.
#[derive(Default)]
struct Curve {
    depth_mm: Vec<f64>,
    fz: Vec<f64>,
}

impl PushObserver for Curve {
    fn pushed(&mut self, _push: &Push, record: &ForceRecord) -> Result<(), SceneError> {
        self.depth_mm.push(record.depth_m * 1e3);
        self.fz.push(record.force_n[2] as f64);
        Ok(())
    }
}

fn run_case(s: &Sample, case: &Case, depth_m: f64) -> Outcome {
    let k = &case.knobs;
    let cpu0 = cpu_time_s();
    let t0 = Instant::now();
    let p = packing(s, k);
    let packing_s = t0.elapsed().as_secs_f64();
    let params = SceneParams {
        time_step_safety: k.safety,
        damping: k.damping,
        probe_speed_m_per_s: SMP_SPEED_M_S * k.speed_factor,
        target_depth_m: Some(depth_m),
        snapshot_count: 0,
        run: RunControl {
            checkpoint_interval_s: 0.0,
            ..RunControl::default()
        },
        // The energy watchdog fires on round-off at the start of unsettled synthetic scenes
        // (see snowpen-lab examples/penetration_experiments.rs); runs are checked by their outputs instead.
        watchdog_interval_steps: 0,
        young_modulus_pa: env_f64("STUDY_E_PA", 1e8),
        active_zone: k.active_zone,
        ..SceneParams::default()
    }
    .check()
    .expect("valid scene parameters");
    let mut push = Push::new(assemble(&p, &params).expect("scene"), &params).expect("prepare");
    let (state, scene) = (&push.state, &push.scene);
    eprintln!(
        "  {}: packing {:.1} s, {} spheres, dt {:.2e} s, ~{:.0} steps",
        case.label,
        packing_s,
        state.spheres.len(),
        state.time_step_s,
        (scene.target_depth_m + scene.start_gap_m)
            / (params.get().probe_speed_m_per_s * state.time_step_s)
    );
    let mut curve = Curve::default();
    push.run(&mut curve).expect("DEM push");
    let Curve { depth_mm, fz } = curve;
    let (state, scene) = (&push.state, &push.scene);
    let steps = push.progress.push_steps;
    let wall_s = t0.elapsed().as_secs_f64();
    let cpu_s = cpu_time_s() - cpu0;
    let binned = bin_to_spacing(&depth_mm, &fz, 0.004134).expect("binning");
    let stats = force_stats(&binned.force_n).expect("force samples below the top");
    let corr = correlation_length_mm(&binned.force_n, 0.004134);
    let r_mm = scene.probe_radius_m * 1e3;
    let sn = ShotNoiseParams {
        window_mm: SHOT_WINDOW_MM,
        overlap_percent: 50.0,
        cone_area_mm2: std::f64::consts::PI * r_mm * r_mm,
    }
    .check()
    .expect("shot-noise parameters");
    let wins = shot_noise(&binned.distance_mm, &binned.force_n, &sn).expect("shot noise");
    // Only full windows inside the curve.
    let last = binned.distance_mm.last().copied().unwrap_or(0.0);
    let full: Vec<_> = wins
        .iter()
        .filter(|w| {
            w.distance_mm - SHOT_WINDOW_MM / 2.0 >= 0.0
                && w.distance_mm + SHOT_WINDOW_MM / 2.0 <= last
        })
        .collect();
    let med = |get: fn(&snowpen_smp::ShotNoiseWindow) -> Option<f64>| {
        let v: Vec<f64> = full.iter().filter_map(|w| get(w)).collect();
        if v.len() == full.len() {
            median(&v)
        } else {
            None
        }
    };
    Outcome {
        spheres: state.spheres.len(),
        clumps: state.clumps.len(),
        bond_pairs: scene.bond_pairs.len(),
        broken: state.bond_breaks.len(),
        steps,
        dt_s: state.time_step_s,
        packing_s,
        wall_s,
        cpu_s,
        mean_n: stats.mean_n,
        std_n: stats.std_n,
        corr_len_mm: corr,
        shot: [
            med(|w| w.lambda_per_mm),
            med(|w| w.f0_n),
            med(|w| w.delta_mm),
        ],
        windows: full.len(),
        curve: (binned.distance_mm, binned.force_n),
    }
}

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let out = std::env::var("STUDY_OUT")
        .map(PathBuf::from)
        .unwrap_or_else(|_| root.join("docs/img"));
    let n_vox = env_f64("STUDY_VOX", 48.0) as usize;
    let depth_m = env_f64("STUDY_DEPTH_MM", 0.2) * 1e-3;
    let only: Option<Vec<String>> = std::env::var("STUDY_ONLY")
        .ok()
        .map(|v| v.split(',').map(|s| s.trim().to_string()).collect());
    let s = sample(n_vox, 2026);
    let r = Knobs::reference();
    let mut cases = vec![Case {
        label: "reference".into(),
        knob: "reference",
        knobs: r.clone(),
    }];
    let mut add = |knob: &'static str, label: String, k: Knobs| {
        cases.push(Case {
            label,
            knob,
            knobs: k,
        })
    };
    for d in [0.65, 0.8, 0.9] {
        add("D", format!("D={d}"), Knobs { d, ..r.clone() });
    }
    for r_min_vox in [3.0, 5.0] {
        add(
            "R_min",
            format!("Rmin={r_min_vox}"),
            Knobs {
                r_min_vox,
                ..r.clone()
            },
        );
    }
    for safety in [0.5, 0.8] {
        add(
            "safety",
            format!("safety={safety}"),
            Knobs {
                safety,
                ..r.clone()
            },
        );
    }
    for damping in [0.05, 0.4] {
        add(
            "damping",
            format!("damping={damping}"),
            Knobs {
                damping,
                ..r.clone()
            },
        );
    }
    for bond_tolerance_vox in [0.0, 1.0] {
        add(
            "bond tolerance",
            format!("tol={bond_tolerance_vox}"),
            Knobs {
                bond_tolerance_vox,
                ..r.clone()
            },
        );
    }
    for speed_factor in [25.0, 50.0] {
        add(
            "speed",
            format!("speed x{speed_factor}"),
            Knobs {
                speed_factor,
                ..r.clone()
            },
        );
    }
    for mass_factor in [10.0, 100.0] {
        add(
            "mass",
            format!("mass x{mass_factor}"),
            Knobs {
                mass_factor,
                ..r.clone()
            },
        );
    }
    add(
        "active zone",
        "active zone 4 r_p".into(),
        Knobs {
            active_zone: true,
            ..r.clone()
        },
    );
    add(
        "reference study",
        "D=0.8 Rmin=8 s=0.5 λ=0.2".into(),
        Knobs {
            d: 0.8,
            r_min_vox: 8.0,
            safety: 0.5,
            damping: 0.2,
            ..r.clone()
        },
    );
    if let Some(only) = &only {
        cases.retain(|c| only.contains(&c.label));
    }
    let mut results: Vec<(&Case, Outcome)> = Vec::new();
    for c in &cases {
        let o = run_case(&s, c, depth_m);
        eprintln!(
            "  {} | {} spheres, {} steps, wall {:.2} s, cpu {:.2} s, mean {:.4e} N, std {:.4e} N",
            c.label, o.spheres, o.steps, o.wall_s, o.cpu_s, o.mean_n, o.std_n
        );
        results.push((c, o));
    }
    let Some(reference) = results
        .iter()
        .find(|(c, _)| c.label == "reference")
        .map(|(_, o)| o.clone())
    else {
        eprintln!("no reference run selected: nothing to compare");
        return;
    };
    let rel = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) if b != 0.0 => Some((a - b) / b),
        _ => None,
    };
    let fmt = |v: Option<f64>| {
        v.map(|x| format!("{:+.1}", 100.0 * x))
            .unwrap_or_else(|| "–".into())
    };
    let csvf = |v: Option<f64>| v.map(|x| format!("{x:.6e}")).unwrap_or_default();
    let mut csv = String::from("label,knob,d,r_min_vox,bond_tolerance_vox,time_step_safety,damping,probe_speed_m_s,mass_factor,spheres,clumps,bond_pairs,broken_bonds,steps,time_step_s,packing_s,wall_s,cpu_s,mean_force_n,std_force_n,corr_length_mm,shot_lambda_per_mm,shot_f0_n,shot_delta_mm,shot_windows,err_mean,err_std,err_corr,err_lambda,err_f0,err_delta,err_max_mean_std\n");
    let mut table = String::from("| run | knob | spheres | steps | dt [ns] | wall [s] | CPU [s] | mean F [mN] | std F [mN] | corr. length [µm] | err mean [%] | err std [%] | err corr [%] | err λ [%] | err f₀ [%] | err δ [%] |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    let mut points: Vec<(String, &'static str, f64, f64, f64)> = Vec::new();
    for (c, o) in &results {
        let k = &c.knobs;
        let e_mean = rel(Some(o.mean_n), Some(reference.mean_n));
        let e_std = rel(Some(o.std_n), Some(reference.std_n));
        let e_corr = rel(o.corr_len_mm, reference.corr_len_mm);
        let e_shot: Vec<Option<f64>> = (0..3).map(|i| rel(o.shot[i], reference.shot[i])).collect();
        let e_max = match (e_mean, e_std) {
            (Some(a), Some(b)) => Some(a.abs().max(b.abs())),
            _ => None,
        };
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.6e},{:.3},{:.3},{:.3},{:.6e},{:.6e},{},{},{},{},{},{},{},{},{},{},{},{}",
            c.label.replace(',', ";"), c.knob, k.d, k.r_min_vox, k.bond_tolerance_vox, k.safety, k.damping,
            SMP_SPEED_M_S * k.speed_factor, k.mass_factor, o.spheres, o.clumps, o.bond_pairs, o.broken,
            o.steps, o.dt_s, o.packing_s, o.wall_s, o.cpu_s, o.mean_n, o.std_n, csvf(o.corr_len_mm),
            csvf(o.shot[0]), csvf(o.shot[1]), csvf(o.shot[2]), o.windows, csvf(e_mean), csvf(e_std),
            csvf(e_corr), csvf(e_shot[0]), csvf(e_shot[1]), csvf(e_shot[2]), csvf(e_max)
        );
        let _ = writeln!(
            table,
            "| {} | {} | {} | {} | {:.2} | {:.1} | {:.1} | {:.3} | {:.3} | {} | {} | {} | {} | {} | {} | {} |",
            c.label, c.knob, o.spheres, o.steps, o.dt_s * 1e9, o.wall_s, o.cpu_s, o.mean_n * 1e3,
            o.std_n * 1e3, o.corr_len_mm.map(|v| format!("{:.1}", v * 1e3)).unwrap_or_else(|| "–".into()),
            fmt(e_mean), fmt(e_std), fmt(e_corr), fmt(e_shot[0]), fmt(e_shot[1]), fmt(e_shot[2])
        );
        if c.label != "reference" {
            if let Some(e) = e_max {
                points.push((c.label.clone(), c.knob, o.cpu_s, e, o.wall_s));
            }
        }
    }
    std::fs::create_dir_all(&out).expect("output directory");
    std::fs::write(out.join("study_runs.csv"), &csv).expect("write CSV");
    // Pareto figure: log10 CPU time against log10 of max(|err mean|, |err std|).
    let knobs_order = [
        "D",
        "R_min",
        "safety",
        "damping",
        "bond tolerance",
        "speed",
        "mass",
        "reference study",
        "active zone",
    ];
    let floor = 1e-2;
    let mut chart = Chart {
        title: format!(
            "speed against error (reference run: {:.1} s CPU, log10 = {:.2})",
            reference.cpu_s,
            reference.cpu_s.log10()
        ),
        x_label: "log10 CPU time of the run [s]".into(),
        y_label: "log10 max(|rel. err. mean F|, |rel. err. std F|)".into(),
        ..Default::default()
    };
    for (i, knob) in knobs_order.iter().enumerate() {
        let pts: Vec<(f64, f64)> = points
            .iter()
            .filter(|p| p.1 == *knob)
            .map(|p| (p.2.log10(), p.3.max(floor).log10()))
            .collect();
        if !pts.is_empty() {
            let color = match i {
                6 => (23, 190, 207),
                7 => (188, 120, 0),
                8 => (0, 0, 0),
                _ => PALETTE[i % PALETTE.len()],
            };
            let size = if *knob == "reference study" { 9 } else { 5 };
            chart.series.push(Series::points(knob, pts, color, size));
        }
    }
    let mut sorted = points.clone();
    sorted.sort_by(|a, b| a.2.total_cmp(&b.2));
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for p in &sorted {
        if p.3 < best {
            best = p.3;
            front.push((p.2.log10(), p.3.max(floor).log10()));
        }
    }
    chart
        .series
        .push(Series::line("Pareto front", front, (0, 0, 0)));
    chart.y_range = Some((-2.0, 0.3));
    Figure::single(chart)
        .render(&out.join("study_pareto"))
        .expect("Pareto figure");
    // Force curves (moving average over 10 bins = 41 µm) of a few runs.
    let mut curves = Chart {
        title: "probe force, moving average over 10 bins (41 µm)".into(),
        x_label: "depth below the top [mm]".into(),
        y_label: "force [N]".into(),
        ..Default::default()
    };
    let shown = [
        "reference",
        "speed x50",
        "mass x100",
        "D=0.9",
        "D=0.8 Rmin=8 s=0.5 λ=0.2",
        "safety=0.8",
    ];
    for (i, label) in shown.iter().enumerate() {
        if let Some((_, o)) = results.iter().find(|(c, _)| c.label == *label) {
            let ma = moving_average(&o.curve.1, 10);
            curves.series.push(Series::line(
                label,
                o.curve.0.iter().copied().zip(ma).collect(),
                PALETTE[i % PALETTE.len()],
            ));
        }
    }
    Figure::single(curves)
        .render(&out.join("study_curves"))
        .expect("curves figure");
    let date = std::process::Command::new("date")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_default();
    println!("Sample: synthetic RG (snowpen_synth::synth64_params, seed 2026) at {n_vox}³ × 10 µm, ground-truth labels and bonds; push {:.0} µm.", depth_m * 1e6);
    println!("Machine: {cpu}, {} logical CPUs (shared); date {date}; command `cargo xtask study` (= cargo run --release -p snowpen-lab --example study).\n", std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0));
    println!("Shot-noise windows: {SHOT_WINDOW_MM} mm, 50 % overlap, full windows only (reference: {} windows).\n", reference.windows);
    print!("{table}");
}
