//! CT forward model: air bubbles in the impregnated pore space, grey levels, Gaussian PSF,
//! Gaussian noise, u16 output.
//!
//! 1. Phases: ice from the microstructure; spherical air bubbles are placed by random sequential
//!    addition at random pore voxels (ChaCha8 stream 1 of the seed) wherever the pore distance
//!    map allows a ball of radius `r + ct.bubble_ice_gap_vox + 1` voxels, so at least
//!    `bubble_ice_gap_vox` liquid voxels separate a bubble from the ice along every axis; bubbles
//!    keep one voxel from each other. Everything else is impregnation liquid.
//! 2. Grey image: phase levels, then the separable Gaussian PSF (σ = `psf_sigma_vox`, edges
//!    replicated), then additive Gaussian noise of standard deviation
//!    `σ_noise = |grey_liquid − grey_ice| / snr` (z slice k draws from ChaCha8 stream 1000 + k, so
//!    the result does not depend on the thread count), rounded and clamped to 0..=65535.

use ndarray::{Array3, Axis};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, LogNormal, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use snowpen_core::voxel::{edt, offset_voxel, Outside};
use snowpen_core::{Phase, Volume};

use crate::blur::gaussian_blur;
use crate::{CtParams, Microstructure, SynthError, ValidSynthParams};

/// One air bubble.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bubble {
    /// Centre `[x, y, z]` \[m\] (a voxel centre).
    pub center_m: [f64; 3],
    /// Radius \[m\]: voxels whose centre is within this distance of the centre are bubble.
    pub radius_m: f64,
}

/// Summary of the CT simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CtReport {
    /// Pore voxels (liquid + bubble).
    pub pore_voxels: u64,
    /// Bubble voxels.
    pub bubble_voxels: u64,
    /// Bubble voxels / pore voxels (target: `ct.bubble_pore_fraction`; lower if the pore space
    /// has no room left).
    pub bubble_pore_fraction: f64,
    /// Standard deviation of the added noise \[grey levels\] (0 without noise).
    pub noise_sigma: f64,
}

/// Simulated CT scan of a microstructure.
#[derive(Debug, Clone)]
pub struct CtScan {
    /// True phases (u8 codes of [`Phase`]: 0 pore liquid, 1 ice, 2 air bubble).
    pub phases: Volume<u8>,
    /// Simulated grey-level image.
    pub grey: Volume<u16>,
    /// Bubbles placed.
    pub bubbles: Vec<Bubble>,
    /// Summary.
    pub report: CtReport,
}

/// Places bubbles and renders the grey image of `micro` with `params.ct` and `params.seed`.
pub fn simulate_ct(
    micro: &Microstructure,
    params: &ValidSynthParams,
) -> Result<CtScan, SynthError> {
    let (phases, bubbles) = place_bubbles(&micro.ice, &params.ct, params.seed);
    let grey = render_grey(&phases, &params.ct, params.seed)?;
    let pore_voxels = phases
        .data
        .iter()
        .filter(|&&p| p != Phase::Ice.code())
        .count() as u64;
    let bubble_voxels = phases
        .data
        .iter()
        .filter(|&&p| p == Phase::Bubble.code())
        .count() as u64;
    Ok(CtScan {
        phases,
        grey,
        bubbles,
        report: CtReport {
            pore_voxels,
            bubble_voxels,
            bubble_pore_fraction: if pore_voxels > 0 {
                bubble_voxels as f64 / pore_voxels as f64
            } else {
                0.0
            },
            noise_sigma: noise_sigma(&params.ct),
        },
    })
}

fn noise_sigma(ct: &CtParams) -> f64 {
    match ct.snr {
        Some(snr) => (ct.grey_liquid as f64 - ct.grey_ice as f64).abs() / snr,
        None => 0.0,
    }
}

