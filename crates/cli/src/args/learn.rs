//! Flags of the learning subcommands: `train`, `pretrain` and `experiment`.

use super::SplitKindArg;
use clap::Args;
use gtpcl_data::Modality;
use gtpcl_learn::config::{DeviceKind, LrSchedule, Preset};
use gtpcl_learn::experiment::Kind as ExperimentKind;
use gtpcl_nets::precision::Precision;
use std::path::PathBuf;

/// `gtpcl train`
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset folder (overrides the config file's data.dir).
    pub dir: Option<PathBuf>,
    /// Run folder: config, metrics, checkpoints, curves.
    #[arg(long, short)]
    pub out: PathBuf,
    /// A TOML config file; flags given here override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Continue the run in --out from its last checkpoint (its own config is used).
    #[arg(long)]
    pub resume: bool,
    /// Replace an existing run in --out.
    #[arg(long, conflicts_with = "resume")]
    pub force: bool,
    /// Network preset.
    #[arg(long, value_enum)]
    pub network: Option<Preset>,
    /// Input channels.
    #[arg(long, value_enum)]
    pub modality: Option<Modality>,
    /// Share of each training image's rectangles kept (0.3 = the paper's sparse setting).
    #[arg(long)]
    pub label_ratio: Option<f64>,
    /// Level the table out of the depth of every view, and record it in the model card so
    /// that eval, predict and serve level too (for a camera not square to the table).
    #[arg(long)]
    pub level_depth: bool,
    /// View side in pixels (a multiple of 32 for GT, of 4 for GR-ConvNet and GG-CNN).
    #[arg(long)]
    pub size: Option<usize>,
    /// Split kind (object-wise holds out whole objects).
    #[arg(long, value_enum)]
    pub split: Option<SplitKindArg>,
    /// Held-out share of the split.
    #[arg(long)]
    pub test_fraction: Option<f64>,
    /// A split file from `gtpcl dataset split` instead of --split.
    #[arg(long)]
    pub split_file: Option<PathBuf>,
    /// Held-out fold of a k-fold or leave-one-object-out split (0).
    #[arg(long)]
    pub fold: Option<usize>,
    /// Number of folds of a k-fold split (5).
    #[arg(long)]
    pub folds: Option<usize>,
    /// Carve this share of the training images (whole objects where the split holds
    /// out objects) into a validation part that chooses `best`; the held-out part is
    /// then scored once, at the end, by `best` and by `last`.
    #[arg(long)]
    pub val_fraction: Option<f64>,
    /// Stop training after this many minutes of wall clock (beside --epochs and
    /// --max-steps; the steps done are in the report).
    #[arg(long)]
    pub budget_minutes: Option<f64>,
    /// Learning-rate schedule and initialisation (`paper`: constant lr, PyTorch's default init; `tuned`: warm-up over
    /// the first 10% of the run, cosine decay, transformer-style init for GT); it sets
    /// those fields over --config's.
    #[arg(long, value_enum)]
    pub schedule: Option<LrSchedule>,
    /// Which pixels the loss reads: `all` (SPEC §5, the paper's), or `balanced` for sparse
    /// labels (quality over the labelled pixels and a background weighted down to
    /// --background-per-positive times them; angle and width over the labelled pixels only).
    #[arg(long, value_enum)]
    pub loss_pixels: Option<LossPixelsArg>,
    /// The balanced loss's background weight, as a multiple of the labelled pixels' (3).
    #[arg(long, requires = "loss_pixels")]
    pub background_per_positive: Option<f64>,
    /// Do not validate the starting weights of --init-from before the first step (by
    /// default they are validated and stay `best` unless an epoch beats them).
    #[arg(long)]
    pub no_validate_start: bool,
    /// Strategy: start every network weight from this checkpoint (e.g. supervised
    /// pre-training on synthetic scenes) and fine-tune all of them; with
    /// --frozen-encoder, only the decoder (the GT-PCL bridge: a frozen arm's synthetic run).
    #[arg(long, conflicts_with = "init_encoder")]
    pub init_from: Option<PathBuf>,
    /// Epochs.
    #[arg(long)]
    pub epochs: Option<u64>,
    /// Stop after this many optimiser steps.
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// Also save `last` every this many steps (resume points within an epoch).
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Batch size.
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Strategy: start the encoder from this safetensors file and train jointly (GT-PCL[J]).
    #[arg(long, conflicts_with = "frozen_encoder")]
    pub init_encoder: Option<PathBuf>,
    /// Strategy: load the encoder from this file and freeze it (GT-PCL).
    #[arg(long)]
    pub frozen_encoder: Option<PathBuf>,
    /// Self-training: this checkpoint (e.g. a fine-tuned run's `best.safetensors`) labels
    /// the training images first; its confident grasps join their kept labels (the run
    /// folder's `pseudo_labels.json` has them, and their precision against the removed labels).
    #[arg(long)]
    pub teacher: Option<PathBuf>,
    /// With --teacher: the least quality of a grasp that becomes a label (0.5).
    #[arg(long, requires = "teacher")]
    pub pseudo_threshold: Option<f64>,
    /// With --teacher: at most this many pseudo-labels an image (3).
    #[arg(long, requires = "teacher")]
    pub pseudo_per_image: Option<usize>,
    /// With --teacher: the teacher's test-time augmentation (d4).
    #[arg(long, value_enum, requires = "teacher")]
    pub teacher_tta: Option<gtpcl_learn::tta::Tta>,
    /// Train without augmentation.
    #[arg(long)]
    pub no_augment: bool,
    /// Use at most this many training images.
    #[arg(long)]
    pub max_train_images: Option<usize>,
    /// libtorch threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Data-loading worker threads.
    #[arg(long)]
    pub workers: Option<usize>,
    /// Also write TensorBoard event files into this folder (loss per step; per epoch the
    /// mean loss, validation top-1 and loss, images/s).
    #[arg(long)]
    pub tensorboard: Option<std::path::PathBuf>,
    /// Forward passes in fp32 or bf16 autocast (AVX-512-BF16 / AMX; weights, loss and
    /// Adam stay fp32).
    #[arg(long, value_enum)]
    pub precision: Option<Precision>,
    /// Compute device.
    #[arg(long, value_enum)]
    pub device: Option<DeviceKind>,
    /// Read Jacquard's stereo depth.
    #[arg(long)]
    pub stereo: bool,
    /// REGRAD flags.
    #[command(flatten)]
    pub regrad: super::RegradArgs,
}

