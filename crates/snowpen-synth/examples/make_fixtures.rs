//! Regenerates the committed fixture `fixtures/synth64/` (run by `cargo xtask fixtures`).
//!
//! `cargo run --release -p snowpen-synth --example make_fixtures [-- OUT_DIR]`
#[path = "../tests/common/fixture_files.rs"]
mod fixture_files;

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = match std::env::args().nth(1) {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../fixtures")
            .join(fixture_files::FIXTURE_DIR),
    };
    let params = snowpen_synth::synth64_params().check()?;
    let sample = snowpen_synth::generate(&params, &snowpen_core::NoProgress)?;
    std::fs::create_dir_all(&dir)?;
    let mut total = 0;
    for (name, bytes) in fixture_files::fixture_files(&sample) {
        std::fs::write(dir.join(name), &bytes)?;
        println!("{:>10} bytes  {}", bytes.len(), dir.join(name).display());
        total += bytes.len();
    }
    println!(
        "{total:>10} bytes in all ({} grains, {} bonds)",
        sample.micro.grains.len(),
        sample.micro.bonds.len()
    );
    Ok(())
}
