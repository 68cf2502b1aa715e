//! Lateral periodic boundaries (x and y): seam collisions against the same collision inside a
//! non-periodic cell, bonds across the seam, broad phase against a brute-force image search,
//! momentum conservation, thread determinism, checkpoints and refused configurations.

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use snowpen_dem::broadphase::{brute_force_pairs_periodic, CellGrid};
use snowpen_dem::testbed::{bonded_bed, BedSpec};
use snowpen_dem::{
    BondSpec, BreakMode, ClumpSpec, DemParams, PeriodicCell, Probe, Solver, State, Wall,
    FLAG_ACTIVE, V3,
};
use std::f64::consts::PI;

mod common;
use common::{mass, E, R, RHO};

/// The shared parameters with this file's friction.
fn params(damping: f64) -> DemParams {
    common::params(damping, 0.3)
}

/// Two spheres approaching along the unit direction `u` (in the xy plane) so that they meet at
/// `meet`; with `cell`, sphere A is placed at its image across the seam. Returns per step the
/// force on sphere A and the branch vector A→B (minimum image), and the final state.
fn seam_collision(meet: V3, cell: Option<PeriodicCell>) -> (Vec<(V3, V3)>, State) {
    let v = 0.1;
    let u = V3::new(30f64.to_radians().cos(), 30f64.to_radians().sin(), 0.0);
    let off = (R + 0.0005 * R) * u;
    let mut xa = meet - off;
    let xb = meet + off;
    if let Some(c) = &cell {
        // A's primary image lies across both seams from B.
        xa = c.wrap(&xa);
    }
    let mut st = State::new();
    if let Some(c) = cell {
        st.set_periodic_cell(c).unwrap();
    }
    // Oblique spin so friction and the shear history take part.
    st.add_clump(
        &ClumpSpec::sphere(xa.into(), R, RHO).with_velocity((v * u).into(), [0.0, 0.0, 40.0]),
    )
    .unwrap();
    st.add_clump(
        &ClumpSpec::sphere(xb.into(), R, RHO)
            .with_velocity((-v * u + V3::new(0.0, 0.0, 0.01)).into(), [0.0; 3]),
    )
    .unwrap();
    let m_star = mass() / 2.0;
    let tc = PI * (m_star / (E * R)).sqrt();
    let p = DemParams {
        time_step_s: Some(tc / 200.0),
        ..params(0.0)
    }
    .check()
    .unwrap();
    let mut s = Solver::new(&p);
    let mut hist = Vec::new();
    for _ in 0..800 {
        s.step(&mut st).unwrap();
        let img = st
            .periodic
            .map(|c| c.minimum_image(st.spheres.position_m[1] - st.spheres.position_m[0]));
        let d = img.unwrap_or(st.spheres.position_m[1] - st.spheres.position_m[0]);
        hist.push((st.clumps.force_n[0], d));
    }
    (hist, st)
}

/// (a) A collision across the x and y seams (at the cell corner) follows the same force and
/// relative-position history as the same collision in the middle of a non-periodic domain.
#[test]
fn collision_across_the_seam_equals_the_same_collision_without_cell() {
    let l = 20.0 * R;
    let cell = PeriodicCell::new([l, 1.5 * l], [0.0, 0.0]).unwrap();
    let (per, st_p) = seam_collision(V3::new(0.0, 0.0, 0.0), Some(cell));
    let (refr, st_r) = seam_collision(V3::new(0.5 * l, 0.75 * l, 0.0), None);
    // The periodic pair really sits across both seams.
    let raw = st_p.spheres.position_m[1] - st_p.spheres.position_m[0];
    assert!(raw.x.abs() > 0.5 * l && raw.y.abs() > 0.75 * l, "{raw}");
    let fmax = refr.iter().map(|(f, _)| f.norm()).fold(0.0, f64::max);
    assert!(fmax > 0.0);
    let (mut df, mut dd) = (0.0f64, 0.0f64);
    for ((fp, dp), (fr, drf)) in per.iter().zip(&refr) {
        df = df.max((fp - fr).norm());
        dd = dd.max((dp - drf).norm());
    }
    eprintln!(
        "seam collision: max |ΔF| = {:.3e} of {fmax:.3e} N, max |Δd| = {dd:.3e} m",
        df
    );
    // Round-off only: the periodic run integrates positions near |x| ≈ L instead of L/2 (ulp
    // 3.5e-18 m instead of 1.7e-18 m), which accumulates to ~1e-15 m over the 800 steps
    // (measured 1.4e-15 m, ΔF/F = 2e-9 at kn = 1e6 N/m).
    assert!(df <= 1e-8 * fmax, "force histories differ by {df} N");
    assert!(dd <= 1e-11 * R, "branch vectors differ by {dd} m");
    // Independent check: elastic (λ = 0) → relative normal speed reversed, momentum conserved.
    let p0 = mass() * (st_p.clumps.velocity_m_s[0] + st_p.clumps.velocity_m_s[1]);
    let pr = mass() * (st_r.clumps.velocity_m_s[0] + st_r.clumps.velocity_m_s[1]);
    let p_init = mass() * V3::new(0.0, 0.0, 0.01);
    assert!(
        (p0 - p_init).norm() < 1e-12 * mass() * 0.1 && (pr - p_init).norm() < 1e-12 * mass() * 0.1
    );
}