/// `--loss-pixels`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LossPixelsArg {
    /// Every pixel (SPEC §5).
    All,
    /// Balanced for sparse labels.
    Balanced,
}

impl LossPixelsArg {
    /// The loss pixels, the balanced loss with its default background share.
    pub fn pixels(self) -> gtpcl_nets::loss::LossPixels {
        match self {
            LossPixelsArg::All => gtpcl_nets::loss::LossPixels::All,
            LossPixelsArg::Balanced => gtpcl_nets::loss::LossPixels::BALANCED,
        }
    }
}

/// `gtpcl pretrain`
#[derive(Debug, Args)]
pub struct PretrainArgs {
    /// Image folder (any supported layout; labels are not read).
    pub dir: PathBuf,
    /// Run folder.
    #[arg(long, short)]
    pub out: PathBuf,
    /// Pre-train on the training and validation images of this split file (`gtpcl dataset
    /// split`) only, never its held-out ones: PCL on a fold's own images.
    #[arg(long)]
    pub split_file: Option<PathBuf>,
    /// Input channels.
    #[arg(long, value_enum, default_value = "rgbd")]
    pub modality: Modality,
    /// Encoder preset (gt or gt-small; gt-ssa for the SSA encoder).
    #[arg(long, value_enum, default_value = "gt")]
    pub network: Preset,
    /// View side.
    #[arg(long, default_value_t = 224)]
    pub size: usize,
    /// Positive threshold η.
    #[arg(long, default_value_t = gtpcl_learn::pcl::DEFAULT_ETA)]
    pub eta: f64,
    /// Temperature τ.
    #[arg(long, default_value_t = 0.3)]
    pub tau: f64,
    /// Epochs.
    #[arg(long, default_value_t = 30)]
    pub epochs: u64,
    /// Stop after this many steps.
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// Batch size.
    #[arg(long, default_value_t = 16)]
    pub batch_size: usize,
    /// Learning rate.
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// libtorch threads.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Also write TensorBoard event files into this folder (loss per step; per epoch the
    /// mean loss, validation top-1 and loss, images/s).
    #[arg(long)]
    pub tensorboard: Option<std::path::PathBuf>,
    /// Forward passes in fp32 or bf16 autocast (AVX-512-BF16 / AMX; weights, loss and
    /// Adam stay fp32).
    #[arg(long, value_enum)]
    pub precision: Option<Precision>,
    /// Compute device.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: DeviceKind,
    /// Replace an existing run.
    #[arg(long)]
    pub force: bool,
}

