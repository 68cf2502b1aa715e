//! Tests of the penetration scene (small DEM runs, well under a second each).

use super::checkpoint::Checkpointer;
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
    // A sphere lies straight under the axis: the surface under the probe is the top.
    assert!((s.surface_z_m - s.top_z_m).abs() < 1e-15);
    assert_eq!(probe.tip_position_m[2], s.surface_z_m + 5e-6);
    // Bad inputs are refused with a reason.
    let mut bad = p.clone();
    bad.spheres[3].clump = 999;
    let e = assemble(&bad, &params).unwrap_err().to_string();
    assert!(e.contains("clump 999"), "{e}");
    let e = SceneParams {
        periodic_cell_m: Some([1e-3, 1e-3]),
        ..SceneParams::default()
    }
    .check()
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("periodic_cell_m") && e.contains("lateral_periodic"),
        "{e}"
    );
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
    let prof = snowpen_smp::Profile::from_csv(&full_dir.join(files::FORCE_BINNED)).unwrap();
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
    let pvd = snowpen_viz::vtk::read_pvd(&full_dir.join(files::PVD)).unwrap();
    assert_eq!(pvd.len(), 9); // 3 snapshots × (spheres, bonds, probe)
    let last_bonds = pvd.iter().rev().find(|e| e.part == 1).unwrap();
    let g = snowpen_viz::vtk::UnstructuredGrid::read_vtu(&full_dir.join(&last_bonds.file)).unwrap();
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
        run: RunControl {
            stop_after_steps: Some(200),
            ..RunControl::default()
        },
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

#[test]
fn periodic_assembly_uses_the_sphere_extent_and_no_side_walls() {
    let r = 1e-4;
    let p = lattice(r, 3);
    let params = SceneParams {
        lateral_periodic: true,
        ..small_params()
    }
    .check()
    .unwrap();
    let s = assemble(&p, &params).unwrap();
    // Periods = sphere lateral extent 6 r, origin at the lower extent; bottom wall only.
    let cell = s.periodic.unwrap();
    assert_eq!(s.state.periodic, Some(cell));
    assert!(
        (cell.length_m[0] - 6.0 * r).abs() < 1e-18 && (cell.length_m[1] - 6.0 * r).abs() < 1e-18
    );
    assert_eq!(cell.origin_m, [0.0, 0.0]);
    assert_eq!(s.state.walls.len(), 1);
    assert_eq!(s.state.walls[0].normal, snowpen_dem::V3::new(0.0, 0.0, 1.0));
    // Bonds as in the packing (none across the seam), force-free.
    assert_eq!(s.state.contacts.bonded_count(), 54);
    // After the first broad phase the seam pairs are candidates: the faces x = 0 / x = 6r and
    // y = 0 / y = 6r touch through the seam, 9 pairs per direction, unbonded, at distance 2 r.
    let mut state = s.state.clone();
    let mut solver = Solver::new(params.dem());
    solver.prepare(&mut state).unwrap();
    let mut seam = 0;
    for k in 0..state.contacts.len() {
        let (i, j) = (
            state.contacts.body1[k] as usize,
            state.contacts.body2[k] as usize,
        );
        let d = state.spheres.position_m[j] - state.spheres.position_m[i];
        if d.x.abs() > 3.0 * r || d.y.abs() > 3.0 * r {
            seam += 1;
            assert_eq!(state.contacts.state[k].flags & snowpen_dem::FLAG_BONDED, 0);
            let img = cell.minimum_image(d);
            assert!((img.norm() - 2.0 * r).abs() < 1e-15, "{img}");
        }
    }
    assert_eq!(seam, 18);
    // An override of the periods, and one shorter than the extent refused.
    let wide = SceneParams {
        lateral_periodic: true,
        periodic_cell_m: Some([8.0 * r, 7.0 * r]),
        ..small_params()
    }
    .check()
    .unwrap();
    assert_eq!(
        assemble(&p, &wide).unwrap().periodic.unwrap().length_m,
        [8.0 * r, 7.0 * r]
    );
    let short = SceneParams {
        lateral_periodic: true,
        periodic_cell_m: Some([5.0 * r, 7.0 * r]),
        ..small_params()
    }
    .check()
    .unwrap();
    let e = assemble(&p, &short).unwrap_err().to_string();
    assert!(
        e.contains("periodic_cell_m") && e.contains("along x") && e.contains("extent"),
        "{e}"
    );
}

