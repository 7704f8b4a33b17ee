//! Supervised training (SPEC §5): the sum over the four maps of the mean Huber loss,
//! Adam, batches from worker threads, validation by the rectangle metric each epoch,
//! `best` / `last` checkpoints written atomically, exact resume, and a NaN guard.
//!
//! A run folder holds `config.json` (resolved config), `metrics.jsonl` (one JSON object
//! per logged step and per epoch), `last.safetensors`, `best.safetensors`,
//! `model_card.json` (of `best`), `curves.png` and `report.json`.
//!
//! Determinism: parameters are initialised after `manual_seed(seed)`; the epoch order,
//! augmentation and sparse subsets are keyed by the seed; dropout's generator is
//! re-seeded per step from (seed, step). So on the CPU with a fixed thread count, a run
//! killed and resumed from `last` logs the same numbers as one that was never stopped.

mod heldout;
mod report;

use crate::adam::Adam;
use crate::checkpoint::{self, CardData, CardMetric, ModelCard, TrainState};
use crate::config::{Init, Strategy, TrainConfig};
use crate::error::{LearnError, Result};
use crate::infer::{input_tensor, ValReport};
use crate::loader::{batches, epoch_order, Loader};
use crate::run::{files, EpochRow, MetricRow, PhaseMs, Progress, StepRow};
use crate::run::{ms, prepare_dir, read_metrics, set_threads, write_file, write_metrics};
use gtpcl_data::sparse::keyed_seed;
use gtpcl_data::split::{make_split, with_validation, Split};
use gtpcl_data::{Dataset, ScanOptions};
use gtpcl_nets::gt::is_encoder_var;
use gtpcl_nets::loss::grasp_loss;
use gtpcl_nets::precision::with_precision;
use gtpcl_nets::{GraspOutput, Network};
use heldout::{score, score_test};
pub use heldout::{score_checkpoint, TestReport, TestScore};
pub use report::curves;
use report::report_markdown;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;
use tch::{nn, Device, Kind, Tensor};

/// What a finished run reports.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainReport {
    /// Run folder.
    pub dir: PathBuf,
    /// Strategy name.
    pub strategy: String,
    /// Epochs done.
    pub epochs: u64,
    /// Steps done.
    pub steps: u64,
    /// Best validation top-1 and its epoch.
    pub best: Option<(f64, u64)>,
    /// The last epoch's row.
    pub last: Option<EpochRow>,
    /// Training images and validation images.
    pub images: (usize, usize),
    /// Wall-clock seconds of this invocation.
    pub seconds: f64,
    /// Training wall-clock seconds over every invocation.
    #[serde(default)]
    pub train_seconds: f64,
    /// The held-out part scored after training, when model selection had a validation
    /// part of its own.
    #[serde(default)]
    pub test: Option<TestReport>,
}

/// Whether validation loss `a` is lower than `b` (a missing loss never wins).
fn lower(a: Option<f64>, b: Option<f64>) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => a < b,
        (Some(_), None) => true,
        _ => false,
    }
}

/// Opens the dataset of a config.
pub fn open_dataset(cfg: &TrainConfig) -> Result<Dataset> {
    Ok(Dataset::open(
        &cfg.data.dir,
        ScanOptions {
            format: cfg.data.format,
            jacquard_depth: cfg.data.jacquard_depth,
            regrad: cfg.data.regrad.clone(),
        },
    )?)
}

/// The split of a config: its split file, or made from its split kind. Train and eval
/// share this function.
/// With `data.val_fraction`, a validation part is carved out of the training images
/// (seeded by the run's seed) unless the split file already has one.
pub fn resolve_split(ds: &Dataset, cfg: &TrainConfig) -> Result<Split> {
    let items: Vec<_> = ds.split_items();
    let split = match &cfg.data.split_file {
        Some(p) => {
            let known: HashSet<&str> = ds.samples.iter().map(|s| s.id.as_str()).collect();
            Split::load(p, &known)?
        }
        None => make_split(&items, cfg.data.split)?,
    };
    match cfg.data.val_fraction {
        Some(f) if split.val.is_empty() => Ok(with_validation(split, &items, f, cfg.seed)
            .map_err(|e| LearnError::config("data.val_fraction", e.to_string()))?),
        _ => Ok(split),
    }
}

/// Dataset positions of split ids.
pub fn positions(ds: &Dataset, ids: &[String]) -> Result<Vec<usize>> {
    ids.iter()
        .map(|id| {
            ds.index_of(id).ok_or_else(|| LearnError::config("data.split_file", format!("unknown id `{id}`")))
        })
        .collect()
}

