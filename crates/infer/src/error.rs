//! Errors of inference, naming the file, engine or value at fault.

use std::path::PathBuf;
use thiserror::Error;

/// What can go wrong between a model file and grasps.
#[derive(Debug, Error)]
pub enum InferError {
    /// The image could not be framed (a data error: no RGB or depth, a bad size).
    #[error(transparent)]
    Data(#[from] gtpcl_data::DataError),
    /// A model file is unreadable or does not describe a gtpcl network.
    #[error("{path}: {msg}")]
    Model {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        msg: String,
    },
    /// The ONNX Runtime library could not be found or loaded.
    #[error("ONNX Runtime: {0}")]
    Library(String),
    /// The engine failed on an input it was given.
    #[error("{engine}: {msg}")]
    Engine {
        /// `libtorch` or `onnxruntime`.
        engine: &'static str,
        /// Its message.
        msg: String,
    },
}

impl InferError {
    /// A model-file error.
    pub fn model(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        InferError::Model { path: path.into(), msg: msg.into() }
    }
}

/// Result with [`InferError`].
pub type Result<T, E = InferError> = std::result::Result<T, E>;