/// `gtpcl experiment`
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Which experiment (not with --config).
    #[arg(value_enum, required_unless_present = "config", conflicts_with = "config")]
    pub name: Option<ExperimentKind>,
    /// Labelled dataset folder (not with --config: the recipe names its data).
    #[arg(required_unless_present = "config")]
    pub dir: Option<PathBuf>,
    /// A recipe file (`recipes/<name>.toml`): its data, folds, stages, arms and
    /// comparisons; the flags below that a recipe sets are then refused.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// With --config: the same recipe scaled down (one seed, one fold, a few steps and
    /// scenes, 64² views), every stage run: a check that the recipe runs end to end.
    #[arg(long, requires = "config")]
    pub miniature: bool,
    /// With --config: where the synthetic scenes, PCL encoders and synthetic stages are
    /// kept, each in a folder keyed by its settings, so that other recipes with the same
    /// stage reuse it (default: the output folder).
    #[arg(long, value_name = "DIR", requires = "config")]
    pub shared: Option<PathBuf>,
    /// Output folder (re-running resumes: finished runs are skipped).
    #[arg(long, short)]
    pub out: PathBuf,
    /// Seeds per arm.
    #[arg(long, default_value_t = 3, conflicts_with = "config")]
    pub seeds: u64,
    /// Optimiser steps per supervised run.
    #[arg(long, default_value_t = 200, conflicts_with = "config")]
    pub budget_steps: u64,
    /// Optimiser steps per PCL pre-training.
    #[arg(long, default_value_t = 200, conflicts_with = "config")]
    pub pcl_steps: u64,
    /// Images for PCL (default: the dataset's own images, labels unused).
    #[arg(long, conflicts_with = "config")]
    pub pcl_data: Option<PathBuf>,
    /// GT preset of the arms (gt, gt-small).
    #[arg(long, value_enum, default_value = "gt", conflicts_with = "config")]
    pub network: Preset,
    /// View side.
    #[arg(long, default_value_t = 224, conflicts_with = "config")]
    pub size: usize,
    /// Input channels (where the experiment does not vary them).
    #[arg(long, value_enum, default_value = "rgbd", conflicts_with = "config")]
    pub modality: Modality,
    /// Split kind.
    #[arg(long, value_enum, default_value = "object-wise", conflicts_with = "config")]
    pub split: SplitKindArg,
    /// Held-out share.
    #[arg(long, default_value_t = 0.17, conflicts_with = "config")]
    pub test_fraction: f64,
    /// Sparse label ratio.
    #[arg(long, default_value_t = 0.3, conflicts_with = "config")]
    pub sparse_ratio: f64,
    /// Batch size.
    #[arg(long, default_value_t = 8, conflicts_with = "config")]
    pub batch_size: usize,
    /// Learning rate (supervised and PCL).
    #[arg(long, default_value_t = 1e-3, conflicts_with = "config")]
    pub lr: f64,
    /// libtorch threads.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Forward passes in fp32 or bf16 autocast (AVX-512-BF16 / AMX; weights, loss and
    /// Adam stay fp32).
    #[arg(long, value_enum, conflicts_with = "config")]
    pub precision: Option<Precision>,
    /// Cross-validation: `leave-one-object-out` (`leave-one-scene-out` on CBRGD) or a number
    /// of image-wise folds; each run is then scored on its held-out fold, chosen on a
    /// validation part of its training images (--val-fraction).
    #[arg(long, conflicts_with = "config")]
    pub folds: Option<String>,
    /// Share of each fold's training images (whole objects for leave-one-object-out)
    /// that validates and chooses `best`.
    #[arg(long, default_value_t = 0.2, conflicts_with = "config")]
    pub val_fraction: f64,
    /// Wall-clock minutes per supervised run (beside --budget-steps): an equal time budget.
    #[arg(long, conflicts_with = "config")]
    pub budget_minutes: Option<f64>,
    /// Synthetic scenes (`gtpcl synth`) for supervised pre-training of every network before
    /// it fine-tunes on the real labels (the `arms` experiment's bridge column).
    #[arg(long, conflicts_with = "config")]
    pub synth_data: Option<PathBuf>,
    /// Optimiser steps of the synthetic pre-training.
    #[arg(long, default_value_t = 300, conflicts_with = "config")]
    pub synth_steps: u64,
    /// Wall-clock minutes of the synthetic pre-training (beside --synth-steps).
    #[arg(long, conflicts_with = "config")]
    pub synth_minutes: Option<f64>,
    /// Learning rate of the fine-tuning after synthetic pre-training (default: --lr).
    #[arg(long, conflicts_with = "config")]
    pub finetune_lr: Option<f64>,
    /// Which pixels every run's loss reads, the synthetic pre-training's too (see `train
    /// --loss-pixels`; default: all).
    #[arg(long, value_enum, conflicts_with = "config")]
    pub loss_pixels: Option<LossPixelsArg>,
    /// The fine-tuning's loss pixels, when they differ from --loss-pixels.
    #[arg(long, value_enum, conflicts_with = "config")]
    pub finetune_loss_pixels: Option<LossPixelsArg>,
    /// Learning-rate schedule and initialisation of every run (see `train --schedule`).
    #[arg(long, value_enum, conflicts_with = "config")]
    pub schedule: Option<LrSchedule>,
    /// Write every job (PCL and synthetic pre-training, each run of the table) to this
    /// file with its command, folder and dependencies, and run none: for many machines.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["run", "collect"])]
    pub plan: Option<PathBuf>,
    /// Run job K of the plan only (its dependencies first; one that another process is
    /// running is waited for). Finished jobs are skipped, half-finished ones resume.
    #[arg(long, value_name = "K", conflicts_with = "collect")]
    pub run: Option<usize>,
    /// Write results.md, runs.json and the PNG from the runs that have finished so far.
    #[arg(long)]
    pub collect: bool,
    /// Another experiment's output folder to compare with, arm by arm (e.g. the recipe this
    /// one changes): the same arms', seeds' and folds' runs paired, per seed and image by
    /// image, as a section of results.md.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["plan", "run"])]
    pub against: Option<PathBuf>,
    /// REGRAD flags.
    #[command(flatten)]
    pub regrad: super::RegradArgs,
}

