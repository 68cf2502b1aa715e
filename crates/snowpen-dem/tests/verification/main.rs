//! Verification cases of science.md §8 with analytic targets (R = 1 mm ice spheres,
//! E = 1 GPa → kn = E·R = 1e6 N/m for equal spheres).

use snowpen_dem::{
    BondSpec, BreakMode, ClumpSpec, DemError, DemParams, Solver, State, Wall, FLAG_ACTIVE, V3,
};
use std::f64::consts::PI;

#[path = "../common/mod.rs"]
mod common;
mod probe_first_touch;
mod reachable_time_step;
mod rotated_rod_time_step;
mod whole_system_time_step;
use common::{mass, E, R, RHO};

/// The shared parameters with this file's friction.
fn params(damping: f64) -> DemParams {
    common::params(damping, 0.0)
}

/// Two equal free spheres approaching head-on; returns (contact duration, max overlap,
/// restitution, final momentum).
fn collide(lambda: f64, dt_fraction: f64) -> (f64, f64, f64, f64) {
    let mut st = State::new();
    let v = 0.1;
    let gap = 0.01 * R;
    st.add_clump(
        &ClumpSpec::sphere([0.0, 0.0, 0.0], R, RHO).with_velocity([v, 0.0, 0.0], [0.0; 3]),
    )
    .unwrap();
    st.add_clump(
        &ClumpSpec::sphere([2.0 * R + gap, 0.0, 0.0], R, RHO)
            .with_velocity([-v, 0.0, 0.0], [0.0; 3]),
    )
    .unwrap();
    let m_star = mass() / 2.0;
    let kn = E * R;
    let tc = PI * (m_star / kn).sqrt();
    let p = DemParams {
        time_step_s: Some(tc * dt_fraction),
        ..params(lambda)
    }
    .check()
    .unwrap();
    let mut solver = Solver::new(&p);
    let mut steps_in_contact = 0u64;
    let mut max_overlap: f64 = 0.0;
    let mut touched = false;
    for _ in 0..200_000 {
        solver.step(&mut st).unwrap();
        let active = st.contacts.len() == 1 && st.contacts.state[0].flags & FLAG_ACTIVE != 0;
        let f = st
            .contacts
            .output
            .first()
            .map(|o| o.force_n[0])
            .unwrap_or(0.0);
        if active && f != 0.0 {
            steps_in_contact += 1;
            touched = true;
            max_overlap = max_overlap.max(st.contacts.output[0].overlap_m);
        } else if touched {
            break;
        }
    }
    let dt = st.time_step_s;
    let v1 = st.clumps.velocity_m_s[0].x;
    let v2 = st.clumps.velocity_m_s[1].x;
    let e = (v2 - v1) / (2.0 * v);
    let momentum = mass() * (v1 + v2);
    (steps_in_contact as f64 * dt, max_overlap, e, momentum)
}

#[test]
fn case1_linear_collision_duration_overlap_restitution() {
    let (tc, dmax, e, p) = collide(0.0, 1.0 / 1000.0);
    let m_star = mass() / 2.0;
    let kn = E * R;
    let tc_exact = PI * (m_star / kn).sqrt();
    assert!((tc_exact - 4.354e-6).abs() < 1e-9);
    let dmax_exact = 0.2 * (m_star / kn).sqrt();
    eprintln!("case1: t_c {tc:e} (exact {tc_exact:e}), δmax {dmax:e} (exact {dmax_exact:e}), e {e}, momentum {p:e}");
    assert!(
        (tc - tc_exact).abs() / tc_exact < 2e-3,
        "t_c {tc} vs {tc_exact}"
    );
    assert!(
        (dmax - dmax_exact).abs() / dmax_exact < 2e-3,
        "{dmax} vs {dmax_exact}"
    );
    assert!((e - 1.0).abs() < 2e-3, "restitution {e}");
    assert!(p.abs() < 1e-12 * mass(), "momentum {p}");
}

