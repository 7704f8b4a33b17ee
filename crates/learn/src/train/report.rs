//! What a run folder shows a person: the loss and accuracy curves and `report.md`.

use super::{Run, TrainReport};
use crate::config::TrainConfig;
use crate::run::MetricRow;
use gtpcl_picture::plot::{self, Chart, Series};

/// Draws the loss and accuracy curves of a metrics log.
pub fn curves(rows: &[MetricRow], title: &str) -> crate::Result<gtpcl_data::image::RgbImage> {
    let mut loss = Vec::new();
    let mut epoch_loss = Vec::new();
    let mut acc = Vec::new();
    for r in rows {
        match r {
            MetricRow::Step(s) => loss.push((s.step as f64, s.loss)),
            MetricRow::Epoch(e) => {
                epoch_loss.push((e.step as f64, e.train_loss));
                if let Some(a) = e.val_top1 {
                    acc.push(((e.epoch + 1) as f64, 100.0 * a));
                }
            }
            // The starting weights are epoch 0 of the accuracy curve.
            MetricRow::Start(s) => acc.push((0.0, 100.0 * s.val_top1)),
        }
    }
    let l = plot::render(
        &Chart {
            title: format!("{title}: training loss"),
            x_label: "step".into(),
            y_label: "Huber loss".into(),
            series: vec![
                Series { name: "step".into(), points: loss, spread: None },
                Series { name: "epoch mean".into(), points: epoch_loss, spread: None },
            ],
            y_range: None,
        },
        640,
        360,
    )?;
    let a = plot::render(
        &Chart {
            title: "Validation accuracy".into(),
            x_label: "epoch".into(),
            y_label: "top-1 %".into(),
            series: vec![Series { name: "top-1".into(), points: acc, spread: None }],
            y_range: Some((0.0, 100.0)),
        },
        640,
        360,
    )?;
    Ok(gtpcl_picture::draw::vstack(&[l, a], 4))
}

pub(super) fn report_markdown(cfg: &TrainConfig, r: &TrainReport, run: &Run) -> String {
    let net = match &cfg.network {
        gtpcl_nets::NetworkConfig::Gt(g) => {
            let paper = g.dims == [64, 128] && g.depths == [2, 2];
            format!(
                "GT ({:?} attention, {:?} FFL, channels {:?}, blocks {:?}, heads {:?}) — {}",
                g.attention,
                g.ffl,
                g.dims,
                g.depths,
                g.heads,
                if paper { "the paper's size" } else { "a reduced preset, not the paper's size" }
            )
        }
        gtpcl_nets::NetworkConfig::GrConvNet { channels, .. } => format!("GR-ConvNet ({channels} channels)"),
        gtpcl_nets::NetworkConfig::GgCnn { .. } => "GG-CNN".to_string(),
    };
    let pct = |v: Option<f64>| v.map_or("–".to_string(), |a| format!("{:.1}%", 100.0 * a));
    let m = &cfg.eval.metric;
    let mut rows = vec![
        ("network", net),
        ("strategy", r.strategy.clone()),
        (
            "data",
            format!(
                "`{}` ({:?}): {} training / {} validation / {} held-out test images, split {}",
                cfg.data.dir.display(),
                run.ds.format,
                r.images.0,
                r.images.1,
                run.test_idx.len(),
                serde_json::to_string(&run.split.kind).expect("serialises")
            ),
        ),
        (
            "input",
            format!(
                "{} at {}², labels kept {:.0}%",
                cfg.data.modality.name(),
                cfg.data.size,
                100.0 * cfg.data.label_ratio
            ),
        ),
        (
            "optimiser",
            format!(
                "Adam lr {}, batch {}, Huber δ {}, loss over {} pixels",
                cfg.optim.lr,
                cfg.optim.batch_size,
                cfg.optim.huber_delta,
                cfg.optim.loss_pixels.name()
            ),
        ),
        ("schedule", format!("{} epochs, {} steps, seed {}", r.epochs, r.steps, cfg.seed)),
        ("best validation top-1", format!("{} ({})", pct(r.best.map(|b| b.0)), best_epoch(r))),
        ("last validation top-1", pct(r.last.as_ref().and_then(|l| l.val_top1))),
        (
            "held-out test top-1 (best / last)",
            match &r.test {
                Some(t) => format!(
                    "{} / {} on {} images never used for selection (no grasp on {} / {})",
                    pct(t.best.as_ref().map(|b| b.top1())),
                    pct(Some(t.last.top1())),
                    t.images,
                    pct(t.best.as_ref().map(|b| b.no_grasp)),
                    pct(Some(t.last.no_grasp)),
                ),
                None => "– (no validation part: the validation images above also chose `best`)".to_string(),
            },
        ),
        ("wall clock", format!("{:.0} s (this invocation)", r.seconds)),
    ];
    if let (Some(p), Some(ps)) = (&cfg.data.pseudo, &r.pseudo) {
        rows.push((
            "self-training",
            format!(
                "{} pseudo-labels on {} images from `{}` (quality ≥ {}, at most {} an image, tta {}); \
                 {} match a removed label (precision {}), {} of {} removed labels found (recall {})",
                ps.labels,
                ps.images,
                p.teacher.display(),
                p.threshold,
                p.per_image,
                p.tta.name(),
                ps.correct,
                pct(ps.precision()),
                ps.removed_found,
                ps.removed,
                pct(ps.recall()),
            ),
        ));
    }
    let mut s = format!("# Training run `{}`\n\n| | |\n|---|---|\n", r.dir.display());
    for (k, v) in rows {
        s.push_str(&format!("| {k} | {v} |\n"));
    }
    s.push_str(&format!(
        "\nRectangle metric: IoU > {} and angle difference < {}° with any ground-truth rectangle ({:?} IoU), \
         top-1 grasp.\n\n![curves](curves.png)\n",
        m.iou_threshold, m.angle_threshold_deg, m.iou_mode
    ));
    s
}

/// Where `best` came from: "epoch N" (1-based), "the starting weights", or "–".
pub fn best_epoch(r: &TrainReport) -> String {
    match r.best {
        Some(_) if r.best_is_start => "the starting weights".into(),
        Some((_, e)) => format!("epoch {}", e + 1),
        None => "–".into(),
    }
}
