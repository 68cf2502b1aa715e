//! Tests of the penetration scene (small DEM runs, well under a second each).

use super::forcelog::read_force_log;
use super::run::files;
use super::*;
use snowpen_core::{Clump, NoProgress, Packing, PackingBond, Sphere};
use snowpen_dem::{BondSpec, ClumpSpec, DemParams, Probe, Solver, State};

/// A probe pushed straight down on the middle sphere B of a row A–B–C of equal spheres
/// (radius R, touching, A and C fixed, B free, bonds A–B and B–C, no gravity, no friction).
///
/// Derivation: B moving down by u shears both bonds by u (the bond normals are horizontal; the
/// normal extension is u²/(4R), second order, and the torques of the two shear forces cancel by
/// symmetry, so B does not rotate). Each bond resists with k_s u, k_s = ρ E R (equal spheres:
/// k_n = E R). The probe–sphere contact is a spring k_p = E R (DEM convention for kinematic
/// bodies) compressed by s − u, s = tip travel past first contact. Quasi-statically
/// k_p (s − u) = 2 k_s u, so the probe force is
///     F(s) = k_p·2k_s/(k_p + 2k_s) · s = 2ρ/(1 + 2ρ) · E R · s,
/// until k_s u reaches the shear strength a_s (μ = 0): both bonds break at F = 2 a_s.
/// Inertia adds an oscillation of amplitude at most k_p² v/(K ω), K = k_p + 2k_s, ω = √(K/m)
/// (undamped, constant-speed loading from rest), which bounds the allowed deviation.
#[test]
fn probe_on_a_fixed_bonded_row_follows_the_analytic_elastic_force_until_rupture() {
    let (r, e, rho, a_s) = (1e-4, 1e8, 0.3, 1e-3);
    let v = 0.002;
    let density = 917.0;
    let mut state = State::new();
    let fixed = |x: f64| ClumpSpec::sphere([x, 0.0, 0.0], r, density).kinematic();
    state.add_clump(&fixed(-2.0 * r)).unwrap();
    state
        .add_clump(&ClumpSpec::sphere([0.0, 0.0, 0.0], r, density))
        .unwrap();
    state.add_clump(&fixed(2.0 * r)).unwrap();
    let bond = |a, b| BondSpec {
        sphere_a: a,
        sphere_b: b,
        normal_strength_n: a_s,
        shear_strength_n: a_s,
    };
    state.add_bonds(&[bond(0, 1), bond(1, 2)]).unwrap();
    let gap = 1e-7;
    state
        .set_probe(Probe::smp_like(
            [0.0, 0.0, r + gap],
            [0.0, 0.0, -v],
            5e-5,
            1e-4,
            1e-7,
        ))
        .unwrap();
    let params = DemParams {
        young_modulus_pa: e,
        stiffness_ratio: rho,
        friction_coefficient: 0.0,
        probe_friction_coefficient: 0.0,
        gravity_m_s2: [0.0; 3],
        damping: 0.2,
        ..DemParams::default()
    }
    .check()
    .unwrap();
    let mut solver = Solver::new(&params);
    solver.prepare(&mut state).unwrap();
    let m = 4.0 / 3.0 * std::f64::consts::PI * r * r * r * density;
    let (kp, ks) = (e * r, rho * e * r);
    let k_eff = kp * 2.0 * ks / (kp + 2.0 * ks);
    let omega = ((kp + 2.0 * ks) / m).sqrt();
    let amplitude = kp * kp * v / ((kp + 2.0 * ks) * omega);
    let mut zero_steps = 0;
    let mut checked = 0;
    let mut last_force = 0.0;
    let mut broke = false;
    for _ in 0..20_000 {
        let tip = state.probe.as_ref().unwrap().tip_position_m[2];
        solver.step(&mut state).unwrap();
        let f = state.probe.as_ref().unwrap().force_n;
        let s = r - tip; // tip travel past the top of B (force evaluated at this tip height)
        if !state.bond_breaks.is_empty() {
            broke = true;
            break;
        }
        if s < 0.0 {
            assert_eq!(
                f,
                [0.0, 0.0, 0.0],
                "force before contact must be exactly zero"
            );
            zero_steps += 1;
            continue;
        }
        let analytic = k_eff * s;
        assert!(
            (f[2] - analytic).abs() <= 1.5 * amplitude + 1e-12,
            "s = {s:e}: F = {} N, analytic {analytic} N (tolerance {amplitude:e})",
            f[2]
        );
        assert!(
            f[0].abs() < 1e-9 * f[2].abs().max(1e-12) + 1e-15
                && f[1].abs() < 1e-9 * f[2].abs().max(1e-12) + 1e-15
        );
        last_force = f[2];
        checked += 1;
    }
    assert!(broke, "the bonds never broke");
    assert!(
        zero_steps > 10 && checked > 100,
        "zero {zero_steps}, checked {checked}"
    );
    // Both bonds fail in shear together at F = 2 a_s (the last pre-rupture step is one step short).
    assert_eq!(state.bond_breaks.len(), 2);
    assert!(state
        .bond_breaks
        .iter()
        .all(|b| b.mode == snowpen_dem::BreakMode::Shear));
    let rel = (last_force - 2.0 * a_s).abs() / (2.0 * a_s);
    assert!(
        rel < 0.01,
        "force before rupture {last_force} N vs 2 a_s = {} N",
        2.0 * a_s
    );
}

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

