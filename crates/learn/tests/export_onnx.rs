//! `gtpcl export` for every network: GT with each attention (GSA, SSA, ViT) and each
//! feed-forward (cross-token FFL, plain FFN), GR-ConvNet, and GG-CNN in both padding
//! layouts. Each random-initialised network is saved as a checkpoint, traced, converted
//! to ONNX and run by ONNX Runtime (the project's .venv, scripts/setup.sh); its four maps
//! must equal gtpcl's to 1e-4.
#![allow(clippy::print_stdout, clippy::print_stderr)] // tests report figures to whoever runs them

use gtpcl_data::{Format, Modality};
use gtpcl_grasp::metric::MetricConfig;
use gtpcl_learn::checkpoint::{self, CardData, CardMetric, ModelCard, TrainState};
use gtpcl_learn::config::TrainConfig;
use gtpcl_learn::export::{export, ExportOptions};
use gtpcl_nets::baselines::GgCnnLayout;
use gtpcl_nets::gt::{Attention, FeedForward, GtConfig};
use gtpcl_nets::{Network, NetworkConfig};
use std::path::{Path, PathBuf};
use tch::{nn, Device};

fn save(path: &Path, net: NetworkConfig, size: usize) {
    let mut config = TrainConfig::new(PathBuf::from("runs/synth"));
    config.network = net.clone();
    config.data.size = size;
    config.data.modality = Modality::Rgbd;
    config.validate().unwrap();
    tch::manual_seed(3);
    let vs = nn::VarStore::new(Device::Cpu);
    Network::new(&vs.root(), &net).unwrap();
    let mut tensors: Vec<(String, tch::Tensor)> = vs.variables().into_iter().collect();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let card = ModelCard {
        gtpcl_version: "test".into(),
        network: net,
        parameters: 0,
        strategy: "GT".into(),
        modality: Modality::Rgbd,
        input_size: size,
        framing: Format::Jacquard.framing(),
        normalisation: checkpoint::NORMALISATION.into(),
        data: CardData {
            dir: "runs/synth".into(),
            format: Format::Jacquard,
            train_images: 0,
            val_images: 0,
            label_ratio: 1.0,
            split: serde_json::Value::Null,
        },
        metric: CardMetric { config: MetricConfig::default(), val_top1: None, epoch: 0 },
        source: None,
    };
    checkpoint::save(path, &config, &card, &TrainState::default(), &tensors).unwrap();
}

#[test]
fn every_network_round_trips_through_onnx_runtime() {
    let python = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    let gt =
        |attention, ffl| NetworkConfig::Gt(GtConfig { in_channels: 4, attention, ffl, ..Default::default() });
    let nets = [
        ("gt-gsa-ffl", gt(Attention::Gsa, FeedForward::CrossToken), 64),
        ("gt-ssa-ffn", gt(Attention::Ssa, FeedForward::Plain), 64),
        ("gt-vit-ffl", gt(Attention::Vit, FeedForward::CrossToken), 64),
        ("gt-gsa-ffn", gt(Attention::Gsa, FeedForward::Plain), 64),
        ("grconvnet", NetworkConfig::GrConvNet { in_channels: 4, channels: 16 }, 64),
        ("ggcnn", NetworkConfig::GgCnn { in_channels: 4, layout: GgCnnLayout::Spec224 }, 224),
        ("ggcnn-published", NetworkConfig::GgCnn { in_channels: 4, layout: GgCnnLayout::Published }, 300),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (name, net, size) in nets {
        let ckpt = dir.path().join(format!("{name}.safetensors"));
        save(&ckpt, net, size);
        let onnx = dir.path().join(format!("{name}.onnx"));
        let opts = ExportOptions {
            onnx: onnx.clone(),
            torchscript: Some(dir.path().join(format!("{name}.pt"))),
            python: python.clone(),
            opset: 17,
            tolerance: 1e-4,
        };
        let r = export(&ckpt, &opts).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(onnx.exists() && dir.path().join(format!("{name}.pt")).exists(), "{name}");
        assert_eq!(r.outputs.len(), 4, "{name}");
        assert_eq!(r.inputs[0].1, vec![serde_json::json!(1), 4.into(), size.into(), size.into()], "{name}");
        let worst = r.max_abs_diff.values().cloned().fold(0.0, f64::max);
        eprintln!("{name}: max |ONNX − gtpcl| {worst:.2e}");
        assert!(worst < 1e-4, "{name}: {worst}");
    }
    // A tolerance nothing can meet: an error, and no ONNX file is left behind.
    let ckpt = dir.path().join("grconvnet.safetensors");
    let onnx = dir.path().join("strict.onnx");
    let opts = ExportOptions { onnx: onnx.clone(), torchscript: None, python, opset: 17, tolerance: -1.0 };
    let e = export(&ckpt, &opts).unwrap_err().to_string();
    assert!(e.contains("differ from gtpcl's"), "{e}");
    assert!(!onnx.exists());
}
