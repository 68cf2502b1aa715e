//! Behaviour of the `segment` stage on hand-made volumes: errors, trivial inputs, class roles,
//! air bubbles without false ice shells, the effective resolution, determinism.

use ndarray::Array3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use snowpen_core::voxel::{edt, Outside};
use snowpen_core::{NoProgress, Volume};
use snowpen_segment::filter::gaussian_filter;
use snowpen_segment::{run, ClassRole, SampleKind, SegmentError, SegmentParams};

const VOXEL_M: f64 = 10e-6;

/// Phase field → grey u16: levels per phase code, Gaussian PSF, Gaussian noise.
fn render(phases: &Array3<u8>, levels: [f32; 3], psf: f64, noise: f32, seed: u64) -> Volume<u16> {
    let grey = phases.mapv(|p| levels[p as usize]);
    let blurred = gaussian_filter(grey.view(), psf);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = Normal::new(0.0f32, noise.max(1e-6)).unwrap();
    let data = blurred.mapv(|v| (v + n.sample(&mut rng)).round().clamp(0.0, 65535.0) as u16);
    Volume::new(data, VOXEL_M).unwrap()
}

fn ball(
    shape: (usize, usize, usize),
    c: [f64; 3],
    r: f64,
) -> impl Fn((usize, usize, usize)) -> bool {
    let _ = shape;
    move |(k, j, i)| {
        let d2 = (k as f64 - c[0]).powi(2) + (j as f64 - c[1]).powi(2) + (i as f64 - c[2]).powi(2);
        d2 <= r * r
    }
}

fn params() -> SegmentParams {
    SegmentParams::default()
}

#[test]
fn constant_empty_nonfinite_and_anisotropic_inputs_are_clear_errors() {
    let v = Volume::new(Array3::<u16>::from_elem((4, 4, 4), 7), VOXEL_M).unwrap();
    let p = params().check().unwrap();
    assert_eq!(
        run(&v, &p, &NoProgress).unwrap_err(),
        SegmentError::ConstantVolume { value: 7.0 }
    );
    let e = Volume::new(Array3::<u8>::zeros((0, 3, 3)), VOXEL_M).unwrap();
    assert!(matches!(
        run(&e, &p, &NoProgress),
        Err(SegmentError::EmptyVolume { .. })
    ));
    let mut f = Array3::<f32>::zeros((3, 3, 3));
    f[[1, 2, 0]] = f32::NAN;
    let f = Volume::new(f, VOXEL_M).unwrap();
    match run(&f, &p, &NoProgress) {
        Err(SegmentError::NonFiniteGrey { index, .. }) => assert_eq!(index, [1, 2, 0]),
        other => panic!("expected NonFiniteGrey, got {other:?}"),
    }
    let mut a = Array3::<u8>::zeros((3, 3, 3));
    a[[0, 0, 0]] = 9;
    let a = Volume::with_geometry(a, [1e-5, 1e-5, 2e-5], [0.0; 3]).unwrap();
    assert!(matches!(
        run(&a, &p, &NoProgress),
        Err(SegmentError::AnisotropicVoxels(_))
    ));
    let msg = run(&a, &p, &NoProgress).unwrap_err().to_string();
    assert!(msg.contains("isotropic"), "{msg}");
}

#[test]
fn bad_parameters_name_the_field() {
    let mut p = params();
    p.min_feature_radius_um = Some(f64::NAN);
    let e = p.check().unwrap_err().to_string();
    assert!(e.contains("min_feature_radius_um"), "{e}");
    let mut p = params();
    p.solver.block_core_vox = 2;
    assert!(p
        .check()
        .unwrap_err()
        .to_string()
        .contains("solver.block_core_vox"));
    let mut p = params();
    p.histogram_bins = 3;
    assert!(p
        .check()
        .unwrap_err()
        .to_string()
        .contains("histogram_bins"));
}

