//! Benchmark of the `grains` stage: accuracy on synthetic snow (RG, DF, FC) against ground truth,
//! two baselines, runtime and peak memory; writes a slice picture.
//!
//! `cargo run --release -p snowpen-grains --example bench_grains -- [--size 256] [--seed 1]
//!  [--presets RG,DF,FC] [--timing 256,512] [--png docs/img/grains_rg_slice.png]
//!  [--save-raw DIR] [--h H] [--ct C] [--round-ct C_R --round-area K --round-volume M]`
//!
//! `--save-raw DIR` keeps each timing input as `DIR/phases_<n>.u8` (raw u8 phase codes, C order)
//! for `crates/snowpen-py/bench_grains.py`; `--child FILE N VOXEL_M` times the stage on such a
//! file alone (prints wall [s], CPU [s], VmHWM [KiB]).
//!
//! Prints Markdown tables (machine, command, date first).

use std::time::Instant;

use ndarray::{s, Array3};
use snowpen_core::voxel::{label_components, Connectivity};
use snowpen_core::{NoProgress, Volume};
use snowpen_grains::eval::{score, BondArea, Scores};
use snowpen_grains::{measure_bonds, run, BondAreaEstimator, Border, GrainsOutput, GrainsParams};
use snowpen_synth::{generate_microstructure, Preset, SynthParams};

/// `--round-ct C`, `--round-area K` and `--round-volume M`: the round-neck rule's c_r, k and m.
fn round_neck_args(get: &dyn Fn(&str) -> Option<String>, p: &mut GrainsParams) {
    if let Some(c) = get("--round-ct") {
        p.round_neck_max_constriction_ratio = c.parse().expect("--round-ct X");
    }
    if let Some(k) = get("--round-area") {
        p.round_neck_max_area_ratio = k.parse().expect("--round-area X");
    }
    if let Some(m) = get("--round-volume") {
        p.round_neck_max_volume_ratio = m.parse().expect("--round-volume X");
    }
}

fn status_kb(field: &str) -> f64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines()
        .find(|l| l.starts_with(field))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0)
}

/// User + system CPU time of this process [s] (from /proc/self/stat, 100 ticks/s).
fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

/// Progress observer that prints the wall time of each phase to stderr.
struct PhaseTimer {
    start: Instant,
    last: std::sync::Mutex<(Instant, String)>,
}

impl PhaseTimer {
    fn new() -> Self {
        let now = Instant::now();
        Self {
            start: now,
            last: std::sync::Mutex::new((now, String::new())),
        }
    }
}

impl snowpen_core::Progress for PhaseTimer {
    fn begin(&self, stage: &str, _total: u64) {
        let mut l = self.last.lock().unwrap();
        if !l.1.is_empty() {
            eprintln!("  {:<40} {:6.2} s", l.1, l.0.elapsed().as_secs_f64());
        }
        *l = (Instant::now(), stage.to_string());
    }
    fn advance(&self, _n: u64) {}
}

impl Drop for PhaseTimer {
    fn drop(&mut self) {
        let l = self.last.lock().unwrap();
        eprintln!(
            "  {:<40} {:6.2} s (total {:.2} s)",
            l.1,
            l.0.elapsed().as_secs_f64(),
            self.start.elapsed().as_secs_f64()
        );
    }
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .unwrap_or_default()
        .lines()
        .find(|l| l.starts_with("model name"))
        .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        .unwrap_or_default();
    let mem_gb = status_meminfo() / 1024 / 1024;
    format!(
        "{cpu}, {} threads (rayon), {mem_gb} GB RAM",
        rayon::current_num_threads()
    )
}

