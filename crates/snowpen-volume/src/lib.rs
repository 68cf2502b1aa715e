//! Reading and writing snowpen voxel volumes.
//!
//! Formats (see `docs/volume.md` for the details of each):
//! - TIFF: one multi-page file, or a directory of one single-page file per slice (sorted
//!   numerically: `slice_2.tif` before `slice_10.tif`); 8/16-bit unsigned and 32-bit float
//!   grey, little or big endian; ImageJ `ImageDescription` parsed and reported ([`ImageJInfo`]).
//! - PNG slice directories: 8/16-bit grey, and 8-bit palette images whose palette is grey.
//! - raw data with a MetaImage `.mhd` header or an NRRD `.nhdr` header (also attached `.mha`,
//!   `.nrrd`).
//! - NPY (numpy), with the voxel size in a JSON sidecar `name.json` ([`NpySidecar`]).
//! - HDF5 (cargo feature `hdf5`): one 3-D dataset, voxel size from an attribute.
//!
//! **The voxel size is never guessed.** [`ReadOptions::voxel_size`] makes the caller choose
//! between a value they state and the header's; [`ImportedVolume::voxel_size_source`] records
//! which one was used, and [`VolumeIoError::MissingVoxelSize`] is returned when the header has
//! none. ImageJ calibration is reported but only used when the caller explicitly trusts it.
//!
//! Every read allocates the final array once and decodes straight into it, after checking that
//! the size the header declares is justified: uncompressed data (raw, NPY) must be present in
//! the file, and compressed TIFF/PNG data may expand at most [`MAX_EXPANSION`] times the bytes
//! of the files read; any allocation must also fit in the memory available (Linux
//! `MemAvailable`). Refusals happen before anything is allocated. Every writer is atomic: it
//! writes a temporary file in the destination directory and renames it.
#![warn(missing_docs)]

mod atomic;
mod detect;
mod error;
#[cfg(feature = "hdf5")]
mod hdf5_io;
pub mod imagej;
mod npy_io;
mod ops;
mod png_io;
mod raw_io;
mod sample;
mod slices;
mod tiff_io;
mod tiff_write;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
pub use snowpen_core::Volume;
use snowpen_core::{NoProgress, Progress};

pub use detect::detect_format;
pub use error::{Result, VolumeIoError};
pub use imagej::ImageJInfo;
pub use npy_io::{sidecar_path, write_npy, NpySidecar, SIDECAR_FORMAT};
pub use ops::stack_z;
pub use png_io::write_png_dir;
pub use raw_io::{write_mhd, write_nrrd};
pub use sample::{AnyVolume, ByteOrder, Sample, SampleType, MAX_EXPANSION};
pub use slices::{natural_cmp, sorted_slice_files};
pub use tiff_write::{write_tiff, write_tiff_dir, TiffWriteOptions};

#[cfg(feature = "hdf5")]
pub use hdf5_io::write_hdf5;

/// Version of what `import` produces from a given file; bump when the decoded volume changes.
pub const STAGE_VERSION: u32 = 1;

/// A volume file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// TIFF: a multi-page file, or (for a directory) one file per slice.
    Tiff,
    /// PNG slices in a directory (a single PNG file is 2-D and refused).
    Png,
    /// MetaImage: `.mhd` header + raw file, or `.mha` with the data attached.
    Mhd,
    /// NRRD: `.nhdr` header + raw file, or `.nrrd` with the data attached.
    Nrrd,
    /// numpy `.npy` (+ JSON sidecar for the geometry).
    Npy,
    /// HDF5 (needs the `hdf5` cargo feature).
    Hdf5,
}

impl Format {
    /// Human-readable name.
    pub const fn name(self) -> &'static str {
        match self {
            Format::Tiff => "TIFF",
            Format::Png => "PNG",
            Format::Mhd => "MetaImage",
            Format::Nrrd => "NRRD",
            Format::Npy => "NPY",
            Format::Hdf5 => "HDF5",
        }
    }
}

/// Where the voxel size must come from. There is deliberately no default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum VoxelSizeChoice {
    /// The caller states the voxel size `[δx, δy, δz]` [m]. A header stating another value is
    /// reported in the notes.
    User {
        /// Voxel edge lengths `[δx, δy, δz]` [m].
        voxel_size_m: [f64; 3],
    },
    /// Use the voxel size the file's header states (MHD `ElementSpacing`, NRRD spacings, the NPY
    /// sidecar, the HDF5 attribute); fail with [`VolumeIoError::MissingVoxelSize`] if it states
    /// none.
    FromHeader {
        /// Also accept the ImageJ calibration of a TIFF (`spacing=`, `unit=`, X/YResolution),
        /// which ImageJ often writes wrong (the fiberform sample says `unit=inch`). Off unless
        /// the caller has checked it.
        trust_imagej: bool,
    },
}

