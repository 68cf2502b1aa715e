//! The reference study's run 2 as a benchmark (issue 15 item 4): `cargo xtask bench study-run2 --
//! --out DIR [options]`. Sample, layouts and physics: `snowpen_lab::study_run2`.
//!
//! 1. The chain synth → segment → grains → packing runs in `DIR/wd` through the stage cache
//!    (one stage per pipeline call, so each stage's wall time, CPU time and peak memory are its
//!    own; a rerun reuses every stage and says so), for each packing of `--packings`. `DIR/wd`
//!    is an ordinary run directory: `snowpen --workdir DIR/wd stage dem …` works on it.
//! 2. For each packing × remedy configuration × thread count, the penetration (the dem stage's
//!    own driver, `snowpen_penetration::run_penetration`) runs into a fresh directory, stopped
//!    after `--stop-after-steps N` steps or at `--stop-depth-mm X` below the surface under the
//!    probe (the steps to that depth come from a one-step run at the same settings). It records
//!    the critical step and what limits it, the dem's cost estimate (steps of the whole push,
//!    spheres, memory, its own wall-time estimate), the measured wall time per sphere-step of the
//!    steps run, and extrapolates that to the whole push.
//! 3. `--full-run PACKING:CONFIG` then runs the whole push through the dem and post stages of the
//!    cache (force curve, VTU series, summary and timings in the stage directories).
//!
//! Writes `DIR/run2.json` (everything) and `DIR/run2_table.md`.
use anyhow::{anyhow, bail, Context, Result};
use serde_json::{json, Value};
use snowpen::pipeline::{run_recorded, RunOptions, Source};
use snowpen_core::Progress;
use snowpen_lab::study_run2::{
    chain_config, dem_params, extrapolate, push_steps_to_depth, zone_geometry, Layout,
    PackingChoice, Remedies, Sample, PROBE_SPEED_M_PER_S, STUDY_STEPS, STUDY_WALL_H,
};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