fn status_meminfo() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .unwrap_or_default()
        .lines()
        .find(|l| l.starts_with("MemTotal"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

fn areas(bonds: &[snowpen_core::Bond]) -> Vec<BondArea> {
    bonds
        .iter()
        .map(|b| BondArea {
            a: b.a,
            b: b.b,
            area_m2: b.area_m2,
        })
        .collect()
}

fn row(name: &str, method: &str, s: &Scores, s_same: Option<&Scores>) -> String {
    let same = s_same
        .map(|x| format!("{:.1} %", 100.0 * x.median_area_error))
        .unwrap_or_else(|| "–".into());
    format!(
        "| {name} | {method} | {:.3} | {} / {} ({:+.1} %) | {:.3} | {:.3} | {} | {:.1} % ({:+.1} %) | {same} |",
        s.ari,
        s.predicted_grains,
        s.true_grains,
        100.0 * s.grain_count_error,
        s.bond_recall,
        s.bond_precision,
        s.predicted_bonds,
        100.0 * s.median_area_error,
        100.0 * s.median_signed_area_error,
    )
}

fn synth(preset: Preset, n: usize, seed: u64) -> snowpen_synth::Microstructure {
    let mut p = SynthParams::preset(preset);
    p.shape_zyx_vox = [n, n, n];
    p.seed = seed;
    generate_microstructure(&p.check().expect("synth params"), &NoProgress).expect("synth")
}

fn hue_rgb(label: u32) -> [u8; 3] {
    let mut h = label.wrapping_mul(2654435761);
    h ^= h >> 15;
    let f = |s: u32| 70 + ((h >> s) & 0xff) as u8 % 170;
    [f(0), f(8), f(16)]
}

/// PNG of slice z = k: truth (left) and result (right); pore black, grain boundaries dark,
/// bond centroids within ±2 voxels of the slice marked by white crosses; each result grain in
/// the colour of its best-overlapping true grain.
fn write_png(path: &str, truth: &Volume<u32>, out: &GrainsOutput, k: usize) {
    let (_, ny, nx) = truth.data.dim();
    let scale = 2usize;
    let (w, h) = (2 * nx * scale + 8, ny * scale);
    let mut img = vec![40u8; w * h * 3];
    let put = |img: &mut Vec<u8>, x: usize, y: usize, c: [u8; 3]| {
        if x < w && y < h {
            let o = (y * w + x) * 3;
            img[o..o + 3].copy_from_slice(&c);
        }
    };
    // A predicted grain takes the colour of the true grain it overlaps most, so that correct
    // grains look the same in both panels.
    let mut overlap: std::collections::HashMap<(u32, u32), u64> = Default::default();
    for (t, p) in truth.data.iter().zip(out.labels.data.iter()) {
        if *t > 0 && *p > 0 {
            *overlap.entry((*p, *t)).or_default() += 1;
        }
    }
    let mut best: std::collections::HashMap<u32, (u64, u32)> = Default::default();
    for (&(p, t), &n) in &overlap {
        let e = best.entry(p).or_insert((0, u32::MAX));
        if n > e.0 || (n == e.0 && t < e.1) {
            *e = (n, t);
        }
    }
    for (panel, lab) in [(0usize, &truth.data), (1, &out.labels.data)] {
        let sl = lab.slice(s![k, .., ..]);
        let x0 = panel * (nx * scale + 8);
        for j in 0..ny {
            for i in 0..nx {
                let l = sl[[j, i]];
                let colour_id = if panel == 0 {
                    l
                } else {
                    best.get(&l).map_or(l, |b| b.1)
                };
                let mut c = if l == 0 {
                    [0, 0, 0]
                } else {
                    hue_rgb(colour_id)
                };
                let edge = l != 0
                    && [(0isize, 1isize), (1, 0), (0, -1), (-1, 0)]
                        .iter()
                        .any(|(dj, di)| {
                            let (jj, ii) = (j as isize + dj, i as isize + di);
                            jj >= 0
                                && ii >= 0
                                && (jj as usize) < ny
                                && (ii as usize) < nx
                                && sl[[jj as usize, ii as usize]] != 0
                                && sl[[jj as usize, ii as usize]] != l
                        });
                if edge {
                    c = c.map(|v| v / 3);
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        put(&mut img, x0 + i * scale + dx, (ny - 1 - j) * scale + dy, c);
                    }
                }
            }
        }
    }
    // Bond markers on the result panel.
    let vox = out.labels.voxel_size_m[0];
    let x0 = nx * scale + 8;
    for b in &out.bonds {
        let z = b.centroid_m[2] / vox - 0.5;
        if (z - k as f64).abs() > 2.0 {
            continue;
        }
        let (x, y) = (b.centroid_m[0] / vox - 0.5, b.centroid_m[1] / vox - 0.5);
        let px = x0 as isize + (x * scale as f64) as isize;
        let py = ((ny as f64 - 1.0 - y) * scale as f64) as isize;
        for d in -4isize..=4 {
            for (xx, yy) in [(px + d, py), (px, py + d)] {
                if xx >= 0 && yy >= 0 {
                    put(&mut img, xx as usize, yy as usize, [255, 255, 255]);
                }
            }
        }
    }
    let file = std::fs::File::create(path).expect("create png");
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()
        .expect("png header")
        .write_image_data(&img)
        .expect("png data");
}

/// Mirror-tiles a cube 2×2×2 (reflected copies, so the structure stays continuous).
fn mirror_tile(v: &Volume<u8>) -> Volume<u8> {
    let (nz, ny, nx) = v.data.dim();
    let data = Array3::from_shape_fn((2 * nz, 2 * ny, 2 * nx), |(k, j, i)| {
        let r = |a: usize, n: usize| if a < n { a } else { 2 * n - 1 - a };
        v.data[[r(k, nz), r(j, ny), r(i, nx)]]
    });
    Volume::with_geometry(data, v.voxel_size_m, v.origin_m).expect("geometry")
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let get = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let size: usize = get("--size")
        .map(|s| s.parse().expect("--size N"))
        .unwrap_or(256);
    let seed: u64 = get("--seed")
        .map(|s| s.parse().expect("--seed N"))
        .unwrap_or(1);
    let presets: Vec<Preset> = get("--presets")
        .unwrap_or_else(|| "RG,DF,FC".into())
        .split(',')
        .filter(|s| !s.is_empty())
        .map(|s| match s {
            "RG" => Preset::Rg,
            "DF" => Preset::Df,
            "FC" => Preset::Fc,
            other => panic!("unknown preset {other}"),
        })
        .collect();
    let timing: Vec<usize> = get("--timing")
        .unwrap_or_default()
        .split(',')
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().expect("--timing sizes"))
        .collect();
    let png_path = get("--png");
    if let Some(path) = get("--child") {
        let i = args.iter().position(|a| a == "--child").expect("flag");
        let n: usize = args[i + 2].parse().expect("size");
        let voxel: f64 = args[i + 3].parse().expect("voxel");
        let bytes = std::fs::read(&path).expect("read input");
        let ice = Volume::new(
            Array3::from_shape_vec((n, n, n), bytes).expect("shape"),
            voxel,
        )
        .expect("volume");
        let mut p = GrainsParams::default();
        p.h_maxima_vox = get("--h")
            .map(|v| v.parse().expect("h"))
            .unwrap_or(p.h_maxima_vox);
        p.max_constriction_ratio = get("--ct")
            .map(|v| v.parse().expect("ct"))
            .unwrap_or(p.max_constriction_ratio);
        round_neck_args(&get, &mut p);
        let cpu0 = cpu_seconds();
        let t = Instant::now();
        let out = run(&ice, &p.check().expect("params"), &PhaseTimer::new()).expect("grains");
        let secs = t.elapsed().as_secs_f64();
        let cpu = cpu_seconds() - cpu0;
        eprintln!(
            "{n}³: {} grains, {} bonds, {} watershed regions",
            out.summary.grains, out.summary.bonds, out.summary.watershed_regions
        );
        println!("{secs} {cpu} {}", status_kb("VmHWM"));
        return;
    }

    println!("## grains benchmark\n");
    println!("- machine: {}", machine());
    println!(
        "- command: `cargo run --release -p snowpen-grains --example bench_grains -- {}`",
        args.join(" ")
    );
    println!(
        "- date: {}",
        std::process::Command::new("date")
            .arg("-u")
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_default()
    );
    println!(
        "- synthetic samples: snowpen-synth presets at {size}³, seed {seed}, default parameters\n"
    );
    let mut params = GrainsParams::default();
    if let Some(h) = get("--h") {
        params.h_maxima_vox = h.parse().expect("--h X");
    }
    if let Some(c) = get("--ct") {
        params.max_constriction_ratio = c.parse().expect("--ct X");
    }
    round_neck_args(&get, &mut params);
    if let Some(a) = get("--area") {
        params.bond_area = match a.as_str() {
            "crofton" => BondAreaEstimator::Crofton,
            "crofton_rim" => BondAreaEstimator::CroftonRim,
            "face_vector" => BondAreaEstimator::FaceVector,
            other => panic!("--area crofton|crofton_rim|face_vector, got {other}"),
        };
    }
    println!("- grains parameters: {params:?}\n");
    if !presets.is_empty() {
        println!("| sample | method | ARI | grains (pred / true) | bond recall | bond precision | bonds | median area error vs synth truth (signed) | same estimator on truth labels |");
        println!("|---|---|---|---|---|---|---|---|---|");
    }

    let valid = params.check().expect("defaults");
    let mut timings: Vec<(&str, usize, f64, f64, f64, f64)> = Vec::new();
    for &preset in &presets {
        let t0 = Instant::now();
        let micro = synth(preset, size, seed);
        let synth_s = t0.elapsed().as_secs_f64();
        let truth_bonds = areas(&micro.bonds);
        let truth_same = areas(&measure_bonds(&micro.labels, params.bond_area, Border::Ice));
        let t = Instant::now();
        let out = run(&micro.ice, &valid, &NoProgress).expect("grains");
        eprintln!(
            "{}: synth {synth_s:.1} s, grains {:.2} s",
            preset.name(),
            t.elapsed().as_secs_f64()
        );
        let pred = areas(&out.bonds);
        let s = score(
            micro.labels.data.view(),
            &truth_bonds,
            out.labels.data.view(),
            &pred,
        );
        let s_same = score(
            micro.labels.data.view(),
            &truth_same,
            out.labels.data.view(),
            &pred,
        );
        println!(
            "{}",
            row(preset.name(), "neck merging (default)", &s, Some(&s_same))
        );
        // Baseline 1: plain watershed (merging disabled).
        let plain = GrainsParams {
            max_constriction_ratio: 2.0,
            ..params.clone()
        };
        let out_ws = run(&micro.ice, &plain.check().unwrap(), &NoProgress).expect("watershed");
        let pw = areas(&out_ws.bonds);
        let s1 = score(
            micro.labels.data.view(),
            &truth_bonds,
            out_ws.labels.data.view(),
            &pw,
        );
        let s1b = score(
            micro.labels.data.view(),
            &truth_same,
            out_ws.labels.data.view(),
            &pw,
        );
        println!("{}", row(preset.name(), "plain watershed", &s1, Some(&s1b)));
        // Baseline 2: 26-connected components (no bonds by construction).
        let mask = micro.ice.data.mapv(|c| c == 1);
        let (cc, _) = label_components(mask.view(), Connectivity::TwentySix);
        let s2 = score(micro.labels.data.view(), &truth_bonds, cc.view(), &[]);
        println!("{}", row(preset.name(), "connected components", &s2, None));
        if preset == Preset::Rg {
            if let Some(path) = &png_path {
                write_png(path, &micro.labels, &out, size / 2);
            }
        }
    }
    for &n in &timing {
        // Big inputs: RG at n/2 mirror-tiled 2×2×2 when n > 256 (generating n³ is slow). Each
        // size runs in a child process so that its VmHWM is the stage's own peak (plus the input).
        let base = if n > 256 { n / 2 } else { n };
        let micro = synth(Preset::Rg, base, seed);
        let ice = if n > 256 {
            mirror_tile(&micro.ice)
        } else {
            micro.ice
        };
        drop(micro.labels);
        let keep = get("--save-raw").map(std::path::PathBuf::from);
        let path = match &keep {
            Some(dir) => dir.join(format!("phases_{n}.u8")),
            None => std::env::temp_dir().join(format!("snowpen_grains_bench_{n}.raw")),
        };
        std::fs::write(&path, ice.data.as_slice().expect("contiguous")).expect("write input");
        let voxel = ice.voxel_size_m[0];
        drop(ice);
        let mut cmd = std::process::Command::new(std::env::current_exe().expect("exe"));
        cmd.args([
            "--child",
            path.to_str().expect("utf-8 path"),
            &n.to_string(),
            &voxel.to_string(),
        ]);
        cmd.args([
            "--h",
            &params.h_maxima_vox.to_string(),
            "--ct",
            &params.max_constriction_ratio.to_string(),
            "--round-ct",
            &params.round_neck_max_constriction_ratio.to_string(),
            "--round-area",
            &params.round_neck_max_area_ratio.to_string(),
            "--round-volume",
            &params.round_neck_max_volume_ratio.to_string(),
        ]);
        let out = cmd.output().expect("child run");
        if keep.is_none() {
            let _ = std::fs::remove_file(&path);
        }
        eprint!("{}", String::from_utf8_lossy(&out.stderr));
        let line = String::from_utf8_lossy(&out.stdout).trim().to_string();
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|x| x.parse().expect("child output"))
            .collect();
        timings.push(("RG (mirror-tiled)", n, v[0], v[1], v[2], 0.0));
    }
    println!("\n| sample | size | wall [s] | CPU (user+sys) [s] | peak RSS (VmHWM) [MiB] | VmHWM bytes/voxel |");
    println!("|---|---|---|---|---|---|");
    for (name, n, secs, cpu, hwm, _) in &timings {
        let per_voxel = *hwm * 1024.0 / (*n as f64).powi(3);
        println!(
            "| {name} | {n}³ | {secs:.2} | {cpu:.2} | {:.0} | {per_voxel:.2} |",
            *hwm / 1024.0
        );
    }
    println!(
        "\n(load average during the run: {})",
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .trim()
    );
}
