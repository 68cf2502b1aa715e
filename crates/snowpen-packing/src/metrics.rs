//! Accuracy of a grain's sphere set against its voxels (science.md §3.3).

use crate::geom::boundary_area_m2;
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
/// Balls reaching outside the patch box are clipped to it (the packing's cannot: r ≤ EDT).
pub fn shape_counts(patch: &GrainPatch, balls: &[Ball], s: u32, voxel_m: f64) -> ShapeCounts {
    let (nz, ny, nx) = patch.mask.dim();
    let s = s as usize;
    // Rasterise every ball on the (refined) patch grid: sub-voxel (k, j, i) has its centre at
    // corner + (idx + ½)/s in voxel units.
    let mut union = Array3::from_elem((nz * s, ny * s, nx * s), false);
    let sf = s as f64;
    let base = [
        patch.corner[2] as f64,
        patch.corner[1] as f64,
        patch.corner[0] as f64,
    ];
    let dims = [nx * s, ny * s, nz * s];
    for b in balls {
        // Relative slack: a voxel centre exactly on the sphere (r = EDT) is outside.
        let r2 = b.radius * b.radius * (1.0 - 1e-9);
        let range = |a: usize| {
            let lo = ((b.center[a] - b.radius - base[a]) * sf - 0.5)
                .floor()
                .max(0.0) as usize;
            let hi = (((b.center[a] + b.radius - base[a]) * sf - 0.5)
                .ceil()
                .max(0.0) as usize)
                .min(dims[a] - 1);
            lo..=hi
        };
        let q = |idx: usize, a: usize| base[a] + (idx as f64 + 0.5) / sf - b.center[a];
        for k in range(2) {
            let dz2 = q(k, 2).powi(2);
            for j in range(1) {
                let dzy2 = dz2 + q(j, 1).powi(2);
                if dzy2 >= r2 {
                    continue;
                }
                for i in range(0) {
                    if dzy2 + q(i, 0).powi(2) < r2 {
                        union[[k, j, i]] = true;
                    }
                }
            }
        }
    }
    let (mut missed, mut excess) = (0u64, 0u64);
    for ((k, j, i), &u) in union.indexed_iter() {
        match (patch.mask[[k / s, j / s, i / s]], u) {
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
