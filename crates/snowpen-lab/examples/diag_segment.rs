//! Diagnosis of the misclassified voxels on synthetic samples (where the errors are).
//!
//! ```text
//! cargo run --release -p snowpen-lab --example diag_segment -- [--size 128] [--snr 1000,4] [--presets rg,df,fc]
//! ```
//! For each sample and method, the misclassified ice/non-ice voxels (% of all voxels) split into
//! false negatives (true ice labelled non-ice) and false positives, and into disjoint categories,
//! taken in this order: `bubble` (within 3 voxels of a true bubble voxel), `thin` (the largest
//! distance to the other phase within the 5³ neighbourhood, in the voxel's true phase, is ≤ 2
//! voxels: thin ice necks/plates or thin pore channels), `boundary` (within 1.5 voxels of the
//! true interface), `interior` (the rest: noise specks). Methods: `midpoint` threshold of the
//! noise-free blurred image (the class midpoints; no bubble rules), the default pipeline, and
//! variants given with `--variants` (comma list of `key=value;key=value` sets of SegmentParams
//! JSON fields, e.g. `data_smoothing_sigma_vox=0`).

use ndarray::{Array3, Zip};
use snowpen_core::voxel::{edt, Outside};
use snowpen_core::{NoProgress, Volume};
use snowpen_segment::{run, SegmentParams};
use snowpen_synth::{generate, Preset, SynthParams};

use snowpen_lab::segment::{arg, params_from, sample};

struct Categories {
    near_bubble: Array3<bool>,
    thin: Array3<bool>,
    boundary: Array3<bool>,
}

fn local_max5(d: &Array3<f32>) -> Array3<f32> {
    let (nz, ny, nx) = d.dim();
    let mut out = d.clone();
    for axis in 0..3 {
        let src = out.clone();
        Zip::indexed(&mut out).par_for_each(|(k, j, i), o| {
            let mut m = 0.0f32;
            for t in -2isize..=2 {
                let (mut a, mut b, mut c) = (k as isize, j as isize, i as isize);
                match axis {
                    0 => a += t,
                    1 => b += t,
                    _ => c += t,
                }
                if a >= 0
                    && b >= 0
                    && c >= 0
                    && (a as usize) < nz
                    && (b as usize) < ny
                    && (c as usize) < nx
                {
                    m = m.max(src[[a as usize, b as usize, c as usize]]);
                }
            }
            *o = m;
        });
    }
    out
}

fn categories(truth: &Array3<u8>) -> Categories {
    let not_bubble = truth.mapv(|p| p != 2);
    let d_bubble = edt(not_bubble.view(), [1.0; 3], Outside::Foreground);
    let ice = truth.mapv(|p| p == 1);
    let pore = truth.mapv(|p| p != 1);
    let d_ice = edt(ice.view(), [1.0; 3], Outside::Foreground);
    let d_pore = edt(pore.view(), [1.0; 3], Outside::Foreground);
    // Distance to the other phase, in the voxel's own phase (ice: to pore; pore: to ice).
    let own = Zip::from(&d_ice)
        .and(&d_pore)
        .map_collect(|&a, &b| if a > 0.0 { a } else { b });
    let lm = Zip::from(&local_max5(&d_ice))
        .and(&local_max5(&d_pore))
        .and(&ice)
        .map_collect(|&a, &b, &is| if is { a } else { b });
    Categories {
        near_bubble: d_bubble.mapv(|d| d <= 3.0),
        thin: lm.mapv(|m| m <= 2.0),
        boundary: own.mapv(|d| d <= 1.5),
    }
}

