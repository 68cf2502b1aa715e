//! Regression tests of issue #17: damaged inputs that made `snowpen smp` spin forever in the
//! shot-noise window loop (a flipped exponent bit in the `.pnt` spacing, a CSV distance of
//! 1e17 mm) now give an error naming the file and the field. Each case runs on its own thread
//! under a time limit, so a hang fails the test instead of stalling the suite.

use byteorder::{BigEndian, ByteOrder};
use snowpen_smp::shotnoise::{windows, MAX_SHOT_NOISE_WINDOWS};
use snowpen_smp::{analyse_profile, AnalysisParams, Profile};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

/// Runs `f` on a thread; panics if it has not returned within 10 s (far above the milliseconds
/// these cases take once fixed; the old code never returned).
fn bounded<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    match rx.recv_timeout(Duration::from_secs(10)) {
        Ok(v) => v,
        Err(e) => panic!("{what}: did not finish within 10 s ({e})"),
    }
}

/// A minimal valid `.pnt`: `n` samples of a sawtooth at spacing 0.004 mm, 0.01 N per count.
fn pnt_bytes(n: usize) -> Vec<u8> {
    let mut b = vec![0u8; 512 + 2 * n];
    BigEndian::write_f32(&mut b[6..10], 0.004);
    BigEndian::write_f32(&mut b[10..14], 0.01);
    BigEndian::write_i32(&mut b[358..362], n as i32);
    for i in 0..n {
        BigEndian::write_i16(&mut b[512 + 2 * i..514 + 2 * i], (i % 37) as i16 + 5);
    }
    b
}

fn analyse(path: PathBuf) -> Result<usize, String> {
    let out = path.parent().unwrap().join("out");
    let params = AnalysisParams {
        plots: false,
        ..Default::default()
    }
    .check()
    .unwrap();
    bounded(&path.display().to_string(), move || {
        analyse_profile(&path, &out, &params)
            .map(|r| r.shot_noise_windows)
            .map_err(|e| e.to_string())
    })
}

#[test]
fn pnt_with_a_flipped_exponent_bit_in_the_spacing_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.pnt");
    std::fs::write(&good, pnt_bytes(5000)).unwrap();
    // The intact file is analysed: 5000 × 0.004 mm = 20 mm → 16 windows of 2.5 mm at 50 %.
    assert_eq!(analyse(good.clone()), Ok(16));

    let mut b = pnt_bytes(5000);
    b[6] ^= 0x40; // exponent bit of the f32 spacing: 0.004 mm → about 1.4e36 mm
    assert!(BigEndian::read_f32(&b[6..10]) > 1e35);
    let bad = dir.path().join("flipped.pnt");
    std::fs::write(&bad, &b).unwrap();
    let e = analyse(bad).unwrap_err();
    assert!(e.contains("flipped.pnt") && e.contains("spatialres"), "{e}");
}

#[test]
fn pnt_whose_depth_exceeds_the_cap_is_refused() {
    // Spacing 1 mm (allowed) × 20 000 samples = 20 m, above the 10 m cap.
    let mut b = pnt_bytes(20_000);
    BigEndian::write_f32(&mut b[6..10], 1.0);
    let e = snowpen_smp::pnt::parse_pnt(&b, Path::new("deep.pnt"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("deep.pnt") && e.contains("byte 358") && e.contains("recorded depth"),
        "{e}"
    );
}

#[test]
fn csv_with_a_distance_of_1e17_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("far.csv");
    std::fs::write(&p, "distance_mm,force_N\n0,0.1\n0.004,0.2\n1e17,0.3\n").unwrap();
    let e = analyse(p).unwrap_err();
    assert!(
        e.contains("far.csv") && e.contains("line 4") && e.contains("distance"),
        "{e}"
    );
}

#[test]
fn profiles_built_in_memory_are_checked_for_the_distance_cap() {
    let e = Profile::from_samples("sim", vec![0.0, 1e17], vec![0.0, 1.0])
        .unwrap_err()
        .to_string();
    assert!(e.contains("sim") && e.contains("outside"), "{e}");
}

#[test]
fn window_loop_is_bounded_for_any_distances() {
    // Far distances: the centre would stop advancing (1e17 + 1.25 == 1e17).
    let e = bounded("windows at 1e17 mm", || {
        windows(&[0.0, 1e17], 2.5, 50.0).map(|w| w.len())
    });
    assert!(e.is_err(), "{e:?}");
    let e = bounded("windows starting at 1e17 mm", || {
        windows(&[1e17, 2e17], 2.5, 50.0).map(|w| w.len())
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("does not move"), "{e}");
    // A tiny window over a normal length: more windows than the cap.
    let e = bounded("tiny window", || {
        windows(&[0.0, 1000.0], 1e-6, 50.0).map(|w| w.len())
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains(&MAX_SHOT_NOISE_WINDOWS.to_string()), "{e}");
}

#[test]
fn window_centres_match_a_brute_force_count() {
    // Reference: every k with first + k·step < last, counted one by one.
    for (first, last, w, o) in [
        (0.0, 5.0, 2.0, 50.0),
        (0.0, 822.8, 2.5, 50.0),
        (71.8, 821.5, 1.0, 50.0),
        (-3.3, 7.7, 0.7, 25.0),
        (0.0, 1.25, 2.5, 50.0),
        (2.0, 2.0, 2.5, 50.0),
    ] {
        let n = 2001;
        let d: Vec<f64> = (0..n)
            .map(|i| first + (last - first) * i as f64 / (n - 1) as f64)
            .collect();
        let step = w - w * o / 100.0;
        let mut expected = Vec::new();
        let mut k = 0usize;
        while first + k as f64 * step < last {
            expected.push(first + k as f64 * step);
            k += 1;
        }
        let got: Vec<f64> = windows(&d, w, o).unwrap().iter().map(|x| x.0).collect();
        assert_eq!(got, expected, "{first}..{last} window {w} overlap {o}");
    }
}
