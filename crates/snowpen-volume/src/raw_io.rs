//! Raw voxel data described by a text header: MetaImage (`.mhd`/`.mha`) and NRRD
//! (`.nhdr`/`.nrrd`).
//!
//! Both headers give the sizes (x fastest), element type, byte order, spacing and the offset of
//! the data in its file. Spacing units: MetaImage has no unit field and is read in millimetres
//! (the ITK convention, noted in [`crate::ImportedVolume::notes`]); NRRD uses its
//! `space units`/`units` field when present and millimetres otherwise (also noted). Both
//! headers place the origin at the *centre* of the first voxel; [`crate::Volume::origin_m`] is
//! its corner, so half a voxel is subtracted.

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use crate::atomic::{write_all, write_file_atomic};
use crate::error::{io_err, Result, VolumeIoError};
use crate::sample::{alloc_zeroed, as_bytes_mut, AnyVolume, ByteOrder, Sample, SampleType};
use crate::{HeaderGeometry, RawImport, Volume};
use snowpen_core::Progress;

/// Where the data starts in its file.
#[derive(Debug, Clone, Copy, PartialEq)]
enum DataOffset {
    /// Skip `lines` text lines, then `bytes` bytes.
    Skip { lines: usize, bytes: u64 },
    /// The data is the last bytes of the file (MHD `HeaderSize = -1`, NRRD `byte skip: -1`).
    FromEnd,
}

/// A parsed description of raw data.
#[derive(Debug, Clone)]
struct RawSpec {
    data_file: PathBuf,
    offset: DataOffset,
    dims_xyz: [usize; 3],
    sample: SampleType,
    order: ByteOrder,
}

fn header_err(path: &Path, detail: impl Into<String>) -> VolumeIoError {
    VolumeIoError::Header {
        path: path.to_path_buf(),
        detail: detail.into(),
    }
}

/// The dimension-count and sizes fields of a MetaImage or NRRD header, with the names and
/// wording used in that format's error messages.
struct HeaderFields<'a> {
    count_key: &'static str,
    count: Option<&'a str>,
    sizes_key: &'static str,
    sizes: Option<&'a str>,
    format_name: &'static str,
    separator: &'static str,
    noun: &'static str,
}

/// Parses the dimension count and sizes (x fastest) and requires a 3-D volume: a 2-D image (or
/// one slice thick) is [`VolumeIoError::NotThreeD`], any other count a header error.
fn three_d_sizes(path: &Path, f: HeaderFields) -> Result<[usize; 3]> {
    let (ck, sk, sep) = (f.count_key, f.sizes_key, f.separator);
    let n: usize = f
        .count
        .ok_or_else(|| header_err(path, format!("missing {ck}")))?
        .parse()
        .map_err(|_| header_err(path, format!("{ck} is not an integer")))?;
    let sizes: Vec<usize> = parse_numbers(
        path,
        sk,
        f.sizes
            .ok_or_else(|| header_err(path, format!("missing {sk}")))?,
    )?;
    if sizes.len() != n {
        return Err(header_err(
            path,
            format!("{ck}{sep}{n} but {sk} has {} values", sizes.len()),
        ));
    }
    if n == 2 || (n == 3 && sizes[2] == 1) {
        return Err(VolumeIoError::NotThreeD {
            path: path.to_path_buf(),
            detail: format!("{} with {sk}{sep}{sizes:?}", f.format_name),
        });
    }
    if n != 3 {
        return Err(header_err(
            path,
            format!("{ck}{sep}{n}: only 3-D {} are supported", f.noun),
        ));
    }
    Ok([sizes[0], sizes[1], sizes[2]])
}

fn parse_numbers<T: std::str::FromStr>(path: &Path, key: &str, v: &str) -> Result<Vec<T>> {
    v.split(|c: char| c.is_whitespace() || c == ',')
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<T>()
                .map_err(|_| header_err(path, format!("{key}: cannot parse {s:?} as a number")))
        })
        .collect()
}

