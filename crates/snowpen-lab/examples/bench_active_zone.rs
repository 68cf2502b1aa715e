//! Benchmark of the DEM active zone on snow-like samples at rest (issue 15, item 2):
//! `snowpen penetrate` on each scene (external-packing CSVs, e.g. from `bench_dem_snow --size
//! 64k --seed N`), anchored at the bottom and the sides, once with the full model and once per
//! zone radius; the speed-up (loop wall time, sphere updates) and the probe-force error against
//! the full model (mean, std, correlation length of the fluctuations, per seed and over the
//! seeds). Writes `zone_runs.csv` and `zone_table.md` into `--out`.
//!
//! The probe radius is 1/16 of the sample's lateral width (the sample is 16 probe radii wide),
//! the push 2 probe radii below the surface under the probe.
//!
//! `--variants NAME:KEY=VALUE[&KEY=VALUE…][,NAME:…]` runs each zone radius once per variant, with
//! those `[dem]` keys added (e.g. `d1e-9:sleep_displacement_m=1e-9,f1e-6:sleep_force_n=1e-6`);
//! default one variant with the zone's default thresholds. `--full-from DIR` takes the full
//! model's run of each scene from an earlier `--out DIR` (its `full-SCENE.json` and force curve)
//! instead of running it again, so that variants can run in parallel in separate `--out`s.
use anyhow::{anyhow, bail, Context, Result};
use serde_json::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

const USAGE: &str = "usage: bench_active_zone --scenes DIR[,DIR…] --out DIR [--radii 2,3]
       [--probe-speed-m-s 0.2] [--young-pa 1e8] [--threads 1] [--depth-probe-radii 2]
       [--width-probe-radii 16] [--anchor-radii 2] [--snowpen PATH]
       [--variants NAME:KEY=VALUE[&KEY=VALUE…][,…]] [--full-from DIR]";

struct Opts {
    scenes: Vec<PathBuf>,
    out: PathBuf,
    radii: Vec<f64>,
    speed_m_s: f64,
    young_pa: f64,
    threads: usize,
    depth_probe_radii: f64,
    width_probe_radii: f64,
    /// Anchored layer thickness in mean sphere radii.
    anchor_radii: f64,
    snowpen: PathBuf,
    /// Zone variants: a name and the `[dem]` lines added.
    variants: Vec<(String, String)>,
    /// Earlier output directory holding the full-model runs.
    full_from: Option<PathBuf>,
}