/// Phase grid of an ice mask (1 = ice) with air bubbles placed in the pore space.
pub fn place_bubbles(ice: &Volume<u8>, ct: &CtParams, seed: u64) -> (Volume<u8>, Vec<Bubble>) {
    let (nz, ny, nx) = ice.data.dim();
    let voxel_m = ice.voxel_size_m[0];
    let mut phases = ice.data.mapv(|v| {
        if v > 0 {
            Phase::Ice.code()
        } else {
            Phase::Pore.code()
        }
    });
    let pore_voxels = phases.iter().filter(|&&p| p == Phase::Pore.code()).count() as u64;
    let target = (ct.bubble_pore_fraction * pore_voxels as f64).round() as u64;
    let mut bubbles = Vec::new();
    if target == 0 {
        return (ice.map_like(phases).expect("same shape"), bubbles);
    }
    let pore = phases.mapv(|p| p == Phase::Pore.code());
    let dist = edt(pore.view(), [1.0; 3], Outside::Foreground);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    let r_mean = ct.mean_bubble_radius_um * 1e-6 / voxel_m;
    let sigma_ln = (1.0f64 + 0.09).ln().sqrt();
    let dist_r = LogNormal::new(r_mean.ln() - 0.5 * sigma_ln * sigma_ln, sigma_ln).expect("finite");
    let expected = target as f64 / (4.0 / 3.0 * std::f64::consts::PI * r_mean.powi(3));
    let max_attempts = 2000 + (400.0 * expected) as u64;
    let mut placed = 0u64;
    let mut attempts = 0u64;
    while placed < target && attempts < max_attempts {
        attempts += 1;
        let c = [
            rng.gen_range(0..nz),
            rng.gen_range(0..ny),
            rng.gen_range(0..nx),
        ];
        let r: f64 = dist_r.sample(&mut rng).clamp(1.0, 3.0 * r_mean);
        if (dist[c] as f64) < r + ct.bubble_ice_gap_vox + 1.0 {
            continue;
        }
        // Keep one voxel between bubbles.
        let reach = (r + 1.0).ceil() as isize;
        let mut free = true;
        let mut cells = Vec::new();
        'scan: for dk in -reach..=reach {
            for dj in -reach..=reach {
                for di in -reach..=reach {
                    let Some(q) = offset_voxel((nz, ny, nx), c, [dk, dj, di]) else {
                        continue;
                    };
                    let d2 = (dk * dk + dj * dj + di * di) as f64;
                    if d2 <= (r + 1.0) * (r + 1.0) && phases[q] == Phase::Bubble.code() {
                        free = false;
                        break 'scan;
                    }
                    if d2 <= r * r {
                        cells.push(q);
                    }
                }
            }
        }
        if !free {
            continue;
        }
        for q in &cells {
            phases[*q] = Phase::Bubble.code();
        }
        placed += cells.len() as u64;
        bubbles.push(Bubble {
            center_m: ice.voxel_center_m(c[0], c[1], c[2]),
            radius_m: r * voxel_m,
        });
    }
    (ice.map_like(phases).expect("same shape"), bubbles)
}

/// Grey image of a phase grid: levels, Gaussian PSF, noise (see the module docs).
pub fn render_grey(
    phases: &Volume<u8>,
    ct: &CtParams,
    seed: u64,
) -> Result<Volume<u16>, SynthError> {
    let level = |p: u8| -> f32 {
        match p {
            1 => ct.grey_ice as f32,
            2 => ct.grey_bubble as f32,
            _ => ct.grey_liquid as f32,
        }
    };
    let grey = phases.data.mapv(level);
    let mut grey = gaussian_blur(&grey, ct.psf_sigma_vox);
    let sigma = noise_sigma(ct);
    if sigma > 0.0 {
        grey.axis_iter_mut(Axis(0))
            .into_par_iter()
            .enumerate()
            .for_each(|(k, mut slice)| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(1000 + k as u64);
                for v in slice.iter_mut() {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    *v += (sigma * z) as f32;
                }
            });
    }
    let out: Array3<u16> = grey.mapv(|v| v.round().clamp(0.0, 65535.0) as u16);
    Ok(phases.map_like(out)?)
}
