//! Fuzzing of every volume format the user hands us (issue #17; replaces the old `no_panic`
//! test, which only asserted "no panic"): multi-page TIFF (u8/u16/f32, little and big endian),
//! TIFF slice directories, PNG slice directories (u8/u16), MHD and NRRD headers with their raw
//! data (u8/u16/f32), NPY with its JSON sidecar (u8/u16/f32); HDF5 under its feature.
//!
//! Mutations are deterministic (seeded): bit flips, extreme words in the headers (huge
//! dimensions, offsets, NaN/inf/subnormal floats), truncations, removed or duplicated ranges;
//! the text headers and the sidecar get extreme numbers and duplicated, missing or swapped
//! lines and fields.
//!
//! Per case, on its own thread under a time limit: no panic, no hang; a refused input gives an
//! error naming the file (the mutated file, or the directory or header that refers to it) with
//! a specific detail; an accepted input passes `ImportedVolume::check`. The readers refuse a
//! declared size the files cannot justify before allocating (see `MAX_EXPANSION`), which the
//! peak-memory figure printed at the end shows.

use ndarray::Array3;
use snowpen_core::fuzz::{self, mutate_bytes, mutate_text, FuzzRng, Fuzzer, Verdict};
use snowpen_volume::{
    read_volume, write_mhd, write_npy, write_nrrd, write_png_dir, write_tiff, write_tiff_dir,
    ByteOrder, ReadOptions, Sample, TiffWriteOptions, Volume, VoxelSizeChoice,
};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Cases per (format, sample type) seed.
const CASES: usize = 170;

fn volume<T: Sample>(f: impl Fn(usize) -> T) -> Volume<T> {
    Volume::with_geometry(
        Array3::from_shape_fn((4, 5, 6), |(k, j, i)| f(k * 30 + j * 6 + i)),
        [1e-5, 1e-5, 2e-5],
        [0.0, 1e-4, 0.0],
    )
    .unwrap()
}

/// One fuzz target: how to write the seed, which file to mutate, and how to read it back.
struct Target {
    name: &'static str,
    /// Path handed to the reader (file or directory), relative to the case directory.
    read: &'static str,
    /// File mutated, relative to the case directory.
    mutate: &'static str,
    /// Text-aware mutations (headers, sidecars).
    text: bool,
    /// Voxel size from the header (else the user states it).
    from_header: bool,
    write: fn(&Path),
}

macro_rules! per_type {
    ($f:ident) => {
        [
            |d: &Path| $f(d, &volume(|n| (n * 7 % 256) as u8)),
            |d: &Path| $f(d, &volume(|n| (n * 997 % 65536) as u16)),
            |d: &Path| $f(d, &volume(|n| n as f32 * 0.25 - 3.0)),
        ]
    };
}

fn tiff_le<T: Sample>(d: &Path, v: &Volume<T>) {
    write_tiff(d.join("v.tif"), v, &TiffWriteOptions::default()).unwrap();
}
fn tiff_be<T: Sample>(d: &Path, v: &Volume<T>) {
    let o = TiffWriteOptions {
        byte_order: ByteOrder::Big,
        ..Default::default()
    };
    write_tiff(d.join("v.tif"), v, &o).unwrap();
}
fn tiff_dir<T: Sample>(d: &Path, v: &Volume<T>) {
    write_tiff_dir(d.join("tifs"), v, &TiffWriteOptions::default()).unwrap();
}
fn png_dir<T: Sample>(d: &Path, v: &Volume<T>) {
    write_png_dir(d.join("pngs"), v).unwrap();
}
fn mhd<T: Sample>(d: &Path, v: &Volume<T>) {
    write_mhd(d.join("v.mhd"), v).unwrap();
}
fn nrrd<T: Sample>(d: &Path, v: &Volume<T>) {
    write_nrrd(d.join("v.nhdr"), v).unwrap();
}
fn npy<T: Sample + ndarray_npy::WritableElement>(d: &Path, v: &Volume<T>) {
    write_npy(d.join("v.npy"), v).unwrap();
}

#[cfg(feature = "hdf5")]
fn h5<T: Sample + hdf5::H5Type>(d: &Path, v: &Volume<T>) {
    snowpen_volume::write_hdf5(d.join("v.h5"), v).unwrap();
}

