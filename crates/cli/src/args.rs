//! Command-line arguments (clap only, no logic): each subcommand's struct is resolved
//! into library settings by its function in `cmd`.

use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

/// Grasp detection with GT-PCL: datasets, synthetic scenes, benchmarks.
#[derive(Debug, Parser)]
#[command(name = "gtpcl", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Look at datasets: counts, pictures, splits.
    #[command(subcommand)]
    Dataset(DatasetCommand),
    /// Render synthetic RGB-D grasp scenes in the Jacquard layout.
    Synth(SynthArgs),
    /// Score predicted grasps against a dataset: rectangle metric (and simulated grasp
    /// trials on synthetic scenes).
    Eval(EvalArgs),
    /// Print speed figures (medians) of the data pipeline, IoU, post-processing and
    /// scene synthesis.
    Bench(BenchArgs),
}

/// `gtpcl dataset ...`
#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Count images, rectangles and modalities; list bad files with reasons.
    Inspect(InspectArgs),
    /// Write a PNG of one sample with its rectangles and the four target maps.
    Render(RenderArgs),
    /// Make a train/test split and write it to a JSON file.
    Split(SplitArgs),
}

/// Layout names.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum FormatArg {
    /// Cornell raw layout.
    Cornell,
    /// Jacquard layout (also the synthetic scenes).
    Jacquard,
    /// ivalab Cornell RGB crops.
    Ivalab,
    /// REGRAD views.
    Regrad,
}

/// What to do with a sample that fails to load.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum OnBad {
    /// Report it and go on.
    Skip,
    /// Stop with its error.
    Stop,
}

/// Where a dataset is and how to read it.
#[derive(Debug, Args)]
pub struct DatasetArgs {
    /// Dataset folder.
    pub dir: PathBuf,
    /// Layout (detected when omitted).
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// Read Jacquard's stereo depth instead of the perfect depth.
    #[arg(long)]
    pub stereo: bool,
}

/// `gtpcl dataset inspect`
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// The dataset.
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Bad samples: skip and report, or stop at the first.
    #[arg(long, value_enum, default_value = "skip")]
    pub on_bad: OnBad,
    /// Also write the report as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// `gtpcl dataset render`
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// The dataset.
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Sample id (default: the first sample).
    #[arg(long)]
    pub id: Option<String>,
    /// Sample index in id order, instead of --id.
    #[arg(long, conflicts_with = "id")]
    pub index: Option<usize>,
    /// Output PNG (a JSON of the view's rectangles is written beside it).
    #[arg(long, short)]
    pub out: PathBuf,
    /// Apply a random training augmentation (shift, 90° turn, zoom).
    #[arg(long)]
    pub augment: bool,
    /// Seed of the augmentation and sparse subset.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Epoch (the augmentation differs per epoch).
    #[arg(long, default_value_t = 0)]
    pub epoch: u64,
    /// Draw targets from this share of the rectangles (sparse labels).
    #[arg(long, default_value_t = 1.0)]
    pub label_ratio: f64,
    /// Grasps to draw and judge by simulated trial on a synthetic scene: a predictions
    /// file (JSON object image id → [{x, y, angle, opening, jaw, quality}], source
    /// pixels); the entry of this sample is used.
    #[arg(long)]
    pub grasps: Option<PathBuf>,
    /// Draw at most this many label rectangles (all are used for the targets).
    #[arg(long, default_value_t = 40)]
    pub max_rects: usize,
}

/// Split kinds.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SplitKindArg {
    /// Shuffled images.
    ImageWise,
    /// k folds of shuffled images.
    KFold,
    /// Whole objects held out.
    ObjectWise,
    /// Jacquard's sorted list, tail held out.
    Sorted,
}

/// `gtpcl dataset split`
#[derive(Debug, Args)]
pub struct SplitArgs {
    /// The dataset.
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// How to split.
    #[arg(long, value_enum, default_value = "image-wise")]
    pub kind: SplitKindArg,
    /// Held-out share (image-wise, object-wise, sorted).
    #[arg(long, default_value_t = 0.1)]
    pub test_fraction: f64,
    /// Number of folds (k-fold).
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    /// Held-out fold (k-fold).
    #[arg(long, default_value_t = 0)]
    pub fold: usize,
    /// Shuffle seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output JSON file.
    #[arg(long, short)]
    pub out: PathBuf,
}

/// `gtpcl synth`
#[derive(Debug, Args)]
pub struct SynthArgs {
    /// Output folder (Jacquard layout: one folder per scene).
    #[arg(long, short)]
    pub out: PathBuf,
    /// Number of scenes.
    #[arg(long, default_value_t = 100)]
    pub scenes: usize,
    /// Seed: the same seed gives byte-identical files.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Image side in pixels.
    #[arg(long, default_value_t = 1024)]
    pub size: usize,
    /// Largest gripper opening, millimetres.
    #[arg(long, default_value_t = 85.0)]
    pub max_opening_mm: f64,
    /// Friction coefficient of the trials.
    #[arg(long, default_value_t = 0.5)]
    pub friction: f64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Replace an existing non-empty output folder.
    #[arg(long)]
    pub force: bool,
}

/// `gtpcl eval`
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The dataset.
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Predicted grasps: a JSON object mapping image id → list of grasps
    /// ({x, y, angle, opening, jaw, quality}, source pixels, best first).
    #[arg(long)]
    pub predictions: PathBuf,
    /// Split file: score only its test images.
    #[arg(long)]
    pub split: Option<PathBuf>,
    /// IoU computation.
    #[arg(long, value_enum, default_value = "exact")]
    pub iou: IouArg,
    /// Report top-k accuracy up to this k.
    #[arg(long, default_value_t = 5)]
    pub top_k: usize,
    /// Write per-image results and the summary as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// IoU modes.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum IouArg {
    /// Exact polygon intersection.
    Exact,
    /// Lattice-point counting, as the reference code.
    Raster,
}

/// `gtpcl bench`
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Jacquard-layout folder for the pipeline benchmark (default ../shared/data/jacquard-samples).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Worker threads for the pipeline (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Repetitions per figure (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
    /// Only these benchmarks (data, iou, postprocess, synth, trial).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Write the figures as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}
