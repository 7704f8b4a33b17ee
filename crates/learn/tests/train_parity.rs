//! Training parity with PyTorch: the same initial weights, the same batches and the
//! same Adam give the same loss at every one of 50 steps, for GT, GR-ConvNet and
//! GG-CNN. This rules out a bug in our loss, gradients (libtorch's autograd through our
//! layer formulations), batch-norm training statistics or Adam: if GT learns slowly
//! from few images, it is the recipe or the data, not the code. The PyTorch side is
//! `train_parity.py` beside this file, on the networks of
//! `shared/bench/torch_reference.py`. Needs the project's .venv (scripts/setup.sh).

use gtpcl_learn::config::{Preset, TrainConfig};
use gtpcl_learn::train::Model;
use gtpcl_nets::loss::grasp_loss;
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor};

const STEPS: usize = 50;
const BATCHES: usize = 3;

// One parity run at a time. Each run draws its batches (`manual_seed(7)`, then `randn`) and
// its initial weights from libtorch's one global generator; side by side in the test
// harness's threads, the draws interleave and each run trains on other numbers every time
// (both sides still see the same ones, through the file). On some draws GR-ConvNet's early
// loss jump amplifies the kernels' last-bit differences past the 3% bound (its step 15 6%
// off PyTorch's in one of three runs of this binary; a clean-clone CI failed at step 25 by
// 3.13%). One at a time (`gtpcl_testing::turn`, as the crate's seeded unit tests take it),
// each test sees the same draws on every run.

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The PyTorch reference (`../shared/bench/torch_reference.py`); absent, the test skips
/// (fails where `GTPCL_REQUIRE_SHARED_DATA=1`, see `gtpcl_testing`).
fn reference() -> Option<PathBuf> {
    gtpcl_testing::shared_file("bench/torch_reference.py")
}

/// Batches with targets shaped like real ones: sparse quality pixels, (cos, sin) of an
/// angle inside them, widths in [0, 1].
fn batches(channels: i64, size: i64, batch: i64) -> Vec<(Tensor, [Tensor; 4])> {
    tch::manual_seed(7);
    let f = (Kind::Float, Device::Cpu);
    (0..BATCHES)
        .map(|_| {
            let x = Tensor::randn([batch, channels, size, size], f);
            let q = Tensor::rand([batch, 1, size, size], f).gt(0.9).to_kind(Kind::Float);
            let a = Tensor::rand([batch, 1, size, size], f) * std::f64::consts::PI;
            let w = Tensor::rand([batch, 1, size, size], f);
            let y = [q.shallow_clone(), a.cos() * &q, a.sin() * &q, w * &q];
            (x, y)
        })
        .collect()
}

fn parity(preset: Preset, model: &str, size: i64, batch: i64) {
    let Some(reference) = reference() else { return };
    // A test that failed still held it: the next one runs all the same.
    let _alone = gtpcl_testing::turn();
    tch::set_num_threads(2);
    let py = root().join(".venv/bin/python");
    assert!(py.is_file(), "{} is missing: run scripts/setup.sh", py.display());
    let mut cfg = TrainConfig::new("unused".into());
    cfg.network = preset.config(4);
    cfg.optim.lr = 1e-3;
    let mut m = Model::new(&cfg, Device::Cpu).unwrap();
    let data = batches(4, size, batch);

    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("start.safetensors");
    let o = cfg.optim;
    let mut named: Vec<(String, Tensor)> =
        m.vs.variables().into_iter().map(|(k, v)| (k, v.detach().contiguous())).collect();
    named.push(("__hyper__".into(), Tensor::from_slice(&[o.lr, o.beta1, o.beta2, o.eps, STEPS as f64])));
    for (i, (x, y)) in data.iter().enumerate() {
        named.push((format!("__x{i}__"), x.shallow_clone()));
        for (name, t) in ["quality", "cos", "sin", "width"].iter().zip(y) {
            named.push((format!("__y{i}_{name}__"), t.shallow_clone()));
        }
    }
    Tensor::write_safetensors(&named, &file).unwrap();
    let theirs = torch_losses(&py, &reference, model, &file);

    let mut ours = Vec::new();
    for s in 0..STEPS {
        let (x, y) = &data[s % BATCHES];
        let out = m.forward_train(x);
        let loss = grasp_loss(&out, y, &o.loss());
        ours.push(loss.double_value(&[]));
        m.adam.zero_grad();
        loss.backward();
        m.adam.step();
    }
    assert_eq!(theirs.len(), STEPS);
    let drop = (ours[0] - ours[STEPS - 1]) / ours[0];
    assert!(drop > 0.05, "{model}: the loss should fall over {STEPS} steps: {ours:?}");
    // fp32 kernels differ (channels-last, fused attention), and a large early step
    // (GR-ConvNet's loss jumps 1.1 → 2.7 at lr 1e-3) amplifies the last bits for a few
    // steps: each step within 3%, on average within 0.5%. A wrong bias correction,
    // moment or loss term is off by far more within a few steps.
    let rels: Vec<f64> = ours.iter().zip(&theirs).map(|(a, b)| (a - b).abs() / b.abs().max(1e-3)).collect();
    for (s, (rel, (a, b))) in rels.iter().zip(ours.iter().zip(&theirs)).enumerate() {
        assert!(
            *rel < 3e-2,
            "{model} step {}: ours {a} vs PyTorch {b} (relative {rel:.2e})\nours {ours:?}\ntheirs {theirs:?}",
            s + 1
        );
    }
    let mean = rels.iter().sum::<f64>() / rels.len() as f64;
    assert!(mean < 5e-3, "{model}: mean relative difference {mean:.2e}\nours {ours:?}\ntheirs {theirs:?}");
}

fn torch_losses(py: &Path, reference: &Path, model: &str, file: &Path) -> Vec<f64> {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/train_parity.py");
    let o = std::process::Command::new(py)
        .arg(&script)
        .arg(reference)
        .args([model, "4"])
        .arg(file)
        .output()
        .expect("python runs");
    assert!(o.status.success(), "{model}: PyTorch side failed: {}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON line");
    v["losses"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

#[test]
fn gt_trains_like_pytorch() {
    parity(Preset::Gt, "gt", 64, 2);
}

/// At 32² (its residual blocks at 8²): the same layers and code paths as at 224², and a
/// seventh of the test time of 64².
#[test]
fn grconvnet_trains_like_pytorch() {
    parity(Preset::GrConvNet, "grconvnet", 32, 4);
}

#[test]
fn ggcnn_trains_like_pytorch() {
    parity(Preset::GgCnn, "ggcnn", 224, 2);
}
