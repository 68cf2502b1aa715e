//! The error type of the SMP science crate.

use std::path::PathBuf;

/// Everything that can go wrong while reading, analysing or writing profiles.
#[derive(Debug, thiserror::Error)]
pub enum SmpError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A `.pnt` file is malformed: `field` holds an unexpected value.
    #[error("{path}: not a valid SMP .pnt file: {field}: expected {expected}, found {found}")]
    BadPnt {
        /// The file concerned.
        path: PathBuf,
        /// The header field or file part that is wrong.
        field: &'static str,
        /// What a valid file has there.
        expected: String,
        /// What this file has.
        found: String,
    },
    /// A CSV file is malformed.
    #[error("{path}: line {line}: {message}")]
    BadCsv {
        /// The file concerned.
        path: PathBuf,
        /// 1-based line number (0 if it concerns the whole file).
        line: u64,
        /// What is wrong.
        message: String,
    },
    /// A parameter is out of its valid range.
    #[error("invalid parameter {field}: {message}")]
    BadParam {
        /// The parameter (with its unit in the name).
        field: &'static str,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// The signal cannot be analysed (too short, empty, not monotonic...).
    #[error("{what}: {message}")]
    BadSignal {
        /// Which profile or series.
        what: String,
        /// What is wrong.
        message: String,
    },
    /// The input file type is not recognised.
    #[error("{path}: unsupported input (expected a .pnt SMP file or a .csv with distance and force columns)")]
    UnsupportedInput {
        /// The file concerned.
        path: PathBuf,
    },
    /// A figure could not be drawn or written.
    #[error(transparent)]
    Viz(#[from] snowpen_viz::VizError),
}

impl SmpError {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        SmpError::Io {
            path: path.into(),
            source,
        }
    }
}

/// Result alias of this crate.
pub type Result<T, E = SmpError> = std::result::Result<T, E>;
