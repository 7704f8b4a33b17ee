//! The held-out part of a split, scored once after training by the `best` checkpoint
//! (chosen on the validation part) and by the last weights, or a checkpoint scored as
//! it is on a run's held-out part (zero-shot transfer). Validation and these scores go
//! through the same `infer::validate`.

use super::{open_dataset, positions, resolve_split, Model, Run};
use crate::checkpoint::TrainState;
use crate::config::TrainConfig;
use crate::error::{LearnError, Result};
use crate::infer::{validate, ValReport};
use crate::run::{files, set_threads, Progress, Quiet};
use gtpcl_nets::Network;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;
use tch::Tensor;

/// The held-out images scored once after training by the `best` checkpoint (chosen on
/// the validation part) and by the last weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestReport {
    /// Held-out images.
    pub images: usize,
    /// `best.safetensors` (absent when no epoch was validated).
    pub best: Option<TestScore>,
    /// The weights at the end of training.
    pub last: TestScore,
    /// The chosen checkpoint (`best`, else the last weights) with the test-time transforms of
    /// `eval.tta` averaged, when it asks for them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tta: Option<TestScore>,
    /// The validation part (which chose `best`) scored by `best` with `eval.tta`'s
    /// transforms, when it asks for them; against the report's `best` (the same part, one
    /// plain pass) it decides whether to keep them, without the held-out images.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation_tta: Option<TestScore>,
}

/// Accuracy on the held-out images.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestScore {
    /// Epoch of the weights (0-based).
    pub epoch: u64,
    /// The weights are the run's starting weights (`best` when no epoch beat them).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub start: bool,
    /// Top-1 … top-k accuracy.
    pub topk: Vec<f64>,
    /// Share of images without any predicted grasp.
    pub no_grasp: f64,
    /// Top-1 if the strongest quality peak is always taken (no 0.2 threshold): a
    /// diagnostic, not the metric.
    #[serde(default)]
    pub strongest_peak_top1: f64,
    /// Per image: id and the rank of the first matching grasp (`None`: no match).
    pub images: Vec<(String, Option<usize>)>,
}

impl TestScore {
    /// Top-1 accuracy.
    pub fn top1(&self) -> f64 {
        self.topk.first().copied().unwrap_or(0.0)
    }

    pub(super) fn of(v: &ValReport, epoch: u64, top_k: usize) -> Self {
        TestScore {
            epoch,
            start: false,
            topk: (1..=top_k.max(1)).map(|k| v.summary().topk(k)).collect(),
            no_grasp: v.summary().no_grasp_share(),
            strongest_peak_top1: v.strongest_peak_top1(),
            images: v.report.images.iter().map(|i| (i.id.clone(), i.result.first_match_rank)).collect(),
        }
    }
}

pub(super) fn score(
    run: &Run,
    net: &Network,
    idx: &[usize],
    progress: &mut dyn Progress,
) -> Result<ValReport> {
    score_with(run, net, idx, crate::tta::Tta::Off, progress)
}

/// [`score`] with the maps averaged over `tta`'s transforms.
fn score_with(
    run: &Run,
    net: &Network,
    idx: &[usize],
    tta: crate::tta::Tta,
    progress: &mut dyn Progress,
) -> Result<ValReport> {
    let total = idx.len();
    let (p, device) = (run.cfg.runtime.precision, run.device);
    let once =
        |x: &Tensor| gtpcl_nets::precision::with_precision(p, device, || net.forward_t(x, false).float());
    let forward = |x: &Tensor| crate::tta::forward_tta(&once, x, tta);
    let o = &run.cfg.optim;
    validate(
        &forward,
        &run.ds,
        idx,
        &run.cfg.data.pipeline(run.cfg.seed, false),
        &run.cfg.eval,
        Some(o.loss()),
        false,
        run.device,
        run.cfg.runtime.workers,
        &mut |done| progress.validating(done, total),
    )
}

/// Checks that the model of `card` (read from `checkpoint`) takes the views of `cfg`.
pub(super) fn check_card(
    card: &crate::checkpoint::ModelCard,
    cfg: &TrainConfig,
    checkpoint: &Path,
) -> Result<()> {
    if card.modality != cfg.data.modality || card.input_size != cfg.data.size {
        return Err(LearnError::checkpoint(
            checkpoint,
            format!(
                "was trained on {} at {}², the run wants {} at {}²",
                card.modality.name(),
                card.input_size,
                cfg.data.modality.name(),
                cfg.data.size
            ),
        ));
    }
    if card.level_depth != cfg.data.level_depth {
        let says = |on: bool| if on { "levelled out of" } else { "left in" };
        return Err(LearnError::checkpoint(
            checkpoint,
            format!(
                "learned with the table {} its depth, and the run has it {} (data.level_depth = {})",
                says(card.level_depth),
                says(cfg.data.level_depth),
                cfg.data.level_depth
            ),
        ));
    }
    Ok(())
}

