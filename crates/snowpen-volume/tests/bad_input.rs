//! Bad inputs give specific errors naming the file, never a panic. Bad files are generated here.

use std::fs;
use std::path::Path;

use ndarray::{Array2, Array3};
use snowpen_volume::{
    read_volume, write_mhd, write_npy, write_tiff, write_tiff_dir, AnyVolume, Format, ReadOptions,
    TiffWriteOptions, Volume, VolumeIoError, VoxelSizeChoice,
};

fn user() -> ReadOptions {
    ReadOptions::new(VoxelSizeChoice::user_isotropic_m(1e-5))
}

fn header() -> ReadOptions {
    ReadOptions::new(VoxelSizeChoice::from_header())
}

fn ramp_u16(shape: (usize, usize, usize)) -> Volume<u16> {
    let data = Array3::from_shape_fn(shape, |(k, j, i)| (k * 1000 + j * 31 + i) as u16);
    Volume::new(data, 1e-5).unwrap()
}

/// Asserts that the error message names `file` (its file name) and returns the error.
fn names(err: VolumeIoError, file: &Path) -> VolumeIoError {
    let msg = err.to_string();
    let name = file.file_name().unwrap().to_string_lossy();
    assert!(msg.contains(&*name), "error does not name {name}: {msg}");
    err
}

fn read_err(path: &Path, opts: &ReadOptions) -> VolumeIoError {
    match read_volume(path, opts) {
        Ok(im) => panic!(
            "expected an error for {}, got a volume of shape {:?}",
            path.display(),
            im.volume.shape()
        ),
        Err(e) => e,
    }
}

fn write_tiff_crate<C: tiff::encoder::colortype::ColorType>(
    path: &Path,
    w: u32,
    h: u32,
    pages: usize,
    data: &[C::Inner],
) where
    [C::Inner]: tiff::encoder::TiffValue,
{
    let f = fs::File::create(path).unwrap();
    let mut enc = tiff::encoder::TiffEncoder::new(f).unwrap();
    for _ in 0..pages {
        enc.write_image::<C>(w, h, data).unwrap();
    }
}

#[test]
fn truncated_tiff_at_any_cut_is_truncated_error() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.tif");
    write_tiff(&full, &ramp_u16((4, 6, 8)), &TiffWriteOptions::default()).unwrap();
    let bytes = fs::read(&full).unwrap();
    // Cuts inside page data, inside an IFD, and right at page boundaries.
    let mut cuts: Vec<usize> = (1..12).map(|k| bytes.len() * k / 12).collect();
    cuts.extend([bytes.len() - 1, bytes.len() - 4, 300, 9]);
    for cut in cuts {
        let p = dir.path().join(format!("cut_{cut}.tif"));
        fs::write(&p, &bytes[..cut]).unwrap();
        match names(read_err(&p, &user()), &p) {
            VolumeIoError::Truncated { .. } => {}
            other => panic!(
                "cut at {cut}/{}: expected Truncated, got {other:?}",
                bytes.len()
            ),
        }
    }
    // A file shorter than the TIFF header.
    let p = dir.path().join("tiny.tif");
    fs::write(&p, b"II*").unwrap();
    assert!(matches!(
        read_err(&p, &user().with_format(Format::Tiff)),
        VolumeIoError::Truncated { .. }
    ));
}

#[test]
fn slices_of_different_sizes_in_a_directory() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("stack");
    write_tiff_dir(&d, &ramp_u16((3, 6, 8)), &TiffWriteOptions::default()).unwrap();
    // Replace the middle slice by a 6×9 one.
    let odd = d.join("slice_0001.tif");
    write_tiff_crate::<tiff::encoder::colortype::Gray16>(&odd, 9, 6, 1, &[7u16; 54]);
    match names(read_err(&d, &user()), &odd) {
        VolumeIoError::SliceSizeMismatch {
            expected_h: 6,
            expected_w: 8,
            found_h: 6,
            found_w: 9,
            ..
        } => {}
        other => panic!("expected SliceSizeMismatch, got {other:?}"),
    }
    // PNG directory: same rule.
    let p = dir.path().join("png");
    fs::create_dir(&p).unwrap();
    write_png(
        &p.join("a_1.png"),
        4,
        4,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        &[0; 16],
    );
    write_png(
        &p.join("a_2.png"),
        5,
        4,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        &[0; 20],
    );
    let bad = p.join("a_2.png");
    assert!(matches!(
        names(read_err(&p, &user()), &bad),
        VolumeIoError::SliceSizeMismatch { .. }
    ));
    // Pages of different sizes inside one multi-page TIFF.
    let f = dir.path().join("pages.tif");
    {
        let file = fs::File::create(&f).unwrap();
        let mut enc = tiff::encoder::TiffEncoder::new(file).unwrap();
        enc.write_image::<tiff::encoder::colortype::Gray8>(4, 4, &[0; 16])
            .unwrap();
        enc.write_image::<tiff::encoder::colortype::Gray8>(4, 5, &[0; 20])
            .unwrap();
    }
    assert!(matches!(
        names(read_err(&f, &user()), &f),
        VolumeIoError::SliceSizeMismatch { .. }
    ));
}

