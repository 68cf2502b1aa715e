//! Tests on the real SMP files in `../shared/data` (read in place, never copied into the repo)
//! and snowmicropyn's golden outputs for S37M0876.pnt.

use snowpen_smp::output::read_table_csv;
use snowpen_smp::{analyse_profiles, AnalysisParams, Parameterization, Profile};
use std::path::PathBuf;

fn data(rel: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(rel);
    assert!(
        p.exists(),
        "shared reference data missing: {} (see /work/shared/data/SOURCES.md)",
        p.display()
    );
    p
}

const S37: &str = "snowmicropyn/S37M0876.pnt";
const SNEX: [&str; 3] = [
    "snowex_2s7_smp_microct/SMP/SNEX20_SMP_S19M1255_2S7_20200208.PNT",
    "snowex_2s7_smp_microct/SMP/SNEX20_SMP_S19M1256_2S7_20200208.PNT",
    "snowex_2s7_smp_microct/SMP/SNEX20_SMP_S19M1257_2S7_20200208.PNT",
];

#[test]
fn s37m0876_header_and_samples() {
    let p = Profile::from_pnt(&data(S37)).unwrap();
    let snowpen_smp::profile::ProfileSource::Pnt(h) = &p.source else {
        panic!()
    };
    assert_eq!(h.force_sample_count, 199_106);
    assert_eq!(h.samples_count_field, 200_661);
    assert_eq!(p.len(), 199_106);
    assert_eq!(h.firmware, 406);
    assert_eq!(h.tip_diameter_um, 5000);
    assert_eq!(h.overload_n, 41);
    assert_eq!(h.sensor_sensitivity_pc_per_n, 118);
    assert!((h.spatial_resolution_mm - 0.004_132_23).abs() < 1e-8);
    assert!((h.force_conversion_n_per_count - 0.001_293_2).abs() < 1e-7);
    assert_eq!(h.speed_mm_per_s, 20.0);
    assert_eq!(h.timestamp.unwrap().to_string(), "2017-01-12T07:39:26");
    assert_eq!((h.north_flag, h.east_flag), ('N', 'E'));
    assert!((h.latitude_deg.unwrap() - 46.8297).abs() < 1e-4);
    assert!((h.longitude_deg.unwrap() - 9.80929).abs() < 1e-4);
    // SOURCES.md: recorded depth ≈ 822.8 mm, max force ≈ 41.2 N; markers from the .ini.
    assert!((p.distance_mm.last().unwrap() - 822.8).abs() < 0.1);
    let fmax = p.force_n.iter().copied().fold(f64::MIN, f64::max);
    assert!((fmax - 41.2).abs() < 0.1, "{fmax}");
    assert_eq!((p.surface_mm, p.ground_mm), (Some(71.8), Some(821.5)));
}

#[test]
fn snowex_files_use_hemisphere_flags_and_their_own_counts() {
    let counts = [229_900, 229_900, 224_086];
    for (f, n) in SNEX.iter().zip(counts) {
        let p = Profile::from_pnt(&data(f)).unwrap();
        let snowpen_smp::profile::ProfileSource::Pnt(h) = &p.source else {
            panic!()
        };
        assert_eq!(p.len(), n, "{f}");
        assert_eq!(h.east_flag, 'W', "{f}");
        // Grand Mesa, Colorado: about 39° N, 108° W.
        let (lat, lon) = (h.latitude_deg.unwrap(), h.longitude_deg.unwrap());
        assert!(
            (38.5..39.5).contains(&lat) && (-108.5..-107.5).contains(&lon),
            "{f}: {lat} {lon}"
        );
        assert_eq!(h.overload_n, 40);
        assert_eq!(h.timestamp.unwrap().year, 2000); // clock never set (SOURCES.md)
        let len = p.distance_mm.last().unwrap();
        assert!((len - n as f64 * 0.004134).abs() < 1.0, "{f}: {len}");
    }
}

