//! The experiment's outputs: the markdown tables (mean ± std over folds × seeds) and
//! the chart of each row over the columns.

use super::arms::Arm;
use super::{ExperimentConfig, Kind, RunResult};
use gtpcl_nets::NetworkConfig;
use gtpcl_picture::plot::{Chart, Series};

pub(super) fn axes(arms: &[Arm]) -> (Vec<String>, Vec<String>) {
    let mut rows: Vec<String> = Vec::new();
    let mut cols: Vec<String> = Vec::new();
    for a in arms {
        if !rows.contains(&a.row) {
            rows.push(a.row.clone());
        }
        if !cols.contains(&a.column) {
            cols.push(a.column.clone());
        }
    }
    (rows, cols)
}

/// Mean and sample standard deviation.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / n;
    let s =
        if v.len() > 1 { (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() } else { 0.0 };
    (m, s)
}

fn cell(runs: &[RunResult], row: &str, col: &str) -> Vec<f64> {
    cell_of(runs, row, col, |r| Some(100.0 * r.top1))
}

fn cell_of(runs: &[RunResult], row: &str, col: &str, f: impl Fn(&RunResult) -> Option<f64>) -> Vec<f64> {
    runs.iter().filter(|r| r.row == row && r.column == col).filter_map(f).collect()
}

fn grid(
    s: &mut String,
    runs: &[RunResult],
    rows: &[String],
    cols: &[String],
    f: &dyn Fn(&RunResult) -> Option<f64>,
    digits: usize,
) {
    s.push_str(&format!("\n| | {} |\n|---|{}\n", cols.join(" | "), "---|".repeat(cols.len())));
    for r in rows {
        s.push_str(&format!("| {r} |"));
        for c in cols {
            let v = cell_of(runs, r, c, f);
            if v.is_empty() {
                s.push_str(" – |");
            } else {
                let (m, sd) = mean_std(&v);
                s.push_str(&format!(" {m:.digits$} ± {sd:.digits$} |"));
            }
        }
        s.push('\n');
    }
}

pub(super) fn table_markdown(
    e: &ExperimentConfig,
    runs: &[RunResult],
    rows: &[String],
    cols: &[String],
) -> String {
    let b = &e.base;
    let budget = match e.budget_minutes {
        Some(m) => format!("at most {} training steps or {m} minutes per run", e.train_steps),
        None => format!("{} training steps per run", e.train_steps),
    };
    let what = match e.folds {
        Some(f) => {
            let n = runs.iter().filter_map(|r| r.fold).max().map_or(0, |m| m + 1);
            format!(
                "Top-1 rectangle-metric accuracy (%) on the **held-out fold**, scored once by the checkpoint chosen on a \
                 validation part of the fold's training images (never on the scored images); mean ± std over {n} folds \
                 ({}) × {} seed(s)",
                match f {
                    super::Folds::LeaveOneObjectOut => "leave-one-object-out".to_string(),
                    super::Folds::KFold { folds } => format!("{folds}-fold image-wise"),
                },
                e.seeds
            )
        }
        None => format!(
            "Top-1 rectangle-metric accuracy (%) on the validation split (which also chose the checkpoint), mean ± std \
             over {} seed(s); split {}",
            e.seeds,
            serde_json::to_string(&b.data.split).expect("serialises")
        ),
    };
    let mut s = format!(
        "# Experiment `{}`\n\n{what}; {budget} (batch {}, lr {}{}), {} PCL steps per encoder{}; data `{}`, input {}², \
         network {}.\n",
        e.kind.name(),
        b.optim.batch_size,
        b.optim.lr,
        e.recipe.map_or(String::new(), |r| format!(", recipe {r:?}")),
        e.pcl_steps,
        e.synth.as_ref().map_or(String::new(), |s| format!(
            ", supervised pre-training on `{}` for at most {} steps{} per network (every label), fine-tuned at lr {} with the loss over {} pixels",
            s.dir.display(),
            s.steps,
            s.minutes.map_or(String::new(), |m| format!(" or {m} minutes")),
            s.finetune_lr.unwrap_or(b.optim.lr),
            s.finetune_loss_pixels.unwrap_or(b.optim.loss_pixels).name(),
        )),
        b.data.dir.display(),
        b.data.size,
        match &b.network {
            NetworkConfig::Gt(g) => format!("GT (C {:?}, blocks {:?})", g.dims, g.depths),
            other => format!("{other:?}"),
        },
    );
    grid(&mut s, runs, rows, cols, &|r| Some(100.0 * r.top1), 1);
    if runs.iter().any(|r| r.no_grasp.is_some()) {
        s.push_str("\nImages with no grasp at all (%, counted as wrong above):\n");
        grid(&mut s, runs, rows, cols, &|r| r.no_grasp.map(|v| 100.0 * v), 1);
        s.push_str("\nHeld-out top-1 (%) of the last weights instead of the chosen checkpoint:\n");
        grid(&mut s, runs, rows, cols, &|r| r.last_top1.map(|v| 100.0 * v), 1);
    }
    s.push_str("\nTraining steps done (the wall-clock budget makes them differ by arm):\n");
    grid(&mut s, runs, rows, cols, &|r| Some(r.steps as f64), 0);
    s
}

pub(super) fn chart(e: &ExperimentConfig, runs: &[RunResult], rows: &[String], cols: &[String]) -> Chart {
    let x_of = |i: usize, c: &str| -> f64 {
        c.strip_prefix("r = ").and_then(|v| v.parse().ok()).unwrap_or((i + 1) as f64)
    };
    let series = rows
        .iter()
        .map(|r| {
            let mut pts = Vec::new();
            let mut sd = Vec::new();
            for (i, c) in cols.iter().enumerate() {
                let v = cell(runs, r, c);
                if !v.is_empty() {
                    let (m, s) = mean_std(&v);
                    pts.push((x_of(i, c), m));
                    sd.push(s);
                }
            }
            Series { name: r.to_string(), points: pts, spread: Some(sd) }
        })
        .collect();
    let x_label = if e.kind == Kind::Ratio {
        "annotation ratio r".to_string()
    } else {
        cols.iter().enumerate().map(|(i, c)| format!("{}={}", i + 1, c)).collect::<Vec<_>>().join("  ")
    };
    Chart {
        title: format!("Experiment {}: top-1 % (mean ± std)", e.kind.name()),
        x_label,
        y_label: "top-1 %".into(),
        series,
        y_range: Some((0.0, 100.0)),
    }
}
