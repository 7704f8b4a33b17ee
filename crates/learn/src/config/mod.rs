//! Training settings: one struct with the paper's defaults (SPEC §5), read from TOML,
//! overridden by flags, validated with messages that name the field, and written
//! beside every run as `config.json` (and inside every checkpoint).
//!
//! Choices the SPEC leaves open, taken as the field does: the default split is Cornell's
//! image-wise 90/10 (seed 0); the last incomplete batch of an epoch is kept (PyTorch's
//! `DataLoader` default, as the reference baselines train; batch norm here normalises
//! over the spatial positions too, so a short batch is harmless); validation uses the
//! un-augmented view and every rectangle.

use crate::error::{LearnError, Result};
use gtpcl_data::pipeline::PipelineConfig;
use gtpcl_data::split::SplitKind;
use gtpcl_data::transform::AugmentConfig;
use gtpcl_data::{Format, JacquardDepth, Modality};
use gtpcl_grasp::metric::MetricConfig;
use gtpcl_grasp::postprocess::PostprocessConfig;
use gtpcl_nets::precision::Precision;
use gtpcl_nets::NetworkConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

mod optim;
pub(crate) mod pseudo;
mod strategy;
pub use optim::{Init, LrDecay, LrSchedule, OptimConfig};
pub use pseudo::PseudoLabels;
pub use strategy::Strategy;

/// Everything that decides a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Data, split, modality, labels and augmentation.
    pub data: DataConfig,
    /// The network (`network = "gt" | "gr-conv-net" | "gg-cnn"` and its settings).
    pub network: NetworkConfig,
    /// Loss and optimiser.
    #[serde(default)]
    pub optim: OptimConfig,
    /// How the encoder starts and whether it learns.
    #[serde(default)]
    pub strategy: Strategy,
    /// Epochs, step budget, checkpoints.
    #[serde(default)]
    pub schedule: Schedule,
    /// Validation.
    #[serde(default)]
    pub eval: EvalConfig,
    /// Seed of initialisation, data order, augmentation, sparse subsets and dropout.
    #[serde(default)]
    pub seed: u64,
    /// Where and how fast; does not change the numbers on CPU for a fixed thread count.
    #[serde(default)]
    pub runtime: Runtime,
}

/// Which data and how it is prepared.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// Dataset folder.
    pub dir: PathBuf,
    /// Layout; detected when absent.
    #[serde(default)]
    pub format: Option<Format>,
    /// Jacquard depth file.
    #[serde(default)]
    pub jacquard_depth: JacquardDepth,
    /// REGRAD: the grasp part's root and the vertical-score filter (left out of the JSON
    /// at their defaults, so that configs of other datasets read and hash as before).
    #[serde(default, skip_serializing_if = "gtpcl_data::formats::regrad::RegradOptions::is_default")]
    pub regrad: gtpcl_data::formats::regrad::RegradOptions,
    /// How to split into training and validation images.
    #[serde(default = "default_split")]
    pub split: SplitKind,
    /// A split file (`gtpcl dataset split`) used instead of `split`.
    #[serde(default)]
    pub split_file: Option<PathBuf>,
    /// Input channels.
    #[serde(default)]
    pub modality: Modality,
    /// View side in pixels (224; a multiple of 32).
    #[serde(default = "default_size")]
    pub size: usize,
    /// Share of each training image's rectangles kept (SPEC: 0.3 for sparse).
    #[serde(default = "one")]
    pub label_ratio: f64,
    /// Training augmentation; `None` trains on the plain view.
    #[serde(default = "default_augment")]
    pub augment: Option<AugmentConfig>,
    /// Use at most this many training images (the first of the split), for quick runs.
    #[serde(default)]
    pub max_train_images: Option<usize>,
    /// Share of the training images (whole objects where the split holds out objects)
    /// carved into a validation part that chooses `best`; the held-out part is then
    /// scored once at the end. `None`: validate on the held-out part (older protocol).
    #[serde(default)]
    pub val_fraction: Option<f64>,
    /// Self-training: a teacher's confident grasps on the training images added to their
    /// kept labels (left out of the JSON when absent, so other configs hash as before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pseudo: Option<PseudoLabels>,
    /// Level the table out of every view's depth, in training and validation, and record it
    /// in the model card so that `eval`, `predict` and `serve` level too
    /// ([`gtpcl_data::level`]; left out of the JSON when off, so other configs hash as before).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub level_depth: bool,
}

