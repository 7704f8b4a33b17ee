//! The training loss of every network (SPEC §5): the four predicted maps against their
//! targets, mean Huber loss per map, weighted and summed — over every pixel (the
//! paper's and the reference code's), or balanced for sparse labels.
//!
//! Under sparse labels (30% of the rectangles kept) most graspable pixels of a training
//! image are labelled 0 like the background, and on images with one or two rectangles
//! (Cornell: 0.6% positive pixels at r = 0.3) the cheapest way down the dense loss is to
//! lower every map everywhere. The balanced loss is the field's answer to that imbalance
//! (class-balanced weighting of the background as in detection heads, and regression
//! only where a label says what the value is, as CenterNet regresses sizes only at its
//! centres): the quality map is averaged over the labelled pixels and a background whose
//! weight is lowered so that it counts at most `background_per_positive` times as much as
//! the labelled pixels; cos 2θ, sin 2θ and width are averaged over the labelled pixels
//! only, so no pixel without a label pulls the width towards 0.

use crate::GraspOutput;
use serde::{Deserialize, Serialize};
use tch::{Kind, Reduction, Tensor};

/// Which pixels each map's loss averages over.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum LossPixels {
    /// Every pixel of every map (SPEC §5, the reference code).
    #[default]
    All,
    /// Quality over the labelled pixels (target quality > 0) and the background, whose
    /// weight per image is min(1, `background_per_positive` · labelled / background)
    /// (1: the dense loss wherever labels cover a big enough share); cos, sin and width over
    /// the labelled pixels of the batch only (0 when it has none).
    Balanced {
        /// The background's total weight as a multiple of the labelled pixels' (3).
        background_per_positive: f64,
    },
}

impl LossPixels {
    /// The balanced loss with its default background share.
    pub const BALANCED: LossPixels = LossPixels::Balanced { background_per_positive: 3.0 };

    /// The name on the command line and in reports.
    pub fn name(&self) -> &'static str {
        match self {
            LossPixels::All => "all",
            LossPixels::Balanced { .. } => "balanced",
        }
    }
}

/// The loss's settings: Huber δ, the weights of the four maps, the pixels it reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossConfig {
    /// δ of the Huber loss (1: smooth-L1).
    pub delta: f64,
    /// Weights of the quality, cos 2θ, sin 2θ and width losses (SPEC: all 1).
    pub weights: [f64; 4],
    /// Which pixels each map's mean is over.
    pub pixels: LossPixels,
}

impl Default for LossConfig {
    /// SPEC §5: smooth-L1, every weight 1, every pixel.
    fn default() -> Self {
        LossConfig { delta: 1.0, weights: [1.0; 4], pixels: LossPixels::All }
    }
}

