//! Self-training's labelling pass: before a run with `[data.pseudo]` trains, its teacher
//! (a checkpoint, usually the same recipe's fine-tuned model) looks at every training
//! image's plain view, its maps averaged over the configured test-time transforms, and
//! its grasps of at least the threshold's quality become labels of the image beside the
//! kept ones — except those that match a kept label, which add nothing. The teacher
//! never sees the validation or held-out images.
//!
//! The sparse ratio removed the other rectangles of each training image; they are not
//! used here, only counted against: the pass reports how many pseudo-labels match a
//! removed rectangle (their precision) and how many removed rectangles some pseudo-label
//! found (their recall). It writes `pseudo_labels.json` into the run folder, which a
//! resumed run reads back instead of labelling again.

use super::{check_card, open_dataset};
use crate::config::{PseudoLabels, TrainConfig};
use crate::error::{LearnError, Result};
use crate::infer::{input_tensor, map_grasp, output_maps, Predictor};
use crate::loader::Loader;
use crate::run::Progress;
use gtpcl_data::pipeline::PipelineConfig;
use gtpcl_data::sparse::sparse_indices;
use gtpcl_grasp::metric::grasp_match;
use gtpcl_grasp::postprocess::{decode_maps, grasps_from_decoded, PostprocessConfig};
use gtpcl_grasp::{Grasp, GraspRect};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use tch::Device;

/// The file a run with pseudo-labels keeps them in.
pub const PSEUDO_FILE: &str = "pseudo_labels.json";

/// What the teacher labelled, and how well, against the rectangles the ratio removed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PseudoSummary {
    /// Training images labelled.
    pub images: usize,
    /// Pseudo-labels added.
    pub labels: usize,
    /// Teacher grasps above the threshold left out because they match a kept label.
    pub known: usize,
    /// Pseudo-labels that match a rectangle the ratio removed (by the rectangle metric).
    pub correct: usize,
    /// Rectangles the ratio removed from these images.
    pub removed: usize,
    /// Removed rectangles that some pseudo-label matches.
    pub removed_found: usize,
}

impl PseudoSummary {
    /// Share of the pseudo-labels that match a removed rectangle.
    pub fn precision(&self) -> Option<f64> {
        (self.labels > 0).then(|| self.correct as f64 / self.labels as f64)
    }

    /// Share of the removed rectangles found.
    pub fn recall(&self) -> Option<f64> {
        (self.removed > 0).then(|| self.removed_found as f64 / self.removed as f64)
    }
}

/// `pseudo_labels.json`: the settings, the summary and every image's pseudo-labels in
/// source pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PseudoFile {
    /// The settings that made them.
    pub settings: PseudoLabels,
    /// SHA-256 of the teacher's file (hex): labels of another teacher at the same path are
    /// made again.
    pub teacher_sha256: String,
    /// How many and how good.
    pub summary: PseudoSummary,
    /// Per image id, its pseudo-labels, strongest first (quality is the teacher's).
    pub labels: BTreeMap<String, Vec<Grasp>>,
}

impl PseudoFile {
    /// The labels as rectangles, for [`gtpcl_data::Dataset::extra_labels`].
    pub fn rects(&self) -> BTreeMap<String, Vec<GraspRect>> {
        self.labels.iter().map(|(id, gs)| (id.clone(), gs.iter().map(Grasp::to_rect).collect())).collect()
    }
}

