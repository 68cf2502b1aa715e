//! Shear objectivity (science.md §8 case 13), determinism across thread counts, bit-exact
//! restart, probe distance and broad phase against brute force.
#![allow(clippy::needless_range_loop)]

use nalgebra::{UnitQuaternion, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use snowpen_dem::broadphase::{brute_force_pairs, CellGrid};
use snowpen_dem::testbed::{bonded_bed, BedSpec};
use snowpen_dem::{BondSpec, ClumpSpec, DemParams, KernelIsa, Probe, Solver, State, V3};

const R: f64 = 1e-3;

/// Place kinematic clump `c` (one sphere) at `x` with velocity `v` and spin `w`.
fn set_pose(st: &mut State, c: usize, x: V3, v: V3, w: V3) {
    st.clumps.position_m[c] = x;
    st.clumps.velocity_m_s[c] = v;
    st.clumps.angular_velocity_rad_s[c] = w;
    st.spheres.position_m[c] = x;
    st.spheres.velocity_m_s[c] = v;
}

struct Pair {
    st: State,
    solver: Solver,
    dt: f64,
    /// Current positions of the two sphere centres.
    x: [V3; 2],
}

impl Pair {
    fn new() -> Self {
        let mut st = State::new();
        for x in [0.0, 2.0 * R] {
            st.add_clump(&ClumpSpec::sphere([x, 0.0, 0.0], R, 917.0).kinematic())
                .unwrap();
        }
        st.add_bonds(&[BondSpec {
            sphere_a: 0,
            sphere_b: 1,
            normal_strength_n: 1e9,
            shear_strength_n: 1e9,
        }])
        .unwrap();
        let dt = 1e-7;
        let p = DemParams {
            gravity_m_per_s2: [0.0; 3],
            time_step_s: Some(dt),
            ..DemParams::default()
        }
        .check()
        .unwrap();
        Pair {
            st,
            solver: Solver::new(&p),
            dt,
            x: [V3::zeros(), V3::new(2.0 * R, 0.0, 0.0)],
        }
    }
    /// Translate sphere 1 by `d` over `n` steps.
    fn translate(&mut self, d: V3, n: usize) {
        let v = d / (n as f64 * self.dt);
        for _ in 0..n {
            let x1 = self.x[1];
            set_pose(&mut self.st, 0, self.x[0], V3::zeros(), V3::zeros());
            set_pose(&mut self.st, 1, x1, v, V3::zeros());
            self.solver.step(&mut self.st).unwrap();
            self.x[1] = x1 + v * self.dt;
        }
        set_pose(&mut self.st, 1, self.x[1], V3::zeros(), V3::zeros());
    }
    /// Rigidly rotate the pair about z through its midpoint by `angle` over `n` steps.
    fn rotate(&mut self, angle: f64, n: usize) {
        let mid = 0.5 * (self.x[0] + self.x[1]);
        let a = [self.x[0] - mid, self.x[1] - mid];
        let omega = V3::new(0.0, 0.0, angle / (n as f64 * self.dt));
        for k in 0..n {
            let q =
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle * k as f64 / n as f64);
            for c in 0..2 {
                let x = mid + q * a[c];
                set_pose(&mut self.st, c, x, omega.cross(&(x - mid)), omega);
            }
            self.solver.step(&mut self.st).unwrap();
        }
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle);
        for c in 0..2 {
            self.x[c] = mid + q * a[c];
            set_pose(&mut self.st, c, self.x[c], V3::zeros(), V3::zeros());
        }
    }
    fn shear(&self) -> V3 {
        V3::from(self.st.contacts.state[0].shear_force_n)
    }
}

