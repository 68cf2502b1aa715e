//! A probe on a bonded row against the analytic elastic force and rupture.

use super::*;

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
        gravity_m_per_s2: [0.0; 3],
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