#[test]
fn two_valued_volume_gives_the_exact_trivial_answer() {
    // A bright ball (minority) in a dark background, no blur, no noise: dry sample, ice = ball.
    let shape = (24, 24, 24);
    let inside = ball(shape, [11.5, 11.5, 11.5], 7.0);
    let data = Array3::from_shape_fn(shape, |p| if inside(p) { 200u8 } else { 100u8 });
    let v = Volume::new(data.clone(), VOXEL_M).unwrap();
    let out = run(&v, &params().check().unwrap(), &NoProgress).unwrap();
    assert!(
        !out.summary.grey_model.impregnated,
        "{}",
        out.summary.grey_model.decision
    );
    assert!(out.summary.grey_model.decision.contains("dry"));
    let truth = data.mapv(|g| if g == 200 { 1u8 } else { 0 });
    assert_eq!(
        out.phases.data, truth,
        "trivial two-valued volume must be reproduced exactly"
    );
    let n_ice = truth.iter().filter(|&&p| p == 1).count() as f64;
    let s = &out.summary;
    assert!((s.fraction_ice - n_ice / truth.len() as f64).abs() < 1e-12);
    assert!((s.density_kg_m3 - s.fraction_ice * 917.0).abs() < 1e-9);
    let ssa = s.ssa_m2_per_kg.unwrap();
    assert!(ssa.is_finite() && ssa > 0.0);
    // The summary serialises (the driver stores it as JSON) and reads back equal.
    let json = serde_json::to_string(s).unwrap();
    let back: snowpen_segment::SegmentSummary = serde_json::from_str(&json).unwrap();
    assert_eq!(back.shape, s.shape);
    assert_eq!(back.grey_model.decision, s.grey_model.decision);
    assert!((back.density_kg_m3 - s.density_kg_m3).abs() <= 1e-12 * s.density_kg_m3);
    assert!(
        (back.ice_surface_area_m2 - s.ice_surface_area_m2).abs() <= 1e-12 * s.ice_surface_area_m2
    );
}

/// A sample with ice grains, liquid and bubbles; returns (phases truth, grey).
fn impregnated_sample(snr: f32, seed: u64) -> (Array3<u8>, Volume<u16>) {
    let shape = (40, 40, 40);
    let grains = [
        ([12.0, 12.0, 12.0], 7.0),
        ([27.0, 26.0, 14.0], 6.0),
        ([14.0, 27.0, 28.0], 7.5),
    ];
    let bubble_c = [28.0, 12.0, 28.0];
    let phases = Array3::from_shape_fn(shape, |p| {
        if grains.iter().any(|(c, r)| ball(shape, *c, *r)(p)) {
            1u8
        } else if ball(shape, bubble_c, 5.5)(p) {
            2
        } else {
            0
        }
    });
    // Levels as in snowpen-synth: bubble 8000 < ice 25000 < liquid 40000.
    let grey = render(
        &phases,
        [40000.0, 25000.0, 8000.0],
        1.0,
        15000.0 / snr,
        seed,
    );
    (phases, grey)
}

#[test]
fn impregnated_sample_roles_follow_the_minority_rule() {
    let (_, grey) = impregnated_sample(8.0, 1);
    let out = run(&grey, &params().check().unwrap(), &NoProgress).unwrap();
    let m = &out.summary.grey_model;
    assert!(m.impregnated, "{}", m.decision);
    let ice = m.class(ClassRole::Ice).unwrap().mean;
    let liquid = m.class(ClassRole::PoreLiquid).unwrap().mean;
    assert!((ice - 25000.0).abs() < 1000.0, "ice mean {ice}");
    assert!((liquid - 40000.0).abs() < 1000.0, "liquid mean {liquid}");
    // Forcing the wrong kind flips the roles (the hint is obeyed).
    let mut p = params();
    p.sample_kind = SampleKind::Dry;
    let dry = run(&grey, &p.check().unwrap(), &NoProgress).unwrap();
    assert!(!dry.summary.grey_model.impregnated);
    assert!(
        dry.summary.fraction_ice > 0.5,
        "dry reading makes the bright liquid 'ice'"
    );
}

