//! Helpers of the segmentation experiments (`diag_*` examples): the accuracy row of their
//! tables, the forward-model levels, the outer loop over presets and SNRs and a segmentation
//! without pre-processing. The helpers `bench_segment` also uses (options, samples, parameter
//! overrides, CPU time, accuracy cells) are that example's `common` module, included here.

use ndarray::Array3;
use snowpen_core::{NoProgress, Volume};
use snowpen_segment::eval::compare;
use snowpen_segment::run;
use snowpen_segment::{ClassRole, PsfSetting, SegmentOutput, SegmentParams};
use snowpen_synth::SynthSample;

#[path = "../../snowpen-segment/examples/common/mod.rs"]
mod bench;
pub use bench::{accuracy_cells, arg, cpu_seconds, params_from, preset_named, sample};

/// Comma-separated numbers (`"1,2.5"`).
pub fn numbers(s: &str) -> Vec<f64> {
    s.split(',').map(|x| x.parse().expect("number")).collect()
}

/// One Markdown row of the experiments: misclassified ice and phase %, density and SSA error %,
/// ice components, bubble recall, CPU s.
pub fn accuracy_row(label: &str, seg: &Array3<u8>, truth: &Array3<u8>, voxel_m: f64, cpu: f64) {
    let a = compare(seg.view(), truth.view(), voxel_m);
    println!("| {label} | {} | {cpu:.1} |", accuracy_cells(&a));
}

/// Header of [`accuracy_row`] tables.
pub const ACCURACY_HEADER: &str = "| sample / method | misclassified ice % | misclassified phase % | density error % | SSA error % | components seg / true | bubble recall | CPU s |\n|---|---|---|---|---|---|---|---|";

/// Forward-model levels read from a segmentation's summary (grey units; PSF in voxels).
pub struct Levels {
    /// Gaussian PSF σ the pipeline used or estimated (1 if neither).
    pub psf_sigma_vox: f64,
    /// Ice mean.
    pub ice: f32,
    /// Mean of the heaviest pore class that is not a bubble (the liquid).
    pub liquid: f32,
    /// Bubble mean, if the model has a bubble class.
    pub bubble: Option<f32>,
    /// Estimated ice/liquid contrast over the noise σ (4 if not estimated).
    pub snr: f64,
}

impl Levels {
    /// The forward model's numbers: (PSF σ [voxels], ice level, liquid level, bubble level — the
    /// liquid's without a bubble class —, ice − liquid contrast).
    pub fn forward(&self) -> (f64, f32, f32, f32, f32) {
        let bubble = self.bubble.unwrap_or(self.liquid);
        (
            self.psf_sigma_vox,
            self.ice,
            self.liquid,
            bubble,
            self.ice - self.liquid,
        )
    }
}

/// [`Levels`] of `out` (its grey-level model, PSF and SNR estimates).
pub fn levels(out: &SegmentOutput) -> Levels {
    let m = &out.summary.grey_model;
    Levels {
        psf_sigma_vox: out
            .summary
            .psf
            .sigma_vox
            .or(out.summary.psf.estimated_sigma_vox)
            .unwrap_or(1.0),
        ice: m.class(ClassRole::Ice).expect("ice class").mean as f32,
        liquid: m
            .classes
            .iter()
            .filter(|c| c.role != ClassRole::Ice && c.role != ClassRole::AirBubble)
            .max_by(|a, b| a.weight.total_cmp(&b.weight))
            .expect("liquid class")
            .mean as f32,
        bubble: m.class(ClassRole::AirBubble).map(|c| c.mean as f32),
        snr: out.summary.psf.estimated_snr.unwrap_or(4.0),
    }
}