fn default_split() -> SplitKind {
    SplitKind::ImageWise { test_fraction: 0.1, seed: 0 }
}
fn default_size() -> usize {
    gtpcl_grasp::encoding::INPUT_SIZE
}
fn one() -> f64 {
    1.0
}
fn default_augment() -> Option<AugmentConfig> {
    Some(AugmentConfig::default())
}

impl DataConfig {
    /// Defaults for a dataset folder.
    pub fn new(dir: PathBuf) -> Self {
        DataConfig {
            dir,
            format: None,
            jacquard_depth: JacquardDepth::default(),
            regrad: Default::default(),
            split: default_split(),
            split_file: None,
            modality: Modality::Rgbd,
            size: default_size(),
            label_ratio: 1.0,
            augment: default_augment(),
            max_train_images: None,
            val_fraction: None,
            pseudo: None,
            level_depth: false,
        }
    }

    /// The pipeline settings for training (`training`) or validation views.
    pub fn pipeline(&self, seed: u64, training: bool) -> PipelineConfig {
        PipelineConfig {
            size: self.size,
            modality: self.modality,
            augment: if training { self.augment } else { None },
            label_ratio: if training { self.label_ratio } else { 1.0 },
            seed,
            frame: None,
            level_depth: self.level_depth,
        }
    }
}

/// How long to train and when to save.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Schedule {
    /// Epochs (passes over the training images).
    pub epochs: u64,
    /// Stop after this many optimiser steps in all, if sooner.
    pub max_steps: Option<u64>,
    /// Also save `last` every this many steps within an epoch (resume points).
    pub checkpoint_every: Option<u64>,
    /// Log the training loss every this many steps.
    pub log_every: u64,
    /// Stop after this many minutes of training wall clock in all (resumes add up), if
    /// sooner; the run is then not reproducible step for step, the steps done are
    /// reported.
    pub max_minutes: Option<f64>,
}

impl Default for Schedule {
    fn default() -> Self {
        Schedule { epochs: 30, max_steps: None, checkpoint_every: None, log_every: 10, max_minutes: None }
    }
}

/// Validation by the rectangle metric.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Thresholds, IoU mode and top-k.
    pub metric: MetricConfig,
    /// Map smoothing and peak picking.
    pub postprocess: PostprocessConfig,
    /// Validate every this many epochs (and after the last).
    pub every: u64,
    /// Batch size of inference.
    pub batch_size: usize,
    /// A run that starts from a whole trained checkpoint (fine-tuning) validates it before
    /// its first step, so `best` can be the start when no epoch beats it on validation
    /// (true).
    pub validate_start: bool,
    /// The held-out part is also scored with these test-time transforms averaged (the chosen
    /// checkpoint; validation, which chooses it, stays one plain pass). Off: not written, so
    /// configs without it keep their form and hashes.
    #[serde(default, skip_serializing_if = "crate::tta::Tta::is_off")]
    pub tta: crate::tta::Tta,
    /// Every predicted opening wider than this many millimetres is narrowed to it before
    /// the metric and the trial, as a gripper opens no wider than its range (synthetic
    /// scenes only: they give the scale). None: not written, so configs keep their hashes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_opening_mm: Option<f64>,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            metric: MetricConfig::default(),
            postprocess: PostprocessConfig::default(),
            every: 1,
            batch_size: 8,
            validate_start: true,
            tta: crate::tta::Tta::Off,
            max_opening_mm: None,
        }
    }
}

/// Compute device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum DeviceKind {
    /// The CPU (default).
    #[default]
    Cpu,
    /// The first CUDA GPU (an error when libtorch sees none).
    Cuda,
}

