//! Global minimiser of the binary energy `Σ_p c_p x_p + β Σ_(p,q) w_pq |x_p − x_q|`.
//!
//! `x_p ∈ {0, 1}` (1 = ice), `c_p` the per-voxel data-cost difference `D_p(1) − D_p(0)` [nats],
//! `w_pq` the 26-neighbour Cauchy–Crofton weights ([`CROFTON_26`], units δ²) and `β` [nats per δ²]
//! the price of one unit of interface area. The pairwise term is an anisotropic (L1 per edge)
//! weighted total variation, so the energy is submodular and has a global minimiser computable
//! without combinatorial search:
//!
//! 1. **Thresholding theorem** (Chambolle 2005; Hochbaum 2001; Darbon & Sigelle 2006): let
//!    `v*` minimise the strongly convex "ROF" problem `½ Σ (v_p − g_p)² + Σ w_pq |v_p − v_q|`
//!    with `g = −c/β`. Then for every level `s`, `{v* > s}` minimises
//!    `Σ (s − g_p) x_p + TV_w(x)`; at `s = 0` this is `E(x)/β`. So `{v* > 0}` is a global binary
//!    minimiser (and so is `{v* ≥ 0}`; they differ only where the minimiser is not unique).
//! 2. `v*` is computed by the accelerated primal–dual algorithm of Chambolle & Pock (2011,
//!    Alg. 2; the primal term is 1-strongly convex), with one dual variable per undirected edge
//!    (13 per voxel, each boxed in `[−w_e, w_e]`) and `‖K‖² ≤ 36` (sup of the 26-neighbour graph
//!    Laplacian spectrum).
//! 3. **Data clamp (exact)**: a voxel with `|c_p| > β Σ_q w_pq` takes its preferred label in every
//!    minimiser (flipping it alone would lower the energy), and its exact `c_p` then only adds a
//!    constant. So `g` is clamped to `±2 Σ_q w_pq` without changing the set of minimisers; this
//!    bounds the dynamic range and speeds convergence.
//!
//! All updates are Jacobi-style (each voxel's new value depends only on the previous iterate),
//! done in one sweep over the z-planes per iteration (dual of plane k, then primal of plane k),
//! parallel over contiguous chunks of planes with the border planes copied first; the
//! reductions are integer counts and f64 per-plane sums added in plane order. Results are
//! therefore bit-identical for any number of threads.
//!
//! **Memory and blocks.** The solver holds 16 `f32` per voxel of a block (v, v̄, g, 13 duals).
//! Volumes larger than `block_core_vox` along an axis are cut into cores of that size, each solved
//! with a halo of `block_halo_vox` voxels of context and only its core kept (blocks one after the
//! other, each parallel inside). With a halo much wider than the effective resolution the seams
//! match the global solution (tested); a volume that fits in one block is solved globally.

use ndarray::{Array3, ArrayView3};
use rayon::prelude::*;
use snowpen_core::voxel::{offset_voxel, CROFTON_26};
use snowpen_core::Progress;

/// Sum of the 26 Crofton weights around one voxel [δ²] (6 face, 12 edge, 8 corner neighbours).
pub const CROFTON_WEIGHT_SUM: f64 = 6.0 * 0.18331 + 12.0 * 0.10452 + 8.0 * 0.08128;

/// Upper bound of `‖K‖²` for the 13-direction difference operator on any box (sup over the
/// infinite lattice of `Σ_e 2(1 − cos(k·e))`, attained at `k = (0, 0, π)`).
const K_NORM_SQUARED: f32 = 36.0;