fn report(label: &str, seg_ice: &Array3<bool>, truth: &Array3<u8>, c: &Categories) {
    let n = truth.len() as f64;
    let mut fneg = 0u64;
    let mut fpos = 0u64;
    let mut cat = [0u64; 4];
    let mut cat_fn = [0u64; 4];
    Zip::indexed(seg_ice).for_each(|idx, &s| {
        let t = truth[idx] == 1;
        if s == t {
            return;
        }
        if t {
            fneg += 1;
        } else {
            fpos += 1;
        }
        let k = if c.near_bubble[idx] {
            0
        } else if c.thin[idx] {
            1
        } else if c.boundary[idx] {
            2
        } else {
            3
        };
        cat[k] += 1;
        if t {
            cat_fn[k] += 1;
        }
    });
    let pc = |x: u64| 100.0 * x as f64 / n;
    println!(
        "| {label} | {:.3} | {:.3} | {:.3} | {:.3} ({:.3}) | {:.3} ({:.3}) | {:.3} ({:.3}) | {:.3} ({:.3}) |",
        pc(fneg + fpos),
        pc(fneg),
        pc(fpos),
        pc(cat[0]),
        pc(cat_fn[0]),
        pc(cat[1]),
        pc(cat_fn[1]),
        pc(cat[2]),
        pc(cat_fn[2]),
        pc(cat[3]),
        pc(cat_fn[3]),
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = arg(&args, "--size")
        .map(|s| s.parse().unwrap())
        .unwrap_or(128);
    let snrs: Vec<f64> = arg(&args, "--snr")
        .unwrap_or("1000,4".into())
        .split(',')
        .map(|s| s.parse().unwrap())
        .collect();
    let presets = arg(&args, "--presets").unwrap_or("rg,df,fc".into());
    let variants = arg(&args, "--variants").unwrap_or("default".into());
    if let Some(list) = arg(&args, "--psf-check") {
        // PSF estimate against the generator's PSF (the generator value is the truth here).
        println!("| preset | true PSF σ (voxels) | SNR | estimated σ | fit RMS residual |");
        println!("|---|---|---|---|---|");
        for p in presets.split(',') {
            let preset = match p {
                "rg" => Preset::Rg,
                "df" => Preset::Df,
                _ => Preset::Fc,
            };
            for psf in list.split(',').map(|x| x.parse::<f64>().unwrap()) {
                for &snr in &snrs {
                    let mut sp = SynthParams::preset(preset);
                    sp.shape_zyx_vox = [n; 3];
                    sp.ct.snr = Some(snr);
                    sp.ct.psf_sigma_vox = psf;
                    sp.seed = 1;
                    let smp = generate(&sp.check().unwrap(), &NoProgress).unwrap();
                    let dt = snowpen_segment::data_term(
                        &smp.ct.grey,
                        &SegmentParams::default().check().unwrap(),
                        &NoProgress,
                    )
                    .unwrap();
                    println!(
                        "| {p} | {psf} | {snr} | {:.3} | {:.1} |",
                        dt.psf.estimated_sigma_vox.unwrap_or(f64::NAN),
                        dt.psf.fit_rms_residual.unwrap_or(f64::NAN)
                    );
                }
            }
        }
        return;
    }
    println!(
        "| sample / method | misclassified % | false neg % | false pos % | near bubble % (FN) | thin % (FN) | boundary % (FN) | interior % (FN) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for p in presets.split(',') {
        let preset = match p {
            "rg" => Preset::Rg,
            "df" => Preset::Df,
            _ => Preset::Fc,
        };
        let clean = sample(preset, n, None, 1);
        let truth = clean.ct.phases.data.clone();
        let cats = categories(&truth);
        let sp = SynthParams::preset(preset);
        let (gb, gi, gl) = (
            sp.ct.grey_bubble as f32,
            sp.ct.grey_ice as f32,
            sp.ct.grey_liquid as f32,
        );
        let mid = clean
            .ct
            .grey
            .data
            .mapv(|g| (g as f32) > 0.5 * (gb + gi) && (g as f32) < 0.5 * (gi + gl));
        report(&format!("{p} clean / midpoint"), &mid, &truth, &cats);
        drop(clean);
        for &snr in &snrs {
            let smp = sample(preset, n, Some(snr), 1);
            for spec in variants.split(',') {
                let params = params_from(spec);
                let out = run(&smp.ct.grey, &params.check().unwrap(), &NoProgress).unwrap();
                let seg = out.phases.data.mapv(|p| p == 1);
                let extra = out
                    .summary
                    .psf
                    .estimated_sigma_vox
                    .map(|s| format!(" (psf est {s:.3}"))
                    .unwrap_or_default()
                    + &format!(
                        ", ds {:.2}, snr est {:.1})",
                        out.summary.psf.data_smoothing_sigma_vox,
                        out.summary.psf.estimated_snr.unwrap_or(f64::NAN)
                    );
                report(
                    &format!("{p} snr {snr} / {spec}{extra}"),
                    &seg,
                    &truth,
                    &cats,
                );
            }
            let _: &Volume<u16> = &smp.ct.grey;
        }
    }
}
