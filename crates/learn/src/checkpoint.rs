//! Checkpoints: one standard safetensors file holding the network's tensors under the
//! reference names (so `safetensors.torch.load_file` + `load_state_dict(strict=False)`
//! reads it in PyTorch), the optimizer's moments under `optimizer.…`, and three JSON
//! strings in the header's metadata: `gtpcl.config` (the resolved [`TrainConfig`]),
//! `gtpcl.model_card` ([`ModelCard`]) and `gtpcl.state` ([`TrainState`]).
//!
//! Files are written to a temporary file and renamed, so a reader sees either the old
//! or the new checkpoint, never part of one. Reading checks the header, every tensor's
//! dtype, shape, byte length and finiteness (a NaN weight would give
//! NaN maps), and the metadata, and names what is wrong.

use crate::config::TrainConfig;
use crate::error::{LearnError, Result};
pub use gtpcl_infer::card::{CardData, CardMetric, CardSource, CARD_KEY, NORMALISATION};
use gtpcl_nets::NetworkConfig;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use tch::{Kind, Tensor};

/// Metadata key of the training config.
pub const CONFIG_KEY: &str = "gtpcl.config";
/// What a user of a checkpoint needs to know, with its network typed (rebuilt from it).
pub type ModelCard = gtpcl_infer::card::ModelCard<NetworkConfig>;

/// Metadata key of the training state.
pub const STATE_KEY: &str = "gtpcl.state";

/// Where a run stands: enough to resume it exactly (`default()`: a run not started).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainState {
    /// Epochs fully done.
    pub epoch: u64,
    /// Batches done within epoch `epoch` (0 at an epoch boundary).
    pub batch: u64,
    /// Optimiser steps in all.
    pub step: u64,
    /// Best validation top-1 so far and its epoch.
    pub best: Option<(f64, u64)>,
    /// Sum and count of the losses of epoch `epoch` so far (for its mean on resume).
    pub epoch_loss: (f64, u64),
    /// Validation loss of the best epoch (the tie-breaker between equal accuracies).
    #[serde(default)]
    pub best_loss: Option<f64>,
    /// Training wall-clock seconds so far, over every invocation (the minutes budget).
    #[serde(default)]
    pub seconds: f64,
    /// `best` holds the starting weights (validated before the first step, and no epoch
    /// has beaten them since).
    #[serde(default)]
    pub best_is_start: bool,
}

/// A checkpoint read from disk.
#[derive(Debug)]
pub struct Checkpoint {
    /// The file.
    pub path: PathBuf,
    /// The run's config.
    pub config: TrainConfig,
    /// The model card.
    pub card: ModelCard,
    /// Where the run stood.
    pub state: TrainState,
    /// Every tensor (network and optimizer) by name, on the CPU.
    pub tensors: HashMap<String, Tensor>,
}

impl Checkpoint {
    /// The network's tensors (everything but the optimizer state).
    pub fn weights(&self) -> HashMap<String, Tensor> {
        self.tensors
            .iter()
            .filter(|(k, _)| !k.starts_with("optimizer."))
            .map(|(k, v)| (k.clone(), v.shallow_clone()))
            .collect()
    }
}

fn dtype_of(kind: Kind) -> Option<(Dtype, Kind)> {
    match kind {
        Kind::Float | Kind::Half | Kind::BFloat16 => Some((Dtype::F32, Kind::Float)),
        Kind::Double => Some((Dtype::F64, Kind::Double)),
        Kind::Int64 => Some((Dtype::I64, Kind::Int64)),
        _ => None,
    }
}

fn kind_of(d: Dtype) -> Option<Kind> {
    match d {
        Dtype::F32 => Some(Kind::Float),
        Dtype::F64 => Some(Kind::Double),
        Dtype::I64 => Some(Kind::Int64),
        _ => None,
    }
}

/// Serialises tensors and metadata into safetensors bytes.
pub fn to_bytes(tensors: &[(String, Tensor)], metadata: HashMap<String, String>) -> Result<Vec<u8>> {
    let mut raw: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        let (dtype, kind) = dtype_of(t.kind()).ok_or_else(|| {
            LearnError::checkpoint(
                Path::new("<memory>"),
                format!("`{name}` has unsupported kind {:?}", t.kind()),
            )
        })?;
        let t = t.to_device(tch::Device::Cpu).to_kind(kind).contiguous();
        let numel = t.numel();
        let mut bytes = vec![0u8; numel * dtype.size()];
        t.copy_data_u8(&mut bytes, numel);
        let shape = t.size().iter().map(|&d| d as usize).collect();
        raw.push((name.clone(), dtype, shape, bytes));
    }
    let views: Vec<(String, TensorView)> = raw
        .iter()
        .map(|(n, d, s, b)| (n.clone(), TensorView::new(*d, s.clone(), b).expect("consistent sizes")))
        .collect();
    safetensors::tensor::serialize(views, &Some(metadata))
        .map_err(|e| LearnError::checkpoint(Path::new("<memory>"), format!("{e:?}")))
}