/// Options of the primal–dual solver (stopping rule and blocks).
///
/// **Stopping rule (certified).** Every `check_every` iterations the current labelling
/// `x = {v > 0}` is scored with the binary energy `E(x)` and compared with the lower bound
/// `LB(y) = Σ_p min(0, c_p + β (Kᵀy)_p) ≤ min E` given by the current dual `y` (weak duality of
/// the LP relaxation, exact for this energy). The block stops when
/// `E(x) − LB(y) ≤ gap_tolerance · β · voxels`, i.e. the labelling is proven to be within that
/// energy of the global minimum, or at `max_iterations`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TvOptions {
    /// Hard cap on iterations per block. Default 1500.
    pub max_iterations: u32,
    /// Evaluate the stopping rule every this many iterations. Default 3.
    pub check_every: u32,
    /// Certified energy excess allowed, per voxel, in units of β (nats per δ² of area).
    /// Default 1e-4. 0 runs `max_iterations`.
    pub gap_tolerance: f64,
    /// Edge length [voxels] of the core of a block. Default 256.
    pub block_core_vox: usize,
    /// Context voxels added on each inner side of a block. Default 12.
    pub block_halo_vox: usize,
    /// Initial primal step τ₀ of the accelerated primal–dual method (σ₀ = 1/(36 τ₀)); any
    /// τ₀ > 0 converges, the value only sets the speed. Default 1.0 (measured on 256³ synthetic
    /// samples: 9 iterations to the default gap, against 18 with 0.25 and 42 with 0.1).
    pub initial_primal_step: f32,
}

impl Default for TvOptions {
    fn default() -> Self {
        Self {
            max_iterations: 1500,
            check_every: 3,
            gap_tolerance: 1e-4,
            block_core_vox: 256,
            block_halo_vox: 12,
            initial_primal_step: 1.0,
        }
    }
}

/// What the solver did.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct TvStats {
    /// Number of blocks solved.
    pub blocks: usize,
    /// Largest iteration count over blocks.
    pub max_iterations_used: u32,
    /// Blocks stopped by `max_iterations` rather than by the certified gap.
    pub blocks_at_iteration_cap: usize,
    /// Largest certified energy excess over blocks, per voxel, in units of β.
    pub max_gap_per_voxel: f64,
    /// Σ over blocks of (block voxels × iterations): the work done.
    pub voxel_iterations: u64,
}

/// Energy `Σ c_p x_p + β Σ_e w_e [x_p ≠ x_q]` of a labelling (f64, sequential: for tests and
/// reports). `cost` in nats, `beta` in nats per δ²; pairs crossing the border do not exist.
pub fn binary_energy(cost: ArrayView3<f32>, beta: f64, mask: ArrayView3<bool>) -> f64 {
    assert_eq!(cost.dim(), mask.dim(), "cost and mask shapes differ");
    let (nz, ny, nx) = mask.dim();
    let mut data = 0.0f64;
    let mut cut = 0.0f64;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let a = mask[[k, j, i]];
                if a {
                    data += cost[[k, j, i]] as f64;
                }
                for (o, w) in CROFTON_26.iter() {
                    let Some(q) = offset_voxel((nz, ny, nx), [k, j, i], *o) else {
                        continue;
                    };
                    if mask[q] != a {
                        cut += w;
                    }
                }
            }
        }
    }
    data + beta * cut
}