#[test]
fn case2_restitution_with_cundall_damping() {
    let lambda = 0.2;
    let (tc, _, e, p) = collide(lambda, 1.0 / 1000.0);
    let e_exact = ((1.0 - lambda) / (1.0 + lambda)).sqrt();
    let m_star = mass() / 2.0;
    let kn = E * R;
    let tc_exact = 0.5
        * PI
        * ((m_star / (kn * (1.0 + lambda))).sqrt() + (m_star / (kn * (1.0 - lambda))).sqrt());
    eprintln!("case2: e {e} (exact {e_exact}), t_c {tc:e} (exact {tc_exact:e})");
    assert!((e - e_exact).abs() < 5e-3, "e {e} vs {e_exact}");
    assert!(
        (tc - tc_exact).abs() / tc_exact < 5e-3,
        "t_c {tc} vs {tc_exact}"
    );
    assert!(p.abs() < 1e-12 * mass());
}

/// Leap-frog limit 2/ω of two free bonded equal spheres: the larger of the axial mode
/// ω² = 2kn/m and the sliding–rolling mode ω² = 2ks(1/m + R²/I).
fn bonded_pair_limit() -> f64 {
    let (m, kn) = (mass(), E * R);
    let ks = params(0.0).stiffness_ratio * kn;
    let w2 = 2.0 * (kn / m).max(ks * (1.0 / m + R * R / (0.4 * m * R * R)));
    2.0 / w2.sqrt()
}

/// Two free bonded spheres oscillating along their axis and sliding across it, spinning so
/// that the pair has no angular momentum (2Rmv + 2Iω = 0, I = 0.4mR²: ω = −2.5v/R).
fn bonded_pair(dt_over_critical: f64, allow: bool) -> Result<(State, Solver, f64), DemError> {
    let mut st = State::new();
    let v = 0.01;
    let spin = [0.0, 0.0, -2.5 * v / R];
    st.add_clump(&ClumpSpec::sphere([0.0, 0.0, 0.0], R, RHO).with_velocity([-v, -v, 0.0], spin))?;
    st.add_clump(&ClumpSpec::sphere([2.0 * R, 0.0, 0.0], R, RHO).with_velocity([v, v, 0.0], spin))?;
    st.add_bonds(&[BondSpec {
        sphere_a: 0,
        sphere_b: 1,
        normal_strength_n: 1e9,
        shear_strength_n: 1e9,
    }])?;
    let crit = bonded_pair_limit();
    let p = DemParams {
        time_step_s: Some(dt_over_critical * crit),
        allow_unstable_time_step: allow,
        ..params(0.0)
    }
    .check()?;
    let mut s = Solver::new(&p);
    s.prepare(&mut st)?;
    Ok((st, s, crit))
}

#[test]
fn case4_stability_limit_below_and_above() {
    // The estimate is the analytic limit of the two free masses, from below.
    let (mut st, mut s, crit) = bonded_pair(0.99, false).unwrap();
    let est = s.critical_time_step(&st);
    assert!(
        est.critical_s <= crit && est.critical_s > (1.0 - 1e-6) * crit,
        "{} vs {crit}",
        est.critical_s
    );
    // P-wave step R√(ρ/E) vs the axial √2·√(m/(E R)) for a lone sphere: ratio √(8π/3).
    let axial = 2f64.sqrt() * (mass() / (E * R)).sqrt();
    let ratio = axial / est.p_wave_s;
    assert!(
        (ratio - (8.0 * PI / 3.0).sqrt()).abs() < 1e-9,
        "ratio {ratio}"
    );
    // 0.99: bounded oscillation.
    let mut first = 0.0f64;
    let mut last = 0.0f64;
    eprintln!("case4: critical {:e} (exact {crit:e})", est.critical_s);
    for k in 0..20_000 {
        s.step(&mut st).unwrap();
        let d = st.clumps.position_m[1] - st.clumps.position_m[0];
        let x = (d - nalgebra::Vector3::new(2.0 * R, 0.0, 0.0)).norm();
        if k < 10_000 {
            first = first.max(x);
        } else {
            last = last.max(x);
        }
    }
    assert!(
        last <= 1.01 * first && first > 0.0,
        "amplitude {first} → {last}"
    );
    // 1.01: refused by default …
    match bonded_pair(1.01, false) {
        Err(DemError::TimeStepAboveStabilityLimit {
            dt_s, critical_s, ..
        }) => {
            assert!(dt_s > critical_s)
        }
        other => panic!("expected refusal, got {other:?}"),
    }
    // … and, when forced, the amplitude grows exponentially until the watchdog stops it.
    let (mut st, mut s, _) = bonded_pair(1.01, true).unwrap();
    let mut err = None;
    for _ in 0..5_000 {
        if let Err(e) = s.step(&mut st) {
            err = Some(e);
            break;
        }
    }
    match err {
        Some(DemError::BlowUp {
            diagnosis, step, ..
        }) => {
            eprintln!("case4: 1.01 × critical stopped at step {step}: {diagnosis}");
            assert!(step < 2_000);
            assert!(diagnosis.contains("time step"), "{diagnosis}");
        }
        other => panic!("expected watchdog stop, got {other:?}"),
    }
}

