//! NPY volumes (numpy's format, via `ndarray-npy`) with a JSON sidecar for the geometry.
//!
//! `name.npy` holds the 3-D array `(z, y, x)` in C order; `name.json` (the sidecar, schema
//! [`NpySidecar`]) holds the voxel size and origin. NPY itself stores no geometry.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use ndarray::Array3;
use ndarray_npy::{ReadNpyError, ReadNpyExt, ReadableElement, WritableElement, WriteNpyExt};
use serde::{Deserialize, Serialize};

use crate::atomic::write_file_atomic;
use crate::error::{io_err, Result, VolumeIoError};
use crate::sample::{AnyVolume, ByteOrder, Sample, SampleType};
use crate::{HeaderGeometry, RawImport, Volume};
use snowpen_core::Progress;

/// Value of [`NpySidecar::format`].
pub const SIDECAR_FORMAT: &str = "snowpen-volume-sidecar";

/// The JSON sidecar of an NPY volume (`name.json` next to `name.npy`).
///
/// ```json
/// { "format": "snowpen-volume-sidecar", "version": 1, "axis_order": "zyx",
///   "voxel_size_m": [1e-5, 1e-5, 1e-5], "origin_m": [0.0, 0.0, 0.0],
///   "shape_zyx": [64, 64, 64], "sample_type": "u16" }
/// ```
/// Unknown fields are rejected (a misspelt `voxel_size_um` must not pass silently).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NpySidecar {
    /// Always [`SIDECAR_FORMAT`].
    pub format: String,
    /// Schema version (1).
    pub version: u32,
    /// Axis order of the array: always `"zyx"` (x fastest).
    pub axis_order: String,
    /// Voxel size `[δx, δy, δz]` [m].
    pub voxel_size_m: [f64; 3],
    /// Corner of voxel (0, 0, 0) `[x, y, z]` [m]; absent means zero.
    #[serde(default)]
    pub origin_m: [f64; 3],
    /// Shape `(z, y, x)` of the array, checked against the NPY if present.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shape_zyx: Option<[usize; 3]>,
    /// Sample type of the array (`u8`, `u16`, `f32`), checked if present.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_type: Option<SampleType>,
}

/// The sidecar path of an NPY file: same stem, `.json`.
pub fn sidecar_path(npy: &Path) -> PathBuf {
    npy.with_extension("json")
}

/// The parsed NPY header fields we need.
#[derive(Debug)]
struct NpyHeader {
    /// Offset of the data in the file [bytes].
    data_offset: u64,
    descr: String,
    fortran_order: bool,
    shape: Vec<usize>,
}

/// Reads the NPY magic and header dictionary (numpy format versions 1–3).
fn read_npy_header(path: &Path) -> Result<NpyHeader> {
    let bad = |d: String| VolumeIoError::Header {
        path: path.to_path_buf(),
        detail: d,
    };
    let mut f = File::open(path).map_err(io_err(path, "open"))?;
    let mut pre = [0u8; 10];
    f.read_exact(&mut pre)
        .map_err(|_| VolumeIoError::Truncated {
            path: path.to_path_buf(),
            detail: "shorter than an NPY preamble".into(),
        })?;
    if &pre[..6] != b"\x93NUMPY" {
        return Err(bad("not an NPY file (magic \\x93NUMPY missing)".into()));
    }
    let (len, pre_len) = match pre[6] {
        1 => (u16::from_le_bytes([pre[8], pre[9]]) as usize, 10),
        2 | 3 => {
            let mut more = [0u8; 2];
            f.read_exact(&mut more)
                .map_err(io_err(path, "read NPY header"))?;
            (
                u32::from_le_bytes([pre[8], pre[9], more[0], more[1]]) as usize,
                12,
            )
        }
        v => return Err(bad(format!("unsupported NPY format version {v}"))),
    };
    let mut h = vec![0u8; len.min(1 << 20)];
    f.read_exact(&mut h)
        .map_err(io_err(path, "read NPY header"))?;
    let h = String::from_utf8_lossy(&h).into_owned();
    let descr = dict_value(&h, "descr")
        .map(|v| v.trim_matches(|c| c == '\'' || c == '"').to_string())
        .ok_or_else(|| bad(format!("no 'descr' in header {h:?}")))?;
    let fortran_order = dict_value(&h, "fortran_order")
        .map(|v| v == "True")
        .ok_or_else(|| bad(format!("no 'fortran_order' in header {h:?}")))?;
    let shape_txt =
        dict_value(&h, "shape").ok_or_else(|| bad(format!("no 'shape' in header {h:?}")))?;
    let shape = shape_txt
        .trim_matches(|c| c == '(' || c == ')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.trim_end_matches('L').parse::<usize>())
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|_| bad(format!("cannot parse shape {shape_txt:?}")))?;
    Ok(NpyHeader {
        data_offset: (pre_len + len) as u64,
        descr,
        fortran_order,
        shape,
    })
}

