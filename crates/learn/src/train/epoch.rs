//! The epochs: the schedule's clock, one optimisation step, and an epoch's batches
//! followed by its end (validation, the epoch row, `best` / `last`, metrics, curves).

use super::report::curves;
use super::session::Session;
use super::{lower, Model, Run};
use crate::checkpoint::TrainState;
use crate::config::TrainConfig;
use crate::error::{LearnError, Result};
use crate::infer::{input_tensor, ValReport};
use crate::loader::{batches, epoch_order, BatchData, Loader};
use crate::run::{
    files, ms, write_file, write_metrics, EpochRow, MetricRow, PhaseMs, Progress, StartRow, StepRow,
};
use gtpcl_data::sparse::keyed_seed;
use gtpcl_nets::loss::grasp_loss;
use gtpcl_nets::precision::with_precision;
use std::time::Instant;
use tch::Tensor;

/// Where the run stands against its step and wall-clock budgets. Training seconds
/// accumulate over invocations (the state's `seconds` when this one started).
pub(super) struct Clock {
    /// Steps the schedule allows in all (epochs × steps per epoch, capped by `max_steps`).
    pub total_steps: u64,
    budget_s: Option<f64>,
    max_steps: Option<u64>,
    seconds_before: f64,
    started: Instant,
}

impl Clock {
    /// The clock of `cfg`'s schedule for `train_images` images, from `state`.
    pub fn start(cfg: &TrainConfig, train_images: usize, state: &TrainState) -> Clock {
        let s = &cfg.schedule;
        let steps_per_epoch = train_images.div_ceil(cfg.optim.batch_size) as u64;
        Clock {
            total_steps: s.max_steps.unwrap_or(u64::MAX).min(s.epochs.saturating_mul(steps_per_epoch)).max(1),
            budget_s: s.max_minutes.map(|m| m * 60.0),
            max_steps: s.max_steps,
            seconds_before: state.seconds,
            started: Instant::now(),
        }
    }

    /// Training seconds over every invocation.
    pub fn elapsed(&self) -> f64 {
        self.seconds_before + self.started.elapsed().as_secs_f64()
    }

    /// Seconds left of the wall-clock budget, if there is one.
    pub fn budget_left(&self) -> Option<f64> {
        self.budget_s.map(|b| b - self.elapsed())
    }

    /// Whether the budgets were used up before this invocation started (by the steps
    /// and seconds of the run so far): then it makes no step. Otherwise it makes at
    /// least one, however short the minutes budget and however loaded the machine.
    pub fn spent_before_start(&self, state: &TrainState) -> bool {
        self.spent_at(state, self.seconds_before)
    }

    /// Whether the step budget is used up or the time is out.
    pub fn should_stop(&self, state: &TrainState) -> bool {
        self.spent_at(state, self.elapsed())
    }

    fn spent_at(&self, state: &TrainState, seconds: f64) -> bool {
        self.max_steps.is_some_and(|m| state.step >= m) || self.budget_s.is_some_and(|b| seconds >= b)
    }

    /// How far through the run `step` is, by steps or by time, whichever is further
    /// (the learning-rate schedule's position).
    fn share(&self, step: u64) -> f64 {
        (step as f64 / self.total_steps as f64)
            .max(self.budget_s.map_or(0.0, |b| self.elapsed() / b))
            .min(1.0)
    }
}