#[test]
fn mhd_dimsize_not_matching_data_size() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.mhd");
    write_mhd(&p, &ramp_u16((4, 5, 6))).unwrap();
    let text = fs::read_to_string(&p)
        .unwrap()
        .replace("DimSize = 6 5 4", "DimSize = 6 5 5");
    fs::write(&p, text).unwrap();
    match names(read_err(&p, &header()), &p) {
        VolumeIoError::RawSizeMismatch {
            dims_xyz: [6, 5, 5],
            expected_bytes: 300,
            found_bytes: 240,
            ..
        } => {}
        other => panic!("expected RawSizeMismatch, got {other:?}"),
    }
    // Data file too long is also a mismatch (not silently ignored).
    let raw = dir.path().join("v.raw");
    let mut data = fs::read(&raw).unwrap();
    data.extend_from_slice(&[0; 120]);
    fs::write(&raw, &data).unwrap();
    let text = fs::read_to_string(&p)
        .unwrap()
        .replace("DimSize = 6 5 5", "DimSize = 6 5 4");
    fs::write(&p, text).unwrap();
    assert!(matches!(
        read_err(&p, &header()),
        VolumeIoError::RawSizeMismatch {
            found_bytes: 360,
            ..
        }
    ));
}

fn write_png(path: &Path, w: u32, h: u32, ct: png::ColorType, bd: png::BitDepth, data: &[u8]) {
    write_png_palette(path, w, h, ct, bd, data, None)
}

fn write_png_palette(
    path: &Path,
    w: u32,
    h: u32,
    ct: png::ColorType,
    bd: png::BitDepth,
    data: &[u8],
    palette: Option<Vec<u8>>,
) {
    let f = fs::File::create(path).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), w, h);
    enc.set_color(ct);
    enc.set_depth(bd);
    if let Some(p) = palette {
        enc.set_palette(p);
    }
    let mut wr = enc.write_header().unwrap();
    wr.write_image_data(data).unwrap();
    wr.finish().unwrap();
}

/// Sets the value of a SHORT tag in the first IFD of a little-endian TIFF.
fn patch_short_tag(path: &Path, tag: u16, value: u16) {
    let mut b = fs::read(path).unwrap();
    assert_eq!(&b[..2], b"II");
    let ifd = u32::from_le_bytes(b[4..8].try_into().unwrap()) as usize;
    let n = u16::from_le_bytes([b[ifd], b[ifd + 1]]) as usize;
    for e in 0..n {
        let at = ifd + 2 + 12 * e;
        if u16::from_le_bytes([b[at], b[at + 1]]) == tag {
            b[at + 8..at + 10].copy_from_slice(&value.to_le_bytes());
            fs::write(path, b).unwrap();
            return;
        }
    }
    panic!("tag {tag} not found");
}