#[test]
fn periodic_penetration_is_thread_deterministic_and_loads_the_seam() {
    let r = 1e-4;
    let packing = lattice(r, 3);
    let params = SceneParams {
        lateral_periodic: true,
        ..small_params()
    }
    .check()
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let out = dir.path().join(format!("t{threads}"));
        let summary = pool
            .install(|| run_penetration(&packing, &params, &out, &NoProgress))
            .unwrap();
        let log = read_force_log(&out.join(files::FORCE_LOG)).unwrap();
        let disp = std::fs::read_to_string(out.join(files::DISPLACEMENT)).unwrap();
        (summary, log, disp)
    };
    let (s1, log1, d1) = run(1);
    let (s2, log2, d2) = run(2);
    assert!(s1.completed && s1.reached_depth_m >= 1.0e-4);
    assert!(s1.force.unwrap().peak_n > 0.0);
    assert_eq!(log1, log2);
    assert_eq!(d1, d2);
    assert_eq!(s1.broken_bonds, s2.broken_bonds);
    // Radial distances are minimum-image distances from the axis (≤ half the cell diagonal).
    let half_diag = 3.0 * r * std::f64::consts::SQRT_2;
    for line in d1.lines().skip(1) {
        let r_m: f64 = line.split(',').nth(2).unwrap().parse().unwrap();
        assert!(r_m <= half_diag * (1.0 + 1e-12), "{line}");
    }
    // The same push stepped by hand: contacts through the seam carry force (frictional,
    // unbonded), so the periodic images do confine the sample.
    let scene = assemble(&packing, &params).unwrap();
    let mut state = scene.state;
    let mut solver = Solver::new(params.dem());
    let mut loaded = 0;
    for _ in 0..s1.push_steps {
        solver.step(&mut state).unwrap();
        loaded = loaded.max(seam_contacts(&state).1);
    }
    assert!(loaded > 0, "no seam contact ever carried a force");
}

#[test]
fn near_axis_uses_the_minimum_image_and_keeps_displacements() {
    let r = 1e-4;
    let params = SceneParams {
        lateral_periodic: true,
        ..small_params()
    }
    .check()
    .unwrap();
    let scene = assemble(&lattice(r, 3), &params).unwrap();
    let l = 6.0 * r;
    // A grain that drifted one period and a bit beyond the axis along x (unwrapped position).
    let a = [
        scene.axis_xy_m[0] + 0.7 * l,
        scene.axis_xy_m[1] - 1.2 * l,
        5e-4,
    ];
    let b = [a[0] + 1e-6, a[1] - 2e-6, a[2] - 3e-6];
    let (ai, bi) = super::run::near_axis(&scene, &[a], &[b]);
    let dx = ai[0][0] - scene.axis_xy_m[0];
    let dy = ai[0][1] - scene.axis_xy_m[1];
    assert!(
        (dx + 0.3 * l).abs() < 1e-15 && (dy + 0.2 * l).abs() < 1e-15,
        "{dx} {dy}"
    );
    for k in 0..3 {
        assert!(((bi[0][k] - ai[0][k]) - (b[k] - a[k])).abs() < 1e-18);
    }
    let d = crate::analysis::radial_displacements(&ai, &bi, scene.axis_xy_m);
    assert!((d[0].r_m - (0.09f64 + 0.04).sqrt() * l).abs() < 1e-15);
}