/// Global minimiser of `Σ c_p x_p + β Σ w_pq |x_p − x_q|` (see the module docs); `true` = 1.
///
/// `cost` [nats] must be finite; `beta` [nats per δ²] > 0. With `beta = 0` the answer is the
/// voxel-wise `c < 0`.
pub fn minimise_binary_tv(
    cost: ArrayView3<f32>,
    beta: f32,
    options: &TvOptions,
    progress: &dyn Progress,
) -> (Array3<bool>, TvStats) {
    let (nz, ny, nx) = cost.dim();
    let mut out = Array3::from_elem((nz, ny, nx), false);
    let mut stats = TvStats::default();
    if beta <= 0.0 {
        out.zip_mut_with(&cost, |o, &c| *o = c < 0.0);
        return (out, stats);
    }
    let clamp = 2.0 * CROFTON_WEIGHT_SUM as f32;
    let core = options.block_core_vox.max(1);
    let halo = options.block_halo_vox;
    let ranges = |n: usize| -> Vec<(usize, usize)> {
        (0..n.div_ceil(core))
            .map(|b| (b * core, ((b + 1) * core).min(n)))
            .collect()
    };
    let (rz, ry, rx) = (ranges(nz), ranges(ny), ranges(nx));
    let n_blocks = rz.len() * ry.len() * rx.len();
    progress.begin("segment: global energy minimisation", n_blocks as u64);
    // One workspace for all blocks: the ≈ 16 f32 per voxel of a block are allocated and
    // page-faulted once instead of once per block (at 512³, 8 blocks, the per-block allocations
    // cost 4 million page faults and 42 s of system time on 2 threads; docs/segmentation.md §5).
    let mut ws = BlockWorkspace::default();
    for &(z0, z1) in &rz {
        for &(y0, y1) in &ry {
            for &(x0, x1) in &rx {
                let lo = [
                    z0.saturating_sub(halo),
                    y0.saturating_sub(halo),
                    x0.saturating_sub(halo),
                ];
                let hi = [
                    (z1 + halo).min(nz),
                    (y1 + halo).min(ny),
                    (x1 + halo).min(nx),
                ];
                let dims = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
                let sub = cost.slice(ndarray::s![lo[0]..hi[0], lo[1]..hi[1], lo[2]..hi[2]]);
                let n = dims[0] * dims[1] * dims[2];
                ws.g.resize(n, 0.0);
                ndarray::Zip::from(
                    ndarray::ArrayViewMut3::from_shape((dims[0], dims[1], dims[2]), &mut ws.g[..])
                        .expect("block shape"),
                )
                .and(sub)
                .par_for_each(|g, &c| *g = (-c / beta).clamp(-clamp, clamp));
                let (iters, capped, gap) = solve_rof_block(&mut ws, dims, options);
                let (g, v) = (&ws.g, &ws.v);
                stats.max_gap_per_voxel = stats.max_gap_per_voxel.max(gap);
                stats.blocks += 1;
                stats.max_iterations_used = stats.max_iterations_used.max(iters);
                stats.blocks_at_iteration_cap += capped as usize;
                stats.voxel_iterations += g.len() as u64 * iters as u64;
                ndarray::Zip::indexed(out.slice_mut(ndarray::s![z0..z1, y0..y1, x0..x1]))
                    .par_for_each(|(k, j, i), o| {
                        let idx = ((k + z0 - lo[0]) * dims[1] + (j + y0 - lo[1])) * dims[2]
                            + (i + x0 - lo[2]);
                        *o = v[idx] > 0.0;
                    });
                progress.advance(1);
            }
        }
    }
    (out, stats)
}

/// Row ranges of one edge direction: for plane-local row `j` and the x range where the
/// neighbour `(j + dy, i + dx)` exists.
#[derive(Clone, Copy)]
struct Edge {
    dz: usize,
    dy: isize,
    dx: isize,
    w: f32,
}

fn edges() -> [Edge; 13] {
    let mut e = [Edge {
        dz: 0,
        dy: 0,
        dx: 0,
        w: 0.0,
    }; 13];
    for (slot, (o, w)) in e.iter_mut().zip(CROFTON_26.iter()) {
        debug_assert!(o[0] >= 0);
        *slot = Edge {
            dz: o[0] as usize,
            dy: o[1],
            dx: o[2],
            w: *w as f32,
        };
    }
    e
}

/// `(y range, x range)` of the voxels whose neighbour along an edge lies inside the plane.
type RowRanges = ((usize, usize), (usize, usize));

/// Valid (y range, x range) of an edge inside a plane of `ny × nx`.
fn valid_ranges(e: &Edge, ny: usize, nx: usize) -> RowRanges {
    let y0 = if e.dy < 0 { (-e.dy) as usize } else { 0 };
    let y1 = if e.dy > 0 {
        ny.saturating_sub(e.dy as usize)
    } else {
        ny
    };
    let x0 = if e.dx < 0 { (-e.dx) as usize } else { 0 };
    let x1 = if e.dx > 0 {
        nx.saturating_sub(e.dx as usize)
    } else {
        nx
    };
    ((y0, y1.max(y0)), (x0, x1.max(x0)))
}

