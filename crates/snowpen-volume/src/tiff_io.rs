//! TIFF stacks: multi-page files and directories of single-page slice files.
//!
//! Reading uses the `tiff` crate's chunk decoder, writing every strip or tile straight into
//! the final array (one allocation). The writer is [`crate::tiff_write`].

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use tiff::decoder::ifd::Value;
use tiff::decoder::{ChunkType, Decoder, DecodingBuffer, Limits};
use tiff::tags::Tag;
use tiff::TiffError;

use crate::error::{io_err, Result, VolumeIoError};
use crate::imagej::ImageJInfo;
use crate::sample::{
    alloc_zeroed, check_justified, total_bytes, AnyVolume, ByteOrder, Sample, SampleType,
};
use crate::slices::{numbering_notes, sorted_slice_files};
use crate::{RawImport, Volume};
use snowpen_core::Progress;

/// Extensions recognised as TIFF slices.
pub(crate) const TIFF_EXTENSIONS: &[&str] = &["tif", "tiff"];

/// What one TIFF page holds.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PageInfo {
    width: usize,
    height: usize,
    sample: SampleType,
}

/// Per-page metadata worth reporting.
#[derive(Debug, Default)]
struct PageMeta {
    imagej: Option<ImageJInfo>,
    white_is_zero: bool,
    compression: u16,
}

type Dec = Decoder<BufReader<File>>;

fn tiff_err(path: &Path, page: usize, e: TiffError) -> VolumeIoError {
    match e {
        TiffError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            VolumeIoError::Truncated {
                path: path.to_path_buf(),
                detail: format!("page {page}: file ends inside a directory or strip ({io})"),
            }
        }
        TiffError::IoError(io) => VolumeIoError::Io {
            path: path.to_path_buf(),
            op: "read TIFF",
            source: io,
        },
        other => VolumeIoError::Tiff {
            path: path.to_path_buf(),
            detail: format!("page {page}: {other}"),
        },
    }
}

/// Reads the first two bytes: "II" little endian, "MM" big endian.
fn tiff_byte_order(path: &Path) -> Result<ByteOrder> {
    let mut f = File::open(path).map_err(io_err(path, "open"))?;
    let mut magic = [0u8; 4];
    f.read_exact(&mut magic)
        .map_err(|_| VolumeIoError::Truncated {
            path: path.to_path_buf(),
            detail: "shorter than a TIFF header (4 bytes)".into(),
        })?;
    match &magic {
        [b'I', b'I', 42 | 43, 0] => Ok(ByteOrder::Little),
        [b'M', b'M', 0, 42 | 43] => Ok(ByteOrder::Big),
        _ => Err(VolumeIoError::Tiff {
            path: path.to_path_buf(),
            detail: format!("not a TIFF file (first bytes {magic:02x?})"),
        }),
    }
}

fn open_decoder(path: &Path) -> Result<Dec> {
    let f = File::open(path).map_err(io_err(path, "open"))?;
    let dec =
        Decoder::new(BufReader::with_capacity(1 << 16, f)).map_err(|e| tiff_err(path, 0, e))?;
    // Default limits guard against corrupt IFD counts (a value list larger than the limit is
    // an error, not a huge allocation); strips/tiles may be large (we decode chunk by chunk).
    let mut limits = Limits::default();
    limits.ifd_value_size = 64 << 20;
    limits.intermediate_buffer_size = 1 << 30;
    limits.decoding_buffer_size = 1 << 30;
    Ok(dec.with_limits(limits))
}

fn tag_u64(dec: &mut Dec, path: &Path, page: usize, tag: Tag) -> Result<Option<u64>> {
    dec.find_tag_unsigned::<u64>(tag)
        .map_err(|e| tiff_err(path, page, e))
}

