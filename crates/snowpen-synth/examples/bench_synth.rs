//! Benchmark of the synthetic generator: wall time per preset and size, with the measured
//! statistics next to the requested ones.
//!
//! `cargo run --release -p snowpen-synth --example bench_synth [-- SIZE…]` (default sizes 128 256).
use std::time::Instant;

use snowpen_core::NoProgress;
use snowpen_synth::{generate_microstructure, simulate_ct, Preset, SampleStats, SynthParams};

/// CPU time [s] of this process so far (user + system, from /proc; 0 if unavailable).
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the command name (which is in parentheses): utime is field 14, stime 15.
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn main() {
    let sizes: Vec<usize> = {
        let a: Vec<usize> = std::env::args()
            .skip(1)
            .filter_map(|s| s.parse().ok())
            .collect();
        if a.is_empty() {
            vec![128, 256]
        } else {
            a
        }
    };
    let threads = rayon::current_num_threads();
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    println!("machine: {cpu}, {threads} rayon threads");
    println!(
        "command: cargo run --release -p snowpen-synth --example bench_synth -- {}",
        sizes
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join(" ")
    );
    println!();
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "load average at start: {}",
        load.split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    );
    println!(
        "date: {}",
        std::process::Command::new("date")
            .arg("-u")
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_default()
    );
    println!();
    println!("| preset | size | grains (s) | CT (s) | total wall (s) | total CPU (s) | density req → got (kg/m³) | mean r req → got (µm) | grains | bonds | coord. | median neck/r |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for &n in &sizes {
        for preset in Preset::ALL {
            let mut p = SynthParams::preset(preset);
            p.shape_zyx_vox = [n; 3];
            let v = p.check().expect("valid parameters");
            let c0 = cpu_seconds();
            let t0 = Instant::now();
            let micro = generate_microstructure(&v, &NoProgress).expect("generation");
            let t1 = Instant::now();
            let ct = simulate_ct(&micro, &v).expect("ct");
            let t2 = Instant::now();
            let cpu = cpu_seconds() - c0;
            let s = SampleStats::measure(&micro);
            println!(
                "| {} | {n}³ | {:.2} | {:.2} | {:.2} | {:.2} | {:.0} → {:.1} | {:.0} → {:.1} (nominal {:.1}) | {} | {} | {:.2} | {:.2} |",
                preset.name(),
                (t1 - t0).as_secs_f64(),
                (t2 - t1).as_secs_f64(),
                (t2 - t0).as_secs_f64(),
                cpu,
                p.density_kg_m3,
                s.density_kg_m3,
                p.mean_grain_radius_um,
                s.mean_equivalent_radius_um,
                s.mean_nominal_radius_um,
                s.grain_count,
                s.bond_count,
                s.mean_coordination,
                s.median_neck_to_grain_radius,
            );
            eprintln!(
                "{:?} bubbles {:.4} {:?}",
                micro.report, ct.report.bubble_pore_fraction, s
            );
        }
    }
}