fn parse() -> Result<Opts> {
    let mut args = std::env::args().skip(1).filter(|a| a != "--");
    let exe = std::env::current_exe()?;
    // target/release/examples/bench_active_zone → target/release/snowpen
    let default_snowpen = exe
        .parent()
        .and_then(|p| p.parent())
        .map(|p| p.join("snowpen"))
        .unwrap_or_else(|| PathBuf::from("snowpen"));
    let mut o = Opts {
        scenes: Vec::new(),
        out: PathBuf::new(),
        radii: vec![2.0, 3.0],
        speed_m_s: 0.2,
        young_pa: 1e8,
        threads: 1,
        depth_probe_radii: 2.0,
        width_probe_radii: 16.0,
        anchor_radii: 2.0,
        snowpen: default_snowpen,
        variants: vec![("default".into(), String::new())],
        full_from: None,
    };
    let num = |name: &str, v: Option<String>| -> Result<f64> {
        let v = v.ok_or_else(|| anyhow!("{name} needs a value\n{USAGE}"))?;
        v.parse()
            .map_err(|_| anyhow!("{name}: `{v}` is not a number"))
    };
    while let Some(a) = args.next() {
        match a.as_str() {
            "--scenes" => {
                o.scenes = args
                    .next()
                    .ok_or_else(|| anyhow!("--scenes needs a value"))?
                    .split(',')
                    .map(PathBuf::from)
                    .collect()
            }
            "--out" => o.out = PathBuf::from(args.next().unwrap_or_default()),
            "--radii" => {
                o.radii = args
                    .next()
                    .unwrap_or_default()
                    .split(',')
                    .map(|s| {
                        s.parse()
                            .map_err(|_| anyhow!("--radii: `{s}` is not a number"))
                    })
                    .collect::<Result<_>>()?
            }
            "--probe-speed-m-s" => o.speed_m_s = num(&a, args.next())?,
            "--young-pa" => o.young_pa = num(&a, args.next())?,
            "--threads" => o.threads = num(&a, args.next())? as usize,
            "--depth-probe-radii" => o.depth_probe_radii = num(&a, args.next())?,
            "--width-probe-radii" => o.width_probe_radii = num(&a, args.next())?,
            "--anchor-radii" => o.anchor_radii = num(&a, args.next())?,
            "--snowpen" => o.snowpen = PathBuf::from(args.next().unwrap_or_default()),
            "--full-from" => o.full_from = Some(PathBuf::from(args.next().unwrap_or_default())),
            "--variants" => {
                let v = args
                    .next()
                    .ok_or_else(|| anyhow!("--variants needs a value"))?;
                o.variants = v
                    .split(',')
                    .map(|item| {
                        let (name, keys) = item.split_once(':').ok_or_else(|| {
                            anyhow!("--variants: `{item}` is not NAME:KEY=VALUE[&KEY=VALUE…]")
                        })?;
                        if name.is_empty() || name.contains('/') {
                            bail!("--variants: `{name}` is not a valid variant name");
                        }
                        let mut lines = String::new();
                        for kv in keys.split('&').filter(|kv| !kv.is_empty()) {
                            let (k, val) = kv
                                .split_once('=')
                                .ok_or_else(|| anyhow!("--variants: `{kv}` is not KEY=VALUE"))?;
                            lines += &format!("{} = {}\n", k.trim(), val.trim());
                        }
                        Ok((name.to_string(), lines))
                    })
                    .collect::<Result<_>>()?;
            }
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            other => bail!("unknown argument `{other}`\n{USAGE}"),
        }
    }
    if o.scenes.is_empty() || o.out.as_os_str().is_empty() {
        bail!("--scenes and --out are required\n{USAGE}");
    }
    Ok(o)
}

/// One run's measurements.
struct Run {
    scene: String,
    /// None: the full model; Some(f): zone radius f × probe radius.
    zone_radius_factor: Option<f64>,
    /// Zone variant name ("" for the full model).
    variant: String,
    spheres: u64,
    steps: u64,
    loop_s: f64,
    cpu_s: f64,
    sphere_update_fraction: f64,
    sleep_events: u64,
    wake_events: u64,
    mean_n: f64,
    std_n: f64,
    correlation_length_mm: f64,
    broken_bonds: u64,
    /// Binned probe force from first contact on [N].
    force_n: Vec<f64>,
}

