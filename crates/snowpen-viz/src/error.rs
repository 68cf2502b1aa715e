//! The error type of the figures and VTK crate.

use std::path::PathBuf;

/// Everything that can go wrong while drawing a figure or reading/writing a VTK file.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Drawing a plot failed.
    #[error("plot {path}: {message}")]
    Plot {
        /// The plot file.
        path: PathBuf,
        /// The backend's message.
        message: String,
    },
    /// A VTK (VTU/PVD) file could not be parsed.
    #[error("{path}: VTK parse error: {message}")]
    BadVtk {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

impl VizError {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        VizError::Io {
            path: path.into(),
            source,
        }
    }
}

/// Result alias of this crate.
pub type Result<T, E = VizError> = std::result::Result<T, E>;
