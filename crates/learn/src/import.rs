//! `gtpcl import`: a published GR-ConvNet or GG-CNN checkpoint (read and renamed by
//! `gtpcl_import`, nothing in it executed) becomes a gtpcl checkpoint — the network built,
//! every weight loaded strictly, and a model card saying where the weights came from
//! (file, SHA-256, class), which channels in which order, the input size, and the
//! preprocessing the authors fed them, so that `predict`, `eval` and `serve` feed the
//! imported network what it was trained on.
//!
//! The preprocessing contract: the GR-ConvNet authors' Cornell framing is a 224 crop
//! around the grasps of a labelled image (their `CornellDataset`) and the centred 224
//! crop of a camera frame (their `CameraData(640, 480, 224)`: rows 128..351, columns
//! 208..431) — exactly gtpcl's `crop-around-labels` framing, which takes the image
//! centre when an image has no labels. Their normalisation (depth minus its mean clipped
//! to [−1, 1], RGB `/255` minus one mean over the three channels, channels D, R, G, B)
//! is gtpcl's (SPEC §3). One difference is documented, not hidden: gtpcl inpaints depth
//! holes before normalising, which their camera path does not (their dataset path does).
//! The parity test checks the contract on two real Cornell frames.

use crate::checkpoint::{self, CardData, CardMetric, CardSource, ModelCard, TrainState, NORMALISATION};
use crate::config::TrainConfig;
use crate::error::{LearnError, Result};
use gtpcl_data::{Format, Framing, Modality};
use gtpcl_grasp::metric::MetricConfig;
use gtpcl_import::{Architecture, GgCnnLayout, Imported, TensorData};
use gtpcl_nets::baselines::GgCnnLayout as NetLayout;
use gtpcl_nets::{Network, NetworkConfig};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use tch::{nn, Device, Tensor};

/// What to assume where the file does not say.
#[derive(Debug, Clone, Default)]
pub struct ImportOptions {
    /// The input channels' meaning; by default from their count (4 → RGB-D, 3 → RGB,
    /// 1 → depth).
    pub modality: Option<Modality>,
    /// The input side the weights were trained at; by default the authors' (224 for
    /// GR-ConvNet, 300 for GG-CNN in its published layout).
    pub input_size: Option<usize>,
    /// How the weights' training images were framed; by default Cornell's crop (the
    /// authors' Cornell models). `Resize` for a model trained on whole resized frames
    /// (the authors' Jacquard models).
    pub framing: Option<Framing>,
    /// The weights' training images had the table levelled out of their depth (see
    /// [`gtpcl_data::level`]): the card says so, and inference levels too.
    pub level_depth: bool,
}

/// What `import` wrote.
#[derive(Debug, Clone)]
pub struct ImportReport {
    /// The checkpoint written.
    pub out: PathBuf,
    /// Its model card.
    pub card: ModelCard,
    /// Tensors loaded.
    pub tensors: usize,
}

fn network_config(a: Architecture) -> NetworkConfig {
    match a {
        Architecture::GrConvNet { in_channels, channels } => {
            NetworkConfig::GrConvNet { in_channels: in_channels as i64, channels: channels as i64 }
        }
        Architecture::GgCnn { in_channels, layout } => NetworkConfig::GgCnn {
            in_channels: in_channels as i64,
            layout: match layout {
                GgCnnLayout::Spec224 => NetLayout::Spec224,
                GgCnnLayout::Published => NetLayout::Published,
            },
        },
    }
}

fn provenance(a: Architecture) -> (&'static str, &'static str, usize) {
    match a {
        Architecture::GrConvNet { .. } => (
            "GR-ConvNet (Kumra et al. 2020), skumra/robotic-grasping inference/models/grconvnet*.py GenerativeResnet",
            "the authors' Cornell framing: a 224 crop around the grasps of a labelled image (CornellDataset), the \
             centred 224 crop of a 640×480 camera frame (CameraData: rows 128..351, columns 208..431) — gtpcl's \
             crop-around-labels framing, which centres on an image without labels; depth in metres minus its mean \
             clipped to [-1, 1], RGB x/255 minus one mean over the three channels, channels D, R, G, B — gtpcl's \
             normalisation. gtpcl inpaints depth holes first (their dataset path does, their camera path does not)",
            224,
        ),
        Architecture::GgCnn { .. } => (
            "GG-CNN (Morrison et al. 2018), dougsm/ggcnn models/ggcnn.py GGCNN",
            "the authors' framing: a 300 crop around the grasps (Cornell) or the centre of the frame, depth in \
             metres minus its mean clipped to [-1, 1] (gtpcl's normalisation; their depth is inpainted, as gtpcl's)",
            300,
        ),
    }
}

