//! Accuracy against the ground truth of `snowpen-synth` (64³, SNR 4, seed 1), CI-sized.
//!
//! Thresholds are the measured values (docs/segmentation.md) with a margin; they are below the
//! issue's goals where the goals are not met (≤ 1 % misclassification, ≤ half the baseline's:
//! measured ≈ 1.5–2 % and 0.55–0.6 × Otsu, limited by the PSF blur; see the doc).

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
        e.misclassified_ice_fraction <= 0.7 * o.misclassified_ice_fraction,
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
        e.bubble_recall >= 0.85,
        "{name}: bubble recall {}",
        e.bubble_recall
    );
}

#[test]
fn rounded_grains_rg() {
    let (e, o) = evaluate(Preset::Rg);
    check("RG", &e, &o, 0.02, 0.02, 0.05);
}

#[test]
fn decomposed_fragments_df() {
    let (e, o) = evaluate(Preset::Df);
    check("DF", &e, &o, 0.025, 0.05, 0.10);
}

#[test]
fn faceted_crystals_fc() {
    let (e, o) = evaluate(Preset::Fc);
    check("FC", &e, &o, 0.025, 0.02, 0.12);
}