impl DeviceKind {
    /// The libtorch device, or an error saying why CUDA is not available.
    pub fn resolve(self) -> Result<tch::Device> {
        match self {
            DeviceKind::Cpu => Ok(tch::Device::Cpu),
            DeviceKind::Cuda if tch::Cuda::is_available() => Ok(tch::Device::Cuda(0)),
            DeviceKind::Cuda => {
                let linked = std::fs::read_to_string("/proc/self/maps")
                    .map(|m| m.contains("libtorch_cuda.so"))
                    .unwrap_or(false);
                Err(LearnError::Device(format!(
                    "cuda was asked for, but libtorch sees no CUDA GPU ({} devices); {}",
                    tch::Cuda::device_count(),
                    if linked {
                        "this binary has libtorch's CUDA part loaded, so the GPU or its driver is missing here"
                    } else {
                        "this binary was built without libtorch's CUDA part (a CPU-only torch wheel)"
                    }
                )))
            }
        }
    }
}

/// Where and how fast.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Runtime {
    /// Compute device.
    pub device: DeviceKind,
    /// libtorch intra-op threads (default: all cores).
    pub threads: Option<usize>,
    /// Data-loading worker threads (2).
    pub workers: usize,
    /// Batches prepared ahead (2).
    pub prefetch: usize,
    /// MiB of decoded samples kept in memory across epochs (2048; 0: decode every time).
    /// Does not change the numbers.
    pub cache_mib: usize,
    /// fp32 or bf16-autocast forwards (weights, loss, Adam stay fp32); bf16 changes the numbers.
    pub precision: Precision,
}

impl Default for Runtime {
    fn default() -> Self {
        Runtime {
            device: DeviceKind::Cpu,
            threads: None,
            workers: 2,
            prefetch: 2,
            cache_mib: 2048,
            precision: Precision::Fp32,
        }
    }
}

pub use gtpcl_nets::Preset;

/// Largest network input side, pixels (the paper trains at 224; 2048 refuses what no machine trains).
pub const MAX_INPUT_SIZE: usize = 2048;

/// Checks a network input side: in 64..=[`MAX_INPUT_SIZE`] and a multiple of `multiple`
/// ([`NetworkConfig::input_multiple`]: 32 for GT and PCL, 4 for the CNNs).
pub fn check_size(size: usize, multiple: usize) -> std::result::Result<(), String> {
    if (64..=MAX_INPUT_SIZE).contains(&size) && size.is_multiple_of(multiple) {
        Ok(())
    } else {
        Err(format!("{size} must be a multiple of {multiple} in 64..={MAX_INPUT_SIZE}"))
    }
}

/// Refuses levelling (`on`) for a `modality` without depth, naming `field`
/// ([`gtpcl_data::level::check_input`]).
pub fn check_levelling(on: bool, modality: Modality, field: &str) -> Result<()> {
    gtpcl_data::level::check_input(on, modality).map_err(|e| match e {
        gtpcl_data::DataError::Invalid(f) => LearnError::config(field, f.msg),
        e => e.into(),
    })
}

/// Rejects a network config that cannot be built, naming the field under `network.`
/// (the checks are the network's own: [`NetworkConfig::validate`]).
pub fn validate_network(n: &NetworkConfig) -> Result<()> {
    n.validate().map_err(|e| match e {
        gtpcl_nets::NetError::Config(f) => LearnError::config(&format!("network.{}", f.field), f.msg),
        e => e.into(),
    })
}

impl TrainConfig {
    /// Defaults (GT, RGB-D, dense labels) for a dataset folder.
    pub fn new(dir: PathBuf) -> Self {
        TrainConfig {
            data: DataConfig::new(dir),
            network: Preset::Gt.config(4),
            optim: OptimConfig::default(),
            strategy: Strategy::Scratch,
            schedule: Schedule::default(),
            eval: EvalConfig::default(),
            seed: 0,
            runtime: Runtime::default(),
        }
    }