#[test]
fn settling_resumes_bit_for_bit_after_an_interruption() {
    let r = 1e-4;
    let packing = lattice(r, 3);
    let settle = SceneParams {
        settle_time_s: 1.5e-4,
        ..small_params()
    };
    let params = settle.clone().check().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let full_dir = dir.path().join("full");
    let full = run_penetration(&packing, &params, &full_dir, &NoProgress).unwrap();
    assert!(
        full.completed && full.settle_steps > 150,
        "{}",
        full.settle_steps
    );
    // Interrupted in the middle of the settling, resumed: the same run, bit for bit.
    let part_dir = dir.path().join("part");
    let stop = SceneParams {
        run: RunControl {
            stop_after_steps: Some(120),
            ..RunControl::default()
        },
        ..settle.clone()
    }
    .check()
    .unwrap();
    let s1 = run_penetration(&packing, &stop, &part_dir, &NoProgress).unwrap();
    assert!(!s1.completed && s1.settle_steps == 120 && s1.push_steps == 0);
    assert!(part_dir
        .join(files::CHECKPOINT_DIR)
        .join("progress.json")
        .exists());
    let s2 = run_penetration(&packing, &params, &part_dir, &NoProgress).unwrap();
    assert!(s2.completed && s2.resumed);
    assert_eq!(
        (s2.settle_steps, s2.push_steps),
        (full.settle_steps, full.push_steps)
    );
    assert_eq!(
        s2.simulated_time_s.to_bits(),
        full.simulated_time_s.to_bits()
    );
    assert_eq!(s2.broken_bonds, full.broken_bonds);
    let log_full = read_force_log(&full_dir.join(files::FORCE_LOG)).unwrap();
    assert_eq!(
        read_force_log(&part_dir.join(files::FORCE_LOG)).unwrap(),
        log_full
    );
    for f in [
        files::DISPLACEMENT,
        files::BROKEN_BONDS,
        files::FORCE_BINNED,
    ] {
        assert_eq!(
            std::fs::read(full_dir.join(f)).unwrap(),
            std::fs::read(part_dir.join(f)).unwrap(),
            "{f}"
        );
    }
    assert!(full.first_contact_depth_m.is_some());
    // Interrupted exactly at the end of the settling (before the first push step).
    let edge_dir = dir.path().join("edge");
    let stop_edge = SceneParams {
        run: RunControl {
            stop_after_steps: Some(full.settle_steps),
            ..RunControl::default()
        },
        ..settle
    }
    .check()
    .unwrap();
    let e1 = run_penetration(&packing, &stop_edge, &edge_dir, &NoProgress).unwrap();
    assert!(!e1.completed && e1.settle_steps == full.settle_steps && e1.push_steps == 0);
    let e2 = run_penetration(&packing, &params, &edge_dir, &NoProgress).unwrap();
    assert!(e2.completed && e2.resumed);
    assert_eq!(
        read_force_log(&edge_dir.join(files::FORCE_LOG)).unwrap(),
        log_full
    );
}

/// Anchored layers: exactly the clumps reaching into a layer are kinematic, they do not move
/// during a push, and the rest of the lattice does.
#[test]
fn anchored_layers_hold_exactly_the_boundary_clumps_fixed() {
    let r = 1e-4;
    let packing = lattice(r, 3);
    // Bottom layer 0.5 r: the 9 grains of the lowest row (sphere bottoms at z = 0).
    let bottom = SceneParams {
        anchor_bottom_layer_m: 0.5 * r,
        ..small_params()
    }
    .check()
    .unwrap();
    let scene = assemble(&packing, &bottom).unwrap();
    let kin = &scene.state.clumps.kinematic;
    assert_eq!(kin.iter().filter(|&&k| k).count(), 9);
    for (k, &is_kin) in kin.iter().enumerate() {
        let z = packing.clumps[k].center_of_mass_m[2];
        assert_eq!(is_kin, z < 2.0 * r, "clump {k} at z = {z}");
    }
    // Bottom and sides: everything except the central column above the bottom row.
    let both = SceneParams {
        anchor_bottom_layer_m: 0.5 * r,
        anchor_side_layer_m: 0.5 * r,
        ..small_params()
    }
    .check()
    .unwrap();
    let scene = assemble(&packing, &both).unwrap();
    assert_eq!(
        scene.state.clumps.kinematic.iter().filter(|&&k| k).count(),
        25
    );
    // Side anchoring makes no sense in a periodic sample.
    let err = SceneParams {
        lateral_periodic: true,
        anchor_side_layer_m: 0.5 * r,
        ..small_params()
    }
    .check()
    .unwrap_err()
    .to_string();
    assert!(err.contains("anchor_side_layer_m"), "{err}");
    // A push: anchored grains stay exactly in place, the grain under the probe moves.
    let dir = tempfile::tempdir().unwrap();
    run_penetration(&packing, &bottom, dir.path(), &NoProgress).unwrap();
    let text = std::fs::read_to_string(dir.path().join(files::DISPLACEMENT)).unwrap();
    let mut moved_free = 0;
    for (k, line) in text.lines().skip(1).enumerate() {
        let f: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
        let (radial, vertical) = (f[4], f[5]);
        if packing.clumps[k].center_of_mass_m[2] < 2.0 * r {
            assert_eq!((radial, vertical), (0.0, 0.0), "anchored clump {k} moved");
        } else if radial != 0.0 || vertical != 0.0 {
            moved_free += 1;
        }
    }
    assert!(moved_free > 0, "the push moved no free grain");
}