fn three<T: Copy>(path: &Path, key: &str, v: Vec<T>) -> Result<[T; 3]> {
    match v.len() {
        3 => Ok([v[0], v[1], v[2]]),
        n => Err(header_err(
            path,
            format!("{key}: expected 3 values, found {n}"),
        )),
    }
}

/// `v` if all three values are finite, else an error naming `key`.
fn finite3(path: &Path, key: &str, v: [f64; 3]) -> Result<[f64; 3]> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(v)
    } else {
        Err(header_err(
            path,
            format!("{key}: values must be finite, found {v:?}"),
        ))
    }
}

/// Reads raw samples into the final array (one allocation), checking the data size first.
fn read_raw(header: &Path, spec: &RawSpec, progress: &dyn Progress) -> Result<AnyVolume> {
    let path = &spec.data_file;
    let len = std::fs::metadata(path)
        .map_err(|e| {
            header_err(
                header,
                format!("data file {} named by the header: {e}", path.display()),
            )
        })?
        .len();
    let [nx, ny, nz] = spec.dims_xyz;
    let bps = spec.sample.bytes();
    let expected = (nx as u64)
        .checked_mul(ny as u64)
        .and_then(|n| n.checked_mul(nz as u64))
        .and_then(|n| n.checked_mul(bps as u64))
        .ok_or_else(|| header_err(header, "sizes overflow"))?;
    let mut file = File::open(path).map_err(io_err(path, "open data file"))?;
    let offset = match spec.offset {
        DataOffset::FromEnd => len.saturating_sub(expected),
        DataOffset::Skip { lines, bytes } => {
            let mut pos = 0u64;
            if lines > 0 {
                let mut r = BufReader::new(&mut file);
                let mut line = Vec::new();
                for _ in 0..lines {
                    line.clear();
                    let n = r
                        .read_until(b'\n', &mut line)
                        .map_err(io_err(path, "skip lines"))?;
                    if n == 0 {
                        return Err(VolumeIoError::Truncated {
                            path: path.clone(),
                            detail: format!("ends before the {lines} line(s) to skip"),
                        });
                    }
                    pos += n as u64;
                }
            }
            pos + bytes
        }
    };
    let found = len.saturating_sub(offset);
    if found != expected {
        return Err(VolumeIoError::RawSizeMismatch {
            header: header.to_path_buf(),
            data: path.clone(),
            dims_xyz: spec.dims_xyz,
            bytes_per_sample: bps,
            offset,
            expected_bytes: expected,
            found_bytes: found,
        });
    }
    file.seek(SeekFrom::Start(offset))
        .map_err(io_err(path, "seek"))?;
    let shape = [nz, ny, nx];
    Ok(match spec.sample {
        SampleType::U8 => AnyVolume::U8(read_into::<u8>(
            &mut file, path, shape, spec.order, progress,
        )?),
        SampleType::U16 => AnyVolume::U16(read_into::<u16>(
            &mut file, path, shape, spec.order, progress,
        )?),
        SampleType::F32 => AnyVolume::F32(read_into::<f32>(
            &mut file, path, shape, spec.order, progress,
        )?),
    })
}

fn read_into<T: Sample>(
    file: &mut File,
    path: &Path,
    shape: [usize; 3],
    order: ByteOrder,
    progress: &dyn Progress,
) -> Result<Volume<T>> {
    let mut data = alloc_zeroed::<T>(path, shape)?;
    let buf = data.as_slice_mut().expect("fresh array is contiguous");
    progress.begin("read raw slices", shape[0] as u64);
    // Slice by slice straight into the final buffer (progress per slice, no extra copy).
    for slice in buf.chunks_mut((shape[1] * shape[2]).max(1)) {
        file.read_exact(as_bytes_mut(slice))
            .map_err(io_err(path, "read data"))?;
        if order != ByteOrder::native() {
            T::swap_bytes_in_place(slice);
        }
        progress.advance(1);
    }
    Ok(Volume {
        data,
        voxel_size_m: [1.0; 3],
        origin_m: [0.0; 3],
    })
}

