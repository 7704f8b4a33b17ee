//! Scoring predicted grasps on a dataset: the rectangle metric on every image and, on
//! synthetic scenes (those with a `_scene.json`), the simulated grasp trial of the
//! top-1 grasp. [`score_image`] is the one scorer: training validation, the held-out
//! test of a run and `gtpcl eval` (from a checkpoint or a predictions file) all go
//! through it, in source pixels.

use crate::error::{DataError, Result};
use crate::formats::{Dataset, Labels, LoadOptions};
use crate::synth::{height_map, load_scene, trial_scene};
use crate::Format;
use gtpcl_grasp::geometry::check_max_opening_mm;
use gtpcl_grasp::metric::{evaluate_image, ImageResult, MetricConfig, MetricSummary};
use gtpcl_grasp::trial::Verdict;
use gtpcl_grasp::{Grasp, GraspRect};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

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

/// One image as the scorer needs it: every ground-truth rectangle in source pixels and,
/// for a synthetic scene, its `_scene.json` (for the trial).
#[derive(Debug, Clone, Copy)]
pub struct Truth<'a> {
    /// Image id.
    pub id: &'a str,
    /// Every labelled rectangle, source pixels.
    pub rects: &'a [GraspRect],
    /// The scene description, when the image is a synthetic scene and trials are wanted.
    pub scene: Option<&'a Path>,
}

/// Scores one image's predictions (source pixels, best first): the rectangle metric and,
/// when the image has a scene, the simulated trial of the top-1 grasp. Every accuracy
/// gtpcl reports, in training validation as in `gtpcl eval`, is computed here.
pub fn score_image(truth: &Truth, preds: &[Grasp], metric: &MetricConfig) -> Result<ImageEval> {
    let result = evaluate_image(preds, truth.rects, metric);
    let trial = match (truth.scene, preds.first()) {
        (Some(p), Some(g)) => {
            let scene = load_scene(p)?;
            let (heights, _) = height_map(&scene);
            Some(trial_scene(&scene, &heights).trial(g, &scene.gripper))
        }
        (Some(_), None) => Some(Verdict::NoObject),
        _ => None,
    };
    Ok(ImageEval { id: truth.id.to_string(), result, trial })
}

/// `preds` with every opening wider than `max_mm` narrowed to it, at the scale of the
/// image's synthetic scene (a gripper asked for more than its range opens to it). Only a
/// synthetic scene says how many millimetres a pixel is: any other image is an error
/// naming it and the setting.
pub fn cap_openings(truth: &Truth, preds: &[Grasp], max_mm: f64) -> Result<Vec<Grasp>> {
    let scene = truth.scene.ok_or_else(|| {
        DataError::invalid(
            "max_opening_mm",
            format!(
                "needs the image's scale in millimetres, which only a synthetic scene (its `_scene.json`) gives; image `{}` has none",
                truth.id
            ),
        )
    })?;
    check_max_opening_mm(max_mm).map_err(|e| DataError::invalid(e.field, e.msg))?;
    let mmpp = load_scene(scene)?.mm_per_px;
    // The widest opening in pixels that the trial, measuring `px · mmpp`, still finds within
    // `max_mm`: the quotient can round up by an ulp (85 mm on 250 px of 300 mm does).
    let mut max_px = max_mm / mmpp;
    while max_px * mmpp > max_mm {
        max_px = max_px.next_down();
    }
    Ok(preds.iter().map(|g| g.with_opening_at_most(max_px)).collect())
}