const USAGE: &str = "usage: bench_study_run2 --out DIR [--edge-vox 500] [--layout tall|stack]
       [--seed 1] [--packings study,default] [--configs base,ms,zone,ms+zone] [--threads 1,2]
       [--stop-after-steps N | --stop-depth-mm X] [--mass-scaling-step-factor 2]
       [--sleep-force-n 1e-6] [--zone-radius-factor F] [--chain-threads 2] [--chain-only]
       [--full-run PACKING:CONFIG] [--snapshots 6] [--workdir DIR]
  --workdir: the run directory of the chain's stage cache (default DIR/wd; share it between
             several --out directories to reuse the chain)
  --edge-vox: edge of one cube (500 = the study's 5 mm; 100 = a 1 × 1 × 2 mm check)
  --configs: base (as is), ms (+ mass scaling), zone (+ active zone), ms+zone (both)
  --stop-after-steps / --stop-depth-mm: the measured part of the push (default 2000 steps)";

struct Opts {
    out: PathBuf,
    sample: Sample,
    packings: Vec<PackingChoice>,
    configs: Vec<String>,
    threads: Vec<usize>,
    stop_after_steps: Option<u64>,
    stop_depth_m: Option<f64>,
    ms_factor: f64,
    sleep_force_n: Option<f64>,
    zone_radius_factor: Option<f64>,
    chain_threads: usize,
    chain_only: bool,
    full_run: Option<(PackingChoice, String)>,
    snapshots: u32,
    workdir: Option<PathBuf>,
}

fn list(v: Option<String>, name: &str) -> Result<Vec<String>> {
    let v = v.ok_or_else(|| anyhow!("{name} needs a value\n{USAGE}"))?;
    Ok(v.split(',').map(|s| s.trim().to_string()).collect())
}

fn num<T: std::str::FromStr>(v: Option<String>, name: &str) -> Result<T> {
    let v = v.ok_or_else(|| anyhow!("{name} needs a value\n{USAGE}"))?;
    v.parse()
        .map_err(|_| anyhow!("{name}: `{v}` is not a valid number"))
}

fn parse() -> Result<Opts> {
    let mut args = std::env::args().skip(1).filter(|a| a != "--");
    let mut o = Opts {
        out: PathBuf::new(),
        sample: Sample {
            edge_vox: 500,
            layout: Layout::Tall,
            seed: 1,
        },
        packings: vec![PackingChoice::Study, PackingChoice::Default],
        configs: vec!["base".into(), "ms".into(), "zone".into(), "ms+zone".into()],
        threads: vec![1, 2],
        stop_after_steps: None,
        stop_depth_m: None,
        ms_factor: 2.0,
        sleep_force_n: Some(1e-6),
        zone_radius_factor: None,
        chain_threads: 2,
        chain_only: false,
        full_run: None,
        snapshots: 6,
        workdir: None,
    };
    while let Some(a) = args.next() {
        match a.as_str() {
            "--out" => o.out = PathBuf::from(args.next().unwrap_or_default()),
            "--edge-vox" => o.sample.edge_vox = num(args.next(), &a)?,
            "--layout" => o.sample.layout = args.next().unwrap_or_default().parse()?,
            "--seed" => o.sample.seed = num(args.next(), &a)?,
            "--packings" => {
                o.packings = list(args.next(), &a)?
                    .iter()
                    .map(|s| s.parse())
                    .collect::<Result<_>>()?
            }
            "--configs" => o.configs = list(args.next(), &a)?,
            "--threads" => {
                o.threads = list(args.next(), &a)?
                    .into_iter()
                    .map(|s| num(Some(s), "--threads"))
                    .collect::<Result<_>>()?
            }
            "--stop-after-steps" => o.stop_after_steps = Some(num(args.next(), &a)?),
            "--stop-depth-mm" => o.stop_depth_m = Some(num::<f64>(args.next(), &a)? * 1e-3),
            "--mass-scaling-step-factor" => o.ms_factor = num(args.next(), &a)?,
            "--sleep-force-n" => {
                let v: f64 = num(args.next(), &a)?;
                // 0 or less: the DEM's default threshold.
                o.sleep_force_n = (v > 0.0).then_some(v);
            }
            "--zone-radius-factor" => o.zone_radius_factor = Some(num(args.next(), &a)?),
            "--chain-threads" => o.chain_threads = num(args.next(), &a)?,
            "--chain-only" => o.chain_only = true,
            "--full-run" => {
                let v = args.next().unwrap_or_default();
                let (p, c) = v
                    .split_once(':')
                    .ok_or_else(|| anyhow!("--full-run `{v}`: expected PACKING:CONFIG"))?;
                o.full_run = Some((p.parse()?, c.to_string()));
            }
            "--snapshots" => o.snapshots = num(args.next(), &a)?,
            "--workdir" => o.workdir = Some(PathBuf::from(args.next().unwrap_or_default())),
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            other => bail!("unknown argument `{other}`\n{USAGE}"),
        }
    }
    if o.out.as_os_str().is_empty() {
        bail!("--out is required\n{USAGE}");
    }
    if o.sample.edge_vox < 16 {
        bail!(
            "--edge-vox {} is too small (at least 16)",
            o.sample.edge_vox
        );
    }
    if o.stop_after_steps.is_some() && o.stop_depth_m.is_some() {
        bail!("give --stop-after-steps or --stop-depth-mm, not both");
    }
    if o.stop_after_steps.is_none() && o.stop_depth_m.is_none() {
        o.stop_after_steps = Some(2000);
    }
    if o.threads.contains(&0) || o.chain_threads == 0 {
        bail!("thread counts must be at least 1");
    }
    if o.ms_factor.is_nan() || o.ms_factor <= 1.0 {
        bail!("--mass-scaling-step-factor {} must be above 1", o.ms_factor);
    }
    for c in &o.configs {
        remedies(&o, c)?;
    }
    if let Some((_, c)) = &o.full_run {
        remedies(&o, c)?;
    }
    Ok(o)
}

/// The remedies of a configuration name.
fn remedies(o: &Opts, name: &str) -> Result<Remedies> {
    let (ms, zone) = match name {
        "base" => (false, false),
        "ms" => (true, false),
        "zone" => (false, true),
        "ms+zone" | "zone+ms" => (true, true),
        _ => bail!("configuration `{name}`: expected base, ms, zone or ms+zone"),
    };
    Ok(Remedies {
        mass_scaling_step_factor: ms.then_some(o.ms_factor),
        active_zone: zone,
        sleep_force_n: if zone { o.sleep_force_n } else { None },
        active_zone_radius_factor: if zone { o.zone_radius_factor } else { None },
    })
}

/// CPU time [s] of the current rayon pool's threads (and of the calling thread outside it).
fn pool_cpu_s() -> f64 {
    snowpen_core::cpu::pool_cpu_time_s().unwrap_or(0.0)
}

/// Resets the kernel's peak-RSS counter of this process (Linux; elsewhere a no-op).
fn reset_peak_memory() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Peak resident memory of this process since the last reset [bytes] (Linux VmHWM).
fn peak_memory_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: u64 = s
        .lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some(kb * 1024)
}

