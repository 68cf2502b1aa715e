//! Experiment: joint TV deconvolution model against the v2 pipeline (synthetic samples).
//!
//! ```text
//! cargo run --release -p snowpen-lab --example diag_joint -- [--size 128] [--snr 4] \
//!     [--presets rg,df,fc] [--rmin 0.25,0.5] [--iters 200] [--mm 2] [--oracle]
//! ```
//! `--oracle` replaces the estimated PSF, grey levels and v2 bubble phase by the generator's
//! values and the true bubble voxels (an upper bound on what the model can do; not a method).
//! Model (ice/liquid decision only; the bubbles are those of the v2 pipeline's own rules, i.e.
//! its phase-2 voxels, never the truth): `f ≈ K(a + Δ·u + (μ_b − a)·b)` with `K` the Gaussian
//! PSF estimated by v2, `a`/`Δ`/`μ_b` the liquid level, ice–liquid contrast and bubble level of
//! v2's grey-level model, `b` the v2 bubble phase (fixed) and `u ∈ [0,1]` (0 on `b`). With
//! `g = (f − a − (μ_b − a)·K b)/Δ` and `λ = SNR²` the energy divided by λ is
//! `J(u) = ½‖Ku − g‖² + β' Σ_e w_e |u_p − u_q|`, `β' = r_min/4` (the same cylinder-removal
//! radius as v2's `β = r_min·ΔD/2`, since a pure voxel's contrast is ΔD = λ/2).
//! Solved by the primal–dual method of Condat (2013) / Vũ (2013) (gradient step on the smooth
//! blurred data term, projection on the box, 13 Crofton dual variables), warm-started from the
//! v2 labelling. Outputs per sample:
//! - `joint ½`: `{u > ½}`;
//! - `joint MM k`: binary labellings by majorise–minimise of the *binary* blurred energy
//!   `J(x)`, x ∈ {0,1}: since ‖K‖ ≤ 1, `J(x) ≤ J(x₀) + ⟨K(Kx₀ − g), x − x₀⟩ + ½‖x − x₀‖²`,
//!   linear in binary x, so each step is `min Σ c_p x_p + β'·area(x)` with
//!   `c_p = [K(Kx₀ − g)]_p + ½ − x₀_p`, solved by the proven global minimiser
//!   (`minimise_binary_tv`); step 1 starts at x₀ = u (continuous), later steps at the previous
//!   labelling (then `J` cannot increase).

use ndarray::{Array3, Zip};
use rayon::prelude::*;
use snowpen_core::voxel::CROFTON_26;
use snowpen_core::{NoProgress, Phase};
use snowpen_segment::filter::{gaussian_filter, gaussian_filter_in_place};
use snowpen_segment::{minimise_binary_tv, TvOptions};
use snowpen_synth::SynthParams;

use snowpen_lab::segment::{
    accuracy_row, arg, cpu_seconds, each_default_segmentation, levels, preset_named,
};

/// Forward differences along the 13 Crofton directions: `(D u)_e,p = u_q − u_p`, q = p + e
/// (0 when q is outside).
struct Grid {
    dims: (usize, usize, usize),
}

impl Grid {
    fn neighbour(&self, z: usize, y: usize, x: usize, d: [isize; 3]) -> Option<usize> {
        let (nz, ny, nx) = self.dims;
        let (a, b, c) = (z as isize + d[0], y as isize + d[1], x as isize + d[2]);
        if a < 0 || b < 0 || c < 0 || a >= nz as isize || b >= ny as isize || c >= nx as isize {
            None
        } else {
            Some((a as usize * ny + b as usize) * nx + c as usize)
        }
    }

    /// `y_e += s·D(v)_e`, then clip to [−bound_e, bound_e].
    fn dual_step(&self, duals: &mut [Vec<f32>], v: &[f32], s: f32, bounds: &[f32]) {
        let (_, ny, nx) = self.dims;
        duals.par_iter_mut().enumerate().for_each(|(e, ye)| {
            let d = CROFTON_26[e].0;
            let bd = bounds[e];
            ye.par_chunks_mut(ny * nx)
                .enumerate()
                .for_each(|(z, plane)| {
                    for y in 0..ny {
                        for x in 0..nx {
                            let p = (z * ny + y) * nx + x;
                            let l = y * nx + x;
                            let diff = match self.neighbour(z, y, x, d) {
                                Some(q) => v[q] - v[p],
                                None => 0.0,
                            };
                            plane[l] = (plane[l] + s * diff).clamp(-bd, bd);
                        }
                    }
                });
        });
    }

