//! The layer table of the 55 real CTAn reports of pit 2S7 (`../shared/data`, read in place): the
//! redo and relabelling rules of `snowpen_lab::snowex`, and every report's numbers against its
//! own text.

use snowpen_lab::snowex::layer_table;
use std::path::PathBuf;

fn reports() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/snowex_2s7_smp_microct/microCT_CTAn");
    assert!(
        p.exists(),
        "shared reference data missing: {} (see /work/shared/data/SOURCES.md)",
        p.display()
    );
    p
}

#[test]
fn redo_and_relabelled_reports_follow_the_rules() {
    let t = layer_table(&reports()).unwrap();
    assert_eq!(t.len(), 55);
    let row = |file: &str| t.iter().find(|l| l.file.starts_with(file)).unwrap();
    // The originals of 45–43 and 50–48 cm are superseded by their redo scans; nothing else.
    let unused: Vec<&str> = t
        .iter()
        .filter(|l| !l.used)
        .map(|l| l.file.as_str())
        .collect();
    assert_eq!(
        unused,
        [
            "2s7_50-48cm_20um_rec_voi_.batman.txt",
            "2s7_45-43cm_20um_rec_voi_.batman.txt"
        ]
    );
    // The two relabelled files take the span their names correct to.
    let a = row("2s7_62-60cm_20um_rec_voi_.batman_actually50-48redo");
    assert_eq!(
        (a.name.top_cm, a.name.bottom_cm, a.name.redo, a.used),
        (50.0, 48.0, 1, true)
    );
    assert!(a.note.contains("repeat scan"), "{}", a.note);
    let b = row("2s7_80-78cm_20um_rec_voi_.ctan_actually78-76");
    assert_eq!(
        (b.name.top_cm, b.name.bottom_cm, b.used),
        (78.0, 76.0, true)
    );
    // Hence 62–60 and 80–78 cm keep their own scans.
    assert!(row("2s7_62-60cm_20um_rec_voi_.batman.txt").used);
    assert!(row("2s7_80-78cm_20um_rec_voi_.ctan.txt").used);
    // Top down.
    assert!(t.windows(2).all(|w| w[0].name.top_cm >= w[1].name.top_cm));
    assert_eq!((t[0].name.top_cm, t[54].name.bottom_cm), (80.0, 3.0));
}

#[test]
fn every_report_s_fields_are_its_printed_numbers() {
    // Each field read again from the report text by a plain search for its line, independent
    // of the reader's block logic.
    for l in layer_table(&reports()).unwrap() {
        let text: String = std::fs::read(&l.report.path)
            .unwrap()
            .iter()
            .map(|&b| b as char)
            .collect();
        let value = |prefix: &str| -> f64 {
            let line = text
                .lines()
                .find(|x| x.starts_with(prefix))
                .unwrap_or_else(|| panic!("{}: {prefix}", l.file));
            line.split(',').nth(2).unwrap().trim().parse().unwrap()
        };
        let r = &l.report;
        assert_eq!(
            r.obj_v_tv_percent,
            value("Percent object volume,Obj.V/TV,"),
            "{}",
            l.file
        );
        assert_eq!(
            r.obj_s_obj_v_per_mm,
            value("Object surface / volume ratio,"),
            "{}",
            l.file
        );
        assert_eq!(
            r.st_th_mm,
            value("Structure thickness,St.Th,"),
            "{}",
            l.file
        );
        assert_eq!(
            r.st_th_sd_mm,
            value("Standard deviation of structure thickness,"),
            "{}",
            l.file
        );
        assert_eq!(
            r.euler_number as f64,
            value("Euler number,Eu.N,"),
            "{}",
            l.file
        );
        assert!(
            r.pixel_size_um == 20.591385 || r.pixel_size_um == 19.882692,
            "{}",
            l.file
        );
        assert!((150.0..460.0).contains(&r.density_kg_m3()), "{}", l.file);
    }
}

/// The SMP snowpacks against the field notes (74 cm at all three SMP positions): where the probe
/// reached the ground (S19M1257, an overload at 908.4 mm), the snowpack from the air-level surface
/// is within 10 mm of the field depth (the notes are given to 1 cm, and the other two profiles
/// differ from them by 7 mm and 9 mm without reaching the ground); from snowmicropyn's surface
/// it is not (807 mm). Where the ground was not reached the snowpack is a lower bound and within
/// 10 mm or longer.
#[test]
fn smp_snowpacks_match_the_field_snow_depth() {
    use snowpen_lab::snowex::{field_snow_depths_mm, smp_snowpack};
    let dir = reports().join("..");
    let depths = field_snow_depths_mm(&dir.join("SNEX20_SMP_FieldNotes.csv"), "2S7").unwrap();
    for (id, reached) in [("1255", false), ("1256", false), ("1257", true)] {
        let depth = depths.iter().find(|(s, _)| s == id).unwrap().1;
        assert_eq!(depth, 740.0, "{id}");
        let s = smp_snowpack(
            &dir.join(format!("SMP/SNEX20_SMP_S19M{id}_2S7_20200208.PNT")),
            depth,
        )
        .unwrap();
        assert_eq!(s.ground_reached, reached, "{id}");
        let len = *s.z_mm.last().unwrap();
        if reached {
            assert!((len - depth).abs() <= 10.0, "{id}: {len} mm");
            let len_snowmicropyn = s.ground_mm - s.surface_snowmicropyn_mm;
            assert!(
                (len_snowmicropyn - depth).abs() > 10.0,
                "{id}: {len_snowmicropyn} mm"
            );
        } else {
            assert!(len >= depth - 10.0, "{id}: {len} mm");
            assert_eq!(s.surface_mm, s.surface_snowmicropyn_mm, "{id}");
        }
    }
}
