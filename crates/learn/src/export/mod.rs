//! `gtpcl export`: a checkpoint as TorchScript and ONNX, for deployment outside gtpcl
//! (ONNX Runtime, TensorRT, a Jetson). The network is traced from gtpcl's own forward
//! pass by libtorch's tracer (so the graph is exactly what `predict` runs), saved as
//! TorchScript, and converted to ONNX by PyTorch's TorchScript exporter in the
//! project's Python (`onnx_export.py`, embedded here) — the field has ONNX tooling only
//! in Python. The ONNX file is then run by ONNX Runtime on an input the trace did not
//! see and its four maps are compared with gtpcl's; a difference above
//! [`ExportOptions::tolerance`] is an error and no file is left behind.
//!
//! The graph has a fixed input `(1, C, S, S)` — the model card's channels and input
//! size — and outputs `quality`, `cos`, `sin`, `width`, each `(1, 1, S, S)`, raw (as
//! `forward`); the model card travels in the ONNX metadata (`gtpcl.model_card`), so a
//! deployer finds the channel order and normalisation beside the weights.
//!
//! With [`ExportOptions::int8`], the fp32 graph is also quantised by ONNX Runtime's static
//! quantisation (`onnx_int8.py`: QDQ, int8 weights per channel, uint8 activations), its
//! ranges calibrated on the views of synthetic scenes framed as the card says; its maps'
//! difference from the fp32 graph's on those views is reported, not bounded (what int8
//! costs in accuracy is measured by `eval` of the graph, not by a tolerance).

use crate::error::{LearnError, Result};
use crate::infer::Predictor;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tch::{CModule, Device, Kind, Tensor};

/// The Python half, written to a temporary file when run.
const SCRIPT: &str = include_str!("onnx_export.py");
/// The quantiser's Python half.
const INT8_SCRIPT: &str = include_str!("onnx_int8.py");

/// Export settings.
#[derive(Debug, Clone)]
pub struct ExportOptions {
    /// The ONNX file to write.
    pub onnx: PathBuf,
    /// Also keep the TorchScript module here.
    pub torchscript: Option<PathBuf>,
    /// Python with torch, onnx and onnxruntime (the project's `.venv/bin/python`).
    pub python: PathBuf,
    /// ONNX opset.
    pub opset: u32,
    /// Largest allowed |ONNX − gtpcl| over every map value.
    pub tolerance: f64,
    /// Also write an int8 graph here, calibrated on this many synthetic scenes.
    pub int8: Option<(PathBuf, usize)>,
}

/// What the int8 quantisation wrote and measured.
#[derive(Debug, Clone, Deserialize)]
pub struct Int8Report {
    /// Largest |int8 − fp32| per map over the calibration views (both on ONNX Runtime).
    pub max_abs_diff: BTreeMap<String, f64>,
    /// Mean |int8 − fp32| per map over the calibration views.
    pub mean_abs_diff: BTreeMap<String, f64>,
    /// Views the ranges were calibrated on.
    pub calibration_images: usize,
    /// The int8 graph's nodes by operator.
    pub nodes: BTreeMap<String, usize>,
}

/// What the export wrote and measured.
#[derive(Debug, Clone, Deserialize)]
pub struct ExportReport {
    /// Largest |ONNX Runtime − gtpcl| per map.
    pub max_abs_diff: BTreeMap<String, f64>,
    /// The opset used.
    pub opset: u32,
    /// Input names and shapes of the ONNX graph.
    pub inputs: Vec<(String, Vec<serde_json::Value>)>,
    /// Output names and shapes.
    pub outputs: Vec<(String, Vec<serde_json::Value>)>,
    /// ONNX Runtime's version.
    pub onnxruntime: String,
    /// The int8 graph, when asked for.
    #[serde(skip)]
    pub int8: Option<Int8Report>,
}