fn cpu_seconds(time_v: &str) -> f64 {
    let secs = |key: &str| {
        time_v
            .lines()
            .find_map(|l| l.trim().strip_prefix(key))
            .and_then(|v| v.trim().parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    secs("User time (seconds):") + secs("System time (seconds):")
}

fn run_one(o: &Opts, scene: &Path, zone: Option<(f64, &(String, String))>) -> Result<Run> {
    let meta: Value = serde_json::from_str(
        &std::fs::read_to_string(scene.join("scene.json"))
            .with_context(|| format!("cannot read {}/scene.json", scene.display()))?,
    )?;
    let field = |k: &str| {
        meta[k]
            .as_f64()
            .ok_or_else(|| anyhow!("{}/scene.json: no number `{k}`", scene.display()))
    };
    let lo = meta["box_lo_m"]
        .as_array()
        .ok_or_else(|| anyhow!("no box_lo_m"))?;
    let hi = meta["box_hi_m"]
        .as_array()
        .ok_or_else(|| anyhow!("no box_hi_m"))?;
    let width = (0..2)
        .map(|a| hi[a].as_f64().unwrap_or(0.0) - lo[a].as_f64().unwrap_or(0.0))
        .fold(f64::INFINITY, f64::min);
    let probe_r = width / o.width_probe_radii;
    let anchor = o.anchor_radii * field("mean_sphere_radius_m")?;
    let name = scene
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tag = match zone {
        None => format!("{name}-full"),
        Some((f, (v, _))) if v == "default" => format!("{name}-zone{f}"),
        Some((f, (v, _))) => format!("{name}-zone{f}-{v}"),
    };
    let wd = o.out.join(format!("wd-{name}"));
    // A fresh dem stage for every run (the import stays cached).
    let _ = std::fs::remove_dir_all(wd.join("stages/dem"));
    let out = o.out.join(format!("out-{tag}"));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&o.out)?;
    let cfg = o.out.join(format!("{tag}.toml"));
    let zone_lines = match zone {
        None => "active_zone = false\n".to_string(),
        Some((f, (_, lines))) => {
            format!("active_zone = true\nactive_zone_radius_factor = {f:?}\n{lines}")
        }
    };
    std::fs::write(
        &cfg,
        format!(
            "[dem]\nyoung_modulus_pa = {:?}\nprobe_speed_m_per_s = {:?}\nprobe_radius_m = {probe_r:?}\ntarget_depth_m = {:?}\nanchor_bottom_layer_m = {anchor:?}\nanchor_side_layer_m = {anchor:?}\nsnapshot_count = 0\ncheckpoint_interval_s = 0.0\n{zone_lines}",
            o.young_pa,
            o.speed_m_s,
            o.depth_probe_radii * probe_r
        ),
    )?;
    let res = Command::new("/usr/bin/time")
        .arg("-v")
        .arg(&o.snowpen)
        .arg("--quiet")
        .arg("--workdir")
        .arg(&wd)
        .arg("penetrate")
        .arg("--spheres")
        .arg(scene.join("spheres.csv"))
        .arg("--bonds")
        .arg(scene.join("bonds.csv"))
        .arg("--bond-tolerance-m")
        .arg(format!("{:?}", field("bond_tolerance_m")?))
        .arg("--out")
        .arg(&out)
        .arg("--config")
        .arg(&cfg)
        .env("RAYON_NUM_THREADS", o.threads.to_string())
        .output()
        .with_context(|| format!("cannot run {}", o.snowpen.display()))?;
    let stderr = String::from_utf8_lossy(&res.stderr);
    if !res.status.success() {
        bail!("snowpen penetrate failed ({}):\n{stderr}", res.status);
    }
    let sum: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("penetration_summary.json"))
            .with_context(|| format!("cannot read {}/penetration_summary.json", out.display()))?,
    )?;
    // The loop's wall time and the DEM's CPU time are in the dem stage's manifest (the
    // summary leaves run times out); the stage directory holds this run's entry only.
    let dem_dir = wd.join("stages/dem");
    let keys: Vec<PathBuf> = std::fs::read_dir(&dem_dir)
        .with_context(|| format!("cannot list {}", dem_dir.display()))?
        .flatten()
        .filter(|e| !e.file_name().to_string_lossy().starts_with('.'))
        .map(|e| e.path())
        .collect();
    let [key] = keys.as_slice() else {
        bail!(
            "{}: expected one dem entry, found {keys:?}",
            dem_dir.display()
        );
    };
    let manifest: Value = serde_json::from_str(
        &std::fs::read_to_string(key.join("manifest.json"))
            .with_context(|| format!("cannot read {}/manifest.json", key.display()))?,
    )?;
    let loop_s = manifest["info"]["steps_wall_time_s"]
        .as_f64()
        .ok_or_else(|| anyhow!("{}: no info.steps_wall_time_s", key.display()))?;
    let dem_cpu_s = manifest["cpu_time_s"].as_f64();
    let z = &sum["active_zone"];
    read_run(
        &out,
        name,
        zone,
        sum["spheres"].as_u64().unwrap_or(0),
        sum["settle_steps"].as_u64().unwrap_or(0) + sum["push_steps"].as_u64().unwrap_or(0),
        loop_s,
        // The DEM stage's own CPU time where the manifest has it, else the process's (which
        // includes the import on a scene's first run).
        dem_cpu_s.unwrap_or_else(|| cpu_seconds(&stderr)),
        [
            z["sphere_update_fraction"].as_f64().unwrap_or(1.0),
            z["sleep_events"].as_u64().unwrap_or(0) as f64,
            z["wake_events"].as_u64().unwrap_or(0) as f64,
        ],
        sum["broken_bonds"].as_u64().unwrap_or(0),
    )
}

