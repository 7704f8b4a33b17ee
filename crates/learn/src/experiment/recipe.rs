//! Recipes: a study as a checked-in file (`recipes/<name>.toml`) that `gtpcl experiment
//! --config` runs through the experiment's plan / run / collect. A recipe names its data
//! and folds, the stages every arm goes through — synthetic scenes (generated), PCL on
//! them, a supervised stage on their every label, then fine-tuning on the fold's sparse
//! real labels — each stage's budget, loss and learning rate, the arms (a network, how it
//! uses PCL, its own budgets where they differ) and the pairs of arms whose paired leads
//! the table reports. Every setting a run depends on is in the file, so the file and the
//! commit reproduce the table; `--miniature` scales every budget down (one seed, two
//! folds, a few steps and scenes) and runs every stage, for CI.

use crate::config::{LrSchedule, Preset};
use crate::error::{LearnError, Result};
use gtpcl_data::Modality;
use gtpcl_nets::loss::LossPixels;
use gtpcl_nets::precision::Precision;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

use super::{ExperimentConfig, Folds, Kind, SynthPretrain};
use crate::config::TrainConfig;
use crate::run::{files, Progress};
use gtpcl_data::synth::{Appearance, LabParts, Shapes, SynthConfig};

/// A recipe file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recipe {
    /// The study's name (its `results/<name>.md`).
    pub name: String,
    /// What the study asks, in a sentence (printed at the head of its table).
    #[serde(default)]
    pub question: String,
    /// Seeds `0..seeds` of every arm.
    #[serde(default = "three")]
    pub seeds: u64,
    /// The labelled data and how it is folded.
    pub data: RecipeData,
    /// Synthetic scenes made for the PCL and supervised stages (`gtpcl synth`'s generator).
    #[serde(default)]
    pub scenes: Option<ScenesStage>,
    /// PCL pre-training of GT's encoder, for the arms that use it.
    #[serde(default)]
    pub pcl: Option<PclStage>,
    /// Supervised training on every label of the synthetic scenes before the real labels.
    #[serde(default)]
    pub synthetic: Option<SyntheticStage>,
    /// Training on the fold's sparse real labels.
    pub finetune: FinetuneStage,
    /// The arms (rows of the table).
    pub arms: Vec<RecipeArm>,
    /// Pairs `[A, B]` of arm names: the table gives A − B paired on each seed and fold,
    /// and image by image with the exact sign test.
    #[serde(default)]
    pub compare: Vec<[String; 2]>,
    /// Forward passes in fp32 or bf16 autocast, every stage.
    #[serde(default)]
    pub precision: Precision,
    /// Learning-rate schedule and initialisation of every supervised run (`paper`).
    #[serde(default)]
    pub schedule: Option<LrSchedule>,
    /// Also score every run's held-out part with these test-time transforms averaged
    /// (`off`, `flip`, `turns`, `d4`); the table gets a section for it.
    #[serde(default)]
    pub tta: crate::tta::Tta,
}

fn three() -> u64 {
    3
}
fn default_size() -> usize {
    128
}
fn default_ratio() -> f64 {
    0.3
}
fn default_val() -> f64 {
    0.2
}
fn default_batch() -> usize {
    8
}

/// The labelled data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecipeData {
    /// Dataset folder (relative paths are taken from the working folder).
    pub dir: PathBuf,
    /// Input channels.
    pub modality: Modality,
    /// View side (128).
    #[serde(default = "default_size")]
    pub size: usize,
    /// How the data is folded: `{ kind = "leave-one-object-out" }`, `{ kind =
    /// "leave-one-folder-out" }` or `{ kind = "k-fold", folds = 5 }`.
    pub folds: Folds,
    /// Share of each real training image's rectangles kept (0.3).
    #[serde(default = "default_ratio")]
    pub label_ratio: f64,
    /// Share of each fold's training images (whole objects or folders where the fold holds
    /// those out) that validates and chooses `best` (0.2).
    #[serde(default = "default_val")]
    pub val_fraction: f64,
    /// Batch size of every stage (8).
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    /// Run the first this many folds only (`--miniature` sets it; `None`: every fold).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_folds: Option<usize>,
    /// Level the table out of the depth of every stage's views (scenes, PCL, real images)
    /// and of every scored image; the models' cards say so, and `eval`, `predict` and
    /// `serve` follow them (false).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub level_depth: bool,
}