/// snowmicropyn's own golden test: P2015 and CR2020 on S37M0876.pnt to 1e-6.
#[test]
fn reproduces_snowmicropyn_p2015_and_cr2020_to_1e6() {
    let p = Profile::from_pnt(&data(S37)).unwrap();
    for (par, file) in [
        (Parameterization::P2015, "snowmicropyn/P2015_ref.csv"),
        (Parameterization::CR2020, "snowmicropyn/CR2020_ref.csv"),
    ] {
        let (names, reference) = read_table_csv(&data(file)).unwrap();
        let n = par.short_name();
        assert_eq!(
            names,
            vec![
                "distance".to_string(),
                format!("{n}_density"),
                format!("{n}_ssa")
            ]
        );
        let ours = par.compute(&p.distance_mm, &p.force_n).unwrap();
        assert_eq!(ours.len(), reference.len(), "{n} row count");
        let mut worst = 0.0f64;
        for (o, r) in ours.iter().zip(&reference) {
            let vals = [Some(o.distance_mm), o.density_kg_m3, o.ssa_m2_per_kg];
            for (v, rv) in vals.iter().zip(r) {
                let (v, rv) = (v.expect("defined"), rv.expect("defined"));
                worst = worst.max((v - rv).abs());
            }
        }
        // The reference is printed with %.6f: allow its rounding (5e-7) plus 1e-6.
        assert!(worst <= 1e-6 + 5e-7, "{n}: worst abs difference {worst:e}");
        // Stronger: printed like the reference (%.6f), nearly every field is the same text.
        let text = std::fs::read_to_string(data(file)).unwrap();
        let mut differing = 0;
        for (o, line) in ours.iter().zip(text.lines().skip(1)) {
            let mine = format!(
                "{:.6},{:.6},{:.6}",
                o.distance_mm,
                o.density_kg_m3.unwrap(),
                o.ssa_m2_per_kg.unwrap()
            );
            differing += (mine != line) as usize;
        }
        eprintln!(
            "{n}: {} rows, worst abs difference {worst:e}, {differing} rows print differently",
            ours.len()
        );
        assert_eq!(differing, 0, "{n}: rows differ in print");
    }
}

#[test]
fn batch_continues_past_a_bad_file_and_writes_every_output() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.pnt");
    std::fs::write(&bad, vec![0u8; 300]).unwrap();
    let params = AnalysisParams {
        plots: true,
        ..Default::default()
    }
    .check()
    .unwrap();
    let out = dir.path().join("out");
    let inputs = vec![bad.clone(), data(S37)];
    let res = analyse_profiles(&inputs, &out, &params);
    assert_eq!(res.len(), 2);
    let e = res[0].as_ref().unwrap_err().to_string();
    assert!(e.contains("broken.pnt") && e.contains("512 bytes"), "{e}");
    let r = res[1].as_ref().unwrap();
    assert_eq!(r.sample_count, 199_106);
    for f in [
        "samples.csv",
        "shotnoise.csv",
        "P2015.csv",
        "CR2020.csv",
        "profile.png",
        "profile.svg",
    ] {
        let p = out.join(format!("S37M0876_{f}"));
        assert!(
            p.exists() && std::fs::metadata(&p).unwrap().len() > 100,
            "{f}"
        );
    }
    // The written P2015 table matches the golden file too.
    let (_, ours) = read_table_csv(&out.join("S37M0876_P2015.csv")).unwrap();
    let (_, reference) = read_table_csv(&data("snowmicropyn/P2015_ref.csv")).unwrap();
    assert_eq!(ours.len(), reference.len());
    for (o, r) in ours.iter().zip(&reference) {
        for (a, b) in o.iter().zip(r) {
            assert!((a.unwrap() - b.unwrap()).abs() <= 1.5e-6);
        }
    }
    // The samples CSV reads back as the same profile (a simulated-curve input path).
    let back = Profile::from_csv(&out.join("S37M0876_samples.csv")).unwrap();
    let orig = Profile::from_pnt(&data(S37)).unwrap();
    assert_eq!(back.force_n, orig.force_n);
    assert_eq!(back.distance_mm, orig.distance_mm);
}

