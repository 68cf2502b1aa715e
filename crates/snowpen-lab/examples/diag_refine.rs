//! Experiment (not part of the library): sub-voxel refinement of the segmented ice surface by a
//! Gauss–Newton fit of a smooth displacement field to the *blurred* image.
//!
//! ```text
//! cargo run --release -p snowpen-lab --example diag_refine -- [--size 128] [--snr 4] [--presets rg,df,fc] [--rho 1.0,1.5] [--rho0 1.0] [--iters 3]
//! ```
//! Start: the default pipeline's ice mask x₀ → signed distance φ (voxels, positive in ice, ±½ on
//! the voxels next to the surface), smoothed by a Gaussian `rho0` (removes the noise wiggles of
//! x₀, shrinks convex parts by ≈ rho0²·H). Forward model of the image: `K * (a + Δ·H(φ) +
//! (μ_b − a)·B)` with K the Gaussian PSF estimated by the pipeline, a / Δ / μ_b the liquid level,
//! ice–liquid contrast and bubble level of its grey-level model, B its bubble phase (fixed), and
//! H a smoothed step whose derivative is the unit triangle of half-width 1 voxel. One
//! Gauss–Newton step for a displacement δ of the level set that is constant over a Gaussian
//! patch of radius `rho`: δ = G_ρ*(Δ·s·K*r) / G_ρ*(Δ²·s·K*K*s) with s = H'(φ) and r the
//! residual; φ += δ (clamped to ±1 voxel per step); `iters` steps. Ice = {φ > 0} outside B.

use ndarray::{Array3, Zip};
use snowpen_core::voxel::{edt, Outside};
use snowpen_segment::filter::gaussian_filter_in_place;

use snowpen_lab::segment::{
    accuracy_row, arg, cpu_seconds, each_default_segmentation, levels, numbers,
};

fn smooth_step(phi: f32) -> f32 {
    if phi <= -1.0 {
        0.0
    } else if phi <= 0.0 {
        0.5 * (phi + 1.0) * (phi + 1.0)
    } else if phi < 1.0 {
        1.0 - 0.5 * (1.0 - phi) * (1.0 - phi)
    } else {
        1.0
    }
}

fn blurred(a: &Array3<f32>, sigma: f64) -> Array3<f32> {
    let mut b = a.clone();
    gaussian_filter_in_place(&mut b, sigma);
    b
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let rhos = numbers(&arg(&args, "--rho").unwrap_or("1.0,1.5".into()));
    let rho0s = numbers(&arg(&args, "--rho0").unwrap_or("1.0".into()));
    let iters: usize = arg(&args, "--iters").map_or(3, |s| s.parse().unwrap());
    each_default_segmentation(&args, |p, snr, smp, out, _default_cpu_s| {
        let truth = &smp.ct.phases.data;
        let voxel_m = smp.ct.grey.voxel_size_m[0];
        let lv = levels(out);
        let (psf, _, liquid, mu_b, delta) = lv.forward();
        let f = smp.ct.grey.data.mapv(|v| v as f32);
        let bubble = out.phases.data.mapv(|v| v == 2);
        // `--from-truth`: start from the true ice (tests the forward model's own bias).
        let start = if args.iter().any(|a| a == "--from-truth") {
            truth
        } else {
            &out.phases.data
        };
        let ice0 = start.mapv(|v| v == 1);
        let not_ice = ice0.mapv(|v| !v);
        let d_in = edt(ice0.view(), [1.0; 3], Outside::Foreground);
        let d_out = edt(not_ice.view(), [1.0; 3], Outside::Foreground);
        let sdf = Zip::from(&ice0)
            .and(&d_in)
            .and(&d_out)
            .map_collect(|&i, &a, &b| {
                if i {
                    (a - 0.5).min(4.0)
                } else {
                    -(b - 0.5).min(4.0)
                }
            });
        for &rho0 in &rho0s {
            for &rho in &rhos {
                let c1 = cpu_seconds();
                let mut phi = blurred(&sdf, rho0);
                if args.iter().any(|a| a == "--correct-start") {
                    // The smoothed signed distance keeps |∇φ| = 1: no edge-width rescaling.
                    snowpen_segment::curvature::correct_smoothing_bias(
                        &mut phi,
                        rho0 * rho0,
                        1e9,
                        1.5,
                    );
                }
                // Planar-surface value of G_ρ * (Δ² s K*K*s) at the surface, for the ridge.
                let planar =
                    0.282 * (delta as f64).powi(2) / (2.0 * std::f64::consts::PI).sqrt() / rho;
                let ridge = (0.05 * planar) as f32;
                for _ in 0..iters {
                    let model = Zip::from(&phi).and(&bubble).map_collect(|&ph, &b| {
                        if b {
                            mu_b
                        } else {
                            liquid + delta * smooth_step(ph)
                        }
                    });
                    let pred = blurred(&model, psf);
                    let r = &f - &pred;
                    let kr = blurred(&r, psf);
                    let s = phi.mapv(|ph| (1.0 - ph.abs()).max(0.0));
                    let kks = blurred(&blurred(&s, psf), psf);
                    let mut num = Zip::from(&s).and(&kr).map_collect(|&s, &k| delta * s * k);
                    let mut den = Zip::from(&s)
                        .and(&kks)
                        .map_collect(|&s, &k| delta * delta * s * k);
                    gaussian_filter_in_place(&mut num, rho);
                    gaussian_filter_in_place(&mut den, rho);
                    Zip::from(&mut phi)
                        .and(&num)
                        .and(&den)
                        .for_each(|ph, &nu, &de| {
                            *ph += (nu / (de + ridge)).clamp(-1.0, 1.0);
                        });
                }
                let phases = Zip::from(&phi).and(&bubble).map_collect(|&ph, &b| {
                    if b {
                        2u8
                    } else if ph > 0.0 {
                        1
                    } else {
                        0
                    }
                });
                accuracy_row(
                    &format!("{p} snr {snr} / refine rho0 {rho0} rho {rho} iters {iters}"),
                    &phases,
                    truth,
                    voxel_m,
                    cpu_seconds() - c1,
                );
            }
        }
    });
}
