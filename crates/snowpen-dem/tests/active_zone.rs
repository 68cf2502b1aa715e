//! Active zone (sleeping far, resting clumps): off → same bits as before the option existed,
//! exact limit, sleeping counted and small force error on a wide bed, waking on impact,
//! thread-count independence.

use snowpen_dem::testbed::{bonded_bed, BedSpec};
use snowpen_dem::{DemParams, Solver, State};

/// FNV-1a digest over the bits of the trajectory: probe force history, clump poses and
/// velocities, contact forces, bond breaks. The energy budget is left out: its sums are reduced
/// chunk by chunk, so its last bits follow the chunk sizes (`BODY_CHUNK`, `CONTACT_CHUNK`),
/// which do not touch the trajectory.
fn digest(st: &State) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: f64| {
        for b in x.to_bits().to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for s in &st.probe_log {
        eat(s.time_s);
        eat(s.tip_z_m);
        s.force_n.iter().for_each(|x| eat(*x));
    }
    let c = &st.clumps;
    for k in 0..c.len() {
        c.position_m[k].iter().for_each(|x| eat(*x));
        c.velocity_m_s[k].iter().for_each(|x| eat(*x));
        c.angular_momentum_kg_m2_s[k].iter().for_each(|x| eat(*x));
        c.orientation[k].coords.iter().for_each(|x| eat(*x));
    }
    for o in st
        .contacts
        .output
        .iter()
        .chain(&st.boundary_contacts.output)
    {
        o.force_n.iter().for_each(|x| eat(*x));
    }
    eat(st.bond_breaks.len() as f64);
    h
}

fn small_bed(sites: [usize; 3]) -> State {
    let spec = BedSpec {
        sites,
        ..BedSpec::default()
    };
    let (mut st, _) = bonded_bed(&spec).unwrap();
    let a = 2.0 * spec.radius_m * spec.spacing_fraction;
    if let Some(p) = st.probe.as_mut() {
        p.tip_position_m.x -= 0.5 * a;
        p.tip_position_m.y -= 0.5 * a;
        p.velocity_m_s.z = -2.0;
    }
    st
}

/// A solver for `st` whose time step (unless `p` fixes one) is `time_step_safety` × the
/// estimate that counts every Verlet candidate: the default step until session 8, with which
/// the digests and tolerances of this file were measured (the active zone is tested here, not
/// the step; see docs/dem.md "Time step").
fn solver_at_old_step(st: &State, p: &DemParams) -> Solver {
    let mut probe = st.clone();
    let mut s = Solver::new(&p.check().unwrap());
    s.prepare(&mut probe).unwrap();
    // At unit contact weights, so that the step is a function of the bed alone, not of how the
    // weights are refined.
    probe.verlet.step_bound_weights.clear();
    let old = p.time_step_safety * s.critical_time_step_every_candidate(&probe).critical_s;
    Solver::new(
        &DemParams {
            time_step_s: p.time_step_s.or(Some(old)),
            ..p.clone()
        }
        .check()
        .unwrap(),
    )
}

fn run(mut st: State, p: &DemParams, steps: u64) -> State {
    let mut s = solver_at_old_step(&st, p);
    s.run(&mut st, steps).unwrap();
    st
}

/// Digest of the 12×12×6 bed, 400 steps, default parameters. First recorded with the code
/// before the active zone existed (commit 4067097, the same through session 5); re-recorded in
/// session 6, when the critical time step's rotational bound moved to the clumps' principal axes
/// and the default time step of this bed of 4-sphere clumps changed; re-recorded in session 7
/// without the energy fields (the same value with the old chunk sizes, 2048 contacts and 1024
/// clumps, and the new ones, 256 and 64: the chunks change only the energy sums' last bits);
/// re-recorded in session 10, when the per-clump bound became the exact 6×6 one with weighted
/// contacts, which moved this file's step (0.5 × the bound counting every candidate); and again
/// when that step was taken at unit contact weights, so that it no longer follows the
/// refinement of the weights (3.4705e-8 s for this bed).
const BASELINE_DIGEST: u64 = 0xba8e_68fa_8579_b253;

#[test]
fn option_off_matches_pre_change_baseline() {
    let st = run(small_bed([12, 12, 6]), &DemParams::default(), 400);
    let d = digest(&st);
    eprintln!("digest {d:#018x}");
    assert_eq!(d, BASELINE_DIGEST);
}

