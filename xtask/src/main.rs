//! Developer automation for snowpen: `cargo xtask <task>`.
//!
//! xtask is a thin dispatcher so that it builds even when a stage crate is mid-change:
//! each benchmark is an example of the crate it measures, run in release mode.
//!
//! - `cargo xtask bench <topic> [args…]`: run `examples/bench_<topic>.rs` of the owning crate
//!   (a `-` in the topic is a `_` in the example name: `dem-snow` → `bench_dem_snow`).
//! - `cargo xtask fixtures`: regenerate the committed fixtures in `fixtures/`.
//! - `cargo xtask study [args…]`: the speed-against-error study (`docs/speed-vs-error.md`),
//!   an example of `snowpen-lab`.
use std::process::{Command, ExitCode};

/// Benchmark topics and the crate whose `examples/bench_<topic>.rs` implements each.
const BENCHES: &[(&str, &str)] = &[
    ("volume", "snowpen-volume"),
    ("synth", "snowpen-synth"),
    ("segment", "snowpen-segment"),
    ("grains", "snowpen-grains"),
    ("packing", "snowpen-packing"),
    ("dem", "snowpen-dem"),
    // Snow-like DEM scenes through the whole chain, and the comparison with Yade (issue 14).
    ("dem-snow", "snowpen-lab"),
    // Grain splitting on PoreSpy's microstructures, exact and through CT (issue 21).
    ("grains-external", "snowpen-lab"),
    // The active zone on snow-like samples at rest (issue 15).
    ("active-zone", "snowpen-lab"),
    // The reference study's run 2 (issue 15 item 4).
    ("study-run2", "snowpen-lab"),
];

fn cargo_run(package: &str, example: &str, args: &[String]) -> ExitCode {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .args([
            "run",
            "--release",
            "-p",
            package,
            "--example",
            example,
            "--",
        ])
        .args(args)
        .status();
    match status {
        Ok(s) if s.success() => ExitCode::SUCCESS,
        Ok(s) => {
            eprintln!("xtask: `{example}` of {package} failed ({s})");
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("xtask: could not start cargo: {e}");
            ExitCode::FAILURE
        }
    }
}

fn usage() -> ExitCode {
    eprintln!("usage: cargo xtask bench <topic> [args…] | cargo xtask fixtures | cargo xtask study [args…]");
    eprintln!(
        "bench topics: {}",
        BENCHES.iter().map(|b| b.0).collect::<Vec<_>>().join(", ")
    );
    ExitCode::FAILURE
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("bench") => {
            let Some(topic) = args.get(1) else {
                return usage();
            };
            match BENCHES.iter().find(|(t, _)| t == topic) {
                Some((t, krate)) => {
                    cargo_run(krate, &format!("bench_{}", t.replace('-', "_")), &args[2..])
                }
                None => usage(),
            }
        }
        Some("fixtures") => cargo_run("snowpen-synth", "make_fixtures", &args[1..]),
        Some("study") => cargo_run("snowpen-lab", "study", &args[1..]),
        _ => usage(),
    }
}