/// Synthetic scenes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenesStage {
    /// How many.
    pub scenes: usize,
    /// Image side (1024, as Jacquard's).
    pub size: usize,
    /// Generator seed (the same scenes for every seed of the arms).
    #[serde(default)]
    pub seed: u64,
    /// How they look (`"studio"`, `"lab"` or `"mixed"`); the same objects and labels
    /// whatever the look.
    #[serde(default, skip_serializing_if = "Appearance::is_default")]
    pub appearance: Appearance,
    /// Parts of the lab look switched off, e.g. `lab = { highlights = false }`.
    #[serde(default, skip_serializing_if = "LabParts::is_all")]
    pub lab: LabParts,
    /// Which object kinds they draw (`"classic"`, the default, or `"with-thin"`, which adds
    /// lattices and rods).
    #[serde(default, skip_serializing_if = "Shapes::is_default")]
    pub shapes: Shapes,
    /// Finger clearance each side of a label's opening, mm (the generator's 5 when absent,
    /// which keeps the scenes' folder name).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label_clearance_mm: Option<f64>,
}

/// Where PCL takes its images.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PclImages {
    /// The recipe's synthetic scenes.
    Scenes,
    /// A folder of images (labels unused); never one that holds the folds' images.
    Dir(PathBuf),
}

/// PCL pre-training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PclStage {
    /// Optimiser steps.
    pub steps: u64,
    /// Learning rate (1e-3).
    #[serde(default = "lr_1e3")]
    pub lr: f64,
    /// Its images (`"scenes"`, or `{ dir = "…" }`).
    #[serde(default = "scenes")]
    pub images: PclImages,
    /// One encoder for every seed, pre-trained with this seed; `None`: one per seed.
    #[serde(default)]
    pub seed: Option<u64>,
}

fn lr_1e3() -> f64 {
    1e-3
}
fn scenes() -> PclImages {
    PclImages::Scenes
}

/// The supervised stage on synthetic scenes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SyntheticStage {
    /// Optimiser steps (an arm may set its own).
    pub steps: u64,
    /// Learning rate (1e-3).
    #[serde(default = "lr_1e3")]
    pub lr: f64,
    /// Which pixels the loss reads (`{ kind = "all" }`, SPEC §5's).
    #[serde(default)]
    pub loss: LossPixels,
}

/// Training on the real labels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FinetuneStage {
    /// Optimiser steps (an arm may set its own).
    pub steps: u64,
    /// Learning rate.
    pub lr: f64,
    /// Which pixels the loss reads (`{ kind = "balanced", background_per_positive = 3.0 }`
    /// for sparse labels).
    #[serde(default)]
    pub loss: LossPixels,
}

/// How an arm uses PCL.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PclUse {
    /// Not at all (random initialisation).
    #[default]
    None,
    /// PCL's encoder as the start, every weight trained (GT-PCL[J]).
    Joint,
    /// PCL's encoder frozen, the decoder trained (the paper's GT-PCL).
    Frozen,
}

/// One arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecipeArm {
    /// Its row in the table.
    pub name: String,
    /// The network.
    pub network: Preset,
    /// How it uses PCL (GT presets only).
    #[serde(default)]
    pub pcl: PclUse,
    /// Its fine-tuning steps, where they differ from `finetune.steps`.
    #[serde(default)]
    pub steps: Option<u64>,
    /// Its synthetic stage's steps, where they differ from `synthetic.steps`.
    #[serde(default)]
    pub synthetic_steps: Option<u64>,
    /// Self-training: each run starts as its own network's fine-tuning does and trains on
    /// the kept labels plus the confident grasps of a teacher arm's run of the same seed
    /// and fold (its `best`), found on the fold's training images only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub self_training: Option<SelfTraining>,
}