impl VoxelSizeChoice {
    /// The caller states an isotropic voxel edge [m].
    pub fn user_isotropic_m(voxel_m: f64) -> Self {
        VoxelSizeChoice::User {
            voxel_size_m: [voxel_m; 3],
        }
    }

    /// Take the voxel size from the header (not from ImageJ calibration).
    pub fn from_header() -> Self {
        VoxelSizeChoice::FromHeader {
            trust_imagej: false,
        }
    }
}

/// Options for [`read_volume`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReadOptions {
    /// Where the voxel size comes from (required: the caller must choose).
    pub voxel_size: VoxelSizeChoice,
    /// Format override; `None` detects it from the extension and the magic bytes.
    pub format: Option<Format>,
    /// HDF5 only: path of the dataset inside the file; `None` takes the only 3-D dataset.
    pub hdf5_dataset: Option<String>,
}

impl ReadOptions {
    /// Options with the given voxel-size choice, detected format.
    pub fn new(voxel_size: VoxelSizeChoice) -> Self {
        Self {
            voxel_size,
            format: None,
            hdf5_dataset: None,
        }
    }

    /// Sets a format override.
    pub fn with_format(mut self, format: Format) -> Self {
        self.format = Some(format);
        self
    }
}

/// Where the voxel size of an imported volume came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum VoxelSizeSource {
    /// Stated by the caller.
    User,
    /// Stated by a file's header.
    Header {
        /// The file holding the header.
        file: PathBuf,
        /// The field(s), e.g. `ElementSpacing` or `ImageJ spacing= + XResolution`.
        field: String,
    },
}

/// The result of [`read_volume`]: the data and everything known about where it came from.
#[derive(Debug, Clone)]
pub struct ImportedVolume {
    /// The volume, with the chosen voxel size and origin.
    pub volume: AnyVolume,
    /// Where the voxel size came from.
    pub voxel_size_source: VoxelSizeSource,
    /// The format read.
    pub format: Format,
    /// The data files read, in slice order (one entry for single-file formats).
    pub files: Vec<PathBuf>,
    /// Byte order of the stored samples, where the format has one.
    pub byte_order: Option<ByteOrder>,
    /// ImageJ metadata found in a TIFF (reported, applied only if trusted explicitly).
    pub imagej: Option<ImageJInfo>,
    /// Voxel size `[δx, δy, δz]` [m] stated by the header, if any (whether used or not).
    pub header_voxel_size_m: Option<[f64; 3]>,
    /// Things the user should know ("ImageJ unit=inch reported, not applied", numbering gaps…).
    pub notes: Vec<String>,
}

impl ImportedVolume {
    /// Checks the invariants every volume [`read_volume`] returns must hold: at least one voxel
    /// along each axis, a finite voxel size > 0, a finite origin, finite samples (f32), and at
    /// least one data file that exists.
    pub fn check(&self) -> Result<()> {
        let first = self.files.first().cloned().unwrap_or_default();
        let bad = |detail: String| VolumeIoError::Header {
            path: first.clone(),
            detail,
        };
        let shape = self.volume.shape();
        if shape.contains(&0) {
            return Err(bad(format!("empty volume: shape (z, y, x) = {shape:?}")));
        }
        let v = self.volume.voxel_size_m();
        if v.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
            return Err(bad(format!("voxel size {v:?} m is not finite and > 0")));
        }
        let o = self.volume.origin_m();
        if o.iter().any(|x| !x.is_finite()) {
            return Err(bad(format!("origin {o:?} m is not finite")));
        }
        if let AnyVolume::F32(f) = &self.volume {
            check_finite(&first, f)?;
        }
        if self.files.is_empty() || self.files.iter().any(|f| !f.exists()) {
            return Err(bad(format!("data files {:?} missing", self.files)));
        }
        Ok(())
    }
}

/// Geometry stated by a file header.
#[derive(Debug, Clone)]
pub(crate) struct HeaderGeometry {
    pub voxel_size_m: [f64; 3],
    pub origin_m: Option<[f64; 3]>,
    pub file: PathBuf,
    pub field: String,
}

/// What a format reader returns before the voxel size is resolved.
#[derive(Debug)]
pub(crate) struct RawImport {
    pub volume: AnyVolume,
    pub header: Option<HeaderGeometry>,
    pub imagej: Option<ImageJInfo>,
    pub byte_order: Option<ByteOrder>,
    pub files: Vec<PathBuf>,
    pub notes: Vec<String>,
}

/// Reads a volume from `path` (a file, or a directory of slices).
///
/// The voxel size follows `options.voxel_size`; float volumes are checked for NaN/inf.
pub fn read_volume(path: impl AsRef<Path>, options: &ReadOptions) -> Result<ImportedVolume> {
    read_volume_with_progress(path, options, &NoProgress)
}