#[test]
fn case5_energy_conservation_1e5_steps() {
    // Bonded 2×2×2 cube of spheres, normal springs only (ks = 0), no damping, random velocities.
    let mut st = State::new();
    let vs = [
        [0.01, -0.02, 0.005],
        [-0.015, 0.01, 0.02],
        [0.0, 0.012, -0.01],
        [0.02, 0.0, 0.003],
        [-0.01, -0.01, 0.0],
        [0.004, 0.02, -0.02],
        [-0.02, 0.003, 0.01],
        [0.011, -0.007, -0.004],
    ];
    let mut n = 0;
    for k in 0..2 {
        for j in 0..2 {
            for i in 0..2 {
                let c = [2.0 * R * i as f64, 2.0 * R * j as f64, 2.0 * R * k as f64];
                st.add_clump(&ClumpSpec::sphere(c, R, RHO).with_velocity(vs[n], [0.0; 3]))
                    .unwrap();
                n += 1;
            }
        }
    }
    let mut bonds = Vec::new();
    for a in 0..8u32 {
        for b in a + 1..8u32 {
            if (a ^ b).count_ones() == 1 {
                bonds.push(BondSpec {
                    sphere_a: a,
                    sphere_b: b,
                    normal_strength_n: 1e9,
                    shear_strength_n: 1e9,
                });
            }
        }
    }
    st.add_bonds(&bonds).unwrap();
    // A fixed step of 0.05 × the bound at the start: the automatic step would be lowered as the
    // vibrating cube's bond angles reach new extremes (by 2 % at a time), and each change of the
    // step moves the leap-frog's conserved (shadow) energy by O((ω Δt)² ΔΔt/Δt), which is the
    // integrator working as it should but not what this case measures.
    let auto = DemParams {
        stiffness_ratio: 0.0,
        ..params(0.0)
    };
    let mut probe = st.clone();
    let mut s = Solver::new(&auto.check().unwrap());
    s.prepare(&mut probe).unwrap();
    let dt = 0.05 * s.critical_time_step(&probe).critical_s;
    let p = DemParams {
        time_step_s: Some(dt),
        ..auto
    }
    .check()
    .unwrap();
    let mut s = Solver::new(&p);
    let n_steps = 100_000;
    let mut e = Vec::with_capacity(n_steps);
    for _ in 0..n_steps {
        s.step(&mut st).unwrap();
        e.push(st.energy.kinetic_j + st.energy.elastic_j);
    }
    let e0 = e[0];
    let max_dev = e.iter().map(|x| (x - e0).abs()).fold(0.0, f64::max) / e0;
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let drift = (mean(&e[n_steps - 10_000..]) - mean(&e[..10_000])).abs() / e0;
    // Leap-frog: bounded O((ω dt)²) oscillation of the on-step energy, no drift.
    eprintln!("case5: max |ΔE|/E {max_dev:e}, drift {drift:e} over {n_steps} steps");
    assert!(max_dev < 1e-2, "max deviation {max_dev}");
    assert!(drift < 1e-4, "drift {drift}");
    assert!(st.contacts.bonded_count() == 12);
}

