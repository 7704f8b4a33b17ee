//! The paper's experiments (SPEC preamble tables) as repeatable sweeps: each arm (a row
//! × column cell of a table) is trained with N seeds under a step budget, PCL encoders
//! are pre-trained once per (architecture, modality, η, seed) and shared by the arms
//! that use them, and the results are written as `results.md` (mean ± std over seeds),
//! `runs.json` (every run) and PNG plots. Finished runs (a `report.json` in their
//! folder) are skipped, so re-running an experiment resumes it.
//!
//! Two protocols. Without folds, accuracy is each run's best validation top-1 over its
//! epochs on the base config's split (the usual way grasp papers report; the chosen
//! checkpoint has seen the scored images' verdicts). With folds (`--folds
//! leave-one-object-out` on Jacquard-style data, `--folds K` image-wise k-fold on
//! Cornell crops), every arm × seed is trained once per fold; `best` is chosen on a
//! validation part carved out of the fold's *training* images (whole objects where the
//! fold holds out objects), and the held-out fold is scored once, by that checkpoint:
//! the table is the mean ± std of those held-out scores over folds × seeds. Arms may get
//! an equal wall-clock budget (`--budget-minutes`) instead of, or beside, a step budget,
//! since on a CPU they cost very different time per step. With `--synth-data`, the
//! `arms` experiment adds each network fine-tuned from supervised pre-training on
//! synthetic scenes (one per network × modality × seed, shared by the folds); GT-PCL's
//! encoder stays frozen through both stages, so only its decoder learns from either.

mod against;
mod arms;
pub mod fit;
mod maps;
pub mod plan;
pub mod recipe;
mod tables;

use crate::config::{LrSchedule, Strategy, TrainConfig};
use crate::error::{LearnError, Result};
use crate::pcl::PclConfig;
use crate::run::{files, Progress};
use crate::train::{train, Start, TrainReport};
use arms::{arms, gt_of, Arm};
use gtpcl_data::split::SplitKind;
use gtpcl_picture::plot;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use tables::{axes, chart, table_markdown};

pub use against::against;
pub use tables::mean_std;

/// Which experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// SSA vs GSA vs GSA + PCL, dense and sparse (Table 2).
    Attention,
    /// ViT / shunted attention × plain FFN / cross-token FFL, with PCL (Table 3).
    Components,
    /// η ∈ {0.2, 0.3, 0.4, 0.5} for GT-PCL, sparse (Table 4).
    Eta,
    /// GT / GT-PCL[J] / GT-PCL × RGB / D / RGB-D, sparse (Table 5).
    Strategy,
    /// Accuracy against the annotation ratio for GT-PCL, GT, GR-ConvNet, GG-CNN (Fig. 2).
    Ratio,
    /// Quality and angle maps of the same images without and with PCL (Fig. 3).
    Maps,
    /// The real-data yardstick: GT-PCL, GT-PCL[J], GT, GR-ConvNet and GG-CNN at the
    /// sparse ratio, and with synthetic pre-training when it is given.
    Arms,
    /// A recipe file's arms and stages (`experiment --config recipes/<name>.toml`).
    #[cfg_attr(feature = "clap", value(skip))]
    Recipe,
}

impl Kind {
    /// The experiment's name.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Attention => "attention",
            Kind::Components => "components",
            Kind::Eta => "eta",
            Kind::Strategy => "strategy",
            Kind::Ratio => "ratio",
            Kind::Maps => "maps",
            Kind::Arms => "arms",
            Kind::Recipe => "recipe",
        }
    }
}

