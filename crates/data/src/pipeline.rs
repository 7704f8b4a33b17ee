//! The training-sample pipeline: load → frame and augment → normalise → targets, with
//! the sparse label subset applied. Each example's randomness comes from a generator
//! keyed by (seed, epoch, image id), so results do not depend on which worker thread
//! made it or in what order.

use crate::error::Result;
use crate::formats::{Dataset, Labels, LoadOptions};
use crate::frame::Frame;
use crate::sparse::{keyed_seed, sparse_indices, validate_ratio};
use crate::targets::{make_targets, Targets};
use crate::transform::{make_view, AugmentConfig, Augmentation, Modality, View};
use gtpcl_grasp::encoding::INPUT_SIZE;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Everything that decides what one training example looks like.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PipelineConfig {
    /// View side (224).
    pub size: usize,
    /// Input channels.
    pub modality: Modality,
    /// Augmentation for training; `None` for evaluation.
    pub augment: Option<AugmentConfig>,
    /// Share of each training image's rectangles kept (1.0 = dense).
    pub label_ratio: f64,
    /// Seed of augmentation and of the sparse subsets.
    pub seed: u64,
    /// How images are framed; `None`: the dataset's protocol (what training uses).
    /// `eval` of a checkpoint frames by the model's card instead (see [`crate::frame`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<Frame>,
    /// Level the table out of the depth of the protocol's views ([`Frame::level_depth`]);
    /// a given `frame` says it itself.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub level_depth: bool,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            size: INPUT_SIZE,
            modality: Modality::Rgbd,
            augment: Some(AugmentConfig::default()),
            label_ratio: 1.0,
            seed: 0,
            frame: None,
            level_depth: false,
        }
    }
}

/// One example ready for a network.
#[derive(Debug, Clone, PartialEq)]
pub struct Example {
    /// Image id.
    pub id: String,
    /// Normalised input, planar `channels × size × size`.
    pub input: Vec<f32>,
    /// Targets from the kept rectangles.
    pub targets: Targets,
    /// The warped view (all rectangles, for evaluation and pictures).
    pub view: View,
}

/// Makes example `index` of `ds` for `epoch`; `training` applies augmentation and the
/// sparse subset (then adds the dataset's extra labels of the image, e.g. pseudo-labels,
/// warped like its own), otherwise every rectangle is used and the view is not augmented.
pub fn make_example(
    ds: &Dataset,
    index: usize,
    cfg: &PipelineConfig,
    epoch: u64,
    training: bool,
) -> Result<Example> {
    validate_ratio(cfg.label_ratio)?;
    let opts = LoadOptions::for_modality(cfg.modality, Labels::Required);
    let sample = ds.load(index, &opts)?;
    let aug = match (&cfg.augment, training) {
        (Some(a), true) => {
            let key = format!("{}#{epoch}", sample.id);
            Augmentation::random(a, &mut ChaCha8Rng::seed_from_u64(keyed_seed(cfg.seed, &key)))
        }
        _ => Augmentation::NONE,
    };
    let frame =
        cfg.frame.unwrap_or_else(|| Frame::protocol(ds.format.framing()).levelled_as(cfg.level_depth));
    let view = make_view(&sample, frame, &aug, cfg.size)?;
    let mut kept: Vec<_> = if training && cfg.label_ratio < 1.0 {
        sparse_indices(view.rects.len(), cfg.label_ratio, cfg.seed, &sample.id)
            .into_iter()
            .map(|i| view.rects[i])
            .collect()
    } else {
        view.rects.clone()
    };
    if training {
        if let Some(extra) = ds.extra_labels.get(&sample.id) {
            kept.extend(extra.iter().map(|r| r.transformed(view.affine.a, view.affine.b)));
        }
    }
    let targets = make_targets(&kept, cfg.size);
    let input = view.input(cfg.modality)?;
    Ok(Example { id: sample.id, input, targets, view })
}
