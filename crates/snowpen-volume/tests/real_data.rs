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

fn snow_png() -> PathBuf {
    shared_data().join("snowex_2s7_smp_microct/2n13_139-137cm_20um_redo_rec_voi_0253.png")
}

#[test]
fn real_snow_palette_png_slice_is_read_as_grey() {
    let png = snow_png();
    // A single PNG is 2-D: refused with a specific error.
    match read_volume(
        &png,
        &ReadOptions::new(VoxelSizeChoice::user_isotropic_m(20e-6)),
    ) {
        Err(VolumeIoError::NotThreeD { path, .. }) => assert_eq!(path, png),
        other => panic!("expected NotThreeD, got {other:?}"),
    }
    // Two links to the real slice (the file itself is read in place, not copied).
    let dir = tempfile::tempdir().unwrap();
    for k in [0, 1] {
        std::os::unix::fs::symlink(&png, dir.path().join(format!("slice_{k}.png"))).unwrap();
    }
    let im = read_volume(
        dir.path(),
        &ReadOptions::new(VoxelSizeChoice::user_isotropic_m(20e-6)),
    )
    .unwrap();
    assert_eq!(im.format, Format::Png);
    assert_eq!(im.volume.shape(), [2, 535, 535]);
    let AnyVolume::U8(v) = &im.volume else {
        panic!("u8 expected")
    };
    assert!(
        im.notes.iter().any(|n| n.contains("grey palette")),
        "{:?}",
        im.notes
    );
    // Binary segmentation. Reference counts from an independent decode (Python zlib +
    // PNG unfiltering): per slice 222 057 pixels of index 0 (grey 0, pore) and 64 168 of index
    // 255, whose palette entry is (254, 254, 254): ice reads as 254, not 255.
    let ice = v.data.iter().filter(|&&x| x == 254).count();
    let pore = v.data.iter().filter(|&&x| x == 0).count();
    assert_eq!(ice, 2 * 64_168);
    assert_eq!(pore, 2 * 222_057);
    assert_eq!(ice + pore, v.len());
    // The pHYs chunk (48 564 px/m = 20.59 µm) is reported, not applied.
    assert!(
        im.notes
            .iter()
            .any(|n| n.contains("pHYs") && n.contains("not applied")),
        "{:?}",
        im.notes
    );
    // Independent check of the decoding: decode with the png crate's own palette expansion
    // (indexed -> RGB) and compare the red channel with our grey values.
    let mut dec = png::Decoder::new(std::fs::File::open(&png).unwrap());
    dec.set_transformations(png::Transformations::EXPAND);
    let mut r = dec.read_info().unwrap();
    let mut rgb = vec![0u8; r.output_buffer_size()];
    let info = r.next_frame(&mut rgb).unwrap();
    let ch = info.color_type.samples();
    let ours = v.data.index_axis(ndarray::Axis(0), 1);
    for (k, g) in ours.iter().enumerate() {
        assert_eq!(*g, rgb[k * ch], "pixel {k}");
    }
}
