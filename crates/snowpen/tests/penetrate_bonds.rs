//! `snowpen penetrate` on an external packing with a listed bond whose clumps do not touch
//! (issue #17, item 5): an error naming the bonds file, the count and the flag that allows it;
//! nothing is committed to the cache.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_snowpen");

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
