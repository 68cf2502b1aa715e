//! Write → read round trips for every format and sample type: same bits, same geometry.

use ndarray::Array3;
use snowpen_volume::{
    read_volume, write_mhd, write_npy, write_nrrd, write_png_dir, write_tiff, write_tiff_dir,
    AnyVolume, ByteOrder, Format, ReadOptions, Sample, TiffWriteOptions, Volume, VoxelSizeChoice,
    VoxelSizeSource,
};

const SHAPE: (usize, usize, usize) = (5, 7, 9); // (z, y, x), all different to catch axis swaps
const VOXEL: [f64; 3] = [1.3e-6, 2.5e-6, 20e-6];
const ORIGIN: [f64; 3] = [1e-3, -2e-3, 3.5e-3];

/// Deterministic xorshift values covering the full range of each type.
fn bits(n: usize, seed: u64) -> Vec<u64> {
    let mut s = seed | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        })
        .collect()
}

fn vol_u8() -> Volume<u8> {
    let v: Vec<u8> = bits(SHAPE.0 * SHAPE.1 * SHAPE.2, 1)
        .iter()
        .map(|b| *b as u8)
        .collect();
    Volume::with_geometry(Array3::from_shape_vec(SHAPE, v).unwrap(), VOXEL, ORIGIN).unwrap()
}
fn vol_u16() -> Volume<u16> {
    let v: Vec<u16> = bits(SHAPE.0 * SHAPE.1 * SHAPE.2, 2)
        .iter()
        .map(|b| *b as u16)
        .collect();
    Volume::with_geometry(Array3::from_shape_vec(SHAPE, v).unwrap(), VOXEL, ORIGIN).unwrap()
}
fn vol_f32() -> Volume<f32> {
    // Random finite bit patterns (all exponents, both signs, subnormals), plus -0.0.
    let mut v: Vec<f32> = bits(SHAPE.0 * SHAPE.1 * SHAPE.2, 3)
        .iter()
        .map(|b| {
            let x = f32::from_bits(*b as u32);
            if x.is_finite() {
                x
            } else {
                f32::from_bits((*b as u32) & 0xBF7F_FFFF)
            }
        })
        .collect();
    v[0] = -0.0;
    Volume::with_geometry(Array3::from_shape_vec(SHAPE, v).unwrap(), VOXEL, ORIGIN).unwrap()
}

fn rel_close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() <= tol * a[i].abs().max(b[i].abs()).max(1e-300))
}

fn same_bits<T: Sample>(a: &Volume<T>, b: &AnyVolume) {
    let b = T::from_any(b).unwrap_or_else(|| panic!("type changed to {:?}", b.sample_type()));
    assert_eq!(a.data.dim(), b.data.dim());
    for (x, y) in a.data.iter().zip(b.data.iter()) {
        // Compare bit patterns (f32: -0.0 vs 0.0 and NaN payloads must survive too).
        assert!(format!("{x:?}") == format!("{y:?}"), "{x:?} != {y:?}");
    }
}