/// The experiments' outer loop: for every preset of `--presets` (default `rg,df,fc`) and SNR of
/// `--snr` (default 4), a `--size`³ sample (default 128, seed 1) segmented with the default
/// parameters; prints the table header once and the default's row, then calls
/// `f(preset name, snr, sample, default output, default CPU s)`.
pub fn each_default_segmentation(
    args: &[String],
    mut f: impl FnMut(&str, f64, &SynthSample, &SegmentOutput, f64),
) {
    let n: usize = arg(args, "--size").map_or(128, |s| s.parse().expect("--size"));
    let snrs = numbers(&arg(args, "--snr").unwrap_or("4".into()));
    let presets = arg(args, "--presets").unwrap_or("rg,df,fc".into());
    println!("{ACCURACY_HEADER}");
    for p in presets.split(',') {
        for &snr in &snrs {
            let smp = sample(preset_named(p), n, Some(snr), 1);
            let c0 = cpu_seconds();
            let params = SegmentParams::default()
                .check()
                .expect("default parameters");
            let out = run(&smp.ct.grey, &params, &NoProgress).expect("segmentation");
            let cpu = cpu_seconds() - c0;
            accuracy_row(
                &format!("{p} snr {snr} / default"),
                &out.phases.data,
                &smp.ct.phases.data,
                smp.ct.grey.voxel_size_m[0],
                cpu,
            );
            f(p, snr, &smp, &out, cpu);
        }
    }
}

/// (Δu − u_nn, |∇u|) of `s` at (k, j, i) by central differences (borders replicated), with
/// `u_nn = ∇uᵀ H ∇u / (|∇u|² + eps2)` (`eps2` blends the normal out in flat regions). The
/// library's version (`curvature`) is private and has no `eps2`.
pub fn tangential_laplacian_at(
    s: &Array3<f32>,
    k: usize,
    j: usize,
    i: usize,
    eps2: f32,
) -> (f32, f32) {
    let (nz, ny, nx) = s.dim();
    let c = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    let at = |dz: isize, dy: isize, dx: isize| {
        s[[
            c(k as isize + dz, nz),
            c(j as isize + dy, ny),
            c(i as isize + dx, nx),
        ]]
    };
    let o = at(0, 0, 0);
    let (gx, gy, gz) = (
        0.5 * (at(0, 0, 1) - at(0, 0, -1)),
        0.5 * (at(0, 1, 0) - at(0, -1, 0)),
        0.5 * (at(1, 0, 0) - at(-1, 0, 0)),
    );
    let g2 = gx * gx + gy * gy + gz * gz;
    let hxx = at(0, 0, 1) - 2.0 * o + at(0, 0, -1);
    let hyy = at(0, 1, 0) - 2.0 * o + at(0, -1, 0);
    let hzz = at(1, 0, 0) - 2.0 * o + at(-1, 0, 0);
    let hxy = 0.25 * (at(0, 1, 1) - at(0, 1, -1) - at(0, -1, 1) + at(0, -1, -1));
    let hxz = 0.25 * (at(1, 0, 1) - at(1, 0, -1) - at(-1, 0, 1) + at(-1, 0, -1));
    let hyz = 0.25 * (at(1, 1, 0) - at(1, -1, 0) - at(-1, 1, 0) + at(-1, -1, 0));
    let unn = (gx * gx * hxx
        + gy * gy * hyy
        + gz * gz * hzz
        + 2.0 * (gx * gy * hxy + gx * gz * hxz + gy * gz * hyz))
        / (g2 + eps2).max(f32::MIN_POSITIVE);
    (hxx + hyy + hzz - unn, g2.sqrt())
}

/// Segments an already pre-processed data image `u` (grey units) with every pre-processing of
/// [`run`] off (`psf = off`, no data smoothing, no curvature correction): the experiments'
/// way of testing a replacement for those steps.
pub fn segment_preprocessed(u: Array3<f32>, voxel_m: f64) -> SegmentOutput {
    let vol = Volume::new(u, voxel_m).expect("data image volume");
    let params = SegmentParams {
        psf: PsfSetting::Off,
        data_smoothing_sigma_vox: Some(0.0),
        curvature_correction: false,
        ..SegmentParams::default()
    };
    run(&vol, &params.check().expect("parameters"), &NoProgress).expect("segmentation")
}