#[test]
fn unsupported_sample_formats_rgb_12_bit_64_bit() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let check = |p: &Path, what: &str| match names(read_err(p, &user()), p) {
        VolumeIoError::UnsupportedSampleFormat { found, .. } => {
            assert!(found.contains(what), "{found:?} should mention {what:?}")
        }
        other => panic!(
            "{}: expected UnsupportedSampleFormat, got {other:?}",
            p.display()
        ),
    };
    // RGB TIFF.
    let p = d.join("rgb.tif");
    write_tiff_crate::<tiff::encoder::colortype::RGB8>(&p, 4, 4, 3, &[9u8; 48]);
    check(&p, "RGB");
    // 64-bit float TIFF.
    let p = d.join("f64.tif");
    write_tiff_crate::<tiff::encoder::colortype::Gray64Float>(&p, 4, 4, 3, &[1.0f64; 16]);
    check(&p, "64-bit float");
    // 16-bit signed TIFF.
    let p = d.join("i16.tif");
    write_tiff_crate::<tiff::encoder::colortype::GrayI16>(&p, 4, 4, 3, &[-1i16; 16]);
    check(&p, "16-bit signed");
    // 12-bit TIFF (BitsPerSample patched to 12).
    let p = d.join("twelve.tif");
    write_tiff(&p, &ramp_u16((3, 4, 4)), &TiffWriteOptions::default()).unwrap();
    patch_short_tag(&p, 258, 12);
    check(&p, "12-bit");
    // RGB PNG slices.
    let pd = d.join("rgbpng");
    fs::create_dir(&pd).unwrap();
    for k in 0..2 {
        write_png(
            &pd.join(format!("s{k}.png")),
            2,
            2,
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &[1; 12],
        );
    }
    check(&pd, "Rgb");
    // Palette PNG with a colour entry is refused (grey palettes are read, see real_data.rs).
    let pd = d.join("colourpal");
    fs::create_dir(&pd).unwrap();
    for k in 0..2 {
        write_png_palette(
            &pd.join(format!("s{k}.png")),
            2,
            2,
            png::ColorType::Indexed,
            png::BitDepth::Eight,
            &[0, 1, 1, 0],
            Some(vec![0, 0, 0, 255, 0, 0]),
        );
    }
    check(&pd, "colour entry");
    // MetaImage double, NPY float64.
    let p = d.join("v.mhd");
    write_mhd(&p, &ramp_u16((2, 2, 2))).unwrap();
    let t = fs::read_to_string(&p)
        .unwrap()
        .replace("MET_USHORT", "MET_DOUBLE");
    fs::write(&p, t).unwrap();
    check(&p, "MET_DOUBLE");
    let p = d.join("f8.npy");
    ndarray_npy::write_npy(&p, &Array3::<f64>::zeros((2, 2, 2))).unwrap();
    check(&p, "<f8");
}

#[test]
fn nan_and_inf_in_float_volume() {
    let dir = tempfile::tempdir().unwrap();
    let mut data = Array3::<f32>::from_elem((3, 4, 5), 1.5);
    data[[1, 2, 3]] = f32::NAN;
    data[[2, 0, 0]] = f32::INFINITY;
    let v = Volume::new(data, 1e-5).unwrap();
    let p = dir.path().join("nan.npy");
    write_npy(&p, &v).unwrap();
    match names(read_err(&p, &header()), &p) {
        VolumeIoError::NonFinite {
            index_zyx: [1, 2, 3],
            count: 2,
            value,
            ..
        } => assert!(value.is_nan()),
        other => panic!("expected NonFinite, got {other:?}"),
    }
    let p = dir.path().join("inf.tif");
    let mut d2 = Array3::<f32>::zeros((2, 2, 2));
    d2[[1, 1, 0]] = f32::NEG_INFINITY;
    write_tiff(
        &p,
        &Volume::new(d2, 1e-5).unwrap(),
        &TiffWriteOptions::default(),
    )
    .unwrap();
    match names(read_err(&p, &user()), &p) {
        VolumeIoError::NonFinite {
            index_zyx: [1, 1, 0],
            count: 1,
            value,
            ..
        } => assert_eq!(value, f32::NEG_INFINITY),
        other => panic!("expected NonFinite, got {other:?}"),
    }
}

#[test]
fn empty_directory_and_directory_without_slices() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("empty");
    fs::create_dir(&d).unwrap();
    assert!(matches!(
        names(read_err(&d, &user()), &d),
        VolumeIoError::EmptyDirectory { .. }
    ));
    fs::write(d.join("notes.txt"), "hello").unwrap();
    fs::write(d.join(".hidden.tif"), "x").unwrap();
    assert!(matches!(
        read_err(&d, &user()),
        VolumeIoError::EmptyDirectory { .. }
    ));
    // With an explicit format the listing is still empty.
    assert!(matches!(
        read_err(&d, &user().with_format(Format::Png)),
        VolumeIoError::EmptyDirectory { .. }
    ));
}

