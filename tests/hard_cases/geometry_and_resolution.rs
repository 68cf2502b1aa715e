//! Hard cases of geometry and resolution: tiny spheres, overlapping clumps, the apex on a
//! centre, grains larger than the probe and the rest.

use super::*;

/// R_min = 1 voxel with D = 0.5: one-voxel spheres present; the step shrinks with them and the
/// push stays stable.
#[test]
fn r_min_one_voxel_tiny_spheres_run_stably() {
    let tiny = synth_packing(snowpen_synth::Preset::Rg, 32, 300.0, 60.0, 0.5, 1.0);
    let coarse = synth_packing(snowpen_synth::Preset::Rg, 32, 300.0, 60.0, 0.5, 3.0);
    let rmin = tiny.spheres.iter().map(|s| s.radius_m).fold(1.0, f64::min);
    assert!(rmin < 1.5e-5, "smallest sphere {rmin} m");
    assert!(tiny.spheres.len() > coarse.spheres.len());
    let params = SceneParams {
        target_depth_m: Some(40e-6),
        ..quick_params()
    };
    let r = assemble_push(&tiny, &params, 50_000);
    let rc = assemble_push(&coarse, &params, 50_000);
    eprintln!(
        "R_min 1: {} spheres (min r {rmin:e} m), dt {:e} s; R_min 3: {} spheres, dt {:e} s",
        tiny.spheres.len(),
        r.state.time_step_s,
        coarse.spheres.len(),
        rc.state.time_step_s
    );
    assert_stable("R_min 1 voxel", &r, 0.05);
    assert_stable("R_min 3 voxels", &rc, 0.05);
    assert!(r.state.time_step_s < rc.state.time_step_s);
}

/// 27 unbonded single-sphere grains whose centres are 1.2 R apart (80 % overlaps at t = 0).
/// The DEM lets them repel with kn·u_n (documented Yade behaviour): the run must keep a closed
/// budget with the kinetic energy bounded by the initial elastic energy plus work, and relax
/// the overlaps; at SMP speed (watchdog limit 2 m/s) the watchdog must stop the explosion.
#[test]
fn heavily_overlapping_clumps_relax_or_are_stopped_with_a_diagnosis() {
    let r_s = 50e-6;
    let packing = lattice(r_s, 3, 0.6, false);
    let r = assemble_push(&packing, &quick_params(), 50_000);
    assert_stable("80 % overlaps", &r, 0.05);
    assert!(
        r.initial_mechanical_j > 1e-6,
        "initial elastic energy {}",
        r.initial_mechanical_j
    );
    let c = &r.state.contacts;
    let max_overlap = (0..c.len())
        .filter(|&k| c.state[k].flags & snowpen_dem::FLAG_ACTIVE != 0)
        .map(|k| c.output[k].overlap_m)
        .fold(0.0, f64::max);
    eprintln!(
        "80 % overlaps: final max overlap {:.3} R",
        max_overlap / r_s
    );
    // Confined by the side walls at the initial extents, the lattice can only expand upwards.
    assert!(max_overlap < 0.5 * r_s);
    // At the SMP speed the watchdog's speed limit is 100 × 0.02 m/s = 2 m/s.
    let slow = SceneParams {
        probe_speed_m_per_s: 0.02,
        ..quick_params()
    };
    let r = assemble_push(&packing, &slow, 1_000);
    eprintln!(
        "80 % overlaps at 0.02 m/s: {} steps, {:?}",
        r.steps,
        r.result.as_ref().err().map(|e| e.to_string())
    );
    match &r.result {
        Err(e @ DemError::BlowUp { .. }) => {
            let m = e.to_string();
            assert!(m.contains("watchdog limit"), "{m}");
            assert!(m.contains("elastic overlaps reach"), "{m}");
        }
        other => panic!("expected a watchdog stop, got {other:?}"),
    }
}

