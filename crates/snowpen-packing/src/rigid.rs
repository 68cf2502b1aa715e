//! Rigid-body properties (mass, centre of mass, inertia, principal axes) from voxels.
//!
//! - [`grain_props_from_labels`]: one [`GrainProps`] per label of a grid, from its voxels
//!   (science.md §3.5; what the grains stage also does). Used by tests and for inputs without a
//!   grain table.
//! - [`clump_from_spheres`]: properties of a clump known only by its spheres (external packings):
//!   the union of the spheres is voxelised on a fine grid, so overlapping spheres are not counted
//!   twice (a naive sum of sphere masses overestimates medial-axis clumps several-fold).

use crate::medial::label_boxes;
use nalgebra::{Matrix3, SymmetricEigen};
use snowpen_core::{Clump, GrainProps, Sphere, Volume, ICE_DENSITY_KG_M3};

/// Accumulated first and second moments of a set of equal cubes.
#[derive(Debug, Clone, Copy, Default)]
struct Moments {
    n: u64,
    s: [f64; 3],
    ss: [[f64; 3]; 3],
}

impl Moments {
    fn add(&mut self, p: [f64; 3]) {
        self.n += 1;
        for a in 0..3 {
            self.s[a] += p[a];
            for b in 0..3 {
                self.ss[a][b] += p[a] * p[b];
            }
        }
    }

    /// (mass, centre, inertia tensor) for cubes of edge `cell_m`, positions relative to `ref_m`.
    fn finish(&self, cell_m: f64, ref_m: [f64; 3]) -> (f64, [f64; 3], [[f64; 3]; 3]) {
        let n = self.n as f64;
        let m_cell = ICE_DENSITY_KG_M3 * cell_m.powi(3);
        let mass = m_cell * n;
        let mean = [self.s[0] / n, self.s[1] / n, self.s[2] / n];
        // Covariance about the centroid (shifted coordinates keep this well conditioned).
        let mut cov = [[0.0; 3]; 3];
        for a in 0..3 {
            for b in 0..3 {
                cov[a][b] = self.ss[a][b] / n - mean[a] * mean[b];
            }
        }
        let tr = cov[0][0] + cov[1][1] + cov[2][2];
        let own = m_cell * cell_m * cell_m / 6.0; // a cube's own moment about its centre
        let mut inertia = [[0.0; 3]; 3];
        for a in 0..3 {
            for b in 0..3 {
                let delta = if a == b { 1.0 } else { 0.0 };
                inertia[a][b] =
                    mass * (tr * delta - cov[a][b]) + if a == b { own * n } else { 0.0 };
            }
        }
        let center = [ref_m[0] + mean[0], ref_m[1] + mean[1], ref_m[2] + mean[2]];
        (mass, center, inertia)
    }
}

