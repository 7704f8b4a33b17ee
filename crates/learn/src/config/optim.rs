//! The loss and optimiser settings and the named training recipes: Adam, the Huber loss
//! and its per-map weights, warm-up and decay of the learning rate, initialisation.

use gtpcl_nets::loss::{LossConfig, LossPixels};
use serde::{Deserialize, Serialize};

/// Loss and Adam (SPEC §5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimConfig {
    /// Learning rate (1e-4).
    pub lr: f64,
    /// Batch size (16).
    pub batch_size: usize,
    /// Adam β1 (0.9).
    pub beta1: f64,
    /// Adam β2 (0.999).
    pub beta2: f64,
    /// Adam ε (1e-8).
    pub eps: f64,
    /// L2 weight decay added to the gradient (0).
    pub weight_decay: f64,
    /// δ of the Huber loss (1: smooth-L1).
    pub huber_delta: f64,
    /// Weights of the quality, cos 2θ, sin 2θ and width losses in the sum (1, 1, 1, 1).
    pub map_weights: [f64; 4],
    /// Which pixels the loss reads: every pixel (SPEC §5), or balanced for sparse labels
    /// (quality over the labelled pixels and a down-weighted background, angle and width
    /// over the labelled pixels only; `gtpcl_nets::loss`).
    pub loss_pixels: LossPixels,
    /// Steps of linear learning-rate warm-up from lr/warmup to lr (0: none).
    pub warmup_steps: u64,
    /// Or a warm-up over this share of the run's progress (its steps or its minutes,
    /// whichever ends it first), from lr/100 (0: none). A time-budgeted run does not know
    /// its steps in advance, and arms that step at different rates warm up alike.
    pub warmup_share: f64,
    /// Learning-rate decay after the warm-up.
    pub decay: LrDecay,
    /// Learning rate at the end of a cosine decay, as a share of `lr` (0.01).
    pub min_lr_ratio: f64,
    /// How the weights start (before any strategy loads some).
    pub init: Init,
}

impl Default for OptimConfig {
    fn default() -> Self {
        OptimConfig {
            lr: 1e-4,
            batch_size: 16,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
            huber_delta: 1.0,
            map_weights: [1.0; 4],
            loss_pixels: LossPixels::All,
            warmup_steps: 0,
            warmup_share: 0.0,
            decay: LrDecay::Constant,
            min_lr_ratio: 0.01,
            init: Init::Default,
        }
    }
}

/// Learning-rate decay.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LrDecay {
    /// The paper's: constant.
    #[default]
    Constant,
    /// Half a cosine from lr to lr·min_lr_ratio over the run (its step budget, epochs or
    /// minutes, whichever ends it first).
    Cosine,
}

/// Weight initialisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Init {
    /// libtorch's layer defaults (PyTorch's: Kaiming-uniform with a = √5), as the
    /// reference baselines start.
    #[default]
    Default,
    /// As transformer detectors start (PVT / Shunted Transformer `_init_weights`):
    /// linear weights truncated-normal σ 0.02 with zero bias, convolutions normal with
    /// σ = √(2 / fan-out) and zero bias, norms one and zero.
    TruncNormal,
}

/// A named learning-rate schedule and initialisation (`--schedule`): the paper's, or the
/// tuned one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum LrSchedule {
    /// SPEC §5 as written: constant learning rate, default initialisation.
    Paper,
    /// Warm-up over the first 10% of the run and cosine decay, truncated-normal init.
    Tuned,
}

impl LrSchedule {
    /// Sets the schedule's fields of `o` (`gt`: whether the network is GT — the baselines
    /// keep their reference initialisation).
    pub fn apply(self, o: &mut OptimConfig, gt: bool) {
        o.warmup_steps = 0;
        match self {
            LrSchedule::Paper => {
                o.warmup_share = 0.0;
                o.decay = LrDecay::Constant;
                o.init = Init::Default;
            }
            LrSchedule::Tuned => {
                o.warmup_share = 0.1;
                o.decay = LrDecay::Cosine;
                o.init = if gt { Init::TruncNormal } else { Init::Default };
            }
        }
    }
}