/// A run's figures from its output directory `out` (the force curve) and the counts given.
#[allow(clippy::too_many_arguments)]
fn read_run(
    out: &Path,
    name: String,
    zone: Option<(f64, &(String, String))>,
    spheres: u64,
    steps: u64,
    loop_s: f64,
    cpu_s: f64,
    zone_counts: [f64; 3],
    broken_bonds: u64,
) -> Result<Run> {
    let tag = out.display();
    let prof = snowpen_smp::Profile::from_csv(&out.join("probe_force_binned.csv"))?;
    let start = prof
        .force_n
        .iter()
        .position(|&f| f != 0.0)
        .ok_or_else(|| anyhow!("{tag}: the probe never touched the sample"))?;
    let f = &prof.force_n[start..];
    let st = snowpen_smp::signal::force_stats(f).ok_or_else(|| anyhow!("{tag}: no force"))?;
    let spacing = if prof.distance_mm.len() > 1 {
        prof.distance_mm[1] - prof.distance_mm[0]
    } else {
        f64::NAN
    };
    Ok(Run {
        scene: name,
        zone_radius_factor: zone.map(|z| z.0),
        variant: zone.map(|z| z.1 .0.clone()).unwrap_or_default(),
        spheres,
        steps,
        loop_s,
        cpu_s,
        sphere_update_fraction: zone_counts[0],
        sleep_events: zone_counts[1] as u64,
        wake_events: zone_counts[2] as u64,
        mean_n: st.mean_n,
        std_n: st.std_n,
        correlation_length_mm: snowpen_smp::signal::correlation_length_mm(f, spacing)
            .unwrap_or(f64::NAN),
        broken_bonds,
        force_n: f.to_vec(),
    })
}

/// The full model's run of `scene`: from `--full-from` if given, else run now (and record its
/// counts in `full-SCENE.json` of `--out` for a later `--full-from`).
fn full_run(o: &Opts, scene: &Path) -> Result<Run> {
    let name = scene
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    if let Some(dir) = &o.full_from {
        let path = dir.join(format!("full-{name}.json"));
        let v: Value = serde_json::from_str(
            &std::fs::read_to_string(&path)
                .with_context(|| format!("cannot read {}", path.display()))?,
        )?;
        let num = |k: &str| {
            v[k].as_f64()
                .ok_or_else(|| anyhow!("{}: no number `{k}`", path.display()))
        };
        return read_run(
            &dir.join(format!("out-{name}-full")),
            name,
            None,
            num("spheres")? as u64,
            num("steps")? as u64,
            num("loop_wall_s")?,
            num("cpu_s")?,
            [1.0, 0.0, 0.0],
            num("broken_bonds")? as u64,
        );
    }
    let r = run_one(o, scene, None)?;
    std::fs::write(
        o.out.join(format!("full-{name}.json")),
        serde_json::to_string_pretty(&serde_json::json!({
            "spheres": r.spheres,
            "steps": r.steps,
            "loop_wall_s": r.loop_s,
            "cpu_s": r.cpu_s,
            "broken_bonds": r.broken_bonds,
        }))?,
    )?;
    Ok(r)
}

/// Pearson correlation of two curves over their common length.
fn curve_correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    if n < 2 {
        return f64::NAN;
    }
    let (a, b) = (&a[..n], &b[..n]);
    let (ma, mb) = (
        a.iter().sum::<f64>() / n as f64,
        b.iter().sum::<f64>() / n as f64,
    );
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma) * (x - ma)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb) * (y - mb)).sum();
    cov / (va * vb).sqrt()
}