#[test]
fn assembly_follows_the_packing() {
    let r = 1e-4;
    let p = lattice(r, 3);
    let params = SceneParams {
        stack_copies: 2,
        ..small_params()
    }
    .check()
    .unwrap();
    let s = assemble(&p, &params).unwrap();
    assert_eq!(s.state.clumps.len(), 54);
    assert_eq!(s.state.spheres.len(), 54);
    // 54 bonds per copy, none across copies; each with σ·A/N.
    assert_eq!(s.bond_pairs.len(), 108);
    assert_eq!(s.state.contacts.bonded_count(), 108);
    let k = s.state.contacts.find(0, 1).unwrap();
    assert_eq!(
        s.state.contacts.state[k].normal_strength_n,
        1e5 * 0.1 * r * r
    );
    // Bonds start force-free: reference overlap equals the current overlap (0 for touching).
    assert!(s.state.contacts.state[k].reference_overlap_m.abs() < 1e-18);
    assert!((s.top_z_m - 12.0 * r).abs() < 1e-15);
    assert_eq!(s.state.walls.len(), 5);
    assert_eq!(s.axis_xy_m, [3.0 * r, 3.0 * r]);
    let probe = s.state.probe.unwrap();
    assert_eq!(probe.tip_position_m[2], s.top_z_m + 5e-6);
    // Bad inputs are refused with a reason.
    let mut bad = p.clone();
    bad.spheres[3].clump = 999;
    let e = assemble(&bad, &params).unwrap_err().to_string();
    assert!(e.contains("clump 999"), "{e}");
    let e = SceneParams {
        lateral_periodic: true,
        ..SceneParams::default()
    }
    .check()
    .unwrap_err()
    .to_string();
    assert!(e.contains("not supported"), "{e}");
    let e = SceneParams {
        probe_speed_m_per_s: 0.0,
        ..SceneParams::default()
    }
    .check()
    .unwrap_err()
    .to_string();
    assert!(e.contains("probe_speed_m_per_s"), "{e}");
}

#[test]
fn penetration_run_writes_consistent_outputs_and_resumes_bit_for_bit() {
    let r = 1e-4;
    let packing = lattice(r, 3);
    let params = small_params().check().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let full_dir = dir.path().join("full");
    let summary = run_penetration(&packing, &params, &full_dir, &NoProgress).unwrap();
    assert!(summary.completed && !summary.resumed);
    assert!(summary.reached_depth_m >= 1.0e-4);
    let log = read_force_log(&full_dir.join(files::FORCE_LOG)).unwrap();
    assert_eq!(log.len() as u64, summary.push_steps);
    // Force exactly zero while the tip is above the sample top (no sphere within reach).
    let above: Vec<_> = log.iter().filter(|r| r.depth_m < 0.0).collect();
    assert!(!above.is_empty());
    assert!(above.iter().all(|r| r.force_n == [0.0; 3]));
    let first = summary
        .first_contact_depth_m
        .expect("the probe touched the sample");
    assert!(
        first >= 0.0,
        "first contact at {first} m, before reaching the top"
    );
    // The binned CSV reads back as an SMP-like profile with the log's mean per bin.
    let prof = snowpen_post::Profile::from_csv(&full_dir.join(files::FORCE_BINNED)).unwrap();
    let bin0: Vec<f64> = log
        .iter()
        .filter(|r| r.depth_m >= 0.0 && r.depth_m * 1e3 < 0.002)
        .map(|r| r.force_n[2] as f64)
        .collect();
    assert_eq!(prof.distance_mm[0], 0.0);
    assert!((prof.force_n[0] - bin0.iter().sum::<f64>() / bin0.len() as f64).abs() < 1e-15);
    let stats = summary.force.unwrap();
    assert!(stats.peak_n > 0.0 && stats.mean_n > 0.0);
    // VTU snapshots parse back with the scene's spheres and bonds.
    let pvd = snowpen_post::vtk::read_pvd(&full_dir.join(files::PVD)).unwrap();
    assert_eq!(pvd.len(), 9); // 3 snapshots × (spheres, bonds, probe)
    let last_bonds = pvd.iter().rev().find(|e| e.part == 1).unwrap();
    let g =
        snowpen_post::vtk::UnstructuredGrid::read_vtu(&full_dir.join(&last_bonds.file)).unwrap();
    assert_eq!(g.cells.len(), summary.bonds);
    let broken = g
        .cell_array("state")
        .unwrap()
        .values
        .iter()
        .filter(|&&s| s == 1.0)
        .count();
    assert_eq!(broken, summary.broken_bonds);
    let bb = std::fs::read_to_string(full_dir.join(files::BROKEN_BONDS)).unwrap();
    assert_eq!(bb.lines().count(), 1 + summary.broken_bonds);
    for f in [
        "penetration_force.png",
        "penetration_slice.svg",
        "penetration_displacement.png",
        "penetration_broken_bonds.svg",
    ] {
        assert!(full_dir.join(f).exists(), "{f}");
    }

    // Interrupted after 200 push steps, then resumed: the same force log, bit for bit.
    let part_dir = dir.path().join("part");
    let stop = SceneParams {
        stop_after_steps: Some(200),
        ..small_params()
    }
    .check()
    .unwrap();
    let s1 = run_penetration(&packing, &stop, &part_dir, &NoProgress).unwrap();
    assert!(!s1.completed && s1.push_steps == 200);
    let s2 = run_penetration(&packing, &params, &part_dir, &NoProgress).unwrap();
    assert!(s2.completed && s2.resumed);
    assert_eq!(s2.push_steps, summary.push_steps);
    let log2 = read_force_log(&part_dir.join(files::FORCE_LOG)).unwrap();
    assert_eq!(log2, log);
    assert_eq!(s2.broken_bonds, summary.broken_bonds);
    assert!(!part_dir.join(files::CHECKPOINT_DIR).exists());
}
