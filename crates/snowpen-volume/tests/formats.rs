//! Format features beyond our own writers' output: files written by hand or by other encoders
//! (big endian, header offsets, attached data, compression), stacking, cropping, atomic writes.

use std::fs;
use std::path::Path;

use ndarray::Array3;
use snowpen_volume::{
    read_volume, stack_z, write_npy, write_png_dir, write_tiff, AnyVolume, ByteOrder, Format,
    ReadOptions, TiffWriteOptions, Volume, VolumeIoError, VoxelSizeChoice, VoxelSizeSource,
};

fn header() -> ReadOptions {
    ReadOptions::new(VoxelSizeChoice::from_header())
}

fn user() -> ReadOptions {
    ReadOptions::new(VoxelSizeChoice::user_isotropic_m(1e-5))
}

/// Values (z, y, x) → distinct u16 with both bytes non-trivial (catches byte-order bugs).
fn expected_u16(shape: (usize, usize, usize)) -> Array3<u16> {
    Array3::from_shape_fn(shape, |(k, j, i)| {
        (0x0102u32 * (k * 97 + j * 13 + i) as u32 % 65521) as u16
    })
}

fn be_bytes(a: &Array3<u16>) -> Vec<u8> {
    a.iter().flat_map(|v| v.to_be_bytes()).collect()
}

fn as_u16(im: &snowpen_volume::ImportedVolume) -> &Array3<u16> {
    &im.volume.as_u16().expect("u16 volume").data
}

#[test]
fn mhd_big_endian_with_header_size_and_local_data() {
    let dir = tempfile::tempdir().unwrap();
    let want = expected_u16((3, 4, 5));
    // Detached, big endian, 16 junk bytes before the data.
    let mut raw = vec![0xAB; 16];
    raw.extend(be_bytes(&want));
    fs::write(dir.path().join("be.raw"), &raw).unwrap();
    let hdr = dir.path().join("be.mhd");
    fs::write(
        &hdr,
        "ObjectType = Image\nNDims = 3\nBinaryDataByteOrderMSB = True\nElementSpacing = 0.01 0.02 0.03\n\
         Offset = 0.005 0.01 0.015\nDimSize = 5 4 3\nElementType = MET_USHORT\nHeaderSize = 16\nElementDataFile = be.raw\n",
    )
    .unwrap();
    let im = read_volume(&hdr, &header()).unwrap();
    assert_eq!(as_u16(&im), &want);
    assert_eq!(im.byte_order, Some(ByteOrder::Big));
    let v = im.volume.voxel_size_m();
    assert!(
        (v[0] - 1e-5).abs() < 1e-18 && (v[1] - 2e-5).abs() < 1e-18 && (v[2] - 3e-5).abs() < 1e-18
    );
    // Offset is the centre of the first voxel: the corner is at 0.
    assert!(
        im.volume.origin_m().iter().all(|o| o.abs() < 1e-18),
        "{:?}",
        im.volume.origin_m()
    );
    assert!(im.notes.iter().any(|n| n.contains("millimetres")));
    match &im.voxel_size_source {
        VoxelSizeSource::Header { file, field } => {
            assert_eq!(file, &hdr);
            assert_eq!(field, "ElementSpacing");
        }
        other => panic!("{other:?}"),
    }
    // HeaderSize = -1: data at the end of the file.
    let t = fs::read_to_string(&hdr)
        .unwrap()
        .replace("HeaderSize = 16", "HeaderSize = -1");
    fs::write(&hdr, t).unwrap();
    assert_eq!(as_u16(&read_volume(&hdr, &header()).unwrap()), &want);
    // .mha with LOCAL data right after the header, little endian.
    let mha = dir.path().join("local.mha");
    let mut bytes = b"ObjectType = Image\nNDims = 3\nElementSpacing = 1 1 1\nDimSize = 5 4 3\nElementType = MET_USHORT\nElementDataFile = LOCAL\n".to_vec();
    bytes.extend(want.iter().flat_map(|v| v.to_le_bytes()));
    fs::write(&mha, bytes).unwrap();
    let im = read_volume(&mha, &header()).unwrap();
    assert_eq!(im.format, Format::Mhd);
    assert_eq!(as_u16(&im), &want);
    assert_eq!(im.volume.voxel_size_m(), [1e-3; 3]);
}

