//! `gtpcl export`: a checkpoint → ONNX (and TorchScript), checked by ONNX Runtime.

use crate::args::ExportArgs;
use anyhow::{Context, Result};
use gtpcl_learn::export::{default_python, export, ExportOptions};

pub fn run(a: ExportArgs) -> Result<()> {
    super::fresh_outputs(std::iter::once(&a.onnx).chain(&a.int8).map(|p| p.as_path()), a.force)?;
    let opts = ExportOptions {
        onnx: a.onnx.clone(),
        torchscript: a.torchscript.clone(),
        python: a.python.clone().unwrap_or_else(default_python),
        opset: a.opset,
        tolerance: a.tolerance,
        int8: a.int8.clone().map(|f| (f, a.calibration_scenes)),
    };
    let r =
        export(&a.checkpoint, &opts).with_context(|| format!("cannot export {}", a.checkpoint.display()))?;
    let shape = |v: &[(String, Vec<serde_json::Value>)]| {
        v.iter()
            .map(|(n, s)| format!("{n} {}", serde_json::to_string(s).unwrap_or_default()))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!("wrote {} (opset {}): {} → {}", a.onnx.display(), r.opset, shape(&r.inputs), shape(&r.outputs));
    let diffs: Vec<String> = r.max_abs_diff.iter().map(|(k, v)| format!("{k} {v:.1e}")).collect();
    println!("checked with ONNX Runtime {}: max |ONNX − gtpcl| {}", r.onnxruntime, diffs.join(", "));
    if let (Some(f), Some(q)) = (&a.int8, &r.int8) {
        let diffs: Vec<String> = q
            .mean_abs_diff
            .iter()
            .map(|(k, v)| format!("{k} {v:.1e} (max {:.1e})", q.max_abs_diff[k]))
            .collect();
        let quantised = ["QuantizeLinear", "DequantizeLinear"].map(|o| q.nodes.get(o).copied().unwrap_or(0));
        println!(
            "wrote {} (int8, calibrated on {} synthetic scenes; {} QuantizeLinear / {} DequantizeLinear nodes): mean |int8 − fp32| over those views {}",
            f.display(),
            q.calibration_images,
            quantised[0],
            quantised[1],
            diffs.join(", ")
        );
    }
    if let Some(ts) = &a.torchscript {
        println!("wrote {}", ts.display());
    }
    Ok(())
}