#[test]
fn case13_shear_force_objective_under_rigid_rotation() {
    let u = 1e-7;
    let ks = 0.3 * 1e9 * R * 0.5 * 2.0; // kn = 2E R R /(2R) = E R
                                        // Load a shear force, then rotate the pair rigidly by 90°: |Fs| unchanged, direction rotated.
    let mut p = Pair::new();
    p.translate(V3::new(0.0, u, 0.0), 100);
    let f0 = p.shear();
    assert!(
        (f0.norm() - ks * u).abs() < 1e-6 * ks * u,
        "{} vs {}",
        f0.norm(),
        ks * u
    );
    assert!(f0.y < 0.0);
    p.rotate(std::f64::consts::FRAC_PI_2, 10_000);
    let f1 = p.shear();
    eprintln!(
        "case13: |Fs| after 90° rotation / before {}, direction {:?}",
        f1.norm() / f0.norm(),
        f1.normalize()
    );
    assert!(
        (f1.norm() - f0.norm()).abs() < 1e-3 * f0.norm(),
        "{} vs {}",
        f1.norm(),
        f0.norm()
    );
    // +y rotated by +90° about z is −x; the force on sphere 1 was −y → now +x.
    assert!(
        (f1.normalize() - V3::new(1.0, 0.0, 0.0)).norm() < 2e-3,
        "{f1:?}"
    );
    // Yade's 4-step cycle: translate, rotate, translate back, rotate back → Fs ≈ 0.
    let mut p = Pair::new();
    p.translate(V3::new(0.0, u, 0.0), 100);
    p.rotate(std::f64::consts::FRAC_PI_2, 10_000);
    p.translate(V3::new(u, 0.0, 0.0), 100); // undo the relative displacement in the rotated frame
    p.rotate(-std::f64::consts::FRAC_PI_2, 10_000);
    let f = p.shear();
    eprintln!(
        "case13: 4-step cycle residual |Fs| / (ks u) {}",
        f.norm() / (ks * u)
    );
    assert!(
        f.norm() < 2e-3 * ks * u,
        "residual shear {} of {}",
        f.norm(),
        ks * u
    );
}

fn small_bed() -> State {
    let spec = BedSpec {
        sites: [12, 12, 6],
        ..BedSpec::default()
    };
    let (mut st, nb) = bonded_bed(&spec).unwrap();
    assert!(nb > 500);
    // Put the probe right above a top sphere and push it fast so that it works during the
    // short runs.
    let a = 2.0 * spec.radius_m * spec.spacing_fraction;
    if let Some(p) = st.probe.as_mut() {
        p.tip_position_m.x -= 0.5 * a;
        p.tip_position_m.y -= 0.5 * a;
        p.velocity_m_s.z = -2.0;
    }
    st
}

fn bed_params() -> DemParams {
    DemParams::default()
}

/// The 32 × 32 × 16-site bonded bed of the determinism tests, the probe pressing into a top
/// sphere, after 60 steps with `threads` threads and the kernels `isa`. Zone on: radius small
/// enough that far clumps fall asleep.
fn chunked_bed_run(zone: bool, moments: bool, threads: usize, isa: KernelIsa) -> State {
    let spec = BedSpec {
        sites: [32, 32, 16],
        ..BedSpec::default()
    };
    let a_site = 2.0 * spec.radius_m * spec.spacing_fraction;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let (mut st, _) = bonded_bed(&spec).unwrap();
        if let Some(p) = st.probe.as_mut() {
            // Above a top sphere, already pressing into it: bonds break within the run.
            p.tip_position_m.x -= 0.5 * a_site;
            p.tip_position_m.y -= 0.5 * a_site;
            p.tip_position_m.z -= 0.3 * spec.radius_m;
            p.velocity_m_s.z = -10.0;
        }
        let p = DemParams {
            active_zone: zone,
            active_zone_radius_m: Some(4.0 * spec.radius_m),
            sleep_force_n: Some(1e-6),
            sleep_steps: 10,
            gravity_m_per_s2: if zone { [0.0; 3] } else { [0.0, 0.0, -9.81] },
            moment_law: moments,
            ..DemParams::default()
        }
        .check()
        .unwrap();
        let mut s = Solver::new(&p);
        s.set_kernel_isa(isa).unwrap();
        s.run(&mut st, 60).unwrap();
        st
    })
}