/// The literal value of `key` in a Python dict literal (string, bool, or tuple).
fn dict_value<'a>(h: &'a str, key: &str) -> Option<&'a str> {
    let k1 = format!("'{key}'");
    let k2 = format!("\"{key}\"");
    let at = h
        .find(&k1)
        .map(|i| i + k1.len())
        .or_else(|| h.find(&k2).map(|i| i + k2.len()))?;
    let rest = h[at..].trim_start().strip_prefix(':')?.trim_start();
    let end = if rest.starts_with('(') {
        rest.find(')')? + 1
    } else if let Some(stripped) = rest.strip_prefix('\'') {
        stripped.find('\'')? + 2
    } else {
        rest.find([',', '}']).unwrap_or(rest.len())
    };
    Some(rest[..end].trim())
}

fn npy_err(path: &Path, e: ReadNpyError) -> VolumeIoError {
    match e {
        ReadNpyError::Io(io) => io_err(path, "read NPY")(io),
        ReadNpyError::MissingData => VolumeIoError::Truncated {
            path: path.to_path_buf(),
            detail: "the NPY data is shorter than its header's shape implies".into(),
        },
        ReadNpyError::ExtraBytes(n) => VolumeIoError::Header {
            path: path.to_path_buf(),
            detail: format!("{n} bytes after the data the header describes"),
        },
        other => VolumeIoError::Header {
            path: path.to_path_buf(),
            detail: other.to_string(),
        },
    }
}

fn read_typed<T: ReadableElement + Sample>(path: &Path) -> Result<Volume<T>> {
    let f = File::open(path).map_err(io_err(path, "open"))?;
    let data = Array3::<T>::read_npy(BufReader::with_capacity(1 << 20, f))
        .map_err(|e| npy_err(path, e))?;
    Ok(Volume {
        data,
        voxel_size_m: [1.0; 3],
        origin_m: [0.0; 3],
    })
}

/// Reads an NPY volume and its sidecar (if present).
pub(crate) fn read_npy_volume(path: &Path, progress: &dyn Progress) -> Result<RawImport> {
    let h = read_npy_header(path)?;
    let unsupported = |found: String| VolumeIoError::UnsupportedSampleFormat {
        path: path.to_path_buf(),
        found,
    };
    let (sample, order) = match h.descr.as_str() {
        "|u1" | "u1" | "<u1" | ">u1" | "|b1" => (SampleType::U8, None),
        "<u2" => (SampleType::U16, Some(ByteOrder::Little)),
        ">u2" => (SampleType::U16, Some(ByteOrder::Big)),
        "<f4" => (SampleType::F32, Some(ByteOrder::Little)),
        ">f4" => (SampleType::F32, Some(ByteOrder::Big)),
        d => return Err(unsupported(format!("NPY dtype {d:?}"))),
    };
    if h.descr == "|b1" {
        return Err(unsupported("NPY dtype bool ('|b1'); save as uint8".into()));
    }
    match h.shape.len() {
        3 => {}
        2 => {
            return Err(VolumeIoError::NotThreeD {
                path: path.to_path_buf(),
                detail: format!("NPY array of shape {:?}", h.shape),
            })
        }
        n => {
            return Err(VolumeIoError::Header {
                path: path.to_path_buf(),
                detail: format!(
                    "NPY array has {n} dimensions (shape {:?}); a 3-D (z, y, x) array is required",
                    h.shape
                ),
            })
        }
    }
    // Check the data size against the file before anything is allocated (corrupt shapes).
    let file_len = std::fs::metadata(path).map_err(io_err(path, "stat"))?.len();
    let expected = h
        .shape
        .iter()
        .try_fold(sample.bytes() as u64, |a, &b| a.checked_mul(b as u64));
    let found = file_len.saturating_sub(h.data_offset);
    match expected {
        Some(e) if e == found => {}
        Some(e) if e > found => {
            return Err(VolumeIoError::Truncated {
                path: path.to_path_buf(),
                detail: format!(
                    "shape {:?} needs {e} data bytes, the file has {found}",
                    h.shape
                ),
            })
        }
        _ => {
            return Err(VolumeIoError::Header {
                path: path.to_path_buf(),
                detail: format!(
                    "shape {:?} of {} does not match the {found} data bytes in the file",
                    h.shape, h.descr
                ),
            })
        }
    }
    if h.fortran_order {
        return Err(VolumeIoError::Unsupported {
            path: path.to_path_buf(),
            detail: "Fortran-order NPY would need a second full buffer to reorder; save it with numpy.ascontiguousarray".into(),
        });
    }
    progress.begin("read NPY", h.shape[0] as u64);
    let volume = match sample {
        SampleType::U8 => AnyVolume::U8(read_typed::<u8>(path)?),
        SampleType::U16 => AnyVolume::U16(read_typed::<u16>(path)?),
        SampleType::F32 => AnyVolume::F32(read_typed::<f32>(path)?),
    };
    progress.advance(h.shape[0] as u64);
    let side = sidecar_path(path);
    let mut files = vec![path.to_path_buf()];
    let header = if side.exists() {
        let sc = read_sidecar(&side)?;
        let shape = volume.shape();
        if let Some(s) = sc.shape_zyx {
            if s != shape {
                return Err(VolumeIoError::Header {
                    path: side,
                    detail: format!("shape_zyx {s:?} does not match the NPY array's {shape:?}"),
                });
            }
        }
        if let Some(t) = sc.sample_type {
            if t != sample {
                return Err(VolumeIoError::Header {
                    path: side,
                    detail: format!(
                        "sample_type {t:?} does not match the NPY dtype {:?}",
                        h.descr
                    ),
                });
            }
        }
        files.push(side.clone());
        Some(HeaderGeometry {
            voxel_size_m: sc.voxel_size_m,
            origin_m: Some(sc.origin_m),
            file: side,
            field: "voxel_size_m".into(),
        })
    } else {
        None
    };
    Ok(RawImport {
        volume,
        header,
        imagej: None,
        byte_order: order,
        files,
        notes: Vec::new(),
    })
}