fn targets() -> Vec<Target> {
    let mut t = Vec::new();
    let names = ["u8", "u16", "f32"];
    let leak = |s: String| -> &'static str { Box::leak(s.into_boxed_str()) };
    for (k, w) in per_type!(tiff_le).into_iter().enumerate() {
        t.push(Target {
            name: leak(format!("tiff-le-{}", names[k])),
            read: "v.tif",
            mutate: "v.tif",
            text: false,
            from_header: false,
            write: w,
        });
    }
    for (k, w) in per_type!(tiff_be).into_iter().enumerate() {
        t.push(Target {
            name: leak(format!("tiff-be-{}", names[k])),
            read: "v.tif",
            mutate: "v.tif",
            text: false,
            from_header: false,
            write: w,
        });
    }
    for (k, w) in per_type!(tiff_dir).into_iter().enumerate() {
        t.push(Target {
            name: leak(format!("tiff-dir-{}", names[k])),
            read: "tifs",
            mutate: "tifs/slice_0002.tif",
            text: false,
            from_header: false,
            write: w,
        });
    }
    for (k, w) in per_type!(png_dir).into_iter().take(2).enumerate() {
        t.push(Target {
            name: leak(format!("png-dir-{}", names[k])),
            read: "pngs",
            mutate: "pngs/slice_0002.png",
            text: false,
            from_header: false,
            write: w,
        });
    }
    for (k, w) in per_type!(mhd).into_iter().enumerate() {
        t.push(Target {
            name: leak(format!("mhd-{}", names[k])),
            read: "v.mhd",
            mutate: "v.mhd",
            text: true,
            from_header: true,
            write: w,
        });
        t.push(Target {
            name: leak(format!("mhd-raw-{}", names[k])),
            read: "v.mhd",
            mutate: "v.raw",
            text: false,
            from_header: true,
            write: w,
        });
    }
    for (k, w) in per_type!(nrrd).into_iter().enumerate() {
        t.push(Target {
            name: leak(format!("nrrd-{}", names[k])),
            read: "v.nhdr",
            mutate: "v.nhdr",
            text: true,
            from_header: true,
            write: w,
        });
        t.push(Target {
            name: leak(format!("nrrd-raw-{}", names[k])),
            read: "v.nhdr",
            mutate: "v.raw",
            text: false,
            from_header: true,
            write: w,
        });
    }
    for (k, w) in per_type!(npy).into_iter().enumerate() {
        t.push(Target {
            name: leak(format!("npy-{}", names[k])),
            read: "v.npy",
            mutate: "v.npy",
            text: false,
            from_header: true,
            write: w,
        });
        t.push(Target {
            name: leak(format!("npy-sidecar-{}", names[k])),
            read: "v.npy",
            mutate: "v.json",
            text: true,
            from_header: true,
            write: w,
        });
    }
    #[cfg(feature = "hdf5")]
    for (k, w) in per_type!(h5).into_iter().enumerate() {
        t.push(Target {
            name: leak(format!("hdf5-{}", names[k])),
            read: "v.h5",
            mutate: "v.h5",
            text: false,
            from_header: true,
            write: w,
        });
    }
    t
}

/// Reads `read`; `names` are the file names an error may name (the mutated file, the path
/// read, and the header that points to the mutated data).
fn case(read: PathBuf, names: Vec<String>, from_header: bool) -> Verdict {
    let choice = if from_header {
        VoxelSizeChoice::from_header()
    } else {
        VoxelSizeChoice::user_isotropic_m(1e-5)
    };
    match read_volume(&read, &ReadOptions::new(choice)) {
        Ok(v) => match v.check() {
            Ok(()) => Verdict::Accepted,
            Err(e) => Verdict::Failed(format!("accepted volume fails its check: {e}")),
        },
        Err(e) => {
            let m = e.to_string();
            let named = names.iter().find(|n| m.contains(n.as_str()));
            match named {
                // A specific detail after the path: more than a bare "path: error".
                Some(n) if m.len() > m.find(n.as_str()).unwrap() + n.len() + 12 => {
                    Verdict::Rejected
                }
                _ => Verdict::Failed(format!("error does not name the file and field: {m}")),
            }
        }
    }
}

fn keep_dir() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-failures/snowpen-volume")
}

