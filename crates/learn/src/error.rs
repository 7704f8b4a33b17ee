//! Errors of training, checkpoints and inference.

use std::path::PathBuf;
use thiserror::Error;

/// Result with [`LearnError`].
pub type Result<T> = std::result::Result<T, LearnError>;

/// What can go wrong, with the file, field or value at fault.
#[derive(Debug, Error)]
pub enum LearnError {
    /// A data error (loading, views, splits).
    #[error(transparent)]
    Data(#[from] gtpcl_data::DataError),
    /// A network construction or weight error.
    #[error(transparent)]
    Net(#[from] gtpcl_nets::NetError),
    /// A published checkpoint could not be imported.
    #[error(transparent)]
    Import(#[from] gtpcl_import::ImportError),
    /// A chart could not be drawn.
    #[error(transparent)]
    Plot(#[from] gtpcl_picture::plot::PlotError),
    /// A configuration value is impossible: the field, dotted (`optim.lr`), and why.
    #[error(transparent)]
    Config(gtpcl_grasp::FieldError),
    /// A configuration file does not parse.
    #[error("{path}: {msg}")]
    ConfigFile {
        /// The file.
        path: PathBuf,
        /// The parser's message (with line and column).
        msg: String,
    },
    /// A checkpoint is unreadable or does not fit.
    #[error("checkpoint {path}: {msg}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// Why.
        msg: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The system's error.
        source: std::io::Error,
    },
    /// The loss became NaN or infinite.
    #[error("the loss is {value} at step {step} (epoch {epoch}); stopped, the last good checkpoint is kept")]
    NonFinite {
        /// The value.
        value: f64,
        /// Global step.
        step: u64,
        /// Epoch.
        epoch: u64,
    },
    /// The run folder exists and would be overwritten.
    #[error("{path} already holds a run; pass --force to replace it or --resume to continue it")]
    RunExists {
        /// The folder.
        path: PathBuf,
    },
    /// libtorch failed.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// `gtpcl export` failed (the Python side, or the ONNX check).
    #[error("export: {0}")]
    Export(String),
    /// The user asked for a device that is not there.
    #[error("device: {0}")]
    Device(String),
}

impl LearnError {
    /// A config error.
    pub fn config(field: &str, msg: impl Into<String>) -> Self {
        LearnError::Config(gtpcl_grasp::FieldError::new(field, msg))
    }

    /// A checkpoint error.
    pub fn checkpoint(path: &std::path::Path, msg: impl Into<String>) -> Self {
        LearnError::Checkpoint { path: path.to_path_buf(), msg: msg.into() }
    }

    /// An I/O error.
    pub fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        LearnError::Io { path: path.to_path_buf(), source }
    }
}
