//! The per-clump critical-step bound against the whole system's leap-frog limit 2/√λmax, with
//! λmax the largest eigenvalue of M⁻¹ᐟ²KM⁻¹ᐟ² over every free clump's six degrees of freedom,
//! assembled here from the contacts' geometry and solved densely: a bonded bed of planar
//! 4-sphere clumps (anisotropic inertia, jittered), with small single spheres bonded to its top
//! so that masses differ by up to 500×.

use super::*;
use nalgebra::{DMatrix, Matrix3, SMatrix};
use snowpen_dem::testbed::{bonded_bed, BedSpec};
use snowpen_dem::FLAG_BONDED;

/// Skew matrix [r]× (so that [r]× v = r × v).
fn skew(r: &V3) -> Matrix3<f64> {
    Matrix3::new(0.0, -r.z, r.y, r.z, 0.0, -r.x, -r.y, r.x, 0.0)
}

/// 2/√λmax of the free clumps, counting the bonded and touching sphere pairs.
fn whole_system_limit(st: &State, stiffness_ratio: f64) -> f64 {
    let (sp, cl) = (&st.spheres, &st.clumps);
    let free: Vec<usize> = (0..cl.len()).filter(|&c| !cl.kinematic[c]).collect();
    let mut slot = vec![usize::MAX; cl.len()];
    for (k, &c) in free.iter().enumerate() {
        slot[c] = k;
    }
    let n = 6 * free.len();
    let mut k_mat = DMatrix::<f64>::zeros(n, n);
    // Contact-point displacement of clump c at world point x: u + Q(θ × r_body) with θ in the
    // principal axes, i.e. J = [I, −Q[r_body]×].
    let jac = |c: usize, x: &V3| -> SMatrix<f64, 3, 6> {
        let q = cl.orientation[c].to_rotation_matrix().into_inner();
        let r_body = q.transpose() * (x - cl.position_m[c]);
        let mut j = SMatrix::<f64, 3, 6>::zeros();
        j.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::identity());
        j.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-q * skew(&r_body)));
        j
    };
    for k in 0..st.contacts.len() {
        let flags = st.contacts.state[k].flags;
        if flags & (FLAG_BONDED | FLAG_ACTIVE) == 0 {
            continue;
        }
        let (i, j) = (st.contacts.body1[k] as usize, st.contacts.body2[k] as usize);
        let (ci, cj) = (sp.clump[i] as usize, sp.clump[j] as usize);
        if ci == cj {
            continue;
        }
        let (ri, rj) = (sp.radius_m[i], sp.radius_m[j]);
        let d = sp.position_m[j] - sp.position_m[i];
        let nrm = d.normalize();
        let kn = 2.0 * E * ri * rj / (ri + rj);
        let ks = stiffness_ratio * kn;
        let k3 = Matrix3::identity() * ks + nrm * nrm.transpose() * (kn - ks);
        // δ = a_i − a_j, each at its own sphere's surface point.
        let parts = [
            (ci, jac(ci, &(sp.position_m[i] + ri * nrm)), 1.0),
            (cj, jac(cj, &(sp.position_m[j] - rj * nrm)), -1.0),
        ];
        for (ca, ja, sa) in &parts {
            for (cb, jb, sb) in &parts {
                if cl.kinematic[*ca] || cl.kinematic[*cb] {
                    continue;
                }
                let block = ja.transpose() * k3 * jb * (sa * sb);
                let (oa, ob) = (6 * slot[*ca], 6 * slot[*cb]);
                for a in 0..6 {
                    for b in 0..6 {
                        k_mat[(oa + a, ob + b)] += block[(a, b)];
                    }
                }
            }
        }
    }
    let mut scale = vec![0.0; n];
    for (k, &c) in free.iter().enumerate() {
        let m = cl.mass_kg[c];
        let i = cl.principal_inertia_kg_m2[c];
        for (a, x) in [m, m, m, i.x, i.y, i.z].iter().enumerate() {
            scale[6 * k + a] = 1.0 / x.sqrt();
        }
    }
    let a = DMatrix::from_fn(n, n, |r, c| scale[r] * k_mat[(r, c)] * scale[c]);
    let lmax = a.symmetric_eigenvalues().max();
    2.0 / lmax.sqrt()
}