/// Two kinematic spheres; `setup` moves sphere 1 before the run.
fn kinematic_pair(v1: [f64; 3], initial_overlap: f64) -> State {
    let mut st = State::new();
    st.add_clump(&ClumpSpec::sphere([0.0, 0.0, 0.0], R, RHO).kinematic())
        .unwrap();
    st.add_clump(
        &ClumpSpec::sphere([2.0 * R - initial_overlap, 0.0, 0.0], R, RHO)
            .with_velocity(v1, [0.0; 3])
            .kinematic(),
    )
    .unwrap();
    st
}

#[test]
fn case6_bond_tension_rupture_at_strength() {
    let v = 1e-3; // m/s, pulling sphere 1 away along +x
    let mut st = kinematic_pair([v, 0.0, 0.0], 1e-7);
    let a_n = 0.05; // N (σA/N)
    st.add_bonds(&[BondSpec {
        sphere_a: 0,
        sphere_b: 1,
        normal_strength_n: a_n,
        shear_strength_n: a_n,
    }])
    .unwrap();
    let p = DemParams {
        time_step_s: Some(1e-7),
        ..params(0.0)
    }
    .check()
    .unwrap();
    let mut s = Solver::new(&p);
    let kn = E * R;
    let dt = 1e-7;
    let mut broke_at = None;
    for k in 0..1_000_000u64 {
        s.step(&mut st).unwrap();
        let f = st.clumps.force_n[0].x; // pull on sphere 0 towards sphere 1 (+x)
        if st.bond_breaks.is_empty() {
            let ext = v * dt * k as f64;
            assert!(
                (f - kn * ext).abs() <= 1e-9 * a_n + 1e-6 * kn * ext,
                "step {k}: {f} vs {}",
                kn * ext
            );
        } else {
            broke_at = Some(k);
            assert_eq!(f, 0.0);
            break;
        }
    }
    let k = broke_at.expect("bond never broke");
    let ext_at_break = v * dt * k as f64;
    eprintln!(
        "case6: rupture extension {ext_at_break:e} (exact {:e}), step {:e}",
        a_n / kn,
        v * dt
    );
    assert!(
        (ext_at_break - a_n / kn).abs() <= 1.01 * v * dt,
        "{ext_at_break} vs {}",
        a_n / kn
    );
    let b = st.bond_breaks[0];
    assert_eq!(b.mode, BreakMode::Tension);
    assert!((-b.normal_force_n - a_n).abs() <= kn * v * dt * 1.01);
    // Never heals: keep pulling, then push back into contact: only friction-free compression.
    s.run(&mut st, 10).unwrap();
    assert_eq!(st.contacts.bonded_count(), 0);
}

#[test]
fn case7_bond_shear_rupture_then_coulomb_sliding() {
    let v = 1e-3; // tangential (y) speed of sphere 1
    let delta = 1e-7; // compressive overlap → Fn = kn δ
    let mut st = kinematic_pair([0.0, v, 0.0], 0.0);
    let a_s = 0.02;
    st.add_bonds(&[BondSpec {
        sphere_a: 0,
        sphere_b: 1,
        normal_strength_n: 1.0,
        shear_strength_n: a_s,
    }])
    .unwrap();
    // Push sphere 1 into sphere 0 by δ after bonding (bond reference at zero overlap).
    st.clumps.position_m[1].x -= delta;
    st.spheres.position_m[1].x -= delta;
    let mu = 0.3;
    let p = DemParams {
        time_step_s: Some(1e-7),
        friction_coefficient: mu,
        ..params(0.0)
    }
    .check()
    .unwrap();
    let mut s = Solver::new(&p);
    let kn = E * R;
    let ks = 0.3 * kn;
    let fnorm = kn * delta;
    let mut peak: f64 = 0.0;
    let mut after = Vec::new();
    for _ in 0..40_000 {
        s.step(&mut st).unwrap();
        let f = V3::from(st.contacts.output[0].force_n);
        let n = V3::from(st.contacts.state[0].normal);
        let fs = V3::from(st.contacts.state[0].shear_force_n).norm();
        if st.bond_breaks.is_empty() {
            peak = peak.max(fs);
        } else {
            after.push((f.dot(&n), fs));
        }
    }
    let b = st.bond_breaks.first().expect("no shear break");
    assert_eq!(b.mode, BreakMode::Shear);
    let limit = a_s + fnorm * mu;
    eprintln!(
        "case7: peak shear {peak:e} (exact {limit:e}); sliding |Fs|/(μFn) last {:e}",
        after.last().map(|(f, s)| s / (mu * f.abs())).unwrap_or(0.0)
    );
    assert!(
        (peak - limit).abs() <= ks * v * 1e-7 * 1.01 + 1e-3 * limit,
        "peak {peak} vs {limit}"
    );
    assert!(after.len() > 1000);
    for (fx, fs) in &after[1..] {
        // Coulomb: |Fs| = μ Fn at every step (Fn decreases slowly as the tangential drift
        // opens the contact: y²/(4R) ≈ 4 % of δ at the end).
        let fn_now = fx.abs();
        assert!(
            (fs - mu * fn_now).abs() <= 1e-9 * fn_now,
            "{fs} vs {}",
            mu * fn_now
        );
        assert!((fn_now - fnorm).abs() < 0.06 * fnorm);
    }
}

