//! The CTAn report reader against the numbers printed in two report excerpts (read by hand from
//! the files), cross-checked within each file, and its errors on damaged reports.

use snowpen_lab::ctan::{parse_report, read_report, CtanReport};
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

const BATMAN: &str = "ctan_2s7_12-10cm_excerpt.txt";
const CTAN: &str = "ctan_2s7_80-78cm_actually78-76_excerpt.txt";

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs()
}

/// Internal consistency of a report: Obj.V/TV from the volumes, Obj.S/Obj.V from the surface
/// and volume, the histogram's percentages summing to 100 and its volumes to Obj.V (each to
/// the 5–6 digits the report prints).
fn consistent(r: &CtanReport) {
    assert!(close(
        r.obj_v_tv_percent,
        100.0 * r.obj_v_mm3 / r.tv_mm3,
        1e-5
    ));
    assert!(close(r.obj_s_obj_v_per_mm, r.obj_s_mm2 / r.obj_v_mm3, 1e-5));
    let pct: f64 = r.thickness_bins.iter().map(|b| b.percent).sum();
    assert!((pct - 100.0).abs() < 0.01, "{pct}");
    let vol: f64 = r.thickness_bins.iter().map(|b| b.volume_mm3).sum();
    // (The thickness map holds 0.04 % (12–10 cm) and 0.17 % (78–76 cm) more volume than Obj.V.)
    assert!(close(vol, r.obj_v_mm3, 3e-3), "{vol} vs {}", r.obj_v_mm3);
    // Mean thickness from the histogram's mid-ranges: within half a bin of St.Th.
    let mean: f64 = r
        .thickness_bins
        .iter()
        .map(|b| b.mid_mm * b.percent)
        .sum::<f64>()
        / pct;
    let half_bin = (r.thickness_bins[0].hi_mm - r.thickness_bins[0].lo_mm) / 2.0;
    assert!(
        (mean - r.st_th_mm).abs() < half_bin,
        "{mean} vs {}",
        r.st_th_mm
    );
}

#[test]
fn batman_report_fields_are_the_printed_numbers() {
    let r = read_report(&fixture(BATMAN)).unwrap();
    assert_eq!(r.pixel_size_um, 20.591385);
    assert_eq!((r.lower_threshold, r.upper_threshold), (85, 200));
    assert_eq!(r.layers, 941);
    assert_eq!(
        (r.lower_position_mm, r.upper_position_mm),
        (2.67688, 22.03278)
    );
    assert_eq!((r.tv_mm3, r.obj_v_mm3), (2722.86525, 566.89709));
    assert_eq!(r.obj_v_tv_percent, 20.81987);
    assert_eq!((r.obj_s_mm2, r.obj_s_obj_v_per_mm), (5444.19330, 9.60349));
    assert_eq!((r.st_th_mm, r.st_th_sd_mm), (0.40602, 0.17659));
    assert_eq!(r.euler_number, -2443);
    assert_eq!(r.thickness_bins.len(), 26);
    let first = r.thickness_bins[0];
    assert_eq!(
        (
            first.lo_mm,
            first.hi_mm,
            first.mid_mm,
            first.volume_mm3,
            first.percent
        ),
        (0.021, 0.062, 0.041, 1.11376, 0.1964)
    );
    let last = r.thickness_bins[25];
    assert_eq!(
        (last.lo_mm, last.hi_mm, last.percent),
        (1.050, 1.091, 0.2088)
    );
    // By hand: 917 × 0.2081987 = 190.9182079 kg/m³; 9603.49 m⁻¹ / 917 = 10.472726 m²/kg.
    assert!((r.density_kg_m3() - 190.918_207_9).abs() < 1e-9);
    assert!((r.ssa_m2_per_kg() - 10.472_726).abs() < 1e-6);
    consistent(&r);
}