fn load() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .unwrap_or_default()
        .split_whitespace()
        .take(3)
        .collect::<Vec<_>>()
        .join(" ")
}

/// Prints the dem's notes (the cost estimate) with a prefix; keeps the last one.
struct Notes {
    prefix: String,
    last: Mutex<Vec<String>>,
}

impl Progress for Notes {
    fn begin(&self, _stage: &str, _total: u64) {}
    fn advance(&self, _n: u64) {}
    fn note(&self, text: &str) {
        eprintln!("  [{}] {text}", self.prefix);
        if let Ok(mut v) = self.last.lock() {
            v.push(text.to_string());
        }
    }
}

fn pool(threads: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("cannot build the thread pool")
}

/// Runs the chain stage by stage for one packing; returns the stage rows and the packing dir.
fn chain(o: &Opts, packing: PackingChoice, wd: &Path) -> Result<(Vec<Value>, PathBuf)> {
    let config = chain_config(&o.sample, packing)?;
    let tp = pool(o.chain_threads)?;
    let mut rows = Vec::new();
    let mut packing_dir = PathBuf::new();
    for stage in ["synth", "segment", "grains", "packing"] {
        let opts = RunOptions {
            until: Some(stage.into()),
            quiet: true,
            ..Default::default()
        };
        let t0 = Instant::now();
        let (summary, cpu) = tp.install(|| {
            let c0 = pool_cpu_s();
            let s = run_recorded(config.clone(), Source::Synth, wd, &opts);
            (s, pool_cpu_s() - c0)
        });
        let summary =
            summary.with_context(|| format!("stage {stage} of the {} packing", packing.name()))?;
        let wall = t0.elapsed().as_secs_f64();
        let r = summary
            .stages
            .last()
            .ok_or_else(|| anyhow!("stage {stage}: empty run summary"))?;
        let computed = matches!(r.action, snowpen::cache::Action::Computed);
        eprintln!(
            "{} {stage}: {} (stage wall {:.1} s, peak {:.0} MiB{})",
            packing.name(),
            if computed { "computed" } else { "reused" },
            r.wall_time_s,
            r.peak_memory_bytes.unwrap_or(0) as f64 / 1048576.0,
            if computed {
                format!(", CPU {cpu:.1} s")
            } else {
                String::new()
            }
        );
        rows.push(json!({
            "packing": packing.name(),
            "stage": stage,
            "key": r.key,
            "action": if computed { "computed" } else { "reused" },
            "stage_wall_s": r.wall_time_s,
            "peak_memory_bytes": r.peak_memory_bytes,
            // CPU of this call: the stage's own when computed now, the check of the cache else.
            "call_cpu_s": cpu,
            "call_wall_s": wall,
            "info": r.info,
            "load": load(),
        }));
        if stage == "packing" {
            packing_dir = r.dir.clone();
        }
    }
    Ok((rows, packing_dir))
}

/// Counts of a packing: spheres, clumps, bonds, the spheres of each half along z, radii.
fn packing_stats(p: &snowpen_core::Packing, r_min_m: f64) -> Value {
    let z: Vec<f64> = p.spheres.iter().map(|s| s.center_m[2]).collect();
    let (lo, hi) = z
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let mid = 0.5 * (lo + hi);
    let lower = z.iter().filter(|&&v| v < mid).count();
    let rmin = p
        .spheres
        .iter()
        .map(|s| s.radius_m)
        .fold(f64::INFINITY, f64::min);
    let below = p
        .spheres
        .iter()
        .filter(|s| s.radius_m < r_min_m * (1.0 - 1e-9))
        .count();
    json!({
        "spheres": p.spheres.len(),
        "clumps": p.clumps.len(),
        "bonds": p.bonds.len(),
        "lost_bonds": p.lost_bonds.len(),
        "spheres_lower_half": lower,
        "spheres_upper_half": p.spheres.len() - lower,
        "smallest_sphere_radius_m": rmin,
        "spheres_below_r_min": below,
    })
}

