//! Rigid-body properties of each grain from its voxels (science.md §3.5).
//!
//! Sums of voxel indices and their products are exact integers (i64/i128), so the centre of mass
//! and the inertia tensor are independent of the order of summation and of the thread count.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use ndarray::ArrayView3;
use rayon::prelude::*;
use snowpen_core::{GrainProps, ICE_DENSITY_KG_M3};

#[derive(Clone, Copy, Default)]
struct Moments {
    count: u64,
    /// Σ i, Σ j, Σ k (x, y, z index).
    s: [i64; 3],
    /// Σ xx, yy, zz, xy, xz, yz of indices.
    ss: [i64; 6],
    peak_d2: f32,
    touches: bool,
}

impl Moments {
    fn merge(&mut self, o: &Moments) {
        self.count += o.count;
        for a in 0..3 {
            self.s[a] += o.s[a];
        }
        for a in 0..6 {
            self.ss[a] += o.ss[a];
        }
        self.peak_d2 = self.peak_d2.max(o.peak_d2);
        self.touches |= o.touches;
    }
}

/// Sorts eigenpairs ascending, fixes a sign convention (largest-magnitude component of the first
/// two axes positive) and makes the frame right-handed (third axis = first × second).
pub(crate) fn principal(inertia: Matrix3<f64>) -> ([f64; 3], [[f64; 3]; 3]) {
    let eig = SymmetricEigen::new(inertia);
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let mut axes: Vec<Vector3<f64>> = Vec::with_capacity(3);
    for &c in &idx[..2] {
        let mut v: Vector3<f64> = eig.eigenvectors.column(c).into_owned();
        v /= v.norm();
        let big = (0..3)
            .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
            .expect("3 components");
        if v[big] < 0.0 {
            v = -v;
        }
        axes.push(v);
    }
    let third = axes[0].cross(&axes[1]);
    axes.push(third / third.norm());
    let moments = [
        eig.eigenvalues[idx[0]],
        eig.eigenvalues[idx[1]],
        eig.eigenvalues[idx[2]],
    ];
    let cols = [
        [axes[0][0], axes[0][1], axes[0][2]],
        [axes[1][0], axes[1][1], axes[1][2]],
        [axes[2][0], axes[2][1], axes[2][2]],
    ];
    (moments, cols)
}

/// Properties of grains `1..=grains` of `labels` (0 = not ice). `d2` is the squared distance map
/// in units of `distance_unit_m`²; `voxel_m = [δx, δy, δz]`, `origin_m = [x, y, z]` [m].
pub(crate) fn grain_props(
    labels: ArrayView3<u32>,
    d2: ArrayView3<f32>,
    grains: u32,
    voxel_m: [f64; 3],
    origin_m: [f64; 3],
    distance_unit_m: f64,
) -> Vec<GrainProps> {
    let (nz, ny, nx) = labels.dim();
    let n = grains as usize + 1;
    let acc = (0..nz)
        .into_par_iter()
        .fold(
            || vec![Moments::default(); n],
            |mut acc, k| {
                for j in 0..ny {
                    for i in 0..nx {
                        let g = labels[[k, j, i]];
                        if g == 0 {
                            continue;
                        }
                        let m = &mut acc[g as usize];
                        let (x, y, z) = (i as i64, j as i64, k as i64);
                        m.count += 1;
                        m.s[0] += x;
                        m.s[1] += y;
                        m.s[2] += z;
                        m.ss[0] += x * x;
                        m.ss[1] += y * y;
                        m.ss[2] += z * z;
                        m.ss[3] += x * y;
                        m.ss[4] += x * z;
                        m.ss[5] += y * z;
                        m.peak_d2 = m.peak_d2.max(d2[[k, j, i]]);
                        m.touches |=
                            k == 0 || j == 0 || i == 0 || k + 1 == nz || j + 1 == ny || i + 1 == nx;
                    }
                }
                acc
            },
        )
        .reduce(
            || vec![Moments::default(); n],
            |mut a, b| {
                a.iter_mut().zip(b.iter()).for_each(|(x, y)| x.merge(y));
                a
            },
        );
    let [dx, dy, dz] = voxel_m;
    let voxel_m3 = dx * dy * dz;
    let m_vox = ICE_DENSITY_KG_M3 * voxel_m3;
    (1..n)
        .map(|g| {
            let m = &acc[g];
            let c = m.count as f64;
            let cn = m.count as i128;
            // Central second moments in index units: (n Σab − Σa Σb) / n, exact numerator.
            let central = |ab: i64, a: i64, b: i64| -> f64 {
                (cn * ab as i128 - a as i128 * b as i128) as f64 / c
            };
            let sxx = central(m.ss[0], m.s[0], m.s[0]) * dx * dx;
            let syy = central(m.ss[1], m.s[1], m.s[1]) * dy * dy;
            let szz = central(m.ss[2], m.s[2], m.s[2]) * dz * dz;
            let sxy = central(m.ss[3], m.s[0], m.s[1]) * dx * dy;
            let sxz = central(m.ss[4], m.s[0], m.s[2]) * dx * dz;
            let syz = central(m.ss[5], m.s[1], m.s[2]) * dy * dz;
            let mass = m_vox * c;
            // Own inertia of each voxel (a box): m (b² + c²) / 12 about each axis.
            let own = [
                mass * (dy * dy + dz * dz) / 12.0,
                mass * (dx * dx + dz * dz) / 12.0,
                mass * (dx * dx + dy * dy) / 12.0,
            ];
            let ixx = m_vox * (syy + szz) + own[0];
            let iyy = m_vox * (sxx + szz) + own[1];
            let izz = m_vox * (sxx + syy) + own[2];
            let ixy = -m_vox * sxy;
            let ixz = -m_vox * sxz;
            let iyz = -m_vox * syz;
            let inertia = [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]];
            let (principal_moments_kg_m2, principal_axes) =
                principal(Matrix3::from_fn(|r, col| inertia[r][col]));
            GrainProps {
                id: g as u32,
                voxel_count: m.count,
                volume_m3: c * voxel_m3,
                mass_kg: mass,
                center_of_mass_m: [
                    origin_m[0] + (m.s[0] as f64 / c + 0.5) * dx,
                    origin_m[1] + (m.s[1] as f64 / c + 0.5) * dy,
                    origin_m[2] + (m.s[2] as f64 / c + 0.5) * dz,
                ],
                inertia_kg_m2: inertia,
                principal_moments_kg_m2,
                principal_axes,
                max_inscribed_radius_m: (m.peak_d2 as f64).sqrt() * distance_unit_m,
                touches_boundary: m.touches,
            }
        })
        .collect()
}