/// The Python to use: `GTPCL_PYTHON`, else `.venv/bin/python` under the working folder
/// or beside the executable's project, else `python3`.
pub fn default_python() -> PathBuf {
    if let Some(p) = std::env::var_os("GTPCL_PYTHON") {
        return PathBuf::from(p);
    }
    let mut candidates = vec![PathBuf::from(".venv/bin/python")];
    if let Ok(exe) = std::env::current_exe() {
        // target/{debug,release}/gtpcl → the project root.
        if let Some(root) = exe.parent().and_then(Path::parent).and_then(Path::parent) {
            candidates.push(root.join(".venv/bin/python"));
        }
    }
    candidates.into_iter().find(|p| p.exists()).unwrap_or_else(|| PathBuf::from("python3"))
}

/// Traces the checkpoint's network on a `(1, C, S, S)` input into a TorchScript module
/// returning `(1, 4, S, S)`: quality, cos 2θ, sin 2θ, width / 150 as channels.
pub fn trace(p: &Predictor) -> Result<CModule> {
    let (c, s) = (p.card.modality.channels() as i64, p.card.input_size as i64);
    tch::manual_seed(0);
    let x = Tensor::randn([1, c, s, s], (Kind::Float, Device::Cpu));
    let m = tch::no_grad(|| {
        CModule::create_by_tracing("GraspNet", "forward", &[x], &mut |xs| {
            // One output (a traced method returns one value): the maps stacked as
            // channels; the Python side splits them into four named outputs.
            let o = p.net.forward_t(&xs[0], false);
            vec![Tensor::cat(&[o.quality, o.cos, o.sin, o.width], 1)]
        })
    })?;
    Ok(m)
}

/// Exports checkpoint `ckpt` as ONNX (and TorchScript), checked by ONNX Runtime.
pub fn export(ckpt: &Path, opts: &ExportOptions) -> Result<ExportReport> {
    let mut p = Predictor::load(ckpt, Device::Cpu)?;
    // Weights become constants of the traced graph; the tracer takes only tensors that
    // do not require gradients as constants.
    p.vs.freeze();
    let module = trace(&p)?;
    let work = tempfile_dir(&opts.onnx)?;
    let ts = work.join("model.torchscript.pt");
    module.save(&ts)?;
    // The check input: other values than the trace saw.
    let (c, s) = (p.card.modality.channels() as i64, p.card.input_size as i64);
    tch::manual_seed(1);
    let x = Tensor::randn([1, c, s, s], (Kind::Float, Device::Cpu));
    let y = p.forward(&x);
    let check = work.join("check.safetensors");
    let named = [("input", x), ("quality", y.quality), ("cos", y.cos), ("sin", y.sin), ("width", y.width)]
        .map(|(n, t)| (n, t.contiguous()));
    Tensor::write_safetensors(&named, &check)?;
    let card = work.join("card.json");
    std::fs::write(&card, serde_json::to_string(&p.card).expect("serialises"))
        .map_err(|e| LearnError::io(&card, e))?;
    let script = work.join("onnx_export.py");
    std::fs::write(&script, SCRIPT).map_err(|e| LearnError::io(&script, e))?;
    let out = std::process::Command::new(&opts.python)
        .arg(&script)
        .arg(&ts)
        .arg(&check)
        .arg(&opts.onnx)
        .arg(opts.opset.to_string())
        .arg(&card)
        .output()
        .map_err(|e| LearnError::Export(format!("cannot run {}: {e}", opts.python.display())))?;
    let result = (|| {
        if !out.status.success() {
            let err = String::from_utf8_lossy(&out.stderr);
            let tail: Vec<&str> = err.lines().rev().take(6).collect();
            return Err(LearnError::Export(format!(
                "{} {} failed: {}",
                opts.python.display(),
                script.display(),
                tail.into_iter().rev().collect::<Vec<_>>().join("\n")
            )));
        }
        let line = String::from_utf8_lossy(&out.stdout);
        let report: ExportReport =
            serde_json::from_str(line.trim().lines().last().unwrap_or("")).map_err(|e| {
                LearnError::Export(format!("unexpected output of the export script ({e}): {line}"))
            })?;
        // A NaN difference counts as the worst.
        let worst =
            report
                .max_abs_diff
                .values()
                .fold(0.0f64, |a, &v| if v.is_nan() { f64::INFINITY } else { a.max(v) });
        if worst > opts.tolerance {
            return Err(LearnError::Export(format!(
                "ONNX Runtime's maps differ from gtpcl's by {worst:.3e} (> {:.0e}): {:?}",
                opts.tolerance, report.max_abs_diff
            )));
        }
        if let Some(keep) = &opts.torchscript {
            gtpcl_data::io::write_atomic(keep, &std::fs::read(&ts).map_err(|e| LearnError::io(&ts, e))?)?;
        }
        let mut report = report;
        if let Some((int8, scenes)) = &opts.int8 {
            report.int8 = Some(quantise(&p, opts, &work, int8, *scenes)?);
        }
        Ok(report)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&opts.onnx);
        if let Some((int8, _)) = &opts.int8 {
            let _ = std::fs::remove_file(int8);
        }
    }
    let _ = std::fs::remove_dir_all(&work);
    result
}

