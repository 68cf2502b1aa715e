//! The blur-aware data term: the PSF estimate recovers a known width, the PSF setting parses
//! and is checked, user widths are converted, and the deblurred data term keeps the trivial and
//! bubble cases right (those are in `behaviour.rs`, which runs with the default `auto` PSF).

use ndarray::Array3;
use snowpen_core::{NoProgress, Volume};
use snowpen_segment::{data_term, run, PsfSetting, SegmentParams};
use snowpen_synth::{generate, Preset, SynthParams};

/// Tolerance of the PSF estimate, relative to the true σ (stated in docs/segmentation.md).
const PSF_TOLERANCE: f64 = 0.15;

fn synthetic(psf: f64, snr: Option<f64>) -> Volume<u16> {
    let mut sp = SynthParams::preset(Preset::Rg);
    sp.shape_zyx_vox = [64; 3];
    sp.ct.snr = snr;
    sp.ct.psf_sigma_vox = psf;
    sp.seed = 3;
    generate(&sp.check().unwrap(), &NoProgress).unwrap().ct.grey
}

#[test]
fn estimate_recovers_a_known_gaussian_psf_width() {
    let p = SegmentParams::default().check().unwrap();
    for (psf, snr) in [
        (0.6, Some(4.0)),
        (1.0, Some(4.0)),
        (1.5, Some(4.0)),
        (1.0, Some(50.0)),
    ] {
        let grey = synthetic(psf, snr);
        let dt = data_term(&grey, &p, &NoProgress).unwrap();
        let est = dt.psf.estimated_sigma_vox.expect("estimated");
        eprintln!("true σ {psf} SNR {snr:?}: estimated {est:.3}, {:?}", dt.psf);
        assert!(
            (est - psf).abs() <= PSF_TOLERANCE * psf,
            "true σ {psf}, SNR {snr:?}: estimated {est}"
        );
        assert_eq!(dt.psf.sigma_vox, Some(est));
        assert_eq!(dt.psf.source, "estimated from the image");
        // The fit residual is the noise level: σ_noise = |40000 − 25000| / SNR.
        let noise = 15000.0 / snr.unwrap();
        let rms = dt.psf.fit_rms_residual.unwrap();
        assert!(
            rms > 0.9 * noise && rms < 1.3 * noise + 150.0,
            "rms {rms} vs noise {noise}"
        );
    }
}

#[test]
fn sharp_images_are_not_deblurred() {
    // Several sharp balls, no blur, no noise: the estimate is below the blur threshold (or
    // the fit is exact at σ = 0), so no deconvolution is applied.
    let shape = (48, 48, 48);
    let centres = [
        [12.0, 12.0, 14.0],
        [30.0, 20.0, 33.0],
        [20.0, 34.0, 22.0],
        [36.0, 36.0, 10.0],
    ];
    let data = Array3::from_shape_fn(shape, |(k, j, i)| {
        let inside = centres.iter().any(|c| {
            (k as f64 - c[0]).powi(2) + (j as f64 - c[1]).powi(2) + (i as f64 - c[2]).powi(2)
                <= 49.0
        });
        if inside {
            30000u16
        } else {
            10000
        }
    });
    let v = Volume::new(data, 10e-6).unwrap();
    let dt = data_term(&v, &SegmentParams::default().check().unwrap(), &NoProgress).unwrap();
    let est = dt.psf.estimated_sigma_vox.unwrap();
    assert!(est < 0.3, "sharp image: estimated σ {est}");
    assert_eq!(dt.psf.sigma_vox, None);
}

#[test]
fn psf_setting_parses_checks_and_converts_units() {
    // Old configs without the field still parse (serde default = auto).
    let old: SegmentParams = serde_json::from_str(r#"{"data_smoothing_sigma_vox": 0.7}"#).unwrap();
    assert_eq!(old.psf, PsfSetting::Auto);
    assert!(old.curvature_correction && old.curvature_sigma_vox == 1.5);
    let bad_curvature = SegmentParams {
        curvature_sigma_vox: -0.5,
        ..SegmentParams::default()
    };
    let e = bad_curvature.check().unwrap_err().to_string();
    assert!(
        e.contains("curvature_sigma_vox") && e.contains("-0.5"),
        "{e}"
    );
    let off: SegmentParams = serde_json::from_str(r#"{"psf": "off"}"#).unwrap();
    assert_eq!(off.psf, PsfSetting::Off);
    let um: SegmentParams = serde_json::from_str(r#"{"psf": {"sigma_um": 15.0}}"#).unwrap();
    assert_eq!(um.psf, PsfSetting::SigmaUm(15.0));
    let bad = SegmentParams {
        psf: PsfSetting::SigmaVox(-1.0),
        ..SegmentParams::default()
    };
    let e = bad.check().unwrap_err().to_string();
    assert!(e.contains("psf") && e.contains("-1"), "{e}");
    let nan = SegmentParams {
        psf: PsfSetting::SigmaUm(f64::NAN),
        ..SegmentParams::default()
    };
    assert!(nan.check().unwrap_err().to_string().contains("psf"));
    // A user width in µm is converted with the voxel size (10 µm voxels here).
    let grey = synthetic(1.0, Some(8.0));
    let out = run(&grey, &um.check().unwrap(), &NoProgress).unwrap();
    assert!((out.summary.psf.sigma_vox.unwrap() - 1.5).abs() < 1e-12);
    assert_eq!(out.summary.psf.source, "user (µm)");
    assert_eq!(out.summary.psf.estimated_sigma_vox, None);
    let out = run(&grey, &off.check().unwrap(), &NoProgress).unwrap();
    assert_eq!(out.summary.psf.sigma_vox, None);
    assert_eq!(out.summary.psf.deblur_iterations, 0);
}