/// Dual ascent on the 13 edge planes of plane `k` (`yk`, layout [edge][y][x]):
/// `y_e ← clamp(y_e + σ (v̄_q − v̄_p), ±w_e)`, `vk` = v̄ of plane k, `vnext` = v̄ of plane k + 1
/// (`None` on the last plane).
#[allow(clippy::too_many_arguments)]
fn dual_plane(
    yk: &mut [f32],
    vk: &[f32],
    vnext: Option<&[f32]>,
    edges: &[Edge; 13],
    ranges: &[RowRanges],
    nx: usize,
    plane: usize,
    sigma: f32,
) {
    for (ei, e) in edges.iter().enumerate() {
        let vq_plane = if e.dz == 0 {
            vk
        } else {
            match vnext {
                Some(v) => v,
                None => continue,
            }
        };
        let ((j0, j1), (i0, i1)) = ranges[ei];
        let ye = &mut yk[ei * plane..(ei + 1) * plane];
        for j in j0..j1 {
            let p = j * nx;
            let q0 = (((j as isize + e.dy) as usize * nx + i0) as isize + e.dx) as usize;
            let yrow = &mut ye[p + i0..p + i1];
            let vp = &vk[p + i0..p + i1];
            let vq = &vq_plane[q0..q0 + (i1 - i0)];
            for ((yv, &a), &b) in yrow.iter_mut().zip(vp).zip(vq) {
                *yv = (*yv + sigma * (b - a)).clamp(-e.w, e.w);
            }
        }
    }
}

/// `(Kᵀy)` of plane `k` into `out` (overwritten): minus its own outgoing edges (`yk`) plus the
/// incoming ones, from plane k (dz = 0, `yk`) and from plane k − 1 (dz = 1, `yprev`).
#[allow(clippy::too_many_arguments)]
fn kty_plane(
    out: &mut [f32],
    yk: &[f32],
    yprev: Option<&[f32]>,
    has_next: bool,
    edges: &[Edge; 13],
    ranges: &[RowRanges],
    nx: usize,
    plane: usize,
) {
    out.iter_mut().for_each(|x| *x = 0.0);
    for (ei, e) in edges.iter().enumerate() {
        if e.dz == 0 || has_next {
            let ye = &yk[ei * plane..(ei + 1) * plane];
            for (b, &yv) in out.iter_mut().zip(ye) {
                *b -= yv;
            }
        }
        let src_plane = if e.dz == 0 { Some(yk) } else { yprev };
        if let Some(src_all) = src_plane {
            let src = &src_all[ei * plane..(ei + 1) * plane];
            let ((j0, j1), (i0, i1)) = ranges[ei];
            for jp in j0..j1 {
                let jq = (jp as isize + e.dy) as usize;
                let qi0 = (i0 as isize + e.dx) as usize;
                let dst = &mut out[jq * nx + qi0..jq * nx + qi0 + (i1 - i0)];
                let sl = &src[jp * nx + i0..jp * nx + i1];
                for (d, &yv) in dst.iter_mut().zip(sl) {
                    *d += yv;
                }
            }
        }
    }
}

/// Buffers of [`solve_rof_block`], reused from block to block: the data `g = −c/β` (filled by
/// the caller), the primal `v` (the result), its extrapolation `v̄` and the 13 duals per voxel.
#[derive(Default)]
struct BlockWorkspace {
    g: Vec<f32>,
    v: Vec<f32>,
    vbar: Vec<f32>,
    y: Vec<f32>,
}

/// Copies `src` into `dst`, reusing its allocation.
fn refill(dst: &mut Vec<f32>, src: &[f32]) {
    dst.clear();
    dst.extend_from_slice(src);
}

