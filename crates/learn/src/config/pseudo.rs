//! Self-training's settings: a teacher network labels the training images' unlabelled
//! grasps (the rectangles a sparse ratio removed are unknown to it), and the run trains on
//! its kept labels plus the teacher's confident ones.

use crate::tta::Tta;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Pseudo-labels from a teacher (`[data.pseudo]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PseudoLabels {
    /// The teacher's checkpoint (a run's `best.safetensors`, same modality and size).
    pub teacher: PathBuf,
    /// A teacher grasp becomes a label when its quality is at least this (0.5).
    #[serde(default = "default_threshold")]
    pub threshold: f64,
    /// At most this many per image, strongest first (3).
    #[serde(default = "default_per_image")]
    pub per_image: usize,
    /// The teacher's maps averaged over these transforms of the plain view (`d4`).
    #[serde(default = "default_tta")]
    pub tta: Tta,
}

pub(crate) fn default_threshold() -> f64 {
    0.5
}
pub(crate) fn default_per_image() -> usize {
    3
}
pub(crate) fn default_tta() -> Tta {
    Tta::D4
}

impl PseudoLabels {
    /// The defaults with `teacher`.
    pub fn new(teacher: PathBuf) -> Self {
        PseudoLabels {
            teacher,
            threshold: default_threshold(),
            per_image: default_per_image(),
            tta: default_tta(),
        }
    }

    /// Rejects impossible settings, naming the field.
    pub fn validate(&self) -> crate::Result<()> {
        if !(self.threshold > 0.0 && self.threshold <= 1.0) {
            return Err(crate::error::LearnError::config(
                "data.pseudo.threshold",
                format!("{} is not in (0, 1]", self.threshold),
            ));
        }
        if self.per_image == 0 {
            return Err(crate::error::LearnError::config("data.pseudo.per_image", "must be at least 1"));
        }
        Ok(())
    }
}
