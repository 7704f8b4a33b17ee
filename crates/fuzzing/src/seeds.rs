//! Seed corpora in the real formats: files written by the project's own encoders (the
//! same code that writes synthetic scenes, checkpoints and splits), small hand-made
//! files in the published layouts, and — when `../shared/data` is given — real Jacquard
//! grasp files, ivalab annotations, an ivalab RGB crop and a raw Cornell depth TIFF.
//! Nothing here is committed: `gtpcl-fuzz-seeds` writes them into `fuzz/corpus/`.

use crate::{Target, SPLIT_IDS};
use anyhow::{Context, Result};
use base64::Engine;
use gtpcl_data::formats::jacquard;
use gtpcl_data::image::{DepthImage, RgbImage};
use gtpcl_data::io::{encode_depth_png, encode_depth_tiff, encode_rgb_png, DepthCompression};
use gtpcl_data::split::{make_split, SplitKind};
use gtpcl_data::{Format, Framing, Modality};
use gtpcl_grasp::metric::MetricConfig;
use gtpcl_grasp::Grasp;
use gtpcl_learn::checkpoint::{self, CardData, CardMetric, ModelCard, TrainState};
use gtpcl_learn::config::{Preset, TrainConfig};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// One seed input.
#[derive(Debug, Clone)]
pub struct Seed {
    /// Its target.
    pub target: Target,
    /// File name in the target's corpus folder.
    pub name: String,
    /// The input.
    pub bytes: Vec<u8>,
}

fn seed(target: Target, name: &str, bytes: impl Into<Vec<u8>>) -> Seed {
    Seed { target, name: name.to_string(), bytes: bytes.into() }
}

/// Published-style checkpoints in both `torch.save` formats: GG-CNN's and GR-ConvNet's
/// names on tiny tensors (the names and the first conv's shape are what `import` reads
/// to recognise a network; loading the weights is not part of this target).
fn torch_checkpoints() -> Vec<Seed> {
    use gtpcl_import::fixture::{legacy_state_dict, zip_state_dict};
    let w: &[f32] = &[0.5, -0.25, 1.0, 2.0];
    let gg: Vec<(&str, &[usize], &[f32])> = [
        "conv1.weight",
        "conv2.weight",
        "conv3.weight",
        "convt1.weight",
        "convt2.weight",
        "convt3.weight",
        "pos_output.weight",
    ]
    .into_iter()
    .map(|n| (n, &[1usize, 1, 2, 2][..], w))
    .collect();
    let gr: Vec<(&str, &[usize], &[f32])> = vec![
        ("conv1.weight", &[1, 1, 2, 2], w),
        ("bn1.running_mean", &[4], w),
        ("res1.conv1.weight", &[1, 1, 2, 2], w),
        ("conv6.weight", &[1, 1, 2, 2], w),
        ("pos_output.weight", &[1, 1, 2, 2], w),
        ("pos_output.bias", &[1], &w[..1]),
    ];
    vec![
        seed(Target::TorchCheckpoint, "ggcnn-legacy.pt", legacy_state_dict(&gg)),
        seed(Target::TorchCheckpoint, "ggcnn-zip.pt", zip_state_dict(&gg)),
        seed(Target::TorchCheckpoint, "grconvnet-legacy.pt", legacy_state_dict(&gr)),
        seed(Target::TorchCheckpoint, "grconvnet-zip.pth", zip_state_dict(&gr)),
    ]
}

/// A small depth scene in metres: a raised box on a tilted table, one NaN hole at (0, 0).
pub fn depth_image(w: usize, h: usize) -> DepthImage {
    let mut d = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let box_ = (w / 4..3 * w / 4).contains(&x) && (h / 3..2 * h / 3).contains(&y);
            d.push(if x == 0 && y == 0 {
                f32::NAN
            } else {
                1.2 + 0.001 * y as f32 - if box_ { 0.05 } else { 0.0 }
            });
        }
    }
    DepthImage::from_raw(w, h, d)
}

/// A small RGB image with a repeating colour ramp.
pub fn rgb_image(w: usize, h: usize) -> RgbImage {
    let data = (0..w * h).flat_map(|i| [(i % 251) as u8, (i * 7 % 256) as u8, 128]).collect();
    RgbImage::from_raw(w, h, data)
}