/// Solves the normalised ROF problem on one block whose data `g` is in `ws.g`, leaving the
/// minimiser `v` in `ws.v`; returns the iterations used, whether the iteration cap was hit and
/// the last certified gap per voxel (units of β).
///
/// One iteration is a single sweep over the z-planes: the dual ascent of plane k (which reads
/// v̄ of planes k and k + 1 before they change) immediately followed by the primal descent of
/// plane k (which reads the new duals of planes k and k − 1), so each dual plane is read and
/// written once per iteration while it is in cache. The planes are cut into one contiguous
/// chunk per thread; the planes a chunk reads across its borders are copied before the sweep
/// (and the new duals of the plane before a chunk recomputed from those copies), so every value
/// is the same function of the previous iterate whatever the chunking: same bits for any number
/// of threads.
fn solve_rof_block(ws: &mut BlockWorkspace, dims: [usize; 3], opt: &TvOptions) -> (u32, bool, f64) {
    let [nz, ny, nx] = dims;
    let plane = ny * nx;
    let BlockWorkspace { g, v, vbar, y } = ws;
    let g: &[f32] = g;
    let n = g.len();
    let edges = edges();
    let ranges: Vec<_> = edges.iter().map(|e| valid_ranges(e, ny, nx)).collect();
    refill(v, g);
    refill(vbar, g);
    // Duals laid out [z][edge][y][x] so one plane's 13 dual planes are contiguous; zeroed in
    // place (the pages stay mapped from the previous block).
    y.clear();
    y.resize(n * 13, 0.0);
    let mut tau: f32 = opt.initial_primal_step;
    let mut sigma: f32 = 1.0 / (tau * K_NORM_SQUARED);
    let check_every = opt.check_every.max(1);
    let n_chunks = rayon::current_num_threads().clamp(1, nz.max(1));
    let bounds: Vec<usize> = (0..=n_chunks).map(|c| c * nz / n_chunks).collect();
    let mut it = 0u32;
    let mut gap = f64::INFINITY;
    let mut lower = vec![0.0f64; nz];
    while it < opt.max_iterations {
        let theta = 1.0 / (1.0 + 2.0 * tau).sqrt();
        it += 1;
        let check =
            opt.gap_tolerance > 0.0 && (it.is_multiple_of(check_every) || it == opt.max_iterations);
        // Copies across chunk borders: for a border at plane b, v̄ of b (read by the dual of
        // b − 1 in the previous chunk) and the new duals of plane b − 1 (read by the primal of
        // b in the next chunk), recomputed from the old values.
        let borders: Vec<(Vec<f32>, Vec<f32>)> = bounds[1..n_chunks]
            .iter()
            .filter(|&&b| b > 0 && b < nz)
            .map(|&b| {
                let vb = vbar[b * plane..(b + 1) * plane].to_vec();
                let mut yprev = y[(b - 1) * 13 * plane..b * 13 * plane].to_vec();
                dual_plane(
                    &mut yprev,
                    &vbar[(b - 1) * plane..b * plane],
                    Some(&vb),
                    &edges,
                    &ranges,
                    nx,
                    plane,
                    sigma,
                );
                (vb, yprev)
            })
            .collect();
        // Split the arrays into per-chunk mutable pieces.
        let mut pieces = Vec::with_capacity(n_chunks);
        {
            let (mut vr, mut br, mut yr, mut lr) = (
                v.as_mut_slice(),
                vbar.as_mut_slice(),
                y.as_mut_slice(),
                lower.as_mut_slice(),
            );
            for c in 0..n_chunks {
                let len = bounds[c + 1] - bounds[c];
                let (va, vb_) = vr.split_at_mut(len * plane);
                let (ba, bb) = br.split_at_mut(len * plane);
                let (ya, yb) = yr.split_at_mut(len * 13 * plane);
                let (la, lb) = lr.split_at_mut(len);
                pieces.push((c, va, ba, ya, la));
                vr = vb_;
                br = bb;
                yr = yb;
                lr = lb;
            }
        }
        let borders = &borders;
        let bounds = &bounds;
        let (edges, ranges) = (&edges, &ranges);
        pieces.into_par_iter().for_each(|(c, vc, bc, yc, lc)| {
            let z0 = bounds[c];
            let z1 = bounds[c + 1];
            let mut kty = vec![0.0f32; plane];
            for k in z0..z1 {
                let lk = k - z0;
                // Dual of plane k: v̄ of k and k + 1 are still the old values.
                {
                    let (bk, rest) = bc[lk * plane..].split_at(plane);
                    let vnext: Option<&[f32]> = if k + 1 >= nz {
                        None
                    } else if k + 1 < z1 {
                        Some(&rest[..plane])
                    } else {
                        Some(&borders[c].0)
                    };
                    let yk = &mut yc[lk * 13 * plane..(lk + 1) * 13 * plane];
                    dual_plane(yk, bk, vnext, edges, ranges, nx, plane, sigma);
                }
                // Primal of plane k with the new duals of planes k and k − 1.
                let yprev: Option<&[f32]> = if k == 0 {
                    None
                } else if k > z0 {
                    Some(&yc[(lk - 1) * 13 * plane..lk * 13 * plane])
                } else {
                    Some(&borders[c - 1].1)
                };
                let yk = &yc[lk * 13 * plane..(lk + 1) * 13 * plane];
                kty_plane(&mut kty, yk, yprev, k + 1 < nz, edges, ranges, nx, plane);
                let gz = &g[k * plane..(k + 1) * plane];
                if check {
                    let mut lb = 0.0f64;
                    for (&b, &gg) in kty.iter().zip(gz) {
                        lb += ((b - gg) as f64).min(0.0);
                    }
                    lc[lk] = lb;
                }
                let vz = &mut vc[lk * plane..(lk + 1) * plane];
                let bz = &mut bc[lk * plane..(lk + 1) * plane];
                for (((vv, bb), &kt), &gg) in vz.iter_mut().zip(bz.iter_mut()).zip(&kty).zip(gz) {
                    let vn = (*vv - tau * kt + tau * gg) / (1.0 + tau);
                    *bb = vn + theta * (vn - *vv);
                    *vv = vn;
                }
            }
        });
        tau *= theta;
        sigma /= theta;
        if check {
            let lb: f64 = lower.iter().sum();
            let e = normalised_energy(v, g, dims, edges, ranges);
            gap = (e - lb) / n as f64;
            if gap <= opt.gap_tolerance {
                return (it, false, gap);
            }
        }
    }
    (it, opt.gap_tolerance > 0.0, gap)
}

