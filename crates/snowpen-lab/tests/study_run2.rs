//! The study-run-2 bench's pieces on a tiny sample, end to end: the chain through the stage
//! cache (a second call reuses every stage), a stop after N steps, and a stop at a depth whose
//! step count comes from a one-step run (`push_steps_to_depth`), checked against the depth the
//! real driver reaches.
use snowpen::cache::Action;
use snowpen::pipeline::{run_recorded, RunOptions, Source};
use snowpen_core::NoProgress;
use snowpen_lab::study_run2::{
    chain_config, dem_params, push_steps_to_depth, Layout, PackingChoice, Remedies, Sample,
    PROBE_SPEED_M_PER_S,
};

#[test]
fn tiny_run2_chain_is_cached_and_stops_at_steps_and_at_depth() {
    let tmp = std::env::temp_dir().join(format!("snowpen-run2-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let wd = tmp.join("wd");
    let sample = Sample {
        edge_vox: 48,
        layout: Layout::Tall,
        seed: 2,
    };
    let config = chain_config(&sample, PackingChoice::Study).unwrap();
    let opts = RunOptions {
        until: Some("packing".into()),
        quiet: true,
        ..Default::default()
    };
    let first = run_recorded(config.clone(), Source::Synth, &wd, &opts).unwrap();
    assert!(first.stages.iter().all(|s| s.action == Action::Computed));
    let names: Vec<&str> = first.stages.iter().map(|s| s.stage.as_str()).collect();
    assert_eq!(names, ["synth", "segment", "grains", "packing"]);
    let again = run_recorded(config.clone(), Source::Synth, &wd, &opts).unwrap();
    assert!(again.stages.iter().all(|s| s.action == Action::Reused));
    let packing = snowpen::artifacts::packing::read(&first.stages[3].dir).unwrap();
    assert!(!packing.spheres.is_empty());

    // Stopped after 7 steps: an unfinished run of 7 push steps, with the whole push's count.
    let p = dem_params(&config, &Remedies::default(), Some(7), 0).unwrap();
    let s = snowpen_penetration::run_penetration(
        &packing,
        &p.check().unwrap(),
        &tmp.join("seven"),
        &NoProgress,
    )
    .unwrap();
    assert!(!s.completed);
    assert_eq!(s.push_steps, 7);
    let est = s.cost_estimate.clone().unwrap();
    let advance = PROBE_SPEED_M_PER_S * s.time_step_s;
    // The whole push: from the start gap above the surface to the target depth.
    let gap = 7.0 * advance - s.reached_depth_m;
    let expected = ((sample.push_depth_m() + gap) / advance).ceil() as u64;
    assert!(
        est.steps.abs_diff(expected) <= 1,
        "{} against {expected}",
        est.steps
    );

    // Stopped at a depth 20 advances below the surface.
    let one = dem_params(&config, &Remedies::default(), Some(1), 0).unwrap();
    let s1 = snowpen_penetration::run_penetration(
        &packing,
        &one.check().unwrap(),
        &tmp.join("one"),
        &NoProgress,
    )
    .unwrap();
    let depth = 20.0 * advance;
    let n = push_steps_to_depth(
        depth,
        s1.reached_depth_m,
        PROBE_SPEED_M_PER_S,
        s1.time_step_s,
    )
    .unwrap();
    let pn = dem_params(&config, &Remedies::default(), Some(n), 0).unwrap();
    let sn = snowpen_penetration::run_penetration(
        &packing,
        &pn.check().unwrap(),
        &tmp.join("n"),
        &NoProgress,
    )
    .unwrap();
    assert_eq!(sn.push_steps, n);
    assert!(sn.time_step_changes.is_empty(), "the step was lowered");
    assert!(sn.reached_depth_m >= depth - 1e-12 * depth.abs());
    assert!(sn.reached_depth_m - advance < depth);
    let _ = std::fs::remove_dir_all(&tmp);
}
