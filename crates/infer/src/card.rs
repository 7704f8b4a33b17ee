//! The model card: what a user of a checkpoint or an ONNX graph needs to know to feed it
//! and trust it — the network, its input (modality, size, framing, normalisation), the data
//! it learned from and its validation score. It rides in a checkpoint's safetensors header
//! and in an exported graph's ONNX metadata, both under [`CARD_KEY`].

use gtpcl_data::{Format, Framing, Modality};
use gtpcl_grasp::metric::MetricConfig;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Metadata key of the model card.
pub const CARD_KEY: &str = "gtpcl.model_card";

/// The input normalisation of every gtpcl checkpoint (SPEC §3), in words; the GR-ConvNet
/// and GG-CNN authors' code normalises the same way, so imported weights share it.
pub const NORMALISATION: &str =
    "depth in metres minus its mean, clipped to [-1, 1]; RGB x/255 minus the image's mean; \
     RGB-D stacks D, R, G, B (SPEC §3)";

/// Where imported weights came from: what `gtpcl import` read and how their authors fed
/// them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardSource {
    /// The file as given.
    pub file: String,
    /// Its SHA-256, hex.
    pub sha256: String,
    /// How it was stored (`torch-legacy`, `torch-zip`, `safetensors`).
    pub format: String,
    /// The pickled module's class, for a whole module.
    pub class: Option<String>,
    /// The authors' code the names and layers were mapped from.
    pub code: String,
    /// The authors' preprocessing the weights expect, in words, and how gtpcl's framing
    /// and normalisation reproduce it.
    pub preprocessing: String,
    /// Tensors of the file that were not kept.
    pub dropped: Vec<String>,
}

/// What a user of a checkpoint needs to know to feed it and trust it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelCard<N = serde_json::Value> {
    /// gtpcl version that wrote it.
    pub gtpcl_version: String,
    /// The network, as built: `gtpcl_nets::NetworkConfig` where a tensor engine rebuilds
    /// it (`gtpcl_learn`), its JSON here (an ONNX graph already is the network).
    pub network: N,
    /// Trainable parameters.
    pub parameters: i64,
    /// Training strategy (GT, GT-PCL[J], GT-PCL).
    pub strategy: String,
    /// Input channels and their order.
    pub modality: Modality,
    /// View side the network saw, pixels.
    pub input_size: usize,
    /// How an image becomes the network's input.
    pub framing: Framing,
    /// The table levelled out of the depth of every view it learned from, so that every
    /// image it sees is levelled too ([`gtpcl_data::level`]; absent: not levelled).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub level_depth: bool,
    /// The normalisation, in words (SPEC §3).
    pub normalisation: String,
    /// The data it learned from.
    pub data: CardData,
    /// How it was scored, and its score.
    pub metric: CardMetric,
    /// Where imported weights came from (absent for weights gtpcl trained).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<CardSource>,
}

/// Training data of a model card.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardData {
    /// Dataset folder as given.
    pub dir: PathBuf,
    /// Layout.
    pub format: Format,
    /// Training images.
    pub train_images: usize,
    /// Validation images.
    pub val_images: usize,
    /// Share of rectangles kept per training image.
    pub label_ratio: f64,
    /// The split, as JSON.
    pub split: serde_json::Value,
}

/// Validation result of a model card.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardMetric {
    /// Rectangle-metric settings.
    pub config: MetricConfig,
    /// Top-1 validation accuracy of these weights, if validated.
    pub val_top1: Option<f64>,
    /// Epochs trained when these weights were saved.
    pub epoch: u64,
}

