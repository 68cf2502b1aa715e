//! Benchmark of the `segment` stage on synthetic snow with ground truth (`snowpen-synth`).
//!
//! ```text
//! cargo run --release -p snowpen-segment --example bench_segment -- accuracy [--size 256] [--snr 2,4,8] [--presets rg,df,fc]
//! cargo run --release -p snowpen-segment --example bench_segment -- beta [--size 128] [--snr 4] [--svg docs/img/segment_beta.svg]
//! cargo run --release -p snowpen-segment --example bench_segment -- scale --size 512 [--save-raw grey.u16]
//! ```
//! `accuracy`: energy method and Otsu baseline on RG, DF, FC × SNR: misclassified-voxel
//! fraction, density and SSA errors, ice components. `beta`: effective-resolution sweep (and an
//! SVG plot). `scale`: runtime and peak memory (VmHWM) of one size; volumes above 256³ are a 2×2×2
//! mirror tiling of a 256³ sample (a 512³ synthetic sample takes long to generate).

use std::time::Instant;

use ndarray::{s, Array3};
use snowpen_core::{NoProgress, Volume};
use snowpen_segment::eval::{compare, Accuracy};
use snowpen_segment::{otsu_baseline, run, OtsuParams, SegmentParams};
use snowpen_synth::Preset;

mod common;
use common::{accuracy_cells, arg, cpu_seconds, params_from, preset_named, sample};

/// Parameters with the `--set key=value;…` overrides.
fn params_with(args: &[String]) -> SegmentParams {
    params_from(&arg(args, "--set").unwrap_or_default())
}

fn list_f64(s: &str) -> Vec<f64> {
    s.split(',').map(|x| x.parse().expect("number")).collect()
}

fn vm_hwm_mib() -> f64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse::<f64>().ok())
        .map(|kib| kib / 1024.0)
        .unwrap_or(f64::NAN)
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

fn header(cmd: &str) {
    let host = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_default();
    let date = std::process::Command::new("date")
        .args(["-u", "+%Y-%m-%d %H:%M UTC"])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    println!(
        "machine: {host}, {} rayon threads; date: {date}; load average at start: {}\ncommand: {cmd}\n",
        rayon::current_num_threads(),
        load_average()
    );
}

fn row(name: &str, p: &str, snr: f64, a: &Accuracy, secs: f64) {
    println!(
        "| {p} | {snr} | {name} | {} | {secs:.1} |",
        accuracy_cells(a)
    );
}

/// Otsu baseline, given a bubble threshold midway between the bubble and ice means of the
/// grey-level model of the σ = 0.7-smoothed image (no deconvolution: the same rule as the
/// first version of this benchmark, so the baseline does not change with the energy method's
/// data term), so that it is not penalised for lacking a bubble class.
fn baseline_params(grey: &Volume<u16>) -> OtsuParams {
    use snowpen_segment::{ClassRole, PsfSetting};
    let p = SegmentParams {
        psf: PsfSetting::Off,
        data_smoothing_sigma_vox: Some(0.7),
        curvature_correction: false,
        ..SegmentParams::default()
    };
    let m = snowpen_segment::data_term(grey, &p.check().unwrap(), &NoProgress)
        .expect("grey model")
        .model;
    let bubble_threshold = match (m.class(ClassRole::AirBubble), m.class(ClassRole::Ice)) {
        (Some(b), Some(i)) => Some(0.5 * (b.mean + i.mean)),
        _ => None,
    };
    OtsuParams {
        bubble_threshold,
        ..OtsuParams::default()
    }
}

