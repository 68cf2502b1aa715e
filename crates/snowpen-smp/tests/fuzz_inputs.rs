//! Fuzzing of the SMP inputs (issue #17): `.pnt` files and `distance_mm,force_N` CSVs (ours,
//! snowmicropyn's export, SnowEx's columns), mutated deterministically.
//!
//! Per case, on its own thread under a time limit: no panic, no hang; a refused input names the
//! file and the field (`.pnt`: the header field or byte; CSV: the line); an accepted input
//! passes `Profile::check` and the whole `smp` analysis (shot noise, P2015, CR2020) either
//! succeeds or fails with an error naming the profile.

use byteorder::{BigEndian, ByteOrder};
use snowpen_core::fuzz::{self, mutate_bytes, mutate_text, FuzzRng, Fuzzer, Verdict};
use snowpen_smp::analyse::analyse_loaded;
use snowpen_smp::{AnalysisParams, Profile};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

const PNT_CASES: usize = 2500;
const CSV_CASES: usize = 2500;

fn pnt_seed(n: usize) -> Vec<u8> {
    let mut b = vec![0u8; 512 + 2 * n];
    BigEndian::write_i16(&mut b[0..2], 406);
    BigEndian::write_f32(&mut b[6..10], 0.004_132);
    BigEndian::write_f32(&mut b[10..14], 0.001_293);
    for (k, v) in [2017i16, 1, 12, 7, 39, 26].iter().enumerate() {
        BigEndian::write_i16(&mut b[20 + 2 * k..22 + 2 * k], *v);
    }
    BigEndian::write_f32(&mut b[64..68], 20.0);
    BigEndian::write_i32(&mut b[358..362], n as i32);
    let mut x = 12345u32;
    for i in 0..n {
        x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
        let v = 200 + (i as i32 % 97) + (x >> 24) as i32;
        BigEndian::write_i16(&mut b[512 + 2 * i..514 + 2 * i], v as i16);
    }
    b
}

fn csv_seeds() -> Vec<String> {
    let mut ours = String::from("distance_mm,force_N\n");
    let mut smp = String::from("# Exported by snowmicropyn\ndistance [mm],force [N]\n");
    let mut snowex = String::from("Depth (mm),Force (N),Quality\n");
    for i in 0..600 {
        let d = i as f64 * 0.004_134;
        let f = 0.05 + 0.01 * ((i * 37 % 101) as f64) / 101.0;
        writeln!(ours, "{d},{f}").unwrap();
        writeln!(smp, "{d:.6},{f:.6}").unwrap();
        writeln!(snowex, "{d:.4},{f:.5},ok").unwrap();
    }
    vec![ours, smp, snowex]
}

/// Reads `path` as a profile and analyses it; the verdict of one case.
fn read_and_analyse(path: PathBuf, out: PathBuf, is_pnt: bool) -> Verdict {
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    match Profile::read(&path) {
        Err(e) => {
            let m = e.to_string();
            let field = if is_pnt {
                m.contains("byte ") || m.contains("header") || m.contains("force samples")
            } else {
                m.contains("line ")
            };
            if m.contains(&name) && field {
                Verdict::Rejected
            } else {
                Verdict::Failed(format!("error lacks the file or field: {m}"))
            }
        }
        Ok(p) => {
            if let Err(e) = p.check() {
                return Verdict::Failed(format!("accepted profile fails its check: {e}"));
            }
            let params = AnalysisParams {
                plots: false,
                ..Default::default()
            }
            .check()
            .unwrap();
            match analyse_loaded(&p, &out, &params) {
                Ok(r) if r.sample_count == p.len() => Verdict::Accepted,
                Ok(r) => Verdict::Failed(format!(
                    "{} samples reported of {}",
                    r.sample_count,
                    p.len()
                )),
                // Too few samples or a constant spacing of 0 are legitimate refusals of the
                // analysis; they must still say which profile.
                Err(e) if e.to_string().contains(&p.name) || e.to_string().contains(&name) => {
                    Verdict::Accepted
                }
                Err(e) if e.to_string().contains("shot-noise") => Verdict::Accepted,
                Err(e) => Verdict::Failed(format!("analysis error names no profile: {e}")),
            }
        }
    }
}

fn keep_dir() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-failures/snowpen-smp")
}

#[test]
fn fuzz_pnt_and_profile_csv() {
    let dir = tempfile::tempdir().unwrap();
    let mut fz = Fuzzer::new(Duration::from_secs(10), &keep_dir());
    let pnt = pnt_seed(1500);
    let mut rng = FuzzRng::new(fuzz::seed(0x5EED_0017));
    for k in 0..fuzz::cases(PNT_CASES) {
        // A fresh directory per case (overwriting files is slow on ext4: it flushes them).
        let case_dir = dir.path().join(format!("p{k}"));
        std::fs::create_dir_all(&case_dir).unwrap();
        let path = case_dir.join("case.pnt");
        // Every tenth case mutates twice (compound damage).
        let mut b = mutate_bytes(&pnt, &mut rng);
        if k % 10 == 0 {
            b = mutate_bytes(&b, &mut rng);
        }
        std::fs::write(&path, &b).unwrap();
        let (p, out) = (path.clone(), case_dir.join("out"));
        fz.case("pnt", &format!("case{k}"), &case_dir, move || {
            read_and_analyse(p, out, true)
        });
    }
    let seeds = csv_seeds();
    for k in 0..fuzz::cases(CSV_CASES) {
        let case_dir = dir.path().join(format!("c{k}"));
        std::fs::create_dir_all(&case_dir).unwrap();
        let path = case_dir.join("case.csv");
        let seed = &seeds[k % seeds.len()];
        let mut b = mutate_text(seed, &mut rng);
        if k % 10 == 0 {
            b = mutate_text(&String::from_utf8_lossy(&b), &mut rng);
        }
        std::fs::write(&path, &b).unwrap();
        let (p, out) = (path.clone(), case_dir.join("out"));
        fz.case("profile-csv", &format!("case{k}"), &case_dir, move || {
            read_and_analyse(p, out, false)
        });
    }
    // The fuzz must exercise both outcomes for each format.
    for (name, s) in fz.targets() {
        assert!(s.accepted > 0 && s.rejected > 0, "{name}: {s:?}");
    }
    fz.finish();
}

// Regression cases found by this fuzz (each was a failure before its fix).

/// `pnt` case 12: a force-sample count of 0 was accepted and gave an empty profile that failed
/// its own check (and later the analysis).
#[test]
fn regression_pnt_with_zero_force_samples_is_refused() {
    let mut b = pnt_seed(10);
    BigEndian::write_i32(&mut b[358..362], 0);
    let e = snowpen_smp::pnt::parse_pnt(&b, Path::new("zero.pnt"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("zero.pnt") && e.contains("byte 358") && e.contains("at least one"),
        "{e}"
    );
}
