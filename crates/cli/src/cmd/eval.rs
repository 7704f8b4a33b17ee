//! `gtpcl eval`: rectangle metric (and trials on synthetic scenes) of a checkpoint's
//! predictions or of a predictions file.

use super::{open_dataset, write_json};
use crate::args::EvalArgs;
use crate::progress::bar;
use anyhow::{bail, Context, Result};
use gtpcl_data::evaluate::{evaluate, load_predictions, EvalReport, ImageEval};
use gtpcl_data::pipeline::{make_example, PipelineConfig};
use gtpcl_data::split::Split;
use gtpcl_data::Dataset;
use gtpcl_grasp::{Grasp, MetricConfig};
use gtpcl_learn::config::EvalConfig;
use gtpcl_learn::infer::{validate, Predictor, ValReport};
use gtpcl_picture::sheets::{case_grid, Case};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

fn split_ids(ds: &Dataset, path: &Path) -> Result<Vec<String>> {
    Ok(Split::load_for(path, ds).with_context(|| format!("cannot read the split {}", path.display()))?.test)
}

pub fn run(a: EvalArgs) -> Result<()> {
    let outputs = [&a.json, &a.save_predictions, &a.jacquard_submission, &a.cases];
    super::fresh_outputs(outputs.into_iter().flatten().map(|p| p.as_path()), a.overwrite.force)?;
    let ds = open_dataset(&a.dataset)?;
    let ids: Vec<String> = match (&a.split, a.run_split, &a.checkpoint) {
        (Some(p), _, _) => split_ids(&ds, p)?,
        (None, true, Some(c)) => {
            let p = c.parent().unwrap_or(Path::new(".")).join(gtpcl_learn::run::files::SPLIT);
            split_ids(&ds, &p)?
        }
        (None, true, None) => bail!("--run-split needs --checkpoint"),
        (None, false, _) => ds.split_items().into_iter().map(|(id, _)| id).collect(),
    };
    let metric = MetricConfig { iou_mode: a.iou, top_k: a.top_k, ..MetricConfig::default() };
    metric.validate().map_err(|e| anyhow::anyhow!("--{}: {}", e.field.replace('_', "-"), e.msg))?;
    let ds = Arc::new(ds);
    if let Some(mm) = a.max_opening_mm {
        gtpcl_grasp::geometry::check_max_opening_mm(mm)
            .map_err(|e| anyhow::anyhow!("--max-opening-mm: {}", e.msg))?;
        println!("openings        at most {mm} mm (--max-opening-mm), then scored");
    }
    // From a checkpoint, the validation path predicts and scores each image as it loads
    // it (once); a predictions file is scored by loading the labels. One scorer either way.
    let (preds, r): (HashMap<String, Vec<Grasp>>, EvalReport) = match (&a.checkpoint, &a.predictions) {
        (Some(c), _) => {
            let models = std::iter::once(c)
                .chain(&a.ensemble)
                .map(|m| Model::load(m, &a))
                .collect::<Result<Vec<_>>>()?;
            let card = models[0].card();
            for (m, path) in models.iter().zip(std::iter::once(c).chain(&a.ensemble)).skip(1) {
                let k = m.card();
                let key =
                    |c: &gtpcl_infer::ModelCard<_>| (c.modality, c.input_size, c.framing, c.level_depth);
                if key(&k) != key(&card) {
                    let lv = |on: bool| if on { ", levelled" } else { "" };
                    bail!(
                        "--ensemble {}: its card takes {} at {}² ({:?}{}); --checkpoint's takes {} at {}² ({:?}{})",
                        path.display(),
                        k.modality.name(),
                        k.input_size,
                        k.framing,
                        lv(k.level_depth),
                        card.modality.name(),
                        card.input_size,
                        card.framing,
                        lv(card.level_depth)
                    );
                }
            }
            let device = models[0].device();
            if !a.ensemble.is_empty() {
                println!("ensemble        the mean of {} models' maps", models.len());
            }
            let pcfg = PipelineConfig {
                size: card.input_size,
                modality: card.modality,
                augment: None,
                label_ratio: 1.0,
                seed: 0,
                frame: Some(a.frame.resolve(&card, true)?),
                level_depth: false,
            };
            if let Some(f) = &pcfg.frame {
                println!(
                    "framing         {} (the model's card; --framing, --crop-centre to change)",
                    f.describe(pcfg.size)
                );
            }
            let positions = gtpcl_learn::train::positions(&ds, &ids)?;
            let postprocess = gtpcl_grasp::postprocess::PostprocessConfig {
                opening_scale: a.opening_scale,
                threshold: a.threshold,
                ..Default::default()
            };
            postprocess
                .validate()
                .map_err(|e| anyhow::anyhow!("--{}: {}", e.field.replace('_', "-"), e.msg))?;
            let eval =
                EvalConfig { metric, postprocess, max_opening_mm: a.max_opening_mm, ..Default::default() };
            let pb = bar(ids.len(), "predicting", "images");
            let forward = |x: &tch::Tensor| {
                let outs: Vec<_> = models.iter().map(|m| m.forward(x, a.frame.tta)).collect();
                mean_output(outs)
            };
            let v = validate(&forward, &ds, &positions, &pcfg, &eval, None, true, device, 2, &mut |n| {
                pb.set_position(n as u64)
            })?;
            pb.finish();
            if let Some(dir) = &a.jacquard_submission {
                write_submission(dir, &v)?;
            }
            if let Some(png) = &a.cases {
                write_cases(png, &ds, &positions, &pcfg, &v)?;
            }
            (v.predictions.into_iter().map(|i| (i.id, i.grasps)).collect(), v.report)
        }
        (None, Some(p)) => {
            let preds = load_predictions(p).context("cannot read the predictions")?;
            let pb = bar(ids.len(), "scoring", "images");
            let r = evaluate(&ds, &ids, &preds, &metric, a.max_opening_mm, |i, _| pb.set_position(i as u64))?;
            pb.finish();
            (preds, r)
        }
        (None, None) => bail!("give --checkpoint or --predictions"),
    };
    if let Some(p) = &a.save_predictions {
        write_json(p, &preds)?;
    }
    print_report(&r, &metric);
    if let Some(p) = &a.json {
        write_json(p, &r)?;
    }
    Ok(())
}