#[test]
fn nrrd_attached_detached_units_and_skips() {
    let dir = tempfile::tempdir().unwrap();
    let want = expected_u16((3, 4, 5));
    // Attached, big endian, spacings in micrometres.
    let p = dir.path().join("a.nrrd");
    let mut bytes = b"NRRD0004\n# comment\ntype: unsigned short\ndimension: 3\nsizes: 5 4 3\nspacings: 10 10 20\nunits: \"um\" \"um\" \"um\"\nendian: big\nencoding: raw\n\n".to_vec();
    bytes.extend(be_bytes(&want));
    fs::write(&p, bytes).unwrap();
    let im = read_volume(&p, &header()).unwrap();
    assert_eq!(im.format, Format::Nrrd);
    assert_eq!(as_u16(&im), &want);
    let v = im.volume.voxel_size_m();
    assert!(
        (v[0] - 1e-5).abs() < 1e-18 && (v[2] - 2e-5).abs() < 1e-18,
        "{v:?}"
    );
    // Detached with line skip 2 and byte skip 3, no units: millimetres, noted.
    let mut raw = b"line one\nline two\nxyz".to_vec();
    raw.extend(want.iter().flat_map(|v| v.to_le_bytes()));
    fs::write(dir.path().join("d.dat"), &raw).unwrap();
    let h = dir.path().join("d.nhdr");
    fs::write(
        &h,
        "NRRD0005\ntype: uint16\ndimension: 3\nsizes: 5 4 3\nspace directions: (0.01,0,0) (0,0.01,0) (0,0,0.01)\n\
         endian: little\nencoding: raw\nline skip: 2\nbyte skip: 3\ndata file: d.dat\n",
    )
    .unwrap();
    let im = read_volume(&h, &header()).unwrap();
    assert_eq!(as_u16(&im), &want);
    assert!((im.volume.voxel_size_m()[0] - 1e-5).abs() < 1e-18);
    assert!(
        im.notes.iter().any(|n| n.contains("no units")),
        "{:?}",
        im.notes
    );
    // byte skip -1: data at the end.
    let t = fs::read_to_string(&h)
        .unwrap()
        .replace("line skip: 2\nbyte skip: 3", "byte skip: -1");
    fs::write(&h, t).unwrap();
    assert_eq!(as_u16(&read_volume(&h, &header()).unwrap()), &want);
    // gzip encoding is refused clearly.
    let t = fs::read_to_string(&h)
        .unwrap()
        .replace("encoding: raw", "encoding: gzip");
    fs::write(&h, t).unwrap();
    assert!(matches!(
        read_volume(&h, &header()),
        Err(VolumeIoError::Unsupported { .. })
    ));
}

#[test]
fn npy_big_endian_written_by_hand() {
    let dir = tempfile::tempdir().unwrap();
    let want = expected_u16((2, 3, 4));
    let mut dict = "{'descr': '>u2', 'fortran_order': False, 'shape': (2, 3, 4), }".to_string();
    while !(10 + dict.len() + 1).is_multiple_of(64) {
        dict.push(' ');
    }
    dict.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend((dict.len() as u16).to_le_bytes());
    bytes.extend(dict.as_bytes());
    bytes.extend(be_bytes(&want));
    let p = dir.path().join("be.npy");
    fs::write(&p, &bytes).unwrap();
    let im = read_volume(&p, &user()).unwrap();
    assert_eq!(im.byte_order, Some(ByteOrder::Big));
    assert_eq!(as_u16(&im), &want);
    // Truncated data.
    fs::write(&p, &bytes[..bytes.len() - 3]).unwrap();
    assert!(matches!(
        read_volume(&p, &user()),
        Err(VolumeIoError::Truncated { .. })
    ));
    // Fortran order is refused (it would need a second buffer).
    let mut fb = bytes.clone();
    let at = fb.windows(5).position(|w| w == b"False").unwrap();
    fb.splice(at..at + 5, b"True ".iter().copied());
    fs::write(&p, &fb).unwrap();
    assert!(matches!(
        read_volume(&p, &user()),
        Err(VolumeIoError::Unsupported { .. })
    ));
}