/// A network and its optimiser, set up by a strategy.
pub struct Model {
    /// The weights.
    pub vs: nn::VarStore,
    /// The network.
    pub net: Network,
    /// Adam over the trainable parameters.
    pub adam: Adam,
    /// Whether the encoder is frozen.
    pub frozen: bool,
    /// Trainable parameters of the whole network.
    pub parameters: i64,
}

impl Model {
    /// Builds the network (after seeding), applies the strategy, makes the optimiser.
    pub fn new(cfg: &TrainConfig, device: Device) -> Result<Self> {
        tch::manual_seed(keyed_seed(cfg.seed, "init") as i64);
        let mut vs = nn::VarStore::new(device);
        let net = Network::new(&vs.root(), &cfg.network)?;
        if cfg.optim.init == Init::TruncNormal {
            gtpcl_nets::init::transformer_init(&vs);
        }
        let parameters: i64 = vs.trainable_variables().iter().map(|t| t.numel() as i64).sum();
        if let Some(weights) = cfg.strategy.start() {
            let tensors: HashMap<String, Tensor> = checkpoint::load_tensors(weights)?
                .into_iter()
                .filter(|(k, _)| !k.starts_with("optimizer."))
                .collect();
            gtpcl_nets::weights::load_map(&mut vs, tensors, &weights.display().to_string())?;
        }
        if let Some(path) = cfg.strategy.encoder() {
            let tensors = checkpoint::load_tensors(path)?;
            let n = gtpcl_nets::weights::load_matching(
                &mut vs,
                &tensors,
                &path.display().to_string(),
                &is_encoder_var,
            )?;
            if n == 0 {
                return Err(LearnError::config("strategy.encoder", "the network has no encoder variables"));
            }
        }
        let frozen = matches!(cfg.strategy, Strategy::Frozen { .. });
        let mut params = Vec::new();
        for (name, t) in vs.variables() {
            if !t.requires_grad() {
                continue;
            }
            if frozen && is_encoder_var(&name) {
                let _ = t.set_requires_grad(false);
                continue;
            }
            params.push((name, t));
        }
        let adam = Adam::new(params, cfg.optim);
        Ok(Model { vs, net, adam, frozen, parameters })
    }

    /// The training-mode forward (the frozen encoder runs without gradients).
    pub fn forward_train(&self, x: &Tensor) -> GraspOutput {
        match (self.frozen, self.net.as_gt()) {
            (true, Some(gt)) => gt.forward_frozen_encoder(x, true),
            _ => self.net.forward_t(x, true),
        }
    }

    /// Every tensor to save: the network's variables and the optimiser's moments.
    pub fn tensors(&self) -> Vec<(String, Tensor)> {
        let mut v: Vec<(String, Tensor)> = self.vs.variables().into_iter().collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v.extend(self.adam.state());
        v
    }

    /// Restores weights and optimiser from a checkpoint.
    pub fn restore(&mut self, ck: &checkpoint::Checkpoint) -> Result<()> {
        gtpcl_nets::weights::load_map(&mut self.vs, ck.weights(), &ck.path.display().to_string())?;
        self.adam.restore(ck.state.step, &ck.tensors).map_err(|m| LearnError::checkpoint(&ck.path, m))
    }
}

/// How a run starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// A new run; `force` replaces an existing run folder.
    Fresh {
        /// Replace an existing run.
        force: bool,
    },
    /// Continue the run in the folder from its `last` checkpoint.
    Resume,
}

struct Run {
    cfg: TrainConfig,
    dir: PathBuf,
    ds: Arc<Dataset>,
    split: Split,
    train_idx: Vec<usize>,
    val_idx: Vec<usize>,
    test_idx: Vec<usize>,
    device: Device,
}

impl Run {
    fn card(&self, model: &Model, val_top1: Option<f64>, epoch: u64) -> ModelCard {
        let c = &self.cfg;
        ModelCard {
            gtpcl_version: env!("CARGO_PKG_VERSION").to_string(),
            network: c.network.clone(),
            parameters: model.parameters,
            strategy: c.strategy.label(&c.network).to_string(),
            modality: c.data.modality,
            input_size: c.data.size,
            framing: self.ds.format.framing(),
            normalisation: checkpoint::NORMALISATION.to_string(),
            data: CardData {
                dir: c.data.dir.clone(),
                format: self.ds.format,
                train_images: self.train_idx.len(),
                val_images: self.val_idx.len(),
                label_ratio: c.data.label_ratio,
                split: serde_json::to_value(self.split.kind).expect("serialises"),
            },
            metric: CardMetric { config: c.eval.metric, val_top1, epoch },
            source: None,
        }
    }

