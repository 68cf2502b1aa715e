//! Corrupted inputs never panic: deterministic random mutations (byte flips, large values,
//! truncation) of small valid files of every format must give `Ok` or a `VolumeIoError`.

use std::fs;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use ndarray::Array3;
use snowpen_volume::{
    read_volume, write_mhd, write_npy, write_nrrd, write_png_dir, write_tiff, ByteOrder,
    ReadOptions, TiffWriteOptions, Volume, VoxelSizeChoice,
};

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn mutate(orig: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = orig.to_vec();
    match rng.below(4) {
        0 => {
            for _ in 0..1 + rng.below(4) {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
        }
        1 => {
            // A large value somewhere in the first 512 bytes (headers, IFDs, sizes).
            let i = rng.below(b.len().min(512).saturating_sub(4));
            let v: [u8; 4] = match rng.below(3) {
                0 => [0xFF; 4],
                1 => [0x7F, 0xFF, 0xFF, 0xFF],
                _ => (rng.next() as u32).to_le_bytes(),
            };
            b[i..i + 4].copy_from_slice(&v);
        }
        2 => b.truncate(rng.below(b.len())),
        _ => {
            let i = rng.below(b.len());
            b[i] = rng.next() as u8;
        }
    }
    b
}

fn volume() -> Volume<u16> {
    Volume::new(
        Array3::from_shape_fn((4, 5, 6), |(k, j, i)| (k * 900 + j * 40 + i) as u16),
        1e-5,
    )
    .unwrap()
}

/// Mutates `target` (one file of the input at `read_path`) `n` times and reads each variant.
fn fuzz(read_path: &Path, target: &Path, n: usize, seed: u64) {
    let orig = fs::read(target).unwrap();
    let mut rng = Rng(seed);
    let opts = ReadOptions::new(VoxelSizeChoice::user_isotropic_m(1e-5));
    let mut errors = 0;
    for k in 0..n {
        let m = mutate(&orig, &mut rng);
        fs::write(target, &m).unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| read_volume(read_path, &opts)));
        match r {
            Err(_) => panic!(
                "mutation {k} of {} panicked (kept as {}.panic)",
                target.display(),
                target.display()
            ),
            Ok(Err(e)) => {
                errors += 1;
                assert!(!e.to_string().is_empty());
            }
            Ok(Ok(_)) => {}
        }
    }
    fs::write(target, &orig).unwrap();
    // Most mutations must be detected (a flipped pixel byte is the only silent kind).
    assert!(errors > 0, "{}: no mutation was detected", target.display());
    assert!(read_volume(read_path, &opts).is_ok());
}

#[test]
fn corrupted_files_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let v = volume();
    let p = d.join("le.tif");
    write_tiff(&p, &v, &TiffWriteOptions::default()).unwrap();
    fuzz(&p, &p, 80, 1);
    let p = d.join("be.tif");
    write_tiff(
        &p,
        &v,
        &TiffWriteOptions {
            byte_order: ByteOrder::Big,
            ..Default::default()
        },
    )
    .unwrap();
    fuzz(&p, &p, 80, 2);
    let p = d.join("v.npy");
    write_npy(&p, &v).unwrap();
    fuzz(&p, &p, 60, 3);
    fuzz(&p, &d.join("v.json"), 30, 4);
    let p = d.join("v.mhd");
    write_mhd(&p, &v).unwrap();
    fuzz(&p, &p, 60, 5);
    let p = d.join("v.nhdr");
    write_nrrd(&p, &v).unwrap();
    fuzz(&p, &p, 60, 6);
    let p = d.join("png");
    write_png_dir(&p, &v).unwrap();
    fuzz(&p, &p.join("slice_0002.png"), 60, 7);
}
