//! A run folder and what is written into it, shared by supervised training, PCL and
//! the experiments: the file names, the progress callbacks, the typed rows of
//! `metrics.jsonl`, atomic writes, and the folder's preparation (an existing run is
//! replaced only when asked, a folder that holds no run never).

use crate::error::{LearnError, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// File names inside a run folder.
pub mod files {
    /// Resolved config.
    pub const CONFIG: &str = "config.json";
    /// Metrics log.
    pub const METRICS: &str = "metrics.jsonl";
    /// Latest checkpoint (resume point).
    pub const LAST: &str = "last.safetensors";
    /// Best validation checkpoint.
    pub const BEST: &str = "best.safetensors";
    /// Model card of `best`.
    pub const CARD: &str = "model_card.json";
    /// Loss and accuracy curves.
    pub const CURVES: &str = "curves.png";
    /// Final report.
    pub const REPORT: &str = "report.json";
    /// The split used.
    pub const SPLIT: &str = "split.json";
    /// A short human-readable report.
    pub const REPORT_MD: &str = "report.md";
}

/// Callbacks for a progress display; every method has an empty default.
pub trait Progress {
    /// A run of `total_steps` steps of `batch` images starts, `done` of them already done
    /// (a resumed run), with `budget_s` seconds of its wall-clock budget left, if any.
    fn training_start(&mut self, _total_steps: u64, _done: u64, _batch: usize, _budget_s: Option<f64>) {}
    /// An epoch starts with `steps` steps of `batch` images (`done` already done).
    fn epoch_start(&mut self, _epoch: u64, _epochs: u64, _steps: u64, _done: u64, _batch: usize) {}
    /// A step finished with this loss (NaN: a step that has none, e.g. a scene written).
    fn step(&mut self, _loss: f64) {}
    /// Validation progress.
    fn validating(&mut self, _done: usize, _total: usize) {}
    /// An epoch finished.
    fn epoch_end(&mut self, _row: &EpochRow) {}
    /// The starting weights were validated before the first step.
    fn start_validated(&mut self, _row: &StartRow) {}
}

/// A progress sink that shows nothing.
pub struct Quiet;
impl Progress for Quiet {}

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum MetricRow {
    /// A logged step.
    Step(StepRow),
    /// An epoch.
    Epoch(EpochRow),
    /// The starting weights' validation, before the first step (a run that starts from a
    /// trained checkpoint).
    Start(StartRow),
}

/// The validation of a run's starting weights, before its first step: the `best` to
/// beat, so that fine-tuning that only makes things worse on the validation part keeps
/// the weights it started from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartRow {
    /// Validation top-1 accuracy.
    pub val_top1: f64,
    /// Validation top-1 of the strongest peak whatever its quality (a diagnostic).
    pub val_strongest_peak: f64,
    /// Validation loss.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_loss: Option<f64>,
}

/// A logged training step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRow {
    /// Epoch (0-based).
    pub epoch: u64,
    /// Global step (1-based: steps done).
    pub step: u64,
    /// Loss of this step.
    pub loss: f64,
    /// The learning rate of this step (absent in logs written before it was logged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lr: Option<f64>,
    /// PCL: the target branch's EMA momentum after this step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub momentum: Option<f64>,
}

/// The summary of an epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochRow {
    /// Epoch (0-based).
    pub epoch: u64,
    /// Global steps done at its end.
    pub step: u64,
    /// Mean training loss over its steps.
    pub train_loss: f64,
    /// Validation top-1 accuracy, if validated.
    pub val_top1: Option<f64>,
    /// Validation top-k accuracies (k = 1..), if validated.
    pub val_topk: Option<Vec<f64>>,
    /// Validation top-1 of the strongest peak whatever its quality (a diagnostic).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_strongest_peak: Option<f64>,
    /// Validation loss (the tie-breaker of model selection).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_loss: Option<f64>,
    /// Training images per second (wall clock; not reproducible).
    pub images_per_s: f64,
    /// Mean milliseconds per step in each phase (wall clock; not reproducible).
    #[serde(default)]
    pub phase_ms: PhaseMs,
}

/// Where a training step's time goes, mean milliseconds per step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PhaseMs {
    /// Waiting for the next batch from the loader (0 when loading keeps up).
    pub data: f64,
    /// Forward pass and loss.
    pub forward: f64,
    /// Backward pass.
    pub backward: f64,
    /// Optimiser update.
    pub optimizer: f64,
}

impl PhaseMs {
    pub(crate) fn add(&mut self, o: &PhaseMs) {
        self.data += o.data;
        self.forward += o.forward;
        self.backward += o.backward;
        self.optimizer += o.optimizer;
    }

    pub(crate) fn mean(&self, n: u64) -> PhaseMs {
        let d = n.max(1) as f64;
        PhaseMs {
            data: self.data / d,
            forward: self.forward / d,
            backward: self.backward / d,
            optimizer: self.optimizer / d,
        }
    }
}

pub(crate) fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Sets libtorch's thread count (all cores by default).
pub fn set_threads(threads: Option<usize>) {
    let n = threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    tch::set_num_threads(n as i32);
}

/// Makes `dir` ready for a new run: an existing run in it is an error unless `force`,
/// and a non-empty folder that holds no run (no `config.json`) is never removed.
pub fn prepare_dir(dir: &Path, force: bool) -> Result<()> {
    let occupied = std::fs::read_dir(dir).map(|mut d| d.next().is_some()).unwrap_or(false);
    if occupied {
        if !force {
            return Err(LearnError::RunExists { path: dir.to_path_buf() });
        }
        if !dir.join(files::CONFIG).exists() {
            return Err(LearnError::config(
                "run folder",
                format!("{} is not empty and holds no run (no config.json); not removing it", dir.display()),
            ));
        }
        std::fs::remove_dir_all(dir).map_err(|e| LearnError::io(dir, e))?;
    }
    std::fs::create_dir_all(dir).map_err(|e| LearnError::io(dir, e))
}

pub(crate) fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(gtpcl_data::io::write_atomic(path, bytes)?)
}

/// Reads `metrics.jsonl` (a missing file is empty).
pub fn read_metrics(path: &Path) -> Result<Vec<MetricRow>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(LearnError::io(path, e)),
    };
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| LearnError::ConfigFile {
                path: path.to_path_buf(),
                msg: format!("line {}: {e}", i + 1),
            })
        })
        .collect()
}

pub(crate) fn write_metrics(path: &Path, rows: &[MetricRow]) -> Result<()> {
    let mut s = String::new();
    for r in rows {
        s.push_str(&serde_json::to_string(r).expect("rows serialise"));
        s.push('\n');
    }
    write_file(path, s.as_bytes())
}