    fn save(&self, model: &Model, name: &str, state: &TrainState, val: Option<f64>) -> Result<ModelCard> {
        let card = self.card(model, val, state.epoch);
        checkpoint::save(&self.dir.join(name), &self.cfg, &card, state, &model.tensors())?;
        Ok(card)
    }
}

/// Trains a model as `cfg` says in `dir`, fresh or resumed. On resume the run's own
/// config is used, but for `cfg.runtime` (threads, workers, device may differ).
pub fn train(
    cfg: &TrainConfig,
    dir: &Path,
    start: Start,
    progress: &mut dyn Progress,
) -> Result<TrainReport> {
    let t0 = Instant::now();
    let resumed = match start {
        Start::Fresh { force } => {
            cfg.validate()?; // before the folder is touched
            prepare_dir(dir, force)?;
            None
        }
        Start::Resume => {
            let path = dir.join(files::LAST);
            if !path.exists() {
                return Err(LearnError::checkpoint(
                    &path,
                    "not found: nothing to resume (start the run without --resume)",
                ));
            }
            Some(checkpoint::load(&path)?)
        }
    };
    let cfg = match &resumed {
        Some(ck) => TrainConfig { runtime: cfg.runtime, ..ck.config.clone() },
        None => cfg.clone(),
    };
    cfg.validate()?;
    set_threads(cfg.runtime.threads);
    let device = cfg.runtime.device.resolve()?;
    let ds = open_dataset(&cfg)?.with_cache(cfg.runtime.cache_mib << 20);
    let split = resolve_split(&ds, &cfg)?;
    let mut train_idx = positions(&ds, &split.train)?;
    if let Some(m) = cfg.data.max_train_images {
        train_idx.truncate(m);
    }
    // Model selection on the validation part when there is one; the held-out part is
    // then scored once, after training.
    let val_idx = positions(&ds, if split.val.is_empty() { &split.test } else { &split.val })?;
    let test_idx = if split.val.is_empty() { Vec::new() } else { positions(&ds, &split.test)? };
    write_file(&dir.join(files::CONFIG), cfg.to_json().as_bytes())?;
    write_file(
        &dir.join(files::SPLIT),
        serde_json::to_string_pretty(&split).expect("serialises").as_bytes(),
    )?;
    let run = Run {
        cfg: cfg.clone(),
        dir: dir.to_path_buf(),
        ds: Arc::new(ds),
        split,
        train_idx,
        val_idx,
        test_idx,
        device,
    };

    let mut model = Model::new(&cfg, device)?;
    let mut state = TrainState::default();
    let metrics_path = dir.join(files::METRICS);
    let mut rows = Vec::new();
    if let Some(ck) = &resumed {
        model.restore(ck)?;
        state = ck.state;
        rows = read_metrics(&metrics_path)?
            .into_iter()
            .filter(|r| match r {
                MetricRow::Step(s) => s.step <= state.step,
                MetricRow::Epoch(e) => e.epoch < state.epoch,
            })
            .collect();
        write_metrics(&metrics_path, &rows)?;
    }

    let s = &cfg.schedule;
    let bs = cfg.optim.batch_size;
    let pipeline = cfg.data.pipeline(cfg.seed, true);
    let channels = cfg.data.modality.channels();
    let budget_s = s.max_minutes.map(|m| m * 60.0);
    let steps_per_epoch = run.train_idx.len().div_ceil(bs) as u64;
    let total_steps = s.max_steps.unwrap_or(u64::MAX).min(s.epochs.saturating_mul(steps_per_epoch)).max(1);
    let seconds_before = state.seconds;
    let t_train = Instant::now();
    let elapsed = || seconds_before + t_train.elapsed().as_secs_f64();
    let out_of_time = |e: f64| budget_s.is_some_and(|b| e >= b);
    let mut stop = s.max_steps.is_some_and(|m| state.step >= m) || out_of_time(elapsed());
    progress.training_start(total_steps, state.step, bs, budget_s.map(|b| b - elapsed()));
    while state.epoch < s.epochs && !stop {
        let epoch = state.epoch;
        let order: Vec<usize> =
            epoch_order(run.train_idx.len(), cfg.seed, epoch).into_iter().map(|i| run.train_idx[i]).collect();
        let all = batches(&order, bs, false);
        let n_batches = all.len() as u64;
        let remaining: Vec<Vec<usize>> = all.into_iter().skip(state.batch as usize).collect();
        progress.epoch_start(epoch, s.epochs, n_batches, state.batch, bs);
        let loader = Loader::spawn(
            run.ds.clone(),
            remaining,
            pipeline,
            epoch,
            true,
            cfg.runtime.workers,
            cfg.runtime.prefetch,
        );
        let te = Instant::now();
        let mut images = 0usize;
        let mut phases = PhaseMs::default();
        let mut steps_here = 0u64;
        let mut loader = loader;
        loop {
            let tw = Instant::now();
            let Some(b) = loader.next() else { break };
            let b = b?;
            let mut ph = PhaseMs { data: ms(tw), ..Default::default() };
            images += b.len;
            let tf = Instant::now();
            tch::manual_seed(keyed_seed(cfg.seed, &format!("step#{}", state.step)) as i64);
            let x = input_tensor(&b, channels, cfg.data.size, device);
            let shape = [b.len as i64, 1, cfg.data.size as i64, cfg.data.size as i64];
            let targets = b.targets.each_ref().map(|t| Tensor::from_slice(t).view(shape).to_device(device));
            let progress_share = (state.step as f64 / total_steps as f64)
                .max(budget_s.map_or(0.0, |b| elapsed() / b))
                .min(1.0);
            model.adam.set_lr(cfg.optim.lr_at(state.step, progress_share));
            // bf16 autocast (when asked) covers the forward; the loss is taken on fp32 maps.
            let out = with_precision(cfg.runtime.precision, device, || model.forward_train(&x).float());
            let loss = grasp_loss(&out, &targets, cfg.optim.huber_delta, &cfg.optim.map_weights);
            let value = loss.double_value(&[]);
            if !value.is_finite() {
                return Err(LearnError::NonFinite { value, step: state.step + 1, epoch });
            }
            ph.forward = ms(tf);
            let tb = Instant::now();
            model.adam.zero_grad();
            loss.backward();
            ph.backward = ms(tb);
            let to = Instant::now();
            model.adam.step();
            ph.optimizer = ms(to);
            phases.add(&ph);
            steps_here += 1;
            state.step += 1;
            state.batch += 1;
            state.epoch_loss.0 += value;
            state.epoch_loss.1 += 1;
            progress.step(value);
            if state.step.is_multiple_of(s.log_every) {
                rows.push(MetricRow::Step(StepRow {
                    epoch,
                    step: state.step,
                    loss: value,
                    lr: Some(model.adam.lr()),
                    momentum: None,
                }));
            }
            stop = s.max_steps.is_some_and(|m| state.step >= m) || out_of_time(elapsed());
            if stop {
                break;
            }
            if s.checkpoint_every.is_some_and(|k| state.step.is_multiple_of(k)) && state.batch < n_batches {
                write_metrics(&metrics_path, &rows)?;
                state.seconds = elapsed();
                run.save(&model, files::LAST, &state, None)?;
            }
        }
        let images_per_s = images as f64 / te.elapsed().as_secs_f64().max(1e-9);
        let last_epoch = stop || epoch + 1 == s.epochs;
        let val: Option<ValReport> = if (epoch + 1).is_multiple_of(cfg.eval.every) || last_epoch {
            Some(run_validation(&run, &model, progress)?)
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
            images_per_s,
            phase_ms: phases.mean(steps_here),
        };
        state.epoch += 1;
        state.batch = 0;
        state.epoch_loss = (0.0, 0);
        // Higher validation top-1 wins; equal accuracy (common on a few images) goes
        // to the lower validation loss.
        let improved = match (val_top1, state.best) {
            (Some(a), None) => Some(a),
            (Some(a), Some((b, _))) if a > b => Some(a),
            (Some(a), Some((b, _))) if a == b && lower(val_loss, state.best_loss) => Some(a),
            _ => None,
        };
        state.seconds = elapsed();
        if let Some(a) = improved {
            state.best = Some((a, epoch));
            state.best_loss = val_loss;
            let card = run.save(&model, files::BEST, &state, Some(a))?;
            write_file(
                &dir.join(files::CARD),
                serde_json::to_string_pretty(&card).expect("serialises").as_bytes(),
            )?;
        }
        progress.epoch_end(&row);
        rows.push(MetricRow::Epoch(row));
        write_metrics(&metrics_path, &rows)?;
        run.save(&model, files::LAST, &state, val_top1)?;
        gtpcl_data::io::save_rgb_png(
            &dir.join(files::CURVES),
            &curves(&rows, cfg.strategy.label(&cfg.network))?,
        )?;
    }
    let last = rows.iter().rev().find_map(|r| match r {
        MetricRow::Epoch(e) => Some(e.clone()),
        _ => None,
    });
    let test = if run.test_idx.is_empty() { None } else { Some(score_test(&run, &model, &state, progress)?) };
    let report = TrainReport {
        dir: dir.to_path_buf(),
        strategy: cfg.strategy.label(&cfg.network).to_string(),
        epochs: state.epoch,
        steps: state.step,
        best: state.best,
        last,
        images: (run.train_idx.len(), run.val_idx.len()),
        seconds: t0.elapsed().as_secs_f64(),
        train_seconds: state.seconds,
        test,
    };
    write_file(
        &dir.join(files::REPORT),
        serde_json::to_string_pretty(&report).expect("serialises").as_bytes(),
    )?;
    write_file(&dir.join(files::REPORT_MD), report_markdown(&cfg, &report, &run).as_bytes())?;
    Ok(report)
}