/// A Cornell ASCII PCD of [`depth_image`] (two frame bytes in front, as the target reads).
pub fn pcd(w: usize, h: usize) -> Vec<u8> {
    let d = depth_image(w, h);
    let pts: Vec<String> = d
        .data
        .iter()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .map(|(i, v)| {
            let (x, y) = ((i % w) as f32 - w as f32 / 2.0, (i / w) as f32 - h as f32 / 2.0);
            let z = (v * v * 1e6 - x * x - y * y).max(0.0).sqrt();
            format!("{x:.3} {y:.3} {z:.3} 4.2108e+06 {i}")
        })
        .collect();
    let mut s = String::from("# .PCD v.7 - Point Cloud Data file format\nFIELDS x y z rgb index\n");
    s += &format!(
        "SIZE 4 4 4 4 4\nTYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH {0}\nHEIGHT 1\nPOINTS {0}\nDATA ascii\n",
        pts.len()
    );
    s += &pts.join("\n");
    let mut out = vec![(w - 1) as u8, (h - 1) as u8];
    out.extend_from_slice(s.as_bytes());
    out
}

const CPOS: &str = "253.000 319.700\n309.000 324.000\n307.000 350.000\n251.000 345.700\n\
                    270.578 315.525\n290.189 326.890\n279.422 345.475\n259.811 334.110\n\
                    NaN NaN\nNaN NaN\n300.000 300.000\n290.000 290.000\n";

const Z_TXT: &str = "100 1 toy\n101 1 toy\n102 2 bowl\n";

const IVALAB: &str = "10 80.5 90.0 140.0 110.5\n1 20 30 60 44\n19 100 100 130 115\n";

/// Jacquard's `*_grasps.txt` written by hand as the release does (`x;y;θ°;opening;jaw`, integer
/// and negative values), so that the target has two seeds without `../shared/data`.
const JACQUARD_GRASPS: &str = "512;480;-30;60;20\n512;480;-30;60;40\n100.5;900.25;90;35.5;10\n";

/// A view's 2D grasps as the release writes them (Python's `json`: `NaN` is bare).
const REGRAD: &str = r#"[[3.0, [[120.5, 80.0], [40.0, 12.0], -30.0], [0.9, 0.5, 0.8, 2.2]],
 [1.0, [[200.0, 150.0], [10.0, 55.5], -75.0], [0.8, 0.7, 0.1, 1.6]],
 [2.0, [[10.0, 10.0], [0.0, 10.0], -1.0], [0.9, 0.1, 0.1, 1.1]],
 [4.0, [[50.0, 60.0], [30.0, 10.0], -10.0], [NaN, 0.1, 0.1, NaN]]]"#;

/// A view's `camera_info.json`, with the release's spelling of the key.
const REGRAD_CAMERA: &str = r#"{"intrinisic": [1791.38, 0.0, 640.0, 0.0, 1791.38, 480.0, 0.0, 0.0, 1.0],
 "extrinsic": [[0.0, -1.0, 0.0, 0.1], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 1.3], [0.0, 0.0, 0.0, 1.0]]}"#;

const CONFIG_README: &str = r#"seed = 0
[data]
dir = "../shared/data/jacquard-samples"
modality = "rgbd"
label_ratio = 1.0
split = { kind = "object-wise", test_fraction = 0.17, seed = 0 }
[network]
network = "gt"
in_channels = 4
[optim]
lr = 1e-3
batch_size = 8
[schedule]
epochs = 200
"#;

const CONFIG_FULL: &str = r#"seed = 7
strategy = { kind = "frozen", encoder = "runs/pcl/encoder.safetensors" }
[data]
dir = "runs/synth"
format = "jacquard"
jacquard_depth = "stereo"
modality = "depth"
size = 96
label_ratio = 0.3
max_train_images = 100
split = { kind = "k-fold", folds = 5, fold = 2, seed = 1 }
[data.augment]
[network]
network = "gt"
in_channels = 1
dims = [32, 64]
depths = [1, 1]
heads = [4, 8]
ratios = [[4, 8], [2, 4]]
mlp_ratio = 4
attention = "gsa"
ffl = "cross-token"
dropout = 0.1
[optim]
lr = 5e-4
batch_size = 4
weight_decay = 0.0
[schedule]
epochs = 3
max_steps = 20
checkpoint_every = 5
log_every = 1
[eval]
every = 1
batch_size = 2
[runtime]
device = "cpu"
threads = 1
workers = 1
prefetch = 1
"#;