/// An arm's teacher and which of its grasps become labels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelfTraining {
    /// The teacher arm (listed before this one).
    pub teacher: String,
    /// A teacher grasp becomes a label when its quality is at least this (0.5).
    #[serde(default = "crate::config::pseudo::default_threshold")]
    pub threshold: f64,
    /// At most this many per image, strongest first (3).
    #[serde(default = "crate::config::pseudo::default_per_image")]
    pub per_image: usize,
    /// The teacher's maps averaged over these transforms (`d4`).
    #[serde(default = "crate::config::pseudo::default_tta")]
    pub tta: crate::tta::Tta,
}

impl SelfTraining {
    /// The settings of a run whose teacher checkpoint is `teacher`.
    pub fn pseudo(&self, teacher: PathBuf) -> crate::config::PseudoLabels {
        crate::config::PseudoLabels {
            teacher,
            threshold: self.threshold,
            per_image: self.per_image,
            tta: self.tta,
        }
    }
}

impl RecipeArm {
    /// Whether the network is a GT preset.
    pub fn is_gt(&self) -> bool {
        matches!(self.network.config(1), gtpcl_nets::NetworkConfig::Gt(_))
    }
}

/// How `--miniature` scales a recipe.
pub const MINIATURE_STEPS: u64 = 2;
/// Scenes of a miniature.
pub const MINIATURE_SCENES: usize = 6;
/// Folds of a miniature (the first ones): one, which runs every stage and gives every table
/// and paired lead (a seed's lead over one fold); more only cost CI time.
pub const MINIATURE_FOLDS: usize = 1;

impl Recipe {
    /// Reads and checks a recipe file.
    pub fn load(path: &Path) -> Result<Recipe> {
        let text = std::fs::read_to_string(path).map_err(|e| LearnError::io(path, e))?;
        let r: Recipe = toml::from_str(&text)
            .map_err(|e| LearnError::ConfigFile { path: path.to_path_buf(), msg: e.to_string() })?;
        r.validate().map_err(|e| LearnError::ConfigFile { path: path.to_path_buf(), msg: e.to_string() })?;
        Ok(r)
    }