/// The zone geometry of a run's scene: the packing's spheres (stacked as the scene stacks them),
/// the probe axis at the middle of their lateral extent, the surface under the probe of the run.
fn scene_zone_geometry(
    packing: &snowpen_core::Packing,
    o: &Opts,
    s: &snowpen_penetration::PenetrationSummary,
    radius_m: f64,
) -> Result<snowpen_lab::study_run2::ZoneGeometry> {
    let ext = |a: usize| {
        packing
            .spheres
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (
                    lo.min(p.center_m[a] - p.radius_m),
                    hi.max(p.center_m[a] + p.radius_m),
                )
            })
    };
    let (x, y, z) = (ext(0), ext(1), ext(2));
    let copies = match o.sample.layout {
        Layout::Tall => 1,
        Layout::Stack => 2,
    };
    let spheres: Vec<([f64; 3], f64)> = (0..copies)
        .flat_map(|k| {
            let dz = k as f64 * (z.1 - z.0);
            packing.spheres.iter().map(move |p| {
                (
                    [p.center_m[0], p.center_m[1], p.center_m[2] + dz],
                    p.radius_m,
                )
            })
        })
        .collect();
    zone_geometry(
        &spheres,
        [0.5 * (x.0 + x.1), 0.5 * (y.0 + y.1)],
        s.surface_z_m,
        o.sample.push_depth_m(),
        radius_m,
        99,
    )
}

/// One measurement run into a fresh `dir`.
fn measure(
    packing: &snowpen_core::Packing,
    params: &snowpen_penetration::SceneParams,
    threads: usize,
    dir: &Path,
    label: &str,
) -> Result<(
    snowpen_penetration::PenetrationSummary,
    f64,
    Option<u64>,
    Vec<String>,
)> {
    let valid = params.check().context("dem parameters")?;
    // A fresh directory: a checkpoint left there would be resumed.
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir)?;
    let notes = Notes {
        prefix: label.to_string(),
        last: Mutex::new(Vec::new()),
    };
    let tp = pool(threads)?;
    reset_peak_memory();
    let (summary, cpu) = tp.install(|| {
        let c0 = pool_cpu_s();
        let s = snowpen_penetration::run_penetration(packing, &valid, dir, &notes);
        (s, pool_cpu_s() - c0)
    });
    let peak = peak_memory_bytes();
    let summary = summary.map_err(|e| anyhow!("{label}: {e}"))?;
    let notes = notes.last.into_inner().unwrap_or_default();
    Ok((summary, cpu, peak, notes))
}