/// Reads the header text of an attached-data file up to `limit` bytes (the data follows).
fn read_header_lines(path: &Path) -> Result<(Vec<(usize, String)>, u64)> {
    let f = File::open(path).map_err(io_err(path, "open"))?;
    let mut r = BufReader::new(f);
    let mut lines = Vec::new();
    let mut pos = 0u64;
    let mut buf = Vec::new();
    loop {
        buf.clear();
        let n = r
            .by_ref()
            .take(1 << 16)
            .read_until(b'\n', &mut buf)
            .map_err(io_err(path, "read header"))?;
        if n == 0 {
            break;
        }
        pos += n as u64;
        let text = String::from_utf8_lossy(&buf)
            .trim_end_matches(['\n', '\r'])
            .to_string();
        let stop = text.is_empty() || text.trim_start().starts_with("ElementDataFile");
        lines.push((lines.len() + 1, text));
        if stop || lines.len() > 10_000 {
            break;
        }
    }
    Ok((lines, pos))
}

fn resolve_data_file(header: &Path, name: &str) -> PathBuf {
    let p = Path::new(name);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        header.parent().unwrap_or(Path::new(".")).join(p)
    }
}

fn to_geometry(spacing_m: [f64; 3], centre_origin_m: Option<[f64; 3]>) -> Option<[f64; 3]> {
    centre_origin_m.map(|o| [0, 1, 2].map(|i| o[i] - 0.5 * spacing_m[i]))
}

// ------------------------------------------------------------------------------------------
// MetaImage
// ------------------------------------------------------------------------------------------

