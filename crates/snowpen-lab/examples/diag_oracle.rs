//! Experiment (not part of the library): how well can *any* linear filter followed by a
//! threshold classify the voxels? The filter is fitted to the ground truth (an oracle).
//!
//! ```text
//! cargo run --release -p snowpen-lab --example diag_oracle -- [--size 128] [--snr 4] [--presets rg,df,fc] [--radius 2,3]
//! ```
//! For each preset a *training* sample (seed 2) gives the least-squares linear predictor of the
//! true ice indicator from the raw grey values of the (2r+1)³ cube around a voxel (plus a
//! constant): the optimal linear filter for this CT model, PSF and noise, learnt with the truth.
//! It is fitted on the voxels whose 5³ neighbourhood holds both phases (the interface band;
//! elsewhere every method is right), away from true bubbles (within 3 voxels) and the border.
//! On the *evaluation* sample (seed 1, the sample of the default row) the prediction is
//! thresholded at ½ and its misclassified fraction is counted over all voxels away from true
//! bubbles and the border — the same voxels for the default pipeline's row printed next to it.
//! Any "filter, then threshold" data term, however the filter is designed, does no better than
//! this on average (up to the difference between least squares and fewest errors); the area
//! prior of the default pipeline is small (r_min 0.25 voxel).

use nalgebra::{DMatrix, DVector};
use ndarray::Array3;
use snowpen_core::Phase;

use snowpen_lab::segment::{arg, each_default_segmentation, numbers, preset_named, sample};

/// Voxels (k, j, i) at least `r` from the border and more than 3 voxels from a true bubble.
fn eligible(truth: &Array3<u8>, r: usize) -> Array3<bool> {
    let (nz, ny, nx) = truth.dim();
    let bubble = Phase::Bubble.code();
    let mut near = Array3::from_elem(truth.dim(), false);
    for ((k, j, i), &t) in truth.indexed_iter() {
        if t != bubble {
            continue;
        }
        for z in k.saturating_sub(3)..(k + 4).min(nz) {
            for y in j.saturating_sub(3)..(j + 4).min(ny) {
                for x in i.saturating_sub(3)..(i + 4).min(nx) {
                    near[[z, y, x]] = true;
                }
            }
        }
    }
    Array3::from_shape_fn(truth.dim(), |(k, j, i)| {
        k >= r && j >= r && i >= r && k + r < nz && j + r < ny && i + r < nx && !near[[k, j, i]]
    })
}

/// The (2r+1)³ values of every channel around (k, j, i), raster order, plus a constant 1.
fn features(ch: &[Array3<f32>], k: usize, j: usize, i: usize, r: usize, out: &mut Vec<f64>) {
    out.clear();
    for c in ch {
        for z in k - r..=k + r {
            for y in j - r..=j + r {
                for x in i - r..=i + r {
                    out.push(c[[z, y, x]] as f64);
                }
            }
        }
    }
    out.push(1.0);
}

/// Whether the 5³ neighbourhood of (k, j, i) holds both ice and non-ice.
fn in_band(ice: &Array3<bool>, k: usize, j: usize, i: usize) -> bool {
    let (nz, ny, nx) = ice.dim();
    let c = ice[[k, j, i]];
    for z in k.saturating_sub(2)..(k + 3).min(nz) {
        for y in j.saturating_sub(2)..(j + 3).min(ny) {
            for x in i.saturating_sub(2)..(i + 3).min(nx) {
                if ice[[z, y, x]] != c {
                    return true;
                }
            }
        }
    }
    false
}

/// Least-squares filter of half-width `r` over `ch` predicting `ice` on the band voxels of `ok`;
/// returns the weights and the number of fitted voxels.
fn fit(
    ch: &[Array3<f32>],
    ice: &Array3<bool>,
    ok: &Array3<bool>,
    r: usize,
) -> (DVector<f64>, usize) {
    let m = ch.len() * (2 * r + 1).pow(3) + 1;
    let mut ata = DMatrix::<f64>::zeros(m, m);
    let mut aty = DVector::<f64>::zeros(m);
    let mut x = Vec::with_capacity(m);
    let mut rows = 0usize;
    for ((k, j, i), &good) in ok.indexed_iter() {
        if !good || !in_band(ice, k, j, i) {
            continue;
        }
        features(ch, k, j, i, r, &mut x);
        let xv = DVector::from_column_slice(&x);
        ata.syger(1.0, &xv, &xv, 1.0);
        aty.axpy(ice[[k, j, i]] as u8 as f64, &xv, 1.0);
        rows += 1;
    }
    ata.fill_upper_triangle_with_lower_triangle();
    for d in 0..m {
        ata[(d, d)] += 1e-9 * rows as f64;
    }
    let w = ata
        .cholesky()
        .expect("normal equations positive definite")
        .solve(&aty);
    (w, rows)
}