fn main() -> Result<()> {
    let o = parse()?;
    std::fs::create_dir_all(&o.out)?;
    let wd = o.workdir.clone().unwrap_or_else(|| o.out.join("wd"));
    let started = chrono_now();
    eprintln!(
        "study run 2: {:?} voxels ({:?} layout), seed {}, load {}",
        o.sample.synth_shape_zyx_vox(),
        o.sample.layout,
        o.sample.seed,
        load()
    );
    let mut chain_rows = Vec::new();
    let mut packings = Vec::new();
    for &p in &o.packings {
        let (rows, dir) = chain(&o, p, &wd)?;
        chain_rows.extend(rows);
        let packing = snowpen::artifacts::packing::read(&dir)?;
        let r_min_m = match p {
            PackingChoice::Study => 8.0,
            PackingChoice::Default => 1.0,
        } * snowpen_lab::study_run2::VOXEL_SIZE_UM
            * 1e-6;
        let stats = packing_stats(&packing, r_min_m);
        eprintln!("{} packing: {stats}", p.name());
        packings.push((p, packing, stats));
    }
    let mut runs = Vec::new();
    if !o.chain_only {
        for (p, packing, _) in &packings {
            let config = chain_config(&o.sample, *p)?;
            for c in &o.configs {
                let rem = remedies(&o, c)?;
                // The steps of the measured part.
                let steps = match (o.stop_after_steps, o.stop_depth_m) {
                    (Some(n), _) => n,
                    (None, Some(d)) => {
                        let params = dem_params(&config, &rem, Some(1), 0)?;
                        let dir = o.out.join(format!("runs/{}-{c}-probe", p.name()));
                        let (s, ..) = measure(packing, &params, o.threads[0], &dir, "one step")?;
                        let _ = std::fs::remove_dir_all(&dir);
                        push_steps_to_depth(
                            d,
                            s.reached_depth_m,
                            PROBE_SPEED_M_PER_S,
                            s.time_step_s,
                        )?
                    }
                    (None, None) => unreachable!("parse sets a default"),
                };
                for &t in &o.threads {
                    let label = format!("{} {c} {t}t", p.name());
                    eprintln!("{label}: {steps} steps, load {} …", load());
                    let params = dem_params(&config, &rem, Some(steps), 0)?;
                    let dir = o.out.join(format!("runs/{}-{c}-t{t}", p.name()));
                    let t0 = Instant::now();
                    let (s, cpu, peak, notes) = measure(packing, &params, t, &dir, &label)?;
                    let process_wall = t0.elapsed().as_secs_f64();
                    let est = s.cost_estimate.clone();
                    let run_steps = est.as_ref().map(|e| e.steps).unwrap_or(0);
                    let done = s.settle_steps + s.push_steps;
                    // The first step carries one-off work (the time-step bound of every
                    // clump, the first list build): measured alone at the same settings and
                    // subtracted, so the throughput is that of the steps that follow.
                    let one = dem_params(&config, &rem, Some(1), 0)?;
                    let dir1 = o.out.join(format!("runs/{}-{c}-t{t}-first", p.name()));
                    let (s1, ..) =
                        measure(packing, &one, t, &dir1, &format!("{label}, first step"))?;
                    let _ = std::fs::remove_dir_all(&dir1);
                    let first_step_s = s1.wall_time_s;
                    let x = extrapolate(
                        (s.wall_time_s - first_step_s).max(0.0),
                        done.saturating_sub(1).max(1),
                        s.spheres,
                        run_steps,
                    )?;
                    let x_incl = extrapolate(s.wall_time_s, done, s.spheres, run_steps)?;
                    let zone = s.active_zone.as_ref().map(|z| z.sphere_update_fraction);
                    // The zone's awake part over the whole push, from the geometry, and the
                    // measured zone cost per step scaled by it (the measured part covers the
                    // start of the push only).
                    let geometry = if rem.active_zone {
                        let radius = params.active_zone_radius_factor * s.probe_radius_m;
                        Some(scene_zone_geometry(packing, &o, &s, radius)?)
                    } else {
                        None
                    };
                    let zone_scaled_h = match (&geometry, zone) {
                        (Some(g), Some(f)) if f > 0.0 => {
                            Some(x.whole_run_wall_h * g.mean_awake(f) / f)
                        }
                        _ => None,
                    };
                    eprintln!(
                        "  first step alone {first_step_s:.2} s; {done} steps in {:.1} s (after the first: {:.1} ns/sphere-step, {:.3} ms/step), reached {:.4} mm; whole push {run_steps} steps → {:.1} h ({:.2}× the study's {STUDY_WALL_H} h){}",
                        s.wall_time_s,
                        x.ns_per_sphere_step,
                        x.wall_per_step_s * 1e3,
                        s.reached_depth_m * 1e3,
                        x.whole_run_wall_h,
                        x.speedup_over_study,
                        zone.map(|f| format!(", sphere updates {f:.3} of full")).unwrap_or_default()
                    );
                    runs.push(json!({
                        "packing": p.name(),
                        "config": c,
                        "remedies": rem.assignments(),
                        "threads": t,
                        "steps_measured": done,
                        "loop_wall_s": s.wall_time_s,
                        "process_wall_s": process_wall,
                        "cpu_s_incl_assembly": cpu,
                        "peak_memory_bytes": peak,
                        "spheres": s.spheres,
                        "clumps": s.clumps,
                        "bonds": s.bonds,
                        "critical_time_step_s": s.critical_time_step_s,
                        "time_step_s": s.time_step_s,
                        "time_step_limit": s.time_step_limit,
                        "time_step_changes": s.time_step_changes.len(),
                        "mass_scaling": s.mass_scaling,
                        "active_zone": s.active_zone,
                        "cost_estimate": est,
                        "cost_notes": notes,
                        "reached_depth_m": s.reached_depth_m,
                        "first_contact_depth_m": s.first_contact_depth_m,
                        "surface_z_m": s.surface_z_m,
                        "sample_top_z_m": s.sample_top_z_m,
                        "run_steps": run_steps,
                        "first_step_wall_s": first_step_s,
                        "ns_per_sphere_step_incl_first_step": x_incl.ns_per_sphere_step,
                        "ns_per_sphere_step": x.ns_per_sphere_step,
                        "wall_per_step_s": x.wall_per_step_s,
                        "whole_run_wall_h": x.whole_run_wall_h,
                        "speedup_over_study": x.speedup_over_study,
                        "zone_geometry": geometry.as_ref().map(|g| json!({"at_start": g.at_start, "at_end": g.at_end, "mean": g.mean, "expected_mean_awake": g.mean_awake(zone.unwrap_or(1.0))})),
                        "whole_run_wall_h_zone_growth": zone_scaled_h,
                        "load_after": load(),
                    }));
                    if let (Some(g), Some(h)) = (&geometry, zone_scaled_h) {
                        eprintln!(
                            "  zone geometry: awake {:.3} at the start, {:.3} at the end, {:.3} on average; expected awake over the push {:.3} → whole run {h:.2} h with the zone's growth",
                            g.at_start, g.at_end, g.mean, g.mean_awake(zone.unwrap_or(1.0))
                        );
                    }
                    // The checkpoint of a stopped run is not needed.
                    let _ = std::fs::remove_dir_all(dir.join("checkpoint"));
                }
            }
        }
    }
    let mut full = Value::Null;
    if let Some((p, c)) = &o.full_run {
        let rem = remedies(&o, c)?;
        let mut config = chain_config(&o.sample, *p)?;
        for a in rem.assignments() {
            config.set(&a)?;
        }
        config.set(&format!("dem.snapshot_count={}", o.snapshots))?;
        eprintln!(
            "full run 2 ({} packing, {c}) through the dem and post stages of {} …",
            p.name(),
            wd.display()
        );
        let tp = pool(o.threads[0])?;
        let t0 = Instant::now();
        let summary = tp.install(|| {
            run_recorded(
                config,
                Source::Synth,
                &wd,
                &RunOptions {
                    quiet: false,
                    ..Default::default()
                },
            )
        })?;
        full = json!({
            "packing": p.name(),
            "config": c,
            "threads": o.threads[0],
            "wall_s": t0.elapsed().as_secs_f64(),
            "stages": summary.stages,
        });
    }
    let report = json!({
        "started_utc": started,
        "sample": {
            "edge_vox": o.sample.edge_vox,
            "layout": format!("{:?}", o.sample.layout),
            "synth_shape_zyx_vox": o.sample.synth_shape_zyx_vox(),
            "seed": o.sample.seed,
            "probe_radius_m": o.sample.probe_radius_m(),
            "push_depth_m": o.sample.push_depth_m(),
        },
        "chain": chain_rows,
        "packings": packings.iter().map(|(p, _, s)| json!({"packing": p.name(), "stats": s})).collect::<Vec<_>>(),
        "runs": runs,
        "full_run": full,
        "study": {"steps": STUDY_STEPS, "wall_h": STUDY_WALL_H},
    });
    std::fs::write(
        o.out.join("run2.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    let md = table(&report);
    std::fs::write(o.out.join("run2_table.md"), &md)?;
    print!("{md}");
    Ok(())
}

/// UTC date and time of now (`date -u`; empty where there is no `date`).
fn chrono_now() -> String {
    std::process::Command::new("date")
        .args(["-u", "+%Y-%m-%dT%H:%M:%SZ"])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default()
}

/// The markdown tables: chain stages, packings, runs with the extrapolation.
fn table(r: &Value) -> String {
    let mut s = format!(
        "Study run 2 bench, started {} UTC; sample {} (layout {}, seed {}).\n\n| packing | stage | action | stage wall [s] | CPU of the call [s] | peak memory [MiB] |\n|---|---|---|---|---|---|\n",
        r["started_utc"].as_str().unwrap_or(""),
        r["sample"]["synth_shape_zyx_vox"],
        r["sample"]["layout"].as_str().unwrap_or(""),
        r["sample"]["seed"]
    );
    for c in r["chain"].as_array().into_iter().flatten() {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {:.1} | {:.0} |",
            c["packing"].as_str().unwrap_or(""),
            c["stage"].as_str().unwrap_or(""),
            c["action"].as_str().unwrap_or(""),
            c["stage_wall_s"].as_f64().unwrap_or(f64::NAN),
            c["call_cpu_s"].as_f64().unwrap_or(f64::NAN),
            c["peak_memory_bytes"].as_f64().unwrap_or(f64::NAN) / 1048576.0
        );
    }
    s += "\n| packing | spheres | clumps | bonds | spheres lower / upper half | spheres below R_min | smallest sphere [µm] |\n|---|---|---|---|---|---|---|\n";
    for p in r["packings"].as_array().into_iter().flatten() {
        let st = &p["stats"];
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} / {} | {} | {:.1} |",
            p["packing"].as_str().unwrap_or(""),
            st["spheres"],
            st["clumps"],
            st["bonds"],
            st["spheres_lower_half"],
            st["spheres_upper_half"],
            st["spheres_below_r_min"],
            st["smallest_sphere_radius_m"].as_f64().unwrap_or(f64::NAN) * 1e6
        );
    }
    s += "\n| packing | config | threads | critical step [s] | step [s] | whole-push steps | steps measured | loop wall [s] (first step) | ns / sphere-step after the first step | sphere updates / full | dem's own estimate | peak memory [MiB] | whole run 2, extrapolated [h] | × study (75 h) | zone awake over the push (geometry: start / mean) | whole run 2 with the zone's growth [h] |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for x in r["runs"].as_array().into_iter().flatten() {
        let est = &x["cost_estimate"];
        let est_h = est["estimated_wall_time_s"].as_f64().map(|w| w / 3600.0);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.4e} | {:.4e} | {} | {} | {:.1} ({:.2}) | {:.1} | {} | {} | {:.0} | {:.3} | {:.2} | {} | {} |",
            x["packing"].as_str().unwrap_or(""),
            x["config"].as_str().unwrap_or(""),
            x["threads"],
            x["critical_time_step_s"].as_f64().unwrap_or(f64::NAN),
            x["time_step_s"].as_f64().unwrap_or(f64::NAN),
            x["run_steps"],
            x["steps_measured"],
            x["loop_wall_s"].as_f64().unwrap_or(f64::NAN),
            x["first_step_wall_s"].as_f64().unwrap_or(f64::NAN),
            x["ns_per_sphere_step"].as_f64().unwrap_or(f64::NAN),
            x["active_zone"]["sphere_update_fraction"]
                .as_f64()
                .map(|f| format!("{f:.3}"))
                .unwrap_or_else(|| "1".into()),
            match (est["ns_per_sphere_step"].as_f64(), est_h) {
                (Some(ns), Some(h)) => format!(
                    "{ns:.0} ns over {} steps → {h:.3} h",
                    est["calibration_steps"]
                ),
                _ => "—".into(),
            },
            x["peak_memory_bytes"].as_f64().unwrap_or(f64::NAN) / 1048576.0,
            x["whole_run_wall_h"].as_f64().unwrap_or(f64::NAN),
            x["speedup_over_study"].as_f64().unwrap_or(f64::NAN),
            match (x["zone_geometry"]["at_start"].as_f64(), x["zone_geometry"]["mean"].as_f64()) {
                (Some(a), Some(m)) => format!("{a:.3} / {m:.3}"),
                _ => "—".into(),
            },
            x["whole_run_wall_h_zone_growth"]
                .as_f64()
                .map(|h| format!("{h:.3}"))
                .unwrap_or_else(|| "—".into())
        );
    }
    s
}