/// Reads a MetaImage header (`.mhd` with a separate data file, or `.mha` with `LOCAL` data).
pub(crate) fn read_mhd(path: &Path, progress: &dyn Progress) -> Result<RawImport> {
    let (lines, header_end) = read_header_lines(path)?;
    let mut fields: Vec<(String, String, usize)> = Vec::new();
    for (no, line) in &lines {
        let t = line.trim();
        if t.is_empty() {
            continue;
        }
        let Some((k, v)) = t.split_once('=') else {
            return Err(header_err(
                path,
                format!("line {no}: expected `Key = Value`, found {t:?}"),
            ));
        };
        fields.push((k.trim().to_ascii_lowercase(), v.trim().to_string(), *no));
    }
    let get = |k: &str| fields.iter().find(|f| f.0 == k).map(|f| f.1.as_str());
    let mut notes = Vec::new();
    if let Some(t) = get("objecttype") {
        if !t.eq_ignore_ascii_case("image") {
            return Err(header_err(
                path,
                format!("ObjectType = {t}: only Image is supported"),
            ));
        }
    }
    let dims_xyz = three_d_sizes(
        path,
        HeaderFields {
            count_key: "NDims",
            count: get("ndims"),
            sizes_key: "DimSize",
            sizes: get("dimsize"),
            format_name: "MetaImage",
            separator: " = ",
            noun: "images",
        },
    )?;
    if let Some(c) = get("elementnumberofchannels") {
        if c.trim() != "1" {
            return Err(VolumeIoError::UnsupportedSampleFormat {
                path: path.to_path_buf(),
                found: format!("ElementNumberOfChannels = {c}"),
            });
        }
    }
    if let Some(c) = get("compresseddata") {
        if c.eq_ignore_ascii_case("true") {
            return Err(VolumeIoError::Unsupported {
                path: path.to_path_buf(),
                detail: "CompressedData = True: compressed MetaImage is not supported (write it uncompressed)".into(),
            });
        }
    }
    let et = get("elementtype").ok_or_else(|| header_err(path, "missing ElementType"))?;
    let sample = match et.to_ascii_uppercase().as_str() {
        "MET_UCHAR" => SampleType::U8,
        "MET_USHORT" => SampleType::U16,
        "MET_FLOAT" => SampleType::F32,
        other => {
            return Err(VolumeIoError::UnsupportedSampleFormat {
                path: path.to_path_buf(),
                found: format!("ElementType = {other}"),
            })
        }
    };
    let msb = get("binarydatabyteordermsb")
        .or_else(|| get("elementbyteordermsb"))
        .map(|v| v.eq_ignore_ascii_case("true"))
        .unwrap_or(false);
    let order = if msb {
        ByteOrder::Big
    } else {
        ByteOrder::Little
    };
    let header_size: i64 = match get("headersize") {
        Some(v) => v
            .parse()
            .map_err(|_| header_err(path, format!("HeaderSize = {v} is not an integer")))?,
        None => 0,
    };
    let edf = get("elementdatafile").ok_or_else(|| header_err(path, "missing ElementDataFile"))?;
    let (data_file, base) = if edf.eq_ignore_ascii_case("LOCAL") {
        (path.to_path_buf(), header_end)
    } else if edf.eq_ignore_ascii_case("LIST") || edf.contains('%') {
        return Err(VolumeIoError::Unsupported {
            path: path.to_path_buf(),
            detail: format!("ElementDataFile = {edf}: multi-file MetaImage is not supported"),
        });
    } else {
        (resolve_data_file(path, edf), 0)
    };
    let offset = match header_size {
        -1 => DataOffset::FromEnd,
        n if n >= 0 => DataOffset::Skip {
            lines: 0,
            bytes: base + n as u64,
        },
        n => return Err(header_err(path, format!("HeaderSize = {n} is negative"))),
    };
    for key in ["transformmatrix", "rotation", "orientation"] {
        if let Some(v) = get(key) {
            let m: Vec<f64> = parse_numbers(path, key, v)?;
            let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
            if m.len() != 9 || m.iter().zip(identity).any(|(a, b)| (a - b).abs() > 1e-9) {
                notes.push(format!(
                    "{key} = {v} is not the identity; orientation ignored"
                ));
            }
        }
    }
    let spacing = match get("elementspacing")
        .map(|v| ("ElementSpacing", v))
        .or_else(|| get("elementsize").map(|v| ("ElementSize", v)))
    {
        Some((key, v)) => {
            let s: [f64; 3] = three(path, key, parse_numbers(path, key, v)?)?;
            if s.iter().any(|x| !x.is_finite() || *x <= 0.0) {
                return Err(header_err(
                    path,
                    format!("{key} = {v}: spacings must be > 0"),
                ));
            }
            notes.push(format!("MetaImage {key} read in millimetres (the ITK convention; the format has no unit field)"));
            Some((key, s.map(|x| x * 1e-3)))
        }
        None => None,
    };
    let origin_mm = match get("offset")
        .or_else(|| get("position"))
        .or_else(|| get("origin"))
    {
        Some(v) => Some(finite3(
            path,
            "Offset",
            three(path, "Offset", parse_numbers::<f64>(path, "Offset", v)?)?,
        )?),
        None => None,
    };
    let spec = RawSpec {
        data_file,
        offset,
        dims_xyz,
        sample,
        order,
    };
    let volume = read_raw(path, &spec, progress)?;
    let header = spacing.map(|(key, s)| HeaderGeometry {
        voxel_size_m: s,
        origin_m: to_geometry(s, origin_mm.map(|o| o.map(|x| x * 1e-3))),
        file: path.to_path_buf(),
        field: key.to_string(),
    });
    Ok(RawImport {
        volume,
        header,
        imagej: None,
        byte_order: Some(order),
        files: vec![spec.data_file],
        notes,
    })
}

// ------------------------------------------------------------------------------------------
// NRRD
// ------------------------------------------------------------------------------------------

fn nrrd_type(path: &Path, t: &str) -> Result<SampleType> {
    let t = t.trim().to_ascii_lowercase();
    Ok(match t.as_str() {
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => SampleType::U8,
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => {
            SampleType::U16
        }
        "float" => SampleType::F32,
        other => {
            return Err(VolumeIoError::UnsupportedSampleFormat {
                path: path.to_path_buf(),
                found: format!("NRRD type: {other}"),
            })
        }
    })
}