/// The filter's prediction at every voxel at least `r` from the border (0 elsewhere).
fn apply(ch: &[Array3<f32>], w: &DVector<f64>, r: usize) -> Array3<f32> {
    let (nz, ny, nx) = ch[0].dim();
    let mut out = Array3::<f32>::zeros(ch[0].dim());
    let mut x = Vec::new();
    for ((k, j, i), o) in out.indexed_iter_mut() {
        if k >= r && j >= r && i >= r && k + r < nz && j + r < ny && i + r < nx {
            features(ch, k, j, i, r, &mut x);
            *o = x.iter().zip(w.iter()).map(|(a, b)| a * b).sum::<f64>() as f32;
        }
    }
    out
}

/// The second stage's channels: the first stage's prediction and its clamp to [0, 1].
fn stage2_channels(y: Array3<f32>) -> Vec<Array3<f32>> {
    let clamped = y.mapv(|v| v.clamp(0.0, 1.0));
    vec![y, clamped]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let radii: Vec<usize> = numbers(&arg(&args, "--radius").unwrap_or("2,3".into()))
        .into_iter()
        .map(|r| r as usize)
        .collect();
    let r2: usize = arg(&args, "--second").map_or(0, |s| s.parse().expect("--second"));
    let n: usize = arg(&args, "--size").map_or(128, |s| s.parse().expect("--size"));
    let ice_code = Phase::Ice.code();
    each_default_segmentation(&args, |p, snr, smp, out, _| {
        let train = sample(preset_named(p), n, Some(snr), 2);
        let scale = 1.0
            / train
                .ct
                .grey
                .data
                .iter()
                .fold(0f32, |m, &v| m.max(v as f32))
                .max(1.0);
        let f_train = vec![train.ct.grey.data.mapv(|v| v as f32 * scale)];
        let f_eval = vec![smp.ct.grey.data.mapv(|v| v as f32 * scale)];
        let ice_train = train.ct.phases.data.mapv(|c| c == ice_code);
        let truth = &smp.ct.phases.data;
        for &r in &radii {
            let (w, rows) = fit(&f_train, &ice_train, &eligible(&train.ct.phases.data, r), r);
            let mut pred = apply(&f_eval, &w, r);
            let mut reach = r;
            let mut label = format!("oracle linear filter {}³", 2 * r + 1);
            if r2 > 0 {
                reach = r + r2;
                let c_train = stage2_channels(apply(&f_train, &w, r));
                let (w2, _) = fit(
                    &c_train,
                    &ice_train,
                    &eligible(&train.ct.phases.data, reach),
                    r2,
                );
                pred = apply(&stage2_channels(pred), &w2, r2);
                label += &format!(" + second stage {}³ on (y, clamp(y))", 2 * r2 + 1);
            }
            let ok_eval = eligible(truth, reach);
            // Thresholds 0.30, 0.32, …, 0.70; index 10 is ½.
            let thresholds: Vec<f32> = (0..21).map(|t| 0.3 + 0.02 * t as f32).collect();
            let mut wrong_at = vec![0u64; thresholds.len()];
            let (mut wrong_default, mut counted) = (0u64, 0u64);
            let ice_eval = truth.mapv(|c| c == ice_code);
            let (mut off_band_oracle, mut off_band_default) = (0u64, 0u64);
            for ((k, j, i), &good) in ok_eval.indexed_iter() {
                if !good {
                    continue;
                }
                let t = truth[[k, j, i]] == ice_code;
                for (w, &th) in wrong_at.iter_mut().zip(&thresholds) {
                    *w += ((pred[[k, j, i]] > th) != t) as u64;
                }
                wrong_default += ((out.phases.data[[k, j, i]] == ice_code) != t) as u64;
                if !in_band(&ice_eval, k, j, i) {
                    off_band_oracle += ((pred[[k, j, i]] > 0.5) != t) as u64;
                    off_band_default += ((out.phases.data[[k, j, i]] == ice_code) != t) as u64;
                }
                counted += 1;
            }
            let best = (0..thresholds.len()).min_by_key(|&t| wrong_at[t]).unwrap();
            let pct = |w: u64| 100.0 * w as f64 / counted as f64;
            println!(
                "| {p} snr {snr} / {label} (fitted on {rows} band voxels of seed 2) vs default, over {counted} voxels away from bubbles and border | {:.3} (best threshold {:.2}: {:.3}; outside the band {:.3}) | {:.3} (outside the band {:.3}) |",
                pct(wrong_at[10]),
                thresholds[best],
                pct(wrong_at[best]),
                pct(off_band_oracle),
                pct(wrong_default),
                pct(off_band_default),
            );
        }
    });
}