/// The pseudo-labels of run `dir`: read from its file when the run made them before
/// (with the same settings), otherwise made by the teacher over `train_idx` and written.
pub(super) fn pseudo_labels(
    cfg: &TrainConfig,
    p: &PseudoLabels,
    dir: &Path,
    train_idx: &[usize],
    device: Device,
    progress: &mut dyn Progress,
) -> Result<PseudoFile> {
    let path = dir.join(PSEUDO_FILE);
    // Read once: its hash says whether the file's labels are this teacher's, and only when
    // they are not are the bytes loaded as the teacher.
    let bytes = std::fs::read(&p.teacher).map_err(|e| LearnError::io(&p.teacher, e))?;
    let sha256: String = Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
    if let Ok(text) = std::fs::read_to_string(&path) {
        let old: PseudoFile = serde_json::from_str(&text)
            .map_err(|e| LearnError::ConfigFile { path: path.clone(), msg: e.to_string() })?;
        if old.settings == *p && old.teacher_sha256 == sha256 {
            return Ok(old);
        }
    }
    let teacher = Predictor::from_bytes(&p.teacher, &bytes, device)?;
    drop(bytes);
    let file = label(cfg, p, teacher, sha256, train_idx, device, progress)?;
    let json = serde_json::to_string_pretty(&file).expect("serialises");
    gtpcl_data::io::write_atomic(&path, json.as_bytes())?;
    Ok(file)
}

fn label(
    cfg: &TrainConfig,
    p: &PseudoLabels,
    mut teacher: Predictor,
    teacher_sha256: String,
    train_idx: &[usize],
    device: Device,
    progress: &mut dyn Progress,
) -> Result<PseudoFile> {
    check_card(&teacher.card, cfg, &p.teacher)?;
    teacher.tta = p.tta;
    teacher.precision = cfg.runtime.precision;
    // The teacher's own set of the dataset (no cache): the run's is made after it.
    let ds = Arc::new(open_dataset(cfg)?);
    let pcfg = PipelineConfig { augment: None, label_ratio: 1.0, ..cfg.data.pipeline(cfg.seed, false) };
    let batches: Vec<Vec<usize>> = train_idx.chunks(cfg.eval.batch_size).map(|c| c.to_vec()).collect();
    let loader = Loader::spawn(ds, batches, pcfg, 0, false, cfg.runtime.workers, 2);
    let post = PostprocessConfig { threshold: p.threshold as f32, ..cfg.eval.postprocess };
    let metric = &cfg.eval.metric;
    let matches = |g: &Grasp, r: &GraspRect| grasp_match(&g.to_rect(), g.angle, r, metric).0;
    let mut summary =
        PseudoSummary { images: 0, labels: 0, known: 0, correct: 0, removed: 0, removed_found: 0 };
    let mut labels = BTreeMap::new();
    // The pass's own progress (an image a step), before the training's.
    progress.training_start(train_idx.len() as u64, 0, 1, None);
    for b in loader {
        let b = b?;
        let out =
            tch::no_grad(|| teacher.forward(&input_tensor(&b, pcfg.modality.channels(), pcfg.size, device)));
        for ((maps, view), id) in output_maps(&out).iter().zip(&b.views).zip(&b.ids) {
            let inv = view.affine.inverse();
            let found: Vec<Grasp> = grasps_from_decoded(&decode_maps(maps, &post), &post, p.per_image)
                .iter()
                .map(|g| map_grasp(g, &inv))
                .collect();
            // The training pipeline's subset (every index at ratio 1).
            let all = &view.source_rects;
            let kept_idx = sparse_indices(all.len(), cfg.data.label_ratio, cfg.seed, id);
            let (kept, removed): (Vec<_>, Vec<_>) =
                all.iter().enumerate().partition(|(i, _)| kept_idx.binary_search(i).is_ok());
            let new: Vec<Grasp> = found
                .into_iter()
                .filter(|g| {
                    let known = kept.iter().any(|(_, r)| matches(g, r));
                    summary.known += known as usize;
                    !known
                })
                .collect();
            summary.images += 1;
            summary.labels += new.len();
            summary.correct += new.iter().filter(|g| removed.iter().any(|(_, r)| matches(g, r))).count();
            summary.removed += removed.len();
            summary.removed_found +=
                removed.iter().filter(|(_, r)| new.iter().any(|g| matches(g, r))).count();
            if !new.is_empty() {
                labels.insert(id.clone(), new);
            }
        }
        (0..b.len).for_each(|_| progress.step(f64::NAN));
    }
    Ok(PseudoFile { settings: p.clone(), teacher_sha256, summary, labels })
}