/// The probe pushing on a sphere whose centre lies across the seam from the probe axis gets
/// the same force history as the same configuration without a cell.
#[test]
fn probe_contact_across_the_seam_equals_the_non_periodic_one() {
    let l = 12.0 * R;
    let run = |periodic: bool| {
        let mut st = State::new();
        let x = if periodic {
            st.set_periodic_cell(PeriodicCell::new([l, l], [0.0, 0.0]).unwrap())
                .unwrap();
            l - 0.3 * R
        } else {
            -0.3 * R
        };
        st.add_clump(&ClumpSpec::sphere([x, 0.5 * l, 0.0], R, RHO))
            .unwrap();
        st.add_wall(Wall::fixed([0.0, 0.0, -R], [0.0, 0.0, 1.0]))
            .unwrap();
        st.set_probe(Probe::smp_like(
            [0.0, 0.5 * l, R + 1e-6],
            [0.0, 0.0, -0.05],
            2.0 * R,
            R,
            1e-6,
        ))
        .unwrap();
        let mut s = Solver::new(&params(0.2).check().unwrap());
        s.run(&mut st, 3000).unwrap();
        st
    };
    let (a, b) = (run(true), run(false));
    let fa: Vec<[f64; 3]> = a.probe_log.iter().map(|s| s.force_n).collect();
    let fb: Vec<[f64; 3]> = b.probe_log.iter().map(|s| s.force_n).collect();
    let fmax = fb.iter().map(|f| f[2].abs()).fold(0.0, f64::max);
    assert!(
        fmax > 0.0 && fb.iter().any(|f| f[0] != 0.0),
        "the probe must touch the sphere off axis"
    );
    let diff = fa
        .iter()
        .zip(&fb)
        .map(|(x, y)| (V3::from(*x) - V3::from(*y)).norm())
        .fold(0.0, f64::max);
    eprintln!("probe across seam: max |ΔF| = {diff:.3e} of {fmax:.3e} N");
    assert!(diff <= 1e-9 * fmax, "{diff}");
}

/// Two kinematic spheres bonded across the x seam: A at x = L − R/2, B at x = 1.5 R − δ.
fn seam_pair(v_b: f64) -> (State, f64) {
    let l = 10.0 * R;
    let delta = 1e-7;
    let mut st = State::new();
    st.set_periodic_cell(PeriodicCell::new([l, l], [0.0, 0.0]).unwrap())
        .unwrap();
    st.add_clump(&ClumpSpec::sphere([l - 0.5 * R, 0.5 * l, 0.0], R, RHO).kinematic())
        .unwrap();
    st.add_clump(
        &ClumpSpec::sphere([1.5 * R - delta, 0.5 * l, 0.0], R, RHO)
            .with_velocity([v_b, 0.0, 0.0], [0.0; 3])
            .kinematic(),
    )
    .unwrap();
    (st, delta)
}

