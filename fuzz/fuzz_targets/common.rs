//! Shared by the fuzz targets: a scratch directory per process and the checks of an input.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A directory of this fuzz process (inputs are written here, one case at a time).
pub fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("snowpen-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    })
}

/// Writes `data` to `name` in a fresh case directory and returns its path.
pub fn write_case(sub: &str, name: &str, data: &[u8]) -> PathBuf {
    let dir = scratch().join(sub);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, data).unwrap();
    p
}

/// A refused input must name the file: panics (a crash for libFuzzer) otherwise.
pub fn assert_names(err: &str, name: &str) {
    assert!(err.contains(name), "error does not name {name}: {err}");
}

/// Reads a profile (`.pnt` or CSV): refused naming the file, or accepted, passing its check
/// and the whole analysis (which may refuse naming the profile).
pub fn profile(path: &Path) {
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    match snowpen_smp::Profile::read(path) {
        Err(e) => assert_names(&e.to_string(), &name),
        Ok(p) => {
            p.check().expect("an accepted profile passes its check");
            let params = snowpen_smp::AnalysisParams {
                plots: false,
                ..Default::default()
            }
            .check()
            .unwrap();
            let _ = snowpen_smp::analyse::analyse_loaded(&p, &path.with_extension("out"), &params);
        }
    }
}

/// Reads a packing: refused naming a file, or accepted passing `check_packing`.
pub fn packing(spheres: &Path, bonds: &Path) {
    match snowpen_packing::read_external_csv(spheres, Some(bonds), 0.0) {
        Err(e) => {
            let m = e.to_string();
            assert!(m.contains("spheres.csv") || m.contains("bonds.csv"), "{m}");
        }
        Ok(p) => snowpen_packing::io::check_packing(&p, spheres).expect("accepted packing checks"),
    }
}

/// Reads a volume with a user voxel size: refused naming one of `names`, or accepted passing
/// its check.
pub fn volume(path: &Path, names: &[&str]) {
    use snowpen_volume::{read_volume, ReadOptions, VoxelSizeChoice};
    let opts = ReadOptions::new(VoxelSizeChoice::user_isotropic_m(1e-5));
    match read_volume(path, &opts) {
        Ok(v) => v.check().expect("an accepted volume passes its check"),
        Err(e) => {
            let m = e.to_string();
            assert!(names.iter().any(|n| m.contains(n)), "error names none of {names:?}: {m}");
        }
    }
}

/// A valid spheres CSV of two touching spheres (clumps 1, 2).
pub const SPHERES: &str = "x_m,y_m,z_m,r_m,clump\n0.001,0.001,0.001,1e-4,1\n0.0012,0.001,0.001,1e-4,2\n";
/// A valid bonds CSV for [`SPHERES`].
pub const BONDS: &str = "clump_a,clump_b,area_m2\n1,2,1e-9\n";
