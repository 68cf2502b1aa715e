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