/// Settings of an experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentConfig {
    /// Which.
    pub kind: Kind,
    /// The base training config (data, split, network preset, optimiser); each arm
    /// changes what it studies.
    pub base: TrainConfig,
    /// Seeds 0..seeds.
    pub seeds: u64,
    /// Optimiser steps per supervised run.
    pub train_steps: u64,
    /// Optimiser steps per PCL pre-training.
    pub pcl_steps: u64,
    /// Images for PCL (default: the base dataset's images, labels unused).
    pub pcl_dir: Option<PathBuf>,
    /// The sparse label ratio (0.3).
    pub sparse_ratio: f64,
    /// Cross-validation folds (each arm × seed trained once per fold, scored on the
    /// held-out fold, chosen on a validation part of the training images).
    #[serde(default)]
    pub folds: Option<Folds>,
    /// Wall-clock minutes per supervised run (beside `train_steps`).
    #[serde(default)]
    pub budget_minutes: Option<f64>,
    /// Supervised pre-training on synthetic scenes for the bridge arms.
    #[serde(default)]
    pub synth: Option<SynthPretrain>,
    /// The learning-rate schedule and initialisation of every run (`None`: the base
    /// config's fields as they are).
    #[serde(default)]
    pub schedule: Option<LrSchedule>,
    /// The recipe file of a [`Kind::Recipe`] experiment: its arms, stages and comparisons.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recipe: Option<recipe::Recipe>,
    /// Where the synthetic scenes, PCL encoders and synthetic stages are kept, each in a
    /// folder keyed by its settings so that other experiments reuse them (`None`: the
    /// experiment's own folder).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shared: Option<PathBuf>,
}

/// How the labelled data is folded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Folds {
    /// One fold per object (objects sorted by id).
    LeaveOneObjectOut,
    /// One fold per Cornell folder (`pcdNNxx` is in folder NN; sorted): the
    /// object-disjoint folds of Cornell crops, whose object ids are unknown.
    LeaveOneFolderOut,
    /// `folds` image-wise folds (shuffled with seed 0).
    KFold {
        /// Number of folds.
        folds: usize,
    },
}

impl Folds {
    /// The split of fold `fold`.
    pub fn split(self, fold: usize) -> SplitKind {
        match self {
            Folds::LeaveOneObjectOut => SplitKind::LeaveOneObjectOut { fold },
            Folds::LeaveOneFolderOut => SplitKind::LeaveOneFolderOut { fold },
            Folds::KFold { folds } => SplitKind::KFold { folds, fold, seed: 0 },
        }
    }
}

/// Supervised pre-training on synthetic scenes (dense labels, image-wise 90/10).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthPretrain {
    /// Scenes written by `gtpcl synth`.
    pub dir: PathBuf,
    /// Optimiser steps.
    pub steps: u64,
    /// Wall-clock minutes (beside the steps).
    #[serde(default)]
    pub minutes: Option<f64>,
    /// Learning rate of the fine-tuning on real labels (`None`: the base config's).
    #[serde(default)]
    pub finetune_lr: Option<f64>,
    /// The fine-tuning's loss pixels (`None`: the base config's; `balanced` for the sparse
    /// real labels, see `gtpcl_nets::loss`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finetune_loss_pixels: Option<gtpcl_nets::loss::LossPixels>,
}

/// Per held-out image: its id and whether the top grasp matched a labelled rectangle.
pub type Hits = Vec<(String, bool)>;

/// One finished run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// Table row.
    pub row: String,
    /// Table column.
    pub column: String,
    /// Seed.
    pub seed: u64,
    /// Fold, when the experiment has folds.
    #[serde(default)]
    pub fold: Option<usize>,
    /// The reported accuracy: held-out top-1 of `best` with folds, best validation
    /// top-1 without.
    pub top1: f64,
    /// Share of the scored images without any grasp.
    #[serde(default)]
    pub no_grasp: Option<f64>,
    /// Held-out top-1 of the last weights (folds only).
    #[serde(default)]
    pub last_top1: Option<f64>,
    /// Held-out top-1 of the chosen checkpoint with the recipe's test-time augmentation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tta_top1: Option<f64>,
    /// Validation top-1 of the chosen checkpoint, plain and with that augmentation (the
    /// choice whether to keep it, made without the held-out images).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_tta: Option<(f64, f64)>,
    /// Per held-out image: its id and whether the chosen checkpoint's top grasp matched
    /// (folds only; read from the run's report for the image-by-image comparisons, not
    /// written to `runs.json`).
    #[serde(skip)]
    pub hits: Hits,
    /// Optimiser steps done.
    #[serde(default)]
    pub steps: u64,
    /// Training wall-clock seconds.
    #[serde(default)]
    pub seconds: f64,
    /// The run folder.
    pub dir: PathBuf,
}

fn slug(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_alphanumeric() { c.to_ascii_lowercase() } else { '-' }).collect()
}