/// The push driver under a plain in-memory observer sees exactly the records the file run logs
/// (same steps, same bits), and stops where an observer asks it to.
#[test]
fn push_observer_sees_the_logged_force_records_and_can_stop_the_run() {
    #[derive(Default)]
    struct Records(Vec<forcelog::ForceRecord>, Option<u64>);
    impl PushObserver for Records {
        fn pause(&mut self, steps_this_call: u64) -> Pause {
            match self.1 {
                Some(n) if steps_this_call >= n => Pause::Stop,
                _ => Pause::No,
            }
        }
        fn pushed(&mut self, _push: &Push, r: &forcelog::ForceRecord) -> Result<(), SceneError> {
            self.0.push(*r);
            Ok(())
        }
    }
    let packing = lattice(1e-4, 3);
    let params = small_params().check().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let summary = run_penetration(&packing, &params, dir.path(), &NoProgress).unwrap();
    let logged = read_force_log(&dir.path().join(files::FORCE_LOG)).unwrap();

    let mut push = Push::new(assemble(&packing, &params).unwrap(), &params).unwrap();
    let mut seen = Records::default();
    assert!(push.run(&mut seen).unwrap());
    assert_eq!(seen.0, logged);
    assert_eq!(push.progress.push_steps, summary.push_steps);
    assert_eq!(
        push.progress.first_contact_depth_m,
        summary.first_contact_depth_m
    );

    let mut push = Push::new(assemble(&packing, &params).unwrap(), &params).unwrap();
    let mut stopped = Records(Vec::new(), Some(7));
    assert!(!push.run(&mut stopped).unwrap());
    assert_eq!(push.progress.push_steps, 7);
    assert_eq!(stopped.0[..], logged[..7]);
}

/// One default per parameter: the scene's defaults give exactly the DEM's defaults; the DEM
/// knobs reach the DEM; the key leaves out the run control, and only that.
#[test]
fn dem_params_defaults_knobs_and_key() {
    let d = SceneParams::default();
    assert_eq!(d.dem_params(), DemParams::default());
    let knobs = SceneParams {
        verlet_skin_fraction: Some(0.35),
        moment_law: Some(true),
        sleep_steps: Some(7),
        sleep_speed_m_per_s: Some(1e-4),
        active_zone_radius_m: Some(2e-3),
        ..SceneParams::default()
    };
    let dem = knobs.dem_params();
    assert_eq!(dem.verlet_skin_fraction, 0.35);
    assert!(dem.moment_law);
    assert_eq!(dem.sleep_steps, 7);
    assert_eq!(dem.sleep_speed_m_s, Some(1e-4));
    assert_eq!(dem.active_zone_radius_m, Some(2e-3));
    assert_ne!(knobs.key_value(), d.key_value());

    let key = d.key_value();
    let keys = key.as_object().unwrap();
    assert!(keys.contains_key("young_modulus_pa") && keys.contains_key("snapshot_count"));
    for k in [
        "checkpoint_interval_s",
        "stop_after_steps",
        "checkpoint_interval_steps",
        "max_estimated_wall_time_h",
    ] {
        assert!(!keys.contains_key(k), "{k} is run control, not in the key");
    }
    // Unset knobs stay out of the key (cached entries from before they existed stay valid).
    assert!(!keys.contains_key("moment_law") && !keys.contains_key("verlet_skin_fraction"));
    let run_only = SceneParams {
        run: RunControl {
            checkpoint_interval_s: 1.0,
            stop_after_steps: Some(3),
            checkpoint_interval_steps: 7,
            max_estimated_wall_time_h: 2.0,
        },
        ..SceneParams::default()
    };
    assert_eq!(run_only.key_value(), key);
    // Every field but the run control is in the key: as many keys as serialised fields.
    let all = serde_json::to_value(&d).unwrap();
    assert_eq!(keys.len() + 4, all.as_object().unwrap().len());
}

