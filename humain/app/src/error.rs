//! The application's error: one enum whose variant says what kind of thing went wrong, so
//! a caller (a robot node, a script, a test) can match on it, and whose text is the one
//! line `humain` prints.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The dataset side (`humain_schema::Error`): a file missing or unreadable (`Io`), a
    /// malformed file (`Format`), or a value out of range (`Invalid`).
    #[error(transparent)]
    Data(#[from] humain_schema::Error),
    /// An engine op refused its inputs (a shape, a dtype, a checkpoint's tensors).
    #[error(transparent)]
    Engine(#[from] humain_tensor::Error),
    /// An argument, option or configuration out of range, refused before any work.
    #[error("{0}")]
    Invalid(String),
    /// A model and what it is given do not fit: a dataset made for another configuration,
    /// frames of another size, odometry for a model that reads none.
    #[error("{0}")]
    Mismatch(String),
    /// A file that is not a usable checkpoint of ours (or a resume state that is not one).
    #[error("{}: {what}", path.display())]
    Checkpoint { path: PathBuf, what: String },
    /// Training stopped because the loss or the gradient became non-finite.
    #[error("{0}")]
    Diverged(String),
    /// A model produced a non-finite plan (corrupt or diverged weights): never returned
    /// as a plan, so a robot controller never receives it.
    #[error("{0}")]
    NonFinite(String),
    /// A value could not be written or read as JSON (a report, a configuration).
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Error {
        Error::Data(humain_schema::Error::io(path, source))
    }
    pub fn format(path: impl AsRef<Path>, what: impl Into<String>) -> Error {
        Error::Data(humain_schema::Error::format(path, what))
    }
    pub fn invalid(what: impl Into<String>) -> Error {
        Error::Invalid(what.into())
    }
    pub fn mismatch(what: impl Into<String>) -> Error {
        Error::Mismatch(what.into())
    }
    pub fn checkpoint(path: impl AsRef<Path>, what: impl Into<String>) -> Error {
        Error::Checkpoint {
            path: path.as_ref().to_path_buf(),
            what: what.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kinds_keep_their_one_line_and_can_be_told_apart() {
        let e: Error = humain_schema::Error::format("d/manifest.json", "no keypoints").into();
        assert!(matches!(
            e,
            Error::Data(humain_schema::Error::Format { .. })
        ));
        assert_eq!(e.to_string(), "d/manifest.json: no keypoints");
        let e = Error::checkpoint("m.safetensors", "no `config` metadata");
        assert_eq!(e.to_string(), "m.safetensors: no `config` metadata");
        let e =
            Error::mismatch("dataset d does not fit the 'tiny' configuration: T_obs 4 (model 6)");
        assert!(matches!(e, Error::Mismatch(_)));
        let missing = Error::io("x", std::io::Error::from(std::io::ErrorKind::NotFound));
        assert!(matches!(&missing, Error::Data(d) if d.is_not_found()));
    }
}
