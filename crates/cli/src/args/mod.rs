//! Command-line arguments (clap only, no logic): each subcommand's struct is resolved
//! into library settings by its function in `cmd`.

use clap::{Args, Parser, Subcommand, ValueEnum};
use gtpcl_data::{BadSamples, Format, Modality};
use gtpcl_learn::config::{DeviceKind, Preset};
use gtpcl_nets::precision::Precision;
use std::path::PathBuf;

mod compute;
mod frame;
mod infer;
mod learn;
pub use compute::ComputeArgs;
pub use frame::{FramingArgs, FramingKind};
pub use infer::{EvalArgs, PredictArgs};
pub use learn::{ExperimentArgs, FitArgs, LossPixelsArg, PretrainArgs, ProbeArgs, TrainArgs};

/// Grasp detection with GT-PCL: datasets, synthetic scenes, training, evaluation,
/// prediction, benchmarks.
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
    /// Train a grasp detector (GT, GR-ConvNet, GG-CNN) with the rectangle metric as
    /// validation; checkpoints, metrics and curves go into the run folder.
    Train(Box<TrainArgs>),
    /// Fit a detector to your own labelled images with the best recipe the project knows
    /// (synthetic scenes → synthetic stage → your labels; the shared stages cached).
    Fit(FitArgs),
    /// Pre-train a GT encoder without labels by pixel-wise contrastive learning (PCL).
    Pretrain(PretrainArgs),
    /// Run a recipe file (`--config recipes/<name>.toml`: data, folds, stages, arms) or one
    /// of the paper's experiments over seeds: attention, components, eta, strategy, ratio,
    /// maps, arms (tables as markdown + JSON, PNG plots; resumable).
    Experiment(ExperimentArgs),
    /// Linear probes of frozen features on folds: do the input pixels, a random-weight GT
    /// encoder or a pre-trained one (PCL, supervised) say where grasps are on unseen
    /// objects? (AUC and peak hits, markdown + JSON + PNG.)
    Probe(ProbeArgs),
    /// Score a checkpoint (or a predictions file) on a dataset: rectangle metric (and
    /// simulated grasp trials on synthetic scenes).
    Eval(EvalArgs),
    /// Detect grasps in one image (JSON and an overlay PNG) or in every image of a folder
    /// (`--dataset`), with a checkpoint or an ONNX graph.
    Predict(PredictArgs),
    /// Import a published GR-ConvNet or GG-CNN checkpoint (a pickled whole module or a
    /// state dict: .pt, .pth, safetensors) as a gtpcl checkpoint; nothing in the file is
    /// executed.
    Import(ImportArgs),
    /// Export a checkpoint as ONNX (and TorchScript), checked by ONNX Runtime against
    /// gtpcl's maps; for ONNX Runtime, TensorRT or a Jetson.
    Export(ExportArgs),
    /// Serve a checkpoint or an ONNX graph over HTTP: a page at /, POST /v1/grasps, GET
    /// /v1/model, GET /healthz (without libtorch: the `gtpcl-serve` binary).
    Serve(ServeArgs),
    /// (Internal) the child process of `bench`'s memory figure.
    #[command(hide = true)]
    BenchMemoryChild(BenchMemoryChildArgs),
    /// Load-test a running `gtpcl serve`: N requests, C at a time; throughput, p50/p99
    /// latency, errors and the server's memory before and after.
    Loadtest(LoadtestArgs),
    /// Print speed figures (medians) of the data pipeline, IoU, post-processing, scene
    /// synthesis, the predict path, the networks and the engines (libtorch, ONNX Runtime
    /// fp32 and int8, PyTorch).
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

/// Where a dataset is and how to read it.
#[derive(Debug, Args)]
pub struct DatasetArgs {
    /// Dataset folder.
    pub dir: PathBuf,
    /// Layout (detected when omitted).
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// Read Jacquard's stereo depth instead of the perfect depth.
    #[arg(long)]
    pub stereo: bool,
    /// REGRAD flags.
    #[command(flatten)]
    pub regrad: RegradArgs,
}

/// How REGRAD's grasp part is found and filtered.
#[derive(Debug, Clone, Args)]
pub struct RegradArgs {
    /// REGRAD: root of the grasp part when it is not unpacked into the views' tree.
    #[arg(long, value_name = "DIR")]
    pub regrad_grasps: Option<PathBuf>,
    /// REGRAD: drop rectangles whose vertical score is below this (0.5).
    #[arg(long, value_name = "SCORE")]
    pub regrad_min_vertical: Option<f64>,
}