/// Principal moments (ascending) and axes (unit columns, right-handed, each axis's largest
/// component positive except possibly the third, which is fixed by handedness).
pub fn principal(inertia: &[[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let m = Matrix3::from_fn(|r, c| inertia[r][c]);
    let eig = SymmetricEigen::new(m);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let mut moments = [0.0; 3];
    let mut axes = [[0.0; 3]; 3];
    for (c, &o) in order.iter().enumerate() {
        moments[c] = eig.eigenvalues[o];
        let v = eig.eigenvectors.column(o);
        let mut ax = [v[0], v[1], v[2]];
        let big = (0..3)
            .max_by(|&a, &b| ax[a].abs().total_cmp(&ax[b].abs()))
            .unwrap_or(0);
        if ax[big] < 0.0 {
            ax.iter_mut().for_each(|x| *x = -*x);
        }
        axes[c] = ax;
    }
    let (a, b) = (axes[0], axes[1]);
    let cross = [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ];
    let dot: f64 = cross.iter().zip(axes[2].iter()).map(|(x, y)| x * y).sum();
    if dot < 0.0 {
        axes[2].iter_mut().for_each(|x| *x = -*x);
    }
    (moments, axes)
}

/// Grain properties of every non-zero label of an isotropic label grid, from the voxels
/// (ρ_ice = 917 kg/m³, each voxel a cube with its own inertia), sorted by id.
/// `max_inscribed_radius_m` is the largest distance (voxel centre to the nearest voxel centre not
/// in the grain) × voxel size; `touches_boundary` is set when a grain voxel lies on the array border.
/// Returns `None` if the grid is not isotropic.
pub fn grain_props_from_labels(labels: &Volume<u32>) -> Option<Vec<GrainProps>> {
    let vox = labels.isotropic_voxel_m()?;
    let max = labels.data.iter().copied().max().unwrap_or(0);
    let (boxes, _) = label_boxes(labels.data.view(), max);
    let shape = labels.shape();
    let mut out = Vec::new();
    for (id, bbox) in boxes.iter().enumerate() {
        let Some(bbox) = bbox else { continue };
        let id = id as u32;
        let mut mom = Moments::default();
        let ref_m = labels.voxel_center_m(bbox.lo[0], bbox.lo[1], bbox.lo[2]);
        for k in bbox.lo[0]..=bbox.hi[0] {
            for j in bbox.lo[1]..=bbox.hi[1] {
                for i in bbox.lo[2]..=bbox.hi[2] {
                    if labels.data[[k, j, i]] == id {
                        let c = labels.voxel_center_m(k, j, i);
                        mom.add([c[0] - ref_m[0], c[1] - ref_m[1], c[2] - ref_m[2]]);
                    }
                }
            }
        }
        let (mass, com, inertia) = mom.finish(vox, ref_m);
        let (moments, axes) = principal(&inertia);
        let patch = crate::medial::GrainPatch::new(labels.data.view(), id, *bbox);
        let touches = (0..3).any(|a| bbox.lo[a] == 0 || bbox.hi[a] + 1 == shape[a]);
        out.push(GrainProps {
            id,
            voxel_count: mom.n,
            volume_m3: mom.n as f64 * vox.powi(3),
            mass_kg: mass,
            center_of_mass_m: com,
            inertia_kg_m2: inertia,
            principal_moments_kg_m2: moments,
            principal_axes: axes,
            max_inscribed_radius_m: patch.max_radius() * vox,
            touches_boundary: touches,
        });
    }
    Some(out)
}

/// Cells per smallest sphere radius used by [`clump_from_spheres`].
pub const CELLS_PER_MIN_RADIUS: f64 = 8.0;
/// Upper bound on the cells per axis of [`clump_from_spheres`]'s grid (the cell grows if needed).
pub const MAX_CELLS_PER_AXIS: f64 = 96.0;

/// The cell grid of [`clump_from_spheres`]: lower corner [m], cell edge h [m] and cells per axis
/// over the bounding box of the spheres.
fn clump_grid(spheres: &[Sphere]) -> ([f64; 3], f64, [usize; 3]) {
    let r_min = spheres
        .iter()
        .map(|s| s.radius_m)
        .fold(f64::INFINITY, f64::min);
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for s in spheres {
        for a in 0..3 {
            lo[a] = lo[a].min(s.center_m[a] - s.radius_m);
            hi[a] = hi[a].max(s.center_m[a] + s.radius_m);
        }
    }
    let l_max = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
    let h = (r_min / CELLS_PER_MIN_RADIUS).max(l_max / MAX_CELLS_PER_AXIS);
    let n = [0, 1, 2].map(|a| ((hi[a] - lo[a]) / h).ceil().max(1.0) as usize);
    (lo, h, n)
}

/// Rigid-body properties of clump `id` made of `spheres` (all of that clump), from the voxelised
/// union of the spheres: cubic cells of edge h = max(r_min / 8, L_max / 96) (L_max: longest edge
/// of the clump's bounding box) over the bounding box; a cell counts if its centre lies in at
/// least one sphere. Ice density. Relative mass error is O(h / r): ≈ 1 % for two overlapping spheres at h = r/8 (tested).
pub fn clump_from_spheres(id: u32, spheres: &[Sphere]) -> Clump {
    let (lo, h, n) = clump_grid(spheres);
    // Row by row: each sphere covers one run of cells of a row; the runs are marked in a mask
    // (the exact centre-in-sphere test decides the ends), then the row's cells are added in
    // order. Cost ∝ rows × spheres + covered cells, instead of one nearest-sphere query per cell.
    let mut mom = Moments::default();
    let mut inside = vec![false; n[0]];
    for k in 0..n[2] {
        let qz = lo[2] + (k as f64 + 0.5) * h;
        for j in 0..n[1] {
            let qy = lo[1] + (j as f64 + 0.5) * h;
            inside.iter_mut().for_each(|b| *b = false);
            let mut any = false;
            for s in spheres {
                let (dy, dz) = (qy - s.center_m[1], qz - s.center_m[2]);
                let r2 = s.radius_m * s.radius_m;
                let rem = r2 - dy * dy - dz * dz;
                if rem <= 0.0 {
                    continue;
                }
                let half = rem.sqrt();
                // Cells whose centre may lie within ±half of the centre along x; one cell of
                // margin each side, settled by the exact test below.
                let first = ((s.center_m[0] - half - lo[0]) / h - 0.5).floor() - 1.0;
                let last = ((s.center_m[0] + half - lo[0]) / h - 0.5).ceil() + 1.0;
                let first = first.max(0.0) as usize;
                let last = (last.max(0.0) as usize).min(n[0] - 1);
                for (i, cell) in inside.iter_mut().enumerate().take(last + 1).skip(first) {
                    let qx = lo[0] + (i as f64 + 0.5) * h;
                    let d2 = (qx - s.center_m[0]).powi(2) + dy.powi(2) + dz.powi(2);
                    if d2 < r2 {
                        *cell = true;
                        any = true;
                    }
                }
            }
            if !any {
                continue;
            }
            for (i, _) in inside.iter().enumerate().filter(|(_, &b)| b) {
                let qx = lo[0] + (i as f64 + 0.5) * h;
                mom.add([qx - lo[0], qy - lo[1], qz - lo[2]]);
            }
        }
    }
    if mom.n == 0 {
        // Spheres smaller than a cell (cannot happen with h ≤ r_min/8); fall back to one sphere.
        let s = &spheres[0];
        let m = ICE_DENSITY_KG_M3 * 4.0 / 3.0 * std::f64::consts::PI * s.radius_m.powi(3);
        let i = 0.4 * m * s.radius_m * s.radius_m;
        return Clump {
            id,
            mass_kg: m,
            center_of_mass_m: s.center_m,
            principal_moments_kg_m2: [i; 3],
            principal_axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        };
    }
    let (mass, com, inertia) = mom.finish(h, lo);
    let (moments, axes) = principal(&inertia);
    Clump {
        id,
        mass_kg: mass,
        center_of_mass_m: com,
        principal_moments_kg_m2: moments,
        principal_axes: axes,
    }
}

/// A clump with the rigid-body properties of a grain (mass, centre of mass, principal inertia).
pub fn clump_from_grain(g: &GrainProps) -> Clump {
    Clump {
        id: g.id,
        mass_kg: g.mass_kg,
        center_of_mass_m: g.center_of_mass_m,
        principal_moments_kg_m2: g.principal_moments_kg_m2,
        principal_axes: g.principal_axes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_of_voxels_has_analytic_inertia() {
        // A 4×6×10 block (x × y × z) of voxels of 1e-5 m: I_xx = m (b² + c²) / 12 etc.
        let mut data = ndarray::Array3::<u32>::zeros((12, 8, 6));
        data.slice_mut(ndarray::s![1..11, 1..7, 1..5]).fill(3);
        let vol = Volume::new(data, 1e-5).unwrap();
        let g = &grain_props_from_labels(&vol).unwrap()[0];
        let (a, b, c) = (4e-5, 6e-5, 10e-5);
        let m = 917.0 * a * b * c;
        assert!((g.mass_kg - m).abs() < 1e-12 * m);
        let ixx = m * (b * b + c * c) / 12.0;
        let iyy = m * (a * a + c * c) / 12.0;
        let izz = m * (a * a + b * b) / 12.0;
        for (got, want) in [
            (g.inertia_kg_m2[0][0], ixx),
            (g.inertia_kg_m2[1][1], iyy),
            (g.inertia_kg_m2[2][2], izz),
        ] {
            assert!((got - want).abs() < 1e-9 * want, "{got} vs {want}");
        }
        assert!((g.principal_moments_kg_m2[0] - izz).abs() < 1e-9 * izz);
        assert!((g.principal_axes[0][2].abs() - 1.0).abs() < 1e-12);
        assert!(!g.touches_boundary);
        for (got, want) in g.center_of_mass_m.iter().zip([3e-5, 4e-5, 6e-5]) {
            assert!((got - want).abs() < 1e-15, "{got} vs {want}");
        }
    }

    #[test]
    fn two_overlapping_spheres_are_not_double_counted() {
        let r = 1e-4;
        let s = |x: f64| Sphere {
            center_m: [x, 0.0, 0.0],
            radius_m: r,
            clump: 1,
        };
        // Two spheres with centres r apart: union volume = 2·(4/3)πr³ − lens, lens = 5πr³/12.
        let c = clump_from_spheres(1, &[s(0.0), s(r)]);
        let v = 2.0 * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3)
            - 5.0 * std::f64::consts::PI * r.powi(3) / 12.0;
        let rel = (c.mass_kg / 917.0 - v).abs() / v;
        assert!(rel < 0.02, "relative mass error {rel}");
        assert!((c.center_of_mass_m[0] - r / 2.0).abs() < 0.01 * r);
    }

    /// The row-run voxelisation counts exactly the cells whose centre lies in some sphere:
    /// compared with a brute-force test of every cell against every sphere on random clumps.
    #[test]
    fn clump_voxelisation_matches_brute_force() {
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..12 {
            let ns = 1 + case % 5;
            let spheres: Vec<Sphere> = (0..ns)
                .map(|_| Sphere {
                    center_m: [1e-4 * rnd(), 1e-4 * rnd(), 1e-4 * rnd()],
                    radius_m: 2e-5 + 4e-5 * rnd(),
                    clump: 3,
                })
                .collect();
            let c = clump_from_spheres(3, &spheres);
            // Brute force on the same grid.
            let (lo, h, n) = clump_grid(&spheres);
            let mut mom = Moments::default();
            for k in 0..n[2] {
                for j in 0..n[1] {
                    for i in 0..n[0] {
                        let q = [
                            lo[0] + (i as f64 + 0.5) * h,
                            lo[1] + (j as f64 + 0.5) * h,
                            lo[2] + (k as f64 + 0.5) * h,
                        ];
                        let inside = spheres.iter().any(|s| {
                            let d2: f64 = (0..3).map(|a| (q[a] - s.center_m[a]).powi(2)).sum();
                            d2 < s.radius_m * s.radius_m
                        });
                        if inside {
                            mom.add([q[0] - lo[0], q[1] - lo[1], q[2] - lo[2]]);
                        }
                    }
                }
            }
            let (mass, com, _) = mom.finish(h, lo);
            assert_eq!(c.mass_kg, mass, "case {case}: mass");
            assert_eq!(c.center_of_mass_m, com, "case {case}: centre of mass");
        }
    }
}
