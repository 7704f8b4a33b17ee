//! `gtpcl train`: flags and an optional TOML file resolve into a `TrainConfig`; the
//! library trains; a progress bar shows loss, images/s and ETA.

use crate::args::{LossPixelsArg, TrainArgs};
use crate::progress::TrainMeter;
use anyhow::{bail, Context, Result};
use gtpcl_data::split::SplitKind;
use gtpcl_data::JacquardDepth;
use gtpcl_learn::config::{Preset, Strategy, TrainConfig};
use gtpcl_learn::run::EpochRow;
use gtpcl_learn::train::{train, Start};
use gtpcl_nets::loss::LossPixels;

/// Defaults ← TOML file ← flags.
pub fn resolve(a: &TrainArgs) -> Result<TrainConfig> {
    let mut c = match &a.config {
        Some(p) => TrainConfig::from_toml_file(p)?,
        None => match &a.dir {
            Some(d) => TrainConfig::new(d.clone()),
            None if a.resume => TrainConfig::new(Default::default()),
            None => bail!("name a dataset folder (or a --config file with data.dir)"),
        },
    };
    if let Some(d) = &a.dir {
        c.data.dir = d.clone();
    }
    if let Some(m) = a.modality {
        c.data.modality = m;
        if a.network.is_none() && a.config.is_none() {
            c.network = Preset::Gt.config(c.data.modality.channels() as i64);
        }
    }
    if let Some(n) = a.network {
        c.network = n.config(c.data.modality.channels() as i64);
    }
    if let Some(r) = a.label_ratio {
        c.data.label_ratio = r;
    }
    if let Some(s) = a.size {
        c.data.size = s;
    }
    if a.level_depth {
        c.data.level_depth = true;
    }
    let frac = a.test_fraction.unwrap_or(0.1);
    if let Some(k) = a.split {
        c.data.split = super::split_kind(k, frac, a.folds.unwrap_or(5), a.fold.unwrap_or(0), 0);
    } else if let Some(f) = a.test_fraction {
        match &mut c.data.split {
            SplitKind::ImageWise { test_fraction, .. }
            | SplitKind::ObjectWise { test_fraction, .. }
            | SplitKind::Sorted { test_fraction } => *test_fraction = f,
            SplitKind::KFold { .. }
            | SplitKind::LeaveOneObjectOut { .. }
            | SplitKind::LeaveOneFolderOut { .. } => {
                bail!("--test-fraction does not apply to a fold split (use --fold)")
            }
            SplitKind::RegradSeen | SplitKind::RegradUnseen => {
                bail!("--test-fraction does not apply to REGRAD's release split (its folders decide)")
            }
        }
    }
    if a.split.is_none() && (a.fold.is_some() || a.folds.is_some()) {
        match &mut c.data.split {
            SplitKind::KFold { folds, fold, .. } => {
                *fold = a.fold.unwrap_or(*fold);
                *folds = a.folds.unwrap_or(*folds);
            }
            SplitKind::LeaveOneObjectOut { fold } | SplitKind::LeaveOneFolderOut { fold }
                if a.folds.is_none() =>
            {
                *fold = a.fold.unwrap_or(*fold)
            }
            _ => bail!("--fold / --folds need --split k-fold, leave-one-object-out or leave-one-folder-out"),
        }
    }
    if let Some(v) = a.val_fraction {
        c.data.val_fraction = Some(v);
    }
    if let Some(m) = a.budget_minutes {
        c.schedule.max_minutes = Some(m);
    }
    if let Some(p) = &a.split_file {
        c.data.split_file = Some(p.clone());
    }
    if a.stereo {
        c.data.jacquard_depth = JacquardDepth::Stereo;
    }
    c.data.regrad = a.regrad.apply(c.data.regrad.clone());
    if a.no_augment {
        c.data.augment = None;
    }
    if let Some(t) = &a.teacher {
        let mut p = c.data.pseudo.take().unwrap_or_else(|| gtpcl_learn::config::PseudoLabels::new(t.clone()));
        p.teacher = t.clone();
        p.threshold = a.pseudo_threshold.unwrap_or(p.threshold);
        p.per_image = a.pseudo_per_image.unwrap_or(p.per_image);
        p.tta = a.teacher_tta.unwrap_or(p.tta);
        c.data.pseudo = Some(p);
    }
    if let Some(m) = a.max_train_images {
        c.data.max_train_images = Some(m);
    }
    if let Some(e) = a.epochs {
        c.schedule.epochs = e;
    }
    if let Some(m) = a.max_steps {
        c.schedule.max_steps = Some(m);
    }
    if let Some(k) = a.checkpoint_every {
        c.schedule.checkpoint_every = Some(k);
    }
    if let Some(b) = a.batch_size {
        c.optim.batch_size = b;
    }
    if let Some(lr) = a.lr {
        c.optim.lr = lr;
    }
    if let Some(s) = a.seed {
        c.seed = s;
    }
    if let Some(p) = &a.init_encoder {
        c.strategy = Strategy::Joint { encoder: p.clone() };
    }
    match (&a.frozen_encoder, &a.init_from) {
        (Some(e), start) => c.strategy = Strategy::Frozen { encoder: e.clone(), start: start.clone() },
        (None, Some(p)) => c.strategy = Strategy::FineTune { weights: p.clone() },
        (None, None) => {}
    }
    if let Some(r) = a.schedule {
        let gt = matches!(c.network, gtpcl_nets::NetworkConfig::Gt(_));
        r.apply(&mut c.optim, gt);
    }
    match (a.loss_pixels, a.background_per_positive) {
        (Some(LossPixelsArg::All), Some(_)) => {
            bail!("--background-per-positive needs --loss-pixels balanced")
        }
        (Some(LossPixelsArg::All), None) => c.optim.loss_pixels = LossPixels::All,
        (Some(LossPixelsArg::Balanced), Some(r)) => {
            c.optim.loss_pixels = LossPixels::Balanced { background_per_positive: r }
        }
        // A config file's balanced loss keeps its background share.
        (Some(LossPixelsArg::Balanced), None) if c.optim.loss_pixels == LossPixels::All => {
            c.optim.loss_pixels = LossPixels::BALANCED
        }
        _ => {}
    }
    if a.no_validate_start {
        c.eval.validate_start = false;
    }
    if let Some(t) = a.threads {
        c.runtime.threads = Some(t);
    }
    if let Some(w) = a.workers {
        c.runtime.workers = w;
    }
    if let Some(p) = a.precision {
        c.runtime.precision = p;
    }
    if let Some(d) = a.device {
        c.runtime.device = d;
    }
    Ok(c)
}