impl RegradArgs {
    /// The reader's settings, starting from `base`.
    pub fn apply(
        &self,
        base: gtpcl_data::formats::regrad::RegradOptions,
    ) -> gtpcl_data::formats::regrad::RegradOptions {
        gtpcl_data::formats::regrad::RegradOptions {
            grasp_root: self.regrad_grasps.clone().or(base.grasp_root),
            min_vertical: self.regrad_min_vertical.unwrap_or(base.min_vertical),
        }
    }
}

/// `gtpcl dataset inspect`
/// `--force`, the one overwrite rule of the commands that write files (see
/// `cmd::fresh_outputs`).
#[derive(Debug, Args)]
pub struct Overwrite {
    /// Replace output files that exist (without it a command refuses them before any work).
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, Args)]
pub struct InspectArgs {
    /// The dataset.
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Bad samples: skip and report, or stop at the first.
    #[arg(long, value_enum, default_value = "skip")]
    pub on_bad: BadSamples,
    /// Also write the report as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// The overwrite rule.
    #[command(flatten)]
    pub overwrite: Overwrite,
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
    /// file (JSON object image id → [{x_px, y_px, angle_rad, opening_px, jaw_px, quality}], source
    /// pixels); the entry of this sample is used.
    #[arg(long)]
    pub grasps: Option<PathBuf>,
    /// Draw at most this many label rectangles (all are used for the targets).
    #[arg(long, default_value_t = 40)]
    pub max_rects: usize,
    /// The overwrite rule.
    #[command(flatten)]
    pub overwrite: Overwrite,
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
    /// One object held out per fold (objects sorted by id; --fold picks it).
    LeaveOneObjectOut,
    /// Cornell: one folder held out per fold (pcdNNxx is in folder NN; folders sorted;
    /// --fold picks it): close to object-disjoint.
    LeaveOneFolderOut,
    /// CBRGD: one scene held out per fold (a CBRGD image's object id is its scene).
    LeaveOneSceneOut,
    /// REGRAD: train/ against seen_valid/.
    RegradSeen,
    /// REGRAD: train/ against unseen_valid/.
    RegradUnseen,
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
    /// The overwrite rule.
    #[command(flatten)]
    pub overwrite: Overwrite,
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
    /// Free space the labels leave on each side of the object, millimetres: their opening
    /// is the object's chord plus twice this.
    #[arg(long, default_value_t = 5.0)]
    pub label_clearance_mm: f64,
    /// How the scenes look: `studio` (saturated colours on grey tables), `lab` (white
    /// boards, dark and metallic objects, highlights, camera noise) or `mixed` (each scene
    /// one of the two); the same objects and labels whatever the look.
    #[arg(long, default_value = "studio")]
    pub appearance: gtpcl_data::synth::Appearance,
    /// Parts of the lab look not drawn, comma-separated: board, backdrop, palette,
    /// highlights, camera (each part measured on its own).
    #[arg(long, value_parser = gtpcl_data::synth::LabParts::without, default_value = "")]
    pub lab_without: gtpcl_data::synth::LabParts,
    /// Which object kinds the scenes draw: `classic` (boxes, cylinders, ellipses, L and T
    /// shapes, rings, mugs, tools) or `with-thin` (those and thin ones: lattices of bars,
    /// rods).
    #[arg(long, default_value = "classic")]
    pub shapes: gtpcl_data::synth::Shapes,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Replace an existing non-empty output folder.
    #[arg(long)]
    pub force: bool,
}

/// `gtpcl bench-memory-child` (internal).
#[derive(Debug, Args)]
pub struct BenchMemoryChildArgs {
    /// Reference model name (gt, grconvnet, ggcnn).
    #[arg(long)]
    pub network: String,
    /// Timed runs.
    #[arg(long, default_value_t = 10)]
    pub runs: usize,
    /// Threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Precision.
    #[arg(long, value_enum, default_value = "fp32")]
    pub precision: Precision,
}

/// `gtpcl serve`
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// The model: a checkpoint (libtorch) or an ONNX graph from `gtpcl export --onnx`
    /// (`.onnx`: ONNX Runtime, CPU, fp32).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// How images are framed (the card's framing; crops centred on the image).
    #[command(flatten)]
    pub frame: FramingArgs,
    /// libtorch threads, or ONNX Runtime's per worker (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// The device and precision.
    #[command(flatten)]
    pub compute: ComputeArgs,
    /// The service's address, workers, limits and access rules.
    #[command(flatten)]
    pub service: gtpcl_serve::start::ServiceArgs,
}