/// A flat 2×2 clump resting on a wall under gravity tilted by θ about y.
fn block_on_incline(theta: f64, mu: f64, damping: f64, steps: usize) -> (State, Vec<f64>) {
    let g = 9.81;
    let r = R;
    let ms = mass();
    let m = 4.0 * ms;
    let i0 = 0.4 * ms * r * r;
    let inertia = [
        4.0 * i0 + 4.0 * ms * r * r,
        4.0 * i0 + 4.0 * ms * r * r,
        4.0 * i0 + 8.0 * ms * r * r,
    ];
    let kn = E * r;
    let z = r - m * g * theta.cos() / (4.0 * kn);
    let sph = vec![
        ([-r, -r, z], r),
        ([r, -r, z], r),
        ([-r, r, z], r),
        ([r, r, z], r),
    ];
    let mut st = State::new();
    st.add_clump(&ClumpSpec::new(m, [0.0, 0.0, z], inertia, sph))
        .unwrap();
    st.add_wall(Wall::fixed([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]))
        .unwrap();
    let p = DemParams {
        gravity_m_per_s2: [g * theta.sin(), 0.0, -g * theta.cos()],
        wall_friction_coefficient: mu,
        damping,
        time_step_safety: 0.3,
        ..params(damping)
    }
    .check()
    .unwrap();
    let mut s = Solver::new(&p);
    let mut vx = Vec::new();
    for _ in 0..steps {
        s.step(&mut st).unwrap();
        vx.push(st.clumps.velocity_m_s[0].x);
    }
    (st, vx)
}

#[test]
fn case8_block_on_incline_static_and_sliding() {
    let mu = 0.3;
    // Static: tan θ = 0.2 < μ.
    let theta = 0.2f64.atan();
    let (st, _) = block_on_incline(theta, mu, 0.2, 20_000);
    let dx = st.clumps.position_m[0].x;
    let ks = 0.3 * E * R;
    let elastic = mass() * 4.0 * 9.81 * theta.sin() / (4.0 * ks);
    eprintln!("case8: static drift {dx:e} m (elastic deflection {elastic:e})");
    assert!(
        dx.abs() < 3.0 * elastic,
        "static block moved {dx} (elastic {elastic})"
    );
    assert!(st.clumps.velocity_m_s[0].norm() < 1e-4);
    // Sliding: tan θ = 0.5 > μ → a = g (sin θ − μ cos θ).
    let theta = 0.5f64.atan();
    let (st, vx) = block_on_incline(theta, mu, 0.0, 20_000);
    let dt = st.time_step_s;
    let a = (vx[19_999] - vx[9_999]) / (10_000.0 * dt);
    let a_exact = 9.81 * (theta.sin() - mu * theta.cos());
    eprintln!("case8: sliding a {a} (exact {a_exact})");
    assert!((a - a_exact).abs() / a_exact < 1e-2, "a {a} vs {a_exact}");
}

