//! Experiment (not part of the library): does the exact blurred forward model, with a
//! curvature-compensated area prior, move the default segmentation towards the truth?
//!
//! ```text
//! cargo run --release -p snowpen-lab --example diag_icm -- [--size 128] [--snr 4] [--presets rg,df,fc] [--beta 0.1,0.3] [--sweeps 4] [--kappa-sigma 2]
//! ```
//! Energy over the binary ice labels x (bubble voxels of the default result fixed):
//! `J(x) = ½‖K(a + Δx + (μ_b − a)B) − f‖²/σ_n² + β·(Crofton area(x) − Σ_p κ_p x_p)`, with K the
//! Gaussian PSF estimated by the pipeline, a / Δ / μ_b / σ_n from its grey-level model and SNR
//! estimate, and κ_p = κ₁ + κ₂ of the ½-level set of the default ice mask smoothed by
//! `--kappa-sigma` (so the area prior does not pull on the smooth shape, only on wiggles;
//! `--no-kappa` for the plain area prior). Minimised by iterated conditional modes from the
//! default labelling: raster sweeps over the interface voxels (a 26-neighbour differs), each voxel
//! flipped when that lowers J (exact change of the blurred data term, residual updated).

use ndarray::{Array3, Zip};
use snowpen_core::voxel::CROFTON_26;
use snowpen_segment::filter::{gaussian_filter_in_place, kernel};

use snowpen_lab::segment::{
    accuracy_row, arg, cpu_seconds, each_default_segmentation, levels, numbers,
    tangential_laplacian_at,
};

/// κ₁ + κ₂ of the level sets of `a` (positive where the higher values are convex), 0 where the
/// gradient is below `min_gradient`, clamped to ±`max_abs`.
fn curvature_sum(a: &Array3<f32>, min_gradient: f32, max_abs: f32) -> Array3<f32> {
    let (nz, ny, nx) = a.dim();
    Array3::from_shape_fn((nz, ny, nx), |(k, j, i)| {
        if k == 0 || j == 0 || i == 0 || k + 1 == nz || j + 1 == ny || i + 1 == nx {
            return 0.0;
        }
        let (t, g) = tangential_laplacian_at(a, k, j, i, 0.0);
        if g < min_gradient {
            return 0.0;
        }
        (-t / g).clamp(-max_abs, max_abs)
    })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let betas = numbers(&arg(&args, "--beta").unwrap_or("0.1,0.3".into()));
    let sweeps: usize = arg(&args, "--sweeps").map_or(4, |s| s.parse().unwrap());
    let kappa_sigma: f64 = arg(&args, "--kappa-sigma").map_or(2.0, |s| s.parse().unwrap());
    let use_kappa = !args.iter().any(|a| a == "--no-kappa");
    each_default_segmentation(&args, |p, snr, smp, out, _default_cpu_s| {
        let truth = &smp.ct.phases.data;
        let voxel_m = smp.ct.grey.voxel_size_m[0];
        let lv = levels(out);
        let (psf, ice_mu, liquid, mu_b, delta) = lv.forward();
        let sigma_n = delta.abs() / lv.snr as f32;
        let inv_var = 1.0 / (sigma_n * sigma_n);
        let f = smp.ct.grey.data.mapv(|v| v as f32);
        let bubble = out.phases.data.mapv(|v| v == 2);
        let x0 = out.phases.data.mapv(|v| v == 1);
        let mut smooth_x = x0.mapv(|v| v as u8 as f32);
        gaussian_filter_in_place(&mut smooth_x, kappa_sigma);
        let kappa = if use_kappa {
            curvature_sum(&smooth_x, 0.02, 1.5)
        } else {
            Array3::zeros(x0.dim())
        };
        // 3-D PSF kernel (outer product of the sampled 1-D Gaussian of the filter).
        let k1 = kernel(psf);
        let r = (k1.len() / 2) as isize;
        let mut offsets = Vec::new();
        for dz in -r..=r {
            for dy in -r..=r {
                for dx in -r..=r {
                    let w = k1[(dz + r) as usize] * k1[(dy + r) as usize] * k1[(dx + r) as usize];
                    offsets.push((dz, dy, dx, w));
                }
            }
        }
        let kk: f32 = offsets.iter().map(|o| o.3 * o.3).sum();
        let (nz, ny, nx) = x0.dim();
        for &beta in &betas {
            let c1 = cpu_seconds();
            let mut x = x0.clone();
            let model = Zip::from(&x).and(&bubble).map_collect(|&xi, &b| {
                if b {
                    mu_b
                } else if xi {
                    ice_mu
                } else {
                    liquid
                }
            });
            let mut e = model;
            gaussian_filter_in_place(&mut e, psf);
            e -= &f;
            let b = beta as f32;
            let margin = r as usize + 1;
            for sweep in 0..sweeps {
                let mut flips = 0u64;
                for k in margin..nz - margin {
                    for j in margin..ny - margin {
                        for i in margin..nx - margin {
                            if bubble[[k, j, i]] {
                                continue;
                            }
                            let old = x[[k, j, i]];
                            let mut d_area = 0.0f32;
                            let mut interface = false;
                            for &(o, w) in CROFTON_26.iter() {
                                for sgn in [-1isize, 1] {
                                    let q = [
                                        (k as isize + sgn * o[0]) as usize,
                                        (j as isize + sgn * o[1]) as usize,
                                        (i as isize + sgn * o[2]) as usize,
                                    ];
                                    if x[q] == old {
                                        d_area += w as f32;
                                    } else {
                                        d_area -= w as f32;
                                        interface = true;
                                    }
                                }
                            }
                            if !interface {
                                continue;
                            }
                            let s = if old { -1.0f32 } else { 1.0 };
                            let mut ke = 0.0f32;
                            for &(dz, dy, dx, w) in &offsets {
                                ke += w * e[[
                                    (k as isize + dz) as usize,
                                    (j as isize + dy) as usize,
                                    (i as isize + dx) as usize,
                                ]];
                            }
                            let d_data = (s * delta * ke + 0.5 * delta * delta * kk) * inv_var;
                            let d_prior = b * d_area - b * kappa[[k, j, i]] * s;
                            if d_data + d_prior < 0.0 {
                                x[[k, j, i]] = !old;
                                flips += 1;
                                for &(dz, dy, dx, w) in &offsets {
                                    e[[
                                        (k as isize + dz) as usize,
                                        (j as isize + dy) as usize,
                                        (i as isize + dx) as usize,
                                    ]] += s * delta * w;
                                }
                            }
                        }
                    }
                }
                let phases =
                    Zip::from(&x).and(&bubble).map_collect(
                        |&xi, &bb| {
                            if bb {
                                2u8
                            } else {
                                xi as u8
                            }
                        },
                    );
                accuracy_row(
                    &format!(
                        "{p} snr {snr} / ICM β {beta} κ {use_kappa} sweep {} ({flips} flips)",
                        sweep + 1
                    ),
                    &phases,
                    truth,
                    voxel_m,
                    cpu_seconds() - c1,
                );
            }
        }
    });
}
