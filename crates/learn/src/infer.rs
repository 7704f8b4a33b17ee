//! From a checkpoint to grasps: rebuild the network from the model card, load the
//! weights strictly, and turn views or whole images into maps and grasps. `eval`,
//! `predict` and the service all go through here, and training's validation uses
//! [`validate`] with its live network.
//!
//! Grasps are detected in view coordinates (the 224² frame the network sees), mapped
//! back to source pixels and scored there by `gtpcl_data::evaluate::score_image`, the
//! one scorer, against the rectangles as labelled (the reference code scores in the
//! view; with exact IoU the two agree, since IoU and angle are unchanged by the view's
//! uniform scale and translation, and scoring in source pixels makes `eval
//! --checkpoint` and `eval --predictions` of the same grasps agree in every IoU mode).

use crate::checkpoint::{self, ModelCard};
use crate::config::EvalConfig;
use crate::error::{LearnError, Result};
use crate::loader::{BatchData, Loader};
use crate::tta::{forward_tta, Tta};
use gtpcl_data::evaluate::{self, EvalReport, ImageEval, Truth};
use gtpcl_data::pipeline::PipelineConfig;
use gtpcl_data::transform::View;
use gtpcl_data::Dataset;
use gtpcl_grasp::metric::MetricSummary;
use gtpcl_grasp::postprocess::{decode_maps, grasps_from_decoded, GraspMaps, PostprocessConfig};
use gtpcl_grasp::Grasp;
use gtpcl_infer::Engine;
pub use gtpcl_infer::{map_grasp, Prediction};
use gtpcl_nets::precision::{with_precision, Precision};
use gtpcl_nets::{GraspOutput, Network};
use serde::Serialize;
use std::path::Path;
use std::sync::Arc;
use tch::{nn, Device, Kind, Tensor};

/// Copies a network's four output maps to the CPU, one [`GraspMaps`] per image.
pub fn output_maps(out: &GraspOutput) -> Vec<GraspMaps> {
    let (b, _, h, w) = out.quality.size4().expect("(B, 1, H, W)");
    let to_vec = |t: &Tensor| -> Vec<f32> {
        let t = t.to_device(Device::Cpu).to_kind(Kind::Float).contiguous().view([-1]);
        Vec::<f32>::try_from(&t).expect("float tensor")
    };
    let [q, c, s, wd] = out.maps().map(to_vec);
    let n = (h * w) as usize;
    (0..b as usize)
        .map(|i| {
            let r = i * n..(i + 1) * n;
            GraspMaps::new(
                w as usize,
                h as usize,
                q[r.clone()].to_vec(),
                c[r.clone()].to_vec(),
                s[r.clone()].to_vec(),
                wd[r].to_vec(),
            )
            .expect("maps of one size")
        })
        .collect()
}

/// Runs any [`Engine`] on a `(B, C, S, S)` tensor: the maps as [`GraspOutput`] tensors on the
/// CPU (how `eval` scores an ONNX graph through the batched validation path).
pub fn engine_forward(engine: &mut dyn Engine, x: &Tensor) -> gtpcl_infer::Result<GraspOutput> {
    let (b, _, h, w) = x.size4().expect("(B, C, S, S)");
    let v = Vec::<f32>::try_from(&x.to_device(Device::Cpu).to_kind(Kind::Float).contiguous().view([-1]))
        .expect("float tensor");
    let maps = engine.forward(&v, b as usize)?;
    let stack = |f: fn(&GraspMaps) -> &Vec<f32>| {
        let all: Vec<f32> = maps.iter().flat_map(|m| f(m).iter().copied()).collect();
        Tensor::from_slice(&all).view([b, 1, h, w])
    };
    Ok(GraspOutput {
        quality: stack(|m| &m.quality),
        cos: stack(|m| &m.cos),
        sin: stack(|m| &m.sin),
        width: stack(|m| &m.opening),
    })
}

/// A batch's inputs as a `(B, C, S, S)` tensor on `device`.
pub fn input_tensor(b: &BatchData, channels: usize, size: usize, device: Device) -> Tensor {
    Tensor::from_slice(&b.input)
        .view([b.len as i64, channels as i64, size as i64, size as i64])
        .to_device(device)
}

/// One predicted image.
#[derive(Debug, Clone, Serialize)]
pub struct ImagePrediction {
    /// Image id.
    pub id: String,
    /// Predicted grasps, best first, in source pixels (what is scored).
    pub grasps: Vec<Grasp>,
    /// The same grasps in view pixels (for pictures of the view).
    pub view_grasps: Vec<Grasp>,
    /// Whether the strongest quality peak, taken whatever its value (no threshold), is
    /// correct: a diagnostic of maps that rank well but are too weak.
    pub strongest_correct: bool,
}