/// The bed, with `smalls` single spheres of radius 0.2 R bonded on top of its highest spheres.
fn bed_with_small_spheres(smalls: usize) -> State {
    let spec = BedSpec {
        sites: [4, 4, 3],
        jitter_fraction: 0.05,
        seed: 7,
        ..BedSpec::default()
    };
    let (mut st, _) = bonded_bed(&spec).unwrap();
    let r_big = spec.radius_m;
    let r = 0.2 * r_big;
    let mut top: Vec<usize> = (0..st.spheres.len()).collect();
    top.sort_by(|&a, &b| {
        st.spheres.position_m[b]
            .z
            .total_cmp(&st.spheres.position_m[a].z)
    });
    for &s in top.iter().take(smalls) {
        let x = st.spheres.position_m[s];
        let overlap = 0.02 * r;
        st.add_clump(&ClumpSpec::sphere(
            [x.x, x.y, x.z + r_big + r - overlap],
            r,
            spec.density_kg_m3,
        ))
        .unwrap();
        let small = st.spheres.len() as u32 - 1;
        st.add_bonds(&[BondSpec {
            sphere_a: s as u32,
            sphere_b: small,
            normal_strength_n: 1e9,
            shear_strength_n: 1e9,
        }])
        .unwrap();
    }
    st
}

#[test]
fn per_clump_bound_against_the_whole_system_limit() {
    for smalls in [0, 3] {
        let mut st = bed_with_small_spheres(smalls);
        let p = params(0.0);
        let ratio = p.stiffness_ratio;
        let mut s = Solver::new(&p.check().unwrap());
        let est = s.prepare(&mut st).unwrap();
        let exact = whole_system_limit(&st, ratio);
        eprintln!(
            "{smalls} small spheres, {} clumps: bound {:e} s, whole-system limit {exact:e} s, ratio {:.4}",
            st.clumps.len(),
            est.critical_s,
            est.critical_s / exact
        );
        // Valid: never above the limit. Tight: within 15 % of it.
        assert!(est.critical_s <= exact, "{} vs {exact}", est.critical_s);
        assert!(
            est.critical_s > 0.85 * exact,
            "{} vs {exact}",
            est.critical_s
        );
    }
}

/// Mass scaling to a target step between the small spheres' limit and the bed's: only the small
/// spheres are scaled, the bound and the whole system's limit reach the target, and a scaled
/// sphere resting on a wall under gravity presses on it with its true weight.
#[test]
fn mass_scaling_reaches_the_target_step_and_keeps_the_weight() {
    let mut plain = bed_with_small_spheres(3);
    let p = params(0.0);
    let est0 = Solver::new(&p.check().unwrap())
        .prepare(&mut plain)
        .unwrap();
    let target = 2.0 * est0.critical_s;
    let mut st = bed_with_small_spheres(3);
    let scaled = DemParams {
        mass_scaling_time_step_s: Some(target),
        ..params(0.0)
    };
    let est = Solver::new(&scaled.check().unwrap())
        .prepare(&mut st)
        .unwrap();
    let factors: Vec<f64> = st.clumps.mass_scale.clone();
    eprintln!(
        "target {target:e} s: bound {:e} s (unscaled {:e} s), whole-system limit {:e} s, factors {factors:?}",
        est.critical_s,
        est0.critical_s,
        whole_system_limit(&st, p.stiffness_ratio)
    );
    let n = st.clumps.len();
    assert!(factors[n - 3..].iter().all(|&s| s > 1.0), "{factors:?}");
    assert!(factors[..n - 3].iter().all(|&s| s == 1.0), "{factors:?}");
    assert!(est.critical_s >= (1.0 - 1e-6) * target);
    assert!(whole_system_limit(&st, p.stiffness_ratio) >= (1.0 - 1e-6) * target);
    for ((scaled, unscaled), factor) in st
        .clumps
        .mass_kg
        .iter()
        .zip(&plain.clumps.mass_kg)
        .zip(&factors)
    {
        let ratio = scaled / unscaled;
        assert!((ratio - factor).abs() < 1e-12 * ratio);
    }

    // A sphere on a wall under gravity, damped to rest: the wall carries its true weight.
    let settle = |mass_scaling_time_step_s: Option<f64>| {
        let mut st = State::new();
        st.add_clump(&ClumpSpec::sphere([0.0, 0.0, R], R, RHO))
            .unwrap();
        st.add_wall(Wall::fixed([0.0; 3], [0.0, 0.0, 1.0])).unwrap();
        let p = DemParams {
            gravity_m_per_s2: [0.0, 0.0, -9.81],
            mass_scaling_time_step_s,
            ..params(0.7)
        };
        let mut s = Solver::new(&p.check().unwrap());
        let est = s.prepare(&mut st).unwrap();
        s.run(&mut st, 20_000).unwrap();
        (st, est)
    };
    let (free, est_free) = settle(None);
    let (heavy, est_heavy) = settle(Some(3.0 * est_free.critical_s));
    let weight = mass() * 9.81;
    let wall_force = |st: &State| st.boundary_contacts.output[0].force_n[2].abs();
    eprintln!(
        "sphere on a wall: factor {:?}, steps {:e} → {:e} s, wall force {:e} / {:e} N (weight {weight:e} N)",
        heavy.clumps.mass_scale,
        est_free.critical_s,
        est_heavy.critical_s,
        wall_force(&free),
        wall_force(&heavy)
    );
    assert!((heavy.clumps.mass_scale[0] - 9.0).abs() < 1e-4);
    assert!((wall_force(&free) / weight - 1.0).abs() < 1e-6);
    assert!((wall_force(&heavy) / weight - 1.0).abs() < 1e-6);
}

