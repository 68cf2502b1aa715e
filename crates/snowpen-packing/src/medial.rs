//! Per-grain distance map and centres of maximal inscribed balls (the medial axis).

use crate::geom::edt_squared;
use ndarray::{s, Array3, ArrayView3};

/// A medial ball in voxel units of the volume: centre `[x, y, z]` (voxel (k, j, i) has its centre
/// at `[i + 0.5, j + 0.5, k + 0.5]`) and radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ball {
    /// Centre `[x, y, z]` [voxels].
    pub center: [f64; 3],
    /// Radius [voxels].
    pub radius: f64,
}

/// One grain cut out of the label grid with a one-voxel margin, with its distance map.
pub struct GrainPatch {
    /// Volume index `(z, y, x)` of padded-array index (0, 0, 0) (may be −1: margin outside).
    pub corner: [isize; 3],
    /// Grain mask on the padded box (margin voxels are `false`).
    pub mask: Array3<bool>,
    /// Squared EDT of `mask` [voxels²]: distance to the nearest voxel that is not in the grain
    /// (pore, another grain, or outside the volume).
    pub dist2: Array3<f32>,
}

/// Bounding box `(z, y, x)`, inclusive, of one label.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BBox {
    /// Smallest index per axis.
    pub lo: [usize; 3],
    /// Largest index per axis.
    pub hi: [usize; 3],
}

impl GrainPatch {
    /// Cuts grain `id` (bounding box `bbox`) out of `labels`.
    pub fn new(labels: ArrayView3<u32>, id: u32, bbox: BBox) -> Self {
        let mut p = Self::mask_only(labels, id, bbox);
        p.dist2 = edt_squared(p.mask.view());
        p
    }

    /// Like [`GrainPatch::new`] without the distance map (`dist2` left empty).
    pub fn mask_only(labels: ArrayView3<u32>, id: u32, bbox: BBox) -> Self {
        let size = [
            bbox.hi[0] - bbox.lo[0] + 3,
            bbox.hi[1] - bbox.lo[1] + 3,
            bbox.hi[2] - bbox.lo[2] + 3,
        ];
        let mut mask = Array3::from_elem((size[0], size[1], size[2]), false);
        let src = labels.slice(s![
            bbox.lo[0]..=bbox.hi[0],
            bbox.lo[1]..=bbox.hi[1],
            bbox.lo[2]..=bbox.hi[2]
        ]);
        mask.slice_mut(s![1..size[0] - 1, 1..size[1] - 1, 1..size[2] - 1])
            .zip_mut_with(&src, |m, &l| *m = l == id);
        Self {
            corner: [
                bbox.lo[0] as isize - 1,
                bbox.lo[1] as isize - 1,
                bbox.lo[2] as isize - 1,
            ],
            mask,
            dist2: Array3::zeros((0, 0, 0)),
        }
    }

    /// Voxel-unit centre `[x, y, z]` of padded index `(k, j, i)`.
    pub fn center_of(&self, k: usize, j: usize, i: usize) -> [f64; 3] {
        [
            (self.corner[2] + i as isize) as f64 + 0.5,
            (self.corner[1] + j as isize) as f64 + 0.5,
            (self.corner[0] + k as isize) as f64 + 0.5,
        ]
    }

    /// Number of grain voxels.
    pub fn voxel_count(&self) -> u64 {
        self.mask.iter().filter(|&&m| m).count() as u64
    }

    /// Largest distance-map value [voxels].
    pub fn max_radius(&self) -> f64 {
        self.dist2.iter().fold(0.0f32, |a, &b| a.max(b)).sqrt() as f64
    }

    /// Medial balls: grain voxels p such that no 26-neighbour q has d(q) ≥ d(p) + |q − p| − margin
    /// (the ball of q would contain the ball of p, up to `margin_vox`). Radius = d(p) − `shrink_vox`
    /// (balls of non-positive radius are dropped). Sorted by decreasing radius, then by raster
    /// order `(z, y, x)` of the centre voxel. The voxel of largest d is always included.
    pub fn medial_balls(&self, margin_vox: f64, shrink_vox: f64) -> Vec<Ball> {
        const EPS: f64 = 1e-9;
        let (nz, ny, nx) = self.mask.dim();
        let d = self.dist2.mapv(|v| (v as f64).sqrt());
        let mut offsets = Vec::with_capacity(26);
        for dz in -1isize..=1 {
            for dy in -1isize..=1 {
                for dx in -1isize..=1 {
                    if (dz, dy, dx) != (0, 0, 0) {
                        let len = ((dz * dz + dy * dy + dx * dx) as f64).sqrt();
                        offsets.push((dz, dy, dx, len));
                    }
                }
            }
        }
        let mut balls = Vec::new();
        // The voxel of largest d (first in raster order) is always a centre: no neighbour can
        // contain its ball, whatever the margin.
        let mut top = (f64::NEG_INFINITY, [0usize; 3]);
        for ((k, j, i), &m) in self.mask.indexed_iter() {
            if m && d[[k, j, i]] > top.0 {
                top = (d[[k, j, i]], [k, j, i]);
            }
        }
        // Margin voxels are never grain voxels, so every neighbour index is in range.
        for k in 1..nz - 1 {
            for j in 1..ny - 1 {
                for i in 1..nx - 1 {
                    if !self.mask[[k, j, i]] {
                        continue;
                    }
                    let dp = d[[k, j, i]];
                    let mut best = f64::NEG_INFINITY;
                    for &(dz, dy, dx, len) in &offsets {
                        let q = d[[
                            (k as isize + dz) as usize,
                            (j as isize + dy) as usize,
                            (i as isize + dx) as usize,
                        ]];
                        best = best.max(q - len);
                    }
                    if dp - best > margin_vox.max(EPS) || [k, j, i] == top.1 {
                        let r = dp - shrink_vox;
                        if r > 0.0 {
                            balls.push(Ball {
                                center: self.center_of(k, j, i),
                                radius: r,
                            });
                        }
                    }
                }
            }
        }
        // Raster order already holds within equal radii; a stable sort keeps it.
        balls.sort_by(|a, b| b.radius.total_cmp(&a.radius));
        balls
    }
}

/// Bounding boxes of labels `1..=max_label` (index = label; `None` if absent) and the first voxel
/// `(z, y, x)` of every label (to report unknown labels).
pub fn label_boxes(
    labels: ArrayView3<u32>,
    max_label: u32,
) -> (Vec<Option<BBox>>, Vec<[usize; 3]>) {
    let mut boxes: Vec<Option<BBox>> = vec![None; max_label as usize + 1];
    let mut first = vec![[usize::MAX; 3]; max_label as usize + 1];
    for ((k, j, i), &l) in labels.indexed_iter() {
        if l == 0 {
            continue;
        }
        let l = l.min(max_label) as usize;
        match &mut boxes[l] {
            None => {
                boxes[l] = Some(BBox {
                    lo: [k, j, i],
                    hi: [k, j, i],
                });
                first[l] = [k, j, i];
            }
            Some(b) => {
                for (a, v) in [k, j, i].into_iter().enumerate() {
                    b.lo[a] = b.lo[a].min(v);
                    b.hi[a] = b.hi[a].max(v);
                }
            }
        }
    }
    (boxes, first)
}