/// Validation or evaluation over images: the scorer's report and the predictions.
#[derive(Debug, Clone, Serialize)]
pub struct ValReport {
    /// The metric over the images ([`gtpcl_data::evaluate::score_image`] on each).
    pub report: EvalReport,
    /// Mean training loss over the images against all their rectangles, when asked.
    pub loss: Option<f64>,
    /// Per image, in the order given (the same order as `report.images`).
    pub predictions: Vec<ImagePrediction>,
}

impl ValReport {
    /// Accuracy at top-1 … top-k.
    pub fn summary(&self) -> &MetricSummary {
        &self.report.summary
    }

    /// Share of images whose strongest peak (no quality threshold) is correct.
    pub fn strongest_peak_top1(&self) -> f64 {
        let n = self.predictions.len().max(1) as f64;
        self.predictions.iter().filter(|i| i.strongest_correct).count() as f64 / n
    }
}

/// Runs `forward` over dataset positions `indices` (un-augmented views, every
/// rectangle), detects grasps, maps them to source pixels and scores them there with
/// the one scorer (with `trials`, synthetic scenes also get the simulated trial of their
/// top-1 grasp); with `loss` (the training loss's settings) also the mean loss
/// against the full targets, the tie-breaker of model selection. Each image is loaded
/// once. `on_batch(images_done)` reports progress.
#[allow(clippy::too_many_arguments)]
pub fn validate(
    forward: &dyn Fn(&Tensor) -> GraspOutput,
    ds: &Arc<Dataset>,
    indices: &[usize],
    pipeline: &PipelineConfig,
    eval: &EvalConfig,
    loss: Option<gtpcl_nets::loss::LossConfig>,
    trials: bool,
    device: Device,
    workers: usize,
    on_batch: &mut dyn FnMut(usize),
) -> Result<ValReport> {
    let batches: Vec<Vec<usize>> = indices.chunks(eval.batch_size).map(|c| c.to_vec()).collect();
    let pcfg = PipelineConfig { augment: None, label_ratio: 1.0, ..*pipeline };
    let loader = Loader::spawn(ds.clone(), batches.clone(), pcfg, 0, false, workers, 2);
    let channels = pcfg.modality.channels();
    let (mut scored, mut predictions) =
        (Vec::with_capacity(indices.len()), Vec::with_capacity(indices.len()));
    let mut loss_sum = 0.0;
    for (b, items) in loader.zip(&batches) {
        let b = b?;
        let out = tch::no_grad(|| forward(&input_tensor(&b, channels, pcfg.size, device)));
        if let Some(lc) = &loss {
            let s = pcfg.size as i64;
            let shape = [b.len as i64, 1, s, s];
            let targets = b.targets.each_ref().map(|t| Tensor::from_slice(t).view(shape).to_device(device));
            let l = gtpcl_nets::loss::grasp_loss(&out, &targets, lc);
            loss_sum += l.double_value(&[]) * b.len as f64;
        }
        for (((maps, view), id), &i) in output_maps(&out).iter().zip(&b.views).zip(&b.ids).zip(items) {
            let scene = ds.samples[i].scene.as_deref();
            let (eval_image, p) = score_view(id, maps, view, scene, trials, eval)?;
            scored.push(eval_image);
            predictions.push(p);
        }
        on_batch(predictions.len());
    }
    let loss = loss.map(|_| loss_sum / predictions.len().max(1) as f64);
    let report = evaluate::report(scored, &eval.metric, ds.format);
    Ok(ValReport { report, loss, predictions })
}

