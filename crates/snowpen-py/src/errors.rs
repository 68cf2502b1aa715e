//! The Python exceptions of the module: every Rust error arrives as one of them, its message the
//! Rust error's (with its causes, as the CLI prints it).

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::PyErr;

create_exception!(
    snowpen,
    SnowpenError,
    PyException,
    "An error of a snowpen stage (bad input data, unreadable file, failed computation); the message is the Rust error's."
);
create_exception!(
    snowpen,
    ParameterError,
    SnowpenError,
    "A bad parameter: unknown name, wrong type or value out of range (the message names it and lists the known ones)."
);

/// A stage error as [`SnowpenError`].
pub fn snowpen_error(e: &anyhow::Error) -> PyErr {
    SnowpenError::new_err(format!("{e:#}"))
}

/// A parameter error as [`ParameterError`].
pub fn parameter_error(e: &anyhow::Error) -> PyErr {
    ParameterError::new_err(format!("{e:#}"))
}

/// Maps a stage result's error to [`SnowpenError`].
pub trait OrRaise<T> {
    /// The value, or a [`SnowpenError`] carrying the error's message.
    fn or_raise(self) -> Result<T, PyErr>;
    /// The value, or a [`ParameterError`] carrying the error's message.
    fn or_param(self) -> Result<T, PyErr>;
}

impl<T, E: Into<anyhow::Error>> OrRaise<T> for Result<T, E> {
    fn or_raise(self) -> Result<T, PyErr> {
        self.map_err(|e| snowpen_error(&e.into()))
    }
    fn or_param(self) -> Result<T, PyErr> {
        self.map_err(|e| parameter_error(&e.into()))
    }
}