/// The cost guard (issue #17 item 6): the estimate arrives before the first step with the
/// exact number of steps the run then takes (settling + push), its measured cost follows
/// after some steps, and a run whose estimate exceeds the limit is refused with a message
/// naming the option, before any output is written.
#[test]
fn cost_estimate_counts_the_steps_before_the_run_and_refuses_above_the_limit() {
    #[derive(Default)]
    struct Estimates(Vec<(u64, CostEstimate)>);
    impl PushObserver for Estimates {
        fn estimate(&mut self, push: &Push, e: &CostEstimate) -> Result<(), SceneError> {
            self.0.push((push.steps_done(), e.clone()));
            Ok(())
        }
    }
    let packing = lattice(1e-4, 3);
    let settle = SceneParams {
        settle_time_s: 5e-5,
        ..small_params()
    };
    let params = settle.clone().check().unwrap();
    let mut push = Push::new(assemble(&packing, &params).unwrap(), &params).unwrap();
    let mut seen = Estimates::default();
    assert!(push.run(&mut seen).unwrap());
    let done = push.progress.settle_steps + push.progress.push_steps;
    assert!(push.progress.settle_steps > 10 && push.progress.push_steps > 10);
    assert_eq!(seen.0.len(), 2, "one estimate before, one measured");
    let (at, before) = &seen.0[0];
    assert_eq!(*at, 0, "the first estimate comes before the first step");
    assert_eq!(before.steps, done, "estimated vs exact step count");
    assert_eq!((before.steps_left, before.spheres), (done, 27));
    assert_eq!(before.sphere_steps_left, (done * 27) as f64);
    assert!(before.ns_per_sphere_step.is_none() && before.estimated_wall_time_s.is_none());
    let (at, measured) = &seen.0[1];
    assert!(*at >= crate::cost::CALIBRATION_MIN_STEPS && *at <= done);
    assert_eq!(measured.calibration_steps, *at);
    assert!(measured.ns_per_sphere_step.unwrap() > 0.0);
    assert_eq!(measured.steps, done);

    // The same through `run_penetration`: the summary carries the estimate.
    let dir = tempfile::tempdir().unwrap();
    let s = run_penetration(&packing, &params, &dir.path().join("ok"), &NoProgress).unwrap();
    let e = s.cost_estimate.expect("summary has the estimate");
    assert_eq!(e.steps, s.settle_steps + s.push_steps);

    // A limit below any possible estimate: refused, the option named, no outputs written.
    let tiny = SceneParams {
        run: RunControl {
            max_estimated_wall_time_h: 1e-12,
            ..RunControl::default()
        },
        ..settle
    }
    .check()
    .unwrap();
    let out = dir.path().join("refused");
    let err = run_penetration(&packing, &tiny, &out, &NoProgress).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, SceneError::CostLimit(_)), "{msg}");
    assert!(
        msg.contains("max_estimated_wall_time_h") && msg.contains("estimated wall time"),
        "{msg}"
    );
    assert!(!out.join(files::SUMMARY).exists());
    assert!(!out.join(files::FORCE_BINNED).exists());
    // A limit of 0 or NaN is refused by the check.
    for bad in [0.0, f64::NAN, -1.0] {
        let p = SceneParams {
            run: RunControl {
                max_estimated_wall_time_h: bad,
                ..RunControl::default()
            },
            ..SceneParams::default()
        };
        let e = p.check().unwrap_err().to_string();
        assert!(e.contains("max_estimated_wall_time_h"), "{e}");
    }
}