/// Classifies the current page and checks that its strips lie inside the file.
fn page_info(
    dec: &mut Dec,
    path: &Path,
    page: usize,
    file_len: u64,
    read_meta: bool,
) -> Result<(PageInfo, PageMeta)> {
    let (w, h) = dec.dimensions().map_err(|e| tiff_err(path, page, e))?;
    let photometric = tag_u64(dec, path, page, Tag::PhotometricInterpretation)?.unwrap_or(1);
    let spp = tag_u64(dec, path, page, Tag::SamplesPerPixel)?.unwrap_or(1);
    let bits: Vec<u64> = dec
        .find_tag_unsigned_vec::<u64>(Tag::BitsPerSample)
        .map_err(|e| tiff_err(path, page, e))?
        .unwrap_or_else(|| vec![1]);
    let format: u64 = dec
        .find_tag_unsigned_vec::<u64>(Tag::SampleFormat)
        .map_err(|e| tiff_err(path, page, e))?
        .and_then(|v| v.first().copied())
        .unwrap_or(1);
    let compression = tag_u64(dec, path, page, Tag::Compression)?.unwrap_or(1) as u16;
    let unsupported = |found: String| VolumeIoError::UnsupportedSampleFormat {
        path: path.to_path_buf(),
        found: format!("page {page}: {found}"),
    };
    let b = bits.first().copied().unwrap_or(1);
    let kind = match format {
        1 => "unsigned integer",
        2 => "signed integer",
        3 => "float",
        _ => "undefined sample format",
    };
    if spp != 1 || !(photometric == 0 || photometric == 1) {
        let what = match photometric {
            2 => "RGB colour",
            3 => "palette (colour-mapped)",
            5 => "CMYK",
            6 => "YCbCr",
            _ if spp > 1 => "multi-channel",
            _ => "non-grey photometric interpretation",
        };
        return Err(unsupported(format!(
            "{what} image, {spp} sample(s) per pixel of {b}-bit {kind} (PhotometricInterpretation={photometric})"
        )));
    }
    let sample = match (b, format) {
        (8, 1) => SampleType::U8,
        (16, 1) => SampleType::U16,
        (32, 3) => SampleType::F32,
        _ => return Err(unsupported(format!("{b}-bit {kind} grey"))),
    };
    // Truncation check: every strip/tile must lie inside the file.
    let (off_tag, cnt_tag, what) = match dec.get_chunk_type() {
        ChunkType::Strip => (Tag::StripOffsets, Tag::StripByteCounts, "strip"),
        ChunkType::Tile => (Tag::TileOffsets, Tag::TileByteCounts, "tile"),
    };
    let offsets = dec
        .get_tag_u64_vec(off_tag)
        .map_err(|e| tiff_err(path, page, e))?;
    let counts = dec
        .get_tag_u64_vec(cnt_tag)
        .map_err(|e| tiff_err(path, page, e))?;
    for (i, (&o, &c)) in offsets.iter().zip(&counts).enumerate() {
        if o.saturating_add(c) > file_len {
            return Err(VolumeIoError::Truncated {
                path: path.to_path_buf(),
                detail: format!(
                    "page {page}: {what} {i} occupies bytes {o}..{} but the file has {file_len} bytes",
                    o.saturating_add(c)
                ),
            });
        }
    }
    let mut meta = PageMeta {
        white_is_zero: photometric == 0,
        compression,
        ..Default::default()
    };
    if read_meta {
        if let Ok(Some(Value::Ascii(desc))) = dec.find_tag(Tag::ImageDescription) {
            meta.imagej = ImageJInfo::parse(&desc);
        }
        if let Some(ij) = meta.imagej.as_mut() {
            ij.pixel_width = rational_inverse(dec, Tag::XResolution);
            ij.pixel_height = rational_inverse(dec, Tag::YResolution);
        }
    }
    Ok((
        PageInfo {
            width: w as usize,
            height: h as usize,
            sample,
        },
        meta,
    ))
}

/// 1 / (rational tag value): the pixel size in the resolution unit.
fn rational_inverse(dec: &mut Dec, tag: Tag) -> Option<f64> {
    let (n, d) = match dec.find_tag(tag).ok()?? {
        Value::Rational(n, d) => (n as f64, d as f64),
        Value::RationalBig(n, d) => (n as f64, d as f64),
        _ => return None,
    };
    (n > 0.0 && d > 0.0).then(|| d / n)
}

