//! Accuracy of a grain's sphere set against its voxels (science.md §3.3).

use crate::geom::boundary_area_m2;
use crate::index::PointIndex;
use crate::medial::{Ball, GrainPatch};
use ndarray::Array3;
use serde::{Deserialize, Serialize};

/// Voxel counts and areas comparing the union U of a grain's spheres with the grain G.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ShapeCounts {
    /// Grain volume |G| [voxels].
    pub grain_vox: f64,
    /// |G \ U| [voxels]: grain not covered by spheres.
    pub missed_vox: f64,
    /// |U \ G| [voxels]: sphere volume outside the grain.
    pub excess_vox: f64,
    /// Crofton surface area of G [m²] (on the label grid).
    pub grain_area_m2: f64,
    /// Crofton surface area of the voxelised U [m²] (on the metrics grid).
    pub union_area_m2: f64,
}

impl ShapeCounts {
    /// Volume error e_V = (|G| − |U ∩ G|) / |G| (one-sided, ≥ 0).
    pub fn volume_error(&self) -> f64 {
        self.missed_vox / self.grain_vox
    }
    /// Symmetric-difference error |G Δ U| / |G|.
    pub fn symmetric_difference_error(&self) -> f64 {
        (self.missed_vox + self.excess_vox) / self.grain_vox
    }
    /// Surface error |S_U − S_G| / S_G.
    pub fn surface_error(&self) -> f64 {
        (self.union_area_m2 - self.grain_area_m2).abs() / self.grain_area_m2
    }
}

/// Voxelises the union of `balls` (voxel units) on the patch's box refined `s` times per axis
/// (a sub-voxel is in U if its centre lies strictly inside a ball) and compares it with the grain.
/// Balls must be centred in the grain with radius ≤ their distance-map value (as the packing's).
pub fn shape_counts(patch: &GrainPatch, balls: &[Ball], s: u32, voxel_m: f64) -> ShapeCounts {
    let (nz, ny, nx) = patch.mask.dim();
    let s = s as usize;
    let r_max = balls.iter().map(|b| b.radius).fold(0.0, f64::max);
    let lifted: Vec<[f64; 4]> = balls
        .iter()
        .map(|b| {
            let w = (r_max * r_max - b.radius * b.radius).max(0.0).sqrt();
            [b.center[0], b.center[1], b.center[2], w]
        })
        .collect();
    let index = PointIndex::new(&lifted);
    let mut union = Array3::from_elem((nz * s, ny * s, nx * s), false);
    let base = [
        patch.corner[2] as f64,
        patch.corner[1] as f64,
        patch.corner[0] as f64,
    ];
    // Only sub-voxels of the grain and of its one-voxel shell are tested: a ball centred in
    // the grain with r ≤ d(centre) cannot reach farther.
    let mut shell = patch.mask.clone();
    for ((k, j, i), &m) in patch.mask.indexed_iter() {
        if m {
            for dk in 0..3 {
                for dj in 0..3 {
                    for di in 0..3 {
                        shell[[k + dk - 1, j + dj - 1, i + di - 1]] = true;
                    }
                }
            }
        }
    }
    let (mut missed, mut excess) = (0u64, 0u64);
    for ((k, j, i), u) in union.indexed_iter_mut() {
        if !shell[[k / s, j / s, i / s]] {
            continue;
        }
        let q = [
            base[0] + (i as f64 + 0.5) / s as f64,
            base[1] + (j as f64 + 0.5) / s as f64,
            base[2] + (k as f64 + 0.5) / s as f64,
        ];
        let inside = index.nearest(&[q[0], q[1], q[2], 0.0]).is_some_and(|b| {
            let b = &balls[b as usize];
            let d2: f64 = (0..3).map(|a| (q[a] - b.center[a]).powi(2)).sum();
            // Relative slack: a voxel centre exactly on the sphere (r = EDT) is outside.
            d2 < b.radius * b.radius * (1.0 - 1e-9)
        });
        *u = inside;
        let in_grain = patch.mask[[k / s, j / s, i / s]];
        match (in_grain, inside) {
            (true, false) => missed += 1,
            (false, true) => excess += 1,
            _ => {}
        }
    }
    let cell = (s * s * s) as f64;
    ShapeCounts {
        grain_vox: patch.voxel_count() as f64,
        missed_vox: missed as f64 / cell,
        excess_vox: excess as f64 / cell,
        grain_area_m2: boundary_area_m2(patch.mask.view(), voxel_m),
        union_area_m2: boundary_area_m2(union.view(), voxel_m / s as f64),
    }
}
