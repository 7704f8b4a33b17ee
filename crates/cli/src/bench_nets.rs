//! Network figures of `gtpcl bench`: forward latency at batch 1 (evaluation mode, no
//! gradients) and the training step at batch 16 (forward, Σ Huber over the four maps,
//! backward, Adam — the step `gtpcl train` runs) for GT, GR-ConvNet and GG-CNN at 224²
//! RGB-D, with PyTorch's figures from `shared/bench/torch_reference.py` measured in the
//! same session beside them as ratios (ours / PyTorch; below 1 is faster).

use crate::bench::{stats, Figure};
use anyhow::{bail, Context, Result};
use gtpcl_learn::adam::Adam;
use gtpcl_learn::config::{OptimConfig, Preset};
use gtpcl_learn::train::grasp_loss;
use gtpcl_nets::Network;
use std::path::{Path, PathBuf};
use std::time::Instant;
use tch::{nn, Device, Kind, Tensor};

/// The networks benchmarked: (our preset, the reference's model name, display name).
pub const NETWORKS: [(Preset, &str, &str); 3] = [
    (Preset::Gt, "gt", "GT"),
    (Preset::GrConvNet, "grconvnet", "GR-ConvNet"),
    (Preset::GgCnn, "ggcnn", "GG-CNN"),
];

fn time_ms(runs: usize, warmup: usize, mut f: impl FnMut()) -> Vec<f64> {
    for _ in 0..warmup {
        f();
    }
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

/// Our forward (batch 1) and training-step (batch `train_batch`) times in ms.
pub fn ours(preset: Preset, size: i64, runs: usize, train_batch: i64) -> Result<(Vec<f64>, Vec<f64>)> {
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = Network::new(&vs.root(), &preset.config(4))?;
    let opts = (Kind::Float, Device::Cpu);
    let x1 = Tensor::randn([1, 4, size, size], opts);
    let fwd = time_ms(runs, 3, || {
        let _ = tch::no_grad(|| net.forward_t(&x1, false));
    });
    let params: Vec<(String, Tensor)> =
        vs.variables().into_iter().filter(|(_, t)| t.requires_grad()).collect();
    let mut adam = Adam::new(params, OptimConfig::default());
    let xb = Tensor::randn([train_batch, 4, size, size], opts);
    let ys = [(); 4].map(|_| Tensor::rand([train_batch, 1, size, size], opts));
    let step = time_ms((runs / 2).max(3), 1, || {
        adam.zero_grad();
        let loss = grasp_loss(&net.forward_t(&xb, true), &ys, 1.0);
        loss.backward();
        adam.step();
    });
    Ok((fwd, step))
}

/// PyTorch's (forward median, train-step median) in ms from the reference script.
pub fn reference(
    python: &Path,
    script: &Path,
    model: &str,
    threads: usize,
    runs: usize,
) -> Result<(f64, f64)> {
    let out = std::process::Command::new(python)
        .arg(script)
        .args(["--model", model, "--channels", "4", "--size", "224", "--threads", &threads.to_string()])
        .args(["--runs", &runs.to_string()])
        .output()
        .with_context(|| format!("cannot run {} {}", python.display(), script.display()))?;
    if !out.status.success() {
        bail!("{} failed: {}", script.display(), String::from_utf8_lossy(&out.stderr));
    }
    let (mut fwd, mut step) = (None, None);
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let v: serde_json::Value =
            serde_json::from_str(line).with_context(|| format!("reference printed `{line}`"))?;
        match v["what"].as_str() {
            Some("forward") => fwd = v["median_ms"].as_f64(),
            Some("train_step") => step = v["median_ms"].as_f64(),
            _ => {}
        }
    }
    match (fwd, step) {
        (Some(f), Some(s)) => Ok((f, s)),
        _ => bail!("the reference printed no forward/train_step figures"),
    }
}

/// Where the reference lives and which Python runs it.
pub struct Reference {
    /// Python with torch (the project's `.venv/bin/python`).
    pub python: PathBuf,
    /// `torch_reference.py`.
    pub script: PathBuf,
}

/// Measures every network, ours and (when `reference` is given) PyTorch's; figures
/// are appended to `figs`, and the ratio table is returned as markdown.
pub fn run(
    figs: &mut Vec<Figure>,
    threads: usize,
    runs: usize,
    reference_of: Option<&Reference>,
) -> Result<String> {
    tch::set_num_threads(threads as i32);
    let mut md = String::from(
        "| network | forward b1 ours (ms) | PyTorch | ratio | train step b16 ours (ms) | PyTorch | ratio |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for (preset, model, name) in NETWORKS {
        let (fwd, step) = ours(preset, 224, runs, 16)?;
        let (f_med, f_min, f_max) = stats(fwd.clone());
        let (s_med, s_min, s_max) = stats(step.clone());
        let reference = match reference_of {
            Some(r) => Some(reference(&r.python, &r.script, model, threads, runs)?),
            None => None,
        };
        let ratio = |ours: f64, theirs: Option<f64>| theirs.map(|t| ours / t);
        figs.push(Figure {
            name: format!("{name} forward b1 224² RGB-D ({threads} thr)"),
            median: f_med,
            min: f_min,
            max: f_max,
            unit: "ms".into(),
            aim: reference.map(|(f, _)| format!("PyTorch {f:.1} ms, ratio {:.2}", f_med / f)),
        });
        figs.push(Figure {
            name: format!("{name} train step b16 224² RGB-D ({threads} thr)"),
            median: s_med,
            min: s_min,
            max: s_max,
            unit: "ms".into(),
            aim: reference.map(|(_, s)| format!("PyTorch {s:.0} ms, ratio {:.2}", s_med / s)),
        });
        let cell = |v: Option<f64>, p: usize| v.map_or("–".to_string(), |v| format!("{v:.p$}"));
        md.push_str(&format!(
            "| {name} | {f_med:.1} | {} | {} | {s_med:.0} | {} | {} |\n",
            cell(reference.map(|r| r.0), 1),
            cell(ratio(f_med, reference.map(|r| r.0)), 2),
            cell(reference.map(|r| r.1), 0),
            cell(ratio(s_med, reference.map(|r| r.1)), 2),
        ));
    }
    Ok(md)
}