/// `gtpcl loadtest`
#[derive(Debug, Args)]
pub struct LoadtestArgs {
    /// Server address host:port.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: String,
    /// RGB PNG sent with every request.
    #[arg(long)]
    pub rgb: Option<PathBuf>,
    /// Depth image sent with every request.
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// Camera intrinsics `fx,fy,cx,cy` to ask for poses.
    #[arg(long, value_delimiter = ',')]
    pub intrinsics: Option<Vec<f64>>,
    /// Bearer token of a service started with --token.
    #[arg(long)]
    pub token: Option<String>,
    /// Requests in all.
    #[arg(long, default_value_t = 1000)]
    pub requests: usize,
    /// Requests at a time.
    #[arg(long, default_value_t = 8)]
    pub concurrency: usize,
    /// Share of requests sent malformed (bad base64, an unknown field) or oversized (an image
    /// header beyond any pixel limit); each must get its 400 / 413, every good one the same
    /// grasps as the first.
    #[arg(long, default_value_t = 0.0)]
    pub bad_share: f64,
    /// Requests before the server's memory is taken as the baseline of its growth.
    #[arg(long)]
    pub warmup: Option<usize>,
    /// Write the figures as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// The overwrite rule.
    #[command(flatten)]
    pub overwrite: Overwrite,
}

/// `gtpcl import`
#[derive(Debug, Args)]
pub struct ImportArgs {
    /// The published file (`torch.save(net)` or a state dict; legacy or zip format, or
    /// safetensors).
    pub file: PathBuf,
    /// The gtpcl checkpoint to write (.safetensors).
    #[arg(short, long)]
    pub out: PathBuf,
    /// What the input channels are (default: from their count; 4 = RGB-D as D, R, G, B).
    #[arg(long, value_enum)]
    pub modality: Option<Modality>,
    /// Input side the weights were trained at (default: the authors', 224 for
    /// GR-ConvNet, 300 for GG-CNN).
    #[arg(long)]
    pub input_size: Option<usize>,
    /// How the weights' training images were framed (default: crop, as the authors'
    /// Cornell models; resize for a model trained on whole resized frames).
    #[arg(long, value_enum)]
    pub framing: Option<FramingKind>,
    /// The weights learned from depth with the table levelled out (eval, predict and serve
    /// then level every image; depth and RGB-D models only).
    #[arg(long)]
    pub level_depth: bool,
    /// Replace OUT if it exists.
    #[arg(long)]
    pub force: bool,
}

/// `gtpcl export`
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The checkpoint.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// The ONNX file to write (input `(1, C, S, S)`, outputs quality, cos, sin, width).
    #[arg(long)]
    pub onnx: PathBuf,
    /// Also keep the traced TorchScript module here.
    #[arg(long)]
    pub torchscript: Option<PathBuf>,
    /// Python with torch, onnx and onnxruntime (default: $GTPCL_PYTHON, the project's
    /// .venv, python3).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// ONNX opset.
    #[arg(long, default_value_t = 17)]
    pub opset: u32,
    /// Largest allowed |ONNX Runtime − gtpcl| over the maps.
    #[arg(long, default_value_t = 1e-4)]
    pub tolerance: f64,
    /// Also write an int8 graph (ONNX Runtime's static quantisation, calibrated on
    /// synthetic scenes framed as the model card says); its accuracy: `eval --checkpoint` it.
    #[arg(long)]
    pub int8: Option<PathBuf>,
    /// Synthetic scenes (1024², seed 0) the int8 ranges are calibrated on.
    #[arg(long, default_value_t = 32, requires = "int8")]
    pub calibration_scenes: usize,
    /// Replace the ONNX file(s) if they exist.
    #[arg(long)]
    pub force: bool,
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
    /// Only these benchmarks (data, iou, postprocess, synth, trial, predict, nets, engines).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Also run `shared/bench/torch_reference.py` for each network in this session and
    /// print our time / PyTorch's time.
    #[arg(long)]
    pub compare_torch: bool,
    /// The reference script (default ../shared/bench/torch_reference.py).
    #[arg(long)]
    pub torch_reference: Option<PathBuf>,
    /// Python with torch for the reference (default .venv/bin/python).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Timed runs per network figure.
    #[arg(long, default_value_t = 10)]
    pub net_runs: usize,
    /// Only these networks in the network figures (gt, gr-conv-net, gg-cnn; default all three).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub network: Vec<Preset>,
    /// Write the network table as markdown here.
    #[arg(long)]
    pub markdown: Option<PathBuf>,
    /// Device of the network figures.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: DeviceKind,
    /// Precision of our networks' figures (PyTorch is measured in both).
    #[arg(long, value_enum, default_value = "fp32")]
    pub precision: Precision,
    /// Write the figures as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// The overwrite rule.
    #[command(flatten)]
    pub overwrite: Overwrite,
}
