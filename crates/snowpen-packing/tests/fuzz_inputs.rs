//! Fuzzing of the external packing CSVs (issue #17): the spheres file and the bonds file of
//! `snowpen penetrate`, mutated deterministically (extreme numbers, missing or duplicated
//! lines and fields, truncations, bit flips).
//!
//! Per case, on its own thread under a time limit: no panic, no hang; a refused input names the
//! file and the line, column or header; an accepted input passes `check_packing` and its bond
//! counts add up.

use snowpen_core::fuzz::{self, mutate_text, FuzzRng, Fuzzer, Verdict};
use snowpen_packing::io::check_packing;
use snowpen_packing::{read_external_csv, BondCounts};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

const CASES_PER_FILE: usize = 1000;

/// A chain of 8 clumps along x (one or two spheres each), neighbours touching; bonds between
/// neighbours.
fn seeds() -> (String, String) {
    let mut s = String::from("x_m,y_m,z_m,r_m,clump\n");
    let mut b = String::from("clump_a,clump_b,area_m2\n");
    let r = 1e-4;
    for k in 0..8u32 {
        let x = 0.01 + k as f64 * 2.0 * r;
        writeln!(s, "{x:?},0.02,0.03,{r:?},{k}").unwrap();
        if k % 2 == 0 {
            writeln!(s, "{x:?},{:?},0.03,{:?},{k}", 0.02 + 0.5 * r, 0.8 * r).unwrap();
        }
        if k > 0 {
            writeln!(b, "{},{k},{:?}", k - 1, 1e-9 + k as f64 * 1e-11).unwrap();
        }
    }
    (s, b)
}

fn case(sp: PathBuf, bp: PathBuf) -> Verdict {
    match read_external_csv(&sp, Some(&bp), 0.0) {
        Err(e) => {
            let m = e.to_string();
            let names_file = m.contains("spheres.csv") || m.contains("bonds.csv");
            let names_field = m.contains("column `")
                || m.contains("header")
                || m.contains("line ")
                || m.contains("no sphere");
            if names_file && names_field {
                Verdict::Rejected
            } else {
                Verdict::Failed(format!("error lacks the file or field: {m}"))
            }
        }
        Ok(p) => {
            if let Err(e) = check_packing(&p, &sp) {
                return Verdict::Failed(format!("accepted packing fails its check: {e}"));
            }
            let c = BondCounts::of(&p);
            if c.kept + c.lost != c.listed || c.contacts < c.kept {
                return Verdict::Failed(format!("bond counts do not add up: {c:?}"));
            }
            Verdict::Accepted
        }
    }
}

fn keep_dir() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-failures/snowpen-packing")
}

#[test]
fn fuzz_spheres_and_bonds_csv() {
    let dir = tempfile::tempdir().unwrap();
    let (spheres, bonds) = seeds();
    let mut fz = Fuzzer::new(Duration::from_secs(10), &keep_dir());
    let mut rng = FuzzRng::new(fuzz::seed(0x5EED_0005));
    for k in 0..fuzz::cases(2 * CASES_PER_FILE) {
        // A fresh directory per case (overwriting files is slow on ext4: it flushes them).
        let d = dir.path().join(format!("c{k}"));
        std::fs::create_dir_all(&d).unwrap();
        let (sp, bp) = (d.join("spheres.csv"), d.join("bonds.csv"));
        let spheres_target = k % 2 == 0;
        let (mut s, mut b) = (spheres.clone().into_bytes(), bonds.clone().into_bytes());
        let m = if spheres_target { &mut s } else { &mut b };
        *m = mutate_text(&String::from_utf8_lossy(m), &mut rng);
        if k % 10 < 2 {
            *m = mutate_text(&String::from_utf8_lossy(m), &mut rng);
        }
        std::fs::write(&sp, &s).unwrap();
        std::fs::write(&bp, &b).unwrap();
        let target = if spheres_target {
            "spheres-csv"
        } else {
            "bonds-csv"
        };
        let (a, c) = (sp.clone(), bp.clone());
        fz.case(target, &format!("case{k}"), &d, move || case(a, c));
    }
    for (name, s) in fz.targets() {
        assert!(s.accepted > 0 && s.rejected > 0, "{name}: {s:?}");
    }
    fz.finish();
}
