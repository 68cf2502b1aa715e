//! The TIFF writer: a small classic-TIFF encoder of our own (uncompressed, one strip per page,
//! little or big endian, ImageJ-compatible description and resolution tags), so that both byte
//! orders can be produced; multi-page files and directories of single-page slice files.

use std::io::Write;
use std::path::Path;

use crate::atomic::{write_all, write_dir_atomic, write_file_atomic};
use crate::error::{Result, VolumeIoError};
use crate::imagej::ImageJInfo;
use crate::sample::{ByteOrder, Sample, SampleType};
use crate::Volume;

/// Options of the TIFF writers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiffWriteOptions {
    /// Byte order of the file (default: little endian).
    pub byte_order: ByteOrder,
    /// Write the ImageJ description and X/YResolution tags carrying the voxel size in microns
    /// (default: true), so that ImageJ/Fiji show the right scale.
    pub imagej_calibration: bool,
}

impl Default for TiffWriteOptions {
    fn default() -> Self {
        Self {
            byte_order: ByteOrder::Little,
            imagej_calibration: true,
        }
    }
}

/// A minimal classic-TIFF encoder: uncompressed grey pages, one strip each.
struct TiffEncoder {
    order: ByteOrder,
    /// File offset where the next page starts.
    pos: u64,
    /// Reused per-page output buffer.
    buf: Vec<u8>,
}

/// One IFD entry: tag, type (3 SHORT, 4 LONG, 2 ASCII, 5 RATIONAL), count, inline value or offset.
struct Entry {
    tag: u16,
    typ: u16,
    count: u32,
    value: u32,
}

impl TiffEncoder {
    fn u16b(&self, v: u16) -> [u8; 2] {
        match self.order {
            ByteOrder::Little => v.to_le_bytes(),
            ByteOrder::Big => v.to_be_bytes(),
        }
    }
    fn u32b(&self, v: u32) -> [u8; 4] {
        match self.order {
            ByteOrder::Little => v.to_le_bytes(),
            ByteOrder::Big => v.to_be_bytes(),
        }
    }