/// The relative form `mass_scaling_step_factor = f` scales exactly as the absolute target
/// f × (the unscaled critical step) does, on the bed with light spheres; on a lone sphere on a
/// wall (one clump, ω² ∝ 1/m) f = 3 needs the factor f² = 9. Out-of-range and doubly given
/// targets are refused.
#[test]
fn mass_scaling_step_factor_is_the_target_relative_to_the_unscaled_step() {
    let p = params(0.0);
    let mut plain = bed_with_small_spheres(3);
    let est0 = Solver::new(&p.check().unwrap())
        .prepare(&mut plain)
        .unwrap();
    let prepared = |q: DemParams| {
        let mut st = bed_with_small_spheres(3);
        let est = Solver::new(&q.check().unwrap()).prepare(&mut st).unwrap();
        (st, est)
    };
    let (abs, est_abs) = prepared(DemParams {
        mass_scaling_time_step_s: Some(2.0 * est0.critical_s),
        ..params(0.0)
    });
    let (rel, est_rel) = prepared(DemParams {
        mass_scaling_step_factor: Some(2.0),
        ..params(0.0)
    });
    assert!(rel.clumps.mass_scale.iter().any(|&s| s > 1.0));
    assert_eq!(rel.clumps.mass_scale, abs.clumps.mass_scale);
    assert_eq!(rel.time_step_s, abs.time_step_s);
    assert_eq!(est_rel.critical_s, est_abs.critical_s);
    assert!(est_rel.critical_s >= (1.0 - 1e-6) * 2.0 * est0.critical_s);
    // The step at the same safety is at least twice the unscaled one (the refined bound of the
    // scaled state may lie above the target).
    let ratio = rel.time_step_s / plain.time_step_s;
    eprintln!("factor 2: step ratio {ratio}");
    assert!(ratio >= 2.0 * (1.0 - 1e-6), "{ratio}");

    let mut lone = State::new();
    lone.add_clump(&ClumpSpec::sphere([0.0, 0.0, R], R, RHO))
        .unwrap();
    lone.add_wall(Wall::fixed([0.0; 3], [0.0, 0.0, 1.0]))
        .unwrap();
    let q = DemParams {
        mass_scaling_step_factor: Some(3.0),
        ..params(0.0)
    };
    Solver::new(&q.check().unwrap()).prepare(&mut lone).unwrap();
    assert!(
        (lone.clumps.mass_scale[0] - 9.0).abs() < 1e-4,
        "{:?}",
        lone.clumps.mass_scale
    );

    for (bad, says) in [
        (
            DemParams {
                mass_scaling_step_factor: Some(1.0),
                ..params(0.0)
            },
            "> 1",
        ),
        (
            DemParams {
                mass_scaling_step_factor: Some(f64::NAN),
                ..params(0.0)
            },
            "> 1",
        ),
        (
            DemParams {
                mass_scaling_step_factor: Some(2.0),
                mass_scaling_time_step_s: Some(1e-6),
                ..params(0.0)
            },
            "unset when mass_scaling_time_step_s is set",
        ),
    ] {
        let e = bad.check().unwrap_err().to_string();
        assert!(
            e.contains("mass_scaling_step_factor") && e.contains(says),
            "{e}"
        );
    }
}
