//! DEM benchmark: a bonded bed of 2×2-sphere clumps under gravity with the probe pushed into it,
//! at ~10⁴ and ~10⁵ spheres, 1 and 2 threads. Prints a Markdown table (ns per sphere-step and per
//! contact-step, steps/s, share of time per phase) and the memory-bandwidth bound of the loop.
//!
//! `cargo run --release -p snowpen-dem --example bench_dem [-- --quick]`
//!
//! `-- --active-zone [STEPS] [SITES_X SITES_Y SITES_Z]`: the same bonded-bed penetration with the full model and
//! with the active zone (sleeping far, resting clumps) at several zone radii; prints the error of
//! the probe force curve against the full model and the CPU-time speed-up.
//!
//! `-- --periodic [STEPS]`: the 10⁴-sphere bed with side walls against the same bed with a
//! lateral periodic cell (no side walls, seam pairs bonded), 1 and 2 threads, repeated
//! alternately; prints CPU ns per sphere-step and per contact-step.

use std::time::Instant;

use snowpen_dem::testbed::{bonded_bed, BedSpec};
use snowpen_dem::{ContactOutput, ContactState, DemParams, Solver, State};

fn bed(sites: [usize; 3]) -> (State, usize) {
    bed_with(sites, false)
}

fn bed_with(sites: [usize; 3], periodic_xy: bool) -> (State, usize) {
    let spec = BedSpec {
        sites,
        periodic_xy,
        ..BedSpec::default()
    };
    let a = 2.0 * spec.radius_m * spec.spacing_fraction;
    let (mut st, nb) = bonded_bed(&spec).expect("bed");
    // Probe right above a top sphere, pushed fast enough to load the bed during the run.
    if let Some(p) = st.probe.as_mut() {
        p.tip_position_m.x -= 0.5 * a;
        p.tip_position_m.y -= 0.5 * a;
        p.velocity_m_s.z = -1.0;
    }
    (st, nb)
}

/// Process CPU time (user + system, all threads) [s] from /proc/self/stat (10 ms ticks); robust
/// to other processes competing for the cores, unlike wall time.
fn cpu_time_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    // Fields after the command name: state is index 0, utime is 11, stime is 12.
    let ut: f64 = f.get(11).and_then(|x| x.parse().ok()).unwrap_or(0.0);
    let st: f64 = f.get(12).and_then(|x| x.parse().ok()).unwrap_or(0.0);
    (ut + st) / 100.0
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .unwrap_or_default()
        .split_whitespace()
        .next()
        .unwrap_or("?")
        .to_string()
}

/// STREAM-like copy bandwidth [bytes/s] (read + write counted), best of a few passes.
fn copy_bandwidth(threads: usize) -> f64 {
    let n = 16 << 20; // 16 Mi f64 = 128 MiB per array
    let a = vec![1.0f64; n];
    let mut b = vec![0.0f64; n];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let mut best = 0.0f64;
    for _ in 0..5 {
        let t = Instant::now();
        pool.install(|| {
            use rayon::prelude::*;
            b.par_chunks_mut(1 << 16)
                .zip(a.par_chunks(1 << 16))
                .for_each(|(d, s)| d.copy_from_slice(s));
        });
        let s = t.elapsed().as_secs_f64();
        best = best.max(2.0 * 8.0 * n as f64 / s);
    }
    std::hint::black_box(&b);
    best
}

struct Row {
    spheres: usize,
    clumps: usize,
    contacts: usize,
    bonds: usize,
    threads: usize,
    steps: u64,
    wall_s: f64,
    cpu_s: f64,
    load: String,
    times: snowpen_dem::PhaseTimes,
    breaks: usize,
    probe_fz: f64,
    dt: f64,
}

fn run(sites: [usize; 3], threads: usize, steps: u64) -> Row {
    run_with(sites, threads, steps, false)
}

