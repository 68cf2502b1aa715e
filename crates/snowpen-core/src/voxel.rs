//! Voxel geometry shared by several stages.
//!
//! - [`edt_squared`] / [`edt`]: exact Euclidean distance transform (separable lower-envelope
//!   algorithm of Felzenszwalb & Huttenlocher, linear time, parallel over lines; anisotropic
//!   spacing allowed).
//! - [`label_components`]: connected components with 6-, 18- or 26-connectivity.
//! - [`CROFTON_26`] and [`boundary_area_m2`]: unbiased surface area from the 13 undirected
//!   26-neighbour directions with Cauchy–Crofton weights (science.md §1.2). Counting voxel faces
//!   instead overestimates the area of a smooth surface by ≈ 1.5 on average.
//!
//! All functions are deterministic and give the same bits for any rayon thread count.

use ndarray::{Array3, ArrayView3, Axis, Zip};
use rayon::prelude::*;

/// What lies beyond the border of the array, for the distance transform.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outside {
    /// Outside the array is background: distances are bounded by the distance to the border
    /// (half a voxel beyond the last voxel centre, i.e. the virtual voxel at index −1 or n).
    Background,
    /// Outside the array is foreground: only `false` voxels inside the array count.
    Foreground,
}

/// Neighbourhood used to decide whether two voxels are connected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Connectivity {
    /// Voxels sharing a face.
    Six,
    /// Voxels sharing a face or an edge.
    Eighteen,
    /// Voxels sharing a face, an edge or a corner.
    TwentySix,
}

impl Connectivity {
    /// All neighbour offsets `(dz, dy, dx)` of this connectivity (both signs).
    pub fn offsets(self) -> Vec<[isize; 3]> {
        let max_nonzero = match self {
            Connectivity::Six => 1,
            Connectivity::Eighteen => 2,
            Connectivity::TwentySix => 3,
        };
        let mut out = Vec::new();
        for dz in -1..=1isize {
            for dy in -1..=1isize {
                for dx in -1..=1isize {
                    let nz = (dz != 0) as usize + (dy != 0) as usize + (dx != 0) as usize;
                    if nz >= 1 && nz <= max_nonzero {
                        out.push([dz, dy, dx]);
                    }
                }
            }
        }
        out
    }
}

/// The voxel `at + offset` (indices `(k, j, i)`, offset `(dz, dy, dx)`), or `None` when it
/// lies outside an array of shape `dim = (nz, ny, nx)`: the one bounds test of the
/// neighbourhood loops.
#[inline]
pub fn offset_voxel(
    dim: (usize, usize, usize),
    at: [usize; 3],
    offset: [isize; 3],
) -> Option<[usize; 3]> {
    let k = at[0].checked_add_signed(offset[0])?;
    let j = at[1].checked_add_signed(offset[1])?;
    let i = at[2].checked_add_signed(offset[2])?;
    (k < dim.0 && j < dim.1 && i < dim.2).then_some([k, j, i])
}

/// Cauchy–Crofton weight [δ²] of a cut face-neighbour pair (|e| = δ).
pub const CROFTON_FACE: f64 = 0.18331;
/// Cauchy–Crofton weight [δ²] of a cut edge-neighbour pair (|e| = √2 δ).
pub const CROFTON_EDGE: f64 = 0.10452;
/// Cauchy–Crofton weight [δ²] of a cut corner-neighbour pair (|e| = √3 δ).
pub const CROFTON_CORNER: f64 = 0.08128;

/// The 13 undirected 26-neighbour directions `(dz, dy, dx)` with their Cauchy–Crofton area
/// weight in units of δ² (isotropic grid of spacing δ).
///
/// The weight of direction `e` is `ΔΦ / (π |e|)` with `ΔΦ` the solid angle of the Voronoi cell of
/// `e` on the unit sphere (science.md §1.2). The area of a digital surface is approximately
/// Σ over neighbour pairs `(p, p + e)` that the surface separates of `weight(e) · δ²`.
pub const CROFTON_26: [([isize; 3], f64); 13] = [
    ([0, 0, 1], CROFTON_FACE),
    ([0, 1, 0], CROFTON_FACE),
    ([1, 0, 0], CROFTON_FACE),
    ([0, 1, 1], CROFTON_EDGE),
    ([0, 1, -1], CROFTON_EDGE),
    ([1, 0, 1], CROFTON_EDGE),
    ([1, 0, -1], CROFTON_EDGE),
    ([1, 1, 0], CROFTON_EDGE),
    ([1, -1, 0], CROFTON_EDGE),
    ([1, 1, 1], CROFTON_CORNER),
    ([1, 1, -1], CROFTON_CORNER),
    ([1, -1, 1], CROFTON_CORNER),
    ([1, -1, -1], CROFTON_CORNER),
];

