//! Where the grain split loses ARI between exact ice and segmented CT (issue 21), and what the
//! splitter's distance map can do about it.
//!
//! `cargo run --release -p snowpen-lab --example diag_grains_ct -- DIR [--snr 2,4,8] [--seed 1]
//! [--samples overlapping,polydisperse,rsa_necked] [--maps PREFIXES] [--inputs PREFIXES]
//! [--h 0,0.4 | --variants h:c_t:c_r:k:m,…] [--seg r:UM,s:SIGMA,nc]`
//!
//! DIR is the output folder of `cargo xtask bench grains-external` (its `samples.json`,
//! `NAME.ice.u8` and `NAME.truth.u32`), or `synth:N` for our presets (`--samples RG,DF,FC`) at
//! N³ with their true grains. Per sample, inputs: the exact ice; the CT rendering
//! (`snowpen_synth::ct`, as in the benchmark) through `snowpen_segment::run` at each SNR; and at
//! each SNR three decompositions of the CT's voxel errors: the exact ice plus only the voxels the
//! segmentation added, minus only the voxels it lost, and the exact ice with as many random
//! flips of surface voxels as the segmentation got wrong (isolated errors, no correlation).
//! Distance maps the splitter runs on (`snowpen_grains::run_with_distance`): the exact EDT of
//! the input's ice; the EDT Gaussian-smoothed (σ); the EDT of the input's morphological closing
//! by a ball of radius ρ; the EDT of the ice indicator smoothed with σ and cut at ½ (a short
//! mean-curvature flow); for CT inputs, the EDT of the segmentation's soft field (its per-voxel
//! data cost, Gaussian-smoothed with σ, cut at 0); the distance to the k-th nearest pore voxel;
//! pore voxels with many ice neighbours filled; and (`--maps ray`, slow) quantiles of ray
//! lengths. Every map is restricted to the input's own
//! ice, so the labels cover exactly that ice. Scores: ARI over the true ice (prediction masked to
//! it) and over the voxels ice in both, grain count.
use ndarray::{Array3, Zip};
use snowpen_core::voxel::{edt_squared, Outside};
use snowpen_core::{NoProgress, Volume};
use snowpen_grains::eval::{ari_on_common_ice, score};
use snowpen_grains::{run_with_distance, GrainsParams, ValidGrainsParams};
use snowpen_segment::{filter::gaussian_filter, SegmentParams};
use snowpen_synth::ct::{place_bubbles, render_grey};
use snowpen_synth::{generate_microstructure, CtParams, Preset, SynthParams};
use std::path::PathBuf;

const VOXEL_M: f64 = 10e-6;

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
    Volume::new(arr, VOXEL_M).expect("volume")
}

/// Squared EDT of `mask` (outside = ice), kept on the voxels of `ice` (floor 0.01 where `mask`
/// does not cover them) and 0 elsewhere.
fn restricted(mask: &Array3<bool>, ice: &Array3<bool>) -> Array3<f32> {
    let d = edt_squared(mask.view(), [1.0; 3], Outside::Foreground);
    Zip::from(&d)
        .and(ice)
        .map_collect(|&d, &i| if i { d.max(0.01) } else { 0.0 })
}

fn closing(ice: &Array3<bool>, rho: f64) -> Array3<bool> {
    let pore = ice.mapv(|i| !i);
    let dp = edt_squared(pore.view(), [1.0; 3], Outside::Foreground);
    let r2 = (rho * rho) as f32;
    let dil = Zip::from(ice).and(&dp).map_collect(|&i, &d| i || d <= r2);
    let de = edt_squared(dil.view(), [1.0; 3], Outside::Foreground);
    Zip::from(ice).and(&de).map_collect(|&i, &d| i || d > r2)
}

