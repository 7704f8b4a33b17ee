//! Scoring predicted grasps on a dataset: the rectangle metric on every image and, on
//! synthetic scenes (those with a `_scene.json`), the simulated grasp trial of the
//! top-1 grasp. `gtpcl eval` reports both.

use crate::error::{DataError, Result};
use crate::formats::{Dataset, Labels, LoadOptions};
use crate::synth::{height_map, load_scene, trial_scene};
use gtpcl_grasp::metric::{evaluate_image, ImageResult, MetricConfig, MetricSummary};
use gtpcl_grasp::trial::Verdict;
use gtpcl_grasp::Grasp;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};

/// The result for one image.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImageEval {
    /// Image id.
    pub id: String,
    /// What the rectangle metric found.
    #[serde(flatten)]
    pub result: ImageResult,
    /// The trial of the top-1 grasp (synthetic scenes only).
    pub trial: Option<Verdict>,
}

/// The result over a set of images.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// The metric's settings.
    pub metric: MetricConfig,
    /// Accuracy at top-1 … top-k.
    pub summary: MetricSummary,
    /// Top-1 accuracy.
    pub top1_accuracy: f64,
    /// Trials run (images with a scene description and a prediction).
    pub trials: usize,
    /// Share of those trials that succeeded.
    pub trial_success_rate: Option<f64>,
    /// Images without any prediction (counted as wrong).
    pub missing_predictions: usize,
    /// Top-1 per subset where the dataset has them (REGRAD: each release folder among the
    /// scored images, e.g. `seen_valid` and `unseen_valid`, reported apart as the paper does).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub subsets: BTreeMap<String, SubsetSummary>,
    /// Every image.
    pub images: Vec<ImageEval>,
}

/// One subset's share of the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubsetSummary {
    /// Images scored.
    pub images: usize,
    /// Of those, correct at top-1.
    pub correct_top1: usize,
    /// Top-1 accuracy.
    pub top1_accuracy: f64,
}

/// Scores `predictions` (image id → grasps in source pixels, best first) on the images
/// `ids` of `ds`. Unknown ids are an error; images without predictions count as wrong.
pub fn evaluate(
    ds: &Dataset,
    ids: &[String],
    predictions: &HashMap<String, Vec<Grasp>>,
    metric: &MetricConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<EvalReport> {
    let opts = LoadOptions { rgb: true, depth: false, mask: false, labels: Labels::Required };
    let mut images = Vec::with_capacity(ids.len());
    let mut missing = 0;
    let (mut trials, mut successes) = (0usize, 0usize);
    for (k, id) in ids.iter().enumerate() {
        let i = ds.index_of(id).ok_or_else(|| {
            DataError::invalid(format!("image `{id}`"), format!("not in {}", ds.root.display()))
        })?;
        let r = &ds.samples[i];
        let sample = ds.load(i, &LoadOptions { rgb: r.rgb.is_some(), ..opts })?;
        let preds = predictions.get(id).map(Vec::as_slice).unwrap_or(&[]);
        if preds.is_empty() {
            missing += 1;
        }
        let res = evaluate_image(preds, &sample.rects, metric);
        let trial = match (&r.scene, preds.first()) {
            (Some(p), Some(g)) => {
                let scene = load_scene(p)?;
                let (heights, _) = height_map(&scene);
                let v = trial_scene(&scene, &heights).trial(g, &scene.gripper);
                trials += 1;
                successes += v.success() as usize;
                Some(v)
            }
            (Some(_), None) => {
                trials += 1;
                Some(Verdict::NoObject)
            }
            _ => None,
        };
        images.push(ImageEval { id: id.clone(), result: res, trial });
        progress(k + 1, ids.len());
    }
    let results: Vec<ImageResult> = images.iter().map(|e| e.result.clone()).collect();
    let summary = MetricSummary::from_results(&results, metric.top_k);
    let mut subsets: BTreeMap<String, SubsetSummary> = BTreeMap::new();
    if ds.format == crate::Format::Regrad {
        for e in &images {
            if let Some(part) = crate::formats::regrad::release_split(&e.id) {
                let s = subsets.entry(part.to_string()).or_insert(SubsetSummary {
                    images: 0,
                    correct_top1: 0,
                    top1_accuracy: 0.0,
                });
                s.images += 1;
                s.correct_top1 += e.result.top1() as usize;
            }
        }
        for s in subsets.values_mut() {
            s.top1_accuracy = s.correct_top1 as f64 / s.images as f64;
        }
    }
    Ok(EvalReport {
        metric: *metric,
        top1_accuracy: summary.top1(),
        summary,
        trials,
        trial_success_rate: (trials > 0).then(|| successes as f64 / trials as f64),
        missing_predictions: missing,
        subsets,
        images,
    })
}

/// Reads a predictions file: a JSON object mapping image id → list of grasps
/// `{x, y, angle, opening, jaw, quality}` (angle in radians, SPEC §1), best first.
pub fn load_predictions(path: &std::path::Path) -> Result<HashMap<String, Vec<Grasp>>> {
    let text = crate::io::read_text(path)?;
    let map: HashMap<String, Vec<Grasp>> =
        serde_json::from_str(&text).map_err(|e| DataError::parse(path, e.line(), e.to_string()))?;
    for (id, gs) in &map {
        for (k, g) in gs.iter().enumerate() {
            let v = [g.x, g.y, g.angle, g.opening, g.jaw, g.quality];
            if v.iter().any(|x| !x.is_finite()) || g.opening <= 0.0 || g.jaw <= 0.0 {
                return Err(DataError::Invalid {
                    field: format!("{}: `{id}` grasp {}", path.display(), k + 1),
                    msg: "needs finite values and a positive opening and jaw".into(),
                });
            }
        }
    }
    Ok(map)
}