#[test]
fn tiff_from_another_encoder_compressed_multi_page() {
    use tiff::encoder::{colortype, compression, TiffEncoder};
    let dir = tempfile::tempdir().unwrap();
    let want = expected_u16((4, 6, 7));
    let p = dir.path().join("lzw.tif");
    {
        let mut enc = TiffEncoder::new(fs::File::create(&p).unwrap()).unwrap();
        for k in 0..4 {
            let page: Vec<u16> = want
                .index_axis(ndarray::Axis(0), k)
                .iter()
                .copied()
                .collect();
            enc.write_image_with_compression::<colortype::Gray16, _>(7, 6, compression::Lzw, &page)
                .unwrap();
        }
    }
    let im = read_volume(&p, &user()).unwrap();
    assert_eq!(as_u16(&im), &want);
    assert_eq!(im.byte_order, Some(ByteOrder::Little));
    assert!(im.imagej.is_none());
    assert!(
        im.notes.iter().any(|n| n.contains("compressed")),
        "{:?}",
        im.notes
    );
    // f32 pages, deflate.
    let wf = want.mapv(|v| v as f32 * 0.5 - 100.0);
    let p = dir.path().join("deflate.tif");
    {
        let mut enc = TiffEncoder::new(fs::File::create(&p).unwrap()).unwrap();
        for k in 0..4 {
            let page: Vec<f32> = wf.index_axis(ndarray::Axis(0), k).iter().copied().collect();
            enc.write_image_with_compression::<colortype::Gray32Float, _>(
                7,
                6,
                compression::Deflate::default(),
                &page,
            )
            .unwrap();
        }
    }
    let im = read_volume(&p, &user()).unwrap();
    assert_eq!(im.volume.as_f32().unwrap().data, wf);
}

#[test]
fn imagej_calibration_used_only_when_trusted() {
    let dir = tempfile::tempdir().unwrap();
    let v = Volume::with_geometry(expected_u16((3, 4, 5)), [2e-6, 3e-6, 5e-6], [0.0; 3]).unwrap();
    let p = dir.path().join("cal.tif");
    write_tiff(&p, &v, &TiffWriteOptions::default()).unwrap();
    let im = read_volume(
        &p,
        &ReadOptions::new(VoxelSizeChoice::FromHeader { trust_imagej: true }),
    )
    .unwrap();
    let got = im.volume.voxel_size_m();
    assert!(
        (0..3).all(|i| (got[i] - v.voxel_size_m[i]).abs() < 1e-18),
        "{got:?}"
    );
    assert!(
        im.notes.iter().any(|n| n.contains("trusts")),
        "{:?}",
        im.notes
    );
    let ij = im.imagej.unwrap();
    assert_eq!(ij.unit.as_deref(), Some("micron"));
    assert_eq!(ij.images, Some(3));
    // A user value wins and the disagreeing ImageJ calibration is reported.
    let im = read_volume(&p, &user()).unwrap();
    assert_eq!(im.volume.voxel_size_m(), [1e-5; 3]);
    assert!(
        im.notes
            .iter()
            .any(|n| n.contains("ImageJ calibration") && n.contains("not applied")),
        "{:?}",
        im.notes
    );
}