fn unit_m(u: &str) -> Option<f64> {
    Some(
        match u.trim().trim_matches('"').to_ascii_lowercase().as_str() {
            "m" | "meter" | "metre" | "meters" => 1.0,
            "mm" | "millimeter" | "millimetre" => 1e-3,
            "um" | "µm" | "micron" | "microns" | "micrometer" => 1e-6,
            "nm" => 1e-9,
            "cm" => 1e-2,
            _ => return None,
        },
    )
}

/// Parses `(a,b,c) (d,e,f) …` vectors of an NRRD field.
fn nrrd_vectors(path: &Path, key: &str, v: &str) -> Result<Vec<[f64; 3]>> {
    let mut out = Vec::new();
    for part in v.split(')') {
        let part = part.trim();
        if part.is_empty() {
            continue;
        }
        let inner = part.trim_start_matches('(');
        out.push(three(path, key, parse_numbers(path, key, inner)?)?);
    }
    Ok(out)
}

/// Reads an NRRD header (`.nhdr` with a detached data file, or `.nrrd` with attached data).
pub(crate) fn read_nrrd(path: &Path, progress: &dyn Progress) -> Result<RawImport> {
    let (lines, header_end) = read_header_lines(path)?;
    let magic = lines.first().map(|l| l.1.as_str()).unwrap_or("");
    if !magic.starts_with("NRRD000") {
        return Err(header_err(
            path,
            format!("first line {magic:?} is not an NRRD magic (NRRD000x)"),
        ));
    }
    let mut fields: Vec<(String, String)> = Vec::new();
    let mut ended_by_blank = false;
    for (no, line) in lines.iter().skip(1) {
        if line.is_empty() {
            ended_by_blank = true;
            break;
        }
        if line.starts_with('#') || line.contains(":=") {
            continue;
        }
        let Some((k, v)) = line.split_once(": ") else {
            return Err(header_err(
                path,
                format!("line {no}: expected `field: value`, found {line:?}"),
            ));
        };
        fields.push((k.trim().to_ascii_lowercase(), v.trim().to_string()));
    }
    let get = |k: &str| fields.iter().find(|f| f.0 == k).map(|f| f.1.as_str());
    let mut notes = Vec::new();
    let sizes = three_d_sizes(
        path,
        HeaderFields {
            count_key: "dimension",
            count: get("dimension"),
            sizes_key: "sizes",
            sizes: get("sizes"),
            format_name: "NRRD",
            separator: ": ",
            noun: "volumes",
        },
    )?;
    let sample = nrrd_type(
        path,
        get("type").ok_or_else(|| header_err(path, "missing type"))?,
    )?;
    let encoding = get("encoding").ok_or_else(|| header_err(path, "missing encoding"))?;
    if !encoding.eq_ignore_ascii_case("raw") {
        return Err(VolumeIoError::Unsupported {
            path: path.to_path_buf(),
            detail: format!("encoding: {encoding}: only raw NRRD data is supported"),
        });
    }
    let order = match get("endian") {
        Some(e) if e.eq_ignore_ascii_case("big") => ByteOrder::Big,
        Some(e) if e.eq_ignore_ascii_case("little") => ByteOrder::Little,
        Some(e) => {
            return Err(header_err(
                path,
                format!("endian: {e}: expected little or big"),
            ))
        }
        None if sample == SampleType::U8 => ByteOrder::Little,
        None => {
            return Err(header_err(
                path,
                "missing endian (required for multi-byte types)",
            ))
        }
    };
    let data_name = get("data file").or_else(|| get("datafile"));
    let (data_file, base) = match data_name {
        Some(n) if n.starts_with("LIST") || n.contains('%') => {
            return Err(VolumeIoError::Unsupported {
                path: path.to_path_buf(),
                detail: format!("data file: {n}: multi-file NRRD is not supported"),
            })
        }
        Some(n) => (resolve_data_file(path, n), 0),
        None if ended_by_blank => (path.to_path_buf(), header_end),
        None => {
            return Err(header_err(
                path,
                "no `data file:` field and no attached data after a blank line",
            ))
        }
    };
    let line_skip: usize = match get("line skip").or_else(|| get("lineskip")) {
        Some(v) => v
            .parse()
            .map_err(|_| header_err(path, format!("line skip: {v} is not an integer")))?,
        None => 0,
    };
    let byte_skip: i64 = match get("byte skip").or_else(|| get("byteskip")) {
        Some(v) => v
            .parse()
            .map_err(|_| header_err(path, format!("byte skip: {v} is not an integer")))?,
        None => 0,
    };
    let offset = match byte_skip {
        -1 => DataOffset::FromEnd,
        n if n >= 0 => {
            if base > 0 && line_skip > 0 {
                return Err(VolumeIoError::Unsupported {
                    path: path.to_path_buf(),
                    detail: "line skip with attached data is not supported".into(),
                });
            }
            DataOffset::Skip {
                lines: line_skip,
                bytes: base + n as u64,
            }
        }
        n => return Err(header_err(path, format!("byte skip: {n} is invalid"))),
    };
    // Spacing: `space directions` (with `space units`) or `spacings` (with `units`).
    let (spacing_raw, unit_field, key) = if let Some(v) = get("space directions") {
        let vecs = nrrd_vectors(path, "space directions", v)?;
        if vecs.len() != 3 {
            return Err(header_err(
                path,
                format!("space directions: expected 3 vectors, found {}", vecs.len()),
            ));
        }
        let norms = [0, 1, 2].map(|i| vecs[i].iter().map(|x| x * x).sum::<f64>().sqrt());
        let diagonal =
            (0..3).all(|i| (0..3).all(|j| i == j || vecs[i][j].abs() <= 1e-12 * norms[i]));
        if !diagonal {
            notes.push("NRRD space directions are not axis-aligned; their lengths are used, the rotation ignored".into());
        }
        (Some(norms), get("space units"), "space directions")
    } else if let Some(v) = get("spacings") {
        (
            Some(three(
                path,
                "spacings",
                parse_numbers::<f64>(path, "spacings", v)?,
            )?),
            get("units"),
            "spacings",
        )
    } else {
        (None, None, "")
    };
    let spacing = match spacing_raw {
        Some(s) => {
            if s.iter().any(|x| !x.is_finite() || *x <= 0.0) {
                return Err(header_err(
                    path,
                    format!("{key}: spacings must be finite and > 0, got {s:?}"),
                ));
            }
            let scale = match unit_field {
                Some(u) => {
                    let units: Vec<&str> = u.split_whitespace().collect();
                    let m: Vec<Option<f64>> = units.iter().map(|u| unit_m(u)).collect();
                    match m.as_slice() {
                        [Some(a), Some(b), Some(c)] => [*a, *b, *c],
                        _ => {
                            return Err(header_err(
                                path,
                                format!("units {u:?}: expected three length units (m, mm, um, nm)"),
                            ))
                        }
                    }
                }
                None => {
                    notes.push(format!("NRRD {key} have no units field; read in millimetres (the NRRD/Slicer convention)"));
                    [1e-3; 3]
                }
            };
            Some([s[0] * scale[0], s[1] * scale[1], s[2] * scale[2]])
        }
        None => None,
    };
    let origin = match get("space origin") {
        Some(v) => {
            let o = nrrd_vectors(path, "space origin", v)?;
            let scale = spacing
                .zip(spacing_raw)
                .map(|(m, r)| m[0] / r[0])
                .unwrap_or(1e-3);
            match o.first() {
                Some(o) => Some(finite3(path, "space origin", o.map(|x| x * scale))?),
                None => None,
            }
        }
        None => None,
    };
    let spec = RawSpec {
        data_file,
        offset,
        dims_xyz: sizes,
        sample,
        order,
    };
    let volume = read_raw(path, &spec, progress)?;
    let header = spacing.map(|s| HeaderGeometry {
        voxel_size_m: s,
        origin_m: to_geometry(s, origin),
        file: path.to_path_buf(),
        field: key.to_string(),
    });
    Ok(RawImport {
        volume,
        header,
        imagej: None,
        byte_order: Some(order),
        files: vec![spec.data_file],
        notes,
    })
}

