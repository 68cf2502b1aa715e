//! The critical step counts only the contacts that can load a clump before the next check
//! (`solver::timestep`): a lone sphere on a wall against its analytic limit, the gap horizon of
//! a fresh list, and a fast small sphere whose pair is beyond the horizon at the start and
//! closes during the run (the step must be lowered before the contact, deterministically and
//! resumably).

use super::*;
use snowpen_dem::STIFFNESS_LEVELS;

/// A lone sphere touching a fixed wall: normal mode ω² = kn/m, and sliding coupled to rolling
/// through the contact point ω² = ks·(1/m + R²/I); the leap-frog limit is 2/ω_max.
#[test]
fn lone_sphere_on_a_wall_against_its_analytic_limit() {
    let mut st = State::new();
    st.add_clump(&ClumpSpec::sphere([0.0, 0.0, R], R, RHO))
        .unwrap();
    st.add_wall(Wall::fixed([0.0; 3], [0.0, 0.0, 1.0])).unwrap();
    let p = params(0.0).check().unwrap();
    let mut s = Solver::new(&p);
    let est = s.prepare(&mut st).unwrap();
    let m = mass();
    let kn = E * R;
    let ks = p.get().stiffness_ratio * kn;
    let inertia = 0.4 * m * R * R;
    let w2 = (kn / m).max(ks * (1.0 / m + R * R / inertia));
    let exact = 2.0 / w2.sqrt();
    eprintln!(
        "sphere on a wall: estimate {:e} s, exact 2/ω {exact:e} s, ratio {:.4}",
        est.critical_s,
        est.critical_s / exact
    );
    assert_eq!(est.limiting_clump, Some(0));
    // Against a fixed wall the contact is charged once, and the 6×6 bound sees the
    // sliding–rolling coupling: the estimate is the exact limit, from below.
    assert!(est.critical_s <= exact, "{} vs {exact}", est.critical_s);
    assert!(est.critical_s > (1.0 - 1e-6) * exact);
    // The same sphere one skin above the wall: out of reach of a fresh list, no stiffness.
    let mut far = State::new();
    far.add_clump(&ClumpSpec::sphere([0.0, 0.0, 1.1 * R], R, RHO))
        .unwrap();
    far.add_wall(Wall::fixed([0.0; 3], [0.0, 0.0, 1.0]))
        .unwrap();
    let est = Solver::new(&p).prepare(&mut far).unwrap();
    assert_eq!(est.limiting_clump, None);
    assert_eq!(far.boundary_contacts.len(), 1, "a Verlet candidate");
}

/// Two free spheres apart: counted by a fresh list only within 2 × skin / (2 × levels).
#[test]
fn a_fresh_list_counts_pairs_within_the_first_level_only() {
    let pair = |gap: f64| {
        let mut st = State::new();
        st.add_clump(&ClumpSpec::sphere([0.0; 3], R, RHO)).unwrap();
        st.add_clump(&ClumpSpec::sphere([2.0 * R + gap, 0.0, 0.0], R, RHO))
            .unwrap();
        let mut s = Solver::new(&params(0.0).check().unwrap());
        let est = s.prepare(&mut st).unwrap();
        assert_eq!(st.contacts.len(), 1, "a Verlet candidate at gap {gap}");
        (est, s.critical_time_step_every_candidate(&st), st)
    };
    // Two equal free spheres: the axial mode ω² = 2kn/m and the sliding–rolling one
    // ω² = 2ks(1/m + R²/I) (both spheres rolling the same way, sliding opposite).
    let (m, kn) = (mass(), E * R);
    let ks = params(0.0).stiffness_ratio * kn;
    let w2 = 2.0 * (kn / m).max(ks * (1.0 / m + R * R / (0.4 * m * R * R)));
    let two_body = 2.0 / w2.sqrt();
    let skin = 0.2 * R;
    let horizon = skin / STIFFNESS_LEVELS as f64;
    let (near, every, st) = pair(0.9 * horizon);
    assert!((st.verlet.skin_m - skin).abs() < 1e-15);
    assert!((near.pair_gap_m - horizon).abs() < 1e-15);
    for e in [&near, &every] {
        assert!(e.critical_s <= two_body && e.critical_s > (1.0 - 1e-6) * two_body);
    }
    let (far, every, _) = pair(1.1 * horizon);
    assert_eq!(far.limiting_clump, None, "beyond the horizon: no stiffness");
    assert_eq!(far.critical_s, far.p_wave_s);
    assert!(every.critical_s <= two_body && every.critical_s > (1.0 - 1e-6) * two_body);
}