/// (b) A bond straddling the seam is force-free at rest and breaks in tension at a_n.
#[test]
fn bond_across_the_seam_is_force_free_and_breaks_at_the_analytic_force() {
    let a_n = 0.05;
    let bond = BondSpec {
        sphere_a: 0,
        sphere_b: 1,
        normal_strength_n: a_n,
        shear_strength_n: a_n,
    };
    let dt = 1e-7;
    let p = DemParams {
        time_step_s: Some(dt),
        ..params(0.0)
    }
    .check()
    .unwrap();
    // At rest: exactly zero force, reference overlap = the minimum-image overlap δ.
    let (mut st, delta) = seam_pair(0.0);
    st.add_bonds(&[bond]).unwrap();
    let u_ref = st.contacts.state[0].reference_overlap_m;
    assert!(
        (u_ref - delta).abs() < 1e-15,
        "reference overlap {u_ref} vs {delta}"
    );
    let mut s = Solver::new(&p);
    for _ in 0..200 {
        s.step(&mut st).unwrap();
        assert_eq!(st.clumps.force_n[0], V3::zeros());
        assert_eq!(st.clumps.force_n[1], V3::zeros());
    }
    assert_eq!(st.contacts.bonded_count(), 1);
    // Pulled apart across the seam at v: F = kn·u until u = a_n / kn, then a tension break.
    let v = 1e-3;
    let (mut st, _) = seam_pair(v);
    st.add_bonds(&[bond]).unwrap();
    let mut s = Solver::new(&p);
    let kn = E * R;
    let mut broke_at = None;
    for k in 0..100_000u64 {
        s.step(&mut st).unwrap();
        let f = st.clumps.force_n[0].x;
        if st.bond_breaks.is_empty() {
            let ext = v * dt * k as f64;
            assert!(
                (f - kn * ext).abs() <= 1e-9 * a_n + 1e-6 * kn * ext,
                "step {k}: {f}"
            );
        } else {
            broke_at = Some(k);
            assert_eq!(f, 0.0);
            break;
        }
    }
    let ext = v * dt * broke_at.expect("bond never broke") as f64;
    assert!(
        (ext - a_n / kn).abs() <= 1.01 * v * dt,
        "{ext} vs {}",
        a_n / kn
    );
    assert_eq!(st.bond_breaks[0].mode, BreakMode::Tension);
    assert!((-st.bond_breaks[0].normal_force_n - a_n).abs() <= 1.01 * kn * v * dt);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    /// (c) Periodic cell grid = brute-force search over the 3 × 3 lateral images, on random
    /// unwrapped positions (−L … 2L) with clumps straddling the seams, including grids with
    /// 1 or 2 cells per period.
    #[test]
    fn periodic_broad_phase_equals_brute_force(
        n in 1usize..250,
        seed in 0u64..1_000_000,
        lx in 6.0f64..20.0,
        ly in 6.0f64..20.0,
        skin in 0.0f64..0.5,
        clump_size in 1u32..4,
        coarse in 0usize..3,
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let cell = PeriodicCell::new([lx, ly], [0.0, 0.0]).unwrap();
        let mut pos = Vec::with_capacity(n);
        let mut centre = V3::zeros();
        for k in 0..n {
            if (k as u32).is_multiple_of(clump_size) {
                centre = V3::new(rng.gen_range(-lx..2.0 * lx), rng.gen_range(-ly..2.0 * ly), rng.gen_range(0.0..4.0));
            }
            pos.push(centre + V3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)));
        }
        let radius: Vec<f64> = (0..n).map(|_| rng.gen_range(0.1..1.0)).collect();
        let clump: Vec<u32> = (0..n as u32).map(|i| i / clump_size).collect();
        let rmax = radius.iter().cloned().fold(0.0, f64::max);
        // coarse 1 / 2: cells of 0.4 / 0.6 of the shorter period → 2 / 1 cells per period.
        let min_cell = (2.0 * rmax + skin).max([0.0, 0.4, 0.6][coarse] * lx.min(ly));
        let mut grid = CellGrid::default();
        grid.build_periodic(&pos, min_cell, Some(&cell));
        let mut got = Vec::new();
        grid.candidate_pairs(&pos, &radius, &clump, skin, &mut got);
        let want = brute_force_pairs_periodic(&pos, &radius, &clump, skin, &cell);
        prop_assert_eq!(got, want);
    }
}

fn periodic_bed(sites: [usize; 3]) -> (State, BedSpec) {
    let spec = BedSpec {
        sites,
        periodic_xy: true,
        ..BedSpec::default()
    };
    let (st, nb) = bonded_bed(&spec).unwrap();
    assert!(nb > 0);
    (st, spec)
}

