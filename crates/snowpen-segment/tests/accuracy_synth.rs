//! Accuracy against the ground truth of `snowpen-synth` (64³, SNR 4, seed 1), CI-sized.
//!
//! Thresholds are the measured values (docs/segmentation.md, 2026-12-13, STAGE_VERSION 4: no
//! area prior by default) with a margin; the misclassification thresholds are looser than the
//! issue's ≤ 1 % goal, which is not met (measured 1.13 / 1.34 / 1.54 % here, limited by the
//! noise at the interfaces); the others are the goals or tighter (density +0.14 / +1.12 /
//! +0.27 %, SSA +0.3 / −3.7 / −4.6 %). A noise-free case checks that the
//! blur-aware data term removes the PSF floor; a noisy one that the curvature correction removes
//! the smoothing's density and SSA bias.

use snowpen_core::NoProgress;
use snowpen_segment::eval::{compare, Accuracy};
use snowpen_segment::{
    data_term, otsu_baseline, run, ClassRole, OtsuParams, PsfSetting, SegmentParams,
};
use snowpen_synth::{generate, Preset, SynthParams};

fn evaluate(preset: Preset) -> (Accuracy, Accuracy) {
    let mut sp = SynthParams::preset(preset);
    sp.shape_zyx_vox = [64; 3];
    sp.ct.snr = Some(4.0);
    evaluate_with(sp)
}

fn evaluate_with(mut sp: SynthParams) -> (Accuracy, Accuracy) {
    sp.seed = 1;
    let smp = generate(&sp.check().unwrap(), &NoProgress).unwrap();
    let vox = smp.ct.grey.voxel_size_m[0];
    let out = run(
        &smp.ct.grey,
        &SegmentParams::default().check().unwrap(),
        &NoProgress,
    )
    .unwrap();
    assert!(
        out.summary.grey_model.impregnated,
        "{}",
        out.summary.grey_model.decision
    );
    // Baseline bubble threshold from the model of the 0.7-smoothed image without deconvolution
    // (independent of the energy method's data term; same rule as the benchmark).
    let bp = SegmentParams {
        psf: PsfSetting::Off,
        data_smoothing_sigma_vox: Some(0.7),
        curvature_correction: false,
        ..SegmentParams::default()
    };
    let m = data_term(&smp.ct.grey, &bp.check().unwrap(), &NoProgress)
        .unwrap()
        .model;
    let bubble_threshold = match (m.class(ClassRole::AirBubble), m.class(ClassRole::Ice)) {
        (Some(b), Some(i)) => Some(0.5 * (b.mean + i.mean)),
        _ => None,
    };
    let base = otsu_baseline(
        &smp.ct.grey,
        &OtsuParams {
            bubble_threshold,
            ..OtsuParams::default()
        },
    )
    .unwrap();
    let truth = smp.ct.phases.data.view();
    (
        compare(out.phases.data.view(), truth, vox),
        compare(base.phases.data.view(), truth, vox),
    )
}

fn check(name: &str, e: &Accuracy, o: &Accuracy, max_mis: f64, max_rho: f64, max_ssa: f64) {
    eprintln!("{name}: energy {e:?}\n{name}: otsu {o:?}");
    assert!(
        e.misclassified_ice_fraction <= max_mis,
        "{name}: misclassified {}",
        e.misclassified_ice_fraction
    );
    assert!(
        e.misclassified_ice_fraction <= 0.5 * o.misclassified_ice_fraction,
        "{name}: energy {} vs Otsu {}",
        e.misclassified_ice_fraction,
        o.misclassified_ice_fraction
    );
    assert!(
        e.density_rel_error.abs() <= max_rho,
        "{name}: density error {}",
        e.density_rel_error
    );
    assert!(
        e.ssa_rel_error.abs() <= max_ssa,
        "{name}: SSA error {}",
        e.ssa_rel_error
    );
    assert!(
        e.ice_components <= o.ice_components,
        "{name}: components {} vs Otsu {}",
        e.ice_components,
        o.ice_components
    );
    assert!(
        e.bubble_recall >= 0.9,
        "{name}: bubble recall {}",
        e.bubble_recall
    );
}

#[test]
fn rounded_grains_rg() {
    let (e, o) = evaluate(Preset::Rg);
    check("RG", &e, &o, 0.012, 0.01, 0.02);
}

#[test]
fn decomposed_fragments_df() {
    let (e, o) = evaluate(Preset::Df);
    check("DF", &e, &o, 0.015, 0.015, 0.05);
}

#[test]
fn faceted_crystals_fc() {
    let (e, o) = evaluate(Preset::Fc);
    check("FC", &e, &o, 0.017, 0.01, 0.05);
}

/// A 64³ sample of `preset` at `snr`, seed 1.
fn sample_64(preset: Preset, snr: f64) -> snowpen_synth::SynthSample {
    let mut sp = SynthParams::preset(preset);
    sp.shape_zyx_vox = [64; 3];
    sp.ct.snr = Some(snr);
    sp.seed = 1;
    generate(&sp.check().unwrap(), &NoProgress).unwrap()
}