/// The ice plus every pore voxel with at least `n` of its 26 neighbours ice (beyond the array
/// counts as ice): fills one-voxel dents and pits of the surface, not smooth faces (a pore voxel
/// on a flat face has 9 ice neighbours).
fn dent_fill(ice: &Array3<bool>, n: u8) -> Array3<bool> {
    let (nz, ny, nx) = ice.dim();
    let mut out = ice.clone();
    for ((k, j, i), o) in out.indexed_iter_mut() {
        if *o {
            continue;
        }
        let mut c = 0u8;
        for dk in -1isize..=1 {
            for dj in -1isize..=1 {
                for di in -1isize..=1 {
                    if dk == 0 && dj == 0 && di == 0 {
                        continue;
                    }
                    let (a, b, e) = (k as isize + dk, j as isize + dj, i as isize + di);
                    let inside = a >= 0
                        && b >= 0
                        && e >= 0
                        && (a as usize) < nz
                        && (b as usize) < ny
                        && (e as usize) < nx;
                    if !inside || ice[[a as usize, b as usize, e as usize]] {
                        c += 1;
                    }
                }
            }
        }
        *o = c >= n;
    }
    out
}

/// Per ice voxel, the `q`-quantile of the lengths of `nd` rays (Fibonacci directions, steps of
/// ¼ voxel, nearest-voxel sampling, beyond the array = ice, capped at 64) to the first pore
/// voxel, rounded to 1/16 voxel and squared; 0 off the ice. A distance to the surface that one
/// dent (a few rays) cannot lower, unlike the EDT (the minimum over all directions).
fn ray_quantile(ice: &Array3<bool>, q: f64, nd: usize) -> Array3<f32> {
    use rayon::prelude::*;
    let (nz, ny, nx) = ice.dim();
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let dirs: Vec<[f64; 3]> = (0..nd)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / nd as f64;
            let r = (1.0 - z * z).sqrt();
            let t = golden * i as f64;
            [z, r * t.sin(), r * t.cos()]
        })
        .collect();
    let idx = ((q * nd as f64).floor() as usize).min(nd - 1);
    let flat: Vec<f32> = (0..nz * ny * nx)
        .into_par_iter()
        .map(|n| {
            let (k, j, i) = (n / (ny * nx), (n / nx) % ny, n % nx);
            if !ice[[k, j, i]] {
                return 0.0;
            }
            let mut ls: Vec<f64> = dirs
                .iter()
                .map(|d| {
                    let mut t = 0.25;
                    while t < 64.0 {
                        let p = [
                            (k as f64 + t * d[0]).round(),
                            (j as f64 + t * d[1]).round(),
                            (i as f64 + t * d[2]).round(),
                        ];
                        let inside = p[0] >= 0.0
                            && p[1] >= 0.0
                            && p[2] >= 0.0
                            && (p[0] as usize) < nz
                            && (p[1] as usize) < ny
                            && (p[2] as usize) < nx;
                        if inside && !ice[[p[0] as usize, p[1] as usize, p[2] as usize]] {
                            return t;
                        }
                        t += 0.25;
                    }
                    64.0
                })
                .collect();
            ls.sort_by(f64::total_cmp);
            let l = (ls[idx] * 16.0).round() / 16.0;
            (l * l).max(0.01) as f32
        })
        .collect();
    Array3::from_shape_vec((nz, ny, nx), flat).expect("shape")
}