/// `Σ −g_p x_p + Σ_e w_e [x_p ≠ x_q]` of `x = {v > 0}` (per-plane f64 sums, added in plane order).
fn normalised_energy(
    v: &[f32],
    g: &[f32],
    dims: [usize; 3],
    edges: &[Edge; 13],
    ranges: &[RowRanges],
) -> f64 {
    let [nz, _ny, nx] = dims;
    let plane = dims[1] * nx;
    let per_plane: Vec<f64> = (0..nz)
        .into_par_iter()
        .map(|k| {
            let mut acc = 0.0f64;
            for (&vv, &gg) in v[k * plane..(k + 1) * plane].iter().zip(&g[k * plane..]) {
                if vv > 0.0 {
                    acc -= gg as f64;
                }
            }
            for (ei, e) in edges.iter().enumerate() {
                if k + e.dz >= nz {
                    continue;
                }
                let ((j0, j1), (i0, i1)) = ranges[ei];
                let mut cut = 0u64;
                for j in j0..j1 {
                    let p = k * plane + j * nx;
                    let q = (k + e.dz) * plane + (j as isize + e.dy) as usize * nx;
                    let q = (q as isize + e.dx) as usize;
                    for (&a, &b) in v[p + i0..p + i1].iter().zip(&v[q + i0..q + i1]) {
                        cut += ((a > 0.0) != (b > 0.0)) as u64;
                    }
                }
                acc += cut as f64 * e.w as f64;
            }
            acc
        })
        .collect();
    per_plane.iter().sum()
}