fn accuracy(args: &[String]) {
    let n: usize = arg(args, "--size")
        .map(|s| s.parse().unwrap())
        .unwrap_or(256);
    let snrs = arg(args, "--snr")
        .map(|s| list_f64(&s))
        .unwrap_or(vec![2.0, 4.0, 8.0]);
    let presets = arg(args, "--presets").unwrap_or("rg,df,fc".into());
    let r_min: Option<f64> = arg(args, "--r-min-vox").map(|s| s.parse().unwrap());
    println!("| preset | SNR | method | misclassified ice/non-ice % | misclassified phase % | density error % | SSA error % | ice components seg / true | bubble recall | CPU s |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for p in presets.split(',') {
        for &snr in &snrs {
            let smp = sample(preset_named(p), n, Some(snr), 1);
            let vox = smp.ct.grey.voxel_size_m[0];
            let mut params = params_with(args);
            if let Some(r) = r_min {
                params.min_feature_radius_um = Some(r * vox * 1e6);
            }
            if let Some(g) = arg(args, "--pv-gap") {
                params.partial_volume_gap_vox = g.parse().unwrap();
            }
            if let Some(sd) = arg(args, "--data-sigma") {
                params.data_smoothing_sigma_vox = Some(sd.parse().unwrap());
            }
            let valid = params.check().unwrap();
            let t = cpu_seconds();
            let out = run(&smp.ct.grey, &valid, &NoProgress).expect("segment");
            let secs = cpu_seconds() - t;
            let acc = compare(out.phases.data.view(), smp.ct.phases.data.view(), vox);
            row("energy", p, snr, &acc, secs);
            let bp = baseline_params(&smp.ct.grey);
            let t = cpu_seconds();
            let base = otsu_baseline(&smp.ct.grey, &bp).expect("otsu");
            let secs = cpu_seconds() - t;
            let acc = compare(base.phases.data.view(), smp.ct.phases.data.view(), vox);
            row("otsu", p, snr, &acc, secs);
            eprintln!(
                "{p} snr {snr}: {} ; psf σ estimated {:.3} voxel (fit RMS {:.0}), SNR estimated {:.2}, data smoothing σ {:.2} voxel; beta {:.3}, iterations {}, blocks {}, gap {:.2e}",
                out.summary.grey_model.decision,
                out.summary.psf.estimated_sigma_vox.unwrap_or(f64::NAN),
                out.summary.psf.fit_rms_residual.unwrap_or(f64::NAN),
                out.summary.psf.estimated_snr.unwrap_or(f64::NAN),
                out.summary.psf.data_smoothing_sigma_vox,
                out.summary.beta_nats_per_voxel_area,
                out.summary.solver.max_iterations_used,
                out.summary.solver.blocks,
                out.summary.solver.max_gap_per_voxel
            );
        }
    }
}

fn beta_sweep(args: &[String]) {
    let n: usize = arg(args, "--size")
        .map(|s| s.parse().unwrap())
        .unwrap_or(128);
    let snr: f64 = arg(args, "--snr")
        .map(|s| s.parse().unwrap())
        .unwrap_or(4.0);
    let presets = arg(args, "--presets").unwrap_or("rg,df,fc".into());
    let radii = [0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0];
    println!("| preset | r_min (voxels) | misclassified ice % | density error % | SSA error % | components seg / true |");
    println!("|---|---|---|---|---|---|");
    let mut curves: Vec<(String, Vec<(f64, Accuracy)>)> = Vec::new();
    for p in presets.split(',') {
        let smp = sample(preset_named(p), n, Some(snr), 1);
        let vox = smp.ct.grey.voxel_size_m[0];
        let mut curve = Vec::new();
        for &r in &radii {
            let params = SegmentParams {
                min_feature_radius_um: Some(r * vox * 1e6),
                ..params_with(args)
            };
            let out = run(&smp.ct.grey, &params.check().unwrap(), &NoProgress).unwrap();
            let a = compare(out.phases.data.view(), smp.ct.phases.data.view(), vox);
            println!(
                "| {p} | {r} | {:.3} | {:+.2} | {:+.2} | {} / {} |",
                100.0 * a.misclassified_ice_fraction,
                100.0 * a.density_rel_error,
                100.0 * a.ssa_rel_error,
                a.ice_components,
                a.ice_components_true
            );
            curve.push((r, a));
        }
        curves.push((p.to_string(), curve));
    }
    if let Some(path) = arg(args, "--svg") {
        std::fs::write(&path, svg_plot(&curves, snr, n)).expect("write svg");
        eprintln!("wrote {path}");
    }
}