/// One optimisation step on batch `b` at schedule position `share`: the loss value and
/// the times of forward, backward and Adam. A non-finite loss stops the run.
pub(super) fn step(
    run: &Run,
    model: &mut Model,
    state: &TrainState,
    b: &BatchData,
    share: f64,
) -> Result<(f64, PhaseMs)> {
    let cfg = &run.cfg;
    let mut ph = PhaseMs::default();
    let tf = Instant::now();
    tch::manual_seed(keyed_seed(cfg.seed, &format!("step#{}", state.step)) as i64);
    let x = input_tensor(b, cfg.data.modality.channels(), cfg.data.size, run.device);
    let shape = [b.len as i64, 1, cfg.data.size as i64, cfg.data.size as i64];
    let targets = b.targets.each_ref().map(|t| Tensor::from_slice(t).view(shape).to_device(run.device));
    model.adam.set_lr(cfg.optim.lr_at(state.step, share));
    // bf16 autocast (when asked) covers the forward; the loss is taken on fp32 maps.
    let out = with_precision(cfg.runtime.precision, run.device, || model.forward_train(&x).float());
    let loss = grasp_loss(&out, &targets, &cfg.optim.loss());
    let value = loss.double_value(&[]);
    if !value.is_finite() {
        return Err(LearnError::NonFinite { value, step: state.step + 1, epoch: state.epoch });
    }
    ph.forward = ms(tf);
    let tb = Instant::now();
    model.adam.zero_grad();
    loss.backward();
    ph.backward = ms(tb);
    let to = Instant::now();
    model.adam.step();
    ph.optimizer = ms(to);
    Ok((value, ph))
}

/// The rest of the current epoch (from the state's batch, so a resumed epoch goes on
/// where it stopped), then its end. Returns whether the run stops here.
pub(super) fn run_epoch(se: &mut Session, clock: &Clock, progress: &mut dyn Progress) -> Result<bool> {
    let cfg = se.run.cfg.clone();
    let s = &cfg.schedule;
    let bs = cfg.optim.batch_size;
    let epoch = se.state.epoch;
    let order: Vec<usize> = epoch_order(se.run.train_idx.len(), cfg.seed, epoch)
        .into_iter()
        .map(|i| se.run.train_idx[i])
        .collect();
    let all = batches(&order, bs, false);
    let n_batches = all.len() as u64;
    let remaining: Vec<Vec<usize>> = all.into_iter().skip(se.state.batch as usize).collect();
    progress.epoch_start(epoch, s.epochs, n_batches, se.state.batch, bs);
    let pipeline = cfg.data.pipeline(cfg.seed, true);
    let mut loader = Loader::spawn(
        se.run.ds.clone(),
        remaining,
        pipeline,
        epoch,
        true,
        cfg.runtime.workers,
        cfg.runtime.prefetch,
    );
    let te = Instant::now();
    let (mut images, mut phases, mut steps_here) = (0usize, PhaseMs::default(), 0u64);
    let mut stop = false;
    loop {
        let tw = Instant::now();
        let Some(b) = loader.next() else { break };
        let b = b?;
        let data = ms(tw);
        images += b.len;
        let (value, mut ph) = step(&se.run, &mut se.model, &se.state, &b, clock.share(se.state.step))?;
        ph.data = data;
        phases.add(&ph);
        steps_here += 1;
        let st = &mut se.state;
        st.step += 1;
        st.batch += 1;
        st.epoch_loss.0 += value;
        st.epoch_loss.1 += 1;
        progress.step(value);
        if st.step.is_multiple_of(s.log_every) {
            let lr = Some(se.model.adam.lr());
            se.rows.push(MetricRow::Step(StepRow { epoch, step: st.step, loss: value, lr, momentum: None }));
        }
        stop = clock.should_stop(&se.state);
        if stop {
            break;
        }
        if s.checkpoint_every.is_some_and(|k| se.state.step.is_multiple_of(k)) && se.state.batch < n_batches {
            write_metrics(&se.metrics_path, &se.rows)?;
            se.state.seconds = clock.elapsed();
            se.run.save(&se.model, files::LAST, &se.state, None)?;
        }
    }
    let stats = EpochStats {
        images_per_s: images as f64 / te.elapsed().as_secs_f64().max(1e-9),
        phases: phases.mean(steps_here),
        last: stop || epoch + 1 == s.epochs,
    };
    end_epoch(se, stats, clock, progress)?;
    Ok(stop)
}

/// What an epoch's batches measured.
struct EpochStats {
    images_per_s: f64,
    phases: PhaseMs,
    /// The run's last epoch (validation runs whatever `eval.every` says).
    last: bool,
}