/// The line printed at the end of each training epoch.
fn epoch_line(row: &EpochRow) -> String {
    let val = match (row.val_top1, row.val_strongest_peak) {
        (Some(a), Some(p)) => format!("val top-1 {:.1}% (strongest peak {:.1}%)", 100.0 * a, 100.0 * p),
        (Some(a), None) => format!("val top-1 {:.1}%", 100.0 * a),
        _ => "not validated".into(),
    };
    let p = &row.phase_ms;
    format!(
        "epoch {:>3}  step {:>6}  loss {:.4}  {val}  {:.1} img/s  (ms/step: data {:.0}, forward {:.0}, backward {:.0}, adam {:.0})",
        row.epoch + 1,
        row.step,
        row.train_loss,
        row.images_per_s,
        p.data,
        p.forward,
        p.backward,
        p.optimizer
    )
}

pub fn run(a: TrainArgs) -> Result<()> {
    let cfg = resolve(&a)?;
    super::warn_if_bf16_emulated(cfg.runtime.precision, cfg.runtime.device);
    let start = if a.resume { Start::Resume } else { Start::Fresh { force: a.force } };
    if !a.resume {
        println!(
            "training {} ({}) on {} · {}{} · labels {:.0}% · run folder {}",
            cfg.network.name(),
            cfg.strategy.label(&cfg.network),
            cfg.data.dir.display(),
            cfg.data.modality.name(),
            if cfg.data.level_depth { ", the table levelled out of its depth" } else { "" },
            100.0 * cfg.data.label_ratio,
            a.out.display()
        );
        if let Some(p) = &cfg.data.pseudo {
            println!(
                "self-training: {} labels the training images first (quality ≥ {}, at most {} an image, tta {}); \
                 the first bar is that pass",
                p.teacher.display(),
                p.threshold,
                p.per_image,
                p.tta.name()
            );
        }
    }
    let mut meter = TrainMeter::new("train", Some(epoch_line))
        .with_tensorboard(a.tensorboard.as_deref())
        .context("--tensorboard")?;
    let r = train(&cfg, &a.out, start, &mut meter);
    meter.finish();
    let r = r.with_context(|| format!("training in {} failed", a.out.display()))?;
    if let Some(e) = meter.tensorboard_error() {
        eprintln!("warning: TensorBoard events stopped: {e}");
    }
    match r.best {
        Some((acc, _)) => println!(
            "done: {} epochs, {} steps, {:.0} s; best val top-1 {:.1}%: {} ({} train / {} val images)",
            r.epochs,
            r.steps,
            r.seconds,
            100.0 * acc,
            gtpcl_learn::train::best_epoch(&r),
            r.images.0,
            r.images.1
        ),
        None => println!("done: {} epochs, {} steps, not validated", r.epochs, r.steps),
    }
    if let Some(t) = &r.test {
        let line = |name: &str, s: &gtpcl_learn::train::TestScore| {
            let at =
                if s.start { "the starting weights".to_string() } else { format!("epoch {}", s.epoch + 1) };
            println!(
                "held-out test ({} images, never used for selection), {name} ({at}): top-1 {:.1}%, no grasp on {:.0}%",
                t.images,
                100.0 * s.top1(),
                100.0 * s.no_grasp
            )
        };
        if let Some(b) = &t.best {
            line("best", b);
        }
        line("last", &t.last);
    }
    println!(
        "wrote {}/{{best,last}}.safetensors, metrics.jsonl, curves.png, model_card.json",
        a.out.display()
    );
    Ok(())
}
