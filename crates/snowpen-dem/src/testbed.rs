//! Synthetic scenes for tests and benchmarks: a bonded bed of small clumps in a box with the
//! probe above it, and a helper computing rigid-body properties of a clump from its spheres.

use nalgebra::{Matrix3, SymmetricEigen, UnitQuaternion};

use crate::error::DemError;
use crate::geometry::{Probe, Wall};
use crate::periodic::PeriodicCell;
use crate::state::{BondSpec, ClumpSpec, State, V3};

/// Mass, centre of mass and principal inertia of a union of *disjoint* spheres of density ρ
/// (overlaps are counted twice; the snow pipeline takes these from the voxels instead).
/// Returns a [`ClumpSpec`] at rest with its principal axes as orientation.
pub fn clump_from_spheres(spheres: &[([f64; 3], f64)], density_kg_m3: f64) -> ClumpSpec {
    let mut m = 0.0;
    let mut com = V3::zeros();
    for (c, r) in spheres {
        let mi = 4.0 / 3.0 * std::f64::consts::PI * r * r * r * density_kg_m3;
        m += mi;
        com += mi * V3::from(*c);
    }
    com /= m;
    let mut inertia = Matrix3::zeros();
    for (c, r) in spheres {
        let mi = 4.0 / 3.0 * std::f64::consts::PI * r * r * r * density_kg_m3;
        let d = V3::from(*c) - com;
        inertia += Matrix3::identity() * (0.4 * mi * r * r + mi * d.norm_squared())
            - mi * d * d.transpose();
    }
    let eig = SymmetricEigen::new(inertia);
    let mut axes = eig.eigenvectors;
    if axes.determinant() < 0.0 {
        axes.set_column(2, &(-axes.column(2)));
    }
    let rot = nalgebra::Rotation3::from_matrix_unchecked(axes);
    let mut spec = ClumpSpec::new(
        m,
        com.into(),
        [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]],
        spheres.to_vec(),
    );
    spec.orientation = UnitQuaternion::from_rotation_matrix(&rot);
    spec
}

/// Parameters of [`bonded_bed`].
#[derive(Debug, Clone, PartialEq)]
pub struct BedSpec {
    /// Lattice sites along x, y, z (x and y are grouped by 2 into clumps of 2×2 spheres).
    pub sites: [usize; 3],
    /// Sphere radius [m].
    pub radius_m: f64,
    /// Lattice spacing as a fraction of the diameter (< 1 → neighbours overlap) .
    pub spacing_fraction: f64,
    /// Relative jitter of the site positions (deterministic from `seed`).
    pub jitter_fraction: f64,
    /// Density [kg m⁻³].
    pub density_kg_m3: f64,
    /// Bond strength (normal and shear) per sphere pair [N].
    pub bond_strength_n: f64,
    /// Probe base radius [m].
    pub probe_radius_m: f64,
    /// Probe speed (downwards) [m s⁻¹].
    pub probe_speed_m_s: f64,
    /// Seed of the jitter.
    pub seed: u64,
    /// Lateral periodic cell of periods (sites_x · spacing, sites_y · spacing) instead of the
    /// four side walls, with the seam pairs bonded like interior ones (default false).
    pub periodic_xy: bool,
}

impl Default for BedSpec {
    fn default() -> Self {
        Self {
            sites: [20, 20, 10],
            radius_m: 5e-5,
            spacing_fraction: 0.98,
            jitter_fraction: 0.005,
            density_kg_m3: 917.0,
            bond_strength_n: 2e-3,
            probe_radius_m: 3e-4,
            probe_speed_m_s: 1.0,
            seed: 1,
            periodic_xy: false,
        }
    }
}

fn splitmix(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// A bed of clumps (2×2 spheres each) on a jittered cubic lattice inside a box (bottom and four
/// side walls, or bottom wall and a lateral periodic cell with [`BedSpec::periodic_xy`]), every
/// touching pair of different clumps bonded force-free, the probe tip just above the centre of
/// the top surface. Returns the state and the number of bonds.
pub fn bonded_bed(spec: &BedSpec) -> Result<(State, usize), DemError> {
    let [nx, ny, nz] = spec.sites;
    let r = spec.radius_m;
    let a = 2.0 * r * spec.spacing_fraction;
    let mut rng = spec.seed;
    let mut state = State::new();
    let site = |i: usize, j: usize, k: usize, rng: &mut u64| -> [f64; 3] {
        let jit = |rng: &mut u64| (splitmix(rng) - 0.5) * 2.0 * spec.jitter_fraction * a;
        [
            r + i as f64 * a + jit(rng),
            r + j as f64 * a + jit(rng),
            r + k as f64 * a + jit(rng),
        ]
    };
    for k in 0..nz {
        for j in (0..ny).step_by(2) {
            for i in (0..nx).step_by(2) {
                let mut sph = Vec::new();
                for dj in 0..2 {
                    for di in 0..2 {
                        if i + di < nx && j + dj < ny {
                            sph.push((site(i + di, j + dj, k, &mut rng), r));
                        }
                    }
                }
                let spec_c = clump_from_spheres(&sph, spec.density_kg_m3);
                state.add_clump(&spec_c)?;
            }
        }
    }
    let lx = (nx as f64 - 1.0) * a + 2.0 * r;
    let ly = (ny as f64 - 1.0) * a + 2.0 * r;
    let lz = (nz as f64 - 1.0) * a + 2.0 * r;
    let pad = 0.02 * r;
    state.add_wall(Wall::fixed([0.0, 0.0, -pad], [0.0, 0.0, 1.0]))?;
    if spec.periodic_xy {
        state.set_periodic_cell(PeriodicCell::new(
            [nx as f64 * a, ny as f64 * a],
            [r - 0.5 * a, r - 0.5 * a],
        )?)?;
    } else {
        state.add_wall(Wall::fixed([-pad, 0.0, 0.0], [1.0, 0.0, 0.0]))?;
        state.add_wall(Wall::fixed([lx + pad, 0.0, 0.0], [-1.0, 0.0, 0.0]))?;
        state.add_wall(Wall::fixed([0.0, -pad, 0.0], [0.0, 1.0, 0.0]))?;
        state.add_wall(Wall::fixed([0.0, ly + pad, 0.0], [0.0, -1.0, 0.0]))?;
    }
    // Bonds: all pairs of different clumps closer than 1.01 (R1 + R2), found with the grid.
    let sp = &state.spheres;
    let mut grid = crate::broadphase::CellGrid::default();
    grid.build_periodic(&sp.position_m, 2.0 * r * 1.05, state.periodic.as_ref());
    let mut pairs = Vec::new();
    grid.candidate_pairs(
        &sp.position_m,
        &sp.radius_m,
        &sp.clump,
        0.01 * 2.0 * r,
        &mut pairs,
    );
    let bonds: Vec<BondSpec> = pairs
        .iter()
        .map(|&(i, j)| BondSpec {
            sphere_a: i,
            sphere_b: j,
            normal_strength_n: spec.bond_strength_n,
            shear_strength_n: spec.bond_strength_n,
        })
        .collect();
    let nb = state.add_bonds(&bonds)?;
    state.set_probe(Probe::smp_like(
        [0.5 * lx, 0.5 * ly, lz + 0.05 * r],
        [0.0, 0.0, -spec.probe_speed_m_s],
        spec.probe_radius_m,
        2.0 * lz,
        0.1 * spec.probe_radius_m,
    ))?;
    Ok((state, nb))
}