// ------------------------------------------------------------------------------------------
// Writers
// ------------------------------------------------------------------------------------------

/// Writes the samples of `volume` as raw little-endian bytes to `path`, atomically.
fn write_raw_file<T: Sample>(path: &Path, volume: &Volume<T>) -> Result<()> {
    write_file_atomic(path, |w| {
        let [_, ny, nx] = volume.shape();
        let mut bytes = Vec::with_capacity(ny * nx * T::TYPE.bytes());
        for k in 0..volume.shape()[0] {
            bytes.clear();
            let slice: Vec<T> = volume
                .data
                .slice(ndarray::s![k, .., ..])
                .iter()
                .copied()
                .collect();
            T::extend_bytes(&slice, ByteOrder::Little, &mut bytes);
            write_all(w, &bytes, path)?;
        }
        Ok(())
    })
}

fn raw_sibling(header: &Path) -> Result<(PathBuf, String)> {
    let raw = header.with_extension("raw");
    let name = raw
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| header_err(header, "header path has no file name"))?;
    Ok((raw, name))
}

/// Writes `path` (a `.mhd` header) and the little-endian raw data next to it (same stem,
/// `.raw`), atomically each (data first, so a header never points at incomplete data).
/// Spacing and origin are written in millimetres (MetaImage convention), the origin as the
/// centre of the first voxel.
pub fn write_mhd<T: Sample>(path: impl AsRef<Path>, volume: &Volume<T>) -> Result<()> {
    let path = path.as_ref();
    let (raw, raw_name) = raw_sibling(path)?;
    let [nz, ny, nx] = volume.shape();
    let et = match T::TYPE {
        SampleType::U8 => "MET_UCHAR",
        SampleType::U16 => "MET_USHORT",
        SampleType::F32 => "MET_FLOAT",
    };
    let s = volume.voxel_size_m.map(|x| x * 1e3);
    let o = [0, 1, 2].map(|i| (volume.origin_m[i] + 0.5 * volume.voxel_size_m[i]) * 1e3);
    let text = format!(
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\nCompressedData = False\n\
         TransformMatrix = 1 0 0 0 1 0 0 0 1\nOffset = {} {} {}\nCenterOfRotation = 0 0 0\n\
         ElementSpacing = {} {} {}\nDimSize = {nx} {ny} {nz}\nElementType = {et}\nElementDataFile = {raw_name}\n",
        o[0], o[1], o[2], s[0], s[1], s[2]
    );
    write_raw_file(&raw, volume)?;
    write_file_atomic(path, |w| write_all(w, text.as_bytes(), path))
}

