//! Networks by name: the presets `train --network`, configs and experiments use. Each
//! maps to the constructor beside its model ([`GtConfig::paper`], [`GtConfig::small`],
//! [`GtConfig::ssa`], [`NetworkConfig::grconvnet`], [`NetworkConfig::ggcnn`]).

use crate::gt::GtConfig;
use crate::NetworkConfig;
use serde::{Deserialize, Serialize};

/// Network presets by name, with the input channels of a modality.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// GT as the paper sizes it (C 64/128, 2+2 blocks).
    Gt,
    /// A smaller GT for CPU demos: C 32/64, 1+1 blocks, heads 2/4.
    GtSmall,
    /// GT with single-query shunted attention (the SSA row of Table 2).
    GtSsa,
    /// The paper's GT with a resize-convolution decoder (no patch grid in the maps).
    GtResize,
    /// GR-ConvNet (32 channels).
    GrConvNet,
    /// GG-CNN.
    GgCnn,
}

impl Preset {
    /// The network config for `channels` input channels.
    pub fn config(self, channels: i64) -> NetworkConfig {
        match self {
            Preset::Gt => NetworkConfig::Gt(GtConfig::paper(channels)),
            Preset::GtSmall => NetworkConfig::Gt(GtConfig::small(channels)),
            Preset::GtSsa => NetworkConfig::Gt(GtConfig::ssa(channels)),
            Preset::GtResize => NetworkConfig::Gt(GtConfig::resize(channels)),
            Preset::GrConvNet => NetworkConfig::grconvnet(channels),
            Preset::GgCnn => NetworkConfig::ggcnn(channels),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_is_a_valid_network_with_its_name() {
        for (p, name) in [
            (Preset::Gt, "GT"),
            (Preset::GtSmall, "GT"),
            (Preset::GtSsa, "GT"),
            (Preset::GtResize, "GT"),
            (Preset::GrConvNet, "GR-ConvNet"),
            (Preset::GgCnn, "GG-CNN"),
        ] {
            for c in [1, 3, 4] {
                let n = p.config(c);
                assert_eq!((n.in_channels(), n.name()), (c, name));
                n.validate().unwrap();
            }
            let e = p.config(17).validate().unwrap_err().to_string();
            assert!(e.contains("in_channels") && e.contains("1..=16"), "{e}");
        }
        let e =
            NetworkConfig::GrConvNet { in_channels: 4, channels: 513 }.validate().unwrap_err().to_string();
        assert!(e.contains("`channels`") && e.contains("1..=512"), "{e}");
    }
}