/// Validation (every `eval.every` epochs and at the last), the epoch row, `best` when
/// validation improved, `last`, `metrics.jsonl` and `curves.png`.
fn end_epoch(se: &mut Session, stats: EpochStats, clock: &Clock, progress: &mut dyn Progress) -> Result<()> {
    let Session { run, model, state, rows, metrics_path, .. } = se;
    let cfg = &run.cfg;
    let epoch = state.epoch;
    let val: Option<ValReport> = if (epoch + 1).is_multiple_of(cfg.eval.every) || stats.last {
        Some(super::heldout::score(run, &model.net, &run.val_idx, progress)?)
    } else {
        None
    };
    let val_top1 = val.as_ref().map(|v| v.summary().top1());
    let val_loss = val.as_ref().and_then(|v| v.loss);
    let row = EpochRow {
        epoch,
        step: state.step,
        train_loss: state.epoch_loss.0 / state.epoch_loss.1.max(1) as f64,
        val_top1,
        val_strongest_peak: val.as_ref().map(|v| v.strongest_peak_top1()),
        val_loss,
        val_topk: val
            .as_ref()
            .map(|v| (1..=cfg.eval.metric.top_k.max(1)).map(|k| v.summary().topk(k)).collect()),
        images_per_s: stats.images_per_s,
        phase_ms: stats.phases,
    };
    state.epoch += 1;
    state.batch = 0;
    state.epoch_loss = (0.0, 0);
    // Higher validation top-1 wins; equal accuracy (common on a few images) goes to the
    // lower validation loss.
    let improved = match (val_top1, state.best) {
        (Some(a), None) => Some(a),
        (Some(a), Some((b, _))) if a > b => Some(a),
        (Some(a), Some((b, _))) if a == b && lower(val_loss, state.best_loss) => Some(a),
        _ => None,
    };
    state.seconds = clock.elapsed();
    if let Some(a) = improved {
        state.best = Some((a, epoch));
        state.best_loss = val_loss;
        state.best_is_start = false;
        save_best(run, model, state, a)?;
    }
    progress.epoch_end(&row);
    rows.push(MetricRow::Epoch(row));
    write_metrics(metrics_path, rows)?;
    run.save(model, files::LAST, state, val_top1)?;
    gtpcl_data::io::save_rgb_png(
        &run.dir.join(files::CURVES),
        &curves(rows, cfg.strategy.label(&cfg.network))?,
    )?;
    Ok(())
}

/// Saves `best` and its model card.
fn save_best(run: &Run, model: &Model, state: &TrainState, top1: f64) -> Result<()> {
    let card = run.save(model, files::BEST, state, Some(top1))?;
    write_file(
        &run.dir.join(files::CARD),
        serde_json::to_string_pretty(&card).expect("serialises").as_bytes(),
    )
}

/// Validates the starting weights of a fresh run before its first step: they become
/// `best` (and `last`, a resume point), so an epoch must beat them on validation to
/// replace them. The row goes to `metrics.jsonl`.
pub(super) fn validate_start(se: &mut Session, clock: &Clock, progress: &mut dyn Progress) -> Result<()> {
    let Session { run, model, state, rows, metrics_path, .. } = se;
    let v = super::heldout::score(run, &model.net, &run.val_idx, progress)?;
    let row = StartRow {
        val_top1: v.summary().top1(),
        val_strongest_peak: v.strongest_peak_top1(),
        val_loss: v.loss,
    };
    state.best = Some((row.val_top1, 0));
    state.best_loss = row.val_loss;
    state.best_is_start = true;
    state.seconds = clock.elapsed();
    save_best(run, model, state, row.val_top1)?;
    progress.start_validated(&row);
    rows.push(MetricRow::Start(row));
    write_metrics(metrics_path, rows)?;
    run.save(model, files::LAST, state, state.best.map(|b| b.0))?;
    Ok(())
}
