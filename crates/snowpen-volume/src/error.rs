//! The error type of every reader and writer in this crate.

use std::path::PathBuf;

use crate::SampleType;

/// What went wrong while reading or writing a volume. Every variant names the file concerned.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VolumeIoError {
    /// The operating system refused an operation on a file (missing file, permissions, disk full…).
    #[error("{path}: {op}: {source}")]
    Io {
        /// File or directory concerned.
        path: PathBuf,
        /// What was being done ("open", "read", "write", "rename"…).
        op: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file ends before the data its header announces.
    #[error("{path}: truncated file: {detail}")]
    Truncated {
        /// File concerned.
        path: PathBuf,
        /// What was expected and where the file ends.
        detail: String,
    },
    /// A TIFF file is malformed in a way other than truncation.
    #[error("{path}: invalid TIFF: {detail}")]
    Tiff {
        /// File concerned.
        path: PathBuf,
        /// Decoder message, with the page number.
        detail: String,
    },
    /// A PNG file is malformed.
    #[error("{path}: invalid PNG: {detail}")]
    Png {
        /// File concerned.
        path: PathBuf,
        /// Decoder message.
        detail: String,
    },
    /// The file stores samples this crate does not read (RGB, 12-bit, 64-bit, signed…).
    #[error("{path}: unsupported sample format: {found} (supported: 8-bit unsigned, 16-bit unsigned, 32-bit float, single channel)")]
    UnsupportedSampleFormat {
        /// File concerned.
        path: PathBuf,
        /// What the file holds, in words.
        found: String,
    },
    /// A slice of a directory stack has another width/height than the first slice.
    #[error("{path}: slice is {found_h}×{found_w} (height×width) but the first slice {first} is {expected_h}×{expected_w}")]
    SliceSizeMismatch {
        /// The offending slice.
        path: PathBuf,
        /// First slice of the stack (the reference).
        first: PathBuf,
        /// Height of the first slice [pixels].
        expected_h: usize,
        /// Width of the first slice [pixels].
        expected_w: usize,
        /// Height of the offending slice [pixels].
        found_h: usize,
        /// Width of the offending slice [pixels].
        found_w: usize,
    },
    /// A slice (or page) has another sample type than the first one.
    #[error("{path}: samples are {found:?} but the first slice {first} has {expected:?}")]
    SliceTypeMismatch {
        /// The offending slice or page file.
        path: PathBuf,
        /// The first slice (or "page 0").
        first: String,
        /// Sample type of the first slice.
        expected: SampleType,
        /// Sample type found.
        found: SampleType,
    },
    /// A directory holds no slice file of the expected kind.
    #[error("{path}: directory has no slice files ({looked_for})")]
    EmptyDirectory {
        /// Directory concerned.
        path: PathBuf,
        /// What was looked for, e.g. "*.tif, *.tiff, *.png".
        looked_for: String,
    },
    /// A directory mixes slice formats, so the stack is ambiguous.
    #[error(
        "{path}: directory mixes slice formats ({detail}); choose one with an explicit format"
    )]
    MixedSliceFormats {
        /// Directory concerned.
        path: PathBuf,
        /// Counts of each kind found.
        detail: String,
    },
    /// The input is a 2-D image (or has one slice) where a 3-D volume is required.
    #[error("{path}: 2-D image where a 3-D volume is required: {detail}")]
    NotThreeD {
        /// File concerned.
        path: PathBuf,
        /// What was found.
        detail: String,
    },
    /// A raw data file does not have the size its header (MHD DimSize, NRRD sizes) implies.
    #[error("{header}: header describes {dims_xyz:?} (x, y, z) voxels of {bytes_per_sample} byte(s) = {expected_bytes} bytes after offset {offset}, but {data} has {found_bytes} bytes there")]
    RawSizeMismatch {
        /// The header file.
        header: PathBuf,
        /// The data file.
        data: PathBuf,
        /// Sizes from the header, x fastest.
        dims_xyz: [usize; 3],
        /// Bytes per sample from the header's element type.
        bytes_per_sample: usize,
        /// Header offset into the data file [bytes].
        offset: u64,
        /// Bytes the header implies.
        expected_bytes: u64,
        /// Bytes actually present after the offset.
        found_bytes: u64,
    },
    /// A header (MHD, NRRD, NPY, sidecar, HDF5 attribute) is malformed or lacks a required field.
    #[error("{path}: header: {detail}")]
    Header {
        /// File concerned.
        path: PathBuf,
        /// Which field and what is wrong with it.
        detail: String,
    },
    /// A float volume contains NaN or ±inf.
    #[error("{path}: non-finite value {value} at voxel (z, y, x) = {index_zyx:?} ({count} non-finite voxels in all)")]
    NonFinite {
        /// File concerned.
        path: PathBuf,
        /// First offending voxel `(z, y, x)`.
        index_zyx: [usize; 3],
        /// Its value.
        value: f32,
        /// Number of non-finite voxels.
        count: usize,
    },
    /// The caller asked for the voxel size from the header, and the file states none.
    #[error("{path}: no voxel size: {detail}. The voxel size is never guessed: pass it explicitly (VoxelSizeChoice::User)")]
    MissingVoxelSize {
        /// File concerned.
        path: PathBuf,
        /// What the file does (not) state.
        detail: String,
    },
    /// The format could not be determined, or extension and content disagree.
    #[error("{path}: unknown or inconsistent format: {detail}")]
    UnknownFormat {
        /// File concerned.
        path: PathBuf,
        /// Extension and magic bytes seen.
        detail: String,
    },
    /// The requested operation is not available for this format or build.
    #[error("{path}: {detail}")]
    Unsupported {
        /// File concerned.
        path: PathBuf,
        /// What is not supported and what to do instead.
        detail: String,
    },
    /// An HDF5 library error.
    #[error("{path}: HDF5: {detail}")]
    Hdf5 {
        /// File concerned.
        path: PathBuf,
        /// Library message.
        detail: String,
    },
    /// Volumes to combine do not fit together, or a geometry is invalid.
    #[error("{0}")]
    Geometry(String),
    /// The volume a header describes cannot be allocated (shape overflow, more than the memory
    /// available, or allocation failure), typically because the header is corrupt.
    #[error("{path}: cannot allocate {bytes} bytes for the volume: {detail}")]
    OutOfMemory {
        /// File concerned.
        path: PathBuf,
        /// Bytes requested.
        bytes: u64,
        /// Why it was refused.
        detail: String,
    },
    /// A geometry error from `snowpen-core`.
    #[error(transparent)]
    Volume(#[from] snowpen_core::VolumeError),
}

/// Result alias of this crate.
pub type Result<T, E = VolumeIoError> = std::result::Result<T, E>;

/// Builds a closure mapping an `io::Error` to [`VolumeIoError::Io`] (or `Truncated` on EOF).
pub(crate) fn io_err<'a>(
    path: &'a std::path::Path,
    op: &'static str,
) -> impl Fn(std::io::Error) -> VolumeIoError + 'a {
    move |source| {
        if source.kind() == std::io::ErrorKind::UnexpectedEof {
            VolumeIoError::Truncated {
                path: path.to_path_buf(),
                detail: format!("{op}: unexpected end of file"),
            }
        } else {
            VolumeIoError::Io {
                path: path.to_path_buf(),
                op,
                source,
            }
        }
    }
}
