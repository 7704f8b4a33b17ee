//! How a run's network starts and which of its weights learn (SPEC §5): the paper's
//! three strategies and the whole-network start of the synthetic bridge.

use gtpcl_nets::NetworkConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// How the encoder starts and whether it learns (SPEC §5).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Strategy {
    /// GT: one stage from random initialisation.
    #[default]
    Scratch,
    /// GT-PCL[J]: the encoder starts from `encoder` (a PCL or training checkpoint) and
    /// trains jointly with the decoder.
    Joint {
        /// Safetensors file holding the encoder's tensors under their names.
        encoder: PathBuf,
    },
    /// GT-PCL: the encoder is loaded from `encoder` and frozen: no gradients, no
    /// optimizer state, batch-norm statistics fixed; only the decoder trains.
    Frozen {
        /// Safetensors file holding the encoder's tensors under their names.
        encoder: PathBuf,
        /// Every weight first starts from this checkpoint (the synthetic pre-training of
        /// the same frozen arm: its decoder), before the encoder is loaded and frozen.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        start: Option<PathBuf>,
    },
    /// Every weight of the network starts from `weights` (a checkpoint of the same
    /// network, e.g. supervised pre-training on synthetic scenes) and all of them train:
    /// for any network, so the baselines get the same bridge.
    FineTune {
        /// The checkpoint (`best` / `last` of a run, or a bare weights file).
        weights: PathBuf,
    },
}

impl Strategy {
    /// The whole-network checkpoint to start from, if any.
    pub fn start(&self) -> Option<&Path> {
        match self {
            Strategy::FineTune { weights } | Strategy::Frozen { start: Some(weights), .. } => Some(weights),
            _ => None,
        }
    }

    /// The encoder weights to start from, if any.
    pub fn encoder(&self) -> Option<&Path> {
        match self {
            Strategy::Scratch | Strategy::FineTune { .. } => None,
            Strategy::Joint { encoder } | Strategy::Frozen { encoder, .. } => Some(encoder),
        }
    }

    /// The strategy's name for a run of `network`: the paper's (GT, GT-PCL[J], GT-PCL)
    /// for GT, "scratch" for the baselines (which have no encoder to pre-train), and
    /// "fine-tuned" for any network started from a whole checkpoint.
    pub fn label(&self, network: &NetworkConfig) -> &'static str {
        match (network, self) {
            (_, Strategy::FineTune { .. }) => "fine-tuned",
            (NetworkConfig::Gt(_), _) => self.name(),
            _ => "scratch",
        }
    }

    /// The paper's name of the strategy.
    pub fn name(&self) -> &'static str {
        match self {
            Strategy::Scratch => "GT",
            Strategy::Joint { .. } => "GT-PCL[J]",
            Strategy::Frozen { .. } => "GT-PCL",
            Strategy::FineTune { .. } => "fine-tuned",
        }
    }
}
