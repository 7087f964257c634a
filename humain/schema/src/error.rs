//! The error of the dataset side (schema, world, data): what kind of thing went wrong, so a
//! caller can tell a missing file from a malformed one from a bad argument, and one line
//! that names the file and the problem for a person.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file or directory could not be read, written or created (missing, permissions,
    /// disk full).
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file was read but is not what it should be: malformed JSON, a bad array, a
    /// corrupt bag, pickle or image, a dataset that breaks its own manifest.
    #[error("{}: {what}", path.display())]
    Format { path: PathBuf, what: String },
    /// A value given by the caller is out of range or inconsistent (a configuration, an
    /// option, an argument), refused before any work.
    #[error("{0}")]
    Invalid(String),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Error {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }
    pub fn format(path: impl AsRef<Path>, what: impl Into<String>) -> Error {
        Error::Format {
            path: path.as_ref().to_path_buf(),
            what: what.into(),
        }
    }
    pub fn invalid(what: impl Into<String>) -> Error {
        Error::Invalid(what.into())
    }
    /// The file a problem is about, if it is about one.
    pub fn path(&self) -> Option<&Path> {
        match self {
            Error::Io { path, .. } | Error::Format { path, .. } => Some(path),
            Error::Invalid(_) => None,
        }
    }
    /// Whether the file was simply not there.
    pub fn is_not_found(&self) -> bool {
        matches!(self, Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_reads_as_one_line_naming_the_file() {
        let missing = std::fs::read("/nonexistent/manifest.json")
            .map_err(|e| Error::io("/nonexistent/manifest.json", e))
            .unwrap_err();
        assert!(missing.is_not_found());
        assert!(missing
            .to_string()
            .starts_with("/nonexistent/manifest.json: "));
        let bad = Error::format("d/index.json", "row 3 has 2 columns, not 3");
        assert!(!bad.is_not_found());
        assert_eq!(bad.to_string(), "d/index.json: row 3 has 2 columns, not 3");
        assert_eq!(bad.path(), Some(Path::new("d/index.json")));
        let arg = Error::invalid("--samples must be at least 1");
        assert_eq!(arg.to_string(), "--samples must be at least 1");
        assert_eq!(arg.path(), None);
        for e in [missing, bad, arg] {
            assert!(!e.to_string().contains('\n'), "{e}");
        }
    }
}
