//! Helpers of `bench_segment` (also used by the segmentation experiments of `snowpen-lab`):
//! command-line options, synthetic samples, parameter overrides, process CPU time and the
//! accuracy cells of a table row.
#![allow(dead_code)]

use snowpen_core::NoProgress;
use snowpen_segment::eval::Accuracy;
use snowpen_segment::SegmentParams;
use snowpen_synth::{generate, Preset, SynthParams, SynthSample};

/// The value after option `name` (`--size 128` → `Some("128")`).
pub fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

/// A synthetic sample of `n`³ voxels of preset `p` (`snr = None`: no noise).
pub fn sample(p: Preset, n: usize, snr: Option<f64>, seed: u64) -> SynthSample {
    let mut sp = SynthParams::preset(p);
    sp.shape_zyx_vox = [n; 3];
    sp.ct.snr = snr;
    sp.seed = seed;
    generate(&sp.check().expect("synth params"), &NoProgress).expect("synth")
}

/// Default parameters with `key=value;key=value` overrides (dotted keys for nested fields,
/// values parsed as JSON or taken as strings); `""` or `"default"` gives the defaults.
pub fn params_from(spec: &str) -> SegmentParams {
    if spec.is_empty() || spec == "default" {
        return SegmentParams::default();
    }
    let mut v = serde_json::to_value(SegmentParams::default()).unwrap();
    for kv in spec.split(';') {
        let (k, val) = kv.split_once('=').expect("key=value");
        let parsed: serde_json::Value =
            serde_json::from_str(val).unwrap_or(serde_json::Value::String(val.into()));
        let mut slot = &mut v;
        for part in k.split('.') {
            slot = slot.get_mut(part).unwrap_or_else(|| panic!("no field {k}"));
        }
        *slot = parsed;
    }
    serde_json::from_value(v).expect("params")
}

/// CPU time (user + system) of this process [s], from /proc/self/stat (clock ticks of 10 ms);
/// NaN where /proc is unavailable.
pub fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let tick = |i: usize| {
        f.get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    (tick(11) + tick(12)) / 100.0
}

/// The accuracy cells of a Markdown row (misclassified ice and phase %, density and SSA error %,
/// ice components seg / true, bubble recall), `|`-separated without the outer bars.
pub fn accuracy_cells(a: &Accuracy) -> String {
    format!(
        "{:.3} | {:.3} | {:+.2} | {:+.2} | {} / {} | {:.2}",
        100.0 * a.misclassified_ice_fraction,
        100.0 * a.misclassified_phase_fraction,
        100.0 * a.density_rel_error,
        100.0 * a.ssa_rel_error,
        a.ice_components,
        a.ice_components_true,
        a.bubble_recall,
    )
}

/// Preset from its short name (`rg`, `df`, `fc`).
pub fn preset_named(name: &str) -> Preset {
    match name {
        "rg" => Preset::Rg,
        "df" => Preset::Df,
        "fc" => Preset::Fc,
        other => panic!("unknown preset {other} (expected rg, df or fc)"),
    }
}