/// Scores `checkpoint` as it is, without training, on the held-out part of `cfg`'s
/// split (e.g. a model trained on synthetic scenes only, on real images: zero-shot
/// transfer). The report's `best` and `last` are the same score, epoch 0.
pub fn score_checkpoint(cfg: &TrainConfig, checkpoint: &Path) -> Result<TestReport> {
    cfg.validate()?;
    set_threads(cfg.runtime.threads);
    let device = cfg.runtime.device.resolve()?;
    let ds = open_dataset(cfg)?;
    let split = resolve_split(&ds, cfg)?;
    let test_idx = positions(&ds, &split.test)?;
    let p = crate::infer::Predictor::load(checkpoint, device)?;
    check_card(&p.card, cfg, checkpoint)?;
    let run = Run {
        cfg: cfg.clone(),
        dir: checkpoint.parent().unwrap_or(Path::new(".")).to_path_buf(),
        ds: Arc::new(ds),
        split,
        train_idx: Vec::new(),
        val_idx: Vec::new(),
        test_idx,
        device,
    };
    let v = score(&run, &p.net, &run.test_idx, &mut Quiet)?;
    let s = TestScore::of(&v, 0, cfg.eval.metric.top_k);
    let tta = with_tta(&run, &p.net, 0, &mut Quiet)?;
    Ok(TestReport { images: run.test_idx.len(), best: Some(s.clone()), last: s, tta, validation_tta: None })
}

/// Scores the held-out images with `best.safetensors` and with the final weights.
pub(super) fn score_test(
    run: &Run,
    model: &Model,
    state: &TrainState,
    progress: &mut dyn Progress,
) -> Result<TestReport> {
    let k = run.cfg.eval.metric.top_k;
    let last_epoch = state.epoch.saturating_sub(1);
    let last = TestScore::of(&score(run, &model.net, &run.test_idx, progress)?, last_epoch, k);
    let (best, tta, validation_tta) = match state.best {
        Some((_, epoch)) => {
            let p = crate::infer::Predictor::load(&run.dir.join(files::BEST), run.device)?;
            let s = TestScore::of(&score(run, &p.net, &run.test_idx, progress)?, epoch, k);
            let val = if run.cfg.eval.tta.is_off() || run.val_idx.is_empty() {
                None
            } else {
                let v = score_with(run, &p.net, &run.val_idx, run.cfg.eval.tta, progress)?;
                Some(TestScore::of(&v, epoch, k))
            };
            (
                Some(TestScore { start: state.best_is_start, ..s }),
                with_tta(run, &p.net, epoch, progress)?,
                val,
            )
        }
        None => (None, with_tta(run, &model.net, last_epoch, progress)?, None),
    };
    Ok(TestReport { images: run.test_idx.len(), best, last, tta, validation_tta })
}

/// The held-out score of `net` with `eval.tta`'s transforms, when the config asks for them.
fn with_tta(run: &Run, net: &Network, epoch: u64, progress: &mut dyn Progress) -> Result<Option<TestScore>> {
    let tta = run.cfg.eval.tta;
    if tta.is_off() {
        return Ok(None);
    }
    let v = score_with(run, net, &run.test_idx, tta, progress)?;
    Ok(Some(TestScore::of(&v, epoch, run.cfg.eval.metric.top_k)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_is_scored_only_on_views_framed_as_it_learned() {
        let mut cfg = TrainConfig::new("d".into());
        let mut card = crate::checkpoint::ModelCard::untrained(cfg.network.clone(), 0, cfg.data.size, "d");
        check_card(&card, &cfg, Path::new("m.safetensors")).unwrap();
        card.level_depth = true;
        let e = check_card(&card, &cfg, Path::new("m.safetensors")).unwrap_err().to_string();
        assert!(e.contains("m.safetensors") && e.contains("data.level_depth = false"), "{e}");
        cfg.data.level_depth = true;
        check_card(&card, &cfg, Path::new("m.safetensors")).unwrap();
    }
}