#[test]
fn option_off_ignores_the_other_zone_fields() {
    let p = DemParams {
        active_zone: false,
        active_zone_radius_m: Some(1e-6),
        sleep_speed_m_per_s: Some(1.0),
        sleep_force_n: Some(1.0),
        sleep_steps: 1,
        ..DemParams::default()
    };
    let st = run(small_bed([12, 12, 6]), &p, 400);
    assert_eq!(digest(&st), BASELINE_DIGEST);
    assert_eq!(st.sleep, Default::default());
}

/// Wide shallow bed, probe in the middle. Without gravity the force-free bonded bed is exactly
/// at rest until the probe's disturbance reaches it (with gravity the synthetic bed starts
/// 0.5–1.5 µm above the bottom wall and falls during the whole run: nothing is at rest).
fn wide_bed() -> State {
    small_bed([24, 24, 4])
}

fn no_gravity() -> DemParams {
    DemParams {
        gravity_m_per_s2: [0.0; 3],
        ..DemParams::default()
    }
}

fn zone_params() -> DemParams {
    DemParams {
        active_zone: true,
        // 1.5 × the probe base radius (0.3 mm).
        active_zone_radius_m: Some(4.5e-4),
        // No weight to scale with: 1 µN (bond strength 2 mN, probe force ~0.1 N).
        sleep_force_n: Some(1e-6),
        ..no_gravity()
    }
}

const WIDE_STEPS: u64 = 1500;

/// Holds the lowest clump layer fixed (kinematic, at rest); returns how many clumps it holds.
fn anchor_bottom_layer(st: &mut State) -> usize {
    let zmin = st
        .clumps
        .position_m
        .iter()
        .map(|x| x.z)
        .fold(f64::MAX, f64::min);
    let mut anchored = 0;
    for c in 0..st.clumps.len() {
        if st.clumps.position_m[c].z < zmin + 1e-5 {
            st.clumps.kinematic[c] = true;
            st.clumps.velocity_m_s[c] = nalgebra::Vector3::zeros();
            st.clumps.angular_velocity_rad_s[c] = nalgebra::Vector3::zeros();
            anchored += 1;
        }
    }
    anchored
}

/// The zoned run's probe force against the full model's, per step: the mean |F_z| of the full
/// model over the steps it touches [N], and the mean, std and largest |difference| [N]; and the
/// zoned run's energy imbalance [J].
struct ForceError {
    mean_f: f64,
    mean: f64,
    std: f64,
    max: f64,
    imbalance: f64,
}

fn force_error(full: &State, zoned: &State) -> ForceError {
    let ff: Vec<f64> = full.probe_log.iter().map(|s| s.force_n[2]).collect();
    let fz: Vec<f64> = zoned.probe_log.iter().map(|s| s.force_n[2]).collect();
    let nz: Vec<f64> = ff.iter().filter(|f| **f != 0.0).map(|f| f.abs()).collect();
    assert!(
        nz.len() > WIDE_STEPS as usize / 2,
        "probe barely touched the bed"
    );
    let mean_f = nz.iter().sum::<f64>() / nz.len() as f64;
    let d: Vec<f64> = fz.iter().zip(&ff).map(|(a, b)| a - b).collect();
    let n = d.len() as f64;
    let mean = d.iter().sum::<f64>() / n;
    let std = (d.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n).sqrt();
    let max = d.iter().map(|x| x.abs()).fold(0.0, f64::max);
    let e = &zoned.energy;
    ForceError {
        mean_f,
        mean,
        std,
        max,
        imbalance: (e.residual_j() - e.initial_residual_j).abs(),
    }
}

#[test]
fn zero_thresholds_or_infinite_radius_give_the_full_model_bit_for_bit() {
    let full = run(wide_bed(), &no_gravity(), WIDE_STEPS);
    let reference = digest(&full);
    // The same scene with the default zone settings does put clumps to sleep ...
    let zoned = run(wide_bed(), &zone_params(), WIDE_STEPS);
    assert!(zoned.sleep.sleep_events > 0);
    assert_ne!(digest(&zoned), reference);
    // ... and in the limits nobody sleeps and every bit equals the full model.
    for p in [
        DemParams {
            sleep_speed_m_per_s: Some(0.0),
            ..zone_params()
        },
        DemParams {
            sleep_force_n: Some(0.0),
            ..zone_params()
        },
        DemParams {
            active_zone_radius_m: Some(1e9),
            ..zone_params()
        },
    ] {
        let st = run(wide_bed(), &p, WIDE_STEPS);
        assert_eq!(st.sleep.sleep_events, 0);
        assert_eq!(digest(&st), reference);
        assert_eq!(st.energy, full.energy);
    }
}