/// Per ice voxel, the squared distance to its `k`-th nearest pore voxel (voxel centres; beyond
/// the array = ice; searched up to 32 voxels, capped there); 0 off the ice. k = 1 is the EDT.
/// A dent of fewer than k voxels cannot lower it.
fn knn_pore(ice: &Array3<bool>, k: usize) -> Array3<f32> {
    use rayon::prelude::*;
    const R: i64 = 32;
    let mut offs: Vec<(i64, [i64; 3])> = Vec::new();
    for a in -R..=R {
        for b in -R..=R {
            for c in -R..=R {
                let d2 = a * a + b * b + c * c;
                if d2 > 0 && d2 <= R * R {
                    offs.push((d2, [a, b, c]));
                }
            }
        }
    }
    offs.sort_unstable();
    let edt = edt_squared(ice.view(), [1.0; 3], Outside::Foreground);
    let (nz, ny, nx) = ice.dim();
    let flat: Vec<f32> = (0..nz * ny * nx)
        .into_par_iter()
        .map(|n| {
            let (z, y, x) = (
                (n / (ny * nx)) as i64,
                ((n / nx) % ny) as i64,
                (n % nx) as i64,
            );
            if !ice[[z as usize, y as usize, x as usize]] {
                return 0.0;
            }
            // No pore voxel is nearer than the EDT: start there.
            let start =
                offs.partition_point(|o| (o.0 as f32) < edt[[z as usize, y as usize, x as usize]]);
            let mut hits = 0;
            for &(d2, o) in &offs[start..] {
                let (a, b, c) = (z + o[0], y + o[1], x + o[2]);
                if a < 0 || b < 0 || c < 0 || a >= nz as i64 || b >= ny as i64 || c >= nx as i64 {
                    continue;
                }
                if !ice[[a as usize, b as usize, c as usize]] {
                    hits += 1;
                    if hits == k {
                        return d2 as f32;
                    }
                }
            }
            (R * R) as f32
        })
        .collect();
    Array3::from_shape_vec((nz, ny, nx), flat).expect("shape")
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dir = PathBuf::from(args.first().expect("DIR"));
    let seed: u64 = arg(&args, "--seed").map_or(1, |s| s.parse().expect("--seed"));
    let snrs: Vec<f64> = arg(&args, "--snr")
        .unwrap_or_else(|| "2,4,8".into())
        .split(',')
        .map(|s| s.parse().expect("--snr"))
        .collect();
    let wanted: Vec<String> = arg(&args, "--samples")
        .unwrap_or_else(|| "overlapping,polydisperse,rsa_necked".into())
        .split(',')
        .map(String::from)
        .collect();
    // DIR `synth:N`: our synthetic presets (names RG, DF, FC in --samples) at N³, seed --seed.
    let synth_size: Option<usize> = dir
        .to_str()
        .and_then(|d| d.strip_prefix("synth:"))
        .map(|n| n.parse().expect("synth:N"));
    let shape: [usize; 3] = match synth_size {
        Some(n) => [n; 3],
        None => {
            let meta: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(dir.join("samples.json")).expect("json"),
            )
            .expect("samples.json");
            let s = meta["shape_zyx"].as_array().expect("shape");
            [0, 1, 2].map(|i| s[i].as_u64().expect("dim") as usize)
        }
    };
    let hs: Vec<f64> = arg(&args, "--h")
        .unwrap_or_else(|| "0.4".into())
        .split(',')
        .map(|s| s.parse().expect("--h"))
        .collect();
    let map_filter: Vec<String> = arg(&args, "--maps")
        .unwrap_or_default()
        .split(',')
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect();
    let seg_variants: Vec<String> = arg(&args, "--seg")
        .unwrap_or_default()
        .split(',')
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect();
    let input_filter: Vec<String> = arg(&args, "--inputs")
        .unwrap_or_default()
        .split(',')
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect();
    let mut methods: Vec<(String, ValidGrainsParams)> = Vec::new();
    // `--variants h:c_t:c_r:k:m,…`: explicit parameter sets (replace the --h grid).
    if let Some(v) = arg(&args, "--variants") {
        for spec in v.split(',') {
            let f: Vec<f64> = spec
                .split(':')
                .map(|x| x.parse().expect("--variants"))
                .collect();
            assert_eq!(f.len(), 5, "--variants h:c_t:c_r:k:m");
            let p = GrainsParams {
                h_maxima_vox: f[0],
                max_constriction_ratio: f[1],
                round_neck_max_constriction_ratio: f[2],
                round_neck_max_area_ratio: f[3],
                round_neck_max_volume_ratio: f[4],
                ..GrainsParams::default()
            };
            methods.push((spec.to_string(), p.check().expect("params")));
        }
    }
    let hs = if methods.is_empty() { hs } else { Vec::new() };
    for &h in &hs {
        for (m, ct) in [("default", 0.9), ("plain", 2.0)] {
            let p = GrainsParams {
                h_maxima_vox: h,
                max_constriction_ratio: ct,
                ..GrainsParams::default()
            };
            methods.push((format!("{m} h {h}"), p.check().expect("params")));
        }
    }
    let seg_params = SegmentParams::default().check().expect("defaults");
    println!(
        "| sample | input | misclassified % | distance map | method | ARI true / common, grains |"
    );
    println!("|---|---|---|---|---|---|");
    for name in &wanted {
        let (ice, truth) = if synth_size.is_some() {
            let preset = match name.as_str() {
                "RG" => Preset::Rg,
                "DF" => Preset::Df,
                "FC" => Preset::Fc,
                other => panic!("synth samples are RG, DF, FC, got {other}"),
            };
            let mut p = SynthParams::preset(preset);
            p.shape_zyx_vox = shape;
            p.seed = seed;
            let m =
                generate_microstructure(&p.check().expect("synth"), &NoProgress).expect("synth");
            (m.ice, m.labels)
        } else {
            (
                read_raw(&dir.join(format!("{name}.ice.u8")), shape, |b| b[0]),
                read_raw(&dir.join(format!("{name}.truth.u32")), shape, |b| {
                    u32::from_le_bytes([b[0], b[1], b[2], b[3]])
                }),
            )
        };
        let exact = ice.data.mapv(|v| v == 1);
        // (input name, its ice, its soft field if any)
        let mut inputs: Vec<(String, Array3<bool>, Option<Array3<f32>>)> =
            vec![("exact ice".into(), exact.clone(), None)];
        for &snr in &snrs {
            let ct = CtParams {
                snr: Some(snr),
                ..CtParams::default()
            };
            let (phases, _) = place_bubbles(&ice, &ct, seed);
            let grey = render_grey(&phases, &ct, seed).expect("grey");
            let seg = snowpen_segment::run(&grey, &seg_params, &NoProgress).expect("segment");
            let cost = snowpen_segment::data_term(&grey, &seg_params, &NoProgress)
                .expect("data term")
                .cost;
            let seg_ice = seg.phases.data.mapv(|v| v == 1);
            // `--seg r:UM,s:SIGMA,nc`: the same image through other segmentation settings (area
            // prior min_feature_radius_um, data smoothing σ [voxels], no curvature correction).
            for spec in seg_variants.iter() {
                let mut sp = SegmentParams::default();
                match spec.split_once(':') {
                    Some(("r", v)) => sp.min_feature_radius_um = Some(v.parse().expect("r:UM")),
                    Some(("s", v)) => sp.data_smoothing_sigma_vox = Some(v.parse().expect("s:S")),
                    None if spec == "nc" => sp.curvature_correction = false,
                    _ => panic!("--seg r:UM,s:SIGMA,nc"),
                }
                let o =
                    snowpen_segment::run(&grey, &sp.check().expect("segment params"), &NoProgress)
                        .expect("segment");
                inputs.push((
                    format!("CT SNR {snr}, segment {spec}"),
                    o.phases.data.mapv(|v| v == 1),
                    None,
                ));
            }
            let added = Zip::from(&exact).and(&seg_ice).map_collect(|&e, &s| e || s);
            let lost = Zip::from(&exact).and(&seg_ice).map_collect(|&e, &s| e && s);
            // Random flips of surface voxels (ice with a pore face neighbour, or pore with an
            // ice one), as many as the segmentation's errors.
            let errors = Zip::from(&exact)
                .and(&seg_ice)
                .fold(0usize, |n, &e, &s| n + (e != s) as usize);
            let (nz, ny, nx) = exact.dim();
            let mut surface = Vec::new();
            for ((k, j, i), &v) in exact.indexed_iter() {
                let nb = [
                    (k.wrapping_sub(1), j, i),
                    (k + 1, j, i),
                    (k, j.wrapping_sub(1), i),
                    (k, j + 1, i),
                    (k, j, i.wrapping_sub(1)),
                    (k, j, i + 1),
                ];
                if nb
                    .iter()
                    .any(|&(a, b, c)| a < nz && b < ny && c < nx && exact[[a, b, c]] != v)
                {
                    surface.push((k, j, i));
                }
            }
            let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
            let mut next = move || {
                // splitmix64
                state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut z = state;
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                z ^ (z >> 31)
            };
            let mut flipped = exact.clone();
            for _ in 0..errors.min(surface.len()) {
                let n = (next() % surface.len() as u64) as usize;
                let v = surface.swap_remove(n);
                flipped[v] = !flipped[v];
            }
            inputs.push((format!("CT SNR {snr}"), seg_ice, Some(cost)));
            inputs.push((format!("exact + CT {snr} added"), added, None));
            inputs.push((format!("exact − CT {snr} lost"), lost, None));
            inputs.push((
                format!("exact, {errors} random surface flips"),
                flipped,
                None,
            ));
        }
        for (iname, iice, soft) in &inputs {
            if !input_filter.is_empty()
                && !input_filter.iter().any(|f| iname.starts_with(f.as_str()))
            {
                continue;
            }
            let mis = Zip::from(&exact)
                .and(iice)
                .fold(0usize, |n, &e, &s| n + (e != s) as usize) as f64
                / exact.len() as f64;
            let phases = ice.map_like(iice.mapv(|b| b as u8)).expect("shape");
            let mut maps: Vec<(String, Array3<f32>)> = vec![("EDT".into(), restricted(iice, iice))];
            let base = maps[0].1.clone();
            for sigma in [0.5, 1.0] {
                let mut r = base.mapv(f32::sqrt);
                snowpen_segment::filter::gaussian_filter_in_place(&mut r, sigma);
                let m =
                    Zip::from(&r)
                        .and(iice)
                        .map_collect(|&d, &i| if i { (d * d).max(0.01) } else { 0.0 });
                maps.push((format!("EDT smoothed σ {sigma}"), m));
            }
            for rho in [1.0, 1.5, 2.0, 3.0] {
                maps.push((
                    format!("closing ρ {rho}"),
                    restricted(&closing(iice, rho), iice),
                ));
            }
            for (q, nd) in [(0.0, 64usize), (0.05, 64), (0.1, 64), (0.2, 64), (0.1, 128)] {
                // Slow (minutes at 96³): only when asked for.
                if map_filter.iter().any(|f| f.starts_with("ray")) {
                    maps.push((
                        format!("ray quantile {q} of {nd}"),
                        ray_quantile(iice, q, nd),
                    ));
                }
            }
            for k in [1usize, 2, 3, 5, 8, 13] {
                maps.push((format!("k-nearest pore k {k}"), knn_pore(iice, k)));
            }
            for n in [12u8, 14, 16, 18, 20] {
                maps.push((
                    format!("dent fill ≥ {n}"),
                    restricted(&dent_fill(iice, n), iice),
                ));
            }
            for sigma in [0.7, 1.0, 1.5] {
                let f = gaussian_filter(iice.mapv(|b| b as u8 as f32).view(), sigma);
                let m = f.mapv(|v| v >= 0.5);
                maps.push((format!("indicator σ {sigma} ≥ ½"), restricted(&m, iice)));
            }
            if let Some(c) = soft {
                for sigma in [0.0, 0.7, 1.0, 1.5] {
                    let f = if sigma > 0.0 {
                        gaussian_filter(c.view(), sigma)
                    } else {
                        c.clone()
                    };
                    let m = f.mapv(|v| v < 0.0);
                    maps.push((format!("soft field σ {sigma} < 0"), restricted(&m, iice)));
                }
            }
            for (mname, m) in &maps {
                if !map_filter.is_empty()
                    && !map_filter.iter().any(|f| mname.starts_with(f.as_str()))
                {
                    continue;
                }
                for (pname, p) in &methods {
                    println!(
                        "| {name} | {iname} | {:.2} | {mname} | {pname} | {} |",
                        100.0 * mis,
                        eval(&phases, m, p, &truth)
                    );
                }
            }
        }
    }
}

fn eval(
    phases: &Volume<u8>,
    d2: &Array3<f32>,
    p: &ValidGrainsParams,
    truth: &Volume<u32>,
) -> String {
    let o = run_with_distance(phases, d2.view(), p, &NoProgress).expect("grains");
    let masked = Zip::from(&truth.data)
        .and(&o.labels.data)
        .map_collect(|&t, &l| if t > 0 { l } else { 0 });
    let ari = score(truth.data.view(), &[], masked.view(), &[]).ari;
    let common = ari_on_common_ice(truth.data.view(), o.labels.data.view());
    format!("{ari:.3} / {common:.3}, {}", o.summary.grains)
}
