//! Case 4b: the critical time step of an aspherical clump against its exact leap-frog limit.

use super::*;

/// A rod clump of five overlapping spheres (axis rotated 30° about z, so its principal axes
/// are not the world axes), each sphere bonded to a fixed sphere straight below it.
fn bonded_rod(time_step_s: Option<f64>, allow: bool) -> (State, Solver) {
    let n = 5;
    let spacing = 1.5 * R;
    let m1 = mass();
    let m = n as f64 * m1;
    let offsets: Vec<f64> = (0..n).map(|i| (i as f64 - 2.0) * spacing).collect();
    let i_long = 0.4 * m * R * R;
    let i_trans: f64 = offsets.iter().map(|s| m1 * (0.4 * R * R + s * s)).sum();
    let (sn, cs) = (PI / 6.0).sin_cos();
    let axis = [cs, sn, 0.0];
    let com = [0.0, 0.0, 5.0 * R];
    let centre = |s: f64, dz: f64| [com[0] + s * axis[0], com[1] + s * axis[1], com[2] + dz];
    let mut st = State::new();
    let rod: Vec<([f64; 3], f64)> = offsets.iter().map(|&s| (centre(s, 0.0), R)).collect();
    st.add_clump(
        &ClumpSpec::new(m, com, [i_long, i_trans, i_trans], rod)
            .with_principal_axes([axis, [-sn, cs, 0.0], [0.0, 0.0, 1.0]])
            .with_velocity([1e-3, -2e-3, 3e-3], [0.5, -0.3, 0.8]),
    )
    .unwrap();
    let base: Vec<([f64; 3], f64)> = offsets.iter().map(|&s| (centre(s, -2.0 * R), R)).collect();
    st.add_clump(
        &ClumpSpec::new(m, [0.0, 0.0, 3.0 * R], [i_long, i_trans, i_trans], base).kinematic(),
    )
    .unwrap();
    let bonds: Vec<BondSpec> = (0..n as u32)
        .map(|i| BondSpec {
            sphere_a: i,
            sphere_b: i + n as u32,
            normal_strength_n: 1e9,
            shear_strength_n: 1e9,
        })
        .collect();
    st.add_bonds(&bonds).unwrap();
    let p = DemParams {
        time_step_s,
        allow_unstable_time_step: allow,
        ..params(0.0)
    }
    .check()
    .unwrap();
    let mut s = Solver::new(&p);
    s.prepare(&mut st).unwrap();
    (st, s)
}

/// Exact leap-frog limit 2/ω_max of the rod: ω² the eigenvalues of M⁻¹K for the six rigid-body
/// coordinates (u, θ), K = Σ Jᵀ K_c J over the five bonds (normal kn, shear ks at the touching
/// point, J = [I, −[p]×]), M = diag(m, m, m, I_world).
fn bonded_rod_exact_limit(st: &State) -> f64 {
    use nalgebra::{Matrix3, Matrix6, SMatrix};
    let kn = E * R;
    let ks = DemParams::default().stiffness_ratio * kn;
    let com = st.clumps.position_m[0];
    let z = V3::new(0.0, 0.0, 1.0);
    let kc = kn * z * z.transpose() + ks * (Matrix3::identity() - z * z.transpose());
    let mut k = Matrix6::<f64>::zeros();
    for i in 0..5 {
        let p = st.spheres.position_m[i] - R * z - com;
        let mut j = SMatrix::<f64, 3, 6>::zeros();
        j.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::identity());
        j.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-p.cross_matrix()));
        k += j.transpose() * kc * j;
    }
    let q = st.clumps.orientation[0].to_rotation_matrix().into_inner();
    let i_world = q * Matrix3::from_diagonal(&st.clumps.principal_inertia_kg_m2[0]) * q.transpose();
    let mut mm = Matrix6::<f64>::zeros();
    mm.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(st.clumps.mass_kg[0] * Matrix3::identity()));
    mm.fixed_view_mut::<3, 3>(3, 3).copy_from(&i_world);
    let l = mm.cholesky().unwrap().l();
    let li = l.try_inverse().unwrap();
    let a = li * k * li.transpose();
    let w2 = a.symmetric_eigenvalues().max();
    2.0 / w2.sqrt()
}

#[test]
fn case4b_time_step_of_a_rotated_rod_clump_against_its_exact_limit() {
    let (st, s) = bonded_rod(None, false);
    let est = s.critical_time_step(&st);
    let exact = bonded_rod_exact_limit(&st);
    eprintln!(
        "rod: estimate {:e} s ({}), exact limit {exact:e} s, ratio {:.3}",
        est.critical_s,
        if est.limited_by_rotation {
            "rotation"
        } else {
            "translation"
        },
        est.critical_s / exact
    );
    // Below the true limit, and not needlessly far below it.
    assert!(est.critical_s < exact, "{} vs {exact}", est.critical_s);
    assert!(
        est.critical_s > 0.5 * exact,
        "{} vs {exact}",
        est.critical_s
    );

    // The exact limit is the real one: 0.95 × it stays bounded, 1.05 × it blows up.
    let amplitude = |dt: f64, steps: usize| -> Result<(f64, f64), DemError> {
        let (mut st, mut s) = bonded_rod(Some(dt), true);
        let (mut first, mut last) = (0.0f64, 0.0f64);
        for k in 0..steps {
            s.step(&mut st)?;
            let w = st.clumps.angular_velocity_rad_s[0].norm();
            if k < steps / 2 {
                first = first.max(w);
            } else {
                last = last.max(w);
            }
        }
        Ok((first, last))
    };
    let (first, last) = amplitude(0.95 * exact, 20_000).unwrap();
    assert!(
        last <= 1.05 * first && first > 0.0,
        "0.95 ×: {first} → {last}"
    );
    // The estimate is the exact limit to 1e-6 (the rod is one clump between fixed walls), so a
    // run at it is marginal: 0.99 × it stays bounded.
    assert!(est.critical_s > (1.0 - 1e-6) * exact);
    let (first, last) = amplitude(0.99 * est.critical_s, 20_000).unwrap();
    assert!(
        last <= 1.05 * first && first > 0.0,
        "0.99 × estimate: {first} → {last}"
    );
    match amplitude(1.05 * exact, 20_000) {
        Err(DemError::BlowUp { .. }) => {}
        Ok((first, last)) => assert!(last > 100.0 * first, "1.05 ×: {first} → {last}"),
        Err(e) => panic!("unexpected error {e}"),
    }
}