fn sphere_on_incline(theta: f64, mu: f64, steps: usize) -> (f64, f64) {
    let g = 9.81;
    let kn = E * R;
    let z = R - mass() * g * theta.cos() / kn;
    let mut st = State::new();
    st.add_clump(&ClumpSpec::sphere([0.0, 0.0, z], R, RHO))
        .unwrap();
    st.add_wall(Wall::fixed([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]))
        .unwrap();
    let p = DemParams {
        gravity_m_per_s2: [g * theta.sin(), 0.0, -g * theta.cos()],
        wall_friction_coefficient: mu,
        time_step_safety: 0.3,
        ..params(0.0)
    }
    .check()
    .unwrap();
    let mut s = Solver::new(&p);
    let mut v = Vec::new();
    let mut w = Vec::new();
    for _ in 0..steps {
        s.step(&mut st).unwrap();
        v.push(st.clumps.velocity_m_s[0].x);
        w.push(st.clumps.angular_velocity_rad_s[0].y);
    }
    let dt = st.time_step_s;
    let h = steps / 2;
    (
        (v[steps - 1] - v[h - 1]) / ((steps - h) as f64 * dt),
        (w[steps - 1] - w[h - 1]) / ((steps - h) as f64 * dt),
    )
}

#[test]
fn case9_rolling_sphere_on_incline() {
    let g = 9.81;
    // Rolling without slip: tan θ = 0.3 ≤ 3.5 μ (μ = 0.5): a = 5/7 g sin θ.
    let theta = 0.3f64.atan();
    let (a, alpha) = sphere_on_incline(theta, 0.5, 20_000);
    let a_exact = 5.0 / 7.0 * g * theta.sin();
    eprintln!("case9: rolling a {a} (exact {a_exact}), αR {}", alpha * R);
    assert!((a - a_exact).abs() / a_exact < 1e-2, "a {a} vs {a_exact}");
    assert!(
        (alpha * R - a).abs() / a < 1e-2,
        "no-slip: α R {} vs a {a}",
        alpha * R
    );
    // Slipping: tan θ = 1 > 3.5 μ (μ = 0.2): a = g (sin θ − μ cos θ), α = 5/2 μ g cos θ / R.
    let theta = 1.0f64.atan();
    let mu = 0.2;
    let (a, alpha) = sphere_on_incline(theta, mu, 20_000);
    let a_exact = g * (theta.sin() - mu * theta.cos());
    let alpha_exact = 2.5 * mu * g * theta.cos() / R;
    eprintln!("case9: slipping a {a} (exact {a_exact}), α {alpha} (exact {alpha_exact})");
    assert!((a - a_exact).abs() / a_exact < 1e-2, "a {a} vs {a_exact}");
    assert!(
        (alpha - alpha_exact).abs() / alpha_exact < 1e-2,
        "α {alpha} vs {alpha_exact}"
    );
}

#[test]
fn case10_clump_mass_inertia_and_member_kinematics() {
    let rho = 1000.0;
    let (r1, r2) = (1.0, 0.5);
    let spec =
        snowpen_dem::testbed::clump_from_spheres(&[([0.0; 3], r1), ([3.0, 0.0, 0.0], r2)], rho);
    let m1 = 4.0 / 3.0 * PI * r1.powi(3) * rho;
    let m2 = 4.0 / 3.0 * PI * r2.powi(3) * rho;
    assert!((spec.mass_kg - (m1 + m2)).abs() < 1e-9 * spec.mass_kg);
    let xc = 3.0 * m2 / (m1 + m2);
    assert!((spec.center_of_mass_m[0] - xc).abs() < 1e-12);
    let i1 = 8.0 / 15.0 * PI * rho * r1.powi(5);
    let i2 = 8.0 / 15.0 * PI * rho * r2.powi(5);
    let mut inertia = spec.principal_inertia_kg_m2;
    inertia.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let imax = i1 + i2 + m1 * xc * xc + m2 * (3.0 - xc) * (3.0 - xc);
    assert!((inertia[0] - (i1 + i2)).abs() < 1e-9 * inertia[0]);
    assert!((inertia[2] - imax).abs() < 1e-9 * imax);
    assert!((inertia[1] - imax).abs() < 1e-9 * imax);
    // Member kinematics under free motion.
    let w = [0.3, -0.2, 0.5];
    let vc = [0.1, 0.2, -0.3];
    let mut st = State::new();
    st.add_clump(&spec.with_velocity(vc, w)).unwrap();
    let p = DemParams {
        young_modulus_pa: 1.0,
        time_step_s: Some(1e-3),
        ..params(0.0)
    }
    .check()
    .unwrap();
    let mut s = Solver::new(&p);
    s.run(&mut st, 100).unwrap();
    let xc_now = st.clumps.position_m[0];
    let wc = st.clumps.angular_velocity_rad_s[0];
    for k in 0..2 {
        let x = st.spheres.position_m[k];
        let v_expected = st.clumps.velocity_m_s[0] + wc.cross(&(x - xc_now));
        assert!((st.spheres.velocity_m_s[k] - v_expected).norm() < 1e-12);
        // Rigid: member distance to the COM is preserved.
        let d0 = if k == 0 { xc } else { 3.0 - xc };
        assert!(((x - xc_now).norm() - d0).abs() < 1e-12);
    }
    assert!(
        (st.clumps.position_m[0] - V3::new(xc + 0.1 * 0.1, 0.2 * 0.1, -0.3 * 0.1)).norm() < 1e-12
    );
}