    /// Writes one page: [description][X, Y resolution][pixels] then its IFD, which points to the
    /// next page's IFD (or 0 for the last page).
    #[allow(clippy::too_many_arguments)]
    fn page<T: Sample, W: Write>(
        &mut self,
        w: &mut W,
        path: &Path,
        pixels: &[T],
        width: usize,
        height: usize,
        description: Option<&str>,
        resolution: Option<[(u32, u32); 2]>,
        last: bool,
    ) -> Result<()> {
        let bytes_per = T::TYPE.bytes();
        self.buf.clear();
        let start = self.pos;
        let mut desc_off = 0u32;
        let mut desc_len = 0u32;
        if let Some(d) = description {
            desc_off = to_u32(path, start + self.buf.len() as u64)?;
            self.buf.extend_from_slice(d.as_bytes());
            self.buf.push(0);
            desc_len = (d.len() + 1) as u32;
            if self.buf.len() % 2 == 1 {
                self.buf.push(0);
            }
        }
        let mut res_off = 0u32;
        if let Some(xy) = resolution {
            res_off = to_u32(path, start + self.buf.len() as u64)?;
            for (num, den) in xy {
                let (a, b) = (self.u32b(num), self.u32b(den));
                self.buf.extend_from_slice(&a);
                self.buf.extend_from_slice(&b);
            }
        }
        let data_off = to_u32(path, start + self.buf.len() as u64)?;
        let data_len = pixels.len() * bytes_per;
        T::extend_bytes(pixels, self.order, &mut self.buf);
        if self.buf.len() % 2 == 1 {
            self.buf.push(0);
        }
        let ifd_off = start + self.buf.len() as u64;
        let (bits, fmt) = match T::TYPE {
            SampleType::U8 => (8, 1),
            SampleType::U16 => (16, 1),
            SampleType::F32 => (32, 3),
        };
        let mut entries = vec![
            Entry {
                tag: 256,
                typ: 4,
                count: 1,
                value: width as u32,
            },
            Entry {
                tag: 257,
                typ: 4,
                count: 1,
                value: height as u32,
            },
            Entry {
                tag: 258,
                typ: 3,
                count: 1,
                value: bits,
            },
            Entry {
                tag: 259,
                typ: 3,
                count: 1,
                value: 1,
            },
            Entry {
                tag: 262,
                typ: 3,
                count: 1,
                value: 1,
            },
        ];
        if description.is_some() {
            entries.push(Entry {
                tag: 270,
                typ: 2,
                count: desc_len,
                value: desc_off,
            });
        }
        entries.extend([
            Entry {
                tag: 273,
                typ: 4,
                count: 1,
                value: data_off,
            },
            Entry {
                tag: 277,
                typ: 3,
                count: 1,
                value: 1,
            },
            Entry {
                tag: 278,
                typ: 4,
                count: 1,
                value: height as u32,
            },
            Entry {
                tag: 279,
                typ: 4,
                count: 1,
                value: to_u32(path, data_len as u64)?,
            },
        ]);
        if resolution.is_some() {
            entries.push(Entry {
                tag: 282,
                typ: 5,
                count: 1,
                value: res_off,
            });
            entries.push(Entry {
                tag: 283,
                typ: 5,
                count: 1,
                value: res_off + 8,
            });
            entries.push(Entry {
                tag: 296,
                typ: 3,
                count: 1,
                value: 1,
            });
        }
        entries.push(Entry {
            tag: 339,
            typ: 3,
            count: 1,
            value: fmt,
        });
        let ifd_len = 2 + 12 * entries.len() as u64 + 4;
        // The next page (no description, no resolution) starts right after this IFD with its
        // pixels; its IFD follows them.
        let next = if last {
            0
        } else {
            to_u32(
                path,
                ifd_off + ifd_len + (data_len as u64).next_multiple_of(2),
            )?
        };
        let n = self.u16b(entries.len() as u16);
        self.buf.extend_from_slice(&n);
        for e in &entries {
            let (t, ty, c) = (self.u16b(e.tag), self.u16b(e.typ), self.u32b(e.count));
            self.buf.extend_from_slice(&t);
            self.buf.extend_from_slice(&ty);
            self.buf.extend_from_slice(&c);
            // SHORT values sit left-justified in the 4-byte field.
            let v = if e.typ == 3 {
                let mut b = [0u8; 4];
                b[..2].copy_from_slice(&self.u16b(e.value as u16));
                b
            } else {
                self.u32b(e.value)
            };
            self.buf.extend_from_slice(&v);
        }
        let nb = self.u32b(next);
        self.buf.extend_from_slice(&nb);
        to_u32(path, start + self.buf.len() as u64)?;
        write_all(w, &self.buf, path)?;
        self.pos += self.buf.len() as u64;
        Ok(())
    }
}

fn to_u32(path: &Path, v: u64) -> Result<u32> {
    u32::try_from(v).map_err(|_| VolumeIoError::Unsupported {
        path: path.to_path_buf(),
        detail: "the TIFF would exceed 4 GiB (classic TIFF); write NPY or HDF5 instead".into(),
    })
}

/// Offset of the first page's IFD: it follows the 8-byte header and the first page's
/// description, resolution rationals and pixels (the layout of `TiffEncoder::page`).
fn first_ifd_offset(pixels_bytes: usize, desc: Option<&str>, has_res: bool) -> u64 {
    let mut n = 8u64;
    if let Some(d) = desc {
        n += (d.len() as u64 + 1).next_multiple_of(2);
    }
    if has_res {
        n += 16;
    }
    n + (pixels_bytes as u64).next_multiple_of(2)
}

/// ImageJ resolution rational: pixels per micron = 1e6 / (voxel in pm).
fn resolution_rational(voxel_m: f64) -> Option<(u32, u32)> {
    let den = (voxel_m * 1e12).round(); // picometres per pixel
    (den >= 1.0 && den <= u32::MAX as f64).then_some((1_000_000, den as u32))
}

