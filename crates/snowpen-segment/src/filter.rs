//! Separable Gaussian filter (f32 output, mirror boundary), parallel and deterministic.

use ndarray::{Array3, ArrayView3, Axis};
use rayon::prelude::*;

use crate::grey::GreyValue;

fn kernel(sigma: f64) -> Vec<f32> {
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

fn convolve_line(line: &mut [f32], buf: &mut Vec<f32>, k: &[f32]) {
    let n = line.len();
    let r = (k.len() / 2) as isize;
    buf.clear();
    buf.extend_from_slice(line);
    for (i, out) in line.iter_mut().enumerate() {
        let mut acc = 0.0f32;
        for (t, kv) in k.iter().enumerate() {
            acc += kv * buf[mirror(i as isize + t as isize - r, n)];
        }
        *out = acc;
    }
}

/// Gaussian filter with standard deviation `sigma_vox` [voxels] along each axis (kernel radius
/// ⌈3σ⌉, mirror boundary). `sigma_vox = 0` returns the input as f32.
pub fn gaussian_filter<T: GreyValue>(data: ArrayView3<T>, sigma_vox: f64) -> Array3<f32> {
    let mut out = data.mapv(|v| v.to_f32());
    if sigma_vox <= 0.0 {
        return out;
    }
    let k = kernel(sigma_vox);
    // x and y inside each z-plane.
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .for_each(|mut plane| {
            let mut buf = Vec::new();
            let mut line = Vec::new();
            for mut row in plane.rows_mut() {
                line.clear();
                line.extend(row.iter().cloned());
                convolve_line(&mut line, &mut buf, &k);
                row.iter_mut().zip(&line).for_each(|(o, v)| *o = *v);
            }
            for mut col in plane.columns_mut() {
                line.clear();
                line.extend(col.iter().cloned());
                convolve_line(&mut line, &mut buf, &k);
                col.iter_mut().zip(&line).for_each(|(o, v)| *o = *v);
            }
        });
    // z, one y at a time.
    out.axis_iter_mut(Axis(1))
        .into_par_iter()
        .for_each(|mut zx| {
            let mut buf = Vec::new();
            let mut line = Vec::new();
            for mut col in zx.columns_mut() {
                line.clear();
                line.extend(col.iter().cloned());
                convolve_line(&mut line, &mut buf, &k);
                col.iter_mut().zip(&line).for_each(|(o, v)| *o = *v);
            }
        });
    out
}
