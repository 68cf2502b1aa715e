//! Air bubbles in impregnated samples: bubble cores, the partial-volume rule and the bubble phase.
//!
//! Rules (documented in `docs/segmentation.md`):
//! 1. **Cores.** After a Gaussian pre-smoothing (σ = `bubble_smoothing_sigma_vox`), a voxel is a
//!    *bubble core* voxel if its smoothed grey lies more than `bubble_core_threshold_std`
//!    standard deviations (of the smoothed image), and at least
//!    [`BUBBLE_CORE_MIN_DEPTH_FRACTION`] of the ice/liquid contrast, below the ice mean — dark enough that it is
//!    not ice, even when a small bubble's blurred centre never reaches the bubble grey level —
//!    and a *liquid core* voxel if its most probable class is liquid. Bubble cores are
//!    26-connected components of at least `bubble_min_voxels` voxels (smaller ones are noise).
//!    Their data term is set to `+ΔD` (pore).
//! 2. **Partial volume.** On a bubble/liquid interface the blurred grey level passes through the
//!    ice level. A voxel that is neither core, with the nearest bubble core voxel `b` at distance
//!    `d_b`, and some liquid core voxel `l` at distance `d_l` with `d_b + d_l ≤ gap` and the
//!    angle b–p–l above 135° (p lies between them), is a mixture voxel: its data term is set to
//!    `+ΔD` (favouring pore). A voxel at a bubble–ice–liquid contact line has `b` and `l` at
//!    about 90° and keeps its data term.
//! 3. **Shell remnants.** After the minimisation, an ice component (26-connected) lying entirely
//!    within `partial_volume_gap_vox` of a bubble core is a remnant of the partial-volume shell
//!    (real ice touching a bubble extends far beyond it) and becomes pore.
//! 4. **Bubble phase.** After the ice/pore minimisation, pore voxels within
//!    `bubble_dilation_vox` of a bubble core are bubble (phase 2); other pore voxels are liquid.

use ndarray::{Array3, Axis, Zip};
use rayon::prelude::*;
use snowpen_core::voxel::{edt, label_components, Connectivity, Outside};

use crate::mixture::{ClassRole, GreyModel};

/// Smallest depth of the bubble-core threshold below the ice mean, as a fraction of the
/// ice/liquid contrast (matters only for nearly noise-free images: at SNR ≤ 8 the
/// `bubble_core_threshold_std` term is larger).
pub const BUBBLE_CORE_MIN_DEPTH_FRACTION: f64 = 0.04;

/// The same floor when the cores are found on the deblurred, curvature-corrected image
/// (`bubble_cores_from_deblurred`): there the correction darkens the flat-bottomed centres of
/// isolated dark ice grains (a 7-voxel ball at SNR 8 gave three false cores with the 4 % floor),
/// while the bubbles themselves come out near their true level, far below.
pub const DEBLURRED_CORE_MIN_DEPTH_FRACTION: f64 = 0.15;

/// Bubble and liquid cores of an impregnated sample.
pub(crate) struct Cores {
    /// Kept bubble core voxels.
    pub bubble: Array3<bool>,
    /// Liquid core voxels.
    pub liquid: Array3<bool>,
    /// Number of kept bubble components.
    pub n_bubbles: u32,
}

/// Rule 1 on a pre-smoothed volume.
/// Consumes `smoothed` so that it is freed before the component labelling (peak memory).
pub(crate) fn find_cores(
    smoothed: Array3<f32>,
    model: &GreyModel,
    min_voxels: u32,
    threshold_std: f64,
    min_depth_fraction: f64,
) -> Cores {
    let mut bubble = Array3::from_elem(smoothed.dim(), false);
    let mut liquid = Array3::from_elem(smoothed.dim(), false);
    let ice_mean = model.class(ClassRole::Ice).map(|c| c.mean).unwrap_or(0.0);
    // Floor: at least `min_depth_fraction` of the ice/pore contrast below the ice
    // mean, so that on nearly noise-free images (σ_smoothed → 0) ice voxels a few grey levels
    // below the fitted ice mean are not taken for bubble cores.
    let pore_mean = model
        .class(ClassRole::PoreLiquid)
        .map(|c| c.mean)
        .unwrap_or(ice_mean);
    let depth =
        (threshold_std * model.smoothed_std).max(min_depth_fraction * (pore_mean - ice_mean).abs());
    let dark = (ice_mean - depth) as f32;
    // "Most probable class is liquid" tabulated on 65 536 grey levels over the smoothed range
    // (exact except within one table step of a decision boundary).
    let (lo, hi) = smoothed
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let entries = 1usize << 16;
    let step = ((hi - lo) as f64).max(1e-6) / (entries - 1) as f64;
    let is_liquid: Vec<bool> = (0..entries)
        .map(|i| model.most_probable(lo as f64 + i as f64 * step) == ClassRole::PoreLiquid)
        .collect();
    let inv = (1.0 / step) as f32;
    Zip::from(&mut bubble)
        .and(&mut liquid)
        .and(&smoothed)
        .par_for_each(|b, l, &s| {
            if s < dark {
                *b = true;
            } else {
                let i = (((s - lo) * inv + 0.5) as usize).min(entries - 1);
                *l = is_liquid[i];
            }
        });
    drop(smoothed);
    let (labels, n) = label_components(bubble.view(), Connectivity::TwentySix);
    let mut sizes = vec![0u64; n as usize + 1];
    for &l in labels.iter() {
        sizes[l as usize] += 1;
    }
    let keep: Vec<bool> = sizes
        .iter()
        .enumerate()
        .map(|(i, &s)| i > 0 && s >= min_voxels as u64)
        .collect();
    let n_bubbles = keep.iter().filter(|&&k| k).count() as u32;
    Zip::from(&mut bubble)
        .and(&labels)
        .par_for_each(|b, &l| *b = keep[l as usize]);
    Cores {
        bubble,
        liquid,
        n_bubbles,
    }
}

