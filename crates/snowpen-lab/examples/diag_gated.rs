//! Experiment (not part of the library): tangential (level-set mean-curvature) diffusion of the
//! data image, gated off where the surface is strongly curved, with its displacement undone.
//!
//! ```text
//! cargo run --release -p snowpen-lab --example diag_gated -- [--size 128] [--snr 4] [--presets rg,df,fc] [--sigma-t 1,1.5] [--kappa0 0.2,0.4] [--strength 1,0.8]
//! ```
//! The data image of the default pipeline is rebuilt from public pieces (Van Cittert with the
//! estimated PSF, the automatic smoothing σ_ds of the default run), then: `u_t = g·(Δu − u_nn)`
//! for a time σ_t²/2 with the gate `g = 1/(1 + (κ/κ₀)²)`, κ = κ₁ + κ₂ of the level sets of `u`
//! smoothed by 1.5 voxel (fixed during the flow), and the displacement `(σ_ds² + g·σ_t²)·H`
//! undone by the tangential-Laplacian correction. The result is segmented by `run` with every
//! pre-processing off (`psf = off`, no smoothing, no correction). `ungated` rows use g = 1; the
//! `rebuilt` row (σ_t = 0) checks the path against the default; `--strength` adds `rebuilt` rows
//! with the undone displacement scaled by that factor (1 = the library's correction).

use ndarray::{Array3, Axis};
use rayon::prelude::*;
use snowpen_segment::deblur::van_cittert;
use snowpen_segment::filter::gaussian_filter_in_place;

use snowpen_lab::segment::{
    accuracy_row, arg, cpu_seconds, each_default_segmentation, levels, numbers,
    segment_preprocessed, tangential_laplacian_at,
};

fn smoothed(a: &Array3<f32>, s: f64) -> Array3<f32> {
    let mut b = a.clone();
    gaussian_filter_in_place(&mut b, s);
    b
}

/// One pass `out[p] = f(p)` over all voxels, parallel over z-planes.
fn map_indexed(
    dim: (usize, usize, usize),
    f: impl Fn(usize, usize, usize) -> f32 + Sync,
) -> Array3<f32> {
    let mut out = Array3::<f32>::zeros(dim);
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(k, mut plane)| {
            for ((j, i), v) in plane.indexed_iter_mut() {
                *v = f(k, j, i);
            }
        });
    out
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let sigmas = numbers(&arg(&args, "--sigma-t").unwrap_or("1,1.5".into()));
    let kappas = numbers(&arg(&args, "--kappa0").unwrap_or("0.2,0.4".into()));
    let strengths = numbers(&arg(&args, "--strength").unwrap_or("1".into()));
    each_default_segmentation(&args, |p, snr, smp, out, _| {
        let truth = &smp.ct.phases.data;
        let voxel_m = smp.ct.grey.voxel_size_m[0];
        let psf = out.summary.psf.sigma_vox.unwrap_or(0.0);
        let ds = out.summary.psf.data_smoothing_sigma_vox;
        let mut base = van_cittert(smp.ct.grey.data.view(), psf, 2);
        gaussian_filter_in_place(&mut base, ds);
        let lv = levels(out);
        let contrast = (lv.liquid - lv.ice).abs();
        let eps2 = (0.05 * contrast).powi(2);
        // Curvature of the level sets of the smoothed data image, positive where ice (darker
        // than the liquid) is convex: κ of −u.
        let sm = smoothed(&base, 1.5);
        let kappa = map_indexed(base.dim(), |k, j, i| {
            let (t, g) = tangential_laplacian_at(&sm, k, j, i, 0.0);
            if g < 0.02 * contrast {
                0.0
            } else {
                t / g
            }
        });
        let mut cases: Vec<(String, f64, Option<f64>, f64)> =
            vec![("rebuilt".into(), 0.0, None, 1.0)];
        for &s in strengths.iter().filter(|&&s| s != 1.0) {
            cases.push((format!("rebuilt, correction × {s}"), 0.0, None, s));
        }
        for &st in &sigmas {
            cases.push((format!("ungated σ_t {st}"), st, None, 1.0));
            for &k0 in &kappas {
                cases.push((format!("gated σ_t {st} κ₀ {k0}"), st, Some(k0), 1.0));
            }
        }
        for (label, st, k0, strength) in cases {
            let c1 = cpu_seconds();
            let gate = kappa.mapv(|k| match k0 {
                Some(k0) => 1.0 / (1.0 + (k / k0 as f32).powi(2)),
                None => 1.0,
            });
            let mut u = base.clone();
            let time = 0.5 * st * st;
            if time > 0.0 {
                let steps = (time / 0.15).ceil() as usize;
                let dt = (time / steps as f64) as f32;
                for _ in 0..steps {
                    let src = u.clone();
                    let upd = map_indexed(u.dim(), |k, j, i| {
                        dt * gate[[k, j, i]] * tangential_laplacian_at(&src, k, j, i, eps2).0
                    });
                    u += &upd;
                }
            }
            // Undo the displacement (σ_ds² + g σ_t²) H; edge variance σ_ds² (the flow does not
            // widen edges); curvature measured at σ_c = 1.5 as in the library.
            let e2 = (ds * ds).max(0.25);
            let ratio = ((e2 + 2.25) / e2).sqrt() as f32;
            let su = smoothed(&u, 1.5);
            let corr = map_indexed(u.dim(), |k, j, i| {
                let m2 = (ds * ds) as f32 + gate[[k, j, i]] * (st * st) as f32;
                -0.5 * strength as f32 * m2 * ratio * tangential_laplacian_at(&su, k, j, i, 0.0).0
            });
            u += &corr;
            let seg = segment_preprocessed(u, voxel_m);
            accuracy_row(
                &format!("{p} snr {snr} / {label}"),
                &seg.phases.data,
                truth,
                voxel_m,
                cpu_seconds() - c1,
            );
        }
    });
}