/// The training loss: Σ over the four maps (quality, cos, sin, width) of the Huber
/// loss's mean over the pixels `cfg.pixels` says, each times its weight. Maps and targets
/// are `[B, 1, H, W]`; the result is a scalar.
pub fn grasp_loss(out: &GraspOutput, targets: &[Tensor; 4], cfg: &LossConfig) -> Tensor {
    let maps = out.maps();
    let per_map: Vec<Tensor> = match cfg.pixels {
        LossPixels::All => {
            maps.iter().zip(targets).map(|(p, t)| p.huber_loss(t, Reduction::Mean, cfg.delta)).collect()
        }
        LossPixels::Balanced { background_per_positive } => {
            let labelled = targets[0].gt(0.0).to_kind(Kind::Float);
            let dims: &[i64] = &[1, 2, 3];
            let size = labelled.size();
            let pixels = (size[2] * size[3]) as f64;
            let pos = labelled.sum_dim_intlist(dims, true, Kind::Float);
            let neg = -&pos + pixels;
            let w_bg = (pos.clamp_min(1.0) * background_per_positive / neg.clamp_min(1.0)).clamp_max(1.0);
            let weight = &labelled + (-&labelled + 1.0) * w_bg;
            let hq = maps[0].huber_loss(&targets[0], Reduction::None, cfg.delta);
            let quality = ((hq * &weight).sum_dim_intlist(dims, false, Kind::Float)
                / weight.sum_dim_intlist(dims, false, Kind::Float))
            .mean(Kind::Float);
            let n = labelled.sum(Kind::Float).clamp_min(1.0);
            let mut v = vec![quality];
            for (p, t) in maps.iter().zip(targets).skip(1) {
                v.push((p.huber_loss(t, Reduction::None, cfg.delta) * &labelled).sum(Kind::Float) / &n);
            }
            v
        }
    };
    per_map
        .into_iter()
        .zip(&cfg.weights)
        .map(|(l, &w)| if w == 1.0 { l } else { l * w })
        .reduce(|a, b| a + b)
        .expect("four maps")
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn cfg(delta: f64, weights: [f64; 4], pixels: LossPixels) -> LossConfig {
        LossConfig { delta, weights, pixels }
    }

    #[test]
    fn huber_per_map_weighted_and_summed_by_hand() {
        let z = || Tensor::zeros([1, 1, 2, 2], (Kind::Float, Device::Cpu));
        let out = GraspOutput { quality: z(), cos: z(), sin: z(), width: z() };
        let t = [z() + 0.5, z() + 0.5, z() - 0.5, z() + 2.0];
        // δ = 1: |d| = 0.5 → 0.5·0.5² = 0.125 (quadratic part); |d| = 2 → δ(|d| − δ/2) = 1.5.
        let l = grasp_loss(&out, &t, &LossConfig::default()).double_value(&[]);
        assert!((l - (3.0 * 0.125 + 1.5)).abs() < 1e-6, "{l}");
        // Weights scale each map's mean; δ = 0.1 puts every |d| in the linear part.
        let l = grasp_loss(&out, &t, &cfg(0.1, [2.0, 1.0, 0.0, 1.0], LossPixels::All)).double_value(&[]);
        let lin = |d: f64| 0.1 * (d - 0.05);
        assert!((l - (2.0 * lin(0.5) + lin(0.5) + lin(2.0))).abs() < 1e-6, "{l}");
        // Every pixel labelled: the balanced loss is the dense one.
        let b = grasp_loss(&out, &t, &cfg(1.0, [1.0; 4], LossPixels::BALANCED)).double_value(&[]);
        assert!((b - (3.0 * 0.125 + 1.5)).abs() < 1e-6, "{b}");
    }

    #[test]
    fn balanced_loss_by_hand() {
        // One image of 10 pixels, one labelled (quality 1, width 0.5); prediction 0
        // everywhere but quality 0.4 on a background pixel and width 0.2 on another.
        let mut q = vec![0f32; 10];
        q[0] = 1.0;
        let mut w = vec![0f32; 10];
        w[0] = 0.5;
        let map = |v: &[f32]| Tensor::from_slice(v).view([1, 1, 2, 5]);
        let (mut pq, mut pw) = (vec![0f32; 10], vec![0f32; 10]);
        pq[3] = 0.4;
        pw[7] = 0.2;
        let out =
            GraspOutput { quality: map(&pq), cos: map(&[0.0; 10]), sin: map(&[0.0; 10]), width: map(&pw) };
        let t = [map(&q), map(&[1.0; 10]), map(&[0.0; 10]), map(&w)];
        let l =
            grasp_loss(&out, &t, &cfg(1.0, [1.0; 4], LossPixels::Balanced { background_per_positive: 3.0 }))
                .double_value(&[]);
        // Quality: background weight 3·1/9 = 1/3 → (0.5·1² + (1/3)·0.5·0.4²) / (1 + 9·(1/3)).
        let quality = (0.5 + 0.5 * 0.16 / 3.0) / 4.0;
        // cos on the labelled pixel: 0.5·1²; sin 0; width 0.5·0.5² (pixel 7 is unlabelled).
        let expect = quality + 0.5 + 0.0 + 0.125;
        assert!((l - expect).abs() < 1e-6, "{l} vs {expect}");
        // The dense loss on the same maps, for contrast, reads every pixel.
        let d = grasp_loss(&out, &t, &LossConfig::default()).double_value(&[]);
        let dense = (0.5 + 0.08) / 10.0 + 0.5 + 0.0 + (0.125 + 0.02) / 10.0;
        assert!((d - dense).abs() < 1e-6, "{d} vs {dense}");
    }
}
