//! Separable Gaussian filter (f32, mirror boundary), parallel and deterministic.
//!
//! Each axis pass convolves whole rows (x), whole rows of a plane (y) or whole rows of a
//! z–x slab (z) with the 1-D kernel, copying the lines it reads into a small per-task buffer,
//! so the passes are in place (no second full-volume array) and vectorise. Every output value is
//! the same fixed-order sum for any thread count.

use ndarray::{Array3, ArrayView3, Axis};
use rayon::prelude::*;

use crate::grey::GreyValue;

/// Normalised sampled Gaussian of standard deviation `sigma` [voxels], radius ⌈3σ⌉ (≥ 1).
pub fn kernel(sigma: f64) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as isize;
    let k: Vec<f64> = (-r..=r)
        .map(|d| (-0.5 * (d as f64 / sigma).powi(2)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.iter().map(|v| (v / s) as f32).collect()
}

/// Mirror index into `0..n` (`-1 → 0`, `n → n-1`).
fn mirror(i: isize, n: usize) -> usize {
    let n = n as isize;
    let mut i = i;
    loop {
        if i < 0 {
            i = -i - 1;
        } else if i >= n {
            i = 2 * n - i - 1;
        } else {
            return i as usize;
        }
    }
}

/// 1-D convolution of `line` (length n) with `k`, mirror boundary; `pad` is scratch.
fn convolve_line(line: &mut [f32], pad: &mut Vec<f32>, k: &[f32]) {
    let n = line.len();
    let r = (k.len() / 2) as isize;
    pad.clear();
    pad.extend((-r..n as isize + r).map(|i| line[mirror(i, n)]));
    for (i, out) in line.iter_mut().enumerate() {
        let w = &pad[i..i + k.len()];
        let mut acc = 0.0f32;
        for (kv, v) in k.iter().zip(w) {
            acc += kv * v;
        }
        *out = acc;
    }
}

/// Convolves the `rows` rows of length `len` stored in `src` (row-major) along the row index,
/// writing into `dst` (same layout): `dst[r] = Σ_t k[t] src[mirror(r + t − R)]`.
fn convolve_rows(src: &[f32], dst: &mut [f32], rows: usize, len: usize, k: &[f32]) {
    let r = (k.len() / 2) as isize;
    for (row, out) in dst.chunks_exact_mut(len).enumerate().take(rows) {
        out.iter_mut().for_each(|o| *o = 0.0);
        for (t, &kv) in k.iter().enumerate() {
            let s = mirror(row as isize + t as isize - r, rows);
            let inp = &src[s * len..(s + 1) * len];
            for (o, &v) in out.iter_mut().zip(inp) {
                *o += kv * v;
            }
        }
    }
}

/// In-place Gaussian filter of a contiguous `(nz, ny, nx)` f32 array (see the module docs).
pub fn gaussian_filter_in_place(data: &mut Array3<f32>, sigma_vox: f64) {
    if sigma_vox <= 0.0 || data.is_empty() {
        return;
    }
    let k = kernel(sigma_vox);
    let (nz, ny, nx) = data.dim();
    // x and y inside each z-plane.
    data.axis_iter_mut(Axis(0))
        .into_par_iter()
        .for_each(|mut plane| {
            let p = plane.as_slice_mut().expect("contiguous plane");
            let mut pad = Vec::with_capacity(nx + k.len());
            for row in p.chunks_exact_mut(nx) {
                convolve_line(row, &mut pad, &k);
            }
            let src = p.to_vec();
            convolve_rows(&src, p, ny, nx, &k);
        });
    // z: one y at a time, the z–x slab copied into a contiguous buffer.
    if nz > 1 {
        data.axis_iter_mut(Axis(1))
            .into_par_iter()
            .for_each(|mut slab| {
                let mut buf = Vec::with_capacity(nz * nx);
                for row in slab.rows() {
                    buf.extend(row.iter().copied());
                }
                let mut out = vec![0.0f32; nz * nx];
                convolve_rows(&buf, &mut out, nz, nx, &k);
                for (mut row, o) in slab.rows_mut().into_iter().zip(out.chunks_exact(nx)) {
                    row.iter_mut().zip(o).for_each(|(d, &v)| *d = v);
                }
            });
    }
}

/// Gaussian filter with standard deviation `sigma_vox` [voxels] along each axis (kernel radius
/// ⌈3σ⌉, mirror boundary). `sigma_vox = 0` returns the input as f32.
pub fn gaussian_filter<T: GreyValue>(data: ArrayView3<T>, sigma_vox: f64) -> Array3<f32> {
    let mut out = Array3::from_shape_vec(
        data.dim(),
        data.iter().map(|v| v.to_f32()).collect::<Vec<f32>>(),
    )
    .expect("shape");
    gaussian_filter_in_place(&mut out, sigma_vox);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct (non-separable-pass) reference: triple sum with mirror indices.
    fn reference(a: &Array3<f32>, sigma: f64) -> Array3<f32> {
        let k = kernel(sigma);
        let r = (k.len() / 2) as isize;
        let (nz, ny, nx) = a.dim();
        Array3::from_shape_fn((nz, ny, nx), |(z, y, x)| {
            let mut acc = 0.0f64;
            for (a1, &ka) in k.iter().enumerate() {
                for (b1, &kb) in k.iter().enumerate() {
                    for (c1, &kc) in k.iter().enumerate() {
                        let zz = mirror(z as isize + a1 as isize - r, nz);
                        let yy = mirror(y as isize + b1 as isize - r, ny);
                        let xx = mirror(x as isize + c1 as isize - r, nx);
                        acc += (ka * kb * kc) as f64 * a[[zz, yy, xx]] as f64;
                    }
                }
            }
            acc as f32
        })
    }

    #[test]
    fn separable_passes_match_the_direct_triple_sum() {
        let a = Array3::from_shape_fn((5, 7, 9), |(z, y, x)| {
            ((z * 31 + y * 7 + x * 3) % 11) as f32
        });
        for sigma in [0.6, 1.3] {
            let f = gaussian_filter(a.view(), sigma);
            let r = reference(&a, sigma);
            for (u, v) in f.iter().zip(r.iter()) {
                assert!((u - v).abs() < 1e-4, "{u} vs {v} (σ {sigma})");
            }
        }
    }
}