fn tensor_of(t: &gtpcl_import::RawTensor) -> Tensor {
    let shape: Vec<i64> = t.shape.iter().map(|&d| d as i64).collect();
    match &t.data {
        TensorData::F32(v) => Tensor::from_slice(v).reshape(&shape),
        TensorData::I64(v) => Tensor::from_slice(v).reshape(&shape),
    }
}

/// Builds the network an imported file holds and loads its weights, strictly.
fn build(file: &str, imp: &Imported) -> Result<(nn::VarStore, NetworkConfig)> {
    let net = network_config(imp.mapped.architecture);
    crate::config::validate_network(&net)?;
    let mut vs = nn::VarStore::new(Device::Cpu);
    Network::new(&vs.root(), &net)?;
    let map: HashMap<String, Tensor> =
        imp.mapped.tensors.iter().map(|(n, t)| (n.clone(), tensor_of(t))).collect();
    gtpcl_nets::weights::load_map(&mut vs, map, Path::new(file))?;
    Ok((vs, net))
}

/// Reads the published checkpoint `src` and writes the gtpcl checkpoint `out`
/// (atomically).
pub fn import_checkpoint(src: &Path, out: &Path, opts: &ImportOptions) -> Result<ImportReport> {
    let file = src.display().to_string();
    let imp = gtpcl_import::read_published(src)?;
    let (vs, net) = build(&file, &imp)?;
    let arch = imp.mapped.architecture;
    let channels = net.in_channels() as usize;
    let modality = match opts.modality {
        Some(m) if m.channels() != channels => {
            return Err(LearnError::config(
                "modality",
                format!("{} has {} channels; the weights take {channels}", m.name(), m.channels()),
            ))
        }
        Some(m) => m,
        None => match channels {
            4 => Modality::Rgbd,
            3 => Modality::Rgb,
            1 => Modality::Depth,
            c => {
                return Err(LearnError::config(
                    "modality",
                    format!("the weights take {c} input channels; say which with --modality"),
                ))
            }
        },
    };
    let (code, preprocessing, default_size) = provenance(arch);
    let default_size = match arch {
        Architecture::GgCnn { layout: GgCnnLayout::Spec224, .. } => 224,
        _ => default_size,
    };
    let size = opts.input_size.unwrap_or(default_size);
    let mut config = TrainConfig::new(PathBuf::from("(not on this machine: the authors' training data)"));
    config.data.format = Some(Format::Cornell);
    config.data.modality = modality;
    config.data.size = size;
    config.data.level_depth = opts.level_depth;
    config.network = net.clone();
    config.validate()?;
    let mut tensors: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let parameters = vs.trainable_variables().iter().map(|t| t.numel() as i64).sum();
    let card = ModelCard {
        gtpcl_version: env!("CARGO_PKG_VERSION").to_string(),
        network: net,
        parameters,
        strategy: "imported".into(),
        modality,
        input_size: size,
        framing: opts.framing.unwrap_or(Format::Cornell.framing()),
        level_depth: opts.level_depth,
        normalisation: NORMALISATION.to_string(),
        data: CardData {
            dir: config.data.dir.clone(),
            format: Format::Cornell,
            train_images: 0,
            val_images: 0,
            label_ratio: 1.0,
            split: serde_json::Value::String("the authors' (see source.file)".into()),
        },
        metric: CardMetric { config: MetricConfig::default(), val_top1: None, epoch: 0 },
        source: Some(CardSource {
            file: src.file_name().map_or(file.clone(), |f| f.to_string_lossy().into_owned()),
            sha256: imp.sha256.clone(),
            format: serde_json::to_value(imp.format)
                .ok()
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_default(),
            class: imp.mapped.root_class.clone(),
            code: code.into(),
            preprocessing: preprocessing.into(),
            dropped: imp.mapped.dropped.clone(),
        }),
    };
    let state = TrainState::default();
    checkpoint::save(out, &config, &card, &state, &tensors)?;
    Ok(ImportReport { out: out.to_path_buf(), card, tensors: tensors.len() })
}
