//! `snowpen penetrate` on external packings:
//! - a listed bond whose clumps do not touch (issue #17, item 5): an error naming the bonds
//!   file, the count and the flag that allows it; nothing is committed to the cache;
//! - a push shorter than one SMP spacing: the binned curve has one sample, which no `.pnt` file
//!   can hold; the run still succeeds (it used to fail in the post stage), `post_report.json`
//!   says why `simulated.pnt` is missing, and `--out` gets the `.pnt` of a longer push.

use serde_json::Value;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_snowpen");

mod common;

#[test]
fn a_lost_bond_is_an_error_unless_allowed() {
    let dir = tempfile::tempdir().unwrap();
    let sp = dir.path().join("spheres.csv");
    let bp = dir.path().join("bonds.csv");
    // Clumps 1 and 2 touch exactly; clump 3 is 10 µm away from clump 2.
    std::fs::write(
        &sp,
        "x_m,y_m,z_m,r_m,clump\n0.001,0.001,0.001,1e-4,1\n0.0012,0.001,0.001,1e-4,2\n\
         0.00141,0.001,0.001,1e-4,3\n",
    )
    .unwrap();
    std::fs::write(&bp, "clump_a,clump_b,area_m2\n1,2,1e-9\n2,3,1e-9\n").unwrap();
    let work = dir.path().join("work");
    let out = Command::new(BIN)
        .arg("--workdir")
        .arg(&work)
        .args(["--quiet", "penetrate", "--spheres"])
        .arg(&sp)
        .arg("--bonds")
        .arg(&bp)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("bonds.csv")
            && err.contains("1 of 2 listed bonds")
            && err.contains("(2, 3)")
            && err.contains("--allow-lost-bonds"),
        "{err}"
    );
    let committed: Vec<String> = std::fs::read_dir(work.join("stages/packing"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    assert!(committed.is_empty(), "{committed:?}");
}

/// A 4 × 4 × 2 lattice of touching, face-bonded spheres (r = 0.1 mm).
fn lattice(dir: &std::path::Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let (s, b) = common::bonded_lattice_csv([4, 4, 2], 1e-4);
    let (sp, bp) = (dir.join("spheres.csv"), dir.join("bonds.csv"));
    std::fs::write(&sp, s).unwrap();
    std::fs::write(&bp, b).unwrap();
    (sp, bp)
}

fn penetrate(dir: &std::path::Path, target_depth_m: f64) -> std::path::PathBuf {
    let (sp, bp) = lattice(dir);
    let cfg = dir.join("pen.toml");
    std::fs::write(
        &cfg,
        format!(
            "[dem]\nyoung_modulus_pa = 1e7\nprobe_speed_m_per_s = 0.5\nprobe_radius_m = 1.2e-4\n\
             target_depth_m = {target_depth_m:e}\nstart_gap_m = 1e-7\nsnapshot_count = 0\n\
             moving_average_samples = 5\nsmp_spacing_mm = 0.004\ncheckpoint_interval_s = 0\n"
        ),
    )
    .unwrap();
    let out_dir = dir.join("out");
    let out = Command::new(BIN)
        .arg("--workdir")
        .arg(dir.join("work"))
        .args(["--quiet", "penetrate", "--spheres"])
        .arg(&sp)
        .arg("--bonds")
        .arg(&bp)
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(&out_dir)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "snowpen failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out_dir
}

fn post_report(out_dir: &std::path::Path) -> Value {
    let path = std::fs::read_dir(out_dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.file_name().is_some_and(|n| n == "post_report.json"))
        .unwrap_or_else(|| panic!("no post_report.json in {}", out_dir.display()));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn a_push_shorter_than_one_smp_spacing_succeeds_without_a_pnt_file() {
    let dir = tempfile::tempdir().unwrap();
    // 1 µm: a quarter of the 4 µm spacing, so the binned curve has a single sample.
    let out_dir = penetrate(dir.path(), 1e-6);
    let report = post_report(&out_dir);
    let why = report["pnt_error"]
        .as_str()
        .unwrap_or_else(|| panic!("{report}"));
    assert!(
        why.contains("1 sample") && why.contains("at least 2"),
        "{why}"
    );
    assert!(!out_dir.join("simulated.pnt").exists());
}

#[test]
fn a_push_over_several_spacings_writes_the_pnt_file() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = penetrate(dir.path(), 2e-5);
    let report = post_report(&out_dir);
    assert!(report.get("pnt_error").is_none(), "{report}");
    assert!(out_dir.join("simulated.pnt").exists());
}