/// Active contacts whose spheres are more than half a period apart in raw coordinates (they
/// interact through the seam).
fn seam_contacts(st: &State) -> usize {
    let c = st.periodic.unwrap();
    (0..st.contacts.len())
        .filter(|&k| st.contacts.state[k].flags & FLAG_ACTIVE != 0)
        .filter(|&k| {
            let d = st.spheres.position_m[st.contacts.body2[k] as usize]
                - st.spheres.position_m[st.contacts.body1[k] as usize];
            d.x.abs() > 0.5 * c.length_m[0] || d.y.abs() > 0.5 * c.length_m[1]
        })
        .count()
}

/// (d) No walls, no gravity, no damping, no probe: the total linear momentum of a periodic
/// bonded bed shaken with random velocities (bonds breaking, seam contacts) stays at its initial
/// value to round-off.
#[test]
fn linear_momentum_is_conserved_in_a_periodic_bed() {
    let (mut st, _) = periodic_bed([8, 8, 4]);
    st.walls.clear();
    st.probe = None;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let drift = V3::new(0.3, -0.2, 0.1);
    for c in 0..st.clumps.len() {
        let v = drift
            + V3::new(
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-3.0..3.0),
            );
        st.clumps.velocity_m_s[c] = v;
        let (a, b) = (
            st.clumps.first_sphere[c] as usize,
            st.clumps.first_sphere[c + 1] as usize,
        );
        for s in a..b {
            st.spheres.velocity_m_s[s] = v;
        }
    }
    let momentum = |st: &State| -> (V3, f64) {
        let mut p = V3::zeros();
        let mut scale = 0.0;
        for c in 0..st.clumps.len() {
            p += st.clumps.mass_kg[c] * st.clumps.velocity_m_s[c];
            scale += st.clumps.mass_kg[c] * st.clumps.velocity_m_s[c].norm();
        }
        (p, scale)
    };
    let (p0, scale) = momentum(&st);
    let p = DemParams {
        damping: 0.0,
        gravity_m_per_s2: [0.0; 3],
        watchdog_max_speed_m_per_s: Some(100.0),
        ..DemParams::default()
    }
    .check()
    .unwrap();
    let mut s = Solver::new(&p);
    let mut worst = 0.0f64;
    let mut seam_max = 0;
    for k in 0..800 {
        s.step(&mut st).unwrap();
        let (pk, _) = momentum(&st);
        worst = worst.max((pk - p0).norm());
        if k % 100 == 0 {
            seam_max = seam_max.max(seam_contacts(&st));
        }
    }
    eprintln!(
        "periodic bed momentum: max |ΔP| = {worst:.3e} of Σ m|v| = {scale:.3e}; {} breaks, {seam_max} seam contacts",
        st.bond_breaks.len()
    );
    assert!(st.bond_breaks.len() > 10, "the shaking must break bonds");
    assert!(seam_max > 10, "seam contacts must take part");
    assert!(worst <= 1e-13 * scale, "momentum drift {worst} of {scale}");
}

fn pushed_periodic_bed() -> State {
    let (mut st, spec) = periodic_bed([12, 12, 6]);
    let a = 2.0 * spec.radius_m * spec.spacing_fraction;
    if let Some(p) = st.probe.as_mut() {
        p.tip_position_m.x -= 0.5 * a;
        p.tip_position_m.y -= 0.5 * a;
        p.velocity_m_s.z = -2.0;
    }
    st
}

/// (e) Same bits with one and two threads on a periodic bed under the probe.
#[test]
fn periodic_bed_same_bits_with_one_and_two_threads() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut st = pushed_periodic_bed();
            let mut s = Solver::new(&DemParams::default().check().unwrap());
            s.run(&mut st, 400).unwrap();
            st
        })
    };
    let a = run(1);
    let b = run(2);
    assert!(seam_contacts(&a) > 50);
    assert!(!a.bond_breaks.is_empty(), "the probe must break bonds");
    assert!(a.probe_log.iter().any(|s| s.force_n[2] > 0.0));
    assert_eq!(a, b);
    assert_eq!(a.to_json().unwrap(), b.to_json().unwrap());
}