/// Distance [voxels] from each voxel to the nearest kept bubble core voxel (0 on cores;
/// +inf when there is no bubble).
pub(crate) fn bubble_distance(cores: &Cores) -> Array3<f32> {
    let not_core = cores.bubble.mapv(|b| !b);
    edt(not_core.view(), [1.0; 3], Outside::Foreground)
}

/// Rule 2: sets `cost = pore_cost` on partial-volume voxels; returns how many.
pub(crate) fn mark_partial_volume(
    cost: &mut Array3<f32>,
    cores: &Cores,
    dist_b: &Array3<f32>,
    gap: f64,
    pore_cost: f32,
) -> u64 {
    if gap <= 0.0 || cores.n_bubbles == 0 {
        return 0;
    }
    let (nz, ny, nx) = cost.dim();
    let r = gap.ceil() as isize;
    let bubble = &cores.bubble;
    let liquid = &cores.liquid;
    let inside = |k: isize, j: isize, i: isize| {
        k >= 0 && j >= 0 && i >= 0 && (k as usize) < nz && (j as usize) < ny && (i as usize) < nx
    };
    let counts: Vec<u64> = cost
        .axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .map(|(k, mut plane)| {
            let mut n = 0u64;
            for j in 0..ny {
                for i in 0..nx {
                    let db = dist_b[[k, j, i]] as f64;
                    if bubble[[k, j, i]] || liquid[[k, j, i]] || db + 1.0 > gap {
                        continue;
                    }
                    let (pk, pj, pi) = (k as isize, j as isize, i as isize);
                    // Nearest bubble core voxel (first in raster order at the minimum distance).
                    let rb = db.ceil() as isize;
                    let mut best_b: Option<[isize; 3]> = None;
                    let mut best_d2 = f64::INFINITY;
                    for dk in -rb..=rb {
                        for dj in -rb..=rb {
                            for di in -rb..=rb {
                                let (a, b, c) = (pk + dk, pj + dj, pi + di);
                                if inside(a, b, c) && bubble[[a as usize, b as usize, c as usize]] {
                                    let d2 = (dk * dk + dj * dj + di * di) as f64;
                                    if d2 < best_d2 {
                                        best_d2 = d2;
                                        best_b = Some([dk, dj, di]);
                                    }
                                }
                            }
                        }
                    }
                    let Some(vb) = best_b else { continue };
                    let db = best_d2.sqrt();
                    let budget = gap - db;
                    let mut found = false;
                    'search: for dk in -r..=r {
                        for dj in -r..=r {
                            for di in -r..=r {
                                let d2 = (dk * dk + dj * dj + di * di) as f64;
                                if d2 > budget * budget {
                                    continue;
                                }
                                let (a, b, c) = (pk + dk, pj + dj, pi + di);
                                if !inside(a, b, c) || !liquid[[a as usize, b as usize, c as usize]]
                                {
                                    continue;
                                }
                                let dot = (vb[0] * dk + vb[1] * dj + vb[2] * di) as f64;
                                // cos(angle) < −0.7071 ⇔ angle > 135°.
                                if dot < -std::f64::consts::FRAC_1_SQRT_2 * db * d2.sqrt() {
                                    found = true;
                                    break 'search;
                                }
                            }
                        }
                    }
                    if found {
                        plane[[j, i]] = pore_cost;
                        n += 1;
                    }
                }
            }
            n
        })
        .collect();
    counts.iter().sum()
}

/// Rule 3: removes ice components that lie entirely within `gap` voxels of a bubble core;
/// returns how many were removed and how many 26-connected ice components remain.
pub(crate) fn remove_shell_remnants(
    ice: &mut Array3<bool>,
    dist_b: &Array3<f32>,
    gap: f64,
) -> (u32, u32) {
    let (labels, n) = label_components(ice.view(), Connectivity::TwentySix);
    if gap <= 0.0 {
        return (0, n);
    }
    let mut far = vec![0.0f32; n as usize + 1];
    for (&l, &d) in labels.iter().zip(dist_b.iter()) {
        if l > 0 && d > far[l as usize] {
            far[l as usize] = d;
        }
    }
    let remove: Vec<bool> = far
        .iter()
        .enumerate()
        .map(|(l, &d)| l > 0 && (d as f64) <= gap)
        .collect();
    Zip::from(ice).and(&labels).par_for_each(|x, &l| {
        if remove[l as usize] {
            *x = false;
        }
    });
    let removed = remove.iter().filter(|&&r| r).count() as u32;
    (removed, n - removed)
}
