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

mod epoch;
mod heldout;
mod pseudo;
mod report;
mod session;

use crate::adam::Adam;
use crate::checkpoint::{self, CardData, CardMetric, ModelCard, TrainState};
use crate::config::{Init, Strategy, TrainConfig};
use crate::error::{LearnError, Result};
use crate::run::{EpochRow, Progress};
use gtpcl_data::sparse::keyed_seed;
use gtpcl_data::split::{make_split, with_validation, Split};
use gtpcl_data::{Dataset, ScanOptions};
use gtpcl_nets::gt::is_encoder_var;
use gtpcl_nets::{GraspOutput, Network};
use heldout::check_card;
pub use heldout::{score_checkpoint, TestReport, TestScore};
pub use pseudo::{PseudoFile, PseudoSummary, PSEUDO_FILE};
pub use report::{best_epoch, curves};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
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
    /// `best` is the starting weights: no epoch beat them on validation (its epoch is
    /// then 0 and means none).
    #[serde(default)]
    pub best_is_start: bool,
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
    /// Self-training: what the teacher labelled (`pseudo_labels.json` has the labels).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pseudo: Option<PseudoSummary>,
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
        Some(p) => Split::load_for(p, ds)?,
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
            gtpcl_nets::weights::load_map(&mut vs, tensors, weights)?;
        }
        if let Some(path) = cfg.strategy.encoder() {
            let tensors = checkpoint::load_tensors(path)?;
            let n = gtpcl_nets::weights::load_matching(&mut vs, &tensors, path, &is_encoder_var)?;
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
        gtpcl_nets::weights::load_map(&mut self.vs, ck.weights(), &ck.path)?;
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
            level_depth: c.data.level_depth,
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
///
/// Three parts: [`session::setup`] (config, folder, data, split, model, restored state),
/// then [`epoch::run_epoch`] until the schedule or the budget ends (each batch one
/// [`epoch::step`], then validation and checkpoints), then [`session::finish`] (the
/// held-out part scored once, `report.json`, `report.md`).
pub fn train(
    cfg: &TrainConfig,
    dir: &Path,
    start: Start,
    progress: &mut dyn Progress,
) -> Result<TrainReport> {
    let t0 = Instant::now();
    let mut se = session::setup(cfg, dir, start, progress)?;
    let clock = epoch::Clock::start(&se.run.cfg, se.run.train_idx.len(), &se.state);
    let mut stop = clock.spent_before_start(&se.state);
    let c = &se.run.cfg;
    if se.state == TrainState::default() && c.eval.validate_start && c.strategy.start().is_some() {
        epoch::validate_start(&mut se, &clock, progress)?;
    }
    progress.training_start(
        clock.total_steps,
        se.state.step,
        se.run.cfg.optim.batch_size,
        clock.budget_left(),
    );
    while se.state.epoch < se.run.cfg.schedule.epochs && !stop {
        stop = epoch::run_epoch(&mut se, &clock, progress)?;
    }
    session::finish(se, t0, progress)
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
    use crate::run::{files, MetricRow, Quiet};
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
        let _turn = crate::testing::libtorch_turn();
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

    #[test]
    fn self_training_adds_the_teachers_confident_grasps_and_keeps_them_for_a_resume() {
        let _turn = crate::testing::libtorch_turn();
        let t = tempfile::tempdir().unwrap();
        let data = scenes(t.path(), 6);
        let teacher = t.path().join("teacher");
        let mut c = tiny(&data);
        c.data.label_ratio = 0.3;
        c.data.val_fraction = Some(0.2);
        train(&c, &teacher, Start::Fresh { force: false }, &mut Quiet).unwrap();
        let mut s = c.clone();
        s.strategy = Strategy::FineTune { weights: teacher.join(files::LAST) };
        // A weak teacher: every peak it has is a label here, so that there are some.
        let mut p = crate::config::PseudoLabels::new(teacher.join(files::BEST));
        (p.threshold, p.per_image, p.tta) = (1e-6, 2, crate::tta::Tta::Flip);
        s.data.pseudo = Some(p);
        let dir = t.path().join("student");
        let r = train(&s, &dir, Start::Fresh { force: false }, &mut Quiet).unwrap();
        let text = std::fs::read_to_string(dir.join(PSEUDO_FILE)).unwrap();
        let file: PseudoFile = serde_json::from_str(&text).unwrap();
        let sum = r.pseudo.clone().expect("a summary in the report");
        assert_eq!(file.summary, sum);
        assert_eq!(sum.images, r.images.0, "every training image, no other");
        let split: Split =
            serde_json::from_str(&std::fs::read_to_string(dir.join(files::SPLIT)).unwrap()).unwrap();
        assert!(file.labels.keys().all(|id| split.train.contains(id)), "never a validation or test image");
        assert!(sum.labels > 0 && sum.labels <= 2 * sum.images, "{sum:?}");
        assert_eq!(sum.labels, file.labels.values().map(Vec::len).sum::<usize>());
        assert!(sum.correct <= sum.labels && sum.removed_found <= sum.removed);
        assert!(std::fs::read_to_string(dir.join(files::REPORT_MD)).unwrap().contains("pseudo-labels"));
        // The same settings read the file back (a resume does not label again): a changed
        // file is what the run uses.
        let mut edited = file.clone();
        edited.summary.correct = 12345;
        std::fs::write(dir.join(PSEUDO_FILE), serde_json::to_string(&edited).unwrap()).unwrap();
        let again = train(&s, &dir.join("../student"), Start::Resume, &mut Quiet).unwrap();
        assert_eq!(again.pseudo.unwrap().correct, 12345);
        // A missing teacher is named.
        let mut bad = s.clone();
        bad.data.pseudo.as_mut().unwrap().teacher = t.path().join("nobody.safetensors");
        let err = train(&bad, &t.path().join("x"), Start::Fresh { force: false }, &mut Quiet).unwrap_err();
        assert!(err.to_string().contains("nobody.safetensors"), "{err}");
    }

    #[test]
    fn fine_tuning_keeps_its_starting_weights_as_best_until_an_epoch_beats_them() {
        let _turn = crate::testing::libtorch_turn();
        let t = tempfile::tempdir().unwrap();
        let data = scenes(t.path(), 6);
        let first = t.path().join("start");
        train(&tiny(&data), &first, Start::Fresh { force: false }, &mut Quiet).unwrap();
        let start = checkpoint::load(&first.join(files::LAST)).unwrap();

        // lr 1 wrecks the weights in a step: validation keeps the start.
        let mut c = tiny(&data);
        c.strategy = Strategy::FineTune { weights: first.join(files::LAST) };
        c.optim.lr = 1.0;
        c.schedule.epochs = 1;
        let dir = t.path().join("fine");
        let r = train(&c, &dir, Start::Fresh { force: false }, &mut Quiet).unwrap();
        assert!(r.best_is_start, "{:?}", r.best);
        let best = checkpoint::load(&dir.join(files::BEST)).unwrap();
        assert!(identical(&start.weights(), &best.weights(), &|_| true), "best is not the start");
        assert!(!identical(
            &start.weights(),
            &checkpoint::load(&dir.join(files::LAST)).unwrap().weights(),
            &|_| true
        ));
        let rows = crate::run::read_metrics(&dir.join(files::METRICS)).unwrap();
        let MetricRow::Start(s) = &rows[0] else { panic!("no start row first: {rows:?}") };
        assert_eq!(r.best.unwrap().0, s.val_top1);
        assert!(std::fs::read_to_string(dir.join(files::REPORT_MD))
            .unwrap()
            .contains("the starting weights"));

        // Without the start's validation, `best` is the only epoch.
        c.eval.validate_start = false;
        let r = train(&c, &dir, Start::Fresh { force: true }, &mut Quiet).unwrap();
        assert!(!r.best_is_start && r.best.unwrap().1 == 0);
        let rows = crate::run::read_metrics(&dir.join(files::METRICS)).unwrap();
        assert!(!rows.iter().any(|r| matches!(r, MetricRow::Start(_))));
    }
}
