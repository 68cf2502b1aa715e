//! PNG slice directories (8/16-bit grey, and 8-bit palette images with a grey palette).

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use crate::atomic::write_dir_atomic;
use crate::error::{io_err, Result, VolumeIoError};
use crate::sample::{
    alloc_zeroed, as_bytes_mut, check_justified, total_bytes, AnyVolume, Sample, SampleType,
};
use crate::slices::{numbering_notes, sorted_slice_files};
use crate::tiff_write::digits;
use crate::{RawImport, Volume};
use snowpen_core::Progress;

/// Extensions recognised as PNG slices.
pub(crate) const PNG_EXTENSIONS: &[&str] = &["png"];

/// How the samples of one PNG are stored.
#[derive(Debug, Clone, PartialEq)]
enum PngKind {
    Grey8,
    Grey16,
    /// 8-bit palette indices with a grey lookup table (index → grey value) and the number of
    /// palette entries (larger indices are invalid).
    GreyPalette(Box<[u8; 256]>, usize),
}

#[derive(Debug, Clone)]
struct PngInfo {
    width: usize,
    height: usize,
    kind: PngKind,
    has_trns: bool,
    /// Pixel size [m] from a pHYs chunk in metres (x, y), reported only.
    phys_m: Option<(f64, f64)>,
}

fn png_err(path: &Path, e: png::DecodingError) -> VolumeIoError {
    match e {
        png::DecodingError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            VolumeIoError::Truncated {
                path: path.to_path_buf(),
                detail: format!("PNG data ends early ({io})"),
            }
        }
        png::DecodingError::IoError(io) => VolumeIoError::Io {
            path: path.to_path_buf(),
            op: "read PNG",
            source: io,
        },
        other => VolumeIoError::Png {
            path: path.to_path_buf(),
            detail: other.to_string(),
        },
    }
}

fn open(path: &Path) -> Result<png::Reader<BufReader<File>>> {
    let f = File::open(path).map_err(io_err(path, "open"))?;
    let mut dec = png::Decoder::new(BufReader::new(f));
    dec.set_transformations(png::Transformations::IDENTITY);
    dec.read_info().map_err(|e| png_err(path, e))
}

fn classify(path: &Path, reader: &png::Reader<BufReader<File>>) -> Result<PngInfo> {
    let info = reader.info();
    let unsupported = |found: String| VolumeIoError::UnsupportedSampleFormat {
        path: path.to_path_buf(),
        found,
    };
    use png::{BitDepth, ColorType};
    let kind = match (info.color_type, info.bit_depth) {
        (ColorType::Grayscale, BitDepth::Eight) => PngKind::Grey8,
        (ColorType::Grayscale, BitDepth::Sixteen) => PngKind::Grey16,
        (ColorType::Indexed, BitDepth::Eight) => {
            let pal = info.palette.as_deref().ok_or_else(|| VolumeIoError::Png {
                path: path.to_path_buf(),
                detail: "palette image without a PLTE chunk".into(),
            })?;
            let mut lut = Box::new([0u8; 256]);
            for (i, rgb) in pal.chunks_exact(3).enumerate().take(256) {
                if rgb[0] != rgb[1] || rgb[1] != rgb[2] {
                    return Err(unsupported(format!(
                        "palette PNG with a colour entry (index {i} = RGB {rgb:?}); only grey palettes are read"
                    )));
                }
                lut[i] = rgb[0];
            }
            PngKind::GreyPalette(lut, pal.len() / 3)
        }
        (ct, bd) => {
            return Err(unsupported(format!(
                "{ct:?} PNG with {} bit(s) per sample (only 8/16-bit grey and 8-bit grey palettes are read)",
                bd as u8
            )))
        }
    };
    Ok(PngInfo {
        width: info.width as usize,
        height: info.height as usize,
        kind,
        has_trns: info.trns.is_some(),
        phys_m: info.pixel_dims.and_then(|d| {
            (d.unit == png::Unit::Meter && d.xppu > 0 && d.yppu > 0)
                .then(|| (1.0 / d.xppu as f64, 1.0 / d.yppu as f64))
        }),
    })
}

/// Reads a directory of PNG slices in natural order; a single PNG file is refused as 2-D.
pub(crate) fn read_png(path: &Path, progress: &dyn Progress) -> Result<RawImport> {
    if !path.is_dir() {
        let r = open(path)?;
        let i = classify(path, &r)?;
        return Err(VolumeIoError::NotThreeD {
            path: path.to_path_buf(),
            detail: format!(
                "a single PNG of {}×{} pixels; pass the directory of slices",
                i.width, i.height
            ),
        });
    }
    let files = sorted_slice_files(path, PNG_EXTENSIONS)?;
    let mut infos = Vec::with_capacity(files.len());
    for f in &files {
        let r = open(f)?;
        let info = classify(f, &r)?;
        if let Some(first) = infos.first() {
            check_same(first, &info, f, &files[0])?;
        }
        infos.push(info);
    }
    if files.len() == 1 {
        return Err(VolumeIoError::NotThreeD {
            path: path.to_path_buf(),
            detail: format!(
                "the directory holds a single slice ({})",
                files[0].display()
            ),
        });
    }
    let mut notes = numbering_notes(&files);
    if infos
        .iter()
        .any(|i| matches!(i.kind, PngKind::GreyPalette(..)))
    {
        notes.push(
            "palette PNG slices with a grey palette: indices mapped to their grey values".into(),
        );
    }
    if let Some((x, y)) = infos[0].phys_m {
        notes.push(format!(
            "PNG pHYs states {:.4} × {:.4} µm pixels (no slice spacing); not applied",
            x * 1e6,
            y * 1e6
        ));
    }
    if infos.iter().any(|i| i.has_trns) {
        notes.push("PNG transparency (tRNS) ignored".into());
    }
    let shape = [files.len(), infos[0].height, infos[0].width];
    let volume = match infos[0].kind {
        PngKind::Grey16 => AnyVolume::U16(decode_all::<u16>(&files, &infos, shape, progress)?),
        _ => AnyVolume::U8(decode_all::<u8>(&files, &infos, shape, progress)?),
    };
    Ok(RawImport {
        volume,
        header: None,
        imagej: None,
        byte_order: None,
        files,
        notes,
    })
}

