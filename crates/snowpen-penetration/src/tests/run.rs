//! Whole runs: outputs, resumption, determinism, observers, checkpoints and the cost estimate.

use super::*;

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
    let cpu0 = snowpen_core::cpu::pool_cpu_time_s().unwrap();
    let s1 = run_penetration(&packing, &stop, &part_dir, &NoProgress).unwrap();
    let cpu1 = snowpen_core::cpu::pool_cpu_time_s().unwrap() - cpu0;
    assert!(!s1.completed && s1.push_steps == 200);
    let s2 = run_penetration(&packing, &params, &part_dir, &NoProgress).unwrap();
    assert!(s2.completed && s2.resumed);
    // The CPU time of the steps carries over the interruption: the resumed call knows what the
    // first part's steps used, which is positive and at most what the first call used in all.
    assert_eq!(summary.earlier_parts_cpu_time_s, Some(0.0));
    assert_eq!(s1.earlier_parts_cpu_time_s, Some(0.0));
    let earlier = s2
        .earlier_parts_cpu_time_s
        .expect("recorded in the checkpoint");
    assert!(earlier > 0.0 && earlier <= cpu1, "{earlier} s of {cpu1} s");
    assert!(earlier <= s1.steps_cpu_time_s.unwrap());
    assert!(s2.steps_cpu_time_s.unwrap() > earlier);
    assert_eq!(s2.push_steps, summary.push_steps);
    let log2 = read_force_log(&part_dir.join(files::FORCE_LOG)).unwrap();
    assert_eq!(log2, log);
    assert_eq!(s2.broken_bonds, summary.broken_bonds);
    assert!(!part_dir.join(files::CHECKPOINT_DIR).exists());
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
    // Measured over the steps after the call's first (its one-off work is left out).
    assert_eq!(measured.calibration_steps, *at - 1);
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
