//! Before and after the epochs: resolving the config (the run's own on resume), the
//! run folder, data, split and model with its restored state; and at the end the
//! held-out part scored once and the reports.

use super::report::report_markdown;
use super::{heldout, open_dataset, positions, resolve_split, Model, Run, Start, TrainReport};
use crate::checkpoint::{self, TrainState};
use crate::config::TrainConfig;
use crate::error::{LearnError, Result};
use crate::run::{files, prepare_dir, read_metrics, set_threads, write_file, write_metrics};
use crate::run::{MetricRow, Progress};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// A run being trained: its data and model, the state a checkpoint saves, and the
/// metric rows so far (`metrics.jsonl`).
pub(super) struct Session {
    pub run: Run,
    pub model: Model,
    pub state: TrainState,
    pub rows: Vec<MetricRow>,
    pub metrics_path: PathBuf,
    /// What the teacher labelled, for a self-training run.
    pub pseudo: Option<super::PseudoSummary>,
}

/// Resolves and validates the config, prepares the folder (fresh) or reads `last`
/// (resume), opens the data and split, builds the model and restores its state.
pub(super) fn setup(
    cfg: &TrainConfig,
    dir: &Path,
    start: Start,
    progress: &mut dyn Progress,
) -> Result<Session> {
    let resumed = match start {
        Start::Fresh { force } => {
            cfg.validate()?; // before the folder is touched
            prepare_dir(dir, force)?;
            None
        }
        Start::Resume => {
            let path = dir.join(files::LAST);
            if !path.exists() {
                return Err(LearnError::checkpoint(
                    &path,
                    "not found: nothing to resume (start the run without --resume)",
                ));
            }
            Some(checkpoint::load(&path)?)
        }
    };
    let cfg = match &resumed {
        Some(ck) => TrainConfig { runtime: cfg.runtime, ..ck.config.clone() },
        None => cfg.clone(),
    };
    cfg.validate()?;
    set_threads(cfg.runtime.threads);
    let device = cfg.runtime.device.resolve()?;
    let mut ds = open_dataset(&cfg)?.with_cache(cfg.runtime.cache_mib << 20);
    let split = resolve_split(&ds, &cfg)?;
    let mut train_idx = positions(&ds, &split.train)?;
    if let Some(m) = cfg.data.max_train_images {
        train_idx.truncate(m);
    }
    let pseudo = match &cfg.data.pseudo {
        Some(p) => {
            let file = super::pseudo::pseudo_labels(&cfg, p, dir, &train_idx, device, progress)?;
            ds.extra_labels = file.rects();
            Some(file.summary)
        }
        None => None,
    };
    // Model selection on the validation part when there is one; the held-out part is
    // then scored once, after training.
    let val_idx = positions(&ds, if split.val.is_empty() { &split.test } else { &split.val })?;
    let test_idx = if split.val.is_empty() { Vec::new() } else { positions(&ds, &split.test)? };
    write_file(&dir.join(files::CONFIG), cfg.to_json().as_bytes())?;
    write_file(
        &dir.join(files::SPLIT),
        serde_json::to_string_pretty(&split).expect("serialises").as_bytes(),
    )?;
    let run =
        Run { cfg, dir: dir.to_path_buf(), ds: Arc::new(ds), split, train_idx, val_idx, test_idx, device };
    let mut model = Model::new(&run.cfg, device)?;
    let mut state = TrainState::default();
    let metrics_path = dir.join(files::METRICS);
    let mut rows = Vec::new();
    if let Some(ck) = &resumed {
        model.restore(ck)?;
        state = ck.state;
        rows = read_metrics(&metrics_path)?
            .into_iter()
            .filter(|r| match r {
                MetricRow::Step(s) => s.step <= state.step,
                MetricRow::Epoch(e) => e.epoch < state.epoch,
                MetricRow::Start(_) => true,
            })
            .collect();
        write_metrics(&metrics_path, &rows)?;
    }
    Ok(Session { run, model, state, rows, metrics_path, pseudo })
}

/// Scores the held-out part once (when selection had a validation part of its own) and
/// writes `report.json` and `report.md`.
pub(super) fn finish(se: Session, t0: Instant, progress: &mut dyn Progress) -> Result<TrainReport> {
    let Session { run, model, state, rows, pseudo, .. } = se;
    let cfg = &run.cfg;
    let last = rows.iter().rev().find_map(|r| match r {
        MetricRow::Epoch(e) => Some(e.clone()),
        _ => None,
    });
    let test = if run.test_idx.is_empty() {
        None
    } else {
        Some(heldout::score_test(&run, &model, &state, progress)?)
    };
    let report = TrainReport {
        dir: run.dir.clone(),
        strategy: cfg.strategy.label(&cfg.network).to_string(),
        epochs: state.epoch,
        steps: state.step,
        best: state.best,
        best_is_start: state.best_is_start,
        last,
        images: (run.train_idx.len(), run.val_idx.len()),
        seconds: t0.elapsed().as_secs_f64(),
        train_seconds: state.seconds,
        test,
        pseudo,
    };
    write_file(
        &run.dir.join(files::REPORT),
        serde_json::to_string_pretty(&report).expect("serialises").as_bytes(),
    )?;
    write_file(&run.dir.join(files::REPORT_MD), report_markdown(cfg, &report, &run).as_bytes())?;
    Ok(report)
}