/// Exact squared Euclidean distance from each `true` voxel centre to the nearest `false` voxel
/// centre, in squared units of `spacing` (`[x, y, z]`; pass `[1.0; 3]` for voxel units).
///
/// `false` voxels get 0. With [`Outside::Foreground`] and no `false` voxel on any path, the value
/// is `f32::INFINITY`. Memory: the output array (4 bytes per voxel) plus one line buffer per thread.
pub fn edt_squared(mask: ArrayView3<bool>, spacing: [f64; 3], outside: Outside) -> Array3<f32> {
    let mut d: Array3<f32> = mask.mapv(|m| if m { f32::INFINITY } else { 0.0 });
    let virtual_background = outside == Outside::Background;
    // Array axis 2 is x, 1 is y, 0 is z; spacing is [x, y, z].
    for (axis, step) in [(2usize, spacing[0]), (1, spacing[1]), (0, spacing[2])] {
        if d.len_of(Axis(axis)) == 0 {
            continue;
        }
        Zip::from(d.lanes_mut(Axis(axis))).par_for_each(|mut lane| {
            let n = lane.len();
            let f: Vec<f64> = lane.iter().map(|&v| v as f64).collect();
            let mut out = vec![0.0f64; n];
            lower_envelope_1d(&f, step, virtual_background, &mut out);
            for (dst, src) in lane.iter_mut().zip(out) {
                *dst = src as f32;
            }
        });
    }
    d
}

/// Exact Euclidean distance (the square root of [`edt_squared`]), in units of `spacing`.
pub fn edt(mask: ArrayView3<bool>, spacing: [f64; 3], outside: Outside) -> Array3<f32> {
    let mut d = edt_squared(mask, spacing, outside);
    d.par_mapv_inplace(f32::sqrt);
    d
}

/// One-dimensional squared distance transform: `out[q] = min_p (q·s − p·s)² + f[p]`, over the
/// finite samples `f[p]` plus, if `virtual_background`, zero-valued samples at `p = −1` and `p = n`.
fn lower_envelope_1d(f: &[f64], s: f64, virtual_background: bool, out: &mut [f64]) {
    let n = f.len();
    // Samples as (position, value), in increasing position.
    let mut pos: Vec<f64> = Vec::with_capacity(n + 2);
    let mut val: Vec<f64> = Vec::with_capacity(n + 2);
    if virtual_background {
        pos.push(-s);
        val.push(0.0);
    }
    for (p, &fp) in f.iter().enumerate() {
        if fp.is_finite() {
            pos.push(p as f64 * s);
            val.push(fp);
        }
    }
    if virtual_background {
        pos.push(n as f64 * s);
        val.push(0.0);
    }
    if pos.is_empty() {
        out.iter_mut().for_each(|o| *o = f64::INFINITY);
        return;
    }
    // Lower envelope of parabolas y = (x − pos)² + val.
    let m = pos.len();
    let mut v = vec![0usize; m]; // indices of parabolas in the envelope
    let mut z = vec![0.0f64; m + 1]; // boundaries between envelope parabolas
    let mut k = 0usize;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    let intersect = |a: usize, b: usize| -> f64 {
        ((val[b] + pos[b] * pos[b]) - (val[a] + pos[a] * pos[a])) / (2.0 * (pos[b] - pos[a]))
    };
    for q in 1..m {
        let mut x = intersect(v[k], q);
        while x <= z[k] {
            // k > 0 here: z[0] = −∞ and x is finite.
            k -= 1;
            x = intersect(v[k], q);
        }
        k += 1;
        v[k] = q;
        z[k] = x;
        z[k + 1] = f64::INFINITY;
    }
    let mut k = 0usize;
    for (q, o) in out.iter_mut().enumerate() {
        let x = q as f64 * s;
        while z[k + 1] < x {
            k += 1;
        }
        let dx = x - pos[v[k]];
        *o = dx * dx + val[v[k]];
    }
}