fn free_top(w_body: [f64; 3], steps: usize) -> (Vec<V3>, f64, f64) {
    let inertia = [1.0, 2.0, 3.0];
    let mut st = State::new();
    let spec = ClumpSpec::new(1.0, [0.0; 3], inertia, vec![([0.0; 3], 1.0)])
        .with_velocity([0.0; 3], w_body);
    st.add_clump(&spec).unwrap();
    let p = DemParams {
        young_modulus_pa: 1e-3,
        time_step_s: Some(1e-3),
        ..params(0.0)
    }
    .check()
    .unwrap();
    let mut s = Solver::new(&p);
    let l0 = st.clumps.angular_momentum_kg_m2_s[0];
    let e_of = |st: &State| {
        let q = st.clumps.orientation[0];
        let lb = q.inverse_transform_vector(&st.clumps.angular_momentum_kg_m2_s[0]);
        0.5 * (lb[0] * lb[0] / inertia[0] + lb[1] * lb[1] / inertia[1] + lb[2] * lb[2] / inertia[2])
    };
    let e0 = e_of(&st);
    let mut wb = Vec::new();
    let (mut dl, mut de) = (0.0f64, 0.0f64);
    for _ in 0..steps {
        s.step(&mut st).unwrap();
        let q = st.clumps.orientation[0];
        wb.push(q.inverse_transform_vector(&st.clumps.angular_velocity_rad_s[0]));
        dl = dl.max((st.clumps.angular_momentum_kg_m2_s[0] - l0).norm() / l0.norm());
        de = de.max((e_of(&st) - e0).abs() / e0);
    }
    (wb, dl, de)
}

#[test]
fn case11_torque_free_asymmetric_top_tennis_racket() {
    // Intermediate axis: unstable, ω₂ flips sign; |L| and E conserved.
    let (wb, dl, de) = free_top([1e-3, 1.0, 1e-3], 40_000);
    assert!(dl < 1e-12, "|ΔL|/L = {dl}");
    // The splitting conserves E with a bounded O(dt²) error (no drift).
    assert!(de < 1e-7, "ΔE/E = {de}");
    let min_w2 = wb.iter().map(|w| w[1]).fold(f64::INFINITY, f64::min);
    eprintln!("case11: |ΔL|/L {dl:e}, ΔE/E {de:e}, min ω₂ {min_w2}");
    assert!(min_w2 < -0.9, "no flip: min ω₂ = {min_w2}");
    // Largest and smallest axes: stable.
    for axis in [0, 2] {
        let mut w = [1e-3; 3];
        w[axis] = 1.0;
        let (wb, dl, de) = free_top(w, 40_000);
        assert!(dl < 1e-12 && de < 1e-7, "{dl} {de}");
        let min_w = wb.iter().map(|v| v[axis]).fold(f64::INFINITY, f64::min);
        assert!(min_w > 0.99, "axis {axis} not stable: {min_w}");
    }
}