/// `checkpoint_interval_steps` puts the checkpoints at known steps: before steps 10, 20, 30 of
/// the call, and the stop at 35 takes its own.
#[test]
fn checkpoint_interval_steps_checkpoints_at_multiples_of_the_interval() {
    struct Count(Checkpointer, Vec<u64>);
    impl PushObserver for Count {
        fn pause(&mut self, steps_this_call: u64) -> Pause {
            self.0.due(steps_this_call)
        }
        fn checkpoint(&mut self, push: &Push) -> Result<(), SceneError> {
            self.1.push(push.steps_done());
            Ok(())
        }
    }
    let packing = lattice(1e-4, 3);
    let params = small_params().check().unwrap();
    let mut push = Push::new(assemble(&packing, &params).unwrap(), &params).unwrap();
    let mut c = Count(
        Checkpointer {
            dir: std::path::PathBuf::new(),
            key: String::new(),
            interval_s: 0.0,
            interval_steps: 10,
            stop_after_steps: Some(35),
            last: std::time::Instant::now(),
        },
        Vec::new(),
    );
    assert!(!push.run(&mut c).unwrap());
    assert_eq!(c.1, [10, 20, 30, 35]);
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

#[test]
fn the_push_starts_at_the_snow_under_the_probe_not_at_the_sample_top() {
    let r = 1e-4;
    let packing = lattice_with_a_corner_tower(r);
    let params = small_params().check().unwrap();
    let scene = assemble(&packing, &params).unwrap();
    // The tower (corner, 2√2 R from the axis) is outside the footprint (1.2 R + R).
    assert!((scene.top_z_m - 8.0 * r).abs() < 1e-15);
    // Under the axis: the middle top sphere, touched first by the (nearly sharp) apex at its
    // top; its neighbours 2R away would meet the cone face only with the tip at
    // 5R − (2R·cos30° − R)/sin30° ≈ 3.5R.
    assert!(
        (scene.surface_z_m - 6.0 * r).abs() < 1e-15,
        "{}",
        scene.surface_z_m
    );
    let tip = scene.state.probe.as_ref().unwrap().tip_position_m[2];
    assert_eq!(tip, scene.surface_z_m + 5e-6);

    let dir = tempfile::tempdir().unwrap();
    let summary = run_penetration(&packing, &params, dir.path(), &NoProgress).unwrap();
    assert_eq!(summary.sample_top_z_m, scene.top_z_m);
    assert_eq!(summary.surface_z_m, scene.surface_z_m);
    // The first force comes within one step's travel of depth 0, not 2R (the old rule's start
    // above the tower) later.
    let step_travel = 0.5 * summary.time_step_s;
    let first = summary
        .first_contact_depth_m
        .expect("the probe touched the sample");
    assert!(
        (0.0..=step_travel + 1e-15).contains(&first),
        "first contact at {first} m, one step moves the tip {step_travel} m"
    );
    // The push ends at the target depth below the surface, so the curve's distance 0 is the
    // snow surface at the probe.
    assert!(
        summary.reached_depth_m >= 1.0e-4 && summary.reached_depth_m < 1.0e-4 + step_travel + 1e-15
    );
    // The time step's limit names a clump of the packing with its mass.
    let limit = summary.time_step_limit.expect("a limiting clump");
    assert!(packing
        .clumps
        .iter()
        .any(|c| c.id == limit.clump_id && c.mass_kg == limit.mass_kg));
    assert!((limit.ice_equivalent_radius_m - r).abs() < 1e-12 * r);
    assert_eq!(limit.sphere_radius_range_m, [r, r]);
}

#[test]
fn a_probe_beside_the_sample_is_refused_with_the_footprint() {
    let r = 1e-4;
    let mut packing = lattice(r, 1);
    // Two grains far apart: the axis (the lateral centre) falls between them.
    packing.spheres[0].center_m = [r, r, r];
    let mut far = packing.spheres[0];
    far.center_m = [41.0 * r, r, r];
    far.clump = 2;
    packing.spheres.push(far);
    let mut c = packing.clumps[0].clone();
    c.id = 2;
    c.center_of_mass_m = [41.0 * r, r, r];
    packing.clumps.push(c);
    packing.bonds.clear();
    let params = SceneParams {
        probe_radius_m: Some(2.0 * r),
        ..small_params()
    }
    .check()
    .unwrap();
    let e = assemble(&packing, &params).unwrap_err().to_string();
    assert!(e.contains("footprint") && e.contains("never touch"), "{e}");
}
