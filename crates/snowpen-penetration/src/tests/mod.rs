//! Tests of the penetration scene (small DEM runs, well under a second each), by topic, and
//! the small packings they share.

use super::checkpoint::Checkpointer;
use super::forcelog::read_force_log;
use super::run::files;
use super::*;
use snowpen_core::{Clump, NoProgress, Packing, PackingBond, Sphere};
use snowpen_dem::{BondSpec, ClumpSpec, DemParams, Probe, Solver, State};

mod analytic;
mod assembly;
mod params;
mod run;

/// A 3 × 3 × 3 cubic lattice of single-sphere grains, all neighbours bonded.
fn lattice(r: f64, n: usize) -> Packing {
    let mut p = Packing::default();
    let m = 4.0 / 3.0 * std::f64::consts::PI * r * r * r * 917.0;
    let i = 0.4 * m * r * r;
    let idx = |x: usize, y: usize, z: usize| (z * n + y) * n + x;
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let c = [
                    r + 2.0 * r * x as f64,
                    r + 2.0 * r * y as f64,
                    r + 2.0 * r * z as f64,
                ];
                let id = idx(x, y, z) as u32 + 1;
                p.spheres.push(Sphere {
                    center_m: c,
                    radius_m: r,
                    clump: id,
                });
                p.clumps.push(Clump {
                    id,
                    mass_kg: m,
                    center_of_mass_m: c,
                    principal_moments_kg_m2: [i; 3],
                    principal_axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                });
            }
        }
    }
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let a = idx(x, y, z);
                for (dx, dy, dz) in [(1, 0, 0), (0, 1, 0), (0, 0, 1)] {
                    let (x2, y2, z2) = (x + dx, y + dy, z + dz);
                    if x2 < n && y2 < n && z2 < n {
                        let b = idx(x2, y2, z2);
                        p.bonds.push(PackingBond {
                            a: a as u32 + 1,
                            b: b as u32 + 1,
                            area_m2: 0.1 * r * r,
                            sphere_pairs: vec![(a as u32, b as u32)],
                        });
                    }
                }
            }
        }
    }
    p
}

fn small_params() -> SceneParams {
    SceneParams {
        young_modulus_pa: 1e7,
        probe_speed_m_per_s: 0.5,
        probe_radius_m: Some(1.2e-4),
        target_depth_m: Some(1.0e-4),
        start_gap_m: Some(5e-6),
        cohesion_pa: 1e5,
        snapshot_count: 3,
        moving_average_samples: 5,
        smp_spacing_mm: 0.002,
        ..SceneParams::default()
    }
}

/// Active sphere-pair contacts whose spheres are more than half a period apart in raw
/// coordinates (they touch through the seam), and how many of them carry a force.
fn seam_contacts(st: &State) -> (usize, usize) {
    let c = st.periodic.expect("periodic state");
    let mut n = (0, 0);
    for k in 0..st.contacts.len() {
        let d = st.spheres.position_m[st.contacts.body2[k] as usize]
            - st.spheres.position_m[st.contacts.body1[k] as usize];
        if d.x.abs() > 0.5 * c.length_m[0] || d.y.abs() > 0.5 * c.length_m[1] {
            n.0 += 1;
            if st.contacts.state[k].flags & snowpen_dem::FLAG_ACTIVE != 0
                && st.contacts.output[k].force_n != [0.0; 3]
            {
                n.1 += 1;
            }
        }
    }
    n
}

/// A lattice with one extra grain on a corner, outside the probe's footprint: the sample top is
/// that grain's top, the snow under the probe lies 2R lower.
fn lattice_with_a_corner_tower(r: f64) -> Packing {
    let mut p = lattice(r, 3);
    let m = 4.0 / 3.0 * std::f64::consts::PI * r * r * r * 917.0;
    let c = [r, r, 7.0 * r];
    p.spheres.push(Sphere {
        center_m: c,
        radius_m: r,
        clump: 100,
    });
    p.clumps.push(Clump {
        id: 100,
        mass_kg: m,
        center_of_mass_m: c,
        principal_moments_kg_m2: [0.4 * m * r * r; 3],
        principal_axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    });
    p
}