/// Labels the connected components of the `true` voxels.
///
/// Returns the label grid (0 = background, components numbered 1..=n in raster order (z, y, x)
/// of their first voxel) and n. Serial union–find with the root at the smallest raster index;
/// uses 4 bytes per voxel besides the output. Volumes above `u32::MAX` voxels are not supported.
pub fn label_components(mask: ArrayView3<bool>, connectivity: Connectivity) -> (Array3<u32>, u32) {
    let (nz, ny, nx) = mask.dim();
    let total = nz * ny * nx;
    assert!(
        total < u32::MAX as usize,
        "label_components: {total} voxels exceed the u32 index range"
    );
    // Offsets of already-visited neighbours (earlier in raster order).
    let back: Vec<[isize; 3]> = connectivity
        .offsets()
        .into_iter()
        .filter(|o| (o[0], o[1], o[2]) < (0, 0, 0))
        .collect();
    let mut parent: Vec<u32> = vec![u32::MAX; total];
    fn find(parent: &mut [u32], mut p: u32) -> u32 {
        let mut root = p;
        while parent[root as usize] != root {
            root = parent[root as usize];
        }
        while parent[p as usize] != root {
            let next = parent[p as usize];
            parent[p as usize] = root;
            p = next;
        }
        root
    }
    let idx = |k: usize, j: usize, i: usize| ((k * ny + j) * nx + i) as u32;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                if !mask[[k, j, i]] {
                    continue;
                }
                let p = idx(k, j, i);
                parent[p as usize] = p;
                for o in &back {
                    let (kk, jj, ii) = (k as isize + o[0], j as isize + o[1], i as isize + o[2]);
                    if kk < 0 || jj < 0 || ii < 0 || jj >= ny as isize || ii >= nx as isize {
                        continue;
                    }
                    let (kk, jj, ii) = (kk as usize, jj as usize, ii as usize);
                    if !mask[[kk, jj, ii]] {
                        continue;
                    }
                    let q = idx(kk, jj, ii);
                    let rp = find(&mut parent, p);
                    let rq = find(&mut parent, q);
                    if rp != rq {
                        let (lo, hi) = if rp < rq { (rp, rq) } else { (rq, rp) };
                        parent[hi as usize] = lo;
                    }
                }
            }
        }
    }
    let mut labels = Array3::<u32>::zeros((nz, ny, nx));
    let mut next = 0u32;
    {
        let flat = labels
            .as_slice_mut()
            .expect("freshly allocated array is contiguous");
        for p in 0..total {
            if parent[p] == u32::MAX {
                continue;
            }
            let r = find(&mut parent, p as u32) as usize;
            if r == p {
                next += 1;
                flat[p] = next;
            } else {
                flat[p] = flat[r];
            }
        }
    }
    (labels, next)
}

/// Area [m²] of the interface between `true` and `false` voxels inside the array, estimated with
/// the Cauchy–Crofton weights [`CROFTON_26`] on an isotropic grid of edge `voxel_m` [m].
///
/// Neighbour pairs that cross the array border are not counted (a sample's cut faces are not
/// surface). Counts are integers per direction, so the result is independent of thread count.
pub fn boundary_area_m2(mask: ArrayView3<bool>, voxel_m: f64) -> f64 {
    let (nz, ny, nx) = mask.dim();
    let counts: Vec<[u64; 13]> = (0..nz)
        .into_par_iter()
        .map(|k| {
            let mut c = [0u64; 13];
            for j in 0..ny {
                for i in 0..nx {
                    let a = mask[[k, j, i]];
                    for (d, (o, _)) in CROFTON_26.iter().enumerate() {
                        let Some(q) = offset_voxel((nz, ny, nx), [k, j, i], *o) else {
                            continue;
                        };
                        if mask[q] != a {
                            c[d] += 1;
                        }
                    }
                }
            }
            c
        })
        .collect();
    let mut total = [0u64; 13];
    for c in &counts {
        for d in 0..13 {
            total[d] += c[d];
        }
    }
    let area_vox2: f64 = (0..13).map(|d| total[d] as f64 * CROFTON_26[d].1).sum();
    area_vox2 * voxel_m * voxel_m
}

#[cfg(test)]
mod tests {

    /// `offset_voxel` against a brute-force signed-integer bounds test over every voxel and
    /// every 26-neighbour offset of a 2×3×4 array.
    #[test]
    fn offset_voxel_matches_signed_bounds_test() {
        let dim = (2usize, 3usize, 4usize);
        let mut inside = 0;
        for k in 0..dim.0 {
            for j in 0..dim.1 {
                for i in 0..dim.2 {
                    for o in Connectivity::TwentySix.offsets() {
                        let q = [
                            k as i64 + o[0] as i64,
                            j as i64 + o[1] as i64,
                            i as i64 + o[2] as i64,
                        ];
                        let want = (q[0] >= 0
                            && q[1] >= 0
                            && q[2] >= 0
                            && q[0] < dim.0 as i64
                            && q[1] < dim.1 as i64
                            && q[2] < dim.2 as i64)
                            .then(|| [q[0] as usize, q[1] as usize, q[2] as usize]);
                        assert_eq!(offset_voxel(dim, [k, j, i], o), want, "{k} {j} {i} {o:?}");
                        inside += want.is_some() as usize;
                    }
                }
            }
        }
        // Ordered neighbour pairs: an axis of length n has 3n − 2 (position, step) pairs that
        // stay inside, so Π(3n − 2) − N = 4·7·10 − 24 (the zero offset removed).
        assert_eq!(inside, 4 * 7 * 10 - 24);
    }