/// Bonded kinematic pair along x; sphere 1 spins at `w` for `n` steps; returns the bond moment.
fn spun_bond_moment(w: [f64; 3], n: usize, moments: bool) -> (V3, f64) {
    let mut st = State::new();
    st.add_clump(&ClumpSpec::sphere([0.0; 3], R, RHO).kinematic())
        .unwrap();
    st.add_clump(
        &ClumpSpec::sphere([2.0 * R, 0.0, 0.0], R, RHO)
            .with_velocity([0.0; 3], w)
            .kinematic(),
    )
    .unwrap();
    st.add_bonds(&[BondSpec {
        sphere_a: 0,
        sphere_b: 1,
        normal_strength_n: 1e9,
        shear_strength_n: 1e9,
    }])
    .unwrap();
    let dt = 1e-7;
    let p = DemParams {
        time_step_s: Some(dt),
        moment_law: moments,
        ..params(0.0)
    }
    .check()
    .unwrap();
    let mut s = Solver::new(&p);
    s.run(&mut st, n as u64).unwrap();
    (V3::from(st.contacts.moment_n_m[0]), dt)
}

#[test]
fn bond_bending_and_twisting_moments_are_linear_in_relative_rotation() {
    let ks = 0.3 * E * R;
    let kr = 2.0 * R * R * ks;
    let n = 1000;
    // Bending: relative rotation about z (⊥ n = x).
    let w = 0.5;
    let (m, dt) = spun_bond_moment([0.0, 0.0, w], n, true);
    let theta = w * dt * n as f64;
    eprintln!("moments: bending M {m:?} (exact [0, 0, {:e}])", -kr * theta);
    assert!((m - V3::new(0.0, 0.0, -kr * theta)).norm() < 1e-9 * kr * theta);
    // Twisting about n.
    let (m, _) = spun_bond_moment([w, 0.0, 0.0], n, true);
    let ktw = 2.0 * R * R * ks;
    eprintln!(
        "moments: twisting M {m:?} (exact [{:e}, 0, 0])",
        -ktw * theta
    );
    assert!((m - V3::new(-ktw * theta, 0.0, 0.0)).norm() < 1e-9 * ktw * theta);
    // Off by default: no moment.
    let (m, _) = spun_bond_moment([0.0, 0.0, w], n, false);
    assert_eq!(m, V3::zeros());
}

#[test]
fn energy_conserved_with_bond_moments() {
    // Free bonded pair with opposite spins about z and x: moments exchange energy with rotation.
    let mut st = State::new();
    st.add_clump(
        &ClumpSpec::sphere([0.0; 3], R, RHO).with_velocity([0.0, 0.001, 0.0], [3.0, 0.0, 2.0]),
    )
    .unwrap();
    st.add_clump(
        &ClumpSpec::sphere([2.0 * R, 0.0, 0.0], R, RHO)
            .with_velocity([0.0, -0.001, 0.0], [-3.0, 0.0, -2.0]),
    )
    .unwrap();
    st.add_bonds(&[BondSpec {
        sphere_a: 0,
        sphere_b: 1,
        normal_strength_n: 1e9,
        shear_strength_n: 1e9,
    }])
    .unwrap();
    let p = DemParams {
        moment_law: true,
        time_step_safety: 0.05,
        ..params(0.0)
    }
    .check()
    .unwrap();
    let mut s = Solver::new(&p);
    let mut e = Vec::new();
    for _ in 0..40_000 {
        s.step(&mut st).unwrap();
        e.push(st.energy.kinetic_j + st.energy.elastic_j);
    }
    let e0 = e[0];
    let max_dev = e.iter().map(|x| (x - e0).abs()).fold(0.0, f64::max) / e0;
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let drift = (mean(&e[36_000..]) - mean(&e[..4_000])).abs() / e0;
    let m = V3::from(st.contacts.moment_n_m[0]).norm();
    eprintln!("moments: energy max dev {max_dev:e}, drift {drift:e}, |M| {m:e}");
    assert!(m > 0.0);
    assert!(max_dev < 2e-2 && drift < 1e-3, "{max_dev} {drift}");
}