/// [`read_volume`] reporting progress (one unit per z slice; HDF5 and NPY report at the end).
pub fn read_volume_with_progress(
    path: impl AsRef<Path>,
    options: &ReadOptions,
    progress: &dyn Progress,
) -> Result<ImportedVolume> {
    let path = path.as_ref();
    if let VoxelSizeChoice::User { voxel_size_m } = options.voxel_size {
        check_voxel_size(path, voxel_size_m, "user-supplied voxel size")?;
    }
    let format = match options.format {
        Some(f) => f,
        None => detect_format(path)?,
    };
    let raw = match format {
        Format::Tiff => {
            if path.is_dir() {
                tiff_io::read_tiff_dir(path, progress)?
            } else {
                tiff_io::read_tiff_file(path, progress)?
            }
        }
        Format::Png => png_io::read_png(path, progress)?,
        Format::Mhd => raw_io::read_mhd(path, progress)?,
        Format::Nrrd => raw_io::read_nrrd(path, progress)?,
        Format::Npy => npy_io::read_npy_volume(path, progress)?,
        Format::Hdf5 => read_hdf5_dispatch(path, options, progress)?,
    };
    if let AnyVolume::F32(v) = &raw.volume {
        check_finite(path, v)?;
    }
    resolve(path, format, raw, options.voxel_size)
}

#[cfg(feature = "hdf5")]
fn read_hdf5_dispatch(
    path: &Path,
    options: &ReadOptions,
    progress: &dyn Progress,
) -> Result<RawImport> {
    hdf5_io::read_hdf5(path, options.hdf5_dataset.as_deref(), progress)
}

#[cfg(not(feature = "hdf5"))]
fn read_hdf5_dispatch(
    path: &Path,
    _options: &ReadOptions,
    _progress: &dyn Progress,
) -> Result<RawImport> {
    Err(VolumeIoError::Unsupported {
        path: path.to_path_buf(),
        detail: "HDF5 support is not compiled in: rebuild with `--features hdf5` (needs the system package libhdf5-dev)".into(),
    })
}

/// Applies the caller's voxel-size choice to a raw import.
fn resolve(
    path: &Path,
    format: Format,
    raw: RawImport,
    choice: VoxelSizeChoice,
) -> Result<ImportedVolume> {
    let RawImport {
        mut volume,
        header,
        imagej,
        byte_order,
        files,
        mut notes,
    } = raw;
    let header_voxel_size_m = header.as_ref().map(|h| h.voxel_size_m);
    let origin = header.as_ref().and_then(|h| h.origin_m).unwrap_or([0.0; 3]);
    let imagej_voxel = imagej.as_ref().and_then(|ij| ij.voxel_size_m());
    let (voxel, source) = match choice {
        VoxelSizeChoice::User { voxel_size_m } => {
            if let Some(h) = &header {
                if !close3(h.voxel_size_m, voxel_size_m) {
                    notes.push(format!(
                        "{} field {} states voxel size {:?} m; the user-supplied {:?} m is used",
                        h.file.display(),
                        h.field,
                        h.voxel_size_m,
                        voxel_size_m
                    ));
                }
            }
            if let (Some(ij), Some(v)) = (&imagej, imagej_voxel) {
                if !close3(v, voxel_size_m) {
                    notes.push(format!(
                        "ImageJ calibration ({}) would give {:?} m; not applied, the user-supplied {:?} m is used",
                        ij.summary(),
                        v,
                        voxel_size_m
                    ));
                }
            }
            (voxel_size_m, VoxelSizeSource::User)
        }
        VoxelSizeChoice::FromHeader { trust_imagej } => match (&header, &imagej) {
            (Some(h), _) => (
                h.voxel_size_m,
                VoxelSizeSource::Header {
                    file: h.file.clone(),
                    field: h.field.clone(),
                },
            ),
            (None, Some(ij)) if trust_imagej => match imagej_voxel {
                Some(v) => {
                    notes.push(format!(
                        "ImageJ calibration ({}) applied because the caller trusts it",
                        ij.summary()
                    ));
                    (
                        v,
                        VoxelSizeSource::Header {
                            file: files.first().cloned().unwrap_or_else(|| path.to_path_buf()),
                            field: "ImageJ ImageDescription spacing=/unit= + XResolution/YResolution".into(),
                        },
                    )
                }
                None => {
                    return Err(VolumeIoError::MissingVoxelSize {
                        path: path.to_path_buf(),
                        detail: format!(
                            "the ImageJ description ({}) has no usable calibration (needs a length unit, spacing= and X/YResolution)",
                            ij.summary()
                        ),
                    })
                }
            },
            (None, Some(ij)) => {
                return Err(VolumeIoError::MissingVoxelSize {
                    path: path.to_path_buf(),
                    detail: format!(
                        "{} files state no voxel size except an ImageJ description ({}), which is not trusted unless asked (trust_imagej)",
                        format.name(),
                        ij.summary()
                    ),
                })
            }
            (None, None) => {
                return Err(VolumeIoError::MissingVoxelSize {
                    path: path.to_path_buf(),
                    detail: missing_hint(format, path),
                })
            }
        },
    };
    check_voxel_size(path, voxel, "voxel size")?;
    if voxel.iter().any(|&v| !(1e-8..=1e-3).contains(&v)) {
        notes.push(format!(
            "voxel size {voxel:?} m is outside 10 nm .. 1 mm: check its unit"
        ));
    }
    if let (Some(ij), VoxelSizeSource::User) = (&imagej, &source) {
        if let Some(unit) = &ij.unit {
            notes.push(format!(
                "ImageJ unit={unit} reported, not applied (voxel size from the user)"
            ));
        }
    }
    volume.set_geometry(voxel, origin);
    Ok(ImportedVolume {
        volume,
        voxel_size_source: source,
        format,
        files,
        byte_order,
        imagej,
        header_voxel_size_m,
        notes,
    })
}