/// The report over scored images, with the per-release-folder subsets of a REGRAD dataset.
pub fn report(images: Vec<ImageEval>, metric: &MetricConfig, format: Format) -> EvalReport {
    let missing = images.iter().filter(|e| e.result.predictions == 0).count();
    let results: Vec<ImageResult> = images.iter().map(|e| e.result.clone()).collect();
    let summary = MetricSummary::from_results(&results, metric.top_k);
    let trials = images.iter().filter(|e| e.trial.is_some()).count();
    let successes = images.iter().filter(|e| e.trial.as_ref().is_some_and(Verdict::success)).count();
    let mut subsets: BTreeMap<String, SubsetSummary> = BTreeMap::new();
    if format == Format::Regrad {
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
    EvalReport {
        metric: *metric,
        top1_accuracy: summary.top1(),
        summary,
        trials,
        trial_success_rate: (trials > 0).then(|| successes as f64 / trials as f64),
        missing_predictions: missing,
        subsets,
        images,
    }
}

/// Scores `predictions` (image id → grasps in source pixels, best first) on the images
/// `ids` of `ds`, loading each image's labels. Unknown ids are an error; images without
/// predictions count as wrong. With `max_opening_mm`, each grasp is first
/// [`cap_openings`]'d.
pub fn evaluate(
    ds: &Dataset,
    ids: &[String],
    predictions: &HashMap<String, Vec<Grasp>>,
    metric: &MetricConfig,
    max_opening_mm: Option<f64>,
    mut progress: impl FnMut(usize, usize),
) -> Result<EvalReport> {
    let opts = LoadOptions { rgb: true, depth: false, mask: false, labels: Labels::Required };
    let mut images = Vec::with_capacity(ids.len());
    for (k, id) in ids.iter().enumerate() {
        let i = ds.index_of(id).ok_or_else(|| {
            DataError::invalid(format!("image `{id}`"), format!("not in {}", ds.root.display()))
        })?;
        let r = &ds.samples[i];
        let sample = ds.load(i, &LoadOptions { rgb: r.rgb.is_some(), ..opts })?;
        let preds = predictions.get(id).map(Vec::as_slice).unwrap_or(&[]);
        let truth = Truth { id, rects: &sample.rects, scene: r.scene.as_deref() };
        let capped = max_opening_mm.map(|mm| cap_openings(&truth, preds, mm)).transpose()?;
        images.push(score_image(&truth, capped.as_deref().unwrap_or(preds), metric)?);
        progress(k + 1, ids.len());
    }
    Ok(report(images, metric, ds.format))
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
                return Err(DataError::in_file(
                    path,
                    format!("{id}[{k}]"),
                    "needs finite values and a positive opening and jaw",
                ));
            }
        }
    }
    Ok(map)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{write_scene, SynthConfig};

    #[test]
    fn openings_are_capped_at_the_scenes_scale_and_other_images_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = SynthConfig { size: 64, max_labels: 20, ..Default::default() };
        write_scene(dir.path(), &cfg, 0).unwrap();
        let ds = Dataset::open(dir.path(), crate::ScanOptions::default()).unwrap();
        let scene = ds.samples[0].scene.clone().unwrap();
        let mmpp = load_scene(&scene).unwrap().mm_per_px;
        let truth = Truth { id: "s", rects: &[], scene: Some(&scene) };
        // 85 mm is 85 / mmpp px: a wider opening narrows to it, a narrower one stays.
        let (wide, narrow) =
            (Grasp::new(30.0, 30.0, 0.4, 200.0 / mmpp, 5.0), Grasp::new(30.0, 30.0, 0.4, 2.0, 5.0));
        let capped = cap_openings(&truth, &[wide, narrow], 85.0).unwrap();
        assert!((capped[0].opening - 85.0 / mmpp).abs() < 1e-9, "{:?}", capped[0]);
        assert_eq!((capped[0].jaw, capped[0].angle, capped[0].x), (wide.jaw, wide.angle, wide.x));
        assert_eq!(capped[1], narrow);
        let real = Truth { id: "pcd0100r", rects: &[], scene: None };
        let e = cap_openings(&real, &[wide], 85.0).unwrap_err().to_string();
        assert!(e.contains("max_opening_mm") && e.contains("pcd0100r"), "{e}");
        let e = cap_openings(&truth, &[wide], -1.0).unwrap_err().to_string();
        assert!(e.contains("max_opening_mm") && e.contains("positive"), "{e}");
    }

    /// 85 mm over a 250 px scene of 300 mm: the plain quotient would come back from the trial
    /// as 85.00000000000001 mm, out of the gripper's range.
    #[test]
    fn a_cap_at_the_grippers_range_stays_within_it_at_any_scale() {
        let dir = tempfile::tempdir().unwrap();
        write_scene(dir.path(), &SynthConfig { size: 250, max_labels: 5, ..Default::default() }, 0).unwrap();
        let ds = Dataset::open(dir.path(), crate::ScanOptions::default()).unwrap();
        let scene = ds.samples[0].scene.clone().unwrap();
        let mmpp = load_scene(&scene).unwrap().mm_per_px;
        assert!((85.0 / mmpp) * mmpp > 85.0, "the case this test is for");
        let truth = Truth { id: "s", rects: &[], scene: Some(&scene) };
        let capped = cap_openings(&truth, &[Grasp::new(100.0, 100.0, 0.0, 200.0, 10.0)], 85.0).unwrap();
        assert!(capped[0].opening * mmpp <= 85.0 && capped[0].opening * mmpp > 84.999_999);
    }
}