/// Reads and validates a sidecar file.
pub(crate) fn read_sidecar(path: &Path) -> Result<NpySidecar> {
    let text = std::fs::read_to_string(path).map_err(io_err(path, "read sidecar"))?;
    let sc: NpySidecar = serde_json::from_str(&text).map_err(|e| VolumeIoError::Header {
        path: path.to_path_buf(),
        detail: format!("invalid sidecar JSON: {e}"),
    })?;
    let bad = |d: String| VolumeIoError::Header {
        path: path.to_path_buf(),
        detail: d,
    };
    if sc.format != SIDECAR_FORMAT {
        return Err(bad(format!(
            "format {:?}, expected {SIDECAR_FORMAT:?}",
            sc.format
        )));
    }
    if sc.version != 1 {
        return Err(bad(format!(
            "version {}, this reader knows version 1",
            sc.version
        )));
    }
    if sc.axis_order != "zyx" {
        return Err(bad(format!(
            "axis_order {:?}, only \"zyx\" is supported",
            sc.axis_order
        )));
    }
    if sc.voxel_size_m.iter().any(|v| !v.is_finite() || *v <= 0.0) {
        return Err(bad(format!(
            "voxel_size_m {:?} must be finite and > 0",
            sc.voxel_size_m
        )));
    }
    if sc.origin_m.iter().any(|v| !v.is_finite()) {
        return Err(bad(format!("origin_m {:?} must be finite", sc.origin_m)));
    }
    Ok(sc)
}

/// Writes `volume` as `path` (NPY, little endian, C order) and its sidecar `path` with
/// `.json`, both atomically (array first, then sidecar).
pub fn write_npy<T: Sample + WritableElement>(
    path: impl AsRef<Path>,
    volume: &Volume<T>,
) -> Result<()> {
    let path = path.as_ref();
    // ndarray-npy writes Fortran order for transposed arrays; we always write C order.
    let data = volume.data.as_standard_layout();
    write_file_atomic(path, |w| {
        data.write_npy(w).map_err(|e| VolumeIoError::Header {
            path: path.to_path_buf(),
            detail: format!("cannot write NPY: {e}"),
        })
    })?;
    let sc = NpySidecar {
        format: SIDECAR_FORMAT.into(),
        version: 1,
        axis_order: "zyx".into(),
        voxel_size_m: volume.voxel_size_m,
        origin_m: volume.origin_m,
        shape_zyx: Some(volume.shape()),
        sample_type: Some(T::TYPE),
    };
    let side = sidecar_path(path);
    let text = serde_json::to_string_pretty(&sc).expect("sidecar serialises");
    write_file_atomic(&side, |w| {
        crate::atomic::write_all(w, text.as_bytes(), &side)
    })
}