/// The views of `scenes` synthetic scenes (1024², seed 0) as the card frames and normalises
/// an image, `(N, C, S, S)`: the calibration set of the int8 quantisation.
fn calibration_views(p: &Predictor, work: &Path, scenes: usize) -> Result<Tensor> {
    use gtpcl_data::synth::{write_scenes, SynthConfig};
    use gtpcl_data::transform::{make_view, Augmentation};
    let dir = work.join("calibration-scenes");
    write_scenes(&dir, &SynthConfig::default(), scenes, 2, || {})?;
    let ds = gtpcl_data::Dataset::open(&dir, gtpcl_data::ScanOptions::default())?;
    let (c, s) = (p.card.modality.channels() as i64, p.card.input_size);
    let frame = gtpcl_data::Frame::deploy(p.card.framing);
    let mut all = Vec::with_capacity(scenes * (c as usize) * s * s);
    for i in 0..ds.samples.len() {
        let sample = ds.load(i, &Default::default())?;
        all.extend(make_view(&sample, frame, &Augmentation::NONE, s)?.input(p.card.modality)?);
    }
    Ok(Tensor::from_slice(&all).view([ds.samples.len() as i64, c, s as i64, s as i64]))
}

/// Quantises the fp32 graph `opts.onnx` into `out` (`onnx_int8.py`).
fn quantise(
    p: &Predictor,
    opts: &ExportOptions,
    work: &Path,
    out: &Path,
    scenes: usize,
) -> Result<Int8Report> {
    if scenes == 0 {
        return Err(LearnError::Export("--calibration-scenes must be at least 1".into()));
    }
    let calib = work.join("calibration.safetensors");
    Tensor::write_safetensors(&[("calibration", calibration_views(p, work, scenes)?)], &calib)?;
    let script = work.join("onnx_int8.py");
    std::fs::write(&script, INT8_SCRIPT).map_err(|e| LearnError::io(&script, e))?;
    let run = std::process::Command::new(&opts.python)
        .arg(&script)
        .args([opts.onnx.as_os_str(), calib.as_os_str(), out.as_os_str()])
        .output()
        .map_err(|e| LearnError::Export(format!("cannot run {}: {e}", opts.python.display())))?;
    if !run.status.success() {
        let err = String::from_utf8_lossy(&run.stderr);
        let tail: Vec<&str> = err.lines().rev().take(6).collect();
        return Err(LearnError::Export(format!(
            "the int8 quantisation failed: {}",
            tail.into_iter().rev().collect::<Vec<_>>().join("\n")
        )));
    }
    let line = String::from_utf8_lossy(&run.stdout);
    serde_json::from_str(line.trim().lines().last().unwrap_or(""))
        .map_err(|e| LearnError::Export(format!("unexpected output of the quantiser ({e}): {line}")))
}

/// A fresh working folder beside `out` (same filesystem, so the script's rename is atomic).
fn tempfile_dir(out: &Path) -> Result<PathBuf> {
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = out.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_else(|| "model".into());
    let dir = parent.join(format!(".{name}.export-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| LearnError::io(&dir, e))?;
    Ok(dir)
}