#[test]
fn bubble_gets_no_false_ice_shell_and_is_labelled_bubble() {
    let (truth, grey) = impregnated_sample(8.0, 2);
    let not_bubble = truth.mapv(|p| p != 2);
    let d_bubble = edt(not_bubble.view(), [1.0; 3], Outside::Foreground);
    let not_ice = truth.mapv(|p| p != 1);
    let d_ice = edt(not_ice.view(), [1.0; 3], Outside::Foreground);
    // Shell region: within 3 voxels of the bubble, at least 4 voxels from any true ice.
    let shell_ice = |phases: &Array3<u8>| {
        phases
            .indexed_iter()
            .filter(|(idx, &p)| p == 1 && d_bubble[*idx] <= 3.0 && d_ice[*idx] >= 4.0)
            .count()
    };
    let out = run(&grey, &params().check().unwrap(), &NoProgress).unwrap();
    assert_eq!(
        shell_ice(&out.phases.data),
        0,
        "false ice voxels around the bubble"
    );
    let bubble_voxels = truth.iter().filter(|&&p| p == 2).count();
    let found = truth
        .iter()
        .zip(out.phases.data.iter())
        .filter(|(&t, &s)| t == 2 && s == 2)
        .count();
    assert!(
        found as f64 >= 0.9 * bubble_voxels as f64,
        "bubble recall {found}/{bubble_voxels}"
    );
    assert_eq!(out.summary.bubbles, 1, "{:?}", out.summary);
    // Sensitivity of the test: without the bubble rules and without regularisation the shell
    // appears (partial-volume voxels have the ice grey level).
    let mut p = params();
    p.partial_volume_gap_vox = 0.0;
    p.bubble_min_voxels = u32::MAX;
    p.min_feature_radius_um = Some(0.0);
    p.data_smoothing_sigma_vox = Some(0.0);
    let naive = run(&grey, &p.check().unwrap(), &NoProgress).unwrap();
    assert!(
        shell_ice(&naive.phases.data) >= 50,
        "naive shell voxels: {}",
        shell_ice(&naive.phases.data)
    );
}

#[test]
fn effective_resolution_removes_thinner_cylinders_and_keeps_thicker_ones() {
    // Dry sample (air dark, ice bright), no blur, light noise: two ice rods along x of radius
    // 1.2 and 4 voxels. With r_min = 2.5 voxels the area prior removes the thin rod
    // (rods of radius r < r_min = 2β/ΔD are deleted, science.md §1.2) and keeps the thick one.
    let shape = (32, 32, 48);
    let rod = |k: usize, j: usize, c: [f64; 2], r: f64| {
        (k as f64 - c[0]).powi(2) + (j as f64 - c[1]).powi(2) <= r * r
    };
    let phases = Array3::from_shape_fn(shape, |(k, j, _)| {
        (rod(k, j, [9.5, 9.5], 1.2) || rod(k, j, [20.5, 20.5], 4.0)) as u8
    });
    let grey = render(&phases, [10000.0, 30000.0, 0.0], 0.0, 1000.0, 3);
    let mut p = params();
    p.data_smoothing_sigma_vox = Some(0.0);
    let count = |p: &SegmentParams, c: [f64; 2], r: f64| {
        let out = run(&grey, &p.clone().check().unwrap(), &NoProgress).unwrap();
        out.phases
            .data
            .indexed_iter()
            .filter(|((k, j, _), &v)| v == 1 && rod(*k, *j, c, r + 1.0))
            .count()
    };
    let thin_true = phases
        .indexed_iter()
        .filter(|((k, j, _), &v)| v == 1 && rod(*k, *j, [9.5, 9.5], 2.2))
        .count();
    p.min_feature_radius_um = Some(0.5 * VOXEL_M * 1e6);
    assert!(
        count(&p, [9.5, 9.5], 1.2) as f64 >= 0.9 * thin_true as f64,
        "thin rod must survive a small r_min"
    );
    p.min_feature_radius_um = Some(2.5 * VOXEL_M * 1e6);
    assert_eq!(
        count(&p, [9.5, 9.5], 1.2),
        0,
        "thin rod must be removed at r_min = 2.5 voxels"
    );
    let thick_true = phases
        .indexed_iter()
        .filter(|((k, j, _), &v)| v == 1 && rod(*k, *j, [20.5, 20.5], 5.0))
        .count();
    let thick = count(&p, [20.5, 20.5], 4.0);
    assert!(
        thick as f64 >= 0.9 * thick_true as f64,
        "thick rod kept: {thick}/{thick_true}"
    );
}

#[test]
fn same_bits_for_one_and_two_threads() {
    let (_, grey) = impregnated_sample(4.0, 4);
    let mut p = params();
    // An area prior, so that the global solver (blocks, chunked sweeps) runs: the default
    // (r_min 0) decides voxel by voxel.
    p.min_feature_radius_um = Some(0.5 * VOXEL_M * 1e6);
    p.solver.block_core_vox = 16; // several blocks
    let p = p.check().unwrap();
    let go = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| run(&grey, &p, &NoProgress).unwrap())
    };
    let (a, b) = (go(1), go(2));
    assert_eq!(a.phases.data, b.phases.data);
    assert_eq!(format!("{:?}", a.summary), format!("{:?}", b.summary));
    assert!(a.summary.solver.blocks > 1);
}