fn sample_of(k: &PngKind) -> SampleType {
    match k {
        PngKind::Grey16 => SampleType::U16,
        _ => SampleType::U8,
    }
}

fn check_same(first: &PngInfo, info: &PngInfo, f: &Path, first_path: &Path) -> Result<()> {
    if sample_of(&info.kind) != sample_of(&first.kind) {
        return Err(VolumeIoError::SliceTypeMismatch {
            path: f.to_path_buf(),
            first: first_path.display().to_string(),
            expected: sample_of(&first.kind),
            found: sample_of(&info.kind),
        });
    }
    if (info.width, info.height) != (first.width, first.height) {
        return Err(VolumeIoError::SliceSizeMismatch {
            path: f.to_path_buf(),
            first: first_path.to_path_buf(),
            expected_h: first.height,
            expected_w: first.width,
            found_h: info.height,
            found_w: info.width,
        });
    }
    Ok(())
}

fn decode_all<T: Sample>(
    files: &[PathBuf],
    infos: &[PngInfo],
    shape: [usize; 3],
    progress: &dyn Progress,
) -> Result<Volume<T>> {
    progress.begin("read PNG slices", shape[0] as u64);
    check_justified(
        &files[0],
        shape,
        std::mem::size_of::<T>(),
        total_bytes(files),
    )?;
    let mut data = alloc_zeroed::<T>(&files[0], shape)?;
    let page_len = shape[1] * shape[2];
    let buf = data.as_slice_mut().expect("fresh array is contiguous");
    for ((f, info), page) in files.iter().zip(infos).zip(buf.chunks_mut(page_len)) {
        let mut r = open(f)?;
        let bytes = as_bytes_mut(page);
        if r.output_buffer_size() != bytes.len() {
            return Err(VolumeIoError::Png {
                path: f.clone(),
                detail: format!(
                    "decoder wants {} bytes for a {}×{} slice, expected {}",
                    r.output_buffer_size(),
                    info.height,
                    info.width,
                    bytes.len()
                ),
            });
        }
        r.next_frame(bytes).map_err(|e| png_err(f, e))?;
        match &info.kind {
            PngKind::Grey8 => {}
            PngKind::Grey16 => {
                // PNG stores 16-bit samples big endian; convert in place to native.
                if cfg!(target_endian = "little") {
                    T::swap_bytes_in_place(page);
                }
            }
            PngKind::GreyPalette(lut, entries) => {
                if let Some(bad) = bytes.iter().find(|&&b| b as usize >= *entries) {
                    return Err(VolumeIoError::Png {
                        path: f.clone(),
                        detail: format!("pixel index {bad} beyond the {entries}-entry palette"),
                    });
                }
                for b in bytes.iter_mut() {
                    *b = lut[*b as usize];
                }
            }
        }
        progress.advance(1);
    }
    Ok(Volume {
        data,
        voxel_size_m: [1.0; 3],
        origin_m: [0.0; 3],
    })
}

/// Writes one 8- or 16-bit grey PNG per slice into directory `dir` (`slice_0000.png`, …),
/// atomically. PNG stores no slice spacing: the voxel size is not written (a reader must get it
/// from the user). `f32` volumes are refused.
pub fn write_png_dir<T: Sample>(dir: impl AsRef<Path>, volume: &Volume<T>) -> Result<()> {
    let dir = dir.as_ref();
    let depth = match T::TYPE {
        SampleType::U8 => png::BitDepth::Eight,
        SampleType::U16 => png::BitDepth::Sixteen,
        SampleType::F32 => {
            return Err(VolumeIoError::Unsupported {
                path: dir.to_path_buf(),
                detail: "PNG cannot store 32-bit float samples; write TIFF, NPY or HDF5".into(),
            })
        }
    };
    let [nz, ny, nx] = volume.shape();
    if nz == 0 || ny == 0 || nx == 0 {
        return Err(VolumeIoError::Geometry(format!(
            "{}: refusing to write an empty volume of shape {:?}",
            dir.display(),
            volume.shape()
        )));
    }
    let width = digits(nz);
    write_dir_atomic(dir, |tmp| {
        let mut bytes = Vec::with_capacity(ny * nx * T::TYPE.bytes());
        let mut encoded = Vec::new();
        for k in 0..nz {
            let p = tmp.join(format!("slice_{k:0width$}.png"));
            let png_err = |e: png::EncodingError| VolumeIoError::Png {
                path: p.clone(),
                detail: e.to_string(),
            };
            bytes.clear();
            let slice: Vec<T> = volume
                .data
                .slice(ndarray::s![k, .., ..])
                .iter()
                .copied()
                .collect();
            T::extend_bytes(&slice, crate::ByteOrder::Big, &mut bytes);
            encoded.clear();
            let mut enc = png::Encoder::new(&mut encoded, nx as u32, ny as u32);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(depth);
            enc.set_compression(png::Compression::Fast);
            let mut w = enc.write_header().map_err(png_err)?;
            w.write_image_data(&bytes).map_err(png_err)?;
            w.finish().map_err(png_err)?;
            crate::atomic::write_synced(&p, &encoded)?;
        }
        Ok(())
    })
}
