//! Sphere pairs across the bonds of the grains stage (the N of σ·A/N).
//!
//! A bond (a, b) gets every pair (i in a, j in b) with gap |c_i − c_j| − r_i − r_j ≤ tolerance
//! (overlapping pairs have a negative gap and count). When the label grid is known, a pair also
//! needs its contact point (the middle of the gap or overlap on the line of centres) within
//! `1 + tolerance` voxels of a voxel of the a–b interface (a voxel of a with a 26-neighbour in b,
//! or vice versa). This rejects pairs where the two grains merely face each other across a thin
//! pore elsewhere.

use crate::index::PointIndex;
use ndarray::ArrayView3;
use rayon::prelude::*;
use snowpen_core::Sphere;
use std::collections::BTreeMap;

/// Centres `[x, y, z]` [m] of the interface voxels of every touching label pair `(a < b)`.
pub fn interface_voxels(
    labels: ArrayView3<u32>,
    center_m: impl Fn(usize, usize, usize) -> [f64; 3] + Sync,
) -> BTreeMap<(u32, u32), Vec<[f64; 3]>> {
    let (nz, ny, nx) = labels.dim();
    let dirs: Vec<[isize; 3]> = crate::geom::CROFTON_26.iter().map(|d| d.0).collect();
    // Per z-slab (parallel), then merged in z order: deterministic.
    let per_slice: Vec<Vec<((u32, u32), usize)>> = (0..nz)
        .into_par_iter()
        .map(|k| {
            let mut out = Vec::new();
            for j in 0..ny {
                for i in 0..nx {
                    let a = labels[[k, j, i]];
                    if a == 0 {
                        continue;
                    }
                    for d in &dirs {
                        let (k2, j2, i2) =
                            (k as isize + d[0], j as isize + d[1], i as isize + d[2]);
                        if k2 < 0 || j2 < 0 || i2 < 0 {
                            continue;
                        }
                        let (k2, j2, i2) = (k2 as usize, j2 as usize, i2 as usize);
                        if k2 >= nz || j2 >= ny || i2 >= nx {
                            continue;
                        }
                        let b = labels[[k2, j2, i2]];
                        if b != 0 && b != a {
                            let key = (a.min(b), a.max(b));
                            out.push((key, (k * ny + j) * nx + i));
                            out.push((key, (k2 * ny + j2) * nx + i2));
                        }
                    }
                }
            }
            out
        })
        .collect();
    let mut map: BTreeMap<(u32, u32), Vec<usize>> = BTreeMap::new();
    for v in per_slice {
        for (key, lin) in v {
            map.entry(key).or_default().push(lin);
        }
    }
    map.into_iter()
        .map(|(key, mut lins)| {
            lins.sort_unstable();
            lins.dedup();
            let pts = lins
                .into_iter()
                .map(|l| center_m(l / (ny * nx), (l / nx) % ny, l % nx))
                .collect();
            (key, pts)
        })
        .collect()
}

/// Finds the sphere pairs of one bond. `spheres_a`/`spheres_b` are `(global index, sphere)`;
/// `index_b` indexes the centres of `spheres_b`; `interface` (if any) indexes the bond's
/// interface voxel centres; lengths in metres.
#[allow(clippy::too_many_arguments)]
pub fn bond_pairs(
    spheres_a: &[(u32, Sphere)],
    spheres_b: &[(u32, Sphere)],
    index_b: &PointIndex<3>,
    r_max_b: f64,
    tolerance_m: f64,
    interface: Option<(&PointIndex<3>, &[[f64; 3]])>,
    interface_reach_m: f64,
) -> Vec<(u32, u32)> {
    let mut pairs = Vec::new();
    for (gi, si) in spheres_a {
        for jb in index_b.within(&si.center_m, si.radius_m + r_max_b + tolerance_m) {
            let (gj, sj) = &spheres_b[jb as usize];
            let diff = [
                sj.center_m[0] - si.center_m[0],
                sj.center_m[1] - si.center_m[1],
                sj.center_m[2] - si.center_m[2],
            ];
            let dist = (diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2]).sqrt();
            let gap = dist - si.radius_m - sj.radius_m;
            if gap > tolerance_m {
                continue;
            }
            if let Some((iface, pts)) = interface {
                // Contact point: middle of the gap/overlap on the line of centres.
                let t = if dist > 0.0 {
                    (si.radius_m + gap / 2.0) / dist
                } else {
                    0.0
                };
                let p = [
                    si.center_m[0] + t * diff[0],
                    si.center_m[1] + t * diff[1],
                    si.center_m[2] + t * diff[2],
                ];
                let near = iface.within(&p, interface_reach_m).into_iter().any(|q| {
                    let q = pts[q as usize];
                    let d2: f64 = (0..3).map(|a| (q[a] - p[a]).powi(2)).sum();
                    d2 <= interface_reach_m * interface_reach_m
                });
                if !near {
                    continue;
                }
            }
            pairs.push((*gi, *gj));
        }
    }
    pairs.sort_unstable();
    pairs
}