/// The probe axis passes exactly through a sphere centre (the apex meets the sphere at its top
/// and the sphere centre lies on the axis): the force follows the series-spring solution, with
/// no lateral force. Then the degenerate point: the tip placed exactly at the sphere centre.
#[test]
fn probe_apex_on_a_sphere_centre() {
    let (rad, e, v) = (1e-4, 1e7, 0.5);
    let params = SceneParams {
        side_walls: false,
        probe_radius_m: Some(5e-5),
        // 30 µm: > 30 steps in contact at the step the sphere's wall and probe contacts allow.
        target_depth_m: Some(30e-6),
        young_modulus_pa: e,
        probe_speed_m_per_s: v,
        ..quick_params()
    };
    let r = assemble_push(&single_sphere(rad), &params, 50_000);
    assert_stable("apex on the axis of a sphere", &r, 0.05);
    assert_series_spring_on_axis("apex on the axis of a sphere", &r, rad, e, v);

    // Tip exactly at the centre at t = 0: the closest-point query is degenerate (distance 0).
    let valid = SceneParams {
        target_depth_m: Some(1.5 * rad),
        ..params
    }
    .check()
    .unwrap();
    let mut scene = assemble(&single_sphere(rad), &valid).unwrap();
    scene.state.probe.as_mut().unwrap().tip_position_m[2] = rad;
    let r = push(scene, valid.dem(), 300);
    let f0 = r.probe_force_n[0];
    eprintln!(
        "tip at the centre: first F = {f0:?} N (E R² = {} N), {} steps, {:?}, max speed {:e} m/s",
        e * rad * rad,
        r.steps,
        r.result.as_ref().err().map(|e| e.to_string()),
        r.max_speed_m_s
    );
    assert!(
        (f0[2] - e * rad * rad).abs() < 1e-9 * e * rad * rad,
        "{f0:?}"
    );
    assert!(f0[0] == 0.0 && f0[1] == 0.0, "{f0:?}");
    if let Err(err) = &r.result {
        assert!(err.to_string().contains("Likely cause"), "{err}");
    }
}

/// A grain larger than the probe: a sphere of radius 300 µm under a 40 µm probe follows the
/// series-spring solution; and a synthetic RG sample with grains of mean radius 150 µm under
/// a 60 µm probe runs stably.
#[test]
fn grain_larger_than_the_probe() {
    let (rad, e, v) = (3e-4, 1e7, 0.2);
    let params = SceneParams {
        side_walls: false,
        probe_radius_m: Some(4e-5),
        // 30 µm: > 30 steps in contact at the step the sphere's wall and probe contacts allow.
        target_depth_m: Some(30e-6),
        young_modulus_pa: e,
        probe_speed_m_per_s: v,
        ..quick_params()
    };
    let r = assemble_push(&single_sphere(rad), &params, 50_000);
    assert_stable("300 µm grain, 40 µm probe", &r, 0.05);
    assert_series_spring_on_axis("300 µm grain, 40 µm probe", &r, rad, e, v);

    let big = synth_packing(snowpen_synth::Preset::Rg, 48, 300.0, 150.0, 0.75, 1.0);
    let valid = quick_params().check().unwrap();
    let scene = assemble(&big, &valid).unwrap();
    let probe_r = scene.probe_radius_m;
    let r_eq_max = big
        .clumps
        .iter()
        .map(|c| (c.mass_kg / ICE_DENSITY_KG_M3 * 3.0 / (4.0 * PI)).cbrt())
        .fold(0.0, f64::max);
    eprintln!(
        "big grains: {} clumps, largest equivalent radius {r_eq_max:e} m, probe radius {probe_r:e} m",
        big.clumps.len()
    );
    assert!(r_eq_max > probe_r);
    let r = push(scene, valid.dem(), 50_000);
    assert_stable("synthetic RG, 150 µm grains", &r, 0.05);
    assert!(r.probe_force_n.iter().any(|f| f[2] > 0.0));
}

