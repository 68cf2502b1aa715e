//! Cauchy–Crofton area weights of the 13 undirected 26-neighbour directions for any voxel shape.
//!
//! The weight of direction `e_k` (physical vector) is `w_k = V_cell · ΔΦ_k / (π |e_k|)`, with
//! `ΔΦ_k` the solid angle of the Voronoi cell of `e_k / |e_k|` among the 26 directions on the unit
//! sphere (science.md §1.2). On an isotropic grid these are `snowpen_core::voxel::CROFTON_26`
//! (used as is); on an anisotropic grid the solid angles are integrated here with a fixed
//! Fibonacci-sphere quadrature (deterministic, ≈ 1e-3 relative accuracy).

use snowpen_core::interfaces::direction_units;
use snowpen_core::voxel::CROFTON_26;

/// Per-direction geometry on a given voxel grid, in the order of [`CROFTON_26`].
#[derive(Debug, Clone)]
pub(crate) struct Directions {
    /// Crofton area weight [m²] of one cut pair of each direction.
    pub weight_m2: [f64; 13],
    /// Unit vector `[x, y, z]` of each direction (from `p` to `p + offset`).
    pub unit: [[f64; 3]; 13],
}

fn physical(o: [isize; 3], voxel_m: [f64; 3]) -> [f64; 3] {
    [
        o[2] as f64 * voxel_m[0],
        o[1] as f64 * voxel_m[1],
        o[0] as f64 * voxel_m[2],
    ]
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Voronoi solid angles [sr] of the 13 undirected directions (one of the two antipodal cells),
/// by quadrature over `samples` Fibonacci-sphere points.
pub(crate) fn solid_angles(voxel_m: [f64; 3], samples: usize) -> [f64; 13] {
    let unit: Vec<[f64; 3]> = CROFTON_26
        .iter()
        .map(|(o, _)| {
            let v = physical(*o, voxel_m);
            let n = norm(v);
            [v[0] / n, v[1] / n, v[2] / n]
        })
        .collect();
    let mut hits = [0u64; 13];
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    for s in 0..samples {
        let z = 1.0 - (2.0 * s as f64 + 1.0) / samples as f64;
        let r = (1.0 - z * z).max(0.0).sqrt();
        let phi = golden * s as f64;
        let p = [r * phi.cos(), r * phi.sin(), z];
        // Nearest of the 26 directions = largest |dot| among the 13 undirected ones.
        let mut best = 0;
        let mut best_dot = -1.0;
        for (k, u) in unit.iter().enumerate() {
            let d = (p[0] * u[0] + p[1] * u[1] + p[2] * u[2]).abs();
            if d > best_dot {
                best_dot = d;
                best = k;
            }
        }
        hits[best] += 1;
    }
    // Each undirected direction owns two antipodal cells; return one cell's solid angle.
    let mut out = [0.0; 13];
    for k in 0..13 {
        out[k] = 2.0 * std::f64::consts::PI * hits[k] as f64 / samples as f64;
    }
    out
}

impl Directions {
    /// Directions and weights for voxels of edges `voxel_m = [δx, δy, δz]` [m].
    pub fn new(voxel_m: [f64; 3]) -> Self {
        let [a, b, c] = voxel_m;
        let close = |p: f64, q: f64| (p - q).abs() <= 1e-9 * p.abs().max(q.abs());
        let isotropic = close(a, b) && close(a, c);
        let omega = if isotropic {
            None
        } else {
            Some(solid_angles(voxel_m, 400_000))
        };
        let cell = a * b * c;
        let mut weight_m2 = [0.0; 13];
        let unit = direction_units(voxel_m);
        for (k, (o, w)) in CROFTON_26.iter().enumerate() {
            let n = norm(physical(*o, voxel_m));
            weight_m2[k] = match omega {
                None => w * a * a,
                Some(om) => cell * om[k] / (std::f64::consts::PI * n),
            };
        }
        Self { weight_m2, unit }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quadrature_reproduces_the_isotropic_core_weights() {
        let om = solid_angles([1.0; 3], 400_000);
        for (k, (o, w)) in CROFTON_26.iter().enumerate() {
            let len = norm(physical(*o, [1.0; 3]));
            let wk = om[k] / (std::f64::consts::PI * len);
            assert!((wk - w).abs() < 2e-3 * w, "direction {o:?}: {wk} vs {w}");
        }
        let total: f64 = om.iter().sum::<f64>() * 2.0;
        assert!((total - 4.0 * std::f64::consts::PI).abs() < 1e-9);
    }

    #[test]
    fn anisotropic_weights_measure_planes_in_every_axis() {
        // A plane normal to axis a cuts, per unit area, |n·e_k| / V_cell pairs of direction k.
        // Σ_k w_k |n·e_k| / V_cell should be ≈ 1: within the error of the 26-direction quadrature, which grows with the
        // anisotropy (−7 % on isotropic grids, −13 % along z for δz = 2.5 δx).
        let vox = [1.0, 1.0, 2.5];
        let d = Directions::new(vox);
        let cell: f64 = vox.iter().product();
        for axis in 0..3 {
            let mut n = [0.0; 3];
            n[axis] = 1.0;
            let s: f64 = (0..13)
                .map(|k| {
                    let e = physical(CROFTON_26[k].0, vox);
                    d.weight_m2[k] * (e[0] * n[0] + e[1] * n[1] + e[2] * n[2]).abs() / cell
                })
                .sum();
            assert!((s - 1.0).abs() < 0.15, "axis {axis}: {s}");
        }
    }
}