fn print_report(r: &EvalReport, metric: &MetricConfig) {
    println!("images          {}", r.summary.images);
    println!("top-1 accuracy  {:.1}% ({} correct)", 100.0 * r.top1_accuracy, r.summary.correct_top1);
    for k in 2..=metric.top_k {
        println!("top-{k} accuracy  {:.1}%", 100.0 * r.summary.topk(k));
    }
    if let Some(t) = r.trial_success_rate {
        println!("trial success   {:.1}% of {} simulated trials (top-1 grasp)", 100.0 * t, r.trials);
    }
    for (name, s) in &r.subsets {
        println!("  {name:<13} {:.1}% top-1 of {} images", 100.0 * s.top1_accuracy, s.images);
    }
    if r.missing_predictions > 0 {
        println!("no prediction   {} images (counted as wrong)", r.missing_predictions);
    }
}

/// One `<id>_grasps.txt` per image with its top-1 grasp in Jacquard's line format.
fn write_submission(dir: &Path, v: &ValReport) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for i in &v.predictions {
        let text = match i.grasps.first() {
            Some(g) => format!("{}\n", gtpcl_data::formats::jacquard::format_grasp(g)),
            None => String::new(),
        };
        let path = dir.join(format!("{}_grasps.txt", i.id));
        gtpcl_data::io::write_atomic(&path, text.as_bytes())?;
    }
    println!("wrote {} submission files to {}", v.predictions.len(), dir.display());
    Ok(())
}

/// Which images `--cases` pictures, and what its rows are.
///
/// Synthetic scenes with trials: where the rectangle metric and the trial disagree — the
/// top row right by the metric and failed by the trial, the bottom row the reverse (#46
/// item 5), the most confident of each first. Otherwise the four worst and the four best
/// images by top-1 IoU.
fn pick_cases(scored: &[ImageEval]) -> (Vec<Vec<usize>>, &'static str) {
    let mut order: Vec<usize> = (0..scored.len()).collect();
    order.sort_by(|&a, &b| {
        let (x, y) = (&scored[a].result, &scored[b].result);
        (x.top1(), x.top1_best_iou).partial_cmp(&(y.top1(), y.top1_best_iou)).expect("finite IoU")
    });
    let disagree = |metric: bool| -> Vec<usize> {
        let e = |k: &usize| &scored[*k];
        let mut v: Vec<usize> = order
            .iter()
            .rev()
            .filter(|k| {
                e(k).result.top1() == metric && e(k).trial.as_ref().is_some_and(|t| t.success() != metric)
            })
            .copied()
            .collect();
        v.truncate(4);
        v
    };
    let rows: Vec<Vec<usize>> =
        [disagree(true), disagree(false)].into_iter().filter(|r| !r.is_empty()).collect();
    if !rows.is_empty() {
        return (rows, "top row: right by the rectangle metric, failed by the trial; then the reverse");
    }
    let n = order.len().min(4);
    let worst = order[..n].to_vec();
    let best: Vec<usize> = order[order.len() - n..].iter().filter(|i| !worst.contains(i)).copied().collect();
    (vec![worst, best], "top row: worst, bottom row: best")
}