/// A sample type the TIFF chunk decoder can write into.
trait TiffSample: Sample {
    fn decoding_buffer(values: &mut [Self]) -> DecodingBuffer<'_>;
}
impl TiffSample for u8 {
    fn decoding_buffer(values: &mut [Self]) -> DecodingBuffer<'_> {
        DecodingBuffer::U8(values)
    }
}
impl TiffSample for u16 {
    fn decoding_buffer(values: &mut [Self]) -> DecodingBuffer<'_> {
        DecodingBuffer::U16(values)
    }
}
impl TiffSample for f32 {
    fn decoding_buffer(values: &mut [Self]) -> DecodingBuffer<'_> {
        DecodingBuffer::F32(values)
    }
}

/// Decodes the current page into `out` (length width × height), chunk by chunk.
fn decode_page<T: TiffSample>(
    dec: &mut Dec,
    path: &Path,
    page: usize,
    out: &mut [T],
    width: usize,
) -> Result<()> {
    let (cw, ch) = dec.chunk_dimensions();
    let (cw, ch) = (cw as usize, ch as usize);
    let err = |e| tiff_err(path, page, e);
    match dec.get_chunk_type() {
        ChunkType::Strip => {
            let n = dec.strip_count().map_err(err)?;
            for s in 0..n {
                let off = s as usize * ch * width;
                if off >= out.len() {
                    return Err(VolumeIoError::Tiff {
                        path: path.to_path_buf(),
                        detail: format!("page {page}: strip {s} starts beyond the image height"),
                    });
                }
                dec.read_chunk_to_buffer(T::decoding_buffer(&mut out[off..]), s, width)
                    .map_err(err)?;
            }
        }
        ChunkType::Tile => {
            let n = dec.tile_count().map_err(err)?;
            let across = width.div_ceil(cw.max(1));
            for t in 0..n {
                let (tx, ty) = (t as usize % across, t as usize / across);
                let off = ty * ch * width + tx * cw;
                if off >= out.len() {
                    return Err(VolumeIoError::Tiff {
                        path: path.to_path_buf(),
                        detail: format!("page {page}: tile {t} lies outside the image"),
                    });
                }
                dec.read_chunk_to_buffer(T::decoding_buffer(&mut out[off..]), t, width)
                    .map_err(err)?;
            }
        }
    }
    Ok(())
}

fn file_len(path: &Path) -> Result<u64> {
    Ok(std::fs::metadata(path).map_err(io_err(path, "stat"))?.len())
}

/// Checks that page `info` matches the reference page (`first`, at IFD `first_ifd`).
fn check_page(path: &Path, first: &PageInfo, first_ifd: usize, info: &PageInfo) -> Result<()> {
    if info.sample != first.sample {
        return Err(VolumeIoError::SliceTypeMismatch {
            path: path.to_path_buf(),
            first: format!("page {first_ifd}"),
            expected: first.sample,
            found: info.sample,
        });
    }
    if (info.width, info.height) != (first.width, first.height) {
        return Err(VolumeIoError::SliceSizeMismatch {
            path: path.to_path_buf(),
            first: PathBuf::from(format!("{} page {first_ifd}", path.display())),
            expected_h: first.height,
            expected_w: first.width,
            found_h: info.height,
            found_w: info.width,
        });
    }
    Ok(())
}