fn missing_hint(format: Format, path: &Path) -> String {
    match format {
        Format::Npy => format!(
            "no sidecar {} with voxel_size_m",
            npy_io::sidecar_path(path).display()
        ),
        Format::Png => "PNG slices state no slice spacing".into(),
        Format::Tiff => "the TIFF has no ImageJ calibration".into(),
        Format::Mhd => "the MHD header has no ElementSpacing/ElementSize".into(),
        Format::Nrrd => "the NRRD header has no spacings/space directions".into(),
        Format::Hdf5 => "the dataset has no voxel_size_m or element_size_um attribute".into(),
    }
}

fn close3(a: [f64; 3], b: [f64; 3]) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() <= 1e-9 * a[i].abs().max(b[i].abs()))
}

fn check_voxel_size(path: &Path, v: [f64; 3], what: &str) -> Result<()> {
    if v.iter().any(|x| !x.is_finite() || *x <= 0.0) {
        return Err(VolumeIoError::Header {
            path: path.to_path_buf(),
            detail: format!("{what} must be finite and > 0, got {v:?} m"),
        });
    }
    Ok(())
}

/// Fails with [`VolumeIoError::NonFinite`] if any voxel is NaN or infinite.
pub fn check_finite(path: &Path, v: &Volume<f32>) -> Result<()> {
    let mut first = None;
    let mut count = 0usize;
    for (idx, &x) in v.data.indexed_iter() {
        if !x.is_finite() {
            if first.is_none() {
                first = Some(([idx.0, idx.1, idx.2], x));
            }
            count += 1;
        }
    }
    match first {
        None => Ok(()),
        Some((index_zyx, value)) => Err(VolumeIoError::NonFinite {
            path: path.to_path_buf(),
            index_zyx,
            value,
            count,
        }),
    }
}

/// Writes `volume` in `format` to `path` (a directory for TIFF/PNG slice stacks when
/// `slice_dir` is true). NPY also writes its sidecar; MHD/NRRD write `path` and a `.raw` next to it.
pub fn write_volume(
    path: impl AsRef<Path>,
    volume: &AnyVolume,
    format: Format,
    slice_dir: bool,
) -> Result<()> {
    let path = path.as_ref();
    macro_rules! dispatch {
        ($f:ident $(, $extra:expr)*) => {
            match volume {
                AnyVolume::U8(v) => $f(path, v $(, $extra)*),
                AnyVolume::U16(v) => $f(path, v $(, $extra)*),
                AnyVolume::F32(v) => $f(path, v $(, $extra)*),
            }
        };
    }
    match (format, slice_dir) {
        (Format::Tiff, false) => dispatch!(write_tiff, &TiffWriteOptions::default()),
        (Format::Tiff, true) => dispatch!(write_tiff_dir, &TiffWriteOptions::default()),
        (Format::Png, true) => dispatch!(write_png_dir),
        (Format::Mhd, false) => dispatch!(write_mhd),
        (Format::Nrrd, false) => dispatch!(write_nrrd),
        (Format::Npy, false) => dispatch!(write_npy),
        #[cfg(feature = "hdf5")]
        (Format::Hdf5, false) => dispatch!(write_hdf5),
        (f, dir) => Err(VolumeIoError::Unsupported {
            path: path.to_path_buf(),
            detail: format!(
                "writing {} {} is not supported{}",
                f.name(),
                if dir {
                    "as a slice directory"
                } else {
                    "as a single file"
                },
                if f == Format::Hdf5 {
                    " (HDF5 needs the `hdf5` feature)"
                } else {
                    ""
                }
            ),
        }),
    }
}