/// Writes `path` (a detached `.nhdr` NRRD header) and the little-endian raw data next to it
/// (same stem, `.raw`), atomically each. Spacing is written as `space directions` with
/// `space units` in millimetres, the origin as the centre of the first voxel.
pub fn write_nrrd<T: Sample>(path: impl AsRef<Path>, volume: &Volume<T>) -> Result<()> {
    let path = path.as_ref();
    let (raw, raw_name) = raw_sibling(path)?;
    let [nz, ny, nx] = volume.shape();
    let ty = match T::TYPE {
        SampleType::U8 => "uint8",
        SampleType::U16 => "uint16",
        SampleType::F32 => "float",
    };
    let s = volume.voxel_size_m.map(|x| x * 1e3);
    let o = [0, 1, 2].map(|i| (volume.origin_m[i] + 0.5 * volume.voxel_size_m[i]) * 1e3);
    let text = format!(
        "NRRD0004\n# written by snowpen-volume\ntype: {ty}\ndimension: 3\nspace dimension: 3\nsizes: {nx} {ny} {nz}\n\
         space directions: ({},0,0) (0,{},0) (0,0,{})\nspace units: \"mm\" \"mm\" \"mm\"\nspace origin: ({},{},{})\n\
         endian: little\nencoding: raw\ndata file: {raw_name}\n",
        s[0], s[1], s[2], o[0], o[1], o[2]
    );
    write_raw_file(&raw, volume)?;
    write_file_atomic(path, |w| write_all(w, text.as_bytes(), path))
}