/// Writes a checkpoint of `net` with its weights as initialised after `tch::manual_seed(seed)`,
/// fed RGB-D at `size`² (Jacquard's framing): the untrained models that benchmarks and the
/// export tests run.
pub fn save_untrained(path: &Path, net: &NetworkConfig, size: usize, seed: i64) -> Result<()> {
    use gtpcl_data::Modality;
    let mut config = TrainConfig::new(PathBuf::from("untrained"));
    config.network = net.clone();
    config.data.size = size;
    config.data.modality = Modality::Rgbd;
    config.validate()?;
    tch::manual_seed(seed);
    let vs = tch::nn::VarStore::new(tch::Device::Cpu);
    gtpcl_nets::Network::new(&vs.root(), net)?;
    let mut tensors: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let parameters = tensors.iter().filter(|(_, t)| t.requires_grad()).map(|(_, t)| t.numel() as i64).sum();
    let card = ModelCard::untrained(net.clone(), parameters, size, "untrained");
    save(path, &config, &card, &TrainState::default(), &tensors)
}

/// Writes a checkpoint atomically: the tensors, and the config, card and state as JSON in
/// the header's metadata.
pub fn save(
    path: &Path,
    config: &TrainConfig,
    card: &ModelCard,
    state: &TrainState,
    tensors: &[(String, Tensor)],
) -> Result<()> {
    let mut meta = HashMap::new();
    meta.insert(CONFIG_KEY.to_string(), serde_json::to_string(config).expect("serialises"));
    meta.insert(CARD_KEY.to_string(), serde_json::to_string(card).expect("serialises"));
    meta.insert(STATE_KEY.to_string(), serde_json::to_string(state).expect("serialises"));
    let bytes = to_bytes(tensors, meta).map_err(|e| match e {
        LearnError::Checkpoint { msg, .. } => LearnError::checkpoint(path, msg),
        e => e,
    })?;
    gtpcl_data::io::write_atomic(path, &bytes)?;
    Ok(())
}

/// The parsed parts of a checkpoint file without libtorch: metadata strings and tensors
/// as (dtype, shape, bytes). Every check of the format lives here.
#[derive(Debug)]
pub struct RawCheckpoint {
    /// Header metadata.
    pub metadata: HashMap<String, String>,
    /// Tensors: name → (dtype, shape, little-endian bytes).
    pub tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
}

/// Parses safetensors bytes, naming `path` in errors. A PyTorch file (`torch.save`'s zip or
/// legacy pickle, as [`gtpcl_import::torchfile::sniff`] tells them) is refused with the
/// command that converts it.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<RawCheckpoint> {
    let err = |m: String| LearnError::checkpoint(path, m);
    let not_safetensors = |e: safetensors::SafeTensorError| {
        use gtpcl_import::SourceFormat as F;
        match gtpcl_import::torchfile::sniff(bytes) {
            Some(f @ (F::TorchZip | F::TorchLegacy)) => err(format!(
                "not a safetensors file but a PyTorch checkpoint ({}); convert it first with \
                 `gtpcl import {} -o model.safetensors`, then use model.safetensors",
                if f == F::TorchZip {
                    "torch.save's zip format"
                } else {
                    "torch.save's legacy pickle format"
                },
                path.display()
            )),
            _ => err(format!("not a safetensors file: {e:?}")),
        }
    };
    let (_, meta) = SafeTensors::read_metadata(bytes).map_err(not_safetensors)?;
    let metadata = meta.metadata().clone().unwrap_or_default();
    let st = SafeTensors::deserialize(bytes).map_err(not_safetensors)?;
    let mut tensors = Vec::new();
    for (name, view) in st.tensors() {
        let dtype = view.dtype();
        if kind_of(dtype).is_none() {
            return Err(err(format!("`{name}` has dtype {dtype:?}; only F32, F64 and I64 are read")));
        }
        let shape = view.shape().to_vec();
        let numel = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        if numel.and_then(|n| n.checked_mul(dtype.size())) != Some(view.data().len()) {
            return Err(err(format!("`{name}` has {} bytes for shape {shape:?}", view.data().len())));
        }
        let data = view.data();
        let finite = match dtype {
            Dtype::F32 => {
                data.chunks_exact(4).all(|b| f32::from_le_bytes(b.try_into().expect("4")).is_finite())
            }
            Dtype::F64 => {
                data.chunks_exact(8).all(|b| f64::from_le_bytes(b.try_into().expect("8")).is_finite())
            }
            _ => true,
        };
        if !finite {
            return Err(err(format!("`{name}` holds NaN or infinite values")));
        }
        tensors.push((name, dtype, shape, data.to_vec()));
    }
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(RawCheckpoint { metadata, tensors })
}

fn meta_json<T: serde::de::DeserializeOwned>(
    path: &Path,
    m: &HashMap<String, String>,
    key: &str,
) -> Result<T> {
    let s = m.get(key).ok_or_else(|| {
        LearnError::checkpoint(path, format!("no `{key}` in the metadata: not a gtpcl checkpoint"))
    })?;
    serde_json::from_str(s).map_err(|e| LearnError::checkpoint(path, format!("`{key}`: {e}")))
}