/// A PNG grid of the cases [`pick_cases`] chooses, each captioned with its id, IoU and,
/// on synthetic scenes, the trial's verdict.
fn write_cases(
    png: &Path,
    ds: &Dataset,
    positions: &[usize],
    pcfg: &PipelineConfig,
    v: &ValReport,
) -> Result<()> {
    let scored = &v.report.images;
    let (pick, rows) = pick_cases(scored);
    let mut grids = Vec::new();
    for row in &pick {
        let mut cases = Vec::new();
        for &k in row {
            // Only the (at most 8) pictured images are read again, for their pixels.
            let (img, result) = (&v.predictions[k], &scored[k].result);
            let view = make_example(ds, positions[k], pcfg, 0, false)?.view;
            cases.push(Case {
                caption: format!(
                    "{}\nIoU {:.2}{}",
                    img.id.chars().take(24).collect::<String>(),
                    result.top1_best_iou,
                    scored[k].trial.as_ref().map(|t| format!(", trial: {}", t.word())).unwrap_or_default()
                ),
                view,
                grasps: img.view_grasps.clone(),
                correct: result.top1(),
            });
        }
        grids.push(case_grid(&cases, 4));
    }
    gtpcl_data::io::save_rgb_png(png, &gtpcl_picture::draw::vstack(&grids, 4))?;
    println!("wrote {} ({rows})", png.display());
    Ok(())
}

/// A model `eval` scores: a checkpoint on libtorch (batched tensors) or an ONNX graph on
/// ONNX Runtime (image by image through its engine).
enum Model {
    Torch(Box<Predictor>),
    Onnx(std::cell::RefCell<Box<dyn gtpcl_infer::Engine>>, std::path::PathBuf),
}

impl Model {
    fn load(path: &Path, a: &EvalArgs) -> Result<Model> {
        if super::is_onnx(path) {
            let e = super::load_detector(path, &a.compute, None)?.engine;
            return Ok(Model::Onnx(std::cell::RefCell::new(e), path.to_path_buf()));
        }
        let mut p = Predictor::load(path, a.compute.device.resolve()?)
            .with_context(|| format!("cannot load the checkpoint {}", path.display()))?;
        (p.precision, p.tta) = (a.compute.precision, a.frame.tta);
        super::warn_if_bf16_emulated(a.compute.precision, a.compute.device);
        Ok(Model::Torch(Box::new(p)))
    }

    fn card(&self) -> gtpcl_infer::ModelCard {
        match self {
            Model::Torch(p) => p.untyped_card.clone(),
            Model::Onnx(e, _) => e.borrow().card().clone(),
        }
    }

    fn device(&self) -> tch::Device {
        match self {
            Model::Torch(p) => p.device,
            Model::Onnx(..) => tch::Device::Cpu,
        }
    }

    /// The maps of a `(B, C, S, S)` batch, averaged over `tta`'s transforms.
    fn forward(&self, x: &tch::Tensor, tta: gtpcl_learn::tta::Tta) -> gtpcl_nets::GraspOutput {
        match self {
            Model::Torch(p) => p.forward(x),
            Model::Onnx(e, path) => gtpcl_learn::tta::forward_tta(
                &|x: &tch::Tensor| {
                    gtpcl_learn::infer::engine_forward(&mut **e.borrow_mut(), x)
                        .unwrap_or_else(|err| panic!("{}: {err}", path.display()))
                },
                x,
                tta,
            ),
        }
    }
}

/// The mean of models' maps (an ensemble; one model's maps as they are).
fn mean_output(mut outs: Vec<gtpcl_nets::GraspOutput>) -> gtpcl_nets::GraspOutput {
    if outs.len() == 1 {
        return outs.remove(0);
    }
    let n = outs.len() as f64;
    let first = outs.remove(0);
    let d = first.quality.device(); // an ONNX graph's maps come on the CPU
    let sum = outs.into_iter().fold(first, |s, o| gtpcl_nets::GraspOutput {
        quality: s.quality + o.quality.to_device(d),
        cos: s.cos + o.cos.to_device(d),
        sin: s.sin + o.sin.to_device(d),
        width: s.width + o.width.to_device(d),
    });
    gtpcl_nets::GraspOutput {
        quality: sum.quality / n,
        cos: sum.cos / n,
        sin: sum.sin / n,
        width: sum.width / n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gtpcl_grasp::metric::ImageResult;
    use gtpcl_grasp::trial::Verdict;

    fn image(iou: f64, right: bool, trial: Option<Verdict>) -> ImageEval {
        let result = ImageResult {
            first_match_rank: right.then_some(0),
            top1_best_iou: iou,
            predictions: 1,
            ground_truth: 3,
        };
        ImageEval { id: format!("{iou}"), result, trial }
    }

    #[test]
    fn cases_with_trials_picture_the_disagreements() {
        let held = Some(Verdict::Success { object: 0 });
        let finger = Some(Verdict::FingerCollision { finger: 1 });
        let scored = vec![
            image(0.9, true, held),
            image(0.5, true, finger),
            image(0.7, true, finger),
            image(0.1, false, held),
            image(0.0, false, finger),
        ];
        let (rows, words) = pick_cases(&scored);
        // Right by the metric and failed, most confident first; then wrong and held.
        assert_eq!(rows, vec![vec![2, 1], vec![3]]);
        assert!(words.contains("trial"));
        // Without trials: the worst and the best by IoU.
        let plain: Vec<ImageEval> = scored.into_iter().map(|e| ImageEval { trial: None, ..e }).collect();
        let (rows, words) = pick_cases(&plain);
        assert_eq!(rows, vec![vec![4, 3, 1, 2], vec![0]]);
        assert!(words.contains("worst"));
    }
}
