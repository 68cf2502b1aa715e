//! Reads the real reference files in `/work/shared/data` (read in place, never copied).

use std::path::PathBuf;

use snowpen_volume::{
    read_volume, AnyVolume, ByteOrder, Format, ReadOptions, VolumeIoError, VoxelSizeChoice,
    VoxelSizeSource,
};

fn shared_data() -> PathBuf {
    // crates/snowpen-volume -> workspace root -> ../shared/data
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if root.exists() {
        root
    } else {
        PathBuf::from("/work/shared/data")
    }
}

fn fiberform() -> PathBuf {
    shared_data().join("puma_fiberform/100_fiberform.tif")
}

#[test]
fn fiberform_reads_as_100_cubed_u8_big_endian_with_inch_reported_not_applied() {
    let path = fiberform();
    let opts = ReadOptions::new(VoxelSizeChoice::user_isotropic_m(1.3e-6));
    let im = read_volume(&path, &opts).unwrap();
    assert_eq!(im.format, Format::Tiff);
    assert_eq!(im.byte_order, Some(ByteOrder::Big));
    assert_eq!(im.volume.shape(), [100, 100, 100]);
    let AnyVolume::U8(v) = &im.volume else {
        panic!("expected u8, got {:?}", im.volume.sample_type())
    };
    assert_eq!(v.voxel_size_m, [1.3e-6; 3]);
    assert_eq!(im.voxel_size_source, VoxelSizeSource::User);
    let ij = im.imagej.as_ref().expect("ImageJ description parsed");
    assert_eq!(ij.unit.as_deref(), Some("inch"));
    assert_eq!(ij.images, Some(100));
    assert_eq!(ij.slices, Some(100));
    assert!(
        im.notes
            .iter()
            .any(|n| n.contains("unit=inch") && n.contains("not applied")),
        "notes: {:?}",
        im.notes
    );
    // Reference values from an independent parse of the file (a 30-line Python `struct`
    // reader of the big-endian IFDs and strips): voxel values, per-page sums, total sum.
    // (SOURCES.md says 242 distinct grey levels; the file has 256 — all byte values occur.)
    for (idx, want) in [
        ([0, 0, 0], 206u8),
        ([50, 50, 50], 32),
        ([99, 99, 99], 43),
        ([10, 20, 30], 60),
        ([99, 0, 57], 16),
    ] {
        assert_eq!(v.data[idx], want, "voxel {idx:?}");
    }
    let page_sum = |k: usize| {
        v.data
            .index_axis(ndarray::Axis(0), k)
            .iter()
            .map(|&x| x as u64)
            .sum::<u64>()
    };
    assert_eq!(page_sum(0), 763_753);
    assert_eq!(page_sum(99), 676_250);
    assert_eq!(v.data.iter().map(|&x| x as u64).sum::<u64>(), 64_449_827);
    // ImageJ resolution: XResolution = 100 pixels per inch -> 0.01 inch, reported only.
    assert_eq!(ij.pixel_width, Some(0.01));
}

#[test]
fn fiberform_from_header_is_refused_because_imagej_is_not_trusted() {
    let opts = ReadOptions::new(VoxelSizeChoice::from_header());
    match read_volume(fiberform(), &opts) {
        Err(VolumeIoError::MissingVoxelSize { path, detail }) => {
            assert!(path.ends_with("100_fiberform.tif"));
            assert!(detail.contains("unit=inch"), "{detail}");
        }
        other => panic!("expected MissingVoxelSize, got {other:?}"),
    }
    // Even when trusted, the file has no spacing=, so there is no complete calibration.
    let opts = ReadOptions::new(VoxelSizeChoice::FromHeader { trust_imagej: true });
    assert!(matches!(
        read_volume(fiberform(), &opts),
        Err(VolumeIoError::MissingVoxelSize { .. })
    ));
}