/// Hand-written SVG: misclassification and |SSA error| vs effective resolution.
fn svg_plot(curves: &[(String, Vec<(f64, Accuracy)>)], snr: f64, n: usize) -> String {
    let (w, h) = (760.0, 330.0);
    let panels = [
        ("misclassified ice/non-ice voxels (%)", 0),
        ("SSA error (%)", 1),
    ];
    let colors = ["#1f77b4", "#d62728", "#2ca02c"];
    let mut out = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{}\" y=\"18\" text-anchor=\"middle\" font-size=\"14\">Effective resolution sweep ({n}³ synthetic, SNR {snr})</text>\n",
        w / 2.0
    );
    let x_max = 4.0;
    for (pi, (title, which)) in panels.iter().enumerate() {
        let (x0, y0, pw, ph) = (60.0 + pi as f64 * 370.0, 40.0, 290.0, 240.0);
        let vals: Vec<f64> = curves
            .iter()
            .flat_map(|(_, c)| {
                c.iter().map(|(_, a)| {
                    if *which == 0 {
                        100.0 * a.misclassified_ice_fraction
                    } else {
                        100.0 * a.ssa_rel_error
                    }
                })
            })
            .collect();
        let y_min = vals.iter().cloned().fold(0.0, f64::min);
        let y_max = vals.iter().cloned().fold(0.0, f64::max) * 1.1 + 1e-9;
        let sx = |x: f64| x0 + x / x_max * pw;
        let sy = |y: f64| y0 + ph - (y - y_min) / (y_max - y_min) * ph;
        out += &format!("<rect x=\"{x0}\" y=\"{y0}\" width=\"{pw}\" height=\"{ph}\" fill=\"none\" stroke=\"black\"/>\n");
        out += &format!(
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{title}</text>\n",
            x0 + pw / 2.0,
            y0 - 6.0
        );
        out += &format!(
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">r_min (voxels)</text>\n",
            x0 + pw / 2.0,
            y0 + ph + 32.0
        );
        for t in 0..=4 {
            let x = t as f64;
            out += &format!(
                "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{t}</text>\n",
                sx(x),
                y0 + ph + 15.0
            );
        }
        for t in 0..=4 {
            let y = y_min + (y_max - y_min) * t as f64 / 4.0;
            out += &format!(
                "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{y:.1}</text>\n<line x1=\"{x0}\" x2=\"{}\" y1=\"{}\" y2=\"{}\" stroke=\"#ddd\"/>\n",
                x0 - 4.0, sy(y) + 4.0, x0 + pw, sy(y), sy(y)
            );
        }
        if y_min < 0.0 {
            out += &format!(
                "<line x1=\"{x0}\" x2=\"{}\" y1=\"{}\" y2=\"{}\" stroke=\"#888\"/>\n",
                x0 + pw,
                sy(0.0),
                sy(0.0)
            );
        }
        for (ci, (name, c)) in curves.iter().enumerate() {
            let pts: Vec<String> = c
                .iter()
                .map(|(r, a)| {
                    let v = if *which == 0 {
                        100.0 * a.misclassified_ice_fraction
                    } else {
                        100.0 * a.ssa_rel_error
                    };
                    format!("{:.1},{:.1}", sx(*r), sy(v))
                })
                .collect();
            let col = colors[ci % colors.len()];
            out += &format!(
                "<polyline points=\"{}\" fill=\"none\" stroke=\"{col}\" stroke-width=\"2\"/>\n",
                pts.join(" ")
            );
            if pi == 0 {
                out += &format!(
                    "<text x=\"{}\" y=\"{}\" fill=\"{col}\">{}</text>\n",
                    x0 + pw - 40.0,
                    y0 + 16.0 + 14.0 * ci as f64,
                    name.to_uppercase()
                );
            }
        }
    }
    out += "</svg>\n";
    out
}

/// Mirror-tiles a volume 2× along each axis (no seams in the grey field).
fn mirror_tile(v: &Volume<u16>) -> Volume<u16> {
    let (nz, ny, nx) = v.data.dim();
    let data = Array3::from_shape_fn((2 * nz, 2 * ny, 2 * nx), |(k, j, i)| {
        let m = |a: usize, n: usize| if a < n { a } else { 2 * n - 1 - a };
        v.data[[m(k, nz), m(j, ny), m(i, nx)]]
    });
    Volume::new(data, v.voxel_size_m[0]).unwrap()
}

/// Progress sink that records the wall time at which each stage begins (stderr at the end).
struct StageClock {
    start: Instant,
    marks: std::sync::Mutex<Vec<(String, f64, f64)>>,
}

