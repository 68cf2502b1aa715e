//! Analyse SMP profiles from the command line (what `snowpen smp` does):
//! `cargo run -p snowpen-smp --example smp -- OUT_DIR FILE.pnt [FILE.csv …]`.

use snowpen_smp::{analyse_profiles, AnalysisParams};
use std::path::PathBuf;

fn main() {
    let mut args = std::env::args().skip(1).map(PathBuf::from);
    let Some(out) = args.next() else {
        eprintln!("usage: smp OUT_DIR FILE…");
        std::process::exit(2);
    };
    let files: Vec<PathBuf> = args.collect();
    let params = AnalysisParams::default()
        .check()
        .expect("default parameters are valid");
    let mut failed = 0;
    for (f, r) in files.iter().zip(analyse_profiles(&files, &out, &params)) {
        match r {
            Ok(rep) => println!(
                "{}: {} samples, {:.1} mm, mean {:.3} N, peak {:.2} N, {} files",
                f.display(),
                rep.sample_count,
                rep.length_mm,
                rep.force.mean_n,
                rep.force.peak_n,
                rep.files.len()
            ),
            Err(e) => {
                failed += 1;
                eprintln!("error: {e}");
            }
        }
    }
    std::process::exit(if failed > 0 { 1 } else { 0 });
}