impl<N> ModelCard<N> {
    /// The card of weights that learned nothing — an untrained network fed RGB-D at
    /// `input_size`² with Jacquard's framing, for benchmarks and test fixtures.
    pub fn untrained(network: N, parameters: i64, input_size: usize, dir: &str) -> Self {
        ModelCard {
            gtpcl_version: env!("CARGO_PKG_VERSION").into(),
            network,
            parameters,
            strategy: "untrained".into(),
            modality: Modality::Rgbd,
            input_size,
            framing: Format::Jacquard.framing(),
            level_depth: false,
            normalisation: NORMALISATION.into(),
            data: CardData {
                dir: dir.into(),
                format: Format::Jacquard,
                train_images: 0,
                val_images: 0,
                label_ratio: 1.0,
                split: serde_json::Value::Null,
            },
            metric: CardMetric { config: Default::default(), val_top1: None, epoch: 0 },
            source: None,
        }
    }

    /// How an image without labels is framed for this model: its framing, crops centred on
    /// the image, and levelled if it learned levelled.
    pub fn deploy_frame(&self) -> gtpcl_data::Frame {
        gtpcl_data::Frame::deploy(self.framing).levelled_as(self.level_depth)
    }

    /// Whether images are levelled for this model: as the user chose ([`LevelArgs::choice`]),
    /// else as its card says.
    pub fn levelling(&self, choice: Option<bool>) -> bool {
        choice.unwrap_or(self.level_depth)
    }
}

/// `--level-depth` and `--no-level-depth`, for every binary that takes them.
#[cfg(feature = "clap")]
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct LevelArgs {
    /// Level the table out of the depth: a plane fitted to the view's table pixels is
    /// subtracted, for a camera that is not square to the table (Jacquard's; a level table is
    /// left as it is). Depth and RGB-D only. Default: as the model's card says (for fit, as
    /// the recipe says; the card then records it).
    #[arg(long, overrides_with = "no_level_depth")]
    pub level_depth: bool,
    /// Do not level, whatever the model's card (or fit's recipe) says.
    #[arg(long, overrides_with = "level_depth")]
    pub no_level_depth: bool,
}

#[cfg(feature = "clap")]
impl LevelArgs {
    /// `Some(true)`, `Some(false)`, or `None` where neither flag was given.
    pub fn choice(&self) -> Option<bool> {
        match (self.level_depth, self.no_level_depth) {
            (true, _) => Some(true),
            (_, true) => Some(false),
            _ => None,
        }
    }
}

impl<N: Serialize> ModelCard<N> {
    /// The same card with its network as JSON (what inference and the service carry).
    pub fn untyped(&self) -> ModelCard {
        let network = serde_json::to_value(&self.network).expect("a network config serialises");
        ModelCard {
            gtpcl_version: self.gtpcl_version.clone(),
            network,
            parameters: self.parameters,
            strategy: self.strategy.clone(),
            modality: self.modality,
            input_size: self.input_size,
            framing: self.framing,
            level_depth: self.level_depth,
            normalisation: self.normalisation.clone(),
            data: self.data.clone(),
            metric: self.metric.clone(),
            source: self.source.clone(),
        }
    }
}

impl ModelCard {
    /// The network's name as its card gives it (`gt`, `gr-conv-net`, `gg-cnn`).
    pub fn network_name(&self) -> &str {
        self.network.get("network").and_then(|v| v.as_str()).unwrap_or("unknown")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_levelled_card_frames_levelled_unless_told_not_to() {
        let mut card = ModelCard::untrained(serde_json::Value::Null, 0, 64, "d");
        assert!(!card.deploy_frame().level_depth);
        assert_eq!((card.levelling(None), card.levelling(Some(true))), (false, true));
        // Not written when off: cards made before the field read and write as before.
        assert!(!serde_json::to_string(&card).unwrap().contains("level_depth"));
        card.level_depth = true;
        assert!(card.deploy_frame().level_depth);
        assert_eq!((card.levelling(None), card.levelling(Some(false))), (true, false));
        let back: ModelCard = serde_json::from_str(&serde_json::to_string(&card).unwrap()).unwrap();
        assert!(back.level_depth && back.untyped().level_depth);
    }
}