    /// Rejects what cannot run, naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, m: String| Err(LearnError::config(f, m));
        if self.seeds == 0 {
            return bad("seeds", "must be at least 1".into());
        }
        if self.arms.is_empty() {
            return bad("arms", "a recipe needs at least one [[arms]]".into());
        }
        crate::config::check_levelling(self.data.level_depth, self.data.modality, "data.level_depth")?;
        for (i, a) in self.arms.iter().enumerate() {
            if self.arms[..i].iter().any(|b| b.name == a.name) {
                return bad("arms.name", format!("`{}` names two arms", a.name));
            }
            if a.pcl != PclUse::None && !a.is_gt() {
                return bad(
                    "arms.pcl",
                    format!("arm `{}`: PCL pre-trains GT's encoder; {:?} has none", a.name, a.network),
                );
            }
            if a.pcl != PclUse::None && self.pcl.is_none() {
                return bad("pcl", format!("arm `{}` uses PCL but the recipe has no [pcl] stage", a.name));
            }
            if a.synthetic_steps.is_some() && self.synthetic.is_none() {
                return bad(
                    "arms.synthetic_steps",
                    format!("arm `{}`: the recipe has no [synthetic] stage", a.name),
                );
            }
            if let Some(st) = &a.self_training {
                if !self.arms[..i].iter().any(|b| b.name == st.teacher) {
                    return bad(
                        "arms.self_training.teacher",
                        format!("arm `{}`: `{}` is not an arm listed before it", a.name, st.teacher),
                    );
                }
                st.pseudo(PathBuf::new()).validate().map_err(|e| {
                    LearnError::config("arms.self_training", format!("arm `{}`: {e}", a.name))
                })?;
            }
            if a.steps == Some(0) || a.synthetic_steps == Some(0) {
                return bad("arms.steps", format!("arm `{}`: a stage of 0 steps", a.name));
            }
        }
        for [a, b] in &self.compare {
            for n in [a, b] {
                if !self.arms.iter().any(|x| &x.name == n) {
                    return bad("compare", format!("`{n}` is not an arm of the recipe"));
                }
            }
        }
        let needs_scenes =
            self.synthetic.is_some() || self.pcl.as_ref().is_some_and(|p| p.images == PclImages::Scenes);
        if needs_scenes && self.scenes.is_none() {
            return bad("scenes", "the synthetic stage and PCL on `scenes` need a [scenes] stage".into());
        }
        if let Some(s) = &self.scenes {
            if s.scenes < 2 {
                return bad("scenes.scenes", format!("{} scenes: need at least 2", s.scenes));
            }
            s.lab.check(s.appearance).or_else(|m| bad("scenes.lab", m))?;
            synth_config(s).validate().or_else(|e| bad("scenes", e.to_string()))?;
        }
        if self.data.first_folds == Some(0) {
            return bad("data.first_folds", "must be at least 1".into());
        }
        if self.finetune.steps == 0 || self.synthetic.is_some_and(|s| s.steps == 0) {
            return bad("finetune.steps", "every stage needs at least 1 step".into());
        }
        if self.pcl.as_ref().is_some_and(|p| p.steps == 0) {
            return bad("pcl.steps", "must be at least 1".into());
        }
        Ok(())
    }

    /// The same recipe scaled down: one seed, the first [`MINIATURE_FOLDS`] folds, every
    /// stage [`MINIATURE_STEPS`] steps (an arm's own budgets too), [`MINIATURE_SCENES`]
    /// scenes of 256², the views at 64²; every stage still runs.
    pub fn miniature(&self) -> Recipe {
        let mut r = self.clone();
        r.seeds = 1;
        r.data.size = r.data.size.min(64);
        r.data.first_folds = Some(r.data.first_folds.map_or(MINIATURE_FOLDS, |n| n.min(MINIATURE_FOLDS)));
        if let Some(s) = &mut r.scenes {
            s.scenes = s.scenes.min(MINIATURE_SCENES);
            s.size = s.size.min(256);
        }
        if let Some(p) = &mut r.pcl {
            p.steps = p.steps.min(MINIATURE_STEPS);
        }
        if let Some(s) = &mut r.synthetic {
            s.steps = s.steps.min(MINIATURE_STEPS);
        }
        r.finetune.steps = r.finetune.steps.min(MINIATURE_STEPS);
        for a in &mut r.arms {
            a.steps = a.steps.map(|s| s.min(MINIATURE_STEPS + 1));
            a.synthetic_steps = a.synthetic_steps.map(|s| s.min(MINIATURE_STEPS + 1));
        }
        r
    }
}