    /// `(Dᵀ y)_p = Σ_e y_e,(p−e) − y_e,p` (gather form, parallel over planes).
    fn adjoint(&self, duals: &[Vec<f32>], out: &mut [f32]) {
        let (_, ny, nx) = self.dims;
        out.par_chunks_mut(ny * nx)
            .enumerate()
            .for_each(|(z, plane)| {
                for y in 0..ny {
                    for x in 0..nx {
                        let p = (z * ny + y) * nx + x;
                        let mut acc = 0.0f32;
                        for (e, (d, _)) in CROFTON_26.iter().enumerate() {
                            if self.neighbour(z, y, x, *d).is_some() {
                                acc -= duals[e][p];
                            }
                            let m = [-d[0], -d[1], -d[2]];
                            if let Some(q) = self.neighbour(z, y, x, m) {
                                acc += duals[e][q];
                            }
                        }
                        plane[y * nx + x] = acc;
                    }
                }
            });
    }

    /// Σ_e w_e |u_q − u_p| (f64, sequential order per direction).
    fn tv(&self, u: &[f32]) -> f64 {
        let (nz, ny, nx) = self.dims;
        let mut t = 0.0f64;
        for (d, w) in CROFTON_26.iter() {
            let mut s = 0.0f64;
            for z in 0..nz {
                for y in 0..ny {
                    for x in 0..nx {
                        if let Some(q) = self.neighbour(z, y, x, *d) {
                            s += (u[q] - u[(z * ny + y) * nx + x]).abs() as f64;
                        }
                    }
                }
            }
            t += w * s;
        }
        t
    }
}

fn blur(v: &Array3<f32>, s: f64) -> Array3<f32> {
    let mut o = v.clone();
    gaussian_filter_in_place(&mut o, s);
    o
}

/// ½‖Ku − g‖² + β' TV(u).
fn joint_energy(grid: &Grid, u: &Array3<f32>, g: &Array3<f32>, psf: f64, beta: f64) -> f64 {
    let ku = blur(u, psf);
    let data: f64 = Zip::from(&ku)
        .and(g)
        .fold(0.0f64, |a, &k, &g| a + 0.5 * ((k - g) as f64).powi(2));
    data + beta * grid.tv(u.as_slice().unwrap())
}

