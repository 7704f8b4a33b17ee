//! `gtpcl eval`: rectangle metric (and trials on synthetic scenes) of predicted grasps.

use super::{open_dataset, write_json};
use crate::args::{EvalArgs, IouArg};
use crate::progress::bar;
use anyhow::{Context, Result};
use gtpcl_data::evaluate::{evaluate, load_predictions};
use gtpcl_data::split::Split;
use gtpcl_grasp::{IouMode, MetricConfig};
use std::collections::HashSet;

pub fn run(a: EvalArgs) -> Result<()> {
    let ds = open_dataset(&a.dataset)?;
    let preds = load_predictions(&a.predictions).context("cannot read the predictions")?;
    let ids: Vec<String> = match &a.split {
        Some(p) => {
            let known: HashSet<&str> = ds.samples.iter().map(|s| s.id.as_str()).collect();
            Split::load(p, &known).context("cannot read the split")?.test
        }
        None => ds.samples.iter().map(|s| s.id.clone()).collect(),
    };
    let metric = MetricConfig {
        iou_mode: match a.iou {
            IouArg::Exact => IouMode::Exact,
            IouArg::Raster => IouMode::Raster,
        },
        top_k: a.top_k.max(1),
        ..MetricConfig::default()
    };
    let pb = bar(ids.len(), "images");
    let r = evaluate(&ds, &ids, &preds, &metric, |i, _| pb.set_position(i as u64))?;
    pb.finish_and_clear();
    println!("images          {}", r.summary.images);
    println!("top-1 accuracy  {:.1}% ({} correct)", 100.0 * r.top1_accuracy, r.summary.correct_top1);
    for k in 2..=metric.top_k {
        println!("top-{k} accuracy  {:.1}%", 100.0 * r.summary.topk(k));
    }
    if let Some(t) = r.trial_success_rate {
        println!("trial success   {:.1}% of {} simulated trials (top-1 grasp)", 100.0 * t, r.trials);
    }
    if r.missing_predictions > 0 {
        println!("no prediction   {} images (counted as wrong)", r.missing_predictions);
    }
    if let Some(p) = &a.json {
        write_json(p, &r)?;
    }
    Ok(())
}
