//! Weights people already have (issue #14): the GR-ConvNet and GG-CNN authors publish
//! their models as whole pickled PyTorch modules (`torch.save(net)`) or state dicts. This
//! crate reads them without PyTorch and without executing anything in the file
//! ([`pickle`] records calls instead of making them), then maps the authors' parameter
//! names onto gtpcl's ([`published`]). Turning the result into a gtpcl checkpoint with
//! its model card is `gtpcl_learn::import`.
#![deny(missing_docs)]

pub mod dtype;
pub mod fixture;
pub mod pickle;
pub mod published;
pub mod torchfile;

use sha2::{Digest, Sha256};
use std::path::Path;
use thiserror::Error;

pub use dtype::TensorData;
pub use published::{Architecture, GgCnnLayout, Mapped};
pub use torchfile::{RawTensor, SourceFormat, TorchFile};

/// Why a checkpoint could not be imported.
#[derive(Debug, Error)]
pub enum ImportError {
    /// The file could not be read.
    #[error("{}: {msg}", file.display())]
    Io {
        /// The file.
        file: std::path::PathBuf,
        /// The OS error.
        msg: String,
    },
    /// Not a readable checkpoint: truncated, damaged, foreign, or using what is not read.
    #[error("{}: {msg}", file.display())]
    Format {
        /// The file.
        file: std::path::PathBuf,
        /// What was expected and found.
        msg: String,
    },
    /// A readable checkpoint of a network gtpcl does not have (or with other layers).
    #[error("{}: {msg}", file.display())]
    Architecture {
        /// The file.
        file: std::path::PathBuf,
        /// What does not match.
        msg: String,
    },
}

/// A published checkpoint read and renamed.
#[derive(Debug, Clone)]
pub struct Imported {
    /// How it was stored.
    pub format: SourceFormat,
    /// SHA-256 of the file, hex.
    pub sha256: String,
    /// Its network and tensors under gtpcl's names.
    pub mapped: Mapped,
}

/// Reads and maps a published checkpoint file.
pub fn read_published(path: &Path) -> Result<Imported, ImportError> {
    let file = path.display().to_string();
    let bytes =
        std::fs::read(path).map_err(|e| ImportError::Io { file: file.clone().into(), msg: e.to_string() })?;
    let f = torchfile::read(&file, &bytes)?;
    let mapped = published::map(&file, &f)?;
    let sha256 = Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
    Ok(Imported { format: f.format, sha256, mapped })
}