impl RawCheckpoint {
    /// The model card, its network config checked (a card asking for an impossible or
    /// absurdly large network is refused before anything is built).
    pub fn card(&self, path: &Path) -> Result<ModelCard> {
        let card: ModelCard = meta_json(path, &self.metadata, CARD_KEY)?;
        crate::config::validate_network(&card.network)
            .map_err(|e| LearnError::checkpoint(path, format!("`{CARD_KEY}`: {e}")))?;
        Ok(card)
    }

    /// The run's config (checked by [`TrainConfig::validate`]), model card and state.
    pub fn decode(&self, path: &Path) -> Result<(TrainConfig, ModelCard, TrainState)> {
        let config: TrainConfig = meta_json(path, &self.metadata, CONFIG_KEY)?;
        config.validate().map_err(|e| LearnError::checkpoint(path, format!("`{CONFIG_KEY}`: {e}")))?;
        let card = self.card(path)?;
        let state: TrainState = meta_json(path, &self.metadata, STATE_KEY)?;
        Ok((config, card, state))
    }
}

/// Reads a checkpoint written by [`save`].
pub fn load(path: &Path) -> Result<Checkpoint> {
    let bytes = std::fs::read(path).map_err(|e| LearnError::io(path, e))?;
    let raw = parse(path, &bytes)?;
    let (config, card, state) = raw.decode(path)?;
    let tensors = raw_tensors(raw.tensors);
    Ok(Checkpoint { path: path.to_path_buf(), config, card, state, tensors })
}

/// The tensors of a parsed file as libtorch tensors on the CPU.
pub fn load_tensors_from(raw: RawCheckpoint) -> HashMap<String, Tensor> {
    raw_tensors(raw.tensors)
}

fn raw_tensors(raw: Vec<(String, Dtype, Vec<usize>, Vec<u8>)>) -> HashMap<String, Tensor> {
    raw.into_iter()
        .map(|(n, d, s, b)| {
            let shape: Vec<i64> = s.iter().map(|&x| x as i64).collect();
            let t = Tensor::from_data_size(&b, &shape, kind_of(d).expect("checked in parse"));
            (n, t)
        })
        .collect()
}

/// Reads every tensor of any safetensors file (a checkpoint, a PCL encoder, weights
/// exported from PyTorch), ignoring metadata.
pub fn load_tensors(path: &Path) -> Result<HashMap<String, Tensor>> {
    let bytes = std::fs::read(path).map_err(|e| LearnError::io(path, e))?;
    Ok(raw_tensors(parse(path, &bytes)?.tensors))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_round_trip_and_damage_is_named() {
        let t = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0]).reshape([2, 2]);
        let i = Tensor::from_slice(&[7i64]);
        let mut meta = HashMap::new();
        meta.insert("k".to_string(), "v".to_string());
        let bytes = to_bytes(&[("a.weight".into(), t.shallow_clone()), ("n".into(), i)], meta).unwrap();
        let raw = parse(Path::new("x.safetensors"), &bytes).unwrap();
        assert_eq!(raw.metadata["k"], "v");
        let m = raw_tensors(raw.tensors);
        assert!(m["a.weight"].equal(&t));
        assert_eq!(m["n"].int64_value(&[0]), 7);

        for cut in [0, 7, 8, 20, bytes.len() - 1] {
            let e = parse(Path::new("x.safetensors"), &bytes[..cut]).unwrap_err().to_string();
            assert!(e.contains("x.safetensors") && e.contains("not a safetensors file"), "{cut}: {e}");
        }
        let e = meta_json::<TrainState>(Path::new("y"), &HashMap::new(), STATE_KEY).unwrap_err().to_string();
        assert!(e.contains("gtpcl.state") && e.contains("not a gtpcl checkpoint"), "{e}");
    }

    #[test]
    fn a_pytorch_file_is_refused_with_the_import_command() {
        let t: &[(&str, &[usize], &[f32])] = &[("w", &[2], &[1.0, 2.0])];
        let files = [
            (gtpcl_import::fixture::zip_state_dict(t), "zip format"),
            (gtpcl_import::fixture::legacy_state_dict(t), "legacy pickle format"),
            // A few bytes of each: the zip magic, and a pickle's protocol opcode.
            (b"PK\x03\x04\x14\x00\x00\x00\x08\x00".to_vec(), "zip format"),
            (vec![0x80, 0x02, 0x8a, 0x0a, 0x6c, 0xfc], "legacy pickle format"),
        ];
        for (bytes, kind) in files {
            let e = parse(Path::new("runs/model.pt"), &bytes).unwrap_err().to_string();
            assert!(
                e.starts_with("checkpoint runs/model.pt: not a safetensors file but a PyTorch checkpoint"),
                "{e}"
            );
            assert!(
                e.contains(kind) && e.contains("`gtpcl import runs/model.pt -o model.safetensors`"),
                "{e}"
            );
        }
        // Other bytes keep the plain message.
        let e = parse(Path::new("notes.txt"), b"hello, world").unwrap_err().to_string();
        assert!(e.contains("not a safetensors file: ") && !e.contains("gtpcl import"), "{e}");
    }
}