/// `gtpcl probe`
#[derive(Debug, Args)]
pub struct ProbeArgs {
    /// Labelled dataset folder.
    pub dir: PathBuf,
    /// Output folder (config.json, probe.json, probe.md, probe.png).
    #[arg(long, short)]
    pub out: PathBuf,
    /// A feature set `NAME=FILE`: GT's encoder with the encoder weights of FILE (a PCL
    /// encoder.safetensors or any GT checkpoint); repeat for several. The input pixels
    /// and the random-weight encoder are always probed as well.
    #[arg(long = "encoder", value_name = "NAME=FILE")]
    pub encoders: Vec<String>,
    /// GT preset the encoders were made with (gt, gt-small, gt-ssa).
    #[arg(long, value_enum, default_value = "gt")]
    pub network: Preset,
    /// View side.
    #[arg(long, default_value_t = 224)]
    pub size: usize,
    /// Input channels.
    #[arg(long, value_enum, default_value = "rgbd")]
    pub modality: Modality,
    /// `leave-one-object-out` or a number of image-wise folds.
    #[arg(long, default_value = "leave-one-object-out")]
    pub folds: String,
    /// Share of each training image's rectangles the probe is fitted on.
    #[arg(long, default_value_t = 0.3)]
    pub label_ratio: f64,
    /// Ridge penalty per training cell.
    #[arg(long, default_value_t = gtpcl_learn::probe::DEFAULT_RIDGE)]
    pub ridge: f64,
    /// Seed (random-weight encoder, sparse subsets).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// libtorch threads.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Replace an existing output folder.
    #[arg(long)]
    pub force: bool,
}

/// `gtpcl fit`
#[derive(Debug, Args)]
pub struct FitArgs {
    /// Your dataset folder, in any supported layout (Cornell, Jacquard, the ivalab crops,
    /// REGRAD, CBRGD), labelled as sparsely as you like.
    pub data: PathBuf,
    /// Output folder: model.safetensors (for predict and serve), report.md, fit.json,
    /// the runs.
    #[arg(long)]
    pub out: PathBuf,
    /// The recipe's arm to fit: GT-PCL[J], GT, GR-ConvNet or GG-CNN with the built-in
    /// recipe (default: GR-ConvNet, the best mean on results/tta.md's 6 held-out folders × 3
    /// seeds with the test-time augmentation validation chose; with --recipe, its first arm
    /// unless it has a GR-ConvNet).
    #[arg(long, value_name = "ARM")]
    pub network: Option<String>,
    /// A recipe file instead of the built-in one (recipes/cornell-folders.toml): its
    /// stages, budgets and arms; its data and folds are replaced by yours.
    #[arg(long)]
    pub recipe: Option<PathBuf>,
    /// Input channels (default: what the images have, RGB-D where there is depth).
    #[arg(long, value_enum)]
    pub modality: Option<Modality>,
    /// Share of each image's rectangles to train on (1: every label you gave).
    #[arg(long, default_value_t = 1.0)]
    pub label_ratio: f64,
    /// A split file (gtpcl dataset split) whose test part is held out and scored once at
    /// the end (default: every image trains, a validation part is carved from them).
    #[arg(long)]
    pub split: Option<PathBuf>,
    /// Where the synthetic scenes, PCL encoders and synthetic stages are kept, keyed by
    /// their settings and reused by every later fit (default: $GTPCL_CACHE, else
    /// $XDG_CACHE_HOME/gtpcl, else ~/.cache/gtpcl).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// libtorch threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub level: gtpcl_infer::card::LevelArgs,
}
