//! The rectangle metric (SPEC §7).
//!
//! An image is correct at rank k when one of its k best predicted grasps has, with at
//! least one ground-truth rectangle, an angle difference below 30° and an IoU above 0.25.
//! No prediction means wrong. Accuracy is the share of correct images.

use crate::geometry::{angle_difference, Grasp, GraspRect};
use crate::iou::{iou, IouMode};
use crate::FieldError;
use serde::{Deserialize, Serialize};

/// Thresholds and options of the rectangle metric.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MetricConfig {
    /// A match needs IoU strictly above this (0.25).
    pub iou_threshold: f64,
    /// A match needs an angle difference strictly below this, in degrees (30).
    pub angle_threshold_deg: f64,
    /// How IoU is computed.
    pub iou_mode: IouMode,
    /// The largest rank reported besides top-1 (top-k accuracy).
    pub top_k: usize,
}

impl Default for MetricConfig {
    fn default() -> Self {
        MetricConfig { iou_threshold: 0.25, angle_threshold_deg: 30.0, iou_mode: IouMode::Exact, top_k: 5 }
    }
}

impl MetricConfig {
    /// Rejects thresholds that make the metric meaningless, naming the field.
    pub fn validate(&self) -> Result<(), FieldError> {
        if !(0.0..1.0).contains(&self.iou_threshold) {
            return Err(FieldError::new("iou_threshold", format!("{} is not in [0, 1)", self.iou_threshold)));
        }
        if !(self.angle_threshold_deg > 0.0 && self.angle_threshold_deg <= 90.0) {
            return Err(FieldError::new(
                "angle_threshold_deg",
                format!("{} is not in (0, 90]", self.angle_threshold_deg),
            ));
        }
        if !(1..=100).contains(&self.top_k) {
            return Err(FieldError::new("top_k", format!("{} is not in 1..=100", self.top_k)));
        }
        Ok(())
    }
}

/// Whether one predicted grasp matches one ground-truth rectangle, and its IoU.
pub fn grasp_match(pred: &GraspRect, pred_angle: f64, gt: &GraspRect, cfg: &MetricConfig) -> (bool, f64) {
    let dtheta = angle_difference(pred_angle, gt.angle());
    if dtheta >= cfg.angle_threshold_deg.to_radians() {
        return (false, 0.0);
    }
    let v = iou(pred, gt, cfg.iou_mode);
    (v > cfg.iou_threshold, v)
}

/// What the metric found for one image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageResult {
    /// 0-based rank of the first predicted grasp that matches, if any within top-k.
    pub first_match_rank: Option<usize>,
    /// Best IoU of the top-1 grasp with any ground truth within the angle limit.
    pub top1_best_iou: f64,
    /// Number of predictions considered.
    pub predictions: usize,
    /// Number of ground-truth rectangles.
    pub ground_truth: usize,
}

impl ImageResult {
    /// Correct under the standard top-1 rule.
    pub fn top1(&self) -> bool {
        self.first_match_rank == Some(0)
    }
}

/// Scores the predictions of one image (best first) against its ground truth.
pub fn evaluate_image(preds: &[Grasp], gts: &[GraspRect], cfg: &MetricConfig) -> ImageResult {
    let mut first = None;
    let mut top1_best = 0.0f64;
    for (rank, p) in preds.iter().take(cfg.top_k.max(1)).enumerate() {
        let pr = p.to_rect();
        let mut hit = false;
        for gt in gts {
            let (m, v) = grasp_match(&pr, p.angle, gt, cfg);
            if rank == 0 {
                top1_best = top1_best.max(v);
            }
            if m {
                hit = true;
                if rank > 0 {
                    break;
                }
            }
        }
        if hit && first.is_none() {
            first = Some(rank);
            if rank > 0 {
                break;
            }
        }
    }
    ImageResult {
        first_match_rank: first,
        top1_best_iou: top1_best,
        predictions: preds.len(),
        ground_truth: gts.len(),
    }
}

