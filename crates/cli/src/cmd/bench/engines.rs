//! Engine figures of `gtpcl bench` (`--only engines`): each network's batch-1 forward at
//! 224² RGB-D (seeded, untrained weights) on libtorch, on ONNX Runtime in fp32 and in int8
//! (static quantisation calibrated on synthetic scenes), and PyTorch eager
//! (`shared/bench/torch_reference.py`, fp32), side by side in one run; and the predict path
//! (a 1024² Jacquard PNG + TIFF read from disk → grasps, `gtpcl_infer::request::detect`)
//! on each engine. A reference or an engine that fails costs its own cell, not the table.

use super::{stats, Figure};
use anyhow::Result;
use gtpcl_data::io::read_bytes;
use gtpcl_infer::onnx::{OnnxEngine, OnnxOptions};
use gtpcl_infer::request::{detect, DetectOptions};
use gtpcl_infer::{Detector, Engine};
use gtpcl_learn::export::{export, ExportOptions};
use gtpcl_learn::infer::Predictor;
use gtpcl_nets::precision::Precision;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Where the PyTorch reference lives, when it is compared.
pub struct Setup<'a> {
    /// Python with torch, onnx and onnxruntime.
    pub python: PathBuf,
    /// `torch_reference.py`, when `--compare-torch`.
    pub reference: Option<&'a Path>,
    /// Threads of every engine.
    pub threads: usize,
    /// Timed runs per figure.
    pub runs: usize,
}

/// An engine, or why it could not be had (that engine's cells say so).
type Loaded = Result<Box<dyn Engine>, String>;

fn forward_ms(engine: &mut dyn Engine, runs: usize) -> Result<Vec<f64>> {
    let c = engine.card().modality.channels();
    let s = engine.card().input_size;
    let x: Vec<f32> = (0..c * s * s).map(|i| ((i * 7919) % 2000) as f32 / 1000.0 - 1.0).collect();
    for _ in 0..3 {
        engine.forward(&x, 1)?;
    }
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            engine.forward(&x, 1)?;
            Ok(t.elapsed().as_secs_f64() * 1e3)
        })
        .collect()
}

/// The predict path (files read → grasps) on `d`, ms per image.
fn predict_ms(d: &mut Detector, rgb: &Path, depth: &Path, runs: usize) -> Result<Vec<f64>> {
    let opts = DetectOptions::default();
    let once = |d: &mut Detector| -> Result<f64> {
        let t = Instant::now();
        let (r, z) = (read_bytes(rgb)?, read_bytes(depth)?);
        let out =
            detect(d, Some(&r), Some(&z), &opts).map_err(|e| anyhow::anyhow!("{}: {e}", rgb.display()))?;
        std::hint::black_box(out.grasps);
        Ok(t.elapsed().as_secs_f64() * 1e3)
    };
    once(d)?; // warm-up
    (0..runs).map(|_| once(d)).collect()
}

/// Measures every network on every engine; figures go to `figs`, the side-by-side table
/// is returned as markdown. `files` is one RGB-D image (PNG, TIFF) for the predict path.
pub fn run(figs: &mut Vec<Figure>, setup: &Setup, files: (&Path, &Path)) -> Result<String> {
    let work = tempfile::tempdir()?;
    let mut md = String::from(
        "| network | forward b1: libtorch fp32 (ms) | ONNX Runtime fp32 | ratio to libtorch | ONNX Runtime int8 | ratio to libtorch | \
         PyTorch eager fp32 | predict 1024² files → grasps: libtorch | ONNX Runtime fp32 | ONNX Runtime int8 |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    let ort_opts = OnnxOptions { threads: setup.threads, ..Default::default() };
    for (preset, model) in super::nets::NETWORKS {
        let net = preset.config(4);
        let name = net.name();
        let ckpt = work.path().join(format!("{model}.safetensors"));
        gtpcl_learn::checkpoint::save_untrained(&ckpt, &net, 224, 0)?;
        let (onnx, int8) =
            (work.path().join(format!("{model}.onnx")), work.path().join(format!("{model}.int8.onnx")));
        let exported = export(
            &ckpt,
            &ExportOptions {
                onnx: onnx.clone(),
                torchscript: None,
                python: setup.python.clone(),
                opset: 17,
                tolerance: 1e-4,
                int8: Some((int8.clone(), 8)),
            },
        );
        let mut engines: Vec<(&str, Loaded)> =
            vec![("libtorch fp32", Ok(Box::new(Predictor::load(&ckpt, tch::Device::Cpu)?)))];
        for (what, path) in [("ONNX Runtime fp32", &onnx), ("ONNX Runtime int8", &int8)] {
            let e = match &exported {
                Ok(_) => OnnxEngine::load(path, &ort_opts)
                    .map(|e| Box::new(e) as Box<dyn Engine>)
                    .map_err(|e| e.to_string()),
                Err(e) => Err(format!("export failed: {e}")),
            };
            engines.push((what, e));
        }
        let mut fwd = Vec::new();
        let mut pred = Vec::new();
        for (what, engine) in engines {
            let (f, p) = match engine {
                Ok(mut e) => {
                    let f = forward_ms(&mut *e, setup.runs).map(stats).map_err(|e| e.to_string());
                    let mut d = Detector::new(e);
                    let p = predict_ms(&mut d, files.0, files.1, setup.runs.min(10))
                        .map(stats)
                        .map_err(|e| e.to_string());
                    (f, p)
                }
                Err(e) => (Err(e.clone()), Err(e)),
            };
            for (fig, r) in [("forward b1 224² RGB-D", &f), ("predict 1024² files → grasps", &p)] {
                match r {
                    Ok((median, min, max)) => figs.push(Figure {
                        name: format!("{name} {fig} ({what}, {} thr)", setup.threads),
                        median: *median,
                        min: *min,
                        max: *max,
                        unit: "ms".into(),
                        aim: None,
                    }),
                    Err(e) => eprintln!("bench: {name} on {what}: {e}"),
                }
            }
            fwd.push(f.ok().map(|t| t.0));
            pred.push(p.ok().map(|t| t.0));
        }
        let torch = setup.reference.map(|script| {
            super::nets::reference(&setup.python, script, model, setup.threads, setup.runs, Precision::Fp32)
                .map(|r| r.0)
                .map_err(|e| e.to_string())
        });
        if let Some(Err(e)) = &torch {
            eprintln!("bench: PyTorch eager {name}: {e}");
        }
        let cell = |v: Option<f64>| v.map_or("failed".to_string(), |v| format!("{v:.1}"));
        let ratio = |v: Option<f64>| match (v, fwd[0]) {
            (Some(a), Some(b)) => format!("{:.2}", a / b),
            _ => "–".into(),
        };
        let torch_cell = match &torch {
            None => "not run (--compare-torch)".to_string(),
            Some(Ok(t)) => format!("{t:.1}"),
            Some(Err(_)) => "failed".into(),
        };
        md.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} | {torch_cell} | {} | {} | {} |\n",
            cell(fwd[0]),
            cell(fwd[1]),
            ratio(fwd[1]),
            cell(fwd[2]),
            ratio(fwd[2]),
            cell(pred[0]),
            cell(pred[1]),
            cell(pred[2]),
        ));
    }
    Ok(md)
}