/// Grains ejected from the surface: a loose grain launched upwards at 2 m/s from the top
/// follows the Cundall-damped ballistic flight (rising deceleration g(1 + λ)), and a very fast
/// probe (10 m/s) throws grains out with finite states and kinetic energy within the work.
#[test]
fn ejected_grains_stay_finite_and_bounded() {
    let r_s = 20e-6;
    let g = 1e5; // large gravity: the flight lasts a few hundred steps
    let params = SceneParams {
        gravity_m_per_s2: [0.0, 0.0, -g],
        ..quick_params()
    };
    let valid = params.check().unwrap();
    let mut scene = assemble(&lattice(r_s, 3, 1.0, true), &valid).unwrap();
    let z0 = scene.top_z_m + 2.0 * r_s;
    let v0 = 2.0;
    let loose = scene
        .state
        .add_clump(
            &snowpen_dem::ClumpSpec::sphere([r_s, r_s, z0], r_s, ICE_DENSITY_KG_M3)
                .with_velocity([0.0, 0.0, v0], [0.0; 3]),
        )
        .unwrap() as usize;
    let top = scene.top_z_m;
    let target = scene.target_depth_m;
    let mut state = scene.state;
    let mut solver = Solver::new(valid.dem());
    solver.prepare(&mut state).unwrap();
    let mut z_max = z0;
    let mut in_flight = true;
    let mut steps = 0;
    while top - state.probe.as_ref().unwrap().tip_position_m[2] < target {
        solver.step(&mut state).unwrap();
        all_finite(&state).unwrap();
        // The ballistic flight ends at the first contact (it lands on the bed, which may
        // throw it up again).
        in_flight &= state.clumps.force_n[loose].norm() == 0.0;
        if in_flight {
            z_max = z_max.max(state.clumps.position_m[loose][2]);
        }
        steps += 1;
    }
    let lambda = params.damping;
    let h = v0 * v0 / (2.0 * g * (1.0 + lambda));
    eprintln!(
        "loose grain: apex {:e} m above launch, analytic {h:e} m, {steps} steps",
        z_max - z0
    );
    assert!(!in_flight, "the grain landed before the end");
    assert!(((z_max - z0) - h).abs() < 0.02 * h);

    let fast = SceneParams {
        probe_speed_m_per_s: 10.0,
        probe_radius_m: Some(40e-6),
        target_depth_m: Some(120e-6),
        ..quick_params()
    };
    let r = assemble_push(&lattice(r_s, 5, 1.0, true), &fast, 50_000);
    assert_stable("probe at 10 m/s", &r, 0.05);
    let ejected = r
        .state
        .spheres
        .position_m
        .iter()
        .zip(&r.state.spheres.radius_m)
        .filter(|(p, rr)| p[2] - **rr > r.top_z_m)
        .count();
    eprintln!(
        "probe at 10 m/s: {ejected} grains above the initial top at the end, max speed {:e} m/s",
        r.max_speed_m_s
    );
}

/// Very low (100 kg/m³, DF) and very high (450 kg/m³, RG) density: both run stably; the dense
/// sample resists more.
#[test]
fn very_low_and_very_high_density() {
    let params = SceneParams {
        probe_radius_m: Some(100e-6),
        target_depth_m: Some(100e-6),
        ..quick_params()
    };
    let mut means = Vec::new();
    for (preset, rho) in [
        (snowpen_synth::Preset::Df, 100.0),
        (snowpen_synth::Preset::Rg, 450.0),
    ] {
        let p = synth_packing(preset, 40, rho, 60.0, 0.75, 1.0);
        let r = assemble_push(&p, &params, 50_000);
        let name = format!(
            "{} {rho} kg/m³ ({} spheres)",
            preset.name(),
            p.spheres.len()
        );
        assert_stable(&name, &r, 0.05);
        let mean = late_mean_force_n(&r);
        eprintln!("{name}: mean F_z over the second half {mean:e} N");
        means.push(mean);
    }
    assert!(means[1] > means[0], "{means:?}");
}

/// A sample without bonds: a touching unbonded lattice (no initial overlap) stays calm and
/// resists the probe by contact only; a synthetic packing with its bonds removed (neighbouring
/// grains' spheres overlap by up to a voxel) keeps its kinetic energy within the released
/// overlap energy plus work; with σ = 0 (bonds of zero strength start force-free) it stays calm.
#[test]
fn sample_without_bonds() {
    let calm = lattice(20e-6, 5, 1.0, false);
    let r = assemble_push(&calm, &quick_params(), 50_000);
    assert_stable("unbonded lattice", &r, 0.05);
    assert_eq!(r.state.contacts.bonded_count(), 0);
    assert!(r.state.bond_breaks.is_empty());
    assert!(r.probe_force_n.iter().any(|f| f[2] > 0.0));

    let mut stripped = rg32();
    stripped.bonds.clear();
    let r = assemble_push(&stripped, &quick_params(), 50_000);
    assert_stable("synthetic RG, bonds removed", &r, 0.05);
    eprintln!(
        "synthetic RG, bonds removed: initial elastic energy {:e} J, max speed {:e} m/s",
        r.initial_mechanical_j, r.max_speed_m_s
    );
    let zero = SceneParams {
        cohesion_pa: 0.0,
        ..quick_params()
    };
    let r = assemble_push(&rg32(), &zero, 50_000);
    assert_stable("synthetic RG, σ = 0", &r, 0.05);
    eprintln!("synthetic RG, σ = 0: max speed {:e} m/s", r.max_speed_m_s);
}
