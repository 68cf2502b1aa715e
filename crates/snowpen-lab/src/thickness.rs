//! Local thickness of a binary structure (Hildebrand & Rüegsegger 1997: the diameter of the
//! largest ball that lies inside the structure and covers the voxel), the measure behind
//! CTAn's "structure thickness" St.Th, and its volume-weighted statistics and histogram.
//!
//! Convention (voxel centres): the ball centred on an ice voxel `p` holds the voxels `x` with
//! `|x − p| < d(p)`, where `d` is the Euclidean distance from `p` to the nearest pore voxel
//! centre (outside the array counts as pore), and its diameter is `2 d(p) − 1`: the surface lies
//! half a voxel before the first pore centre. Balls are centred on voxel centres, so a slab of an
//! odd number `w` of voxels reads exactly `w` and one of an even number `w − 1` (a bias of
//! −0.5 voxel on average); a one-voxel line reads 1 (CTAn's histogram starts at 1 pixel too).
//!
//! Only the ridge of the distance map is painted: a ball inside a neighbour's ball
//! (`d(q) ≥ d(p) + |p − q|`) never gives the maximum, so skipping it changes nothing (tested
//! against painting every ball). The maximum is order-independent, so the result does not
//! depend on the thread count.

use ndarray::{Array3, ArrayView3, Axis};
use rayon::prelude::*;
use snowpen_core::voxel::{edt_squared, Outside};

/// Local thickness [voxels] of every `true` voxel (0 for `false` voxels); see the module docs.
pub fn local_thickness_vox(mask: ArrayView3<bool>) -> Array3<f32> {
    let (nz, ny, nx) = mask.dim();
    let d = squared_distances(mask);
    // Ridge centres, bucketed by z: (y, x, d²).
    let mut by_z: Vec<Vec<(usize, usize, u32)>> = vec![Vec::new(); nz];
    by_z.par_iter_mut().enumerate().for_each(|(k, bucket)| {
        for j in 0..ny {
            for i in 0..nx {
                let dp = d[[k, j, i]];
                if dp == 0 {
                    continue;
                }
                if !contained_in_neighbour(&d, [k, j, i], dp) {
                    bucket.push((j, i, dp));
                }
            }
        }
    });
    let r_max = by_z.iter().flatten().map(|c| c.2).max().unwrap_or(0);
    let reach = (r_max as f64).sqrt().ceil() as usize;
    let mut out = Array3::<f32>::zeros((nz, ny, nx));
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(k, mut plane)| {
            let lo = k.saturating_sub(reach);
            let hi = (k + reach).min(nz.saturating_sub(1));
            for (kc, bucket) in by_z.iter().enumerate().take(hi + 1).skip(lo) {
                let dz2 = (kc.abs_diff(k) as u64).pow(2);
                for &(jc, ic, r2) in bucket {
                    let r2 = r2 as u64;
                    if dz2 >= r2 {
                        continue;
                    }
                    let t = (2.0 * (r2 as f64).sqrt() - 1.0) as f32;
                    let span = ((r2 - dz2) as f64).sqrt().ceil() as usize;
                    for j in jc.saturating_sub(span)..=(jc + span).min(ny - 1) {
                        let dy2 = (j.abs_diff(jc) as u64).pow(2);
                        if dz2 + dy2 >= r2 {
                            continue;
                        }
                        for i in ic.saturating_sub(span)..=(ic + span).min(nx - 1) {
                            let dx2 = (i.abs_diff(ic) as u64).pow(2);
                            if dz2 + dy2 + dx2 < r2 && plane[[j, i]] < t {
                                plane[[j, i]] = t;
                            }
                        }
                    }
                }
            }
        });
    // Every true voxel lies in its own ball (d ≥ 1), so it has a thickness ≥ 1.
    out
}

/// Squared distances [voxels²] from each `true` voxel centre to the nearest `false` one, as
/// exact integers (ball membership is an integer comparison, free of rounding).
fn squared_distances(mask: ArrayView3<bool>) -> Array3<u32> {
    // The squared EDT of integer offsets is an integer, exact in f32 below 2²⁴.
    edt_squared(mask, [1.0; 3], Outside::Background).mapv(|v| v.round() as u32)
}

/// True if the ball of `p` (radius `dp`) lies inside the ball of one of its 26 neighbours.
fn contained_in_neighbour(d: &Array3<u32>, p: [usize; 3], dp2: u32) -> bool {
    let dp = (dp2 as f64).sqrt();
    let (nz, ny, nx) = d.dim();
    for dz in -1i64..=1 {
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                if dz == 0 && dy == 0 && dx == 0 {
                    continue;
                }
                let q = [p[0] as i64 + dz, p[1] as i64 + dy, p[2] as i64 + dx];
                if q[0] < 0
                    || q[1] < 0
                    || q[2] < 0
                    || q[0] >= nz as i64
                    || q[1] >= ny as i64
                    || q[2] >= nx as i64
                {
                    continue;
                }
                let s = ((dz * dz + dy * dy + dx * dx) as f64).sqrt();
                let dq = (d[[q[0] as usize, q[1] as usize, q[2] as usize]] as f64).sqrt();
                // Conservative margin: a ball kept by mistake costs time, never accuracy.
                if dq >= dp + s + 1e-9 {
                    return true;
                }
            }
        }
    }
    false
}

