//! Diagnostic used to choose the defaults: constriction ratios of true bonds and of plain
//! watershed boundaries (true vs false) on a synthetic sample.
//! `cargo run --release -p snowpen-lab --example diag_grains -- SIZE PRESET H`
use std::collections::HashMap;

use snowpen_core::NoProgress;
use snowpen_grains::{measure_bonds, run, BondAreaEstimator, Border, GrainsParams};
use snowpen_synth::{generate_microstructure, Preset, SynthParams};

fn q(mut v: Vec<f64>) -> String {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return "-".into();
    }
    let at = |f: f64| v[((v.len() - 1) as f64 * f) as usize];
    format!(
        "n={} q10 {:.2} q25 {:.2} q50 {:.2} q75 {:.2} q90 {:.2}",
        v.len(),
        at(0.1),
        at(0.25),
        at(0.5),
        at(0.75),
        at(0.9)
    )
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let n: usize = a.first().map(|s| s.parse().unwrap()).unwrap_or(128);
    let preset = match a.get(1).map(String::as_str).unwrap_or("RG") {
        "DF" => Preset::Df,
        "FC" => Preset::Fc,
        _ => Preset::Rg,
    };
    let h: f64 = a.get(2).map(|s| s.parse().unwrap()).unwrap_or(1.0);
    let mut p = SynthParams::preset(preset);
    p.shape_zyx_vox = [n, n, n];
    let micro = generate_microstructure(&p.check().unwrap(), &NoProgress).unwrap();
    let plain = GrainsParams {
        max_constriction_ratio: 2.0,
        h_maxima_vox: h,
        ..Default::default()
    };
    let ws = run(&micro.ice, &plain.check().unwrap(), &NoProgress).unwrap();
    // Peak radius per truth grain and per region (global EDT max), from measure on labels.
    let vox = micro.labels.voxel_size_m[0];
    let truth_r: HashMap<u32, f64> = {
        // R per true grain: max over its voxels of the ice distance map (as the stage does).
        let d = snowpen_core::voxel::edt(
            micro.ice.data.mapv(|c| c == 1).view(),
            [1.0; 3],
            snowpen_core::voxel::Outside::Foreground,
        );
        let mut m: HashMap<u32, f64> = HashMap::new();
        for (l, dv) in micro.labels.data.iter().zip(d.iter()) {
            if *l > 0 {
                let e = m.entry(*l).or_insert(0.0);
                *e = e.max(*dv as f64);
            }
        }
        m
    };
    let tb = measure_bonds(&micro.labels, BondAreaEstimator::CroftonRim, Border::Ice);
    let ratios: Vec<f64> = tb
        .iter()
        .map(|b| b.neck_radius_m / vox / truth_r[&b.a].min(truth_r[&b.b]))
        .collect();
    println!("{n}³ {:?} h={h}: true bonds ratio {}", preset, q(ratios));
    let areas: Vec<f64> = tb.iter().map(|b| b.area_m2 / vox / vox).collect();
    println!("true bond area [vox²] {}", q(areas));
    // Map regions to truth grain by max overlap.
    let mut ov: HashMap<(u32, u32), u64> = HashMap::new();
    for (t, r) in micro.labels.data.iter().zip(ws.labels.data.iter()) {
        if *r > 0 {
            *ov.entry((*r, *t)).or_default() += 1;
        }
    }
    let mut best: HashMap<u32, (u64, u32)> = HashMap::new();
    for (&(r, t), &c) in &ov {
        let e = best.entry(r).or_insert((0, 0));
        if c > e.0 {
            *e = (c, t);
        }
    }
    let rr: HashMap<u32, f64> = ws
        .grains
        .iter()
        .map(|g| (g.id, g.max_inscribed_radius_m / vox))
        .collect();
    let (mut same, mut diff) = (vec![], vec![]);
    let (mut same_a, mut diff_a) = (vec![], vec![]);
    let (mut same_m, mut diff_m) = (vec![], vec![]);
    for b in &ws.bonds {
        let m = rr[&b.a].min(rr[&b.b]);
        let r = b.neck_radius_m / vox / m;
        let ra = (b.area_m2 / vox / vox / std::f64::consts::PI).sqrt() / m;
        let mx = r.max(ra.min(1.5));
        if best[&b.a].1 == best[&b.b].1 {
            same.push(r);
            same_a.push(ra);
            same_m.push(mx)
        } else {
            diff.push(r);
            diff_a.push(ra);
            diff_m.push(mx)
        }
    }
    println!("false boundaries area-radius ratio {}", q(same_a));
    println!("true boundaries area-radius ratio {}", q(diff_a));
    println!("false boundaries max(ratio, area ratio) {}", q(same_m));
    println!("true boundaries max(ratio, area ratio) {}", q(diff_m));
    println!(
        "watershed: {} regions vs {} true grains",
        ws.summary.grains,
        micro.grains.len()
    );
    println!("false boundaries (same true grain) ratio {}", q(same));
    println!("true boundaries ratio {}", q(diff));
    let tr: Vec<f64> = truth_r.values().copied().collect();
    println!("true grain R [vox] {}", q(tr));
}
