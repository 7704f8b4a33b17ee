//! Numerical parity with the PyTorch reference: weights exported by
//! `shared/bench/torch_reference.py --export` (PyTorch names, non-trivial batch-norm
//! statistics) load into our networks by name, and the four output maps on the
//! reference's fixed input agree to 1e-4. Needs the project's .venv (scripts/setup.sh).

use gtpcl_nets::gt::{Attention, GtConfig};
use gtpcl_nets::{weights, Network, NetworkConfig};
use std::path::{Path, PathBuf};
use tch::{nn, Device, Tensor};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The PyTorch reference (`../shared/bench/torch_reference.py`); absent, the test skips
/// (fails where `GTPCL_REQUIRE_SHARED_DATA=1`, see `gtpcl_testing`).
fn reference() -> Option<PathBuf> {
    gtpcl_testing::shared_file("bench/torch_reference.py")
}

fn export(reference: &Path, model: &str, channels: i64, size: i64, dir: &Path) -> PathBuf {
    let out = dir.join(format!("{model}.safetensors"));
    let py = root().join(".venv/bin/python");
    assert!(py.is_file(), "{} is missing: run scripts/setup.sh", py.display());
    let o = std::process::Command::new(py)
        .arg(reference)
        .args([
            "--model",
            model,
            "--channels",
            &channels.to_string(),
            "--size",
            &size.to_string(),
            "--threads",
            "2",
            "--export",
        ])
        .arg(&out)
        .output()
        .expect("python runs");
    assert!(o.status.success(), "export failed: {}", String::from_utf8_lossy(&o.stderr));
    out
}

fn parity(model: &str, cfg: NetworkConfig, channels: i64, size: i64) {
    let Some(reference) = reference() else { return };
    tch::set_num_threads(2);
    let dir = tempfile::tempdir().unwrap();
    let file = export(&reference, model, channels, size, dir.path());
    let mut vs = nn::VarStore::new(Device::Cpu);
    let net = Network::new(&vs.root(), &cfg).unwrap();
    weights::load_strict(&mut vs, &file).unwrap();
    let all: std::collections::HashMap<String, Tensor> =
        Tensor::read_safetensors(&file).unwrap().into_iter().collect();
    let out = tch::no_grad(|| net.forward_t(&all["__input__"], false));
    for (name, got) in ["quality", "cos", "sin", "width"].iter().zip(out.maps()) {
        let want = &all[&format!("__out_{name}__")];
        assert_eq!(got.size(), vec![1, 1, size, size], "{model} {name} shape");
        assert_eq!(got.size(), want.size());
        let diff = (got - want).abs().max().double_value(&[]);
        assert!(diff <= 1e-4, "{model} {name}: max abs diff {diff}");
    }
}

#[test]
fn gt_gsa_matches_pytorch() {
    parity("gt", NetworkConfig::Gt(GtConfig::default()), 4, 224);
}

#[test]
fn gt_ssa_matches_pytorch() {
    parity("gt-ssa", NetworkConfig::Gt(GtConfig { attention: Attention::Ssa, ..Default::default() }), 4, 224);
}

#[test]
fn grconvnet_matches_pytorch() {
    parity("grconvnet", NetworkConfig::GrConvNet { in_channels: 4, channels: 32 }, 4, 224);
}

#[test]
fn ggcnn_matches_pytorch() {
    parity("ggcnn", NetworkConfig::GgCnn { in_channels: 4, layout: Default::default() }, 4, 224);
}

#[test]
fn gt_matches_pytorch_at_another_size_and_rgb() {
    parity("gt", NetworkConfig::Gt(GtConfig { in_channels: 3, ..Default::default() }), 3, 160);
}

/// Our FLOP count per forward equals PyTorch's `FlopCounterMode` on the reference
/// networks at 224² RGB-D (GT with GSA, GR-ConvNet, GG-CNN), less the attention products
/// that its CPU attention kernel does not count.
#[test]
fn flop_counts_match_pytorchs_counter() {
    let py = root().join(".venv/bin/python");
    let script = r#"
import importlib.util, sys, torch
from torch.utils.flop_counter import FlopCounterMode
spec = importlib.util.spec_from_file_location("r", sys.argv[1])
r = importlib.util.module_from_spec(spec)
spec.loader.exec_module(r)
for m in ["gt", "grconvnet", "ggcnn"]:
    net = r.MODELS[m](4).eval()
    with torch.no_grad(), FlopCounterMode(display=False) as c:
        net(torch.zeros(1, 4, 224, 224))
    print(m, c.get_total_flops())
"#;
    let Some(reference) = reference() else { return };
    let o =
        std::process::Command::new(py).args(["-c", script]).arg(&reference).output().expect("python runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    let theirs = |name: &str| -> u64 {
        text.lines()
            .find_map(|l| l.strip_prefix(name).and_then(|v| v.strip_prefix(' ')))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("no count for {name} in {text}"))
    };
    for (name, cfg) in [
        ("gt", NetworkConfig::Gt(GtConfig::default())),
        ("grconvnet", NetworkConfig::GrConvNet { in_channels: 4, channels: 32 }),
        ("ggcnn", NetworkConfig::GgCnn { in_channels: 4, layout: Default::default() }),
    ] {
        let ours =
            gtpcl_nets::flops::forward_flops(&cfg, 224) - gtpcl_nets::flops::attention_flops(&cfg, 224);
        assert_eq!(ours, theirs(name), "{name}: ours {ours}, PyTorch {}", theirs(name));
    }
}