/// Probe force error of the active zone on the wide bed, relative to the mean |Fz| of the full
/// model, and the energy budget. Measured (2026-12-13): mean −0.9 %, std 5.3 %, max 35 %
/// (ruptures of the bonded bed are chaotic: see docs/dem.md for the sensitivity floor);
/// tolerances 3 %, 10 %, 50 %.
#[test]
fn far_bed_sleeps_and_probe_force_stays_close_to_the_full_model() {
    let full = run(wide_bed(), &no_gravity(), WIDE_STEPS);
    let mut zoned = wide_bed();
    let mut solver = solver_at_old_step(&zoned, &zone_params());
    let mut asleep_steps = 0usize;
    for _ in 0..WIDE_STEPS {
        solver.step(&mut zoned).unwrap();
        asleep_steps += zoned.sleep.asleep_count;
    }
    let nc = zoned.clumps.len();
    let mean_asleep = asleep_steps as f64 / WIDE_STEPS as f64;
    let ForceError {
        mean_f,
        mean,
        std,
        max,
        imbalance,
    } = force_error(&full, &zoned);
    let e = &zoned.energy;
    eprintln!(
        "mean asleep {mean_asleep:.0}, at the end {} of {nc} (events {} sleeps, {} wakes); force error mean {:.2e} std {:.2e} max {:.2e} of mean |F| {mean_f:.3e} N; energy imbalance {:.2e} of probe work, frozen kinetic {:.2e} J",
        zoned.sleep.asleep_count,
        zoned.sleep.sleep_events,
        zoned.sleep.wake_events,
        mean / mean_f,
        std / mean_f,
        max / mean_f,
        imbalance / e.probe_work_j,
        e.frozen_kinetic_j
    );
    // The probe's stress wave crosses the bed in ~100 steps and wakes it; clumps fall asleep
    // before it arrives and again once calm (measured: 485 sleeps, mean 12 of 576 asleep).
    assert!(zoned.sleep.sleep_events > 100 && mean_asleep > 1.0);
    assert!(mean.abs() < 0.03 * mean_f);
    assert!(std < 0.1 * mean_f);
    assert!(max < 0.5 * mean_f);
    assert!(imbalance < 0.02 * e.probe_work_j);
}

#[test]
fn a_sleeping_bed_is_woken_by_a_dropped_sphere() {
    let mut st = small_bed([12, 12, 4]);
    st.probe = None;
    let nc = st.clumps.len();
    // A sphere moving down at 0.5 m/s, 2 µm above the middle of the bed (arrives after ~200
    // steps of 2e-8 s, once the bed sleeps).
    let top = st
        .spheres
        .position_m
        .iter()
        .map(|x| x.z)
        .fold(f64::MIN, f64::max);
    let r = 5e-5;
    let x0 = st.spheres.position_m[0].x + 5.0 * 2.0 * r;
    let spec = snowpen_dem::ClumpSpec::sphere([x0, x0, top + 2.0 * r + 2e-6], r, 917.0)
        .with_velocity([0.0, 0.0, -0.5], [0.0; 3]);
    let drop = st.add_clump(&spec).unwrap() as usize;
    let p = DemParams {
        sleep_speed_m_per_s: Some(1e-3),
        time_step_s: Some(2e-8),
        ..zone_params()
    };
    let mut s = Solver::new(&p.check().unwrap());
    s.run(&mut st, 100).unwrap();
    // The whole bed sleeps; the falling sphere does not.
    assert_eq!(st.sleep.asleep_count, nc);
    assert!(!st.sleep.asleep[drop]);
    assert_eq!(st.sleep.wake_events, 0);
    let z_at_sleep: Vec<f64> = st.clumps.position_m.iter().map(|x| x.z).collect();
    s.run(&mut st, 600).unwrap();
    assert!(st.sleep.wake_events > 0, "nobody woke up");
    // The clumps under the impact moved, and the bed stopped the sphere (it did not pass
    // through sleeping grains).
    let moved = (0..nc)
        .filter(|&c| (st.clumps.position_m[c].z - z_at_sleep[c]).abs() > 1e-12)
        .count();
    eprintln!(
        "after the drop: {} wakes, {moved} clumps moved, sphere vz {:e} m/s, z − top {:e} m",
        st.sleep.wake_events,
        st.clumps.velocity_m_s[drop].z,
        st.clumps.position_m[drop].z - top
    );
    assert!(moved > 0);
    assert!(st.clumps.velocity_m_s[drop].z > -0.25);
    assert!(st.clumps.position_m[drop].z > top + r);
}

