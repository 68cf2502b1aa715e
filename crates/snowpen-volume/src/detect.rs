//! Format detection from the path (directory contents, extension) and the file's magic bytes.

use std::io::Read;
use std::path::Path;

use crate::error::{io_err, Result, VolumeIoError};
use crate::png_io::PNG_EXTENSIONS;
use crate::slices::has_extension;
use crate::tiff_io::TIFF_EXTENSIONS;
use crate::Format;

fn by_extension(path: &Path) -> Option<Format> {
    let e = path.extension()?.to_string_lossy().to_ascii_lowercase();
    Some(match e.as_str() {
        "tif" | "tiff" => Format::Tiff,
        "png" => Format::Png,
        "mhd" | "mha" => Format::Mhd,
        "nhdr" | "nrrd" => Format::Nrrd,
        "npy" => Format::Npy,
        "h5" | "hdf5" | "hdf" | "he5" => Format::Hdf5,
        _ => return None,
    })
}

fn by_magic(head: &[u8]) -> Option<Format> {
    if head.starts_with(b"II*\0")
        || head.starts_with(b"MM\0*")
        || head.starts_with(b"II+\0")
        || head.starts_with(b"MM\0+")
    {
        Some(Format::Tiff)
    } else if head.starts_with(b"\x89PNG\r\n\x1a\n") {
        Some(Format::Png)
    } else if head.starts_with(b"\x93NUMPY") {
        Some(Format::Npy)
    } else if head.starts_with(b"NRRD000") {
        Some(Format::Nrrd)
    } else if head.starts_with(b"\x89HDF\r\n\x1a\n") {
        Some(Format::Hdf5)
    } else {
        let text = String::from_utf8_lossy(head);
        let t = text.trim_start();
        ["ObjectType", "NDims", "ObjectSubType", "Comment"]
            .iter()
            .any(|k| t.starts_with(k))
            .then_some(Format::Mhd)
    }
}

/// Detects the format of `path`: for a directory, from the extensions of the slice files it
/// holds (TIFF or PNG; mixing both is an error); for a file, from its extension and its magic
/// bytes, which must agree when both are known.
pub fn detect_format(path: &Path) -> Result<Format> {
    if path.is_dir() {
        let mut tiff = 0usize;
        let mut png = 0usize;
        for entry in std::fs::read_dir(path).map_err(io_err(path, "list directory"))? {
            let p = entry.map_err(io_err(path, "list directory"))?.path();
            let hidden = p
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with('.'));
            if hidden || !p.is_file() {
                continue;
            }
            if has_extension(&p, TIFF_EXTENSIONS) {
                tiff += 1;
            } else if has_extension(&p, PNG_EXTENSIONS) {
                png += 1;
            }
        }
        return match (tiff, png) {
            (0, 0) => Err(VolumeIoError::EmptyDirectory {
                path: path.to_path_buf(),
                looked_for: "*.tif, *.tiff, *.png".into(),
            }),
            (_, 0) => Ok(Format::Tiff),
            (0, _) => Ok(Format::Png),
            (t, p) => Err(VolumeIoError::MixedSliceFormats {
                path: path.to_path_buf(),
                detail: format!("{t} TIFF and {p} PNG files"),
            }),
        };
    }
    let mut head = [0u8; 16];
    let n = {
        let mut f = std::fs::File::open(path).map_err(io_err(path, "open"))?;
        let mut n = 0;
        while n < head.len() {
            match f.read(&mut head[n..]).map_err(io_err(path, "read"))? {
                0 => break,
                k => n += k,
            }
        }
        n
    };
    let magic = by_magic(&head[..n]);
    let ext = by_extension(path);
    match (ext, magic) {
        (Some(e), Some(m)) if e == m => Ok(e),
        (Some(e), Some(m)) => Err(VolumeIoError::UnknownFormat {
            path: path.to_path_buf(),
            detail: format!(
                "extension says {} but the content is {}",
                e.name(),
                m.name()
            ),
        }),
        (Some(Format::Mhd), None) => Ok(Format::Mhd),
        (Some(e), None) => Err(VolumeIoError::UnknownFormat {
            path: path.to_path_buf(),
            detail: format!(
                "extension says {} but the first bytes {:02x?} are not {} magic{}",
                e.name(),
                &head[..n],
                e.name(),
                if n < 4 {
                    " (file too short or empty)"
                } else {
                    ""
                }
            ),
        }),
        (None, Some(m)) => Ok(m),
        (None, None) => Err(VolumeIoError::UnknownFormat {
            path: path.to_path_buf(),
            detail: if has_extension(path, &["raw", "bin", "vol"]) {
                "raw data needs a header: write a .mhd or .nhdr next to it and pass that".into()
            } else {
                format!("unrecognised extension and first bytes {:02x?}", &head[..n])
            },
        }),
    }
}
