//! Grain splitting on microstructures we did not generate (issue 21): PoreSpy's generators.
//!
//! `cargo xtask bench grains-external -- [--size 96] [--seed 1] [--snr 2,4,8] [--venv DIR]
//! [--out DIR] [--no-snow2] [--h-extra 0.8,1.2]
//! [--ct-extra 0.95,1.0] [--round-extra 0.95:1.6,0.95:1.6:3] [--variants H:C_T:C_R:K:M,…]`
//!
//! 1. A Python venv with PoreSpy (`--venv`, default `<target>/porespy-venv`; created with
//!    `python3 -m venv` and `pip install porespy==3.2.0` if it cannot import porespy) runs
//!    `python/grains_external.py generate`: sphere packings with their exact sphere lists
//!    (recorded from the generators, checked voxel by voxel against their images), the true
//!    grain of each ice voxel = the sphere of least power distance |x − c|² − r², and a `blobs`
//!    image without ground truth.
//! 2. Inputs of the splitter per sample: the exact ice; our CT rendering of it
//!    (`snowpen_synth::ct`: bubbles, grey levels, PSF σ = 1 voxel, noise at each `--snr`) through
//!    `snowpen_segment::run` (defaults); and, as a diagnosis of where necks go, the same PSF
//!    without bubbles and noise, thresholded half-way between the ice and liquid levels
//!    (no segmentation), and that blur with bubbles and without noise through the segmentation.
//! 3. Methods: `grains` with default parameters, the plain watershed (merging off), `grains`
//!    at each h of `--h-extra`, each c_t of `--ct-extra` and each round-neck rule `c_r:k[:m]` of
//!    `--round-extra`, each full parameter set `h:c_t:c_r:k:m` of `--variants`, PoreSpy's `snow2` on the same ice (`grains_external.py snow2`),
//!    whose bonds are measured with our estimator (`measure_bonds`, `crofton_rim`), and the
//!    true spheres' power cut of the input's own ice (what the input still shows of the necks).
//! 4. Scores against the true labels (`snowpen_grains::eval`): ARI over the true ice voxels
//!    (prediction masked to them; the voxels the input lost form one class), ARI over the
//!    voxels that are ice in both (the split alone), grains in the output, bond recall/precision, median bond-area
//!    error against `measure_bonds(true labels)`, and the true bonds merged away (count, median
//!    true area). `blobs` is scored against our own split of its exact ice instead.
//!
//! Writes `OUT/results.md` and `OUT/results.csv` (default OUT `<target>/grains-external`).
use snowpen_core::{NoProgress, Volume};
use snowpen_grains::eval::{ari_on_common_ice, merged_true_bonds, score, BondArea};
use snowpen_grains::{measure_bonds, run, BondAreaEstimator, Border, GrainsParams};
use snowpen_segment::SegmentParams;
use snowpen_synth::ct::{place_bubbles, render_grey};
use snowpen_synth::CtParams;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

const VOXEL_M: f64 = 10e-6;

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let f: Vec<&str> = s
        .rsplit_once(')')
        .map(|x| x.1)
        .unwrap_or("")
        .split_whitespace()
        .collect();
    let t = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (t(11) + t(12)) / 100.0
}

fn run_ok(cmd: &mut Command, what: &str) {
    let st = cmd
        .status()
        .unwrap_or_else(|e| panic!("{what}: cannot start: {e}"));
    assert!(st.success(), "{what} failed ({st})");
}

fn ensure_venv(venv: &Path) -> PathBuf {
    let py = venv.join("bin/python");
    let ok = Command::new(&py)
        .args(["-c", "import porespy"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !ok {
        eprintln!("creating the PoreSpy venv in {}", venv.display());
        run_ok(
            Command::new("python3").args(["-m", "venv"]).arg(venv),
            "python3 -m venv",
        );
        run_ok(
            Command::new(venv.join("bin/pip")).args(["install", "porespy==3.2.0"]),
            "pip install porespy",
        );
    }
    py
}

fn read_raw<T: Copy>(path: &Path, shape: [usize; 3], conv: impl Fn(&[u8]) -> T) -> Volume<T> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let w = bytes.len() / (shape[0] * shape[1] * shape[2]);
    let data: Vec<T> = bytes.chunks_exact(w).map(conv).collect();
    let arr = ndarray::Array3::from_shape_vec((shape[0], shape[1], shape[2]), data)
        .expect("size matches samples.json");
    Volume::new(arr, VOXEL_M).expect("volume")
}

fn u32_le(b: &[u8]) -> u32 {
    u32::from_le_bytes([b[0], b[1], b[2], b[3]])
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

/// The sphere list `z,y,x,r` [voxels] written by `grains_external.py`.
fn read_spheres(path: &Path) -> Vec<[f64; 4]> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().expect("number")).collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect()
}