#[test]
fn same_bits_with_one_and_two_threads_with_the_zone_on() {
    let go = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                // The default step (this session's estimate and its checks).
                let mut st = wide_bed();
                let mut s = Solver::new(&zone_params().check().unwrap());
                s.run(&mut st, 800).unwrap();
                st
            })
    };
    let a = go(1);
    let b = go(2);
    assert!(a.sleep.sleep_events > 0);
    assert!(a == b);
}

/// Runs `st` for `steps` with the zone's work lists and with every clump and contact visited.
fn lists_and_visit_all(st: &State, p: &DemParams, steps: u64) -> (State, State) {
    let go = |visit_all: bool| {
        let mut st = st.clone();
        let mut s = solver_at_old_step(&st, p);
        s.set_zone_visit_all(visit_all);
        s.run(&mut st, steps).unwrap();
        st
    };
    (go(false), go(true))
}

/// The work lists (a step costs in proportion to the awake part) change nothing the zone
/// decides: the same trajectory bit for bit as visiting every clump and contact, the same sleep
/// and wake events; the energy sums only in another order.
fn assert_same_run(lists: &State, all: &State) {
    eprintln!(
        "sleeps {} wakes {} sphere updates {}",
        lists.sleep.sleep_events, lists.sleep.wake_events, lists.sleep.sphere_updates
    );
    assert!(lists.sleep.sleep_events > 0 && lists.sleep.wake_events > 0);
    assert_eq!(digest(lists), digest(all));
    assert_eq!(lists.sleep, all.sleep);
    assert_eq!(lists.bond_breaks, all.bond_breaks);
    for (w1, w2) in lists.walls.iter().zip(&all.walls) {
        for d in 0..3 {
            let scale = w2.force_n.iter().map(|x| x.abs()).fold(1e-30, f64::max);
            assert!((w1.force_n[d] - w2.force_n[d]).abs() <= 1e-9 * scale);
        }
    }
    let (a, b) = (&lists.energy, &all.energy);
    let scale = b.elastic_j.abs() + b.kinetic_j.abs() + b.probe_work_j.abs() + 1e-30;
    eprintln!(
        "elastic {:e} vs {:e} J, residual {:e} vs {:e} J",
        a.elastic_j,
        b.elastic_j,
        a.residual_j(),
        b.residual_j()
    );
    assert!((a.elastic_j - b.elastic_j).abs() <= 1e-9 * scale);
    assert!((a.residual_j() - b.residual_j()).abs() <= 1e-9 * scale);
}

#[test]
fn work_lists_give_the_visit_all_trajectory_bit_for_bit() {
    let (lists, all) = lists_and_visit_all(&wide_bed(), &zone_params(), WIDE_STEPS);
    assert_same_run(&lists, &all);
    // Sleepers were skipped: fewer sphere updates than spheres × steps.
    let ns = lists.spheres.len() as u64;
    assert!(lists.sleep.sphere_updates < ns * WIDE_STEPS);
    assert!(lists.sleep.sphere_updates > 0);
}

#[test]
fn work_lists_with_an_anchored_bottom() {
    // The lowest clump layer held fixed (kinematic, at rest): its contacts with sleepers are
    // frozen too.
    let mut st = wide_bed();
    let anchored = anchor_bottom_layer(&mut st);
    assert!(anchored > 10);
    let (lists, all) = lists_and_visit_all(&st, &zone_params(), WIDE_STEPS);
    assert_same_run(&lists, &all);
}