/// A bonded pair of 1 mm spheres and a 0.1 mm sphere flying at it from half a skin away at
/// 0.5 m/s: the small sphere's contact allows a step ≈ 7 × smaller than the one the pair sets.
fn fast_small_sphere(fixed_dt: Option<f64>, allow: bool) -> (State, Solver) {
    fast_small_sphere_at(fixed_dt, allow, 0.5)
}

/// [`fast_small_sphere`] with a time-step safety factor.
fn fast_small_sphere_at(fixed_dt: Option<f64>, allow: bool, safety: f64) -> (State, Solver) {
    let r = 0.1 * R;
    let mut st = State::new();
    st.add_clump(&ClumpSpec::sphere([0.0; 3], R, RHO)).unwrap();
    st.add_clump(&ClumpSpec::sphere([2.0 * R, 0.0, 0.0], R, RHO))
        .unwrap();
    let skin = 0.2 * (2.0 * R + r) / 3.0;
    st.add_clump(
        &ClumpSpec::sphere([-R - r - 0.5 * skin, 0.0, 0.0], r, RHO)
            .with_velocity([0.5, 0.0, 0.0], [0.0; 3]),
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
        time_step_s: fixed_dt,
        allow_unstable_time_step: allow,
        time_step_safety: safety,
        ..params(0.0)
    }
    .check()
    .unwrap();
    (st, Solver::new(&p))
}

/// Mass of the small sphere [kg].
fn small_mass() -> f64 {
    4.0 / 3.0 * PI * (0.1 * R).powi(3) * RHO
}

/// Leap-frog limit 2/ω of the small sphere against one free big sphere (kn = 2E·rR/(r + R)):
/// the larger of the normal mode ω² = kn(1/m + 1/M) and the sliding–rolling mode
/// ω² = ks(1/m + r²/I + 1/M + R²/J). The whole scene's limit is no larger (the big sphere's bond
/// only adds stiffness), so a valid bound is below it.
fn small_sphere_limit() -> f64 {
    let r = 0.1 * R;
    let (m, big) = (small_mass(), mass());
    let kn = 2.0 * E * r * R / (r + R);
    let ks = params(0.0).stiffness_ratio * kn;
    let slide = 1.0 / m + r * r / (0.4 * m * r * r) + 1.0 / big + R * R / (0.4 * big * R * R);
    let w2 = (kn * (1.0 / m + 1.0 / big)).max(ks * slide);
    2.0 / w2.sqrt()
}

/// Steps of the fast-approach run: contact near step 100, rebound done well before the end.
const APPROACH_STEPS: u64 = 400;

/// Runs `n` steps; returns the step of the first non-zero force on the small sphere.
fn run_approach(st: &mut State, s: &mut Solver, n: u64) -> Result<Option<u64>, DemError> {
    let mut first = None;
    for _ in 0..n {
        s.step(st)?;
        let f = st.clumps.force_n[2];
        if first.is_none() && f != V3::zeros() {
            first = Some(st.step_count - 1);
        }
    }
    Ok(first)
}