/// 1 + index of the sphere of least power distance |x − c|² − r² of each ice voxel (ties: lower
/// index), 0 off the ice: the rule of the ground truth, applied to any ice grid.
fn power_labels(phases: &Volume<u8>, spheres: &[[f64; 4]]) -> Volume<u32> {
    let data = ndarray::Array3::from_shape_fn(phases.data.dim(), |(k, j, i)| {
        if phases.data[[k, j, i]] != 1 {
            return 0;
        }
        let (mut best, mut arg) = (f64::INFINITY, 0usize);
        for (n, s) in spheres.iter().enumerate() {
            let d =
                (k as f64 - s[0]).powi(2) + (j as f64 - s[1]).powi(2) + (i as f64 - s[2]).powi(2)
                    - s[3] * s[3];
            if d < best {
                best = d;
                arg = n;
            }
        }
        arg as u32 + 1
    });
    phases.map_like(data).expect("shape")
}

/// A method's result: name, labels, bonds, CPU seconds (ours only).
type Method = (String, Volume<u32>, Vec<BondArea>, Option<f64>);

/// One input of the splitter: its phase grid (1 = ice, 2 = bubble) and file stem for snow2.
struct Input {
    name: String,
    phases: Volume<u8>,
    stem: String,
    misclassified: Option<f64>,
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| manifest.join("../../target"));
    let size: usize = arg(&args, "--size").map_or(96, |s| s.parse().expect("--size"));
    let seed: u64 = arg(&args, "--seed").map_or(1, |s| s.parse().expect("--seed"));
    let snrs: Vec<f64> = arg(&args, "--snr")
        .unwrap_or_else(|| "2,4,8".into())
        .split(',')
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().expect("--snr"))
        .collect();
    let venv = arg(&args, "--venv").map_or(target.join("porespy-venv"), PathBuf::from);
    let out = arg(&args, "--out").map_or(target.join("grains-external"), PathBuf::from);
    let with_snow2 = !args.iter().any(|a| a == "--no-snow2");
    let ct_extra: Vec<f64> = arg(&args, "--ct-extra")
        .unwrap_or_default()
        .split(',')
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().expect("--ct-extra"))
        .collect();
    // Round-neck rule variants `c_r:k[:m]` (GrainsParams::round_neck_max_*; m = 0: no volume
    // condition).
    let round_extra: Vec<(f64, f64, f64)> = arg(&args, "--round-extra")
        .unwrap_or_default()
        .split(',')
        .filter(|s| !s.is_empty())
        .map(|s| {
            let v: Vec<f64> = s
                .split(':')
                .map(|x| x.parse().expect("--round-extra C_R:K[:M],…"))
                .collect();
            assert!(v.len() == 2 || v.len() == 3, "--round-extra C_R:K[:M],…");
            (v[0], v[1], v.get(2).copied().unwrap_or(0.0))
        })
        .collect();
    // Full parameter sets `h:c_t:c_r:k:m` (h_maxima_vox, max_constriction_ratio and the three
    // round_neck_* fields).
    let full_extra: Vec<[f64; 5]> = arg(&args, "--variants")
        .unwrap_or_default()
        .split(',')
        .filter(|s| !s.is_empty())
        .map(|s| {
            let v: Vec<f64> = s
                .split(':')
                .map(|x| x.parse().expect("--variants H:C_T:C_R:K:M,…"))
                .collect();
            assert!(v.len() == 5, "--variants H:C_T:C_R:K:M,…");
            [v[0], v[1], v[2], v[3], v[4]]
        })
        .collect();
    let h_extra: Vec<f64> = arg(&args, "--h-extra")
        .unwrap_or_default()
        .split(',')
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().expect("--h-extra"))
        .collect();
    std::fs::create_dir_all(&out).expect("out dir");
    let script = manifest.join("python/grains_external.py");
    let py = ensure_venv(&venv);

    run_ok(
        Command::new(&py)
            .arg(&script)
            .arg("generate")
            .arg(&out)
            .args(["--size", &size.to_string(), "--seed", &seed.to_string()]),
        "grains_external.py generate",
    );
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("samples.json")).expect("json"))
            .expect("samples.json");
    let shape: [usize; 3] = {
        let s = meta["shape_zyx"].as_array().expect("shape");
        [0, 1, 2].map(|i| s[i].as_u64().expect("dim") as usize)
    };
    let names: Vec<String> = meta["samples"]
        .as_array()
        .expect("samples")
        .iter()
        .map(|s| s["name"].as_str().expect("name").to_string())
        .collect();

    // Inputs of every sample; the ice of each is written for snow2.
    let seg_params = SegmentParams::default().check().expect("defaults");
    let mut inputs: Vec<(String, Vec<Input>)> = Vec::new();
    for name in &names {
        let ice = read_raw(&out.join(format!("{name}.ice.u8")), shape, |b| b[0]);
        let mut list = vec![Input {
            name: "exact ice".into(),
            phases: ice.clone(),
            stem: format!("{name}.ice"),
            misclassified: None,
        }];
        let mis = |p: &Volume<u8>| {
            let n = ice
                .data
                .iter()
                .zip(p.data.iter())
                .filter(|(a, b)| (**a == 1) != (**b == 1))
                .count();
            n as f64 / ice.data.len() as f64
        };
        // PSF only (no bubbles, no noise), thresholded half-way between the ice and liquid
        // levels: what the blur alone does to the necks, without the segmentation.
        let ct0 = CtParams {
            snr: None,
            ..CtParams::default()
        };
        let grey = render_grey(&ice, &ct0, seed).expect("grey");
        let mid = 0.5 * (ct0.grey_ice as f64 + ct0.grey_liquid as f64);
        let thr = grey
            .map_like(grey.data.mapv(|g| ((g as f64) < mid) as u8))
            .expect("shape");
        let m = mis(&thr);
        list.push(Input {
            name: "PSF only, threshold".into(),
            phases: thr,
            stem: format!("{name}.psf"),
            misclassified: Some(m),
        });
        // The same blur with bubbles and no noise, through the segmentation: what its smoothing
        // and curvature correction add to the blur.
        {
            let (phases, _) = place_bubbles(&ice, &ct0, seed);
            let grey = render_grey(&phases, &ct0, seed).expect("grey");
            match snowpen_segment::run(&grey, &seg_params, &NoProgress) {
                Ok(seg) => {
                    let m = mis(&seg.phases);
                    list.push(Input {
                        name: "PSF only, segment".into(),
                        phases: seg.phases,
                        stem: format!("{name}.psfseg"),
                        misclassified: Some(m),
                    });
                }
                Err(e) => eprintln!("{name}: segment of the noise-free image failed: {e}"),
            }
        }
        for &snr in &snrs {
            let ct = CtParams {
                snr: Some(snr),
                ..CtParams::default()
            };
            let (phases, _) = place_bubbles(&ice, &ct, seed);
            let grey = render_grey(&phases, &ct, seed).expect("grey");
            let t = cpu_seconds();
            let seg = snowpen_segment::run(&grey, &seg_params, &NoProgress).expect("segment");
            let m = mis(&seg.phases);
            eprintln!(
                "{name}: CT SNR {snr}: segment {:.1} s CPU, misclassified {:.2} %",
                cpu_seconds() - t,
                100.0 * m
            );
            list.push(Input {
                name: format!("CT SNR {snr}"),
                phases: seg.phases,
                stem: format!("{name}.snr{snr}"),
                misclassified: Some(m),
            });
        }
        for inp in &list {
            let bytes: Vec<u8> = inp.phases.data.iter().map(|&p| (p == 1) as u8).collect();
            std::fs::write(out.join(format!("{}.u8", inp.stem)), bytes).expect("write");
        }
        inputs.push((name.clone(), list));
    }
    if with_snow2 {
        let files: Vec<PathBuf> = inputs
            .iter()
            .flat_map(|(_, l)| l.iter().map(|i| out.join(format!("{}.u8", i.stem))))
            .collect();
        run_ok(
            Command::new(&py).arg(&script).arg("snow2").args(&files),
            "grains_external.py snow2",
        );
    }

    let default = GrainsParams::default().check().expect("defaults");
    let plain = GrainsParams {
        max_constriction_ratio: 2.0,
        ..GrainsParams::default()
    }
    .check()
    .expect("plain");
    let est = BondAreaEstimator::CroftonRim;
    let mut md = String::from(
        "| sample | input | misclassified voxels % | method | ARI (true ice) | ARI (common ice) | grains out / true | bond recall | bond precision | bonds out / true | median area error (signed) | true bonds merged: n, median area [vox²] | CPU s |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut csv = String::from("sample,input,misclassified,method,ari,ari_common_ice,grains,true_grains,bond_recall,bond_precision,bonds,true_bonds,median_area_error,median_signed_area_error,merged_bonds,merged_median_area_vox2,cpu_s\n");
    let vox2 = VOXEL_M * VOXEL_M;
    for (name, list) in &inputs {
        let truth_path = out.join(format!("{name}.truth.u32"));
        let (truth, reference) = if truth_path.exists() {
            (read_raw(&truth_path, shape, u32_le), "true spheres")
        } else {
            let r = run(&list[0].phases, &default, &NoProgress).expect("grains");
            (r.labels, "ours on exact ice")
        };
        let truth_bonds = areas(&measure_bonds(&truth, est, Border::Ice));
        let spheres_path = out.join(format!("{name}.spheres.csv"));
        let spheres = spheres_path.exists().then(|| read_spheres(&spheres_path));
        // Sphere index → true label, from the exact ice (cross-checks the Python labelling).
        let mut to_truth: std::collections::HashMap<u32, u32> = Default::default();
        if let Some(sp) = &spheres {
            let pl = power_labels(&list[0].phases, sp);
            let mut disagree = 0usize;
            for (&t, &p) in truth.data.iter().zip(pl.data.iter()) {
                if t == 0 {
                    continue;
                }
                if *to_truth.entry(p).or_insert(t) != t {
                    disagree += 1;
                }
            }
            eprintln!(
                "{name}: power labels in Rust vs the Python truth: {disagree} voxels disagree"
            );
        }
        for inp in list {
            let mut methods: Vec<Method> = Vec::new();
            let mut variants = vec![
                ("grains (default)".to_string(), default.clone()),
                ("plain watershed".to_string(), plain.clone()),
            ];
            for &h in &h_extra {
                let p = GrainsParams {
                    h_maxima_vox: h,
                    ..GrainsParams::default()
                };
                variants.push((format!("grains, h = {h}"), p.check().expect("h")));
            }
            for &c in &ct_extra {
                let p = GrainsParams {
                    max_constriction_ratio: c,
                    ..GrainsParams::default()
                };
                variants.push((format!("grains, c_t = {c}"), p.check().expect("c_t")));
            }
            for &(c, k, m) in &round_extra {
                let p = GrainsParams {
                    round_neck_max_constriction_ratio: c,
                    round_neck_max_area_ratio: k,
                    round_neck_max_volume_ratio: m,
                    ..GrainsParams::default()
                };
                variants.push((
                    format!("grains, round necks c_r = {c}, k = {k}, m = {m}"),
                    p.check().expect("round"),
                ));
            }
            for v in &full_extra {
                let p = GrainsParams {
                    h_maxima_vox: v[0],
                    max_constriction_ratio: v[1],
                    round_neck_max_constriction_ratio: v[2],
                    round_neck_max_area_ratio: v[3],
                    round_neck_max_volume_ratio: v[4],
                    ..GrainsParams::default()
                };
                variants.push((
                    format!(
                        "grains, h = {}, c_t = {}, c_r = {}, k = {}, m = {}",
                        v[0], v[1], v[2], v[3], v[4]
                    ),
                    p.check().expect("--variants"),
                ));
            }
            for (m, p) in &variants {
                let t = cpu_seconds();
                let o = run(&inp.phases, p, &NoProgress).expect("grains");
                let cpu = cpu_seconds() - t;
                let b = areas(&o.bonds);
                methods.push((m.clone(), o.labels, b, Some(cpu)));
            }
            if let Some(sp) = &spheres {
                // The true spheres' cut of this ice: what the input itself shows of the necks.
                let mut next = truth.data.iter().copied().max().unwrap_or(0);
                let mut extra: std::collections::HashMap<u32, u32> = Default::default();
                let pl = power_labels(&inp.phases, sp);
                let l = pl
                    .map_like(pl.data.mapv(|p| {
                        if p == 0 {
                            0
                        } else if let Some(&t) = to_truth.get(&p) {
                            t
                        } else {
                            *extra.entry(p).or_insert_with(|| {
                                next += 1;
                                next
                            })
                        }
                    }))
                    .expect("shape");
                let b = areas(&measure_bonds(&l, est, Border::Ice));
                methods.push(("true spheres' cut of this ice".into(), l, b, None));
            }
            let s2 = out.join(format!("{}.snow2.u32", inp.stem));
            if with_snow2 && s2.exists() {
                let l = read_raw(&s2, shape, u32_le);
                let b = areas(&measure_bonds(&l, est, Border::Ice));
                methods.push(("PoreSpy snow2".into(), l, b, None));
            }
            for (m, labels, bonds, cpu) in &methods {
                let masked = ndarray::Zip::from(&truth.data)
                    .and(&labels.data)
                    .map_collect(|&t, &p| if t > 0 { p } else { 0 });
                let s = score(truth.data.view(), &truth_bonds, masked.view(), bonds);
                // ARI over the voxels that are ice in both: the split alone.
                let common = ari_on_common_ice(truth.data.view(), labels.data.view());
                let grains_out = {
                    let mut v: Vec<u32> = labels.data.iter().copied().filter(|&l| l > 0).collect();
                    v.sort_unstable();
                    v.dedup();
                    v.len()
                };
                let merged = merged_true_bonds(truth.data.view(), &truth_bonds, masked.view());
                let merged_area = snowpen_core::median(
                    &merged.iter().map(|b| b.area_m2 / vox2).collect::<Vec<_>>(),
                );
                let mis = inp
                    .misclassified
                    .map_or("–".into(), |m| format!("{:.2}", 100.0 * m));
                let sample = if reference == "true spheres" {
                    name.clone()
                } else {
                    format!("{name} (reference: {reference})")
                };
                writeln!(
                    md,
                    "| {sample} | {} | {mis} | {m} | {:.3} | {common:.3} | {grains_out} / {} | {:.3} | {:.3} | {} / {} | {:.1} % ({:+.1} %) | {}, {} | {} |",
                    inp.name,
                    s.ari,
                    s.true_grains,
                    s.bond_recall,
                    s.bond_precision,
                    bonds.len(),
                    truth_bonds.len(),
                    100.0 * s.median_area_error,
                    100.0 * s.median_signed_area_error,
                    merged.len(),
                    merged_area.map_or("–".into(), |a| format!("{a:.1}")),
                    cpu.map_or("–".into(), |c| format!("{c:.1}")),
                )
                .unwrap();
                writeln!(
                    csv,
                    "\"{name}\",\"{}\",{},\"{m}\",{:.4},{common:.4},{grains_out},{},{:.4},{:.4},{},{},{:.4},{:.4},{},{},{}",
                    inp.name,
                    inp.misclassified
                        .map_or(String::new(), |m| format!("{m:.5}")),
                    s.ari,
                    s.true_grains,
                    s.bond_recall,
                    s.bond_precision,
                    bonds.len(),
                    truth_bonds.len(),
                    s.median_area_error,
                    s.median_signed_area_error,
                    merged.len(),
                    merged_area.map_or(String::new(), |a| format!("{a:.2}")),
                    cpu.map_or(String::new(), |c| format!("{c:.2}")),
                )
                .unwrap();
            }
        }
    }
    print!("{md}");
    std::fs::write(out.join("results.md"), &md).expect("write md");
    std::fs::write(out.join("results.csv"), &csv).expect("write csv");
    eprintln!("wrote {}/results.md and results.csv", out.display());
}
