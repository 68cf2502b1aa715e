//! Shape statistics of the shallow watershed boundaries (dynamic ≤ h) that h-maxima would
//! remove, split into true ones (the two regions belong to different true grains) and false ones,
//! on the PoreSpy samples (exact ice and CT) and on our synthetic RG/DF/FC (issue 21).
//!
//! `cargo run --release -p snowpen-lab --example diag_grains_bounds -- DIR [--size 128] [--h 0.4]`
//!
//! The over-segmentation is the watershed with h = 0 (every regional maximum) and merging off;
//! per boundary: dynamic = min(R_a, R_b) − r_n [voxels], constriction ratio r_n / min(R),
//! area ratio area / (π r_n²), volume ratio max over both regions of voxels / ((4/3) π R³),
//! radius ratio min(R) / max(R), and both regions' voxels.
use ndarray::{Array3, Zip};
use snowpen_core::{NoProgress, Volume};
use snowpen_grains::{run, GrainsParams};
use snowpen_segment::SegmentParams;
use snowpen_synth::ct::{place_bubbles, render_grey};
use snowpen_synth::{generate_microstructure, CtParams, Preset, SynthParams};
use std::collections::HashMap;
use std::path::PathBuf;

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn read_raw<T: Copy>(
    path: &std::path::Path,
    shape: [usize; 3],
    conv: impl Fn(&[u8]) -> T,
) -> Volume<T> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let w = bytes.len() / (shape[0] * shape[1] * shape[2]);
    let data: Vec<T> = bytes.chunks_exact(w).map(conv).collect();
    let arr = Array3::from_shape_vec((shape[0], shape[1], shape[2]), data).expect("size");
    Volume::new(arr, 10e-6).expect("volume")
}

fn q(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)]
}

fn report(name: &str, phases: &Volume<u8>, truth: &Volume<u32>, h: f64) {
    let p = GrainsParams {
        h_maxima_vox: 0.0,
        max_constriction_ratio: 2.0,
        ..GrainsParams::default()
    }
    .check()
    .expect("params");
    let o = run(phases, &p, &NoProgress).expect("grains");
    let vox = phases.voxel_size_m[0];
    // Majority true label of each region.
    let mut votes: HashMap<(u32, u32), u64> = HashMap::new();
    Zip::from(&o.labels.data)
        .and(&truth.data)
        .for_each(|&l, &t| {
            if l > 0 {
                *votes.entry((l, t)).or_default() += 1;
            }
        });
    let mut major: HashMap<u32, (u32, u64)> = HashMap::new();
    for (&(l, t), &n) in &votes {
        let e = major.entry(l).or_insert((t, 0));
        if n > e.1 || (n == e.1 && t < e.0) {
            *e = (t, n);
        }
    }
    let feats = |b: &snowpen_core::Bond| {
        let ga = &o.grains[b.a as usize - 1];
        let gb = &o.grains[b.b as usize - 1];
        let (ra, rb) = (
            ga.max_inscribed_radius_m / vox,
            gb.max_inscribed_radius_m / vox,
        );
        let rn = b.neck_radius_m / vox;
        let rmin = ra.min(rb);
        let ball = |r: f64| 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        [
            rmin - rn,
            rn / rmin,
            b.area_m2 / (vox * vox) / (std::f64::consts::PI * rn * rn),
            (ga.voxel_count as f64 / ball(ra)).max(gb.voxel_count as f64 / ball(rb)),
            (ga.voxel_count as f64 / ball(ra)).min(gb.voxel_count as f64 / ball(rb)),
            rmin / ra.max(rb),
            (ga.voxel_count.min(gb.voxel_count)) as f64,
        ]
    };
    let names = [
        "dynamic",
        "ratio",
        "area ratio",
        "vol ratio max",
        "vol ratio min",
        "R ratio",
        "min voxels",
    ];
    for (kind, want_true) in [("true", true), ("false", false)] {
        let mut cols: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
        for b in &o.bonds {
            let is_true = major[&b.a].0 != major[&b.b].0;
            if is_true != want_true {
                continue;
            }
            let f = feats(b);
            if f[0] > h {
                continue;
            }
            for (c, v) in cols.iter_mut().zip(f) {
                c.push(v);
            }
        }
        let n = cols[0].len();
        let cells: Vec<String> = cols
            .iter_mut()
            .map(|c| format!("{:.2} / {:.2} / {:.2}", q(c, 0.1), q(c, 0.5), q(c, 0.9)))
            .collect();
        println!("| {name} | {kind} | {n} | {} |", cells.join(" | "));
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dir = PathBuf::from(args.first().expect("DIR"));
    let size: usize = arg(&args, "--size").map_or(128, |s| s.parse().expect("--size"));
    let h: f64 = arg(&args, "--h").map_or(0.4, |s| s.parse().expect("--h"));
    println!("| sample | boundaries | n (dynamic ≤ {h}) | dynamic | ratio | area ratio | vol ratio max | vol ratio min | R ratio | min voxels |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let shape = [96, 96, 96];
    let seg_params = SegmentParams::default().check().expect("defaults");
    for name in ["overlapping", "polydisperse"] {
        let ice = read_raw(&dir.join(format!("{name}.ice.u8")), shape, |b| b[0]);
        let truth = read_raw(&dir.join(format!("{name}.truth.u32")), shape, |b| {
            u32::from_le_bytes([b[0], b[1], b[2], b[3]])
        });
        report(&format!("{name} exact"), &ice, &truth, h);
        let ct = CtParams {
            snr: Some(4.0),
            ..CtParams::default()
        };
        let (phases, _) = place_bubbles(&ice, &ct, 1);
        let grey = render_grey(&phases, &ct, 1).expect("grey");
        let seg = snowpen_segment::run(&grey, &seg_params, &NoProgress).expect("segment");
        report(&format!("{name} CT SNR 4"), &seg.phases, &truth, h);
    }
    for preset in [Preset::Rg, Preset::Df, Preset::Fc] {
        let mut p = SynthParams::preset(preset);
        p.shape_zyx_vox = [size; 3];
        p.seed = 1;
        let m = generate_microstructure(&p.check().expect("synth"), &NoProgress).expect("synth");
        report(&format!("{} {size}³", preset.name()), &m.ice, &m.labels, h);
    }
}