impl Recipe {
    /// The experiment that runs this recipe; the scenes, PCL encoders and synthetic
    /// stages are kept under `shared`, each keyed by its settings.
    pub fn experiment(&self, shared: &Path) -> ExperimentConfig {
        let d = &self.data;
        let mut base = TrainConfig::new(d.dir.clone());
        base.data.modality = d.modality;
        base.data.size = d.size;
        base.data.val_fraction = Some(d.val_fraction);
        base.data.level_depth = d.level_depth;
        base.network = Preset::Gt.config(d.modality.channels() as i64);
        base.optim.batch_size = d.batch_size;
        let first = self.synthetic.map_or((self.finetune.lr, self.finetune.loss), |s| (s.lr, s.loss));
        (base.optim.lr, base.optim.loss_pixels) = first;
        base.runtime.precision = self.precision;
        base.eval.tta = self.tta;
        let scenes = self.scenes.map(|s| scenes_dir(shared, &s));
        let pcl_dir = self.pcl.as_ref().and_then(|p| match &p.images {
            PclImages::Scenes => scenes.clone(),
            PclImages::Dir(dir) => Some(dir.clone()),
        });
        ExperimentConfig {
            kind: Kind::Recipe,
            base,
            seeds: self.seeds,
            train_steps: self.finetune.steps,
            pcl_steps: self.pcl.as_ref().map_or(1, |p| p.steps),
            pcl_dir,
            sparse_ratio: d.label_ratio,
            folds: Some(d.folds),
            budget_minutes: None,
            synth: self.synthetic.and_then(|s| {
                Some(SynthPretrain {
                    dir: scenes.clone()?,
                    steps: s.steps,
                    minutes: None,
                    finetune_lr: Some(self.finetune.lr),
                    finetune_loss_pixels: Some(self.finetune.loss),
                })
            }),
            schedule: self.schedule,
            recipe: Some(self.clone()),
            shared: Some(shared.to_path_buf()),
        }
    }
}

/// The folder of a recipe's scenes under `shared`: named by their count, size, seed and a
/// hash of the generator's settings, so that any recipe with the same settings reuses it.
fn scenes_dir(shared: &Path, s: &ScenesStage) -> PathBuf {
    let cfg = synth_config(s);
    shared.join("scenes").join(format!(
        "{}x{}-seed{}-{:016x}",
        s.scenes,
        s.size,
        s.seed,
        super::hash_of(&cfg)
    ))
}

fn synth_config(s: &ScenesStage) -> SynthConfig {
    let mut c = SynthConfig {
        size: s.size,
        seed: s.seed,
        appearance: s.appearance,
        lab: s.lab,
        shapes: s.shapes,
        ..SynthConfig::default()
    };
    if let Some(mm) = s.label_clearance_mm {
        c.gripper.label_clearance_mm = mm;
    }
    c
}

/// The scenes folder and stage of a recipe experiment that has one.
pub(super) fn scenes_of(e: &ExperimentConfig) -> Option<(PathBuf, ScenesStage)> {
    let s = e.recipe.as_ref()?.scenes?;
    Some((scenes_dir(e.shared.as_deref()?, &s), s))
}

/// Writes the scenes into `dir` (beside it first, renamed when every scene is written, so
/// that a stopped run leaves no partial folder), with `synth_config.json` (what `gtpcl
/// synth` writes) and the report that marks the job finished. Progress: a step a scene.
pub(super) fn make_scenes(s: &ScenesStage, dir: &Path, progress: &mut dyn Progress) -> Result<()> {
    let cfg = synth_config(s);
    cfg.validate()?;
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.with_file_name(format!("{name}.partial"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| LearnError::io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| LearnError::io(&tmp, e))?;
    let json = serde_json::json!({ "scenes": s.scenes, "config": cfg });
    gtpcl_data::io::write_atomic(&tmp.join("synth_config.json"), json.to_string().as_bytes())?;
    progress.training_start(s.scenes as u64, 0, 1, None);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let labels = gtpcl_data::synth::write_scenes(&tmp, &cfg, s.scenes, threads, || progress.step(f64::NAN))?;
    let report = serde_json::json!({ "scenes": s.scenes, "labels": labels });
    gtpcl_data::io::write_atomic(&tmp.join(files::REPORT), report.to_string().as_bytes())?;
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| LearnError::io(dir, e))?;
    }
    std::fs::rename(&tmp, dir).map_err(|e| LearnError::io(dir, e))
}

#[cfg(test)]
#[path = "recipe_tests.rs"]
mod tests;
