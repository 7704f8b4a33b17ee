//! `gtpcl fit`: the best recipe the project knows, on a user's folder of labelled images.
//!
//! The recipe is a checked-in file ([`DEFAULT_RECIPE`], the object-disjoint Cornell
//! yardstick's) and one of its arms ([`DEFAULT_ARM`]). Its stages run as one experiment with one seed
//! and no folds: the synthetic scenes, the PCL encoder (for an arm that uses it) and the
//! supervised synthetic stage are kept in a cache folder keyed by their settings, so a
//! second fit (of any dataset with the same modality and view side) starts at the
//! fine-tuning; then fine-tuning on the user's labels with a validation part carved from
//! their images (whole objects where the layout names them) that chooses the checkpoint.
//! A split file's held-out part, when one is given, is scored once at the end.

use super::plan::{self, JobKind};
use super::recipe::Recipe;
use super::ExperimentProgress;
use crate::checkpoint::{self, ModelCard};
use crate::config::TrainConfig;
use crate::error::{LearnError, Result};
use crate::run::files;
use crate::train::TrainReport;
use gtpcl_data::split::{Split, SplitKind};
use gtpcl_data::{Dataset, Modality};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The recipe `fit` runs unless told otherwise.
pub const DEFAULT_RECIPE: &str = include_str!("../../../../recipes/cornell-folders.toml");
/// Its default arm, by the rule "the best object-disjoint mean in `results/`" with the
/// test-time augmentation each arm's validation parts choose (`results/tta.md`, 6 held-out
/// folders × 3 seeds): GR-ConvNet with `d4` 75.5 (validation +6.0, held-out +7.6 ± 0.7 over
/// seeds); the transformers' validation parts do not keep `d4`, leaving GT-PCL[J] 70.5 and GT
/// 69.8 (`results/cornell-folders.md`). `gtpcl fit` measures `d4` on its own validation part and
/// says whether to use it.
pub const DEFAULT_ARM: &str = "GR-ConvNet";
/// [`DEFAULT_RECIPE`], parsed.
pub fn default_recipe() -> Recipe {
    toml::from_str(DEFAULT_RECIPE).expect("the built-in recipe parses (a unit test checks it)")
}

/// The model `fit` writes into its folder.
pub const MODEL_FILE: &str = "model.safetensors";
/// The split `fit` writes where none is given: every image trains, none is held out.
pub const SPLIT_FILE: &str = "split.json";
/// Its report.
pub const FIT_FILE: &str = "fit.json";

/// What to fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitConfig {
    /// The user's dataset folder (any supported layout).
    pub data: PathBuf,
    /// The recipe (its stages and budgets; its data folder and folds are replaced).
    pub recipe: Recipe,
    /// Which of its arms.
    pub arm: String,
    /// Input channels; `None`: what the images have (RGB-D where there is depth).
    pub modality: Option<Modality>,
    /// Share of each image's rectangles used (1: every label the user gave).
    pub label_ratio: f64,
    /// A split file whose `test` part is held out and scored; `None`: every image trains.
    pub split_file: Option<PathBuf>,
    /// Where the shared stages are kept.
    pub cache: PathBuf,
    /// libtorch threads (`None`: every core).
    pub threads: Option<usize>,
    /// Level the table out of the depth (`Some(true)`) or not (`Some(false)`); `None`: as
    /// the recipe says.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub level_depth: Option<bool>,
}

/// What `fit` made.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FitReport {
    /// The settings, resolved (the recipe with its data and arm as run).
    pub config: FitConfig,
    /// The modality used.
    pub modality: Modality,
    /// The checkpoint for `predict` and `serve`.
    pub model: PathBuf,
    /// Its model card.
    pub card: ModelCard,
    /// The fine-tuning run.
    pub run: TrainReport,
    /// The synthetic stage alone on the held-out part (when there is one).
    pub zero_shot: Option<TrainReport>,
    /// Stages (scenes, PCL, synthetic stage, fine-tuning) run by this call.
    pub ran: Vec<String>,
    /// Stages found finished (in the cache or by an earlier call).
    pub reused: Vec<String>,
}

/// The modality of a dataset's first sample: RGB-D where it has depth and RGB.
pub fn modality_of(ds: &Dataset, data: &Path) -> Result<Modality> {
    let s = ds
        .samples
        .first()
        .ok_or_else(|| LearnError::config("data", format!("{}: no labelled image found", data.display())))?;
    Ok(match (s.rgb.is_some(), s.depth.is_some() || s.point_cloud.is_some()) {
        (true, true) => Modality::Rgbd,
        (false, true) => Modality::Depth,
        _ => Modality::Rgb,
    })
}