fn run_with(sites: [usize; 3], threads: usize, steps: u64, periodic: bool) -> Row {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let (mut st, nb) = bed_with(sites, periodic);
        let p = DemParams::default().check().unwrap();
        let mut s = Solver::new(&p);
        s.prepare(&mut st).unwrap();
        s.run(&mut st, 20).unwrap();
        s.set_profiling(true);
        s.reset_phase_times();
        let t = Instant::now();
        let c0 = cpu_time_s();
        s.run(&mut st, steps).unwrap();
        let wall_s = t.elapsed().as_secs_f64();
        let cpu_s = cpu_time_s() - c0;
        Row {
            spheres: st.spheres.len(),
            clumps: st.clumps.len(),
            contacts: st.contacts.active_count() + st.boundary_contacts.active_count(),
            bonds: nb,
            threads,
            steps,
            wall_s,
            cpu_s,
            load: load_average(),
            times: s.phase_times(),
            breaks: st.bond_breaks.len(),
            probe_fz: st.probe.map(|p| p.force_n[2]).unwrap_or(0.0),
            dt: st.time_step_s,
        }
    })
}

/// Full model against the active zone on the bonded-bed penetration (1 thread), with gravity
/// (the benchmark scene) and without (force-free bed at rest, sleep force threshold 1 µN).
fn active_zone_comparison(steps: u64, sites: [usize; 3]) {
    let gravity = DemParams::default();
    active_zone_case(steps, sites, "gravity (benchmark scene)", gravity, None);
    let no_gravity = DemParams {
        gravity_m_per_s2: [0.0; 3],
        ..DemParams::default()
    };
    active_zone_case(steps, sites, "no gravity", no_gravity, Some(1e-6));
}

fn active_zone_case(
    steps: u64,
    sites: [usize; 3],
    label: &str,
    base: DemParams,
    sleep_force_n: Option<f64>,
) {
    let one = |p: &DemParams| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        pool.install(|| {
            let (mut st, _) = bed(sites);
            let mut s = Solver::new(&p.check().unwrap());
            let c0 = cpu_time_s();
            let t = Instant::now();
            let mut max_asleep = 0usize;
            let mut asleep_sum = 0usize;
            for _ in 0..steps {
                s.step(&mut st).unwrap();
                max_asleep = max_asleep.max(st.sleep.asleep_count);
                asleep_sum += st.sleep.asleep_count;
            }
            (
                st,
                cpu_time_s() - c0,
                t.elapsed().as_secs_f64(),
                max_asleep,
                asleep_sum as f64 / steps as f64,
            )
        })
    };
    let (full, full_cpu, full_wall, _, _) = one(&base);
    let probe_r = full.probe.as_ref().map(|p| p.base_radius_m).unwrap_or(0.0);
    let e = &full.energy;
    println!(
        "## active zone vs full model, {label}\n\nbed {sites:?}: {} spheres, {} clumps, {steps} steps, 1 thread, probe radius {probe_r:e} m; full model: CPU {full_cpu:.2} s, wall {full_wall:.2} s, energy imbalance {:.2e} of probe work\n",
        full.spheres.len(),
        full.clumps.len(),
        (e.residual_j() - e.initial_residual_j).abs() / e.probe_work_j.abs().max(1e-300)
    );
    println!("Force error = active-zone probe Fz − full-model Fz over all steps, relative to the mean full-model |Fz| over the steps where it is non-zero.\n");
    println!("sleep force threshold: {sleep_force_n:?} (None = 0.1 × clump weight)\n");
    println!("| zone radius / probe radius | mean asleep clumps | max asleep | mean err / mean F | std err / mean F | max abs err / mean F | energy imbalance / probe work | frozen kinetic [J] | CPU [s] | CPU speed-up | wall speed-up |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    let ff: Vec<f64> = full.probe_log.iter().map(|s| s.force_n[2]).collect();
    let nz: Vec<f64> = ff.iter().filter(|f| **f != 0.0).map(|f| f.abs()).collect();
    let mean_f = nz.iter().sum::<f64>() / nz.len().max(1) as f64;
    for factor in [1.5, 2.0, 3.0, 4.0] {
        let p = DemParams {
            active_zone: true,
            active_zone_radius_m: Some(factor * probe_r),
            sleep_force_n,
            ..base.clone()
        };
        let (st, cpu, wall, max_asleep, mean_asleep) = one(&p);
        let fz: Vec<f64> = st.probe_log.iter().map(|s| s.force_n[2]).collect();
        let d: Vec<f64> = fz.iter().zip(&ff).map(|(a, b)| a - b).collect();
        let n = d.len().max(1) as f64;
        let mean = d.iter().sum::<f64>() / n;
        let std = (d.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n).sqrt();
        let max = d.iter().map(|x| x.abs()).fold(0.0, f64::max);
        let e = &st.energy;
        println!(
            "| {factor} | {mean_asleep:.0} | {max_asleep} | {:.2e} | {:.2e} | {:.2e} | {:.2e} | {:.2e} | {cpu:.2} | {:.2} | {:.2} |",
            mean / mean_f,
            std / mean_f,
            max / mean_f,
            (e.residual_j() - e.initial_residual_j).abs() / e.probe_work_j.abs().max(1e-300),
            e.frozen_kinetic_j,
            full_cpu / cpu,
            full_wall / wall
        );
    }
}