#[test]
fn ctan_report_with_another_pixel_size_reads_alike() {
    let r = read_report(&fixture(CTAN)).unwrap();
    assert_eq!(r.pixel_size_um, 19.882692);
    assert_eq!((r.lower_threshold, r.upper_threshold), (87, 200));
    assert_eq!(r.layers, 981);
    assert_eq!((r.tv_mm3, r.obj_v_mm3), (1708.70274, 786.82273));
    assert_eq!(r.obj_v_tv_percent, 46.04796);
    assert_eq!((r.obj_s_mm2, r.obj_s_obj_v_per_mm), (14352.94682, 18.24165));
    assert_eq!((r.st_th_mm, r.st_th_sd_mm), (0.21450, 0.06893));
    assert_eq!(r.euler_number, -49379);
    assert_eq!(r.thickness_bins.len(), 13);
    assert_eq!(r.thickness_bins[1].volume_mm3, 25.65359);
    // By hand: 917 × 0.4604796 = 422.2597932 kg/m³; 18241.65 / 917 = 19.892748 m²/kg.
    assert!((r.density_kg_m3() - 422.259_793_2).abs() < 1e-9);
    assert!((r.ssa_m2_per_kg() - 19.892_748).abs() < 1e-6);
    consistent(&r);
}

/// The fixture's text with `f` applied to its lines; the line number of the first line
/// starting with `prefix`.
fn edited(prefix: &str, f: impl Fn(&str) -> Option<String>) -> (String, usize) {
    let text: String = std::fs::read(fixture(BATMAN))
        .unwrap()
        .iter()
        .map(|&b| b as char)
        .collect();
    let line = text
        .lines()
        .position(|l| l.starts_with(prefix))
        .expect("prefix in fixture")
        + 1;
    let out: Vec<String> = text
        .lines()
        .filter_map(|l| {
            if l.starts_with(prefix) {
                f(l)
            } else {
                Some(l.to_string())
            }
        })
        .collect();
    (out.join("\n"), line)
}

#[test]
fn damaged_reports_name_file_line_and_field() {
    let p = Path::new("damaged.txt");
    // A missing field.
    let (text, _) = edited("Euler number", |_| None);
    let e = parse_report(&text, p).unwrap_err().to_string();
    assert!(
        e.contains("damaged.txt") && e.contains("`Euler number`") && e.contains("missing"),
        "{e}"
    );
    // A value that is not a number: the line is named.
    let (text, line) = edited("Object volume,", |_| {
        Some("Object volume,Obj.V,56#.89709,mm^3".into())
    });
    let e = parse_report(&text, p).unwrap_err();
    assert_eq!(e.line, Some(line));
    assert!(
        e.to_string()
            .contains(&format!("damaged.txt:{line}: `Object volume`")),
        "{e}"
    );
    assert!(e.to_string().contains("56#.89709"), "{e}");
    // A field twice.
    let (text, _) = edited("Structure thickness,", |l| Some(format!("{l}\n{l}")));
    let e = parse_report(&text, p).unwrap_err().to_string();
    assert!(e.contains("appears twice"), "{e}");
    // Thresholds of the 3D analysis that are not those of the Thresholding block.
    let (text, line) = edited("Lower grey threshold,,", |_| {
        Some("Lower grey threshold,,90".into())
    });
    let e = parse_report(&text, p).unwrap_err();
    assert_eq!(e.line, Some(line));
    assert!(e.to_string().contains("90 in the 3D analysis, 85"), "{e}");
    // A fraction that is not one; no 3D block at all; an empty histogram.
    let (text, _) = edited("Percent object volume", |_| {
        Some("Percent object volume,Obj.V/TV,120.5,%".into())
    });
    assert!(parse_report(&text, p)
        .unwrap_err()
        .to_string()
        .contains("not a volume fraction"));
    let (text, _) = edited("[ 12/15/20 15:22:22 ]", |_| None);
    assert!(parse_report(&text, p)
        .unwrap_err()
        .to_string()
        .contains("3D analysis"));
    let (text, _) = edited("Structure thickness distribution", |l| Some(l.to_string()));
    let text: Vec<&str> = text.lines().filter(|l| !l.contains(" - <")).collect();
    let text = text.join("\n");
    assert!(parse_report(&text, p)
        .unwrap_err()
        .to_string()
        .contains("no bin rows"));
    // A missing file.
    let e = read_report(Path::new("no/such/report.txt"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no/such/report.txt"), "{e}");
}