#[test]
fn two_d_image_where_3d_required() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let is_2d = |p: &Path| match names(read_err(p, &user()), p) {
        VolumeIoError::NotThreeD { .. } => {}
        other => panic!("{}: expected NotThreeD, got {other:?}", p.display()),
    };
    let p = d.join("one_page.tif");
    write_tiff(&p, &ramp_u16((1, 4, 4)), &TiffWriteOptions::default()).unwrap();
    is_2d(&p);
    let p = d.join("single.png");
    write_png(
        &p,
        3,
        3,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        &[0; 9],
    );
    is_2d(&p);
    let p = d.join("flat.npy");
    ndarray_npy::write_npy(&p, &Array2::<u16>::zeros((4, 4))).unwrap();
    is_2d(&p);
    let p = d.join("flat.mhd");
    fs::write(&p, "ObjectType = Image\nNDims = 2\nDimSize = 4 4\nElementType = MET_UCHAR\nElementDataFile = flat.raw\n")
        .unwrap();
    fs::write(d.join("flat.raw"), [0u8; 16]).unwrap();
    is_2d(&p);
    let one = d.join("one_slice");
    write_tiff_dir(&one, &ramp_u16((1, 4, 4)), &TiffWriteOptions::default()).unwrap();
    is_2d(&one);
}

#[test]
fn missing_voxel_size_is_an_error_never_a_guess() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let missing = |p: &Path| match names(read_err(p, &header()), p) {
        VolumeIoError::MissingVoxelSize { .. } => {}
        other => panic!("{}: expected MissingVoxelSize, got {other:?}", p.display()),
    };
    // NPY without its sidecar.
    let p = d.join("v.npy");
    write_npy(&p, &ramp_u16((2, 3, 4))).unwrap();
    fs::remove_file(d.join("v.json")).unwrap();
    missing(&p);
    // MHD without ElementSpacing.
    let p = d.join("v.mhd");
    write_mhd(&p, &ramp_u16((2, 3, 4))).unwrap();
    let t: String = fs::read_to_string(&p)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with("ElementSpacing"))
        .map(|l| format!("{l}\n"))
        .collect();
    fs::write(&p, t).unwrap();
    missing(&p);
    // TIFF without calibration, and a TIFF whose ImageJ calibration is not trusted.
    let p = d.join("plain.tif");
    let opts = TiffWriteOptions {
        imagej_calibration: false,
        ..Default::default()
    };
    write_tiff(&p, &ramp_u16((2, 3, 4)), &opts).unwrap();
    missing(&p);
    let p = d.join("calibrated.tif");
    write_tiff(&p, &ramp_u16((2, 3, 4)), &TiffWriteOptions::default()).unwrap();
    missing(&p);
    // PNG slices state no spacing.
    let pd = d.join("png");
    snowpen_volume::write_png_dir(&pd, &ramp_u16((2, 3, 4))).unwrap();
    missing(&pd);
    // A user value must itself be valid.
    let bad = ReadOptions::new(VoxelSizeChoice::User {
        voxel_size_m: [1e-5, 0.0, 1e-5],
    });
    assert!(matches!(read_err(&p, &bad), VolumeIoError::Header { .. }));
}

#[test]
fn numeric_slice_sorting() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Each slice holds its own number; lexical order would put 10 before 2.
    for n in [10u16, 2, 1, 33, 3] {
        write_tiff_crate::<tiff::encoder::colortype::Gray16>(
            &d.join(format!("slice_{n}.tif")),
            2,
            2,
            1,
            &[n; 4],
        );
    }
    let im = read_volume(d, &user()).unwrap();
    let AnyVolume::U16(v) = &im.volume else {
        panic!("u16 expected")
    };
    let order: Vec<u16> = (0..5).map(|k| v.data[[k, 0, 0]]).collect();
    assert_eq!(order, vec![1, 2, 3, 10, 33]);
    let names: Vec<String> = im
        .files
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "slice_1.tif",
            "slice_2.tif",
            "slice_3.tif",
            "slice_10.tif",
            "slice_33.tif"
        ]
    );
    assert!(
        im.notes.iter().any(|n| n.contains("jumps from 3 to 10")),
        "{:?}",
        im.notes
    );
}