fn compose(ice: &Array3<bool>, bubble: &Array3<bool>) -> Array3<u8> {
    Zip::from(ice).and(bubble).map_collect(|&i, &b| {
        if b {
            Phase::Bubble.code()
        } else if i {
            Phase::Ice.code()
        } else {
            Phase::Pore.code()
        }
    })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let rmins: Vec<f64> = arg(&args, "--rmin")
        .unwrap_or("0.25".into())
        .split(',')
        .map(|s| s.parse().unwrap())
        .collect();
    let iters: usize = arg(&args, "--iters")
        .map(|s| s.parse().unwrap())
        .unwrap_or(200);
    let mm_steps: usize = arg(&args, "--mm").map(|s| s.parse().unwrap()).unwrap_or(2);
    each_default_segmentation(&args, |p, snr, smp, out, default_cpu_s| {
        let truth = &smp.ct.phases.data;
        let voxel_m = smp.ct.grey.voxel_size_m[0];
        let oracle = args.iter().any(|a| a == "--oracle");
        let sp = SynthParams::preset(preset_named(p));
        let psf = if oracle {
            sp.ct.psf_sigma_vox
        } else {
            out.summary.psf.sigma_vox.unwrap_or(0.0)
        };
        let lv = levels(out);
        let snr_est = lv.snr;
        let (a, mu_b) = (lv.liquid, lv.bubble);
        let delta = lv.ice - a;
        let (a, delta, mu_b) = if oracle {
            (
                sp.ct.grey_liquid as f32,
                sp.ct.grey_ice as f32 - sp.ct.grey_liquid as f32,
                Some(sp.ct.grey_bubble as f32),
            )
        } else {
            (a, delta, mu_b)
        };
        let bubble =
            if oracle { truth } else { &out.phases.data }.mapv(|ph| ph == Phase::Bubble.code());
        eprintln!(
                "{p} snr {snr}: psf {psf:.3}, snr est {snr_est:.2}, a {a:.0}, Δ {delta:.0}, bubble level {mu_b:?}, v2 iterations {}",
                out.summary.solver.max_iterations_used
            );
        for &rmin in &rmins {
            let c1 = cpu_seconds();
            let beta = rmin / 4.0;
            // g = (f − a − (μ_b − a) K b)/Δ.
            let f = gaussian_filter(smp.ct.grey.data.view(), 0.0);
            let kb = match mu_b {
                Some(_) => blur(&bubble.mapv(|b| b as u8 as f32), psf),
                None => Array3::zeros(f.dim()),
            };
            let db = mu_b.map(|m| m - a).unwrap_or(0.0);
            let g = Zip::from(&f)
                .and(&kb)
                .map_collect(|&f, &kb| (f - a - db * kb) / delta);
            let kg = blur(&g, psf);
            let grid = Grid { dims: f.dim() };
            let free = bubble.mapv(|b| !b);
            let mut u = out
                .phases
                .data
                .mapv(|ph| (ph == Phase::Ice.code()) as u8 as f32);
            let bounds: Vec<f32> = CROFTON_26.iter().map(|(_, w)| (beta * w) as f32).collect();
            let mut duals: Vec<Vec<f32>> = vec![vec![0.0f32; u.len()]; 13];
            // Condat–Vũ steps: 1/τ − σ‖D‖² ≥ L/2 with L = 1, ‖D‖² ≤ 36.
            let tau = 1.0f32;
            let sigma = 0.45f32 / 36.0;
            let mut dtv = vec![0.0f32; u.len()];
            let mut energies = Vec::new();
            for it in 0..iters {
                if it % 50 == 0 {
                    energies.push(joint_energy(&grid, &u, &g, psf, beta));
                }
                let mut grad = blur(&u, psf);
                gaussian_filter_in_place(&mut grad, psf);
                grid.adjoint(&duals, &mut dtv);
                let old = u.clone();
                let dims = u.dim();
                Zip::from(&mut u)
                    .and(&grad)
                    .and(&kg)
                    .and(&free)
                    .and(ndarray::ArrayView3::from_shape(dims, &dtv[..]).unwrap())
                    .par_for_each(|u, &kku, &kg, &fr, &dt| {
                        *u = if fr {
                            (*u - tau * (kku - kg + dt)).clamp(0.0, 1.0)
                        } else {
                            0.0
                        };
                    });
                let extrap = Zip::from(&u).and(&old).map_collect(|&a, &b| 2.0 * a - b);
                grid.dual_step(&mut duals, extrap.as_slice().unwrap(), sigma, &bounds);
            }
            energies.push(joint_energy(&grid, &u, &g, psf, beta));
            let c_joint = cpu_seconds() - c1;
            let xt = truth.mapv(|ph| (ph == Phase::Ice.code()) as u8 as f32);
            eprintln!(
                    "  r_min {rmin}: joint energy of the true labelling {:.1}, of the v2 labelling {:.1}",
                    joint_energy(&grid, &xt, &g, psf, beta),
                    energies[0]
                );
            let half = u.mapv(|v| v > 0.5);
            let frac_mid =
                u.iter().filter(|&&v| v > 0.05 && v < 0.95).count() as f64 / u.len() as f64;
            eprintln!(
                    "  r_min {rmin}: joint energy every 50 iterations {:?}; fraction of u in (0.05, 0.95) {:.4}",
                    energies.iter().map(|e| format!("{e:.1}")).collect::<Vec<_>>(),
                    frac_mid
                );
            accuracy_row(
                &format!("{p} snr {snr} / joint ½ (r_min {rmin}, {iters} it)"),
                &compose(&half, &bubble),
                truth,
                voxel_m,
                default_cpu_s + c_joint,
            );
            // Majorise–minimise on the binary blurred energy, proven minimiser per step.
            let mut x0 = u.clone();
            let mut c_mm = 0.0;
            for step in 1..=mm_steps {
                let c2 = cpu_seconds();
                let mut kkx = blur(&x0, psf);
                gaussian_filter_in_place(&mut kkx, psf);
                let cost = Zip::from(&kkx).and(&kg).and(&x0).and(&free).map_collect(
                    |&kk, &kg, &x, &fr| {
                        if fr {
                            kk - kg + 0.5 - x
                        } else {
                            10.0
                        }
                    },
                );
                let (ice, st) = minimise_binary_tv(
                    cost.view(),
                    beta as f32,
                    &TvOptions::default(),
                    &NoProgress,
                );
                let xf = ice.mapv(|b| b as u8 as f32);
                c_mm += cpu_seconds() - c2;
                let e = joint_energy(&grid, &xf, &g, psf, beta);
                eprintln!(
                        "  r_min {rmin}: MM step {step}: binary joint energy {e:.1}, solver iterations {}, gap {:.2e}",
                        st.max_iterations_used, st.max_gap_per_voxel
                    );
                accuracy_row(
                    &format!("{p} snr {snr} / joint MM {step} (r_min {rmin})"),
                    &compose(&ice, &bubble),
                    truth,
                    voxel_m,
                    default_cpu_s + c_joint + c_mm,
                );
                x0 = xf;
            }
        }
    });
}