/// Runs the fit into `out` (resuming where an earlier call stopped).
pub fn fit(cfg: &FitConfig, out: &Path, progress: &mut dyn ExperimentProgress) -> Result<FitReport> {
    if !(cfg.label_ratio > 0.0 && cfg.label_ratio <= 1.0) {
        return Err(LearnError::config("label_ratio", format!("{} is not in (0, 1]", cfg.label_ratio)));
    }
    let ds = crate::train::open_dataset(&TrainConfig::new(cfg.data.clone()))?;
    let modality = match cfg.modality {
        Some(m) => m,
        None => modality_of(&ds, &cfg.data)?,
    };
    let mut r = cfg.recipe.clone();
    let names: Vec<String> = r.arms.iter().map(|a| a.name.clone()).collect();
    r.arms.retain(|a| a.name == cfg.arm);
    if r.arms.is_empty() {
        return Err(LearnError::config(
            "network",
            format!("`{}` is not an arm of the recipe `{}`; its arms: {}", cfg.arm, r.name, names.join(", ")),
        ));
    }
    r.name = format!("fit-{}", r.name);
    r.seeds = 1;
    r.compare.clear();
    r.data.dir = cfg.data.clone();
    r.data.modality = modality;
    r.data.label_ratio = cfg.label_ratio;
    if let Some(l) = cfg.level_depth {
        r.data.level_depth = l;
    }
    crate::config::check_levelling(r.data.level_depth, modality, "level_depth")?;
    r.data.first_folds = None;
    std::fs::create_dir_all(out).map_err(|e| LearnError::io(out, e))?;
    let (split_file, held_out) = match &cfg.split_file {
        Some(f) => (f.clone(), !Split::load_for(f, &ds)?.test.is_empty()),
        None => (write_all_train_split(&ds, &out.join(SPLIT_FILE))?, false),
    };
    let mut e = r.experiment(&cfg.cache);
    e.folds = None;
    e.base.data.split_file = Some(split_file);
    e.base.runtime.threads = cfg.threads;
    // Numbered as they run here (the plan's numbers count the scoring passes left out).
    let jobs: Vec<_> = plan::plan_jobs(&e, out)?
        .into_iter()
        .filter(|p| held_out || p.job.kind != JobKind::ZeroShot)
        .enumerate()
        .map(|(i, mut p)| {
            p.job.index = i;
            p
        })
        .collect();
    plan::claim(&e, out)?;
    progress.plan(&jobs.iter().map(plan::work).collect::<Vec<_>>());
    let (mut ran, mut reused) = (Vec::new(), Vec::new());
    let mut run_dir = None;
    let mut zero_dir = None;
    for p in &jobs {
        // (The zero-shot score is a scoring pass, redone every time: not a stage.)
        let done_now = plan::execute(p, jobs.len(), progress)?;
        match (p.job.kind, done_now) {
            (JobKind::ZeroShot, _) => {}
            (_, true) => ran.push(p.job.what.clone()),
            (_, false) => reused.push(p.job.what.clone()),
        }
        match p.job.kind {
            JobKind::Train => run_dir = Some(p.job.dir.clone()),
            JobKind::ZeroShot => zero_dir = Some(p.job.dir.clone()),
            _ => {}
        }
    }
    let run_dir = run_dir.expect("a recipe arm has a training run");
    let run = super::read_report(&run_dir)?;
    let zero_shot = zero_dir.as_deref().map(super::read_report).transpose()?;
    let best = run_dir.join(files::BEST);
    let bytes = std::fs::read(&best).map_err(|e| LearnError::io(&best, e))?;
    let model = out.join(MODEL_FILE);
    gtpcl_data::io::write_atomic(&model, &bytes)?;
    let card = checkpoint::parse(&model, &bytes)?.card(&model)?;
    let report = FitReport {
        config: FitConfig { recipe: r, modality: Some(modality), ..cfg.clone() },
        modality,
        model,
        card,
        run,
        zero_shot,
        ran,
        reused,
    };
    let json = serde_json::to_string_pretty(&report).expect("serialises");
    gtpcl_data::io::write_atomic(&out.join(FIT_FILE), json.as_bytes())?;
    Ok(report)
}

/// A split of `data` in which every image trains (the validation part is carved from
/// them, by whole objects where the layout names them) and none is held out.
fn write_all_train_split(ds: &Dataset, path: &Path) -> Result<PathBuf> {
    let mut train: Vec<String> = ds.split_items().into_iter().map(|(id, _)| id).collect();
    train.sort();
    let split = Split {
        kind: SplitKind::ObjectWise { test_fraction: 0.0, seed: 0 },
        train,
        test: Vec::new(),
        val: Vec::new(),
    };
    let json = serde_json::to_string_pretty(&split).expect("serialises");
    gtpcl_data::io::write_atomic(path, json.as_bytes())?;
    Ok(path.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_recipe_parses_and_holds_the_default_arm() {
        let r = default_recipe();
        r.validate().unwrap();
        assert!(r.arms.iter().any(|a| a.name == DEFAULT_ARM), "{:?}", r.arms);
    }
}