fn write_pages<T: Sample, W: Write>(
    w: &mut W,
    path: &Path,
    data: &ndarray::Array3<T>,
    opts: &TiffWriteOptions,
    description: Option<&str>,
    resolution: Option<[(u32, u32); 2]>,
) -> Result<()> {
    let (nz, ny, nx) = data.dim();
    let std = data.as_standard_layout();
    let flat = std.as_slice().expect("standard layout");
    let page_len = ny * nx;
    let first = first_ifd_offset(
        page_len * T::TYPE.bytes(),
        description,
        resolution.is_some(),
    );
    let mut enc = TiffEncoder {
        order: opts.byte_order,
        pos: 8,
        buf: Vec::new(),
    };
    let mut header = Vec::with_capacity(8);
    match opts.byte_order {
        ByteOrder::Little => header.extend_from_slice(b"II\x2a\x00"),
        ByteOrder::Big => header.extend_from_slice(b"MM\x00\x2a"),
    }
    header.extend_from_slice(&enc.u32b(to_u32(path, first)?));
    write_all(w, &header, path)?;
    for k in 0..nz {
        let page = &flat[k * page_len..(k + 1) * page_len];
        let (d, r) = if k == 0 {
            (description, resolution)
        } else {
            (None, None)
        };
        enc.page(w, path, page, nx, ny, d, r, k + 1 == nz)?;
    }
    Ok(())
}

fn check_nonempty<T>(path: &Path, v: &Volume<T>) -> Result<()> {
    if v.data.is_empty() {
        return Err(VolumeIoError::Geometry(format!(
            "{}: refusing to write an empty volume of shape {:?}",
            path.display(),
            v.shape()
        )));
    }
    Ok(())
}

/// Writes a multi-page TIFF (slice 0 = page 0), atomically. With
/// `opts.imagej_calibration`, the voxel size is stored as ImageJ calibration in microns
/// (`spacing=` for z, X/YResolution for x/y); readers report it but apply it only when trusted.
pub fn write_tiff<T: Sample>(
    path: impl AsRef<Path>,
    volume: &Volume<T>,
    opts: &TiffWriteOptions,
) -> Result<()> {
    let path = path.as_ref();
    check_nonempty(path, volume)?;
    let (desc, res) = calibration(volume, volume.shape()[0], opts);
    write_file_atomic(path, |w| {
        write_pages(w, path, &volume.data, opts, desc.as_deref(), res)
    })
}

/// The ImageJ description and resolution rationals for `volume` (if calibration is on).
fn calibration<T>(
    volume: &Volume<T>,
    images: usize,
    opts: &TiffWriteOptions,
) -> (Option<String>, Option<[(u32, u32); 2]>) {
    if !opts.imagej_calibration {
        return (None, None);
    }
    let [dx, dy, dz] = volume.voxel_size_m;
    let desc = ImageJInfo::description_for_stack(images, dz * 1e6);
    let res = resolution_rational(dx)
        .zip(resolution_rational(dy))
        .map(|(x, y)| [x, y]);
    (Some(desc), res)
}

/// Writes one single-page TIFF per slice into directory `dir` (`slice_0000.tif`, …),
/// atomically (a temporary directory renamed into place).
pub fn write_tiff_dir<T: Sample>(
    dir: impl AsRef<Path>,
    volume: &Volume<T>,
    opts: &TiffWriteOptions,
) -> Result<()> {
    let dir = dir.as_ref();
    check_nonempty(dir, volume)?;
    let nz = volume.shape()[0];
    let width = digits(nz);
    let (desc, res) = calibration(volume, 1, opts);
    write_dir_atomic(dir, |tmp| {
        for k in 0..nz {
            let slice = volume.data.slice(ndarray::s![k..k + 1, .., ..]).to_owned();
            let p = tmp.join(format!("slice_{k:0width$}.tif"));
            let mut bytes = Vec::new();
            write_pages(&mut bytes, &p, &slice, opts, desc.as_deref(), res)?;
            crate::atomic::write_synced(&p, &bytes)?;
        }
        Ok(())
    })
}

/// Number of digits for zero-padded slice numbers (at least 4).
pub(crate) fn digits(n: usize) -> usize {
    n.saturating_sub(1).to_string().len().max(4)
}