/// Side walls against the lateral periodic cell on the same bed, alternating runs.
fn periodic_comparison(steps: u64) {
    let sites = [26, 26, 15];
    println!("## periodic cell vs side walls\n");
    println!("bed {sites:?}, {steps} timed steps after 20 warm-up steps, 3 alternating repetitions per configuration; CPU = process CPU time (all threads).\n");
    println!("| boundaries | threads | spheres | active contacts | CPU ns/sphere-step (min of 3) | CPU ns/contact-step (min of 3) | wall ns/sphere-step (min of 3) | broad % | contacts % | load avg |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for threads in [1, 2] {
        let mut best: [Option<(f64, f64, f64, Row)>; 2] = [None, None];
        for _ in 0..3 {
            for (k, periodic) in [false, true].into_iter().enumerate() {
                let r = run_with(sites, threads, steps, periodic);
                let n = r.steps as f64;
                let cpu = 1e9 * r.cpu_s / (n * r.spheres as f64);
                let cpu_c = 1e9 * r.cpu_s / (n * r.contacts as f64);
                let wall = 1e9 * r.wall_s / (n * r.spheres as f64);
                let better = best[k].as_ref().is_none_or(|b| cpu < b.0);
                if better {
                    best[k] = Some((cpu, cpu_c, wall, r));
                }
            }
        }
        for (k, b) in best.iter().enumerate() {
            let (cpu, cpu_c, wall, r) = b.as_ref().unwrap();
            let t = r.times;
            let tot = t.total_s();
            println!(
                "| {} | {threads} | {} | {} | {cpu:.1} | {cpu_c:.1} | {wall:.1} | {:.1} | {:.1} | {} |",
                ["side walls", "periodic x, y"][k],
                r.spheres,
                r.contacts,
                100.0 * t.broad_phase_s / tot,
                100.0 * t.contacts_s / tot,
                r.load
            );
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(k) = args.iter().position(|a| a == "--periodic") {
        let steps = args.get(k + 1).and_then(|x| x.parse().ok()).unwrap_or(1000);
        periodic_comparison(steps);
        return;
    }
    if let Some(k) = args.iter().position(|a| a == "--active-zone") {
        let num = |i: usize, d: u64| args.get(k + i).and_then(|x| x.parse().ok()).unwrap_or(d);
        let steps = num(1, 3000);
        let sites = [
            num(2, 26) as usize,
            num(3, 26) as usize,
            num(4, 15) as usize,
        ];
        active_zone_comparison(steps, sites);
        return;
    }
    let quick = std::env::args().any(|a| a == "--quick");
    let cases: Vec<([usize; 3], u64)> = if quick {
        vec![([26, 26, 15], 100)]
    } else {
        vec![([26, 26, 15], 1000), ([50, 50, 40], 200)]
    };
    let date = std::process::Command::new("date")
        .arg("-u")
        .arg("+%Y-%m-%d %H:%M UTC")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    println!("## snowpen-dem benchmark\n");
    println!(
        "machine: {} cores, command: `cargo run --release -p snowpen-dem --example bench_dem`, date: {date}\n",
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0)
    );
    println!("Wall-clock figures depend on the machine load (load average shown); CPU ns/sphere-step is the process CPU time (all threads) per sphere-step.\n");
    println!("| spheres | clumps | active contacts | bonds at t0 | threads | steps | dt [s] | ns/sphere-step | ns/contact-step | CPU ns/sphere-step | steps/s | load avg | broad % | contacts % | bodies % | other % | breaks | probe Fz [N] |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for (sites, steps) in &cases {
        for threads in [1, 2] {
            let r = run(*sites, threads, *steps);
            let t = r.times;
            let tot = t.total_s();
            let pct = |x: f64| 100.0 * x / tot;
            println!(
                "| {} | {} | {} | {} | {} | {} | {:.2e} | {:.1} | {:.1} | {:.1} | {:.0} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {:.3e} |",
                r.spheres,
                r.clumps,
                r.contacts,
                r.bonds,
                r.threads,
                r.steps,
                r.dt,
                1e9 * r.wall_s / (r.steps as f64 * r.spheres as f64),
                1e9 * r.wall_s / (r.steps as f64 * r.contacts as f64),
                1e9 * r.cpu_s / (r.steps as f64 * r.spheres as f64),
                r.steps as f64 / r.wall_s,
                r.load,
                pct(t.broad_phase_s),
                pct(t.contacts_s),
                pct(t.bodies_s),
                pct(t.other_s),
                r.breaks,
                r.probe_fz
            );
            rows.push(r);
        }
    }
    // Memory-bandwidth bound of the hot loop.
    let cs = std::mem::size_of::<ContactState>() as f64;
    let co = std::mem::size_of::<ContactOutput>() as f64;
    // Contact kernel: pair ids (8) + state read/write (2·cs) + output write (co) + event (1);
    // accumulation: output read from both sides (2·co) + transposed index (4).
    let per_contact = 8.0 + 2.0 * cs + co + 1.0 + 2.0 * co + 4.0;
    // Per sphere: position/velocity/offset/radius/clump reads, position/velocity writes,
    // force/torque write+read, Verlet reference read (≈ 8 × 24 + 8 + 4 + 2·48).
    let per_sphere = 8.0 * 24.0 + 12.0 + 96.0;
    // Per clump: pose, velocities, momentum read/write, force/torque, rotation matrix (≈ 450).
    let per_clump = 450.0;
    println!("\nMemory-bandwidth bound (bytes per step = {per_contact:.0} × contacts + {per_sphere:.0} × spheres + {per_clump:.0} × clumps; copy bandwidth measured with a parallel 128 MiB copy):\n");
    println!("| spheres | threads | copy bandwidth [GB/s] | bytes/step [MB] | bound [ms/step] | measured [ms/step] | measured / bound |");
    println!("|---|---|---|---|---|---|---|");
    for threads in [1, 2] {
        let bw = copy_bandwidth(threads);
        for r in rows.iter().filter(|r| r.threads == threads) {
            let bytes = per_contact * r.contacts as f64
                + per_sphere * r.spheres as f64
                + per_clump * r.clumps as f64;
            let bound = bytes / bw;
            let meas = r.wall_s / r.steps as f64;
            println!(
                "| {} | {} | {:.1} | {:.1} | {:.3} | {:.3} | {:.1} |",
                r.spheres,
                threads,
                bw / 1e9,
                bytes / 1e6,
                1e3 * bound,
                1e3 * meas,
                meas / bound
            );
        }
    }
}
