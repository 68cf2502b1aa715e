//! Packing benchmark: accuracy and cost over a (D, R_min) grid on synthetic RG, DF and FC.
//!
//! ```text
//! cargo run --release -p snowpen-packing --example bench_packing            # full grid, 128³
//! cargo run --release -p snowpen-packing --example bench_packing -- --size 256 --preset rg \
//!     --d 0.7 --rmin 2 --threads 2                                         # runtime at 256³
//! ```
//! Options: `--size N` (cube edge, voxels), `--preset rg|df|fc|all`, `--d a,b,..`,
//! `--rmin a,b,..`, `--threads N`, `--rule coverage,sweep,nested` (list), `--margin VOX` (medial margin),
//! `--supersampling S` (metrics grid), `--out DIR` (CSV + SVG figure).
//! Prints a Markdown table (machine, command, date first).

use snowpen_core::NoProgress;
use snowpen_packing::rigid::grain_props_from_labels;
use snowpen_packing::{run, DeletionRule, PackingInput, PackingParams};
use snowpen_synth::{generate_microstructure, Preset, SynthParams};
use std::fmt::Write as _;
use std::time::Instant;

struct Row {
    preset: &'static str,
    rule: &'static str,
    d: f64,
    r_min: f64,
    spheres_per_grain: f64,
    smallest_vox: f64,
    smallest_um: f64,
    volume_error: f64,
    symdiff_error: f64,
    surface_error: f64,
    coverage: f64,
    lost: usize,
    lost_by_thinning: usize,
    bond_spheres: usize,
    bonds: usize,
    runtime_s: f64,
    cpu_s: f64,
}

/// CPU time (user + system) of this process so far [s], from /proc/self/stat (Linux).
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // Fields 14 and 15 of stat (utime, stime) are at 11 and 12 after the command name.
    (tick(11) + tick(12)) / 100.0
}

fn list(s: &str) -> Vec<f64> {
    s.split(',')
        .map(|x| x.trim().parse().expect("number list"))
        .collect()
}