/// Reads a multi-page TIFF file as a z stack (first full-resolution page = slice 0).
pub(crate) fn read_tiff_file(path: &Path, progress: &dyn Progress) -> Result<RawImport> {
    let order = tiff_byte_order(path)?;
    let len = file_len(path)?;
    // Pass 1: classify every page (directories only, no pixel data). Reduced-resolution
    // pages (NewSubfileType bit 0: thumbnails, pyramid levels) are skipped.
    let mut dec = open_decoder(path)?;
    let mut used = Vec::new();
    let mut reference: Option<(PageInfo, PageMeta, usize)> = None;
    let mut notes = Vec::new();
    let mut compression_seen = 1u16;
    loop {
        let ifd = used.len();
        if ifd > 0 {
            dec.next_image().map_err(|e| tiff_err(path, ifd, e))?;
        }
        let reduced = tag_u64(&mut dec, path, ifd, Tag::NewSubfileType)?.unwrap_or(0) & 1 == 1;
        used.push(!reduced);
        if !reduced {
            let (info, m) = page_info(&mut dec, path, ifd, len, reference.is_none())?;
            compression_seen = compression_seen.max(m.compression);
            match &reference {
                None => reference = Some((info, m, ifd)),
                Some((first, _, first_ifd)) => check_page(path, first, *first_ifd, &info)?,
            }
        }
        if !dec.more_images() {
            break;
        }
    }
    let skipped = used.iter().filter(|u| !**u).count();
    if skipped > 0 {
        notes.push(format!(
            "{skipped} reduced-resolution page(s) (thumbnails, NewSubfileType=1) skipped"
        ));
    }
    let (first, meta, _) = reference.ok_or_else(|| VolumeIoError::Tiff {
        path: path.to_path_buf(),
        detail: "every page is a reduced-resolution page".into(),
    })?;
    let pages = used.len() - skipped;
    if pages == 1 {
        return Err(VolumeIoError::NotThreeD {
            path: path.to_path_buf(),
            detail: format!(
                "single-page TIFF of {}×{} pixels{}",
                first.width,
                first.height,
                match &meta.imagej {
                    Some(ij) if ij.images.unwrap_or(1) > 1 => format!(
                        " (ImageJ says images={}: a >4 GiB ImageJ 'raw' stack? not supported)",
                        ij.images.unwrap_or(1)
                    ),
                    _ => String::new(),
                }
            ),
        });
    }
    if let Some(ij) = &meta.imagej {
        let stated = ij.slices.or(ij.images);
        if let Some(n) = stated {
            if n != pages {
                notes.push(format!(
                    "ImageJ description says {} but the file has {pages} pages; pages are used",
                    ij.summary()
                ));
            }
        }
        if ij.frames.unwrap_or(1) > 1 || ij.channels.unwrap_or(1) > 1 {
            notes.push(format!(
                "ImageJ hyperstack (frames={:?}, channels={:?}): pages are read as z slices in file order",
                ij.frames, ij.channels
            ));
        }
    }
    if meta.white_is_zero {
        notes.push(
            "PhotometricInterpretation=WhiteIsZero: values were inverted by the decoder".into(),
        );
    }
    if compression_seen != 1 {
        notes.push(format!("compressed TIFF (Compression={compression_seen})"));
    }
    let shape = [pages, first.height, first.width];
    // Pass 2: decode straight into the final buffer.
    let mut dec = open_decoder(path)?;
    let volume = match first.sample {
        SampleType::U8 => {
            AnyVolume::U8(decode_pages::<u8>(&mut dec, path, shape, &used, progress)?)
        }
        SampleType::U16 => {
            AnyVolume::U16(decode_pages::<u16>(&mut dec, path, shape, &used, progress)?)
        }
        SampleType::F32 => {
            AnyVolume::F32(decode_pages::<f32>(&mut dec, path, shape, &used, progress)?)
        }
    };
    Ok(RawImport {
        volume,
        header: None,
        imagej: meta.imagej,
        byte_order: Some(order),
        files: vec![path.to_path_buf()],
        notes,
    })
}

fn placeholder<T>(data: ndarray::Array3<T>) -> Volume<T> {
    Volume {
        data,
        voxel_size_m: [1.0; 3],
        origin_m: [0.0; 3],
    }
}