impl snowpen_core::Progress for StageClock {
    fn begin(&self, stage: &str, _total: u64) {
        let t = self.start.elapsed().as_secs_f64();
        self.marks
            .lock()
            .unwrap()
            .push((stage.to_string(), t, cpu_seconds()));
    }
    fn advance(&self, _n: u64) {}
}

impl StageClock {
    fn report(&self, end: f64) -> String {
        let m = self.marks.lock().unwrap();
        let end_cpu = cpu_seconds();
        let mut out = Vec::new();
        for (i, (name, t, c)) in m.iter().enumerate() {
            let next = m.get(i + 1).map(|x| x.1).unwrap_or(end);
            let next_c = m.get(i + 1).map(|x| x.2).unwrap_or(end_cpu);
            out.push(format!(
                "{name}: {:.1} s wall, {:.1} s CPU",
                next - t,
                next_c - c
            ));
        }
        out.join("; ")
    }
}

fn scale(args: &[String]) {
    let n: usize = arg(args, "--size")
        .map(|s| s.parse().unwrap())
        .unwrap_or(256);
    // A small synthetic sample, mirror-tiled up to the size, keeps the generator's own memory
    // out of the peak.
    let base = n.min(128);
    let smp = sample(Preset::Rg, base, Some(4.0), 1);
    let mut grey = smp.ct.grey.clone();
    drop(smp);
    while grey.shape()[0] < n {
        grey = mirror_tile(&grey);
    }
    let grey = if grey.shape()[0] > n {
        let c = grey.data.slice(s![..n, ..n, ..n]).to_owned();
        Volume::new(c, grey.voxel_size_m[0]).unwrap()
    } else {
        grey
    };
    // `--save-raw PATH`: the input as raw little-endian u16 (z, y, x), so that another caller
    // (the Python package) can be timed on the same volume.
    if let Some(path) = arg(args, "--save-raw") {
        let bytes: Vec<u8> = grey.data.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(&path, bytes).expect("write --save-raw");
        eprintln!(
            "saved {n}³ u16 input to {path} (voxel {} m)",
            grey.voxel_size_m[0]
        );
    }
    let before = vm_hwm_mib();
    let (t, c) = (Instant::now(), cpu_seconds());
    let clock = StageClock {
        start: t,
        marks: Default::default(),
    };
    let out = run(&grey, &params_with(args).check().unwrap(), &clock).unwrap();
    let (secs, cpu) = (t.elapsed().as_secs_f64(), cpu_seconds() - c);
    eprintln!("segment run: {secs:.3} s wall, {cpu:.3} s CPU");
    eprintln!("stage wall times: {}", clock.report(secs));
    eprintln!(
        "psf: {:?}; solver: {:?}",
        out.summary.psf, out.summary.solver
    );
    let after = vm_hwm_mib();
    let (t, c) = (Instant::now(), cpu_seconds());
    let _ = otsu_baseline(&grey, &OtsuParams::default()).unwrap();
    let (otsu_secs, otsu_cpu) = (t.elapsed().as_secs_f64(), cpu_seconds() - c);
    println!("| size | energy method wall s | energy CPU s | Otsu wall s | Otsu CPU s | VmHWM after segment MiB | VmHWM before MiB | input u16 MiB | blocks | max iterations | load avg after |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    println!(
        "| {n}³ | {secs:.1} | {cpu:.1} | {otsu_secs:.1} | {otsu_cpu:.1} | {after:.0} | {before:.0} | {:.0} | {} | {} | {} |",
        (n * n * n * 2) as f64 / 1048576.0,
        out.summary.solver.blocks,
        out.summary.solver.max_iterations_used,
        load_average()
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let cmd = format!(
        "cargo run --release -p snowpen-segment --example bench_segment -- {}",
        args[1..].join(" ")
    );
    header(&cmd);
    match args.get(1).map(String::as_str) {
        Some("accuracy") => accuracy(&args),
        Some("beta") => beta_sweep(&args),
        Some("scale") => scale(&args),
        _ => eprintln!(
            "usage: bench_segment accuracy|beta|scale [--size N] [--snr a,b] [--presets rg,df,fc]"
        ),
    }
}