fn sh(cmd: &str, args: &[&str]) -> String {
    std::process::Command::new(cmd)
        .args(args)
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let get = |k: &str| {
        args.iter()
            .position(|a| a == k)
            .map(|i| args[i + 1].clone())
    };
    let size: usize = get("--size").map(|s| s.parse().unwrap()).unwrap_or(128);
    let presets: Vec<Preset> = match get("--preset").as_deref().unwrap_or("all") {
        "rg" => vec![Preset::Rg],
        "df" => vec![Preset::Df],
        "fc" => vec![Preset::Fc],
        _ => vec![Preset::Rg, Preset::Df, Preset::Fc],
    };
    let ds = list(&get("--d").unwrap_or("0,0.3,0.5,0.7,0.8,0.9".into()));
    let rmins = list(&get("--rmin").unwrap_or("1,2,4,8".into()));
    let threads: usize = get("--threads").map(|s| s.parse().unwrap()).unwrap_or(2);
    let rules: Vec<(DeletionRule, &'static str)> = get("--rule")
        .unwrap_or("coverage".into())
        .split(',')
        .map(|r| match r {
            "sweep" => (DeletionRule::RadiusSweep, "sweep"),
            "nested" => (DeletionRule::Nested, "nested"),
            _ => (DeletionRule::Coverage, "coverage"),
        })
        .collect();
    let out_dir = get("--out");
    let margin: Option<f64> = get("--margin").map(|s| s.parse().unwrap());
    let supersampling: u32 = get("--supersampling")
        .map(|s| s.parse().unwrap())
        .unwrap_or(1);
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .expect("rayon pool");

    let model = sh(
        "sh",
        &["-c", "grep -m1 'model name' /proc/cpuinfo | cut -d: -f2"],
    );
    println!(
        "machine: {} ({} rayon threads of {} cores)",
        model.trim(),
        threads,
        sh("nproc", &[])
    );
    println!("command: {}", args[1..].join(" ").trim());
    println!("date: {}", sh("date", &["-u", "+%Y-%m-%d %H:%M UTC"]));
    println!(
        "rules: {:?}; sample: snowpen-synth preset defaults, {size}³ voxels of 10 µm, seed 1; other parameters at their defaults\n",
        rules.iter().map(|r| r.1).collect::<Vec<_>>()
    );

    let mut rows = Vec::new();
    for preset in presets {
        let mut sp = SynthParams::preset(preset);
        sp.shape_zyx_vox = [size; 3];
        let t = Instant::now();
        let micro = generate_microstructure(&sp.check().expect("synth params"), &NoProgress)
            .expect("synth");
        let grains = grain_props_from_labels(&micro.labels).expect("isotropic");
        println!(
            "{}: {} grains, {} true bonds (synth {:.1} s)",
            preset.name(),
            grains.len(),
            micro.bonds.len(),
            t.elapsed().as_secs_f64()
        );
        let input = PackingInput {
            labels: &micro.labels,
            grains: &grains,
            bonds: &micro.bonds,
        };
        for &(rule, rule_name) in &rules {
            for &r_min in &rmins {
                for &d in &ds {
                    let params = PackingParams {
                        deletion_rate: d,
                        r_min_vox: r_min,
                        rule,
                        metrics_supersampling: supersampling,
                        medial_margin_vox: margin
                            .unwrap_or(PackingParams::default().medial_margin_vox),
                        ..PackingParams::default()
                    };
                    let c0 = cpu_s();
                    let out =
                        run(&input, &params.check().expect("params"), &NoProgress).expect("run");
                    let cpu = cpu_s() - c0;
                    let r = &out.report;
                    eprintln!(
                    "{} D={d} R_min={r_min}: {:.2} s wall, {cpu:.2} s CPU (medial+thinning {:.2}, bonds {:.2}, metrics {:.2} s wall)",
                    preset.name(),
                    r.runtime_s,
                    r.timings_s.medial_and_thinning,
                    r.timings_s.bonds,
                    r.timings_s.metrics
                );
                    rows.push(Row {
                        preset: preset.name(),
                        rule: rule_name,
                        d,
                        r_min,
                        spheres_per_grain: r.spheres_per_grain_mean,
                        smallest_vox: r.smallest_radius_vox,
                        smallest_um: r.smallest_radius_um,
                        volume_error: r.volume_error.unwrap_or(f64::NAN),
                        symdiff_error: r.symmetric_difference_error.unwrap_or(f64::NAN),
                        surface_error: r.surface_error.unwrap_or(f64::NAN),
                        coverage: r.bond_coverage,
                        lost: r.lost_bonds.len(),
                        lost_by_thinning: r.lost_bonds_by_thinning.len(),
                        bond_spheres: r.bond_spheres_added,
                        bonds: r.bond_count,
                        runtime_s: r.runtime_s,
                        cpu_s: cpu,
                    });
                }
            }
        }
    }
    println!();
    println!("| preset | rule | D | R_min [vox] | spheres/grain | smallest r [vox] (µm) | volume err | sym-diff err | surface err | bond coverage (lost) | lost by thinning (spheres re-inserted) | wall [s] | CPU [s] |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut csv = String::from("preset,rule,d,r_min_vox,spheres_per_grain,smallest_radius_vox,volume_error,symdiff_error,surface_error,bond_coverage,lost_bonds,lost_by_thinning,bond_spheres_added,runtime_s,cpu_s\n");
    for r in &rows {
        println!(
            "| {} | {} | {} | {} | {:.1} | {:.2} ({:.1}) | {:.2} % | {:.2} % | {:.2} % | {:.2} % ({}/{}) | {} ({}) | {:.2} | {:.2} |",
            r.preset, r.rule, r.d, r.r_min, r.spheres_per_grain, r.smallest_vox, r.smallest_um,
            100.0 * r.volume_error, 100.0 * r.symdiff_error, 100.0 * r.surface_error,
            100.0 * r.coverage, r.lost, r.bonds, r.lost_by_thinning, r.bond_spheres, r.runtime_s, r.cpu_s
        );
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.preset,
            r.d,
            r.r_min,
            r.spheres_per_grain,
            r.smallest_vox,
            r.volume_error,
            r.symdiff_error,
            r.surface_error,
            r.coverage,
            r.lost,
            r.lost_by_thinning,
            r.bond_spheres,
            r.runtime_s
        );
    }
    if let Some(dir) = out_dir {
        std::fs::create_dir_all(&dir).expect("out dir");
        std::fs::write(format!("{dir}/packing_bench.csv"), csv).expect("csv");
        std::fs::write(format!("{dir}/packing_error_vs_spheres.svg"), svg(&rows)).expect("svg");
        println!("\nwrote {dir}/packing_bench.csv and {dir}/packing_error_vs_spheres.svg");
    }
}

/// Volume error [%] against spheres per grain (log x), one colour per preset, one marker per
/// R_min; the reference study's choice (D = 0.8, R_min = 8) ringed in black.
fn svg(rows: &[Row]) -> String {
    let (w, h, ml, mr, mt, mb) = (760.0, 480.0, 70.0, 170.0, 30.0, 55.0);
    let pw = w - ml - mr;
    let ph = h - mt - mb;
    let xmin = rows
        .iter()
        .map(|r| r.spheres_per_grain)
        .fold(f64::INFINITY, f64::min)
        .max(0.5);
    let xmax = rows.iter().map(|r| r.spheres_per_grain).fold(0.0, f64::max);
    let (lx0, lx1) = (xmin.log10().floor(), xmax.log10().ceil());
    let ymax = (rows
        .iter()
        .map(|r| 100.0 * r.volume_error)
        .fold(0.0, f64::max)
        / 5.0)
        .ceil()
        * 5.0;
    let sx = |x: f64| ml + (x.log10() - lx0) / (lx1 - lx0) * pw;
    let sy = |y: f64| mt + ph - y / ymax * ph;
    let mut s = format!("<svg xmlns='http://www.w3.org/2000/svg' width='{w}' height='{h}' font-family='sans-serif' font-size='12'>\n<rect width='100%' height='100%' fill='white'/>\n");
    let _ = writeln!(
        s,
        "<rect x='{ml}' y='{mt}' width='{pw}' height='{ph}' fill='none' stroke='black'/>"
    );
    let mut e = lx0;
    while e <= lx1 {
        let x = sx(10f64.powf(e));
        let _ = writeln!(s, "<line x1='{x}' y1='{mt}' x2='{x}' y2='{}' stroke='#ddd'/><text x='{x}' y='{}' text-anchor='middle'>{}</text>", mt + ph, mt + ph + 16.0, 10f64.powf(e));
        e += 1.0;
    }
    let mut y = 0.0;
    while y <= ymax + 1e-9 {
        let py = sy(y);
        let _ = writeln!(s, "<line x1='{ml}' y1='{py}' x2='{}' y2='{py}' stroke='#ddd'/><text x='{}' y='{}' text-anchor='end'>{y}</text>", ml + pw, ml - 6.0, py + 4.0);
        y += 5.0;
    }
    let _ = writeln!(s, "<line x1='{ml}' y1='{0}' x2='{1}' y2='{0}' stroke='red' stroke-dasharray='4,3'/><text x='{2}' y='{3}' fill='red'>5 % goal</text>", sy(5.0), ml + pw, ml + 4.0, sy(5.0) - 4.0);
    let _ = writeln!(
        s,
        "<text x='{}' y='{}' text-anchor='middle'>spheres per grain (log scale)</text>",
        ml + pw / 2.0,
        h - 12.0
    );
    let _ = writeln!(s, "<text transform='translate(18,{}) rotate(-90)' text-anchor='middle'>volume error [%]</text>", mt + ph / 2.0);
    let colour = |p: &str| match p {
        "RG" => "#1f77b4",
        "DF" => "#d62728",
        _ => "#2ca02c",
    };
    for r in rows {
        let (x, y) = (
            sx(r.spheres_per_grain.max(xmin)),
            sy(100.0 * r.volume_error),
        );
        let c = colour(r.preset);
        let sz = 2.0 + r.r_min.log2() * 1.2;
        if r.rule == "coverage" {
            let _ = writeln!(s, "<circle cx='{x:.1}' cy='{y:.1}' r='{sz:.1}' fill='{c}' fill-opacity='0.7'><title>{} {} D={} Rmin={}</title></circle>", r.preset, r.rule, r.d, r.r_min);
        } else {
            let _ = writeln!(s, "<rect x='{:.1}' y='{:.1}' width='{:.1}' height='{:.1}' fill='none' stroke='{c}' stroke-width='1.2'><title>{} {} D={} Rmin={}</title></rect>", x - sz, y - sz, 2.0 * sz, 2.0 * sz, r.preset, r.rule, r.d, r.r_min);
        }
        if r.rule == "coverage" && (r.d - 0.75).abs() < 1e-9 && (r.r_min - 1.0).abs() < 1e-9 {
            let _ = writeln!(s, "<circle cx='{x:.1}' cy='{y:.1}' r='{:.1}' fill='none' stroke='orange' stroke-width='2'/>", sz + 4.0);
        }
        if r.rule == "sweep" && (r.d - 0.8).abs() < 1e-9 && (r.r_min - 8.0).abs() < 1e-9 {
            let _ = writeln!(s, "<circle cx='{x:.1}' cy='{y:.1}' r='{:.1}' fill='none' stroke='black' stroke-width='1.5'/>", sz + 4.0);
        }
    }
    let mut ly = mt + 10.0;
    for p in ["RG", "DF", "FC"] {
        if rows.iter().any(|r| r.preset == p) {
            let _ = writeln!(
                s,
                "<circle cx='{}' cy='{ly}' r='5' fill='{}'/><text x='{}' y='{}'>{p}</text>",
                w - mr + 20.0,
                colour(p),
                w - mr + 32.0,
                ly + 4.0
            );
            ly += 18.0;
        }
    }
    let _ = writeln!(
        s,
        "<text x='{}' y='{}'>marker size: R_min 1, 2, 4, 8</text>",
        w - mr + 14.0,
        ly + 8.0
    );
    let _ = writeln!(s, "<circle cx='{}' cy='{}' r='9' fill='none' stroke='black' stroke-width='1.5'/><text x='{}' y='{}'>sweep 0.8, 8 (ref.)</text>", w - mr + 20.0, ly + 30.0, w - mr + 32.0, ly + 34.0);
    let _ = writeln!(s, "<circle cx='{}' cy='{}' r='9' fill='none' stroke='orange' stroke-width='2'/><text x='{}' y='{}'>default 0.75, 1</text>", w - mr + 20.0, ly + 96.0, w - mr + 32.0, ly + 100.0);
    s.push_str("</svg>\n");
    s
}