#[test]
fn stack_and_crop() {
    let a = Volume::with_geometry(expected_u16((2, 3, 4)), [1e-5; 3], [1e-3, 0.0, 0.0]).unwrap();
    let b = Volume::new(Array3::from_elem((3, 3, 4), 7u16), 1e-5).unwrap();
    let s = stack_z(&[&a, &b]).unwrap();
    assert_eq!(s.shape(), [5, 3, 4]);
    assert_eq!(s.origin_m, a.origin_m);
    assert_eq!(s.data.slice(ndarray::s![0..2, .., ..]), a.data);
    assert!(s
        .data
        .slice(ndarray::s![2.., .., ..])
        .iter()
        .all(|&x| x == 7));
    let c = Volume::new(Array3::from_elem((1, 3, 5), 0u16), 1e-5).unwrap();
    assert!(matches!(
        stack_z(&[&a, &c]),
        Err(VolumeIoError::Geometry(_))
    ));
    let d = Volume::new(Array3::from_elem((1, 3, 4), 0u16), 2e-5).unwrap();
    assert!(matches!(
        stack_z(&[&a, &d]),
        Err(VolumeIoError::Geometry(_))
    ));
    assert!(stack_z::<u16>(&[]).is_err());
    // Crop through AnyVolume keeps physical positions.
    let any = AnyVolume::from(s.clone());
    let cr = any.crop([1, 1, 1], [3, 2, 2]).unwrap();
    assert_eq!(cr.shape(), [3, 2, 2]);
    let cv = cr.as_u16().unwrap();
    assert_eq!(cv.voxel_center_m(0, 0, 0), s.voxel_center_m(1, 1, 1));
    assert_eq!(cv.data[[0, 0, 0]], s.data[[1, 1, 1]]);
    assert!(matches!(
        any.crop([4, 0, 0], [2, 1, 1]),
        Err(VolumeIoError::Volume(_))
    ));
}

fn leftovers(dir: &Path) -> Vec<String> {
    fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp-"))
        .collect()
}

#[test]
fn writers_are_atomic_and_leave_no_temporaries() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let v = Volume::new(expected_u16((2, 3, 4)), 1e-5).unwrap();
    // Overwrite an existing file: the new content replaces the old entirely.
    let p = d.join("v.npy");
    fs::write(&p, vec![0u8; 100_000]).unwrap();
    write_npy(&p, &v).unwrap();
    assert_eq!(as_u16(&read_volume(&p, &header()).unwrap()), &v.data);
    // Replacing an existing slice directory with fewer slices leaves no stale slice.
    let pd = d.join("png");
    write_png_dir(&pd, &Volume::new(expected_u16((5, 3, 4)), 1e-5).unwrap()).unwrap();
    write_png_dir(&pd, &v).unwrap();
    assert_eq!(fs::read_dir(&pd).unwrap().count(), 2);
    // A failing write (f32 cannot be PNG) creates nothing.
    let f = Volume::new(Array3::<f32>::zeros((2, 2, 2)), 1e-5).unwrap();
    assert!(write_png_dir(d.join("never"), &f).is_err());
    assert!(!d.join("never").exists());
    // Writing into a missing directory fails with an I/O error naming the path.
    let missing = d.join("no/such/dir/v.tif");
    match write_tiff(&missing, &v, &TiffWriteOptions::default()) {
        Err(VolumeIoError::Io { path, .. }) => {
            assert!(path.to_string_lossy().contains("no/such/dir"))
        }
        other => panic!("expected Io error, got {other:?}"),
    }
    assert!(leftovers(d).is_empty(), "{:?}", leftovers(d));
}