    use super::*;
    use proptest::prelude::*;

    fn brute_edt2(mask: &Array3<bool>, s: [f64; 3], outside: Outside) -> Array3<f64> {
        let (nz, ny, nx) = mask.dim();
        let mut bg: Vec<[f64; 3]> = Vec::new();
        let lo = if outside == Outside::Background {
            -1
        } else {
            0
        };
        for k in lo..nz as isize - lo {
            for j in lo..ny as isize - lo {
                for i in lo..nx as isize - lo {
                    let inside = k >= 0
                        && j >= 0
                        && i >= 0
                        && (k as usize) < nz
                        && (j as usize) < ny
                        && (i as usize) < nx;
                    if !inside || !mask[[k as usize, j as usize, i as usize]] {
                        bg.push([i as f64 * s[0], j as f64 * s[1], k as f64 * s[2]]);
                    }
                }
            }
        }
        Array3::from_shape_fn((nz, ny, nx), |(k, j, i)| {
            if !mask[[k, j, i]] {
                return 0.0;
            }
            let p = [i as f64 * s[0], j as f64 * s[1], k as f64 * s[2]];
            bg.iter()
                .map(|b| (0..3).map(|a| (p[a] - b[a]).powi(2)).sum::<f64>())
                .fold(f64::INFINITY, f64::min)
        })
    }