/// Volume-weighted statistics of a local-thickness map.
#[derive(Debug, Clone, PartialEq)]
pub struct ThicknessStats {
    /// Voxels counted (structure voxels at least `margin_vox` from every face).
    pub voxels: u64,
    /// Mean local thickness [m] (CTAn's St.Th).
    pub mean_m: f64,
    /// Standard deviation of the local thickness [m] over the voxels (CTAn's SD(St.Th)).
    pub sd_m: f64,
    /// Fraction of the counted voxels in each bin `[edges[i], edges[i+1])` of the histogram's
    /// edges [m]; voxels outside every bin are not in any fraction.
    pub fractions: Vec<f64>,
}

/// Statistics of `thickness_vox` (from [`local_thickness_vox`]) over its structure voxels
/// (thickness > 0) at least `margin_vox` voxels from every face of the array (near the faces the
/// array border cuts the balls), with voxel edge `voxel_m` [m] and histogram edges `edges_m` [m]
/// (increasing). Errors when no voxel is counted or the edges are not increasing.
pub fn thickness_stats(
    thickness_vox: ArrayView3<f32>,
    voxel_m: f64,
    margin_vox: usize,
    edges_m: &[f64],
) -> Result<ThicknessStats, String> {
    if edges_m.iter().any(|e| !e.is_finite()) || edges_m.windows(2).any(|w| w[1] <= w[0]) {
        return Err(format!(
            "histogram edges must be finite and increasing, got {edges_m:?}"
        ));
    }
    if !(voxel_m.is_finite() && voxel_m > 0.0) {
        return Err(format!("voxel size must be > 0 m, got {voxel_m}"));
    }
    let (nz, ny, nx) = thickness_vox.dim();
    let m = margin_vox;
    if 2 * m >= nz.min(ny).min(nx) {
        return Err(format!(
            "margin {m} voxels leaves no interior in a {nz}×{ny}×{nx} array"
        ));
    }
    let nbins = edges_m.len().saturating_sub(1);
    let mut counts = vec![0u64; nbins];
    let (mut n, mut s, mut s2) = (0u64, 0.0f64, 0.0f64);
    for k in m..nz - m {
        for j in m..ny - m {
            for i in m..nx - m {
                let t = thickness_vox[[k, j, i]] as f64;
                if t <= 0.0 {
                    continue;
                }
                let tm = t * voxel_m;
                n += 1;
                s += tm;
                s2 += tm * tm;
                if nbins > 0 && tm >= edges_m[0] && tm < edges_m[nbins] {
                    let b = edges_m.partition_point(|&e| e <= tm) - 1;
                    counts[b] += 1;
                }
            }
        }
    }
    if n == 0 {
        return Err("no structure voxel inside the margin".into());
    }
    let mean = s / n as f64;
    let var = (s2 / n as f64 - mean * mean).max(0.0);
    Ok(ThicknessStats {
        voxels: n,
        mean_m: mean,
        sd_m: var.sqrt(),
        fractions: counts.iter().map(|&c| c as f64 / n as f64).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Painting every ball (no ridge pruning), the definition itself.
    fn brute_force(mask: ArrayView3<bool>) -> Array3<f32> {
        let d = squared_distances(mask);
        let (nz, ny, nx) = mask.dim();
        let mut out = Array3::<f32>::zeros((nz, ny, nx));
        for ((k, j, i), &r2) in d.indexed_iter() {
            if r2 == 0 {
                continue;
            }
            let r2 = r2 as f64;
            let t = (2.0 * r2.sqrt() - 1.0) as f32;
            for ((a, b, c), o) in out.indexed_iter_mut() {
                let dist2 = (a as f64 - k as f64).powi(2)
                    + (b as f64 - j as f64).powi(2)
                    + (c as f64 - i as f64).powi(2);
                if dist2 < r2 && *o < t {
                    *o = t;
                }
            }
        }
        out
    }

    #[test]
    fn slab_reads_its_width_exactly() {
        for w in [1usize, 2, 5, 8] {
            let mask = Array3::from_shape_fn((30, 30, 30), |(k, _, _)| (10..10 + w).contains(&k));
            let t = local_thickness_vox(mask.view());
            // Away from the x and y faces, where the array border cuts the slab's balls.
            for ((k, j, i), &v) in t.indexed_iter() {
                if j < w || i < w || j >= 30 - w || i >= 30 - w {
                    continue;
                }
                if mask[[k, 0, 0]] {
                    let expected = if w % 2 == 1 { w } else { w - 1 };
                    assert_eq!(v, expected as f32, "slab of {w} voxels at z = {k}");
                } else {
                    assert_eq!(v, 0.0);
                }
            }
        }
    }

    #[test]
    fn ball_reads_its_diameter_within_one_voxel() {
        for r in [4.0f64, 7.5, 12.0] {
            let n = 2 * (r.ceil() as usize) + 7; // odd: the centre is a voxel centre
            let c = (n as f64 - 1.0) / 2.0;
            let mask = Array3::from_shape_fn((n, n, n), |(k, j, i)| {
                (k as f64 - c).powi(2) + (j as f64 - c).powi(2) + (i as f64 - c).powi(2) <= r * r
            });
            let t = local_thickness_vox(mask.view());
            let vals: Vec<f32> = t.iter().copied().filter(|&v| v > 0.0).collect();
            assert_eq!(vals.len(), mask.iter().filter(|&&m| m).count());
            // One ball covers everything: every voxel has the same thickness, the central one.
            let first = vals[0];
            assert!(vals.iter().all(|&v| v == first), "r = {r}");
            assert!(
                (first as f64 - 2.0 * r).abs() <= 1.0,
                "r = {r}: thickness {first} against diameter {}",
                2.0 * r
            );
        }
    }

    #[test]
    fn matches_painting_every_ball_on_random_blobs() {
        // A union of random balls of radii 1.5–6 (deterministic LCG), with cut borders.
        let n = 28usize;
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let balls: Vec<([f64; 3], f64)> = (0..14)
            .map(|_| {
                (
                    [rnd() * n as f64, rnd() * n as f64, rnd() * n as f64],
                    1.5 + 4.5 * rnd(),
                )
            })
            .collect();
        let mask = Array3::from_shape_fn((n, n, n), |(k, j, i)| {
            balls.iter().any(|(c, r)| {
                (k as f64 - c[0]).powi(2) + (j as f64 - c[1]).powi(2) + (i as f64 - c[2]).powi(2)
                    <= r * r
            })
        });
        let fast = local_thickness_vox(mask.view());
        let slow = brute_force(mask.view());
        assert_eq!(fast, slow);
        assert!(mask.iter().filter(|&&m| m).count() > 1000);
    }

    #[test]
    fn same_bits_for_any_thread_count() {
        let n = 40usize;
        let mask = Array3::from_shape_fn((n, n, n), |(k, j, i)| {
            let (x, y, z) = (i as f64 * 0.37, j as f64 * 0.29, k as f64 * 0.41);
            (x.sin() * y.cos() + (z + x).sin() * 0.7) > 0.2
        });
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| local_thickness_vox(mask.view()))
        };
        let one = run(1);
        assert!(one.iter().any(|&t| t > 3.0));
        assert_eq!(one, run(3));
    }

    #[test]
    fn stats_of_two_slabs() {
        // Slabs 3 and 7 voxels thick: volume-weighted mean (3·3 + 7·7)/10 = 5.8 voxels.
        let mask = Array3::from_shape_fn((40, 20, 20), |(k, _, _)| {
            (5..8).contains(&k) || (20..27).contains(&k)
        });
        let t = local_thickness_vox(mask.view());
        let edges = [0.5e-3, 4.5e-3, 8.5e-3];
        // z and the 7-voxel slab's reach: margin 4 keeps both slabs whole in z, interior in x, y.
        let s = thickness_stats(t.view(), 1e-3, 4, &edges).unwrap();
        assert_eq!(s.voxels, 10 * 144);
        assert!((s.mean_m - 5.8e-3).abs() < 1e-12);
        let sd = ((0.3 * (3.0f64 - 5.8).powi(2) + 0.7 * (7.0f64 - 5.8).powi(2)).sqrt()) * 1e-3;
        assert!((s.sd_m - sd).abs() < 1e-12);
        assert_eq!(s.fractions, vec![0.3, 0.7]);
    }

    #[test]
    fn stats_refuse_bad_input() {
        let t = Array3::<f32>::zeros((10, 10, 10));
        assert!(thickness_stats(t.view(), 1e-3, 0, &[0.0, 1.0])
            .unwrap_err()
            .contains("no structure voxel"));
        assert!(thickness_stats(t.view(), 1e-3, 5, &[0.0, 1.0])
            .unwrap_err()
            .contains("no interior"));
        assert!(thickness_stats(t.view(), 1e-3, 0, &[1.0, 1.0])
            .unwrap_err()
            .contains("increasing"));
        assert!(thickness_stats(t.view(), 0.0, 0, &[0.0, 1.0])
            .unwrap_err()
            .contains("voxel size"));
    }
}