#[cfg(feature = "hdf5")]
#[test]
fn hdf5_attributes_and_dataset_choice() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("fiji.h5");
    let want = expected_u16((3, 4, 5));
    {
        let f = hdf5::File::create(&p).unwrap();
        let g = f.create_group("exported").unwrap();
        let ds = g
            .new_dataset::<u16>()
            .shape([3, 4, 5])
            .create("data")
            .unwrap();
        ds.write_raw(want.as_slice().unwrap()).unwrap();
        // element_size_um is (z, y, x) in micrometres.
        ds.new_attr::<f64>()
            .shape([3])
            .create("element_size_um")
            .unwrap()
            .write_raw(&[30.0, 20.0, 10.0])
            .unwrap();
        f.new_dataset::<f32>().shape([4, 4]).create("flat").unwrap();
    }
    let im = read_volume(&p, &header()).unwrap();
    assert_eq!(as_u16(&im), &want);
    let v = im.volume.voxel_size_m();
    assert!(
        (v[0] - 10e-6).abs() < 1e-18
            && (v[1] - 20e-6).abs() < 1e-18
            && (v[2] - 30e-6).abs() < 1e-18,
        "{v:?}"
    );
    // Two 3-D datasets: ambiguous unless one is named.
    {
        let f = hdf5::File::append(&p).unwrap();
        f.new_dataset::<f64>()
            .shape([2, 2, 2])
            .create("other")
            .unwrap();
    }
    assert!(matches!(
        read_volume(&p, &header()),
        Err(VolumeIoError::Header { .. })
    ));
    let mut o = header();
    o.hdf5_dataset = Some("/exported/data".into());
    assert_eq!(as_u16(&read_volume(&p, &o).unwrap()), &want);
    o.hdf5_dataset = Some("other".into());
    assert!(matches!(
        read_volume(&p, &o),
        Err(VolumeIoError::UnsupportedSampleFormat { .. })
    ));
    o.hdf5_dataset = Some("flat".into());
    assert!(matches!(
        read_volume(&p, &o),
        Err(VolumeIoError::NotThreeD { .. })
    ));
}