fn hash_of(v: &impl Serialize) -> u64 {
    gtpcl_data::sparse::keyed_seed(0, &serde_json::to_string(v).expect("serialises"))
}

fn pcl_config(e: &ExperimentConfig, arm: &TrainConfig, eta: f64, seed: u64) -> PclConfig {
    let mut p = PclConfig::new(e.pcl_dir.clone().unwrap_or_else(|| arm.data.dir.clone()), arm.data.modality);
    p.format = if e.pcl_dir.is_some() { None } else { arm.data.format };
    p.jacquard_depth = arm.data.jacquard_depth;
    p.size = arm.data.size;
    p.encoder = gt_of(arm);
    p.eta = eta;
    p.optim = crate::config::OptimConfig { lr: arm.optim.lr.max(1e-4), ..Default::default() };
    p.optim.batch_size = arm.optim.batch_size;
    p.schedule =
        crate::config::Schedule { epochs: 100_000, max_steps: Some(e.pcl_steps), ..Default::default() };
    p.seed = seed;
    if let Some(stage) = e.recipe.as_ref().and_then(|r| r.pcl.as_ref()) {
        p.optim.lr = stage.lr;
        p.seed = stage.seed.unwrap_or(seed);
    }
    p.runtime = arm.runtime;
    p.level_depth = arm.data.level_depth;
    p
}

/// The supervised pre-training on synthetic scenes of an arm's network: its network,
/// modality, size, optimiser and schedule, on every label of the scenes; a frozen GT-PCL
/// arm keeps its PCL encoder frozen there too (only its decoder learns), a GT-PCL[J] arm
/// starts from its PCL encoder.
fn synth_config(s: &SynthPretrain, arm: &TrainConfig, seed: u64) -> TrainConfig {
    let mut c = arm.clone();
    // Scored on the real folds, not here: the stage (and its key) does not depend on it.
    c.eval.tta = crate::tta::Tta::Off;
    c.data = crate::config::DataConfig {
        modality: arm.data.modality,
        size: arm.data.size,
        augment: arm.data.augment,
        level_depth: arm.data.level_depth,
        ..crate::config::DataConfig::new(s.dir.clone())
    };
    c.strategy = match &arm.strategy {
        Strategy::Frozen { encoder, .. } => Strategy::Frozen { encoder: encoder.clone(), start: None },
        Strategy::Joint { encoder } => Strategy::Joint { encoder: encoder.clone() },
        Strategy::Scratch | Strategy::FineTune { .. } => Strategy::Scratch,
    };
    c.seed = seed;
    c.schedule.max_steps = Some(s.steps);
    c.schedule.max_minutes = s.minutes;
    c.schedule.epochs = 100_000;
    c.schedule.checkpoint_every = None;
    c.eval.every = 1_000_000; // validated once, after the last step
    c
}

/// What the experiment found.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExperimentReport {
    /// The settings.
    pub config: ExperimentConfig,
    /// Every run.
    pub runs: Vec<RunResult>,
    /// The table as markdown.
    pub table: String,
}

/// One job of a plan as a progress view sees it: what it does and how much of it there is,
/// for an ETA of the whole plan (its units: scenes for scenes, optimiser steps otherwise; a
/// scoring pass has none).
#[derive(Debug, Clone, PartialEq)]
pub struct JobWork {
    /// What the job does.
    pub kind: plan::JobKind,
    /// The network it trains (`GT`, `GR-ConvNet`, `GG-CNN`), if it trains one.
    pub network: Option<&'static str>,
    /// Its units of work.
    pub units: u64,
    /// The side of its images (scenes) or views (training), px.
    pub size: usize,
    /// Already finished before this process started it (skipped).
    pub finished: bool,
}

/// Callbacks of an experiment (which run starts; each run's own progress).
pub trait ExperimentProgress: Progress {
    /// The jobs this process is about to run, in order (`run_start`'s index counts them).
    fn plan(&mut self, _jobs: &[JobWork]) {}
    /// A run starts (`skipped` when it was already finished).
    fn run_start(&mut self, _what: &str, _index: usize, _total: usize, _skipped: bool) {}
    /// Another process (`holder`: its host and pid, from `lock`) runs this job; this one
    /// waits for it to finish.
    fn waiting(&mut self, _what: &str, _holder: &str, _lock: &Path) {}
}

