//! Separable Gaussian blur of a voxel grid (used for neck smoothing and for the CT point-spread
//! function).

use ndarray::Array3;
use rayon::prelude::*;

/// Normalised 1-D Gaussian kernel of standard deviation `sigma` \[voxels\], truncated at
/// `ceil(3σ)` voxels.
fn kernel(sigma: f64) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as i64;
    let w: Vec<f64> = (-r..=r)
        .map(|x| (-(x as f64).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = w.iter().sum();
    w.iter().map(|v| (v / s) as f32).collect()
}

/// Gaussian blur with standard deviation `sigma_vox` \[voxels\] along each axis, the border
/// extended by replicating the edge voxels. Each output voxel is the same fixed-order sum of its
/// input neighbourhood, so the result is the same for any thread count. `sigma_vox ≤ 0` returns
/// a copy.
pub fn gaussian_blur(input: &Array3<f32>, sigma_vox: f64) -> Array3<f32> {
    if sigma_vox <= 0.0 {
        return input.clone();
    }
    let k = kernel(sigma_vox);
    let r = (k.len() / 2) as isize;
    let (nz, ny, nx) = input.dim();
    if nz * ny * nx == 0 {
        return input.clone();
    }
    let src = input.as_standard_layout();
    let src = src.as_slice().expect("standard layout is contiguous");
    let clamp = |q: isize, n: usize| q.clamp(0, n as isize - 1) as usize;
    // x: 1-D convolution of every row.
    let mut a = vec![0.0f32; src.len()];
    a.par_chunks_mut(nx)
        .zip(src.par_chunks(nx))
        .for_each(|(o, i)| {
            for (q, out) in o.iter_mut().enumerate() {
                let mut acc = 0.0f32;
                for (t, &w) in k.iter().enumerate() {
                    acc += w * i[clamp(q as isize + t as isize - r, nx)];
                }
                *out = acc;
            }
        });
    // y: rows of one z slice combined row-wise (contiguous, vectorisable).
    let plane = ny * nx;
    let mut b = vec![0.0f32; src.len()];
    b.par_chunks_mut(plane)
        .zip(a.par_chunks(plane))
        .for_each(|(o, i)| {
            for j in 0..ny {
                let orow = &mut o[j * nx..(j + 1) * nx];
                for (t, &w) in k.iter().enumerate() {
                    let jj = clamp(j as isize + t as isize - r, ny);
                    let irow = &i[jj * nx..(jj + 1) * nx];
                    for (ov, &iv) in orow.iter_mut().zip(irow) {
                        *ov += w * iv;
                    }
                }
            }
        });
    // z: whole slices combined.
    let mut c = vec![0.0f32; src.len()];
    c.par_chunks_mut(plane).enumerate().for_each(|(kz, o)| {
        for (t, &w) in k.iter().enumerate() {
            let kk = clamp(kz as isize + t as isize - r, nz);
            let islice = &b[kk * plane..(kk + 1) * plane];
            for (ov, &iv) in o.iter_mut().zip(islice) {
                *ov += w * iv;
            }
        }
    });
    Array3::from_shape_vec((nz, ny, nx), c).expect("shape matches")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct (non-separable) convolution with replicated borders, for comparison.
    fn brute_force(input: &Array3<f32>, sigma: f64) -> Array3<f32> {
        let k = kernel(sigma);
        let r = (k.len() / 2) as isize;
        let (nz, ny, nx) = input.dim();
        let c = |q: isize, n: usize| q.clamp(0, n as isize - 1) as usize;
        Array3::from_shape_fn((nz, ny, nx), |(z, y, x)| {
            let mut acc = 0.0f64;
            for (a, &wa) in k.iter().enumerate() {
                for (b, &wb) in k.iter().enumerate() {
                    for (d, &wd) in k.iter().enumerate() {
                        let v = input[[
                            c(z as isize + a as isize - r, nz),
                            c(y as isize + b as isize - r, ny),
                            c(x as isize + d as isize - r, nx),
                        ]];
                        acc += wa as f64 * wb as f64 * wd as f64 * v as f64;
                    }
                }
            }
            acc as f32
        })
    }

    #[test]
    fn separable_blur_equals_direct_convolution() {
        let input = Array3::from_shape_fn((9, 7, 11), |(z, y, x)| {
            ((z * 31 + y * 17 + x * 7) % 13) as f32
        });
        let fast = gaussian_blur(&input, 1.3);
        let slow = brute_force(&input, 1.3);
        for (a, b) in fast.iter().zip(slow.iter()) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
    }

    #[test]
    fn preserves_constants_and_mass_of_an_interior_impulse() {
        let c = Array3::<f32>::from_elem((6, 7, 8), 3.5);
        let b = gaussian_blur(&c, 1.0);
        assert!(b.iter().all(|v| (v - 3.5).abs() < 1e-5));
        let mut d = Array3::<f32>::zeros((21, 21, 21));
        d[[10, 10, 10]] = 1.0;
        let b = gaussian_blur(&d, 1.0);
        let total: f32 = b.iter().sum();
        assert!((total - 1.0).abs() < 1e-5);
        // Variance along x of the blurred impulse is σ² (up to truncation at 3σ).
        let var: f32 = b
            .indexed_iter()
            .map(|((_, _, i), v)| v * (i as f32 - 10.0).powi(2))
            .sum();
        assert!((var - 1.0).abs() < 0.03, "{var}");
    }
}