#[test]
fn a_fast_sphere_closing_a_far_candidate_lowers_the_step_before_contact() {
    let (mut st, mut s) = fast_small_sphere(None, false);
    let est = s.prepare(&mut st).unwrap();
    let dt0 = st.time_step_s;
    let limit = small_sphere_limit();
    eprintln!(
        "fast approach: start dt {dt0:e} s (critical {:e} s, clump {:?}), small-sphere limit {limit:e} s",
        est.critical_s, est.limiting_clump
    );
    assert!(
        dt0 > 4.0 * limit,
        "the start step must be unstable for the contact"
    );
    let ke0 = 0.5 * small_mass() * 0.25;
    let first = run_approach(&mut st, &mut s, APPROACH_STEPS)
        .unwrap()
        .expect("the spheres collide");
    eprintln!(
        "first force at step {first}; changes {:?}; pair builds {}, early builds {}, checks {}",
        st.time_step_changes,
        st.verlet.pair_builds,
        st.verlet.early_builds,
        st.verlet.time_step_checks
    );
    // The candidate entered the count at a level rise, and checks shed it by early builds
    // until its fresh gap was within the first level.
    assert!(st.verlet.time_step_checks > 0 && st.verlet.early_builds > 0);
    // (Earlier changes, if any, follow the pair's own bound by a fraction of a percent.)
    let ch = st
        .time_step_changes
        .iter()
        .find(|c| c.limiting_clump == Some(2))
        .expect("the step was lowered for the small sphere");
    assert!(
        ch.step <= first,
        "lowered at step {} after contact at {first}",
        ch.step
    );
    assert!(
        st.time_step_s <= 0.5 * limit * 1.000_001,
        "dt {:e}",
        st.time_step_s
    );
    // Elastic rebound without damping. At 0.5 × the limit a contact of the small sphere lasts
    // ≈ 4.5 steps, which leaves a discretisation error of the rebound energy; the reference is
    // the same collision with that step fixed from the start (nothing lowered).
    assert!(
        st.clumps.velocity_m_s[2].x < -0.4,
        "rebound {:?}",
        st.clumps.velocity_m_s[2]
    );
    let drift = |st: &State| (st.energy.residual_j() - st.energy.initial_residual_j).abs();
    let (mut rf, mut sf) = fast_small_sphere(Some(st.time_step_s), false);
    run_approach(&mut rf, &mut sf, 6 * APPROACH_STEPS).unwrap();
    eprintln!(
        "0.5: kinetic {ke0:e} → {:e} J, residual drift {:e} J; step fixed from the start: {:e} J, drift {:e} J",
        st.energy.kinetic_j,
        drift(&st),
        rf.energy.kinetic_j,
        drift(&rf)
    );
    assert!(rf.clumps.velocity_m_s[2].x < -0.4);
    assert!(drift(&st) < 1.5 * drift(&rf) + 1e-3 * ke0);
    // At safety 0.1 the contact is resolved (≈ 16 steps). What the bookkeeping then misses is
    // the overlap at first and last touch (at most v·Δt each, elastic energy ≤ kn·(vΔt)²/2):
    // a discretisation error that shrinks like Δt², not an instability.
    let (mut st, mut s) = fast_small_sphere_at(None, false, 0.1);
    run_approach(&mut st, &mut s, 8 * APPROACH_STEPS).unwrap();
    let ke = st.energy.kinetic_j;
    eprintln!(
        "0.1: kinetic {ke0:e} → {ke:e} J, drift {:e} J, v {:?}, changes {:?}",
        drift(&st),
        st.clumps.velocity_m_s[2],
        st.time_step_changes
    );
    assert!(st
        .time_step_changes
        .iter()
        .any(|c| c.limiting_clump == Some(2) && c.step < st.step_count));
    assert!(st.clumps.velocity_m_s[2].x < -0.45);
    let r = 0.1 * R;
    let kn = 2.0 * E * r * R / (r + R);
    let onset = kn * (0.5 * st.time_step_s).powi(2);
    assert!(
        drift(&st) <= onset,
        "drift {:e} J, touch-overlap bound {onset:e} J",
        drift(&st)
    );
    assert!((ke / ke0 - 1.0).abs() < 0.02, "{ke0:e} → {ke:e}");

    // A fixed step is not changed: the run stops naming the clump.
    let (mut st, mut s) = fast_small_sphere(Some(dt0), false);
    match run_approach(&mut st, &mut s, APPROACH_STEPS) {
        Err(e @ DemError::TimeStepAboveStabilityLimit { .. }) => {
            let msg = e.to_string();
            assert!(
                msg.contains("clump 2") && msg.contains("new contacts"),
                "{msg}"
            );
        }
        other => panic!("expected a time-step error, got {other:?}"),
    }
    // Forced on at the start step, the same collision creates energy (the case is hard).
    let (mut st, mut s) = fast_small_sphere(Some(dt0), true);
    let forced = run_approach(&mut st, &mut s, APPROACH_STEPS);
    let ke = st.energy.kinetic_j;
    eprintln!(
        "forced: {:?}, kinetic {ke0:e} → {ke:e} J",
        forced.as_ref().err()
    );
    assert!(forced.is_err() || ke > 2.0 * ke0, "forced run: {ke:e} J");
}

#[test]
fn lowering_the_step_gives_the_same_bits_for_any_thread_count_and_after_a_resume() {
    let run = |threads: usize, split: Option<u64>| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let (mut st, mut s) = fast_small_sphere(None, false);
            if let Some(k) = split {
                run_approach(&mut st, &mut s, k).unwrap();
                let json = st.to_json().unwrap();
                st = State::from_json(&json).unwrap();
                s = fast_small_sphere(None, false).1;
                run_approach(&mut st, &mut s, APPROACH_STEPS - k).unwrap();
            } else {
                run_approach(&mut st, &mut s, APPROACH_STEPS).unwrap();
            }
            st
        })
    };
    let one = run(1, None);
    assert!(!one.time_step_changes.is_empty());
    let first_change = one.time_step_changes[0].step;
    let two = run(2, None);
    assert_eq!(one.to_json().unwrap(), two.to_json().unwrap());
    // Resumed before the first change and between changes.
    for split in [first_change / 2, first_change + 1] {
        let resumed = run(2, Some(split));
        assert_eq!(
            one.to_json().unwrap(),
            resumed.to_json().unwrap(),
            "resumed after {split} steps"
        );
    }
}
