//! Encoding of the committed fixture `fixtures/synth64/` (shared by `examples/make_fixtures.rs`
//! and the test that checks the committed bytes).
//!
//! Files: `ct.tif` (u16 grey image, multi-page little-endian TIFF with ImageJ calibration,
//! written by `snowpen-volume`), `phases.npy` (u8: 0 liquid, 1 ice, 2 bubble),
//! `labels.npy` (u32 grain labels, 0 = not ice), `bonds.csv`, `grains.csv`, `params.json`.

use ndarray_npy::WriteNpyExt;
use snowpen_synth::{SampleStats, SynthSample, STAGE_VERSION};

/// Name of the fixture directory under `fixtures/`.
pub const FIXTURE_DIR: &str = "synth64";

/// `(file name, bytes)` of every fixture file, in a fixed order.
pub fn fixture_files(s: &SynthSample) -> Vec<(&'static str, Vec<u8>)> {
    let mut out = Vec::new();
    let mut npy = |name: &'static str, write: &dyn Fn(&mut Vec<u8>)| {
        let mut buf = Vec::new();
        write(&mut buf);
        out.push((name, buf));
    };
    let tmp = tempfile::tempdir().expect("temporary directory");
    let tif = tmp.path().join("ct.tif");
    snowpen_volume::write_tiff(
        &tif,
        &s.ct.grey,
        &snowpen_volume::TiffWriteOptions::default(),
    )
    .expect("TIFF writer");
    npy("ct.tif", &|b| {
        b.extend(std::fs::read(&tif).expect("read back TIFF"))
    });
    npy("phases.npy", &|b| {
        s.ct.phases.data.write_npy(b).expect("in-memory NPY")
    });
    npy("labels.npy", &|b| {
        s.micro.labels.data.write_npy(b).expect("in-memory NPY")
    });

    out.push((
        "bonds.csv",
        snowpen_core::bonds_csv(&s.micro.bonds).into_bytes(),
    ));

    let mut grains = String::from(
        "id,voxel_count,equivalent_radius_m,touches_boundary,source_body,nominal_equivalent_radius_m,nominal_center_x_m,nominal_center_y_m,nominal_center_z_m\n",
    );
    for g in &s.micro.grains {
        grains.push_str(&format!(
            "{},{},{:?},{},{},{:?},{:?},{:?},{:?}\n",
            g.id,
            g.voxel_count,
            g.equivalent_radius_m,
            g.touches_boundary,
            g.source_body.map(|b| b.to_string()).unwrap_or_default(),
            g.nominal_equivalent_radius_m,
            g.nominal_center_m[0],
            g.nominal_center_m[1],
            g.nominal_center_m[2]
        ));
    }
    out.push(("grains.csv", grains.into_bytes()));

    let meta = serde_json::json!({
        "generator": "snowpen-synth",
        "stage_version": STAGE_VERSION,
        "regenerate_with": "cargo xtask fixtures",
        "seed": s.params.seed,
        "voxel_size_m": s.micro.labels.voxel_size_m[0],
        "shape_zyx_vox": s.params.shape_zyx_vox,
        "axis_order": "arrays are (z, y, x), C order; positions [x, y, z] in metres; voxel (k, j, i) centre = ((i + 0.5) δ, (j + 0.5) δ, (k + 0.5) δ)",
        "files": {
            "ct.tif": "u16 simulated CT grey image, 64 pages (z slices, page 0 = bottom), little-endian, ImageJ calibration in µm",
            "phases.npy": "u8 true phases: 0 pore liquid (1-chloronaphthalene), 1 ice, 2 air bubble",
            "labels.npy": "u32 true grain labels: 0 not ice, 1..=n grains (each one 26-connected component)",
            "bonds.csv": "true bonds: grain pair a < b, neck area [m²] (Cauchy–Crofton on the label interface), centroid [m], unit normal a → b, neck radius [m]",
            "grains.csv": "grains: voxel count, equivalent radius [m], border flag, generating body",
        },
        "params": s.params,
        "stats": SampleStats::measure(&s.micro),
        "generation_report": s.micro.report,
        "ct_report": s.ct.report,
    });
    let mut json = serde_json::to_string_pretty(&meta).expect("serialisable");
    json.push('\n');
    out.push(("params.json", json.into_bytes()));
    out
}