fn main() -> Result<()> {
    let o = parse()?;
    if !o.snowpen.exists() {
        bail!(
            "{} not found: build it with `cargo build --release -p snowpen`, or pass --snowpen",
            o.snowpen.display()
        );
    }
    std::fs::create_dir_all(&o.out)?;
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let mut csv = String::from("scene,variant,zone_radius_probe_radii,spheres,steps,loop_wall_s,cpu_s,sphere_update_fraction,sleep_events,wake_events,mean_force_n,std_force_n,correlation_length_mm,broken_bonds,speedup_wall,speedup_cpu,mean_error,std_error,correlation_length_error,curve_correlation\n");
    let mut rows: Vec<(f64, String, [f64; 7])> = Vec::new();
    for scene in &o.scenes {
        eprintln!("{}: full model …", scene.display());
        let full = full_run(&o, scene)?;
        let mut line = |r: &Run, e: [f64; 6]| {
            let _ = writeln!(
                csv,
                "{},{},{},{},{},{:.3},{:.3},{:.4},{},{},{:.6e},{:.6e},{:.5},{},{:.3},{:.3},{:.5},{:.5},{:.5},{:.4}",
                r.scene,
                r.variant,
                r.zone_radius_factor.map(|f| f.to_string()).unwrap_or_else(|| "full".into()),
                r.spheres,
                r.steps,
                r.loop_s,
                r.cpu_s,
                r.sphere_update_fraction,
                r.sleep_events,
                r.wake_events,
                r.mean_n,
                r.std_n,
                r.correlation_length_mm,
                r.broken_bonds,
                e[0],
                e[1],
                e[2],
                e[3],
                e[4],
                e[5]
            );
        };
        line(&full, [1.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        for (f, var) in o
            .radii
            .iter()
            .flat_map(|&f| o.variants.iter().map(move |v| (f, v)))
        {
            eprintln!(
                "{}: zone radius {f} probe radii, variant {} …",
                scene.display(),
                var.0
            );
            let z = run_one(&o, scene, Some((f, var)))?;
            let e = [
                full.loop_s / z.loop_s,
                full.cpu_s / z.cpu_s,
                z.mean_n / full.mean_n - 1.0,
                z.std_n / full.std_n - 1.0,
                z.correlation_length_mm / full.correlation_length_mm - 1.0,
                curve_correlation(&z.force_n, &full.force_n),
            ];
            eprintln!(
                "  speed-up {:.2}× wall, {:.2}× CPU, sphere updates {:.3} of full, mean {:+.2} %, std {:+.2} %, corr. length {:+.2} %",
                e[0],
                e[1],
                z.sphere_update_fraction,
                100.0 * e[2],
                100.0 * e[3],
                100.0 * e[4]
            );
            line(&z, e);
            rows.push((
                f,
                var.0.clone(),
                [
                    e[0],
                    e[1],
                    1.0 / z.sphere_update_fraction,
                    e[2],
                    e[3],
                    e[4],
                    e[5],
                ],
            ));
        }
    }
    std::fs::write(o.out.join("zone_runs.csv"), &csv)?;
    // Over the seeds: mean ± sample std of each figure, per zone radius.
    let mut md = format!(
        "Load at the start: {load}\n| zone radius / probe radius | variant | seeds | loop wall speed-up | CPU speed-up | fewer sphere updates | mean-force error | std error | correlation-length error | lowest curve correlation |\n|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for (f, var) in o
        .radii
        .iter()
        .flat_map(|&f| o.variants.iter().map(move |v| (f, &v.0)))
    {
        let sel: Vec<&[f64; 7]> = rows
            .iter()
            .filter(|r| r.0 == f && &r.1 == var)
            .map(|r| &r.2)
            .collect();
        let n = sel.len() as f64;
        let stat = |k: usize, pct: bool| {
            let m = sel.iter().map(|r| r[k]).sum::<f64>() / n;
            let s = if n > 1.0 {
                (sel.iter().map(|r| (r[k] - m) * (r[k] - m)).sum::<f64>() / (n - 1.0)).sqrt()
            } else {
                f64::NAN
            };
            if pct {
                format!("{:+.2} ± {:.2} %", 100.0 * m, 100.0 * s)
            } else {
                format!("{m:.2} ± {s:.2}×")
            }
        };
        let _ = writeln!(
            md,
            "| {f} | {var} | {} | {} | {} | {} | {} | {} | {} | {:.3} |",
            sel.len(),
            stat(0, false),
            stat(1, false),
            stat(2, false),
            stat(3, true),
            stat(4, true),
            stat(5, true),
            sel.iter().map(|r| r[6]).fold(f64::INFINITY, f64::min)
        );
    }
    std::fs::write(o.out.join("zone_table.md"), &md)?;
    print!("{md}");
    Ok(())
}