    fn brute_components(mask: &Array3<bool>, c: Connectivity) -> (Array3<u32>, u32) {
        let (nz, ny, nx) = mask.dim();
        let mut lab = Array3::<u32>::zeros((nz, ny, nx));
        let mut n = 0;
        let offs = c.offsets();
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    if !mask[[k, j, i]] || lab[[k, j, i]] != 0 {
                        continue;
                    }
                    n += 1;
                    let mut stack = vec![(k, j, i)];
                    lab[[k, j, i]] = n;
                    while let Some((a, b, cc)) = stack.pop() {
                        for o in &offs {
                            let Some([x, y, z]) = offset_voxel((nz, ny, nx), [a, b, cc], *o) else {
                                continue;
                            };
                            if mask[[x, y, z]] && lab[[x, y, z]] == 0 {
                                lab[[x, y, z]] = n;
                                stack.push((x, y, z));
                            }
                        }
                    }
                }
            }
        }
        (lab, n)
    }

    fn mask_strategy() -> impl Strategy<Value = Array3<bool>> {
        (1usize..6, 1usize..6, 1usize..6, 0.0f64..1.0).prop_flat_map(|(a, b, c, p)| {
            proptest::collection::vec(proptest::bool::weighted(p), a * b * c)
                .prop_map(move |v| Array3::from_shape_vec((a, b, c), v).unwrap())
        })
    }

    proptest! {
        #[test]
        fn edt_matches_brute_force(mask in mask_strategy(),
                                   sx in 0.5f64..2.0, sy in 0.5f64..2.0, sz in 0.5f64..2.0,
                                   bg in proptest::bool::ANY) {
            let outside = if bg { Outside::Background } else { Outside::Foreground };
            let s = [sx, sy, sz];
            let fast = edt_squared(mask.view(), s, outside);
            let slow = brute_edt2(&mask, s, outside);
            for (a, b) in fast.iter().zip(slow.iter()) {
                if b.is_infinite() {
                    prop_assert!(a.is_infinite());
                } else {
                    prop_assert!((*a as f64 - b).abs() <= 1e-5 * b.max(1.0), "{a} vs {b}");
                }
            }
        }

        #[test]
        fn components_match_flood_fill(mask in mask_strategy(), c in 0usize..3) {
            let conn = [Connectivity::Six, Connectivity::Eighteen, Connectivity::TwentySix][c];
            let (fast, n) = label_components(mask.view(), conn);
            let (slow, m) = brute_components(&mask, conn);
            prop_assert_eq!(n, m);
            // Flood fill in raster order also numbers by first voxel: identical grids.
            prop_assert_eq!(fast, slow);
        }
    }

    #[test]
    fn offsets_counts() {
        assert_eq!(Connectivity::Six.offsets().len(), 6);
        assert_eq!(Connectivity::Eighteen.offsets().len(), 18);
        assert_eq!(Connectivity::TwentySix.offsets().len(), 26);
    }

    #[test]
    fn edt_of_single_background_voxel_is_euclidean() {
        let mut m = Array3::from_elem((7, 7, 7), true);
        m[[3, 3, 3]] = false;
        let d = edt(m.view(), [1.0, 2.0, 3.0], Outside::Foreground);
        // Voxel (k, j, i) = (5, 4, 3): dx = 0, dy = 1·2, dz = 2·3.
        assert!((d[[5, 4, 3]] as f64 - (4.0f64 + 36.0).sqrt()).abs() < 1e-5);
        assert_eq!(d[[3, 3, 3]], 0.0);
    }

    #[test]
    fn edt_all_foreground() {
        let m = Array3::from_elem((3, 4, 5), true);
        let inf = edt_squared(m.view(), [1.0; 3], Outside::Foreground);
        assert!(inf.iter().all(|v| v.is_infinite()));
        let b = edt(m.view(), [1.0; 3], Outside::Background);
        // Distance to the virtual background just outside the border.
        assert_eq!(b[[0, 0, 0]], 1.0);
        assert_eq!(b[[1, 1, 2]], 2.0);
    }

    fn ball(n: usize, r: f64) -> Array3<bool> {
        let c = (n as f64 - 1.0) / 2.0;
        Array3::from_shape_fn((n, n, n), |(k, j, i)| {
            let d2 = (k as f64 - c).powi(2) + (j as f64 - c).powi(2) + (i as f64 - c).powi(2);
            d2 <= r * r
        })
    }

    #[test]
    fn crofton_area_of_digital_spheres_is_unbiased() {
        for r in [10.0, 20.0] {
            let n = (2.0 * r) as usize + 6;
            let est = boundary_area_m2(ball(n, r).view(), 1.0);
            let truth = 4.0 * std::f64::consts::PI * r * r;
            let ratio = est / truth;
            assert!((ratio - 1.0).abs() < 0.01, "r = {r}: ratio {ratio}");
        }
    }

    #[test]
    fn crofton_area_of_axis_plane_counts_every_direction() {
        // Half-space x < 5 in a 10³ cube. Cut pairs: 10·10 along x, 10·9 for each of the four
        // edge directions with a non-zero x step, 9·9 for each of the four corner directions
        // (pairs crossing the array border are skipped).
        let m = Array3::from_shape_fn((10, 10, 10), |(_, _, i)| i < 5);
        let a = boundary_area_m2(m.view(), 1.0);
        let expected =
            100.0 * CROFTON_FACE + 4.0 * 90.0 * CROFTON_EDGE + 4.0 * 81.0 * CROFTON_CORNER;
        assert!((a - expected).abs() < 1e-9, "{a} vs {expected}");
        // An infinite axis-aligned plane is estimated at 0.9265 of its area: the weights are
        // unbiased on average over orientations, not for every orientation.
        let per_unit = CROFTON_FACE + 4.0 * CROFTON_EDGE + 4.0 * CROFTON_CORNER;
        assert!((per_unit - 0.92651).abs() < 1e-4, "{per_unit}");
        assert!((boundary_area_m2(m.view(), 1e-5) - a * 1e-10).abs() < 1e-18);
    }

    #[test]
    fn face_counting_would_be_biased() {
        // Sanity check that the test above is meaningful: plain face counts are ≈ 1.5× too big.
        let r = 20.0;
        let m = ball(46, r);
        let mut faces = 0usize;
        for ((k, j, i), &v) in m.indexed_iter() {
            for o in Connectivity::Six.offsets() {
                let q = [k as isize + o[0], j as isize + o[1], i as isize + o[2]];
                if q.iter().all(|x| (0..46).contains(x))
                    && m[[q[0] as usize, q[1] as usize, q[2] as usize]] != v
                    && v
                {
                    faces += 1;
                }
            }
        }
        let ratio = faces as f64 / (4.0 * std::f64::consts::PI * r * r);
        assert!(ratio > 1.4 && ratio < 1.6, "{ratio}");
    }

    #[test]
    fn results_independent_of_thread_count() {
        let m = ball(40, 15.0);
        let run = |t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| {
                    (
                        edt_squared(m.view(), [1.0, 1.5, 2.0], Outside::Background),
                        boundary_area_m2(m.view(), 1.0).to_bits(),
                    )
                })
        };
        let (a, x) = run(1);
        let (b, y) = run(2);
        assert_eq!(x, y);
        assert!(a
            .iter()
            .zip(b.iter())
            .all(|(p, q)| p.to_bits() == q.to_bits()));
    }
}