fn score_view(
    id: &str,
    maps: &GraspMaps,
    view: &View,
    scene: Option<&Path>,
    trials: bool,
    eval: &EvalConfig,
) -> Result<(ImageEval, ImagePrediction)> {
    let inv = view.affine.inverse();
    let to_source = |gs: &[Grasp]| -> Vec<Grasp> { gs.iter().map(|g| map_grasp(g, &inv)).collect() };
    // Smoothed once; the thresholded peaks and the diagnostic's strongest peak both
    // come from the same decoded maps.
    let decoded = decode_maps(maps, &eval.postprocess);
    let mut view_grasps = grasps_from_decoded(&decoded, &eval.postprocess, eval.metric.top_k.max(1));
    let mut grasps = to_source(&view_grasps);
    if let Some(mm) = eval.max_opening_mm {
        let capped = evaluate::cap_openings(&Truth { id, rects: &view.source_rects, scene }, &grasps, mm)?;
        // The view's grasps narrowed by the same factors, so pictures show what is scored.
        for ((v, g), c) in view_grasps.iter_mut().zip(&grasps).zip(&capped) {
            if c.opening < g.opening {
                v.opening *= c.opening / g.opening;
            }
        }
        grasps = capped;
    }
    let truth = Truth { id, rects: &view.source_rects, scene: scene.filter(|_| trials) };
    let scored = evaluate::score_image(&truth, &grasps, &eval.metric)?;
    // Diagnostic: the strongest peak taken whatever its quality (no 0.2 floor), which
    // tells a map that ranks the right place but is still too weak from a wrong one.
    let any = PostprocessConfig { threshold: f32::NEG_INFINITY, ..eval.postprocess };
    let strongest = to_source(&grasps_from_decoded(&decoded, &any, 1));
    let strongest_correct =
        evaluate::score_image(&Truth { scene: None, ..truth }, &strongest, &eval.metric)?.result.top1();
    let p = ImagePrediction { id: id.to_string(), grasps, view_grasps, strongest_correct };
    Ok((scored, p))
}

/// A network rebuilt from a checkpoint, ready for inference.
#[derive(Debug)]
pub struct Predictor {
    /// Holds the weights.
    pub vs: nn::VarStore,
    /// The network.
    pub net: Network,
    /// Its model card.
    pub card: ModelCard,
    /// Where it runs.
    pub device: Device,
    /// fp32 or bf16 autocast (`--precision`).
    pub precision: Precision,
    /// Test-time augmentation of [`Predictor::forward`] (`eval --tta`; as an [`Engine`] it
    /// runs one plain pass, and the [`gtpcl_infer::Detector`] around it averages).
    pub tta: Tta,
    /// [`Predictor::card`] with its network as JSON, what an [`Engine`] gives.
    pub untyped_card: gtpcl_infer::ModelCard,
}

impl Predictor {
    /// Loads `path`: the network named by its model card, then its weights (every
    /// variable must be present with its shape; optimizer state is ignored).
    pub fn load(path: &Path, device: Device) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| LearnError::io(path, e))?;
        Predictor::from_bytes(path, &bytes, device)
    }

    /// [`Predictor::load`] of a checkpoint's bytes, already read from `path`.
    pub fn from_bytes(path: &Path, bytes: &[u8], device: Device) -> Result<Self> {
        let raw = checkpoint::parse(path, bytes)?;
        let card = raw.card(path)?;
        let mut vs = nn::VarStore::new(device);
        let net = Network::new(&vs.root(), &card.network)?;
        let weights: std::collections::HashMap<String, Tensor> = checkpoint::load_tensors_from(raw)
            .into_iter()
            .filter(|(k, _)| !k.starts_with("optimizer."))
            .collect();
        gtpcl_nets::weights::load_map(&mut vs, weights, path)?;
        let untyped_card = card.untyped();
        Ok(Predictor { vs, net, card, device, precision: Precision::Fp32, tta: Tta::Off, untyped_card })
    }

    /// Runs the network in evaluation mode on `(B, C, S, S)` inputs (averaged over the
    /// transforms of [`Predictor::tta`]).
    pub fn forward(&self, x: &Tensor) -> GraspOutput {
        tch::no_grad(|| forward_tta(&|x: &Tensor| self.forward_once(x), &x.to_device(self.device), self.tta))
    }

    /// One plain pass in evaluation mode at [`Predictor::precision`], fp32 maps out.
    fn forward_once(&self, x: &Tensor) -> GraspOutput {
        tch::no_grad(|| with_precision(self.precision, self.device, || self.net.forward_t(x, false)).float())
    }

    /// A [`gtpcl_infer::Detector`] over this network (its card's framing, no TTA).
    pub fn into_detector(self) -> gtpcl_infer::Detector {
        gtpcl_infer::Detector::new(Box::new(self))
    }
}

impl Engine for Predictor {
    fn name(&self) -> &'static str {
        "libtorch"
    }

    fn card(&self) -> &gtpcl_infer::ModelCard {
        &self.untyped_card
    }

    fn forward(&mut self, input: &[f32], batch: usize) -> gtpcl_infer::Result<Vec<GraspMaps>> {
        let (c, s) = gtpcl_infer::engine::input_shape("libtorch", &self.untyped_card, input, batch)?;
        let x = Tensor::from_slice(input).view([batch as i64, c as i64, s as i64, s as i64]);
        Ok(output_maps(&self.forward_once(&x.to_device(self.device))))
    }
}