/// Checks one round trip. `geometry_tol` is the relative tolerance of the voxel size (text
/// headers store decimal millimetres/microns); `origin` says whether the format stores it.
fn check<T: Sample>(
    v: &Volume<T>,
    path: &std::path::Path,
    choice: VoxelSizeChoice,
    format: Format,
    geometry_tol: f64,
    origin: bool,
) {
    let im = read_volume(path, &ReadOptions::new(choice)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(im.format, format);
    same_bits(v, &im.volume);
    let got = im.volume.voxel_size_m();
    assert!(
        rel_close(got, v.voxel_size_m, geometry_tol),
        "voxel {got:?} vs {:?}",
        v.voxel_size_m
    );
    if origin {
        let o = im.volume.origin_m();
        assert!(
            (0..3).all(|i| (o[i] - v.origin_m[i]).abs() < 1e-15),
            "origin {o:?} vs {:?}",
            v.origin_m
        );
    } else {
        assert_eq!(im.volume.origin_m(), [0.0; 3]);
    }
    if let VoxelSizeChoice::FromHeader { .. } = choice {
        assert!(matches!(
            im.voxel_size_source,
            VoxelSizeSource::Header { .. }
        ));
    }
}

fn all_formats<T: Sample + ndarray_npy_bound::Npy>(v: Volume<T>) {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let header = VoxelSizeChoice::from_header();
    let trust_ij = VoxelSizeChoice::FromHeader { trust_imagej: true };
    let user = VoxelSizeChoice::User {
        voxel_size_m: VOXEL,
    };

    for order in [ByteOrder::Little, ByteOrder::Big] {
        let opts = TiffWriteOptions {
            byte_order: order,
            ..Default::default()
        };
        let p = d.join(format!("stack_{order:?}.tif"));
        write_tiff(&p, &v, &opts).unwrap();
        check(&v, &p, trust_ij, Format::Tiff, 1e-12, false);
        let im = read_volume(&p, &ReadOptions::new(user)).unwrap();
        assert_eq!(im.byte_order, Some(order));

        let sd = d.join(format!("slices_{order:?}"));
        write_tiff_dir(&sd, &v, &opts).unwrap();
        check(&v, &sd, trust_ij, Format::Tiff, 1e-12, false);
        assert_eq!(
            read_volume(&sd, &ReadOptions::new(user))
                .unwrap()
                .files
                .len(),
            SHAPE.0
        );
    }
    if T::TYPE != snowpen_volume::SampleType::F32 {
        let pd = d.join("png");
        write_png_dir(&pd, &v).unwrap();
        check(&v, &pd, user, Format::Png, 0.0, false);
    }
    let p = d.join("v.mhd");
    write_mhd(&p, &v).unwrap();
    check(&v, &p, header, Format::Mhd, 1e-12, true);

    let p = d.join("v.nhdr");
    write_nrrd(&p, &v).unwrap();
    check(&v, &p, header, Format::Nrrd, 1e-12, true);

    let p = d.join("v.npy");
    T::write(&p, &v);
    check(&v, &p, header, Format::Npy, 0.0, true);

    #[cfg(feature = "hdf5")]
    {
        let p = d.join("v.h5");
        T::write_h5(&p, &v);
        check(&v, &p, header, Format::Hdf5, 0.0, true);
    }
}

/// Lets the generic test call `write_npy`, whose bound includes ndarray-npy's element trait.
mod ndarray_npy_bound {
    use super::*;
    pub trait Npy: Sized {
        fn write(p: &std::path::Path, v: &Volume<Self>);
        #[cfg(feature = "hdf5")]
        fn write_h5(p: &std::path::Path, v: &Volume<Self>);
    }
    impl Npy for u8 {
        fn write(p: &std::path::Path, v: &Volume<Self>) {
            write_npy(p, v).unwrap()
        }
        #[cfg(feature = "hdf5")]
        fn write_h5(p: &std::path::Path, v: &Volume<Self>) {
            snowpen_volume::write_hdf5(p, v).unwrap()
        }
    }
    impl Npy for u16 {
        fn write(p: &std::path::Path, v: &Volume<Self>) {
            write_npy(p, v).unwrap()
        }
        #[cfg(feature = "hdf5")]
        fn write_h5(p: &std::path::Path, v: &Volume<Self>) {
            snowpen_volume::write_hdf5(p, v).unwrap()
        }
    }
    impl Npy for f32 {
        fn write(p: &std::path::Path, v: &Volume<Self>) {
            write_npy(p, v).unwrap()
        }
        #[cfg(feature = "hdf5")]
        fn write_h5(p: &std::path::Path, v: &Volume<Self>) {
            snowpen_volume::write_hdf5(p, v).unwrap()
        }
    }
}

#[test]
fn round_trip_u8_every_format() {
    all_formats(vol_u8());
}

#[test]
fn round_trip_u16_every_format() {
    all_formats(vol_u16());
}

#[test]
fn round_trip_f32_every_format() {
    all_formats(vol_f32());
}

#[test]
fn write_volume_dispatches_every_format() {
    use snowpen_volume::write_volume;
    let dir = tempfile::tempdir().unwrap();
    let any = AnyVolume::from(vol_u16());
    let header = VoxelSizeChoice::from_header();
    let user = VoxelSizeChoice::User {
        voxel_size_m: VOXEL,
    };
    let cases: Vec<(&str, Format, bool, VoxelSizeChoice)> = vec![
        ("a.tif", Format::Tiff, false, user),
        ("tdir", Format::Tiff, true, user),
        ("pdir", Format::Png, true, user),
        ("a.mhd", Format::Mhd, false, header),
        ("a.nhdr", Format::Nrrd, false, header),
        ("a.npy", Format::Npy, false, header),
    ];
    for (name, format, slice_dir, choice) in cases {
        let p = dir.path().join(name);
        write_volume(&p, &any, format, slice_dir).unwrap();
        let im = read_volume(&p, &ReadOptions::new(choice)).unwrap();
        assert_eq!(im.format, format);
        assert_eq!(
            im.volume.as_u16().unwrap().data,
            any.as_u16().unwrap().data,
            "{name}"
        );
    }
    // Combinations that do not exist are refused, not silently mapped.
    assert!(write_volume(dir.path().join("x.npy"), &any, Format::Npy, true).is_err());
    assert!(write_volume(dir.path().join("x.png"), &any, Format::Png, false).is_err());
}