/// (f) A periodic checkpoint round-trips exactly and a restarted run continues bit for bit;
/// a non-periodic checkpoint carries no `periodic` key (unchanged format).
#[test]
fn periodic_checkpoint_round_trip_and_restart() {
    let p = DemParams::default().check().unwrap();
    let mut st = pushed_periodic_bed();
    let mut s = Solver::new(&p);
    s.run(&mut st, 150).unwrap();
    let json = st.to_json().unwrap();
    assert!(json.contains("\"periodic\""));
    let mut restored = State::from_json(&json).unwrap();
    assert_eq!(restored, st);
    assert_eq!(restored.periodic, st.periodic);
    s.run(&mut st, 150).unwrap();
    let mut s2 = Solver::new(&p);
    s2.run(&mut restored, 150).unwrap();
    assert_eq!(restored, st);
    // Without a cell the JSON is the pre-periodic format and loads back as None.
    let (plain, _) = bonded_bed(&BedSpec {
        sites: [4, 4, 2],
        ..BedSpec::default()
    })
    .unwrap();
    let j = plain.to_json().unwrap();
    assert!(!j.contains("periodic"));
    assert_eq!(State::from_json(&j).unwrap().periodic, None);
}

/// (g) Clear errors: a cell too short for the spheres or the probe, side walls in a periodic
/// direction (either order), bonds created before the cell.
#[test]
fn periodic_cell_refusals_name_the_cause() {
    let p = params(0.0).check().unwrap();
    let two = |l: f64| {
        let mut st = State::new();
        st.set_periodic_cell(PeriodicCell::new([l, 20.0 * R], [0.0, 0.0]).unwrap())
            .unwrap();
        st.add_clump(&ClumpSpec::sphere([0.0, 0.0, 0.0], R, RHO))
            .unwrap();
        st.add_clump(&ClumpSpec::sphere([2.5 * R, 0.0, 0.0], R, RHO))
            .unwrap();
        st
    };
    // Skin 0.2 R → the period along x must exceed 2 (2 R + 0.2 R) = 4.4 R.
    let e = Solver::new(&p)
        .prepare(&mut two(4.3 * R))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("periodic cell") && e.contains("along x") && e.contains("4.4"),
        "{e}"
    );
    assert!(Solver::new(&p).prepare(&mut two(4.5 * R)).is_ok());
    // The probe: 2 (r_probe + R + skin) = 2 (3 R + R + 0.2 R) = 8.4 R.
    let mut st = two(8.0 * R);
    st.set_probe(Probe::smp_like(
        [0.0, 0.0, 2.0 * R],
        [0.0, 0.0, -0.01],
        3.0 * R,
        R,
        1e-6,
    ))
    .unwrap();
    let e = Solver::new(&p).prepare(&mut st).unwrap_err().to_string();
    assert!(e.contains("probe base radius") && e.contains("8.4"), "{e}");
    // Side walls.
    let mut st = two(10.0 * R);
    assert!(st
        .add_wall(Wall::fixed([0.0, 0.0, -R], [0.0, 0.0, 1.0]))
        .is_ok());
    let e = st
        .add_wall(Wall::fixed([0.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
        .unwrap_err()
        .to_string();
    assert!(e.contains("wall") && e.contains("periodic"), "{e}");
    let mut st = State::new();
    st.add_wall(Wall::fixed([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]))
        .unwrap();
    let e = st
        .set_periodic_cell(PeriodicCell::new([1.0, 1.0], [0.0, 0.0]).unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("wall #0") && e.contains("periodic"), "{e}");
    // Side wall slipped in through the public field: refused at prepare.
    let mut st = two(10.0 * R);
    st.walls.push(Wall::fixed([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]));
    assert!(Solver::new(&p).prepare(&mut st).is_err());
    // Bonds first, cell later.
    let mut st = State::new();
    st.add_clump(&ClumpSpec::sphere([0.0, 0.0, 0.0], R, RHO))
        .unwrap();
    st.add_clump(&ClumpSpec::sphere([2.0 * R, 0.0, 0.0], R, RHO))
        .unwrap();
    st.add_bonds(&[BondSpec {
        sphere_a: 0,
        sphere_b: 1,
        normal_strength_n: 1.0,
        shear_strength_n: 1.0,
    }])
    .unwrap();
    let e = st
        .set_periodic_cell(PeriodicCell::new([1.0, 1.0], [0.0, 0.0]).unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("before State::add_bonds"), "{e}");
    // Bad lengths.
    let e = PeriodicCell::new([-1.0, 1.0], [0.0, 0.0])
        .unwrap_err()
        .to_string();
    assert!(e.contains("length_m[0]"), "{e}");
}
