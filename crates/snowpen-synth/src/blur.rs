//! Separable Gaussian blur of a voxel grid (used for neck smoothing and for the CT point-spread
//! function).

use ndarray::{Array3, Axis, Zip};

/// Normalised 1-D Gaussian kernel of standard deviation `sigma` [voxels], truncated at
/// `ceil(3σ)` voxels.
fn kernel(sigma: f64) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as i64;
    let w: Vec<f64> = (-r..=r)
        .map(|x| (-(x as f64).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = w.iter().sum();
    w.iter().map(|v| (v / s) as f32).collect()
}

/// Gaussian blur with standard deviation `sigma_vox` [voxels] along each axis, the border
/// extended by replicating the edge voxels. Each output voxel depends only on its input
/// neighbourhood, so the result is the same for any thread count. `sigma_vox ≤ 0` returns a copy.
pub fn gaussian_blur(input: &Array3<f32>, sigma_vox: f64) -> Array3<f32> {
    if sigma_vox <= 0.0 {
        return input.clone();
    }
    let k = kernel(sigma_vox);
    let r = (k.len() / 2) as isize;
    let mut cur = input.clone();
    for axis in [2usize, 1, 0] {
        let mut out = Array3::<f32>::zeros(cur.raw_dim());
        Zip::from(out.lanes_mut(Axis(axis)))
            .and(cur.lanes(Axis(axis)))
            .par_for_each(|mut o, i| {
                let n = i.len() as isize;
                for q in 0..n {
                    let mut acc = 0.0f32;
                    for (t, &w) in k.iter().enumerate() {
                        let p = (q + t as isize - r).clamp(0, n - 1);
                        acc += w * i[p as usize];
                    }
                    o[q as usize] = acc;
                }
            });
        cur = out;
    }
    cur
}

#[cfg(test)]
mod tests {
    use super::*;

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