/// Same bits with 1, 2 and 3 threads on a bed large enough that every parallel loop is split:
/// ≥ 4 chunks of clumps in the body pass, ≥ 4 chunks of contacts, ≥ 4 chunks of spheres in the
/// candidate search; the probe breaks bonds during the run. Run with the active zone off and on
/// (zone radius small enough that far clumps fall asleep).
#[test]
fn same_bits_with_one_two_and_three_threads_on_a_bed_split_into_many_chunks() {
    for zone in [false, true] {
        let one = chunked_bed_run(zone, false, 1, KernelIsa::detect());
        assert!(
            one.clumps.len() >= 4 * snowpen_dem::BODY_CHUNK,
            "{} clumps",
            one.clumps.len()
        );
        assert!(
            one.contacts.len() >= 4 * snowpen_dem::CONTACT_CHUNK,
            "{} contacts",
            one.contacts.len()
        );
        assert!(one.spheres.len() >= 4 * 1024);
        eprintln!(
            "zone {zone}: {} clumps, {} spheres, {} sphere contacts, {} boundary contacts",
            one.clumps.len(),
            one.spheres.len(),
            one.contacts.len(),
            one.boundary_contacts.len()
        );
        assert!(
            !one.bond_breaks.is_empty(),
            "zone {zone}: no bond broke; probe force {:?}, active contacts {}",
            one.probe.as_ref().map(|p| p.force_n),
            one.boundary_contacts.active_count()
        );
        if zone {
            assert!(one.sleep.sleep_events > 0, "nobody fell asleep");
        }
        let reference = one.to_json().unwrap();
        for threads in [2, 3] {
            let other = chunked_bed_run(zone, false, threads, KernelIsa::detect());
            assert!(
                other.to_json().unwrap() == reference,
                "zone {zone}: {threads} threads differ from 1"
            );
        }
    }
}

/// The AVX2 copy of the pair and body kernels gives the same bits as the baseline copy (no FMA,
/// same operations in the same order), on the chunked bed with bond breaks, zone off and on,
/// bond moments off and on, on 2 threads. Where the processor has no AVX2 the copy cannot run
/// and the solver refuses it.
#[test]
fn same_bits_with_the_avx2_and_the_baseline_kernels() {
    if !KernelIsa::Avx2.available() {
        let p = DemParams::default().check().unwrap();
        let err = Solver::new(&p).set_kernel_isa(KernelIsa::Avx2).unwrap_err();
        assert!(err.to_string().contains("avx2"), "{err}");
        eprintln!("no AVX2 on this processor: only the refusal is checked");
        return;
    }
    for (zone, moments) in [(false, false), (true, false), (false, true)] {
        let base = chunked_bed_run(zone, moments, 2, KernelIsa::Baseline);
        let avx = chunked_bed_run(zone, moments, 2, KernelIsa::Avx2);
        assert!(!base.bond_breaks.is_empty(), "no bond broke");
        if moments {
            assert!(
                base.contacts.moment_n_m.iter().any(|m| *m != [0.0; 3]),
                "no bond moment"
            );
        }
        assert!(
            avx.to_json().unwrap() == base.to_json().unwrap(),
            "zone {zone}, moments {moments}: the AVX2 kernels differ from the baseline"
        );
    }
}

#[test]
fn same_bits_with_one_and_two_threads() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut st = small_bed();
            let p = bed_params().check().unwrap();
            let mut s = Solver::new(&p);
            s.run(&mut st, 400).unwrap();
            st
        })
    };
    let a = run(1);
    let b = run(2);
    assert!(a.contacts.active_count() > 500);
    let fmax = a.probe_log.iter().map(|s| s.force_n[2]).fold(0.0, f64::max);
    assert!(
        fmax > 0.0,
        "probe never touched the bed; dt {} tip {:?}",
        a.time_step_s,
        a.probe.unwrap().tip_position_m
    );
    // Energy budget closes: kinetic + elastic + dissipated − work in stays at its initial value
    // to within 2 % of the probe work (bond ruptures, sliding and damping all active).
    let e = a.energy;
    assert!(
        a.bond_breaks.len() > 5 && e.friction_dissipated_j > 0.0 && e.damping_dissipated_j > 0.0
    );
    let imbalance = (e.residual_j() - e.initial_residual_j).abs();
    eprintln!(
        "energy: imbalance {imbalance:e} J, probe work {:e} J, breaks {}",
        e.probe_work_j,
        a.bond_breaks.len()
    );
    assert!(
        imbalance < 0.02 * e.probe_work_j,
        "imbalance {imbalance:e} vs probe work {:e}",
        e.probe_work_j
    );
    assert_eq!(a.to_json().unwrap(), b.to_json().unwrap());
    assert!(a == b);
}