// ---------------------------------------------------------------------------------------------
// The displacement rule (`sleep_displacement_m`).

fn displacement_params(d: f64) -> DemParams {
    DemParams {
        active_zone: true,
        active_zone_radius_m: Some(4.5e-4),
        sleep_displacement_m: Some(d),
        ..no_gravity()
    }
}

/// 12×12×4 bed under gravity, no probe, its bottom layer anchored (kinematic, at rest), and four
/// clumps made 10⁴ times lighter: they set the critical step, so that the other clumps' own
/// periods are long against a step (as in the run-2 packing, where light fragments set the
/// step). Released force-free, the heavy clumps start to fall and are caught by their bonds.
fn hanging_bed_with_light_clumps() -> State {
    let mut st = small_bed([12, 12, 4]);
    st.probe = None;
    anchor_bottom_layer(&mut st);
    let nc = st.clumps.len();
    for c in [nc - 1, nc - 7, nc - 20, nc - 33] {
        st.clumps.mass_kg[c] *= 1e-4;
        st.clumps.principal_inertia_kg_m2[c] *= 1e-4;
    }
    st
}

/// Dynamic clumps asleep after `t_s` of simulated time.
fn asleep_after(st: &State, p: &DemParams, t_s: f64) -> (usize, f64) {
    let mut st = st.clone();
    let mut s = Solver::new(&p.check().unwrap());
    while st.time_s < t_s {
        s.step(&mut st).unwrap();
    }
    (st.sleep.asleep_count, st.time_step_s)
}

/// Why the zone hardly slept in run 2 with mass scaling (docs/dem.md): the force rule's calm test
/// passes a clump whose load is below the force threshold and whose speed is below the speed
/// threshold for `sleep_steps` steps in a row. A clump released under gravity and not yet held by
/// its bonds gains g·t: whether it is still slow after 50 steps depends on the step, which mass
/// scaling ×2 doubles (the clumps it does not scale are not slowed down). Here, with the speed
/// threshold 1.5 × g·50·Δt₀, every dynamic clump sleeps at Δt₀ and none with mass scaling.
/// The displacement rule measures the clump's vibration amplitude, which is conserved along the
/// motion: the same clumps sleep with and without mass scaling.
#[test]
fn displacement_rule_sleep_does_not_depend_on_mass_scaling() {
    let st = hanging_bed_with_light_clumps();
    let dynamic = st.clumps.kinematic.iter().filter(|k| !**k).count();
    let mut probe = st.clone();
    Solver::new(&DemParams::default().check().unwrap())
        .prepare(&mut probe)
        .unwrap();
    let dt0 = probe.time_step_s;
    let t_end = 400.0 * dt0;
    let ms = |p: DemParams| DemParams {
        mass_scaling_step_factor: Some(2.0),
        ..p
    };
    let force = DemParams {
        active_zone: true,
        sleep_force_n: Some(1e-6),
        sleep_speed_m_per_s: Some(1.5 * 9.81 * 50.0 * dt0),
        ..DemParams::default()
    };
    let (plain, dt_plain) = asleep_after(&st, &force, t_end);
    let (scaled, dt_scaled) = asleep_after(&st, &ms(force.clone()), t_end);
    eprintln!(
        "force rule: {plain} of {dynamic} asleep at dt {dt_plain:e} s, {scaled} with mass scaling (dt {dt_scaled:e} s)"
    );
    assert!(dt_scaled > 1.9 * dt_plain);
    assert_eq!(plain, dynamic);
    assert_eq!(scaled, 0);
    for d in [1e-13, 1e-12] {
        let disp = DemParams {
            active_zone: true,
            sleep_displacement_m: Some(d),
            ..DemParams::default()
        };
        let (plain, _) = asleep_after(&st, &disp, t_end);
        let (scaled, _) = asleep_after(&st, &ms(disp), t_end);
        eprintln!("displacement rule {d:e} m: {plain} asleep, {scaled} with mass scaling");
        assert!(plain > dynamic / 2);
        assert_eq!(plain, scaled);
    }
}