const CONFIG_GRCONVNET: &str = r#"[data]
dir = "d"
modality = "rgb"
[network]
network = "gr-conv-net"
in_channels = 3
channels = 16
"#;

/// A checkpoint with the real metadata of a run and two small tensors.
pub fn checkpoint_bytes(preset: Preset, modality: Modality) -> Result<Vec<u8>> {
    let mut config = TrainConfig::new(PathBuf::from("runs/synth"));
    config.data.modality = modality;
    config.network = preset.config(modality.channels() as i64);
    config.validate()?;
    let card = ModelCard {
        gtpcl_version: env!("CARGO_PKG_VERSION").to_string(),
        network: config.network.clone(),
        parameters: 1234,
        strategy: config.strategy.label(&config.network).to_string(),
        modality,
        input_size: config.data.size,
        framing: Framing::Resize,
        level_depth: false,
        normalisation: "depth in metres minus its mean, clipped to [-1, 1]".to_string(),
        data: CardData {
            dir: config.data.dir.clone(),
            format: Format::Jacquard,
            train_images: 360,
            val_images: 40,
            label_ratio: 0.3,
            split: serde_json::to_value(config.data.split)?,
        },
        metric: CardMetric { config: MetricConfig::default(), val_top1: Some(0.9), epoch: 12 },
        source: None,
    };
    let state = TrainState {
        epoch: 12,
        batch: 3,
        step: 543,
        best: Some((0.9, 11)),
        epoch_loss: (1.5, 3),
        best_loss: Some(0.25),
        seconds: 61.5,
        best_is_start: false,
    };
    let mut meta = HashMap::new();
    meta.insert(checkpoint::CONFIG_KEY.to_string(), serde_json::to_string(&config)?);
    meta.insert(checkpoint::CARD_KEY.to_string(), serde_json::to_string(&card)?);
    meta.insert(checkpoint::STATE_KEY.to_string(), serde_json::to_string(&state)?);
    let w = tch::Tensor::from_slice(&[0.5f32, -1.0, 2.0, 0.25, 3.0, -0.125]).reshape([2, 3]);
    let n = tch::Tensor::from_slice(&[7i64]);
    let b = tch::Tensor::from_slice(&[0.1f64, 0.2]);
    let tensors = vec![
        ("head.weight".to_string(), w.shallow_clone()),
        ("optimizer.step".to_string(), n),
        ("bn.running_mean".to_string(), b),
        ("optimizer.exp_avg.head.weight".to_string(), w),
    ];
    Ok(checkpoint::to_bytes(&tensors, meta)?)
}