/// Accuracy over a set of images.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricSummary {
    /// Images scored.
    pub images: usize,
    /// Images correct at top-1.
    pub correct_top1: usize,
    /// `correct_topk[k-1]`: images with a match within the k best grasps.
    pub correct_topk: Vec<usize>,
    /// Images with no predicted grasp at all (no quality peak; counted as wrong).
    #[serde(default)]
    pub no_grasp: usize,
}

impl MetricSummary {
    /// Summarises per-image results for ranks 1..=top_k.
    pub fn from_results(results: &[ImageResult], top_k: usize) -> Self {
        let k = top_k.max(1);
        let mut correct_topk = vec![0; k];
        for r in results {
            if let Some(rank) = r.first_match_rank {
                for c in correct_topk.iter_mut().skip(rank) {
                    *c += 1;
                }
            }
        }
        let no_grasp = results.iter().filter(|r| r.predictions == 0).count();
        MetricSummary { images: results.len(), correct_top1: correct_topk[0], correct_topk, no_grasp }
    }

    /// Share of the images with no predicted grasp, in `[0, 1]` (0 for no images).
    pub fn no_grasp_share(&self) -> f64 {
        ratio(self.no_grasp, self.images)
    }

    /// Top-1 accuracy in `[0, 1]` (0 for no images).
    pub fn top1(&self) -> f64 {
        ratio(self.correct_top1, self.images)
    }

    /// Top-k accuracy for `k` in `1..=top_k`.
    pub fn topk(&self, k: usize) -> f64 {
        let i = k.clamp(1, self.correct_topk.len()) - 1;
        ratio(self.correct_topk[i], self.images)
    }
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 {
        0.0
    } else {
        a as f64 / b as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn g(deg: f64) -> Grasp {
        Grasp { quality: 0.9, ..Grasp::new(100.0, 100.0, deg.to_radians(), 60.0, 30.0) }
    }

    #[test]
    fn a_31_degree_turn_is_a_miss_and_29_a_hit() {
        let gt = [Grasp::new(100.0, 100.0, 0.0, 60.0, 30.0).to_rect()];
        let cfg = MetricConfig::default();
        assert!(evaluate_image(&[g(29.0)], &gt, &cfg).top1());
        assert!(!evaluate_image(&[g(31.0)], &gt, &cfg).top1());
        assert!(evaluate_image(&[g(-29.0)], &gt, &cfg).top1());
        // 179° is 1° away from 0°.
        assert!(evaluate_image(&[g(179.0)], &gt, &cfg).top1());
    }

    #[test]
    fn no_prediction_is_wrong_and_far_is_wrong() {
        let gt = [Grasp::new(100.0, 100.0, 0.0, 60.0, 30.0).to_rect()];
        let cfg = MetricConfig::default();
        assert_eq!(evaluate_image(&[], &gt, &cfg).first_match_rank, None);
        let far = Grasp::new(300.0, 100.0, 0.0, 60.0, 30.0);
        assert!(!evaluate_image(&[far], &gt, &cfg).top1());
    }

    #[test]
    fn top_k_counts_later_ranks() {
        let gt = [Grasp::new(100.0, 100.0, 0.0, 60.0, 30.0).to_rect()];
        let cfg = MetricConfig::default();
        let far = Grasp::new(300.0, 100.0, 0.0, 60.0, 30.0);
        let r = evaluate_image(&[far, g(5.0)], &gt, &cfg);
        assert_eq!(r.first_match_rank, Some(1));
        let s = MetricSummary::from_results(&[r, evaluate_image(&[g(0.0)], &gt, &cfg)], 3);
        assert_eq!(s.correct_top1, 1);
        assert_eq!(s.topk(2), 1.0);
        assert_eq!(s.top1(), 0.5);
    }

    #[test]
    fn any_ground_truth_counts() {
        let gts = [
            Grasp::new(10.0, 10.0, 0.0, 60.0, 30.0).to_rect(),
            Grasp::new(100.0, 100.0, 1.0, 60.0, 30.0).to_rect(),
        ];
        let p = Grasp::new(100.0, 100.0, 1.05, 58.0, 29.0);
        assert!(evaluate_image(&[p], &gts, &MetricConfig::default()).top1());
    }
}
