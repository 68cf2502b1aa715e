//! Packing files: directory round trip, external CSV round trip, clear errors.

use snowpen_core::{NoProgress, Packing};
use snowpen_packing::rigid::grain_props_from_labels;
use snowpen_packing::{
    read_external_csv, read_packing, run, write_external_csv, write_packing, PackingError,
    PackingInput, PackingParams,
};
use snowpen_synth::{generate_microstructure, Preset, SynthParams};

fn synth_packing() -> Packing {
    let mut sp = SynthParams::preset(Preset::Rg);
    sp.shape_zyx_vox = [48, 48, 48];
    let micro = generate_microstructure(&sp.check().unwrap(), &NoProgress).unwrap();
    let grains = grain_props_from_labels(&micro.labels).unwrap();
    let input = PackingInput {
        labels: &micro.labels,
        grains: &grains,
        bonds: &micro.bonds,
    };
    let p = PackingParams::default().check().unwrap();
    let out = run(&input, &p, &NoProgress).unwrap();
    assert!(!out.packing.bonds.is_empty() && out.packing.clumps.len() > 5);
    out.packing
}

#[test]
fn packing_directory_round_trip_is_exact() {
    let packing = synth_packing();
    let dir = tempfile::tempdir().unwrap();
    write_packing(dir.path(), &packing).unwrap();
    let back = read_packing(dir.path()).unwrap();
    assert_eq!(back, packing);
}

#[test]
fn external_csv_round_trip_keeps_spheres_and_recomputes_the_rest() {
    let packing = synth_packing();
    let dir = tempfile::tempdir().unwrap();
    let (sp, bp) = (dir.path().join("s.csv"), dir.path().join("b.csv"));
    write_external_csv(&packing, &sp, &bp).unwrap();
    let voxel_m = 1e-5; // synth default voxel size
    let back = read_external_csv(&sp, Some(&bp), 0.5 * voxel_m).unwrap();
    assert_eq!(back.spheres, packing.spheres, "spheres are written exactly");
    assert_eq!(back.clumps.len(), packing.clumps.len());
    // Masses from the voxelised union of spheres vs from the grain voxels: the spheres cover the
    // grain up to the packing's volume error (a few per cent) and protrude ≤ ½ voxel.
    for (a, b) in back.clumps.iter().zip(&packing.clumps) {
        assert_eq!(a.id, b.id);
        let rel = (a.mass_kg - b.mass_kg) / b.mass_kg;
        assert!(
            rel.abs() < 0.35,
            "clump {}: mass {} vs voxels {}",
            a.id,
            a.mass_kg,
            b.mass_kg
        );
    }
    let tot = |p: &Packing| p.clumps.iter().map(|c| c.mass_kg).sum::<f64>();
    let rel_total = (tot(&back) - tot(&packing)) / tot(&packing);
    assert!(rel_total.abs() < 0.15, "total mass differs by {rel_total}");
    // Without the label grid the pairs come from the distance rule only: a superset of the
    // interface-checked pairs of the same bonds.
    assert_eq!(
        back.bonds.len() + back.lost_bonds.len(),
        packing.bonds.len()
    );
    for (a, b) in back.bonds.iter().zip(&packing.bonds) {
        assert_eq!((a.a, a.b, a.area_m2), (b.a, b.b, b.area_m2));
        assert!(b.sphere_pairs.iter().all(|p| a.sphere_pairs.contains(p)));
    }
}

#[test]
fn csv_errors_name_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let sp = dir.path().join("spheres.csv");
    let bp = dir.path().join("bonds.csv");
    let msg = |e: PackingError| e.to_string();

    std::fs::write(&sp, "x,y,z,r,clump\n0,0,0,1,1\n").unwrap();
    let e = msg(read_external_csv(&sp, None, 0.0).unwrap_err());
    assert!(
        e.contains("spheres.csv") && e.contains("header must be `x_m,y_m,z_m,r_m,clump`"),
        "{e}"
    );

    std::fs::write(&sp, "x_m,y_m,z_m,r_m,clump\n0,0,0,1e-4,1\n0,abc,0,1e-4,1\n").unwrap();
    let e = msg(read_external_csv(&sp, None, 0.0).unwrap_err());
    assert!(
        e.contains("line 3") && e.contains("column `y_m`") && e.contains("`abc`"),
        "{e}"
    );

    std::fs::write(&sp, "x_m,y_m,z_m,r_m,clump\n0,0,0,-1e-4,1\n").unwrap();
    let e = msg(read_external_csv(&sp, None, 0.0).unwrap_err());
    assert!(
        e.contains("line 2") && e.contains("column `r_m`") && e.contains("> 0"),
        "{e}"
    );

    std::fs::write(&sp, "x_m,y_m,z_m,r_m,clump\n0,0,0,1e-4,1\n0,0,0,NaN,2\n").unwrap();
    let e = msg(read_external_csv(&sp, None, 0.0).unwrap_err());
    assert!(e.contains("line 3") && e.contains("not finite"), "{e}");

    std::fs::write(
        &sp,
        "x_m,y_m,z_m,r_m,clump\n0,0,0,1e-4,1\n3e-4,0,0,1e-4,2\n",
    )
    .unwrap();
    std::fs::write(&bp, "clump_a,clump_b,area_m2\n1,9,1e-9\n").unwrap();
    let e = msg(read_external_csv(&sp, Some(&bp), 0.0).unwrap_err());
    assert!(
        e.contains("bonds.csv") && e.contains("line 2") && e.contains("clump 9 has no sphere"),
        "{e}"
    );

    std::fs::write(&bp, "clump_a,clump_b,area_m2\n2,1,1e-9\n1,2,2e-9\n").unwrap();
    let e = msg(read_external_csv(&sp, Some(&bp), 0.0).unwrap_err());
    assert!(e.contains("line 3") && e.contains("listed twice"), "{e}");

    std::fs::write(&bp, "clump_a,clump_b,area_m2\n2,1,1e-9\n").unwrap();
    // Spheres 1e-4 apart (gap 1e-4): lost at zero tolerance, found (reversed order normalised)
    // at tolerance 1e-4.
    let p0 = read_external_csv(&sp, Some(&bp), 0.0).unwrap();
    assert_eq!(p0.lost_bonds, vec![(1, 2)]);
    let p1 = read_external_csv(&sp, Some(&bp), 1.0001e-4).unwrap();
    assert_eq!(p1.bonds.len(), 1);
    assert_eq!(p1.bonds[0].sphere_pairs, vec![(0, 1)]);

    let e = msg(read_external_csv(&dir.path().join("missing.csv"), None, 0.0).unwrap_err());
    assert!(e.contains("missing.csv"), "{e}");
}