/// A finished run is reused only when it was made with the same settings (runtime
/// aside, but for the precision, which changes the numbers); otherwise the output folder
/// belongs to another experiment configuration.
fn same_config(dir: &Path, cfg: &TrainConfig) -> Result<()> {
    let path = dir.join(files::CONFIG);
    let text = std::fs::read_to_string(&path).map_err(|e| LearnError::io(&path, e))?;
    let old: TrainConfig = serde_json::from_str(&text)
        .map_err(|e| LearnError::ConfigFile { path: path.clone(), msg: e.to_string() })?;
    let runtime = crate::config::Runtime { precision: old.runtime.precision, ..cfg.runtime };
    if (TrainConfig { runtime, ..old }) != *cfg {
        return Err(LearnError::config(
            "experiment",
            format!(
                "{} was trained with other settings (budget, network, data…); use a new --out",
                dir.display()
            ),
        ));
    }
    Ok(())
}

fn finished(dir: &Path) -> bool {
    dir.join(files::REPORT).is_file()
}

/// Trains `cfg` in `dir` unless it already finished there (with the same settings);
/// resumes a half-finished run. Returns its report.
fn train_once(cfg: &TrainConfig, dir: &Path, progress: &mut dyn ExperimentProgress) -> Result<TrainReport> {
    if finished(dir) {
        same_config(dir, cfg)?;
    } else {
        let start =
            if dir.join(files::LAST).is_file() { Start::Resume } else { Start::Fresh { force: true } };
        train(cfg, dir, start, progress)?;
    }
    read_report(dir)
}

/// The report (`report.json`) of the finished run in `dir`.
pub(super) fn read_report(dir: &Path) -> Result<TrainReport> {
    let path = dir.join(files::REPORT);
    let text = std::fs::read_to_string(&path).map_err(|err| LearnError::io(&path, err))?;
    serde_json::from_str(&text).map_err(|err| LearnError::ConfigFile { path, msg: err.to_string() })
}

/// The folds to run: `[None]` without folds.
pub(crate) fn fold_ids(folds: Option<Folds>, base: &TrainConfig) -> Result<Vec<Option<usize>>> {
    Ok(match folds {
        None => vec![None],
        Some(Folds::KFold { folds }) => (0..folds).map(Some).collect(),
        Some(f @ (Folds::LeaveOneObjectOut | Folds::LeaveOneFolderOut)) => {
            let items = crate::train::open_dataset(base)?.split_items();
            let groups = if f == Folds::LeaveOneObjectOut {
                gtpcl_data::split::objects(&items)
            } else {
                gtpcl_data::split::folders(&items)
            };
            let n = groups.map_err(|err| LearnError::config("experiment.folds", err.to_string()))?.len();
            (0..n).map(Some).collect()
        }
    })
}

/// Checks the settings before anything runs.
fn check(e: &ExperimentConfig) -> Result<()> {
    if e.seeds == 0 || e.train_steps == 0 || e.pcl_steps == 0 {
        return Err(LearnError::config("experiment", "seeds, train steps and PCL steps must be at least 1"));
    }
    if let Some(m) = e.budget_minutes {
        if !(m.is_finite() && m > 0.0) {
            return Err(LearnError::config("experiment.budget_minutes", format!("{m} must be positive")));
        }
    }
    if e.folds.is_some() && e.pcl_dir.is_none() && arms(e).iter().any(|a| a.pcl.is_some()) {
        return Err(LearnError::config(
            "experiment.pcl_dir",
            "with folds, PCL must pre-train on images outside the folds (--pcl-data): the base \
             dataset's images include every held-out fold",
        ));
    }
    if e.kind == Kind::Recipe && e.recipe.is_none() {
        return Err(LearnError::config("experiment.recipe", "a recipe experiment needs its recipe file"));
    }
    if e.kind == Kind::Arms && e.synth.as_ref().is_some_and(|s| s.steps == 0) {
        return Err(LearnError::config("experiment.synth.steps", "must be at least 1"));
    }
    Ok(())
}