fn run_validation(run: &Run, model: &Model, progress: &mut dyn Progress) -> Result<ValReport> {
    score(run, &model.net, &run.val_idx, progress)
}

/// Checks that two tensor maps hold bit-identical values for the names `keep` selects.
pub fn identical(
    a: &HashMap<String, Tensor>,
    b: &HashMap<String, Tensor>,
    keep: &dyn Fn(&str) -> bool,
) -> bool {
    a.iter()
        .filter(|(k, _)| keep(k))
        .all(|(k, t)| b.get(k).is_some_and(|u| u.to_kind(Kind::Float).equal(&t.to_kind(Kind::Float))))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;
    use crate::run::Quiet;
    use gtpcl_data::synth::{write_scene, SynthConfig};

    fn scenes(dir: &Path, n: usize) -> PathBuf {
        let data = dir.join("scenes");
        let cfg = SynthConfig { size: 160, seed: 11, ..Default::default() };
        for i in 0..n {
            write_scene(&data, &cfg, i).unwrap();
        }
        data
    }

    fn tiny(data: &Path) -> TrainConfig {
        let mut c = TrainConfig::new(data.to_path_buf());
        c.network = Preset::GtSmall.config(4);
        c.data.size = 64;
        c.optim.batch_size = 4;
        c.schedule.epochs = 2;
        c.runtime.threads = Some(1);
        c
    }

    #[test]
    fn the_frozen_strategy_leaves_the_encoder_bit_identical() {
        let t = tempfile::tempdir().unwrap();
        let data = scenes(t.path(), 6);
        let first = t.path().join("scratch");
        train(&tiny(&data), &first, Start::Fresh { force: false }, &mut Quiet).unwrap();
        let source = checkpoint::load(&first.join(files::LAST)).unwrap();

        let mut c = tiny(&data);
        c.strategy = Strategy::Frozen { encoder: first.join(files::LAST), start: None };
        c.optim.lr = 1e-2;
        let second = t.path().join("frozen");
        train(&c, &second, Start::Fresh { force: false }, &mut Quiet).unwrap();
        let after = checkpoint::load(&second.join(files::LAST)).unwrap();
        let (w0, w1) = (source.weights(), after.weights());
        assert!(identical(&w0, &w1, &is_encoder_var), "encoder weights (and BN statistics) moved");
        assert!(!identical(&w0, &w1, &|n| !is_encoder_var(n)), "the decoder did not train");
        let moved: Vec<&str> = after
            .tensors
            .keys()
            .filter_map(|k| {
                k.strip_prefix(crate::adam::EXP_AVG).or_else(|| k.strip_prefix(crate::adam::EXP_AVG_SQ))
            })
            .collect();
        assert!(
            !moved.is_empty() && moved.iter().all(|n| !is_encoder_var(n)),
            "optimizer state only for the decoder"
        );
        assert!(after.tensors.keys().any(|k| k.starts_with("optimizer.exp_avg.up3.")));
        assert_eq!(after.card.strategy, "GT-PCL");

        // Joint training from the same weights moves the encoder.
        let mut j = c.clone();
        j.strategy = Strategy::Joint { encoder: first.join(files::LAST) };
        let third = t.path().join("joint");
        train(&j, &third, Start::Fresh { force: false }, &mut Quiet).unwrap();
        let joint = checkpoint::load(&third.join(files::LAST)).unwrap();
        assert!(!identical(&w0, &joint.weights(), &is_encoder_var));
    }
}