impl OptimConfig {
    /// Rejects impossible values, naming the field (`optim.…`); training and PCL share it.
    pub fn validate(&self) -> crate::error::Result<()> {
        let bad = |f: &str, m: String| Err(crate::error::LearnError::config(f, m));
        let o = self;
        if !(o.lr.is_finite() && o.lr > 0.0) {
            return bad("optim.lr", format!("{} must be a positive number", o.lr));
        }
        if o.batch_size == 0 {
            return bad("optim.batch_size", "must be at least 1".into());
        }
        for (f, v) in [("optim.beta1", o.beta1), ("optim.beta2", o.beta2)] {
            if !(0.0..1.0).contains(&v) {
                return bad(f, format!("{v} is not in [0, 1)"));
            }
        }
        if !(o.eps.is_finite() && o.eps > 0.0) {
            return bad("optim.eps", format!("{} must be positive", o.eps));
        }
        if !(o.weight_decay.is_finite() && o.weight_decay >= 0.0) {
            return bad("optim.weight_decay", format!("{} must be ≥ 0", o.weight_decay));
        }
        if !(o.huber_delta.is_finite() && o.huber_delta > 0.0) {
            return bad("optim.huber_delta", format!("{} must be positive", o.huber_delta));
        }
        if o.map_weights.iter().any(|w| !(w.is_finite() && *w >= 0.0))
            || o.map_weights.iter().all(|w| *w == 0.0)
        {
            return bad("optim.map_weights", format!("{:?} must be ≥ 0, finite, not all 0", o.map_weights));
        }
        if let LossPixels::Balanced { background_per_positive: r } = o.loss_pixels {
            if !(r.is_finite() && r > 0.0) {
                return bad("optim.loss_pixels.background_per_positive", format!("{r} must be positive"));
            }
        }
        if !(o.warmup_share.is_finite() && (0.0..1.0).contains(&o.warmup_share)) {
            return bad("optim.warmup_share", format!("{} is not in [0, 1)", o.warmup_share));
        }
        if !(o.min_lr_ratio.is_finite() && (0.0..=1.0).contains(&o.min_lr_ratio)) {
            return bad("optim.min_lr_ratio", format!("{} is not in [0, 1]", o.min_lr_ratio));
        }
        Ok(())
    }

    /// The loss these settings describe (training and validation read the same).
    pub fn loss(&self) -> LossConfig {
        LossConfig { delta: self.huber_delta, weights: self.map_weights, pixels: self.loss_pixels }
    }

    /// The learning rate of step `step` (0-based) at `progress` ∈ [0, 1] of the run.
    pub fn lr_at(&self, step: u64, progress: f64) -> f64 {
        let warm = if self.warmup_steps > 0 && step < self.warmup_steps {
            (step + 1) as f64 / self.warmup_steps as f64
        } else if self.warmup_share > 0.0 {
            (progress / self.warmup_share).clamp(0.01, 1.0)
        } else {
            1.0
        };
        let decay = match self.decay {
            LrDecay::Constant => 1.0,
            LrDecay::Cosine => {
                let p = progress.clamp(0.0, 1.0);
                self.min_lr_ratio + (1.0 - self.min_lr_ratio) * 0.5 * (1.0 + (std::f64::consts::PI * p).cos())
            }
        };
        self.lr * warm * decay
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warm_up_and_cosine_decay() {
        let mut o = OptimConfig { lr: 1.0, ..Default::default() };
        assert_eq!(o.lr_at(0, 0.0), 1.0);
        assert_eq!(o.lr_at(500, 0.7), 1.0, "the paper's lr is constant");
        LrSchedule::Tuned.apply(&mut o, true);
        assert_eq!(o.init, Init::TruncNormal);
        assert!((o.lr_at(0, 0.0) - 0.01).abs() < 1e-12, "warm-up starts at lr / 100");
        let cos = |p: f64| 0.01 + 0.99 * 0.5 * (1.0 + (p * std::f64::consts::PI).cos());
        assert!((o.lr_at(7, 0.05) - 0.5 * cos(0.05)).abs() < 1e-12);
        assert!((o.lr_at(19, 0.1) - cos(0.1)).abs() < 1e-12);
        assert!((o.lr_at(100, 0.5) - 0.505).abs() < 1e-12);
        assert!((o.lr_at(199, 1.0) - 0.01).abs() < 1e-12);
        // Warm-up by steps, when given.
        let s = OptimConfig { lr: 1.0, warmup_steps: 20, ..Default::default() };
        assert!((s.lr_at(0, 0.0) - 0.05).abs() < 1e-12 && s.lr_at(20, 0.0) == 1.0);
        LrSchedule::Paper.apply(&mut o, true);
        assert_eq!(o.lr_at(3, 0.9), 1.0);
        let mut b = OptimConfig::default();
        LrSchedule::Tuned.apply(&mut b, false);
        assert_eq!(b.init, Init::Default, "the baselines keep their reference init");
    }
}