#[test]
fn fuzz_every_volume_format() {
    let dir = tempfile::tempdir().unwrap();
    let mut fz = Fuzzer::new(Duration::from_secs(10), &keep_dir());
    let mut rng = FuzzRng::new(fuzz::seed(0x5EED_0001));
    for (ti, t) in targets().iter().enumerate() {
        let seed_dir = dir.path().join(format!("seed{ti}"));
        std::fs::create_dir_all(&seed_dir).unwrap();
        (t.write)(&seed_dir);
        // The intact seed is accepted.
        assert!(
            matches!(
                case(seed_dir.join(t.read), vec![], t.from_header),
                Verdict::Accepted
            ),
            "{}: seed not accepted",
            t.name
        );
        let orig = std::fs::read(seed_dir.join(t.mutate)).unwrap();
        for k in 0..fuzz::cases(CASES) {
            // Each case gets a fresh copy of the seed, then one mutated file.
            // A fresh copy per case (overwriting files is slow on ext4: it flushes them).
            let cd = dir.path().join(format!("t{ti}-c{k}"));
            copy_dir(&seed_dir, &cd);
            let mut m = if t.text {
                mutate_text(&String::from_utf8_lossy(&orig), &mut rng)
            } else {
                mutate_bytes(&orig, &mut rng)
            };
            if k % 10 == 0 {
                m = mutate_bytes(&m, &mut rng);
            }
            let target = cd.join(t.mutate);
            std::fs::remove_file(&target).unwrap();
            std::fs::write(&target, &m).unwrap();
            let file_name = |p: &Path| p.file_name().unwrap().to_string_lossy().into_owned();
            let read = cd.join(t.read);
            let names = vec![file_name(&target), file_name(&read)];
            let fh = t.from_header;
            fz.case(t.name, &format!("case{k}"), &cd, move || {
                case(read, names, fh)
            });
        }
    }
    for (name, s) in fz.targets() {
        assert!(s.rejected > 0, "{name}: no mutation was refused: {s:?}");
    }
    fz.finish();
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

// Regression cases found by this fuzz (each was a failure before its fix).

fn small_u16() -> Volume<u16> {
    volume(|n| n as u16)
}

/// `mhd-u8` case 35 and `nrrd-u8` cases: a non-finite `Offset` / `space origin` was accepted
/// and gave a volume whose origin was NaN or infinite.
#[test]
fn regression_non_finite_header_origin_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (mhd_path, nrrd_path) = (dir.path().join("v.mhd"), dir.path().join("w.nhdr"));
    write_mhd(&mhd_path, &small_u16()).unwrap();
    write_nrrd(&nrrd_path, &small_u16()).unwrap();
    let opts = ReadOptions::new(VoxelSizeChoice::from_header());
    let text = std::fs::read_to_string(&mhd_path).unwrap();
    let line = text.lines().find(|l| l.starts_with("Offset")).unwrap();
    std::fs::write(&mhd_path, text.replace(line, "Offset = nan 0 0")).unwrap();
    let e = read_volume(&mhd_path, &opts).unwrap_err().to_string();
    assert!(
        e.contains("v.mhd") && e.contains("Offset") && e.contains("finite"),
        "{e}"
    );
    let text = std::fs::read_to_string(&nrrd_path).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("space origin"))
        .unwrap();
    std::fs::write(&nrrd_path, text.replace(line, "space origin: (0,-inf,0)")).unwrap();
    let e = read_volume(&nrrd_path, &opts).unwrap_err().to_string();
    assert!(
        e.contains("w.nhdr") && e.contains("space origin") && e.contains("finite"),
        "{e}"
    );
}

/// `mhd-u8` case 49 and many `nrrd` cases: a damaged data-file name gave only
/// "<data file>: stat data file: No such file", naming neither the header nor its field.
#[test]
fn regression_missing_data_file_names_the_header() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.mhd");
    write_mhd(&p, &small_u16()).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(
        &p,
        text.replace("ElementDataFile = v.raw", "ElementDataFile = v.rawnan"),
    )
    .unwrap();
    let e = read_volume(&p, &ReadOptions::new(VoxelSizeChoice::from_header()))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("v.mhd") && e.contains("data file") && e.contains("v.rawnan"),
        "{e}"
    );
}
