//! Typed errors of the data crate. Each names the file and, where there is one, the line
//! or field at fault, so a bad dataset file can be found and fixed.

use std::path::PathBuf;
use thiserror::Error;

/// Everything that can go wrong reading or writing grasp data.
#[derive(Debug, Error)]
pub enum DataError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A text file has a malformed line.
    #[error("{}:{line}: {msg}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// A text file is not UTF-8 (or ASCII).
    #[error("{}:{line}: not valid UTF-8 text (byte offset {offset})", path.display())]
    NotText {
        /// The file.
        path: PathBuf,
        /// 1-based line of the first bad byte.
        line: usize,
        /// Byte offset of the first bad byte.
        offset: usize,
    },
    /// An image could not be decoded or has the wrong kind of pixels.
    #[error("{}: {msg}", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// A file a sample needs is missing.
    #[error("{}: missing {what}", path.display())]
    Missing {
        /// The path that was looked for.
        path: PathBuf,
        /// What it should hold.
        what: &'static str,
    },
    /// A label file holds no usable grasp.
    #[error("{}: no grasp rectangles{}", path.display(), if *dropped > 0 { format!(" ({dropped} dropped as invalid)") } else { String::new() })]
    NoLabels {
        /// The label file.
        path: PathBuf,
        /// Rectangles that were present but invalid (NaN rows, out of the image).
        dropped: usize,
    },
    /// Two parts of a sample disagree (e.g. RGB and depth sizes).
    #[error("{}: {msg}", path.display())]
    Mismatch {
        /// The file that disagrees.
        path: PathBuf,
        /// How.
        msg: String,
    },
    /// A directory is not a dataset of a known layout.
    #[error("{}: {msg}", path.display())]
    Layout {
        /// The directory.
        path: PathBuf,
        /// Why.
        msg: String,
    },
    /// A bad value in a configuration or argument: the field or argument, and why.
    #[error(transparent)]
    Invalid(#[from] gtpcl_grasp::FieldError),
    /// A bad value in a file: the file, the field or entry in it, and why.
    #[error("{}: {error}", path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// The field or entry, and why.
        error: gtpcl_grasp::FieldError,
    },
}

impl DataError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DataError::Io { path: path.into(), source }
    }

    /// A parse error at `path:line`.
    pub fn parse(path: impl Into<PathBuf>, line: usize, msg: impl Into<String>) -> Self {
        DataError::Parse { path: path.into(), line, msg: msg.into() }
    }

    /// An invalid value of `field` in the file `path`.
    pub fn in_file(path: impl Into<PathBuf>, field: impl Into<String>, msg: impl Into<String>) -> Self {
        DataError::InFile { path: path.into(), error: gtpcl_grasp::FieldError::new(field, msg) }
    }

    /// An invalid value of `field`.
    pub fn invalid(field: impl Into<String>, msg: impl Into<String>) -> Self {
        DataError::Invalid(gtpcl_grasp::FieldError::new(field, msg))
    }
}

/// Result with [`DataError`].
pub type Result<T, E = DataError> = std::result::Result<T, E>;
