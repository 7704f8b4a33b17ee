//! Flags of the inference subcommands: `eval` (a model or predictions scored on a dataset)
//! and `predict` (one image or a folder through a model).

use super::{ComputeArgs, DatasetArgs, FramingArgs, Overwrite};
use clap::Args;
use gtpcl_grasp::iou::IouMode;
use std::path::PathBuf;

/// `gtpcl eval`
#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("what").required(true).args(["predictions", "checkpoint"])))]
pub struct EvalArgs {
    /// The dataset.
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// A checkpoint (`best.safetensors` of a run) or an ONNX graph: its network predicts
    /// every image.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// With --checkpoint: also these models (repeat the flag), their maps averaged with its
    /// own before grasps are detected (an ensemble; same modality, input size and framing).
    #[arg(long, value_name = "CHECKPOINT", requires = "checkpoint")]
    pub ensemble: Vec<PathBuf>,
    /// Predicted grasps instead: a JSON object mapping image id → list of grasps
    /// ({x_px, y_px, angle_rad, opening_px, jaw_px, quality}, source pixels, best first).
    #[arg(long)]
    pub predictions: Option<PathBuf>,
    /// Split file: score only its test images.
    #[arg(long, conflicts_with = "run_split")]
    pub split: Option<PathBuf>,
    /// With --checkpoint: score the test (held-out) images of the checkpoint's own run, as
    /// its `split.json` beside it names them.
    #[arg(long)]
    pub run_split: bool,
    /// IoU computation.
    #[arg(long, value_enum, default_value = "exact")]
    pub iou: IouMode,
    /// Report top-k accuracy up to this k.
    #[arg(long, default_value_t = 5)]
    pub top_k: usize,
    /// With --checkpoint: every predicted opening times this (the jaw size kept), for
    /// finger clearance the rectangle metric does not ask for and the trial does.
    #[arg(long, default_value_t = 1.0)]
    pub opening_scale: f32,
    /// Synthetic scenes: every opening wider than this many millimetres is narrowed to it
    /// before the metric and the trial, as a gripper asked for more than its range opens
    /// to it (85 for the scenes' 2F-85). Applies to --checkpoint and --predictions.
    #[arg(long, value_name = "MM")]
    pub max_opening_mm: Option<f64>,
    /// With --checkpoint: the least quality of a grasp peak (SPEC §6: 0.2); lower finds
    /// grasps on images whose maps are weak everywhere.
    #[arg(long, default_value_t = 0.2)]
    pub threshold: f32,
    /// Write per-image results and the summary as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// With --checkpoint: write the predicted grasps (source pixels) as JSON here.
    #[arg(long)]
    pub save_predictions: Option<PathBuf>,
    /// With --checkpoint: write Jacquard submission files here, one
    /// `<id>_grasps.txt` per image holding its top-1 grasp as `x;y;theta_deg;L;W`.
    #[arg(long)]
    pub jacquard_submission: Option<PathBuf>,
    /// With --checkpoint: write a PNG grid of cases here: on synthetic scenes, where the
    /// rectangle metric and the simulated trial disagree (each captioned with the trial's
    /// verdict); elsewhere the four worst and four best images.
    #[arg(long)]
    pub cases: Option<PathBuf>,
    /// With --checkpoint: how images are framed (the card's framing, crops centred on
    /// the image unless --crop-centre labels asks for the dataset's protocol).
    #[command(flatten)]
    pub frame: FramingArgs,
    /// The device and precision.
    #[command(flatten)]
    pub compute: ComputeArgs,
    /// The overwrite rule.
    #[command(flatten)]
    pub overwrite: Overwrite,
}

/// `gtpcl predict`
#[derive(Debug, Args)]
pub struct PredictArgs {
    /// The model: a checkpoint (libtorch) or an ONNX graph from `gtpcl export --onnx`
    /// (`.onnx`: ONNX Runtime, CPU, fp32).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// How the image is framed (the card's framing; crops centred on the image).
    #[command(flatten)]
    pub frame: FramingArgs,
    /// Every image of a dataset folder (any supported layout) instead of one image: the
    /// grasps of each are written to --json as `{id: [grasps]}`, which `eval DIR
    /// --predictions` scores.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["rgb", "depth", "png", "camera_pose", "intrinsics"])]
    pub dataset: Option<PathBuf>,
    /// RGB image (PNG or JPEG).
    #[arg(long)]
    pub rgb: Option<PathBuf>,
    /// Depth image: float32 TIFF in metres, or 16-bit PNG in millimetres.
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// Metres per unit of a 16-bit depth PNG.
    #[arg(long, default_value_t = 0.001)]
    pub depth_scale: f32,
    /// Camera intrinsics `fx,fy,cx,cy` (pixels): adds each grasp's camera-frame pose.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub intrinsics: Option<Vec<f64>>,
    /// Camera-to-base transform (JSON: a 4×4 row-major matrix, or {"position": [x, y, z],
    /// "quaternion": [x, y, z, w]}): adds each grasp's pose in the robot's base frame.
    #[arg(long)]
    pub camera_pose: Option<PathBuf>,
    /// Metres from a grasp back along its approach axis to the pre-grasp pose.
    #[arg(long, default_value_t = gtpcl_grasp::frames::DEFAULT_APPROACH_M)]
    pub approach_distance: f64,
    /// The gripper's widest opening, mm (85 for a 2F-85): a grasp whose pose is wider is
    /// narrowed to it, as the gripper opens no wider. Needs --intrinsics and depth.
    #[arg(long, value_name = "MM")]
    pub max_opening_mm: Option<f64>,
    /// Grasps to report.
    #[arg(long, default_value_t = 5)]
    pub grasps: usize,
    /// Output JSON (grasps in source pixels, best first); stdout when absent.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Output PNG: the image with the grasps, and the quality, angle and width maps.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// The device and precision.
    #[command(flatten)]
    pub compute: ComputeArgs,
    /// The overwrite rule.
    #[command(flatten)]
    pub overwrite: Overwrite,
}