/// Runs (or resumes) an experiment into `out`: every job of its plan in order (each
/// skipped when finished, resumed when half-finished), then the tables.
pub fn run(
    e: &ExperimentConfig,
    out: &Path,
    progress: &mut dyn ExperimentProgress,
) -> Result<ExperimentReport> {
    let jobs = plan::plan_jobs(e, out)?;
    plan::claim(e, out)?;
    progress.plan(&jobs.iter().map(plan::work).collect::<Vec<_>>());
    for p in &jobs {
        plan::execute(p, jobs.len(), progress)?;
    }
    Ok(plan::collect_jobs(e, out, &jobs)?.0)
}

/// Writes `results.md`, `runs.json` and the experiment's PNG from `runs`.
fn write_tables(e: &ExperimentConfig, out: &Path, runs: Vec<RunResult>) -> Result<ExperimentReport> {
    let arms = arms(e);
    let (rows, cols) = axes(&arms);
    let table = table_markdown(e, &runs, &rows, &cols);
    gtpcl_data::io::write_atomic(&out.join("results.md"), table.as_bytes())?;
    let report = ExperimentReport { config: e.clone(), runs, table };
    let json = serde_json::to_string_pretty(&report).expect("serialises");
    gtpcl_data::io::write_atomic(&out.join("runs.json"), json.as_bytes())?;
    if e.kind == Kind::Maps {
        if !report.runs.is_empty() {
            let png = out.join("maps.png");
            gtpcl_data::io::save_rgb_png(&png, &maps::maps_picture(&report.runs)?)?;
        }
        return Ok(report);
    }
    let chart = chart(e, &report.runs, &rows, &cols);
    gtpcl_data::io::save_rgb_png(
        &out.join(format!("{}.png", e.kind.name())),
        &plot::render(&chart, 720, 420)?,
    )?;
    Ok(report)
}

/// The synthetic model of `cfg`'s strategy scored on the fold without any training on
/// it; the report is written into `dir` like a training run's.
fn zero_shot(cfg: &TrainConfig, dir: &Path) -> Result<TrainReport> {
    let Some(weights) = cfg.strategy.start() else {
        return Err(LearnError::config("experiment", "a zero-shot arm needs synthetic pre-training"));
    };
    let test = crate::train::score_checkpoint(cfg, weights)?;
    let r = TrainReport {
        dir: dir.to_path_buf(),
        strategy: "zero-shot".into(),
        epochs: 0,
        steps: 0,
        best: None,
        best_is_start: false,
        last: None,
        images: (0, 0),
        seconds: 0.0,
        train_seconds: 0.0,
        test: Some(test),
        pseudo: None,
    };
    std::fs::create_dir_all(dir).map_err(|err| LearnError::io(dir, err))?;
    let json = serde_json::to_string_pretty(&r).expect("serialises");
    gtpcl_data::io::write_atomic(&dir.join(files::REPORT), json.as_bytes())?;
    Ok(r)
}

fn result(a: &Arm, seed: u64, fold: Option<usize>, r: &TrainReport, dir: PathBuf) -> RunResult {
    scored(a.row.clone(), a.column.clone(), seed, fold, r, dir)
}

fn scored(
    row: String,
    column: String,
    seed: u64,
    fold: Option<usize>,
    r: &TrainReport,
    dir: PathBuf,
) -> RunResult {
    let (top1, no_grasp, last_top1, hits) = match &r.test {
        Some(t) => {
            let chosen = t.best.as_ref().unwrap_or(&t.last);
            let hits = chosen.images.iter().map(|(id, rank)| (id.clone(), *rank == Some(0))).collect();
            (chosen.top1(), Some(chosen.no_grasp), Some(t.last.top1()), hits)
        }
        None => (r.best.map_or(0.0, |b| b.0), None, None, Default::default()),
    };
    let tta_top1 = r.test.as_ref().and_then(|t| t.tta.as_ref()).map(|s| s.top1());
    // The plain figure is the validation top-1 that chose the checkpoint.
    let val_tta = r
        .best
        .zip(r.test.as_ref().and_then(|t| t.validation_tta.as_ref()))
        .map(|((plain, _), v)| (plain, v.top1()));
    RunResult {
        row,
        column,
        seed,
        fold,
        top1,
        no_grasp,
        last_top1,
        tta_top1,
        val_tta,
        hits,
        steps: r.steps,
        seconds: r.train_seconds,
        dir,
    }
}

#[cfg(test)]
mod tests;
