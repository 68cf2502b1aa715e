//! The committed fixture `fixtures/synth64/` is exactly what the code generates now.
#[path = "common/fixture_files.rs"]
mod fixture_files;

use std::path::PathBuf;

#[test]
fn committed_fixture_matches_the_generator() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(fixture_files::FIXTURE_DIR);
    let params = snowpen_synth::synth64_params().check().unwrap();
    let sample = snowpen_synth::generate(&params, &snowpen_core::NoProgress).unwrap();
    let mut total = 0;
    for (name, bytes) in fixture_files::fixture_files(&sample) {
        let path = dir.join(name);
        let committed =
            std::fs::read(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
        total += committed.len();
        assert!(
            committed == bytes,
            "{} differs from the generator output ({} vs {} bytes): run `cargo xtask fixtures` and commit",
            path.display(),
            committed.len(),
            bytes.len()
        );
    }
    assert!(
        total <= 2_000_000,
        "fixtures take {total} bytes (limit 2 MB)"
    );
}

#[test]
fn fixture_reads_back_through_the_pipeline_reader() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(fixture_files::FIXTURE_DIR);
    let params = snowpen_synth::synth64_params();
    let sample =
        snowpen_synth::generate(&params.check().unwrap(), &snowpen_core::NoProgress).unwrap();
    let voxel_m = params.voxel_size_um * 1e-6;
    let opts = snowpen_volume::ReadOptions::new(snowpen_volume::VoxelSizeChoice::user_isotropic_m(
        voxel_m,
    ));
    let imported = snowpen_volume::read_volume(dir.join("ct.tif"), &opts).unwrap();
    let grey = imported.volume.as_u16().expect("ct.tif is 16-bit");
    assert_eq!(grey.data, sample.ct.grey.data, "page k must be z slice k");
    assert_eq!(grey.voxel_size_m, [voxel_m; 3]);
    // The ImageJ calibration written into the file states the same voxel size.
    let header = imported.imagej.expect("ImageJ description");
    let stated = header
        .voxel_size_m()
        .expect("spacing and unit in the description");
    assert!((stated[2] / voxel_m - 1.0).abs() < 1e-9, "{stated:?}");
    let labels: ndarray::Array3<u32> = ndarray_npy::read_npy(dir.join("labels.npy")).unwrap();
    assert_eq!(labels, sample.micro.labels.data);
}