#[test]
fn blur_aware_data_term_removes_the_psf_floor_without_noise() {
    // Nearly noise-free RG (SNR 1000, PSF σ = 1 voxel): the PSF, not the noise, limits the
    // accuracy. With the estimated PSF the misclassification must be at most half of that of the
    // same pipeline with `psf = off`.
    let smp = sample_64(Preset::Rg, 1000.0);
    let vox = smp.ct.grey.voxel_size_m[0];
    let truth = smp.ct.phases.data.view();
    let go = |psf: PsfSetting| {
        let p = SegmentParams {
            psf,
            ..SegmentParams::default()
        };
        let out = run(&smp.ct.grey, &p.check().unwrap(), &NoProgress).unwrap();
        compare(out.phases.data.view(), truth, vox).misclassified_ice_fraction
    };
    let (auto, off) = (go(PsfSetting::Auto), go(PsfSetting::Off));
    eprintln!("noise-free RG 64³: auto {auto}, off {off}");
    assert!(auto <= 0.5 * off, "auto {auto} vs off {off}");
    assert!(auto <= 0.004, "auto {auto}");
}

#[test]
fn curvature_correction_removes_the_smoothing_bias() {
    // DF (small grains, SNR 4) with a data smoothing of σ = 1.4 voxel, which shrinks convex ice
    // by ≈ σ²H. With the v3 area prior (r_min 0.25 voxel): without the correction the density is
    // biased low (measured −3.6 %, SSA −8.9 %, misclassified 2.40 %), with it the density error
    // must be at most a quarter of that (measured +0.48 %), and the SSA error and the
    // misclassification smaller (−7.5 %, 1.69 %). Without an area prior (r_min 0, the v4
    // default) the prior's own shrinkage is gone and the correction overshoots on these thin arms
    // (measured −2.37 % → +1.43 %; misclassified 2.17 → 1.56 %, SSA −7.0 → −6.0 %): the density
    // error must still shrink, by at least a third, and the other errors too.
    let smp = sample_64(Preset::Df, 4.0);
    let vox = smp.ct.grey.voxel_size_m[0];
    let truth = smp.ct.phases.data.view();
    let go = |curvature_correction: bool, smoothing: f64, r_min_vox: f64| {
        let p = SegmentParams {
            curvature_correction,
            data_smoothing_sigma_vox: Some(smoothing),
            min_feature_radius_um: Some(r_min_vox * vox * 1e6),
            ..SegmentParams::default()
        };
        let out = run(&smp.ct.grey, &p.check().unwrap(), &NoProgress).unwrap();
        assert_eq!(
            out.summary.psf.curvature_correction.is_some(),
            curvature_correction
        );
        compare(out.phases.data.view(), truth, vox)
    };
    let (with, without) = (go(true, 1.4, 0.25), go(false, 1.4, 0.25));
    eprintln!("DF 64³ SNR 4, smoothing 1.4, r_min 0.25: with {with:?}\nwithout {without:?}");
    assert!(without.density_rel_error < -0.03, "{without:?}");
    assert!(
        with.density_rel_error.abs() <= without.density_rel_error.abs() / 4.0,
        "with {} without {}",
        with.density_rel_error,
        without.density_rel_error
    );
    assert!(with.ssa_rel_error.abs() < without.ssa_rel_error.abs());
    assert!(with.misclassified_ice_fraction < without.misclassified_ice_fraction);
    let (with, without) = (go(true, 1.4, 0.0), go(false, 1.4, 0.0));
    eprintln!("DF 64³ SNR 4, smoothing 1.4, r_min 0: with {with:?}\nwithout {without:?}");
    assert!(without.density_rel_error < -0.02, "{without:?}");
    assert!(
        with.density_rel_error.abs() <= without.density_rel_error.abs() * 2.0 / 3.0,
        "with {} without {}",
        with.density_rel_error,
        without.density_rel_error
    );
    assert!(with.ssa_rel_error.abs() < without.ssa_rel_error.abs());
    assert!(with.misclassified_ice_fraction < without.misclassified_ice_fraction);
}

#[test]
fn bubble_cores_on_the_deblurred_image_leave_fewer_false_ice_voxels_near_bubbles() {
    // RG 64³ at SNR 4: false ice voxels within 3 voxels of a true bubble voxel, with the bubble
    // cores found on the deblurred image (default) and on the raw pre-smoothed image (v2 rule,
    // with its 1.5-voxel dilation). Measured 30 vs 160: the default must leave at most half.
    let smp = sample_64(Preset::Rg, 4.0);
    let truth = &smp.ct.phases.data;
    let not_bubble = truth.mapv(|p| p != 2);
    let d_bubble = snowpen_core::voxel::edt(
        not_bubble.view(),
        [1.0; 3],
        snowpen_core::voxel::Outside::Foreground,
    );
    let false_ice_near_bubbles = |bubble_cores_from_deblurred: bool| {
        let p = SegmentParams {
            bubble_cores_from_deblurred,
            ..SegmentParams::default()
        };
        let out = run(&smp.ct.grey, &p.check().unwrap(), &NoProgress).unwrap();
        out.phases
            .data
            .indexed_iter()
            .filter(|(idx, &ph)| ph == 1 && truth[*idx] != 1 && d_bubble[*idx] <= 3.0)
            .count()
    };
    let (deblurred, raw) = (false_ice_near_bubbles(true), false_ice_near_bubbles(false));
    eprintln!("false ice near bubbles: deblurred cores {deblurred}, raw cores {raw}");
    assert!(
        raw > 0,
        "the case must have false ice near bubbles to remove"
    );
    assert!(2 * deblurred <= raw, "deblurred {deblurred} vs raw {raw}");
}
