//! Experiment (not part of the library): non-local means (NL-means) denoising in place of the
//! Gaussian data smoothing.
//!
//! ```text
//! cargo run --release -p snowpen-lab --example diag_nlm -- [--size 128] [--snr 4] [--presets rg,df,fc] [--h 0.3,0.5] [--patch 2] [--search 2] [--order before,after]
//! ```
//! NL-means (Buades, Coll & Morel 2005): every voxel becomes the weighted mean of the voxels of
//! its search cube (half-width `--search`), weighted by `exp(−max(d² − 2σ², 0)/h²)` with d² the
//! mean squared difference of the two patches (cubes of half-width `--patch`), σ the noise of
//! the image being filtered and `h = --h × σ`; the voxel itself gets the largest weight of
//! the others. `before`: NL-means on the raw image (white noise σ from the default run's
//! grey-level model and SNR estimate), then Van Cittert with the default run's PSF estimate.
//! `after`: Van Cittert first, then NL-means with σ × `noise_gain`. The result is segmented by
//! `run` with every pre-processing off (`psf = off`, no smoothing, no correction), so the rows
//! compare the denoiser alone against the default pipeline's first row.

use ndarray::{Array3, Axis, Zip};
use rayon::prelude::*;
use snowpen_segment::deblur::{noise_gain, van_cittert};

use snowpen_lab::segment::{
    accuracy_row, arg, cpu_seconds, each_default_segmentation, levels, numbers,
    segment_preprocessed,
};

/// Running mean over a window of half-width `r` along `axis` (borders replicated), in place.
fn box_mean_along(a: &mut Array3<f32>, axis: usize, r: usize) {
    if r == 0 {
        return;
    }
    let n = a.len_of(Axis(axis));
    let w = (2 * r + 1) as f32;
    // Parallel over an axis other than `axis`.
    let outer = if axis == 0 { 1 } else { 0 };
    a.axis_iter_mut(Axis(outer))
        .into_par_iter()
        .for_each(|mut plane| {
            let inner_axis = if axis > outer { axis - 1 } else { axis };
            let mut buf = vec![0f32; n];
            for mut lane in plane.lanes_mut(Axis(inner_axis)) {
                for (b, v) in buf.iter_mut().zip(lane.iter()) {
                    *b = *v;
                }
                let at = |i: isize| buf[i.clamp(0, n as isize - 1) as usize];
                let mut s: f32 = (-(r as isize)..=r as isize).map(at).sum();
                for i in 0..n {
                    lane[i] = s / w;
                    s += at(i as isize + r as isize + 1) - at(i as isize - r as isize);
                }
            }
        });
}

/// NL-means of `f` (module docs) with noise σ `sigma`, filter parameter `h` (grey units).
fn nl_means(f: &Array3<f32>, sigma: f32, h: f32, patch: usize, search: usize) -> Array3<f32> {
    let (nz, ny, nx) = f.dim();
    let mut num = Array3::<f32>::zeros(f.dim());
    let mut den = Array3::<f32>::zeros(f.dim());
    let mut wmax = Array3::<f32>::zeros(f.dim());
    let mut d2 = Array3::<f32>::zeros(f.dim());
    let s = search as isize;
    let floor = 2.0 * sigma * sigma;
    let inv_h2 = 1.0 / (h * h);
    let c = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    for dz in -s..=s {
        for dy in -s..=s {
            for dx in -s..=s {
                if (dz, dy, dx) == (0, 0, 0) {
                    continue;
                }
                let shifted = |k: usize, j: usize, i: usize| {
                    f[[
                        c(k as isize + dz, nz),
                        c(j as isize + dy, ny),
                        c(i as isize + dx, nx),
                    ]]
                };
                d2.axis_iter_mut(Axis(0))
                    .into_par_iter()
                    .enumerate()
                    .for_each(|(k, mut plane)| {
                        for ((j, i), v) in plane.indexed_iter_mut() {
                            let d = f[[k, j, i]] - shifted(k, j, i);
                            *v = d * d;
                        }
                    });
                for ax in 0..3 {
                    box_mean_along(&mut d2, ax, patch);
                }
                Zip::indexed(&mut num)
                    .and(&mut den)
                    .and(&mut wmax)
                    .and(&d2)
                    .par_for_each(|(k, j, i), n, d, m, &q| {
                        let w = (-(q - floor).max(0.0) * inv_h2).exp();
                        *n += w * shifted(k, j, i);
                        *d += w;
                        *m = m.max(w);
                    });
            }
        }
    }
    let mut out = f.clone();
    Zip::from(&mut out)
        .and(&num)
        .and(&den)
        .and(&wmax)
        .par_for_each(|o, &n, &d, &m| {
            let m = if m > 0.0 { m } else { 1.0 };
            *o = (n + m * *o) / (d + m);
        });
    out
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let hs = numbers(&arg(&args, "--h").unwrap_or("0.3,0.5".into()));
    let patch: usize = arg(&args, "--patch").map_or(2, |s| s.parse().expect("--patch"));
    let search: usize = arg(&args, "--search").map_or(2, |s| s.parse().expect("--search"));
    let orders = arg(&args, "--order").unwrap_or("before,after".into());
    each_default_segmentation(&args, |p, snr, smp, out, _| {
        let truth = &smp.ct.phases.data;
        let voxel_m = smp.ct.grey.voxel_size_m[0];
        let psf = out.summary.psf.sigma_vox.unwrap_or(0.0);
        let lv = levels(out);
        let sigma_n = ((lv.liquid - lv.ice).abs() as f64 / lv.snr) as f32;
        let raw = smp.ct.grey.data.mapv(|v| v as f32);
        for order in orders.split(',') {
            for &hf in &hs {
                let c1 = cpu_seconds();
                let u = match order {
                    "before" => {
                        let d = nl_means(&raw, sigma_n, hf as f32 * sigma_n, patch, search);
                        van_cittert(d.view(), psf, 2)
                    }
                    "after" => {
                        let v = van_cittert(raw.view(), psf, 2);
                        let s = sigma_n * noise_gain(psf, 2, 0.0) as f32;
                        nl_means(&v, s, hf as f32 * s, patch, search)
                    }
                    other => panic!("unknown --order {other} (before, after)"),
                };
                let seg = segment_preprocessed(u, voxel_m);
                accuracy_row(
                    &format!(
                        "{p} snr {snr} / NL-means {order} h {hf} patch {patch} search {search}"
                    ),
                    &seg.phases.data,
                    truth,
                    voxel_m,
                    cpu_seconds() - c1,
                );
            }
        }
    });
}
