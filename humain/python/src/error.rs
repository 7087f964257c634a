//! The Rust side's errors as Python exceptions, with the one line `humain` prints.
//!
//! A file that cannot be read is an `OSError` (`FileNotFoundError`, `PermissionError`
//! where the OS said so); every other refusal (a malformed file, a checkpoint of the wrong
//! kind, a frame of the wrong size, a non-finite goal or plan) is `humain.HumainError`, a
//! `ValueError`, so `except ValueError` catches it too.

use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyPermissionError, PyValueError};
use pyo3::PyErr;
use std::io::ErrorKind;

pyo3::create_exception!(
    humain,
    HumainError,
    PyValueError,
    "A refusal of humain's: a malformed file, a model of the wrong kind, an input of the \
     wrong shape or a non-finite value. The message is the one line the CLI prints."
);

/// An I/O failure as the `OSError` subclass Python itself would raise for it.
pub fn os_error(kind: ErrorKind, message: String) -> PyErr {
    match kind {
        ErrorKind::NotFound => PyFileNotFoundError::new_err(message),
        ErrorKind::PermissionDenied => PyPermissionError::new_err(message),
        _ => PyOSError::new_err(message),
    }
}

/// The dataset side's error (`humain_schema::Error`).
pub fn data_error(e: humain_schema::Error) -> PyErr {
    match &e {
        humain_schema::Error::Io { source, .. } => os_error(source.kind(), e.to_string()),
        _ => HumainError::new_err(e.to_string()),
    }
}

/// The application's error (`humain::Error`).
pub fn app_error(e: humain::Error) -> PyErr {
    match e {
        humain::Error::Data(d) => data_error(d),
        other => HumainError::new_err(other.to_string()),
    }
}

/// A refusal of the binding's own (an argument out of range).
pub fn refusal(message: impl Into<String>) -> PyErr {
    HumainError::new_err(message.into())
}