fn b64(bytes: &[u8]) -> String {
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

fn service_requests() -> Result<Vec<Seed>> {
    let (w, h) = (48, 40);
    let rgb = encode_rgb_png(&rgb_image(w, h))?;
    let tiff = encode_depth_tiff(&depth_image(w, h), -1.0, DepthCompression::None)?;
    let png16 = encode_depth_png(&depth_image(w, h), 0.001)?;
    let t = Target::ServiceRequest;
    let full = serde_json::json!({
        "rgb": b64(&rgb), "depth": b64(&tiff), "grasps": 3,
        "intrinsics": {"fx": 600.0, "fy": 600.0, "cx": 24.0, "cy": 20.0},
        "crop": {"x": 4, "y": 2, "width": 40, "height": 36},
    });
    let png = serde_json::json!({"rgb": b64(&rgb), "depth": b64(&png16), "depth_scale": 0.001});
    let rgb_only = serde_json::json!({"rgb": b64(&rgb)});
    Ok(vec![
        seed(t, "full.json", full.to_string()),
        seed(t, "depth-png.json", png.to_string()),
        seed(t, "rgb-only.json", rgb_only.to_string()),
        seed(t, "empty.json", "{}"),
    ])
}

/// Up to `n` files of `dir` (sorted) whose names end with `suffix`, each cut to at most
/// `max_lines` lines when `max_lines` is given.
fn shared_files(
    dir: &Path,
    suffix: &str,
    n: usize,
    max_lines: Option<usize>,
) -> Result<Vec<(String, Vec<u8>)>> {
    let mut found = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).with_context(|| format!("reading {}", d.display()))? {
            let p = e?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.to_string_lossy().ends_with(suffix) {
                found.push(p);
            }
        }
    }
    found.sort();
    found
        .into_iter()
        .take(n)
        .map(|p| {
            let mut bytes = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
            if let Some(k) = max_lines {
                let cut =
                    bytes.iter().enumerate().filter(|(_, &b)| b == b'\n').nth(k - 1).map(|(i, _)| i + 1);
                bytes.truncate(cut.unwrap_or(bytes.len()));
            }
            let name = format!("shared-{}", p.file_name().unwrap_or_default().to_string_lossy());
            Ok((name, bytes))
        })
        .collect()
}