    /// Reads a TOML file (unknown keys are errors).
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        let text = gtpcl_data::io::read_text(path)?;
        Self::from_toml_str(&text).map_err(|msg| LearnError::ConfigFile { path: path.to_path_buf(), msg })
    }

    /// Parses TOML text; the error is the parser's message with line and column.
    pub fn from_toml_str(text: &str) -> std::result::Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    /// Rejects impossible settings, naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, m: String| Err(LearnError::config(f, m));
        self.optim.validate()?;
        let d = &self.data;
        check_size(d.size, self.network.input_multiple()).map_err(|m| LearnError::config("data.size", m))?;
        d.regrad.validate().map_err(|e| LearnError::config("data.regrad.min_vertical", e.to_string()))?;
        d.split.validate().map_err(|e| match e {
            gtpcl_data::DataError::Invalid(gtpcl_grasp::FieldError { field, msg }) => {
                LearnError::config(&format!("data.{field}"), msg)
            }
            e => e.into(),
        })?;
        gtpcl_data::sparse::validate_ratio(d.label_ratio)
            .map_err(|e| LearnError::config("data.label_ratio", e.to_string()))?;
        if let Some(a) = &d.augment {
            a.validate().map_err(|e| LearnError::config("data.augment", e.to_string()))?;
        }
        check_levelling(d.level_depth, d.modality, "data.level_depth")?;
        if d.max_train_images == Some(0) {
            return bad("data.max_train_images", "must be at least 1".into());
        }
        if let Some(p) = &d.pseudo {
            p.validate()?;
        }
        if let Some(f) = d.val_fraction {
            if !(f > 0.0 && f < 1.0) {
                return bad("data.val_fraction", format!("{f} is not in (0, 1)"));
            }
        }
        let want = d.modality.channels() as i64;
        let have = self.network.in_channels();
        if want != have {
            return bad(
                "network.in_channels",
                format!("{have} does not match modality {} ({want} channels)", d.modality.name()),
            );
        }
        validate_network(&self.network)?;
        if self.optim.init == Init::TruncNormal && !matches!(self.network, NetworkConfig::Gt(_)) {
            return bad(
                "optim.init",
                "trunc-normal is GT's (transformer) initialisation; the baselines keep the default".into(),
            );
        }
        if self.strategy.encoder().is_some() && !matches!(self.network, NetworkConfig::Gt(_)) {
            return bad(
                "strategy",
                format!("{} needs the GT network (it has an encoder)", self.strategy.name()),
            );
        }
        if self.schedule.epochs == 0 {
            return bad("schedule.epochs", "must be at least 1".into());
        }
        if self.schedule.max_steps == Some(0) || self.schedule.checkpoint_every == Some(0) {
            return bad("schedule", "max_steps and checkpoint_every must be at least 1".into());
        }
        if self.schedule.log_every == 0 {
            return bad("schedule.log_every", "must be at least 1".into());
        }
        if let Some(m) = self.schedule.max_minutes {
            if !(m.is_finite() && m > 0.0) {
                return bad("schedule.max_minutes", format!("{m} must be a positive number"));
            }
        }
        self.eval
            .metric
            .validate()
            .map_err(|e| LearnError::config(&format!("eval.metric.{}", e.field), e.msg))?;
        self.eval
            .postprocess
            .validate()
            .map_err(|e| LearnError::config(&format!("eval.postprocess.{}", e.field), e.msg))?;
        if self.eval.every == 0 || self.eval.batch_size == 0 {
            return bad("eval", "every and batch_size must be at least 1".into());
        }
        if self.runtime.workers == 0 || self.runtime.prefetch == 0 || self.runtime.threads == Some(0) {
            return bad("runtime", "workers, prefetch and threads must be at least 1".into());
        }
        Ok(())
    }

    /// The config as pretty JSON (the run's `config.json`).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("configs serialise")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_fills_defaults_and_names_bad_fields() {
        let c = TrainConfig::from_toml_str(
            "seed = 3\n[data]\ndir = \"d\"\nmodality = \"depth\"\nlabel_ratio = 0.3\n\
             [network]\nnetwork = \"gg-cnn\"\nin_channels = 1\n[optim]\nlr = 0.001\n",
        )
        .unwrap();
        assert_eq!(c.seed, 3);
        assert_eq!(c.optim.batch_size, 16);
        assert_eq!(c.optim.lr, 0.001);
        assert_eq!(c.data.size, 224);
        c.validate().unwrap();

        let e =
            TrainConfig::from_toml_str("[data]\ndir = \"d\"\nbogus = 1\n[network]\nnetwork = \"gg-cnn\"\n")
                .unwrap_err();
        assert!(e.contains("bogus") && e.contains("line 3"), "{e}");

        let gt = TrainConfig::from_toml_str(
            "[data]\ndir = \"d\"\n[network]\nnetwork = \"gt\"\nin_channels = 4\ndims = [32, 64]\n",
        )
        .unwrap();
        assert!(matches!(&gt.network, NetworkConfig::Gt(g) if g.dims == [32, 64] && g.heads == [4, 8]));
    }

    #[test]
    fn impossible_values_are_refused_by_field() {
        let base = TrainConfig::new("d".into());
        base.validate().unwrap();
        type Edit = Box<dyn Fn(&mut TrainConfig)>;
        let cases: Vec<(Edit, &str)> = vec![
            (Box::new(|c| c.optim.lr = -1.0), "optim.lr"),
            (Box::new(|c| c.optim.lr = f64::NAN), "optim.lr"),
            (Box::new(|c| c.optim.batch_size = 0), "optim.batch_size"),
            (Box::new(|c| c.data.size = 100), "data.size"),
            (Box::new(|c| c.data.label_ratio = 0.0), "data.label_ratio"),
            (Box::new(|c| c.data.modality = Modality::Rgb), "network.in_channels"),
            (
                Box::new(|c| {
                    c.data.modality = Modality::Rgb;
                    c.network = Preset::Gt.config(3);
                    c.data.level_depth = true;
                }),
                "data.level_depth",
            ),
            (Box::new(|c| c.schedule.epochs = 0), "schedule.epochs"),
            (Box::new(|c| c.schedule.max_minutes = Some(0.0)), "schedule.max_minutes"),
            (Box::new(|c| c.data.val_fraction = Some(1.0)), "data.val_fraction"),
            (Box::new(|c| c.optim.map_weights = [0.0; 4]), "optim.map_weights"),
            (Box::new(|c| c.optim.min_lr_ratio = 2.0), "optim.min_lr_ratio"),
            (
                Box::new(|c| {
                    c.optim.loss_pixels =
                        gtpcl_nets::loss::LossPixels::Balanced { background_per_positive: 0.0 }
                }),
                "optim.loss_pixels.background_per_positive",
            ),
            (Box::new(|c| c.data.size = 4096), "data.size"),
            (
                Box::new(|c| c.data.split = SplitKind::ObjectWise { test_fraction: 5.17, seed: 0 }),
                "data.split.test_fraction",
            ),
            (Box::new(|c| c.data.split = SplitKind::KFold { folds: 3, fold: 3, seed: 0 }), "data.split.fold"),
            (Box::new(|c| c.eval.metric.iou_threshold = f64::NAN), "eval.metric.iou_threshold"),
            (Box::new(|c| c.eval.metric.top_k = 0), "eval.metric.top_k"),
            (Box::new(|c| c.eval.postprocess.quality_sigma = 1e9), "eval.postprocess.quality_sigma"),
            (Box::new(|c| c.eval.postprocess.threshold = f32::INFINITY), "eval.postprocess.threshold"),
            (
                Box::new(|c| {
                    if let NetworkConfig::Gt(g) = &mut c.network {
                        g.dims = [64, 100_000];
                    }
                }),
                "network.dims[1]",
            ),
            (
                Box::new(|c| c.network = NetworkConfig::GrConvNet { in_channels: 4, channels: 0 }),
                "network.channels",
            ),
            (
                Box::new(|c| {
                    c.network = Preset::GgCnn.config(4);
                    c.strategy = Strategy::Frozen { encoder: "e".into(), start: None };
                }),
                "strategy",
            ),
        ];
        for (edit, field) in cases {
            let mut c = base.clone();
            edit(&mut c);
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(field), "{field}: {e}");
        }
    }

    #[test]
    fn config_round_trips_through_json_and_toml() {
        let mut c = TrainConfig::new("data/x".into());
        c.strategy = Strategy::Frozen { encoder: "pcl.safetensors".into(), start: None };
        c.schedule.max_steps = Some(5);
        // A float that serde_json's default (fast) parser reads back one ulp off, found
        // by fuzzing: the round trip must be exact, or a resumed run would differ.
        c.optim.lr = 1e-81;
        let back: TrainConfig = serde_json::from_str(&c.to_json()).unwrap();
        assert_eq!(back, c);
        let t = toml::to_string(&c).unwrap();
        assert_eq!(TrainConfig::from_toml_str(&t).unwrap(), c);
    }
}