/// Surface and ground of the four real profiles by `snowpen_smp::markers` against snowmicropyn
/// 1.4.0's own `detection.detect_surface` / `detect_ground` on the same files (values printed by
/// `crates/snowpen-lab/scripts/snowex_snowmicropyn.py`, and by the same two calls for S37M0876):
/// equal to the last bit. S37M0876's `.ini` (set by hand) says 71.8 and 821.5 mm.
#[test]
fn surface_and_ground_are_snowmicropyn_s() {
    let expected = [
        (SNEX[0], 217.0, 949.9958279547282),
        (SNEX[1], 201.0, 949.9958279547282),
        (SNEX[2], 101.0, 908.4131850693375),
        (S37, 71.0, 821.9421143131331),
    ];
    for (f, surface, ground) in expected {
        let p = Profile::from_pnt(&data(f)).unwrap();
        let snowpen_smp::profile::ProfileSource::Pnt(h) = &p.source else {
            panic!()
        };
        let s = snowpen_smp::markers::detect_surface(&p.distance_mm, &p.force_n).unwrap();
        let g =
            snowpen_smp::markers::detect_ground(&p.distance_mm, &p.force_n, h.overload_n as f64)
                .unwrap();
        assert_eq!((s, g), (Some(surface), ground), "{f}");
    }
}

/// The sustained surface rule (`markers::detect_surface_sustained`) on the same four profiles:
/// snowmicropyn's surface where the snow after it stays above the air band (S19M1255, S19M1256,
/// S37M0876); on S19M1257, whose snowmicropyn surface (101 mm) is the recovery from a force
/// excursion in air, the first rise out of the air that lasts: the samples between the
/// disturbance (95-115 mm: -6 N, -1.2 N, +0.9 N) and the new surface hold the air reading, the
/// 2 mm after it are snow.
#[test]
fn sustained_surface_skips_the_excursions_in_air_of_s19m1257() {
    for (f, surface) in [(SNEX[0], 217.0), (SNEX[1], 201.0), (S37, 71.0)] {
        let p = Profile::from_pnt(&data(f)).unwrap();
        let s = snowpen_smp::markers::detect_surface_sustained(&p.distance_mm, &p.force_n);
        assert_eq!(s.unwrap(), Some(surface), "{f}");
    }
    let p = Profile::from_pnt(&data(SNEX[2])).unwrap();
    let s = snowpen_smp::markers::detect_surface_sustained(&p.distance_mm, &p.force_n)
        .unwrap()
        .unwrap();
    assert_eq!(s, 172.0);
    let within = |a: f64, b: f64| -> Vec<f64> {
        p.distance_mm
            .iter()
            .zip(&p.force_n)
            .filter(|(&d, _)| d >= a && d < b)
            .map(|(_, &f)| f)
            .collect()
    };
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let min = |v: &[f64]| v.iter().cloned().fold(f64::INFINITY, f64::min);
    let max = |v: &[f64]| v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    // The air reading: the mean of 20-90 mm (the record's first sample reads 7.1 N).
    let air = mean(&within(20.0, 90.0));
    assert!((air - 0.053).abs() < 0.002, "{air}");
    // The disturbance, where snowmicropyn's surface (101 mm) lies: below -5 N, and above
    // 0.5 N at 112-114 mm.
    assert!(min(&within(95.0, 102.0)) < -5.0);
    assert!(max(&within(111.0, 114.0)) > 0.5);
    // From 116 mm to the new surface: the air reading (every sample within 0.015 N of it).
    let gap = within(116.0, 171.0);
    assert!(
        min(&gap) > air - 0.015 && max(&gap) < air + 0.015,
        "air {air}: {} .. {}",
        min(&gap),
        max(&gap)
    );
    // The 2 mm below the new surface: snow, its mean force 0.5 N or more above the air.
    assert!(mean(&within(172.0, 174.0)) > air + 0.5);
}