#[test]
fn progress_counts_one_unit_per_slice() {
    use std::sync::atomic::{AtomicU64, Ordering};
    #[derive(Default)]
    struct Count {
        total: AtomicU64,
        done: AtomicU64,
    }
    impl snowpen_core::Progress for Count {
        fn begin(&self, _stage: &str, total: u64) {
            self.total.store(total, Ordering::SeqCst);
        }
        fn advance(&self, n: u64) {
            self.done.fetch_add(n, Ordering::SeqCst);
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let v = Volume::new(expected_u16((6, 3, 4)), 1e-5).unwrap();
    let paths = [
        (dir.path().join("p.tif"), 0),
        (dir.path().join("p.mhd"), 1),
        (dir.path().join("png"), 2),
        (dir.path().join("p.npy"), 3),
    ];
    for (p, kind) in &paths {
        match kind {
            0 => write_tiff(p, &v, &TiffWriteOptions::default()).unwrap(),
            1 => snowpen_volume::write_mhd(p, &v).unwrap(),
            2 => write_png_dir(p, &v).unwrap(),
            _ => write_npy(p, &v).unwrap(),
        }
        let c = Count::default();
        let im = snowpen_volume::read_volume_with_progress(p, &user(), &c).unwrap();
        assert_eq!(as_u16(&im), &v.data);
        assert_eq!(c.total.load(Ordering::SeqCst), 6, "{}", p.display());
        assert_eq!(c.done.load(Ordering::SeqCst), 6, "{}", p.display());
    }
}

/// A hand-made little-endian tiled TIFF (u8, 16×16 tiles, padded edge tiles filled with 0xEE).
fn write_tiled_tiff(path: &Path, want: &Array3<u8>) {
    let (nz, h, w) = want.dim();
    let t = 16usize;
    let (across, down) = (w.div_ceil(t), h.div_ceil(t));
    let ntiles = across * down;
    let mut b: Vec<u8> = b"II\x2a\x00\0\0\0\0".to_vec();
    let mut prev_next_ptr = 4usize;
    for k in 0..nz {
        let mut offsets = Vec::new();
        for ty in 0..down {
            for tx in 0..across {
                offsets.push(b.len() as u32);
                for r in 0..t {
                    for c in 0..t {
                        let (y, x) = (ty * t + r, tx * t + c);
                        b.push(if y < h && x < w {
                            want[[k, y, x]]
                        } else {
                            0xEE
                        });
                    }
                }
            }
        }
        let arrays = b.len();
        for o in &offsets {
            b.extend(o.to_le_bytes());
        }
        for _ in 0..ntiles {
            b.extend(((t * t) as u32).to_le_bytes());
        }
        let ifd = b.len();
        b[prev_next_ptr..prev_next_ptr + 4].copy_from_slice(&(ifd as u32).to_le_bytes());
        // (tag, type, count, value): 3 SHORT, 4 LONG.
        let entries: [(u16, u16, u32, u32); 11] = [
            (256, 4, 1, w as u32),
            (257, 4, 1, h as u32),
            (258, 3, 1, 8),
            (259, 3, 1, 1),
            (262, 3, 1, 1),
            (277, 3, 1, 1),
            (322, 4, 1, t as u32),
            (323, 4, 1, t as u32),
            (324, 4, ntiles as u32, arrays as u32),
            (325, 4, ntiles as u32, (arrays + 4 * ntiles) as u32),
            (339, 3, 1, 1),
        ];
        b.extend((entries.len() as u16).to_le_bytes());
        for (tag, typ, count, value) in entries {
            b.extend(tag.to_le_bytes());
            b.extend(typ.to_le_bytes());
            b.extend(count.to_le_bytes());
            if typ == 3 {
                b.extend((value as u16).to_le_bytes());
                b.extend([0, 0]);
            } else {
                b.extend(value.to_le_bytes());
            }
        }
        prev_next_ptr = b.len();
        b.extend([0u8; 4]);
    }
    fs::write(path, b).unwrap();
}

#[test]
fn tiled_tiff_with_padded_edge_tiles() {
    let dir = tempfile::tempdir().unwrap();
    let want = Array3::from_shape_fn((3, 18, 20), |(k, j, i)| ((k * 53 + j * 7 + i) % 200) as u8);
    let p = dir.path().join("tiled.tif");
    write_tiled_tiff(&p, &want);
    let im = read_volume(&p, &user()).unwrap();
    assert_eq!(im.volume.as_u8().unwrap().data, want);
}

#[test]
fn reduced_resolution_thumbnail_pages_are_skipped() {
    use tiff::encoder::{colortype, TiffEncoder};
    use tiff::tags::Tag;
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("thumb.tif");
    let want = Array3::from_shape_fn((3, 4, 5), |(k, j, i)| (k * 20 + j * 5 + i) as u8);
    {
        let mut enc = TiffEncoder::new(fs::File::create(&p).unwrap()).unwrap();
        for k in 0..3 {
            let page: Vec<u8> = want
                .index_axis(ndarray::Axis(0), k)
                .iter()
                .copied()
                .collect();
            enc.write_image::<colortype::Gray8>(5, 4, &page).unwrap();
            if k == 0 {
                // An RGB thumbnail flagged as reduced resolution, as some scanners write.
                let mut img = enc.new_image::<colortype::RGB8>(2, 2).unwrap();
                img.encoder().write_tag(Tag::NewSubfileType, 1u32).unwrap();
                img.write_data(&[200u8; 12]).unwrap();
            }
        }
    }
    let im = read_volume(&p, &user()).unwrap();
    assert_eq!(im.volume.as_u8().unwrap().data, want);
    assert!(
        im.notes.iter().any(|n| n.contains("reduced-resolution")),
        "{:?}",
        im.notes
    );
    // Without the flag the RGB page is an error, not silently skipped.
    let p2 = dir.path().join("rgbpage.tif");
    {
        let mut enc = TiffEncoder::new(fs::File::create(&p2).unwrap()).unwrap();
        enc.write_image::<colortype::Gray8>(5, 4, &[0u8; 20])
            .unwrap();
        enc.write_image::<colortype::RGB8>(2, 2, &[0u8; 12])
            .unwrap();
    }
    assert!(matches!(
        read_volume(&p2, &user()),
        Err(VolumeIoError::UnsupportedSampleFormat { .. })
    ));
}