#[test]
fn restart_from_checkpoint_continues_bit_for_bit() {
    let p = bed_params().check().unwrap();
    let mut st = small_bed();
    let mut s = Solver::new(&p);
    // Progress callback: called every 50 steps, may stop the run early.
    let mut calls = Vec::new();
    let done = s
        .run_with_progress(&mut st, 150, 50, |x| {
            calls.push(x.step_count);
            true
        })
        .unwrap();
    assert_eq!((done, calls), (150, vec![50, 100, 150]));
    let dir = std::env::temp_dir().join(format!("snowpen-dem-restart-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("state.json");
    st.save_checkpoint(&path).unwrap();
    s.run(&mut st, 150).unwrap();
    let mut restored = State::load_checkpoint(&path).unwrap();
    let mut s2 = Solver::new(&p);
    let done = s2
        .run_with_progress(&mut restored, 1000, 150, |x| x.step_count < 300)
        .unwrap();
    assert_eq!(done, 150);
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(restored.step_count, 300);
    assert!(restored == st, "restarted run differs");
}

#[test]
fn bad_inputs_give_specific_errors() {
    let mut st = State::new();
    let e = st
        .add_clump(&ClumpSpec::new(
            -1.0,
            [0.0; 3],
            [1.0; 3],
            vec![([0.0; 3], 1.0)],
        ))
        .unwrap_err();
    assert!(e.to_string().contains("mass_kg"), "{e}");
    let e = st
        .add_clump(&ClumpSpec::new(
            1.0,
            [0.0; 3],
            [1.0, 1.0, 5.0],
            vec![([0.0; 3], 1.0)],
        ))
        .unwrap_err();
    assert!(e.to_string().contains("triangle"), "{e}");
    st.add_clump(&ClumpSpec::sphere([0.0; 3], R, 917.0))
        .unwrap();
    let e = st
        .add_bonds(&[BondSpec {
            sphere_a: 0,
            sphere_b: 7,
            normal_strength_n: 1.0,
            shear_strength_n: 1.0,
        }])
        .unwrap_err();
    assert!(e.to_string().contains("out of range"), "{e}");
    let e = DemParams {
        damping: 1.5,
        ..DemParams::default()
    }
    .check()
    .unwrap_err();
    assert!(e.to_string().contains("damping"), "{e}");
    let e = State::from_json("{\"time_s\": 1").unwrap_err();
    assert!(e.to_string().contains("checkpoint"), "{e}");
    let mut empty = State::new();
    let p = DemParams::default().check().unwrap();
    assert!(Solver::new(&p).step(&mut empty).is_err());
}

/// Dense point cloud on the probe surface (rounded apex, cone, shaft, top cap).
fn probe_surface_samples(p: &Probe, n_h: usize, n_phi: usize) -> Vec<V3> {
    let ha = 0.5 * p.apex_angle_rad;
    let top = p.cone_height_m() + p.shaft_length_m;
    let mut pts = Vec::new();
    for a in 0..=n_h {
        let h = top * a as f64 / n_h as f64;
        let rho = p.profile_radius_m(h);
        for b in 0..n_phi {
            let phi = 2.0 * std::f64::consts::PI * b as f64 / n_phi as f64;
            pts.push(p.tip_position_m + V3::new(rho * phi.cos(), rho * phi.sin(), h));
        }
    }
    // Top cap disc.
    for a in 0..=n_h / 4 {
        let rho = p.base_radius_m * a as f64 / (n_h / 4) as f64;
        for b in 0..n_phi {
            let phi = 2.0 * std::f64::consts::PI * b as f64 / n_phi as f64;
            pts.push(p.tip_position_m + V3::new(rho * phi.cos(), rho * phi.sin(), top));
        }
    }
    let _ = ha;
    pts
}

#[test]
fn probe_distance_matches_brute_force_on_random_points() {
    let probe = Probe::smp_like([0.1, -0.2, 0.3], [0.0; 3], 1.0, 1.5, 0.2);
    let pts = probe_surface_samples(&probe, 1600, 360);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let top = probe.cone_height_m() + probe.shaft_length_m;
    for _ in 0..300 {
        let x = probe.tip_position_m
            + V3::new(
                rng.gen_range(-2.5..2.5),
                rng.gen_range(-2.5..2.5),
                rng.gen_range(-1.0..top + 1.0),
            );
        let q = probe.surface_point(&x);
        let brute = pts
            .iter()
            .map(|p| (p - x).norm())
            .fold(f64::INFINITY, f64::min);
        // Sampling resolution: ≤ ~0.02 (height step ~0.0023 along the profile, 1° in azimuth).
        assert!(
            (q.signed_distance_m.abs() - brute).abs() < 0.02,
            "x {x:?}: analytic {} brute {brute}",
            q.signed_distance_m
        );
        assert!(brute >= q.signed_distance_m.abs() - 1e-9);
        // Sign: inside iff within the profile.
        let d = x - probe.tip_position_m;
        let rho = (d.x * d.x + d.y * d.y).sqrt();
        let inside = d.z >= 0.0 && d.z <= top && rho <= probe.profile_radius_m(d.z);
        assert_eq!(inside, q.signed_distance_m < 0.0);
        // Moving along the normal changes the distance by the same amount (outside points).
        if q.signed_distance_m > 0.05 {
            let q2 = probe.surface_point(&(x + 0.01 * q.normal));
            assert!((q2.signed_distance_m - q.signed_distance_m - 0.01).abs() < 1e-6);
        }
    }
    // Apex: a point straight below the tip.
    let q = probe.surface_point(&(probe.tip_position_m - V3::new(0.0, 0.0, 0.5)));
    assert!((q.signed_distance_m - 0.5).abs() < 1e-12);
    assert!((q.normal - V3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn broad_phase_equals_brute_force(
        n in 1usize..300,
        seed in 0u64..1_000_000,
        spread in 0.5f64..20.0,
        skin in 0.0f64..0.5,
        clump_size in 1u32..4,
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let pos: Vec<V3> = (0..n)
            .map(|_| V3::new(rng.gen_range(0.0..spread), rng.gen_range(0.0..spread), rng.gen_range(0.0..spread * 0.3)))
            .collect();
        let radius: Vec<f64> = (0..n).map(|_| rng.gen_range(0.1..1.0)).collect();
        let clump: Vec<u32> = (0..n as u32).map(|i| i / clump_size).collect();
        let rmax = radius.iter().cloned().fold(0.0, f64::max);
        let mut grid = CellGrid::default();
        grid.build(&pos, 2.0 * rmax + skin);
        let mut got = Vec::new();
        grid.candidate_pairs(&pos, &radius, &clump, skin, &mut got);
        let want = brute_force_pairs(&pos, &radius, &clump, skin);
        prop_assert_eq!(got, want);
    }
}

/// Checkpoint files carry their format version: the current one round-trips bit for bit, a
/// version-1 file (the bare state, written before versions existed) still loads, and an
/// unknown version is refused with a message naming the file and both versions.
#[test]
fn checkpoint_format_is_versioned_and_old_files_load() {
    let mut st = small_bed();
    let mut s = Solver::new(&bed_params().check().unwrap());
    s.run(&mut st, 20).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let current = dir.path().join("current.json");
    st.save_checkpoint(&current).unwrap();
    let text = std::fs::read_to_string(&current).unwrap();
    assert!(text.starts_with(&format!(
        "{{\"checkpoint_format_version\":{}",
        snowpen_dem::CHECKPOINT_FORMAT_VERSION
    )));
    assert!(State::load_checkpoint(&current).unwrap() == st);
    let legacy = dir.path().join("legacy.json");
    std::fs::write(&legacy, st.to_json().unwrap()).unwrap();
    assert!(State::load_checkpoint(&legacy).unwrap() == st);
    let future = dir.path().join("future.json");
    std::fs::write(
        &future,
        text.replacen(
            &format!(
                "\"checkpoint_format_version\":{}",
                snowpen_dem::CHECKPOINT_FORMAT_VERSION
            ),
            "\"checkpoint_format_version\":99",
            1,
        ),
    )
    .unwrap();
    let msg = State::load_checkpoint(&future).unwrap_err().to_string();
    assert!(
        msg.contains("future.json")
            && msg.contains("version 99")
            && msg.contains("reads versions 1 and 2"),
        "{msg}"
    );
    let truncated = dir.path().join("truncated.json");
    std::fs::write(&truncated, &text[..text.len() / 2]).unwrap();
    let msg = State::load_checkpoint(&truncated).unwrap_err().to_string();
    assert!(msg.contains("truncated.json"), "{msg}");
}

/// The body pass runs the clumps in batches of four, the free rotations of a batch's
/// small-angle aspherical clumps side by side: a clump's motion must not depend on which clumps
/// share its batch. 23 free clumps far apart (no contact, gravity and damping on), of every kind
/// the pass tells apart — isotropic, aspherical turning slowly (the batched rotation), aspherical
/// spinning fast (angles above the small-angle limit: the rotation alone), kinematic moving
/// and kinematic still — mixed so that every batch holds several kinds, run together and each
/// alone: every clump ends in the same bits.
#[test]
fn a_clumps_motion_does_not_depend_on_its_batch_neighbours() {
    let dt = 1e-7;
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let mut uniform = |s: f64| V3::from_fn(|_, _| s * (2.0 * rng.gen::<f64>() - 1.0));
    let specs: Vec<ClumpSpec> = (0..23)
        .map(|c| {
            let x = [c as f64 * 10.0 * R, 0.0, 0.0];
            let pair = |x: [f64; 3]| {
                snowpen_dem::testbed::clump_from_spheres(
                    &[(x, R), ([x[0] + 1.2 * R, x[1] + 0.3 * R, x[2]], 0.6 * R)],
                    917.0,
                )
            };
            let (v, w) = (uniform(0.05), uniform(1.0));
            match c % 6 {
                0 => ClumpSpec::sphere(x, R, 917.0).with_velocity(v.into(), (w * 50.0).into()),
                1 | 2 => pair(x).with_velocity(v.into(), (w * 50.0).into()),
                // ω·dt ≈ 3e-3 rad per step: above the series' limit of 1e-3.
                3 => pair(x).with_velocity(v.into(), (w.normalize() * 3e4).into()),
                4 => pair(x)
                    .with_velocity(v.into(), (w * 50.0).into())
                    .kinematic(),
                _ => pair(x).kinematic(),
            }
        })
        .collect();
    let p = DemParams {
        young_modulus_pa: 1e8,
        time_step_s: Some(dt),
        ..DemParams::default()
    }
    .check()
    .unwrap();
    let run = |specs: &[ClumpSpec]| {
        let mut st = State::new();
        for s in specs {
            st.add_clump(s).unwrap();
        }
        Solver::new(&p).run(&mut st, 300).unwrap();
        st
    };
    let together = run(&specs);
    assert_eq!(together.contacts.len(), 0, "the clumps must stay apart");
    let bits = |v: &V3| v.map(f64::to_bits);
    for (c, spec) in specs.iter().enumerate() {
        let alone = run(std::slice::from_ref(spec));
        let (a, t) = (&alone.clumps, &together.clumps);
        assert_eq!(
            bits(&a.position_m[0]),
            bits(&t.position_m[c]),
            "clump {c}: position"
        );
        assert_eq!(
            bits(&a.velocity_m_s[0]),
            bits(&t.velocity_m_s[c]),
            "clump {c}: velocity"
        );
        assert_eq!(
            bits(&a.angular_momentum_kg_m2_s[0]),
            bits(&t.angular_momentum_kg_m2_s[c]),
            "clump {c}: angular momentum"
        );
        assert_eq!(
            bits(&a.angular_velocity_rad_s[0]),
            bits(&t.angular_velocity_rad_s[c]),
            "clump {c}: angular velocity"
        );
        assert_eq!(
            a.orientation[0].coords.map(f64::to_bits),
            t.orientation[c].coords.map(f64::to_bits),
            "clump {c}: orientation"
        );
        let s0 = together.clumps.first_sphere[c] as usize;
        for m in 0..alone.spheres.len() {
            assert_eq!(
                bits(&alone.spheres.position_m[m]),
                bits(&together.spheres.position_m[s0 + m]),
                "clump {c}: member {m}"
            );
        }
    }
    // The kinds were what the test says: the fast clumps turned by more than the limit per step.
    let w_fast = together.clumps.angular_velocity_rad_s[3].norm();
    assert!(w_fast * dt > 1e-3, "clump 3 spins at {w_fast} rad/s only");
}