#[test]
fn displacement_rule_parameters_are_checked() {
    for d in [-1e-9, f64::NAN, f64::INFINITY] {
        let p = DemParams {
            sleep_displacement_m: Some(d),
            ..DemParams::default()
        };
        assert!(p.check().is_err(), "{d} accepted");
    }
    let both = DemParams {
        sleep_displacement_m: Some(1e-9),
        sleep_force_n: Some(1e-6),
        ..DemParams::default()
    };
    let e = both.check().unwrap_err().to_string();
    assert!(
        e.contains("sleep_force_n") && e.contains("sleep_displacement_m"),
        "{e}"
    );
}

#[test]
fn displacement_rule_off_or_in_its_limits_gives_the_full_model_bit_for_bit() {
    // Off (None) with the zone off: the pre-change digest.
    let p = DemParams {
        sleep_displacement_m: Some(1e-9),
        ..DemParams::default()
    };
    let st = run(small_bed([12, 12, 6]), &p, 400);
    assert_eq!(digest(&st), BASELINE_DIGEST);
    // On, with a zero speed cap or an infinite radius: nobody sleeps.
    let full = run(wide_bed(), &no_gravity(), WIDE_STEPS);
    let zoned = run(wide_bed(), &displacement_params(1e-9), WIDE_STEPS);
    assert!(zoned.sleep.sleep_events > 0);
    assert_ne!(digest(&zoned), digest(&full));
    for p in [
        DemParams {
            sleep_speed_m_per_s: Some(0.0),
            ..displacement_params(1e-9)
        },
        DemParams {
            active_zone_radius_m: Some(1e9),
            ..displacement_params(1e-9)
        },
    ] {
        let st = run(wide_bed(), &p, WIDE_STEPS);
        assert_eq!(st.sleep.sleep_events, 0);
        assert_eq!(digest(&st), digest(&full));
        assert_eq!(st.energy, full.energy);
    }
}

#[test]
fn displacement_rule_work_lists_give_the_visit_all_trajectory_bit_for_bit() {
    let (lists, all) = lists_and_visit_all(&wide_bed(), &displacement_params(1e-9), WIDE_STEPS);
    assert_same_run(&lists, &all);
    let ns = lists.spheres.len() as u64;
    assert!(lists.sleep.sphere_updates < ns * WIDE_STEPS);
    // Under gravity with the bottom layer anchored.
    let mut st = wide_bed();
    anchor_bottom_layer(&mut st);
    let p = DemParams {
        gravity_m_per_s2: [0.0, 0.0, -9.81],
        ..displacement_params(1e-11)
    };
    let (lists, all) = lists_and_visit_all(&st, &p, WIDE_STEPS);
    assert_same_run(&lists, &all);
}

#[test]
fn displacement_rule_same_bits_with_one_and_two_threads() {
    let go = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let mut st = wide_bed();
                let mut s = Solver::new(&displacement_params(1e-9).check().unwrap());
                s.run(&mut st, 800).unwrap();
                st
            })
    };
    let a = go(1);
    let b = go(2);
    assert!(a.sleep.sleep_events > 0 && a.sleep.wake_events > 0);
    assert!(a == b);
}

/// Probe-force error of the displacement rule on the wide bed against the full model, and the
/// energy budget (as `far_bed_sleeps_and_probe_force_stays_close_to_the_full_model`).
#[test]
fn displacement_rule_far_bed_force_error_and_energy_budget() {
    let full = run(wide_bed(), &no_gravity(), WIDE_STEPS);
    let zoned = run(wide_bed(), &displacement_params(1e-9), WIDE_STEPS);
    let ForceError {
        mean_f,
        mean,
        std,
        max,
        imbalance,
    } = force_error(&full, &zoned);
    let e = &zoned.energy;
    eprintln!(
        "sleeps {} wakes {} updates {:.3} of full; force error mean {:.2e} std {:.2e} max {:.2e} of mean |F|; energy imbalance {:.2e} of probe work",
        zoned.sleep.sleep_events,
        zoned.sleep.wake_events,
        zoned.sleep.sphere_updates as f64 / (zoned.spheres.len() as u64 * WIDE_STEPS) as f64,
        mean / mean_f,
        std / mean_f,
        max / mean_f,
        imbalance / e.probe_work_j,
    );
    assert!(zoned.sleep.sleep_events > 100);
    assert!(mean.abs() < 0.03 * mean_f);
    assert!(std < 0.1 * mean_f);
    assert!(max < 0.5 * mean_f);
    assert!(imbalance < 0.02 * e.probe_work_j);
}