/// Every seed; real sample files are added when `shared` (`../shared/data`) is given.
pub fn seeds(shared: Option<&Path>) -> Result<Vec<Seed>> {
    use Target::*;
    let mut out = vec![
        seed(CornellCpos, "cpos.txt", CPOS),
        seed(CornellCpos, "z.txt", Z_TXT),
        seed(CornellPcd, "pcd-16x12.txt", pcd(16, 12)),
        seed(CornellPcd, "pcd-5x3.txt", pcd(5, 3)),
        seed(IvalabAnnotations, "annotations.txt", IVALAB),
        seed(IvalabAnnotations, "one-box.txt", "3 0 0 224 224\n"),
        seed(RegradGrasps, "view.json", REGRAD),
        seed(RegradGrasps, "camera_info.json", REGRAD_CAMERA),
        seed(RegradGrasps, "empty.json", "[]"),
        seed(TrainConfig, "readme.toml", CONFIG_README),
        seed(TrainConfig, "full.toml", CONFIG_FULL),
        seed(TrainConfig, "grconvnet.toml", CONFIG_GRCONVNET),
        seed(Checkpoint, "gt-small-rgbd.safetensors", checkpoint_bytes(Preset::GtSmall, Modality::Rgbd)?),
        seed(Checkpoint, "ggcnn-depth.safetensors", checkpoint_bytes(Preset::GgCnn, Modality::Depth)?),
    ];
    let grasps: Vec<String> = [
        Grasp::new(512.0, 480.5, 0.3, 60.0, 20.0),
        Grasp::new(100.25, 900.0, -1.2, 35.0, 10.0),
        Grasp::new(700.0, 300.0, 1.5, 80.0, 15.0),
    ]
    .iter()
    .map(jacquard::format_grasp)
    .collect();
    out.push(seed(JacquardGrasps, "synth-grasps.txt", grasps.join("\n") + "\n"));
    out.push(seed(JacquardGrasps, "grasps.txt", JACQUARD_GRASPS));
    out.extend(torch_checkpoints());
    let d = depth_image(24, 16);
    out.push(seed(Images, "rgb.png", encode_rgb_png(&rgb_image(24, 16))?));
    out.push(seed(Images, "rgb.jpg", gtpcl_data::io::encode_rgb_jpeg(&rgb_image(24, 16), 90)?));
    out.push(seed(Images, "depth-mm.png", encode_depth_png(&d, 0.001)?));
    out.push(seed(Images, "depth-lzw.tiff", encode_depth_tiff(&d, -1.0, DepthCompression::Lzw)?));
    out.push(seed(Images, "depth.tiff", encode_depth_tiff(&d, -1.0, DepthCompression::None)?));
    let ids: Vec<(String, Option<String>)> =
        SPLIT_IDS.iter().map(|id| (id.to_string(), id.split('_').nth(1).map(str::to_string))).collect();
    for (name, kind) in [
        ("image-wise.json", SplitKind::ImageWise { test_fraction: 0.3, seed: 0 }),
        ("k-fold.json", SplitKind::KFold { folds: 3, fold: 1, seed: 2 }),
        ("object-wise.json", SplitKind::ObjectWise { test_fraction: 0.34, seed: 0 }),
    ] {
        let s = make_split(&ids, kind)?;
        out.push(seed(Split, name, serde_json::to_string_pretty(&s)?));
    }
    out.extend(service_requests()?);
    if let Some(root) = shared {
        for (name, bytes) in shared_files(&root.join("jacquard-samples"), "_grasps.txt", 2, Some(60))? {
            out.push(seed(JacquardGrasps, &name, bytes));
        }
        let ann = root.join("cornell-ivalab-rgb224/annotations");
        for (name, bytes) in shared_files(&ann, ".txt", 3, None)? {
            out.push(seed(IvalabAnnotations, &name, bytes));
        }
        let img = root.join("cornell-ivalab-rgb224/images");
        for (name, bytes) in shared_files(&img, ".png", 1, None)? {
            out.push(seed(Images, &name, bytes));
        }
        let raw = root.join("cornell-raw-frames");
        for (name, bytes) in shared_files(&raw, "d.tiff", 1, None)? {
            out.push(seed(Images, &name, bytes));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use gtpcl_data::split::Split;
    use std::collections::HashSet;

    /// The hand-made seeds are valid inputs (a broken seed would only exercise the
    /// first error path of its parser).
    #[test]
    fn seeds_are_valid_inputs() {
        let all = seeds(None).unwrap();
        let of = |t: Target| all.iter().filter(move |s| s.target == t);
        for s in of(Target::TrainConfig) {
            let c = TrainConfig::from_toml_str(std::str::from_utf8(&s.bytes).unwrap())
                .unwrap_or_else(|e| panic!("{}: {e}", s.name));
            c.validate().unwrap_or_else(|e| panic!("{}: {e}", s.name));
        }
        for s in of(Target::Checkpoint) {
            let p = Path::new(&s.name);
            checkpoint::parse(p, &s.bytes).unwrap().decode(p).unwrap();
        }
        for s in of(Target::TorchCheckpoint) {
            let f = gtpcl_import::torchfile::read(&s.name, &s.bytes).unwrap();
            gtpcl_import::published::map(&s.name, &f).unwrap_or_else(|e| panic!("{}: {e}", s.name));
        }
        let known: HashSet<&str> = SPLIT_IDS.into_iter().collect();
        for s in of(Target::Split) {
            Split::from_json(Path::new(&s.name), std::str::from_utf8(&s.bytes).unwrap(), &known).unwrap();
        }
        let cpos = gtpcl_data::formats::cornell::parse_cpos(Path::new("c"), CPOS).unwrap();
        assert_eq!((cpos.0.len(), cpos.1.len()), (2, 1));
        let p = pcd(16, 12);
        let d = gtpcl_data::formats::cornell::depth_from_pcd(
            Path::new("p"),
            std::str::from_utf8(&p[2..]).unwrap(),
            16,
            12,
        )
        .unwrap();
        assert_eq!(d.data.iter().filter(|v| v.is_nan()).count(), 1);
        use gtpcl_data::formats::regrad;
        let (r, dropped) =
            regrad::parse_grasps(Path::new("r"), REGRAD, Default::default(), &Default::default()).unwrap();
        assert_eq!((r.len(), dropped.len()), (2, 2));
        assert_eq!(regrad::parse_camera(Path::new("c"), REGRAD_CAMERA).unwrap().fx(), 1791.38);
        let cfg = gtpcl_serve::ServeConfig::default();
        for s in of(Target::ServiceRequest).filter(|s| s.name != "empty.json") {
            let gtpcl_serve::Inputs { rgb, depth, opts, .. } =
                gtpcl_serve::parse_request(&s.bytes, &cfg).unwrap();
            let m = if depth.is_some() { Modality::Rgbd } else { Modality::Rgb };
            gtpcl_infer::request::decode_inputs(m, rgb.as_deref(), depth.as_deref(), &opts)
                .unwrap_or_else(|e| panic!("{}: {e}", s.name));
        }
    }
}