#[test]
fn format_detection_and_mismatch() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A PNG named .tif.
    let p = d.join("liar.tif");
    write_png(
        &p,
        2,
        2,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        &[0; 4],
    );
    assert!(matches!(
        names(read_err(&p, &user()), &p),
        VolumeIoError::UnknownFormat { .. }
    ));
    // Unknown extension, known magic: detected by content.
    let p = d.join("volume.dat");
    write_npy(&p, &ramp_u16((2, 2, 2))).unwrap();
    assert_eq!(snowpen_volume::detect_format(&p).unwrap(), Format::Npy);
    // A raw file without header.
    let p = d.join("x.raw");
    fs::write(&p, [0u8; 8]).unwrap();
    match names(read_err(&p, &user()), &p) {
        VolumeIoError::UnknownFormat { detail, .. } => assert!(detail.contains(".mhd")),
        other => panic!("{other:?}"),
    }
    // A directory mixing TIFF and PNG slices.
    let m = d.join("mixed");
    fs::create_dir(&m).unwrap();
    write_png(
        &m.join("a.png"),
        2,
        2,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        &[0; 4],
    );
    write_tiff_crate::<tiff::encoder::colortype::Gray8>(&m.join("b.tif"), 2, 2, 1, &[0; 4]);
    assert!(matches!(
        names(read_err(&m, &user()), &m),
        VolumeIoError::MixedSliceFormats { .. }
    ));
    // An explicit format picks one kind: only one PNG -> 2-D.
    assert!(matches!(
        read_err(&m, &user().with_format(Format::Png)),
        VolumeIoError::NotThreeD { .. }
    ));
}

#[test]
fn sidecar_is_validated() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.npy");
    write_npy(&p, &ramp_u16((2, 3, 4))).unwrap();
    let side = dir.path().join("v.json");
    let good = fs::read_to_string(&side).unwrap();
    // Misspelt field: rejected, not ignored.
    fs::write(&side, good.replace("voxel_size_m", "voxel_size_um")).unwrap();
    assert!(matches!(
        names(read_err(&p, &header()), &side),
        VolumeIoError::Header { .. }
    ));
    // Shape disagreeing with the array.
    fs::write(
        &side,
        good.replace("\"shape_zyx\": [\n    2,", "\"shape_zyx\": [\n    9,"),
    )
    .unwrap();
    match names(read_err(&p, &header()), &side) {
        VolumeIoError::Header { detail, .. } => assert!(detail.contains("shape_zyx"), "{detail}"),
        other => panic!("{other:?}"),
    }
    // Negative voxel size.
    let sc = serde_json::json!({"format": "snowpen-volume-sidecar", "version": 1, "axis_order": "zyx",
        "voxel_size_m": [1e-5, -1e-5, 1e-5]});
    fs::write(&side, sc.to_string()).unwrap();
    assert!(matches!(
        read_err(&p, &header()),
        VolumeIoError::Header { .. }
    ));
    // Minimal valid sidecar: origin defaults to zero.
    let sc = serde_json::json!({"format": "snowpen-volume-sidecar", "version": 1, "axis_order": "zyx",
        "voxel_size_m": [1e-5, 2e-5, 3e-5]});
    fs::write(&side, sc.to_string()).unwrap();
    let im = read_volume(&p, &header()).unwrap();
    assert_eq!(im.volume.voxel_size_m(), [1e-5, 2e-5, 3e-5]);
    assert_eq!(im.volume.origin_m(), [0.0; 3]);
}

#[test]
fn user_voxel_size_overrides_header_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.mhd");
    write_mhd(&p, &ramp_u16((2, 3, 4))).unwrap(); // header says 10 µm
    let im = read_volume(
        &p,
        &ReadOptions::new(VoxelSizeChoice::user_isotropic_m(2e-5)),
    )
    .unwrap();
    assert_eq!(im.volume.voxel_size_m(), [2e-5; 3]);
    assert!(im.header_voxel_size_m.is_some());
    assert!(
        im.notes
            .iter()
            .any(|n| n.contains("ElementSpacing") && n.contains("user-supplied")),
        "{:?}",
        im.notes
    );
}
