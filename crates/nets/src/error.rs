//! The errors of network construction and loading, and the one input-channel check.

use thiserror::Error;

/// Most input channels a network takes (RGB-D is 4; the bound refuses nonsense).
pub const MAX_IN_CHANNELS: i64 = 16;

/// Input channels in 1..=[`MAX_IN_CHANNELS`]: the one check every network uses.
pub fn check_in_channels(c: i64) -> Result<(), NetError> {
    if (1..=MAX_IN_CHANNELS).contains(&c) {
        Ok(())
    } else {
        Err(NetError::config("in_channels", format!("{c} is not in 1..={MAX_IN_CHANNELS}")))
    }
}

/// Errors of network construction and loading.
#[derive(Debug, Error)]
pub enum NetError {
    /// An impossible configuration.
    #[error(transparent)]
    Config(gtpcl_grasp::FieldError),
    /// Weights could not be loaded.
    #[error("{}: {msg}", path.display())]
    Weights {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        msg: String,
    },
}

impl NetError {
    /// A config error naming `field`.
    pub fn config(field: &str, msg: String) -> NetError {
        NetError::Config(gtpcl_grasp::FieldError::new(field, msg))
    }
}