fn decode_pages<T: TiffSample>(
    dec: &mut Dec,
    path: &Path,
    shape: [usize; 3],
    used: &[bool],
    progress: &dyn Progress,
) -> Result<Volume<T>> {
    progress.begin("read TIFF pages", shape[0] as u64);
    let input = total_bytes(&[path.to_path_buf()]);
    check_justified(path, shape, std::mem::size_of::<T>(), input)?;
    let mut data = alloc_zeroed::<T>(path, shape)?;
    let page_len = shape[1] * shape[2];
    let buf = data.as_slice_mut().expect("fresh array is contiguous");
    let mut slices = buf.chunks_mut(page_len);
    for (ifd, &u) in used.iter().enumerate() {
        if ifd > 0 {
            dec.next_image().map_err(|e| tiff_err(path, ifd, e))?;
        }
        if !u {
            continue;
        }
        let page = slices.next().expect("one slice per used page");
        decode_page(dec, path, ifd, page, shape[2])?;
        progress.advance(1);
    }
    Ok(placeholder(data))
}

/// Reads a directory of single-page TIFF slices, in natural order of their names.
pub(crate) fn read_tiff_dir(dir: &Path, progress: &dyn Progress) -> Result<RawImport> {
    let files = sorted_slice_files(dir, TIFF_EXTENSIONS)?;
    let mut first: Option<(PageInfo, PageMeta)> = None;
    let mut orders = Vec::with_capacity(files.len());
    for f in &files {
        let len = file_len(f)?;
        orders.push(tiff_byte_order(f)?);
        let mut dec = open_decoder(f)?;
        let (info, meta) = page_info(&mut dec, f, 0, len, true)?;
        if dec.more_images() {
            return Err(VolumeIoError::Tiff {
                path: f.clone(),
                detail:
                    "slice file has more than one page; a slice directory needs single-page files"
                        .into(),
            });
        }
        match &first {
            None => first = Some((info, meta)),
            Some((fi, _)) => {
                if info.sample != fi.sample {
                    return Err(VolumeIoError::SliceTypeMismatch {
                        path: f.clone(),
                        first: files[0].display().to_string(),
                        expected: fi.sample,
                        found: info.sample,
                    });
                }
                if (info.width, info.height) != (fi.width, fi.height) {
                    return Err(VolumeIoError::SliceSizeMismatch {
                        path: f.clone(),
                        first: files[0].clone(),
                        expected_h: fi.height,
                        expected_w: fi.width,
                        found_h: info.height,
                        found_w: info.width,
                    });
                }
            }
        }
    }
    let (info, meta) = first.expect("at least one file");
    if files.len() == 1 {
        return Err(VolumeIoError::NotThreeD {
            path: dir.to_path_buf(),
            detail: format!(
                "the directory holds a single slice ({})",
                files[0].display()
            ),
        });
    }
    let mut notes = numbering_notes(&files);
    if orders.iter().any(|o| *o != orders[0]) {
        notes.push(
            "slice files mix little- and big-endian byte orders (each decoded correctly)".into(),
        );
    }
    let shape = [files.len(), info.height, info.width];
    let volume = match info.sample {
        SampleType::U8 => AnyVolume::U8(decode_files::<u8>(&files, shape, progress)?),
        SampleType::U16 => AnyVolume::U16(decode_files::<u16>(&files, shape, progress)?),
        SampleType::F32 => AnyVolume::F32(decode_files::<f32>(&files, shape, progress)?),
    };
    Ok(RawImport {
        volume,
        header: None,
        imagej: meta.imagej,
        byte_order: Some(orders[0]),
        files,
        notes,
    })
}

fn decode_files<T: TiffSample>(
    files: &[PathBuf],
    shape: [usize; 3],
    progress: &dyn Progress,
) -> Result<Volume<T>> {
    progress.begin("read TIFF slices", shape[0] as u64);
    check_justified(
        &files[0],
        shape,
        std::mem::size_of::<T>(),
        total_bytes(files),
    )?;
    let mut data = alloc_zeroed::<T>(&files[0], shape)?;
    let page_len = shape[1] * shape[2];
    let buf = data.as_slice_mut().expect("fresh array is contiguous");
    for (f, page) in files.iter().zip(buf.chunks_mut(page_len)) {
        let mut dec = open_decoder(f)?;
        decode_page(&mut dec, f, 0, page, shape[2])?;
        progress.advance(1);
    }
    Ok(placeholder(data))
}
