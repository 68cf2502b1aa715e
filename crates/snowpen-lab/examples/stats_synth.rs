//! Measured statistics of the generator against the requested values, over several seeds.
//!
//! `cargo run --release -p snowpen-lab --example stats_synth [-- SIZE SEEDS]` (default 128 6).
use snowpen_core::NoProgress;
use snowpen_synth::{generate, Preset, SampleStats, SynthParams};

fn mean_sd(v: &[f64]) -> (f64, f64) {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len().max(2) - 1) as f64;
    (m, var.sqrt())
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|s| s.parse().ok())
        .collect();
    let n = args.first().copied().unwrap_or(128);
    let seeds = args.get(1).copied().unwrap_or(6) as u64;
    println!("command: cargo run --release -p snowpen-lab --example stats_synth -- {n} {seeds}");
    println!("(mean ± standard deviation over seeds 1..={seeds}, {n}³, preset defaults)\n");
    println!("| preset | density req → got (kg/m³) | mean radius req → got (µm) | radius cv req → got | grains | interior grains | bonds | coordination | median neck radius / grain radius | median bond area (µm²) | bubbles / pores |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for preset in Preset::ALL {
        let mut rows: Vec<[f64; 10]> = Vec::new();
        let p0 = SynthParams::preset(preset);
        for seed in 1..=seeds {
            let mut p = p0.clone();
            p.shape_zyx_vox = [n; 3];
            p.seed = seed;
            let s = generate(&p.check().expect("valid"), &NoProgress).expect("generation");
            let st = SampleStats::measure(&s.micro);
            rows.push([
                st.density_kg_m3,
                st.mean_equivalent_radius_um,
                st.equivalent_radius_cv,
                st.grain_count as f64,
                st.interior_grain_count as f64,
                st.bond_count as f64,
                st.mean_coordination,
                st.median_neck_to_grain_radius,
                st.median_bond_area_um2,
                s.ct.report.bubble_pore_fraction,
            ]);
        }
        let col = |c: usize| mean_sd(&rows.iter().map(|r| r[c]).collect::<Vec<_>>());
        let f = |c: usize, d: usize| {
            let (m, s) = col(c);
            format!("{m:.d$} ± {s:.d$}")
        };
        println!(
            "| {} | {:.0} → {} | {:.0} → {} | {:.2} → {} | {} | {} | {} | {} | {} | {} | {} |",
            preset.name(),
            p0.density_kg_m3,
            f(0, 1),
            p0.mean_grain_radius_um,
            f(1, 1),
            p0.grain_radius_cv,
            f(2, 3),
            f(3, 0),
            f(4, 0),
            f(5, 0),
            f(6, 2),
            f(7, 2),
            f(8, 0),
            f(9, 4),
        );
    }
}
