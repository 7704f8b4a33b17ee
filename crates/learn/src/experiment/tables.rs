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
    // The seeds the table holds: a partial collection says how many of those planned.
    let done: std::collections::BTreeSet<u64> = runs.iter().map(|r| r.seed).collect();
    let seeds = if (done.len() as u64) < e.seeds {
        format!("{} (of {} planned; the table holds the finished runs)", done.len(), e.seeds)
    } else {
        e.seeds.to_string()
    };
    let what = match e.folds {
        Some(f) => {
            let n = runs.iter().filter_map(|r| r.fold).max().map_or(0, |m| m + 1);
            format!(
                "Top-1 rectangle-metric accuracy (%) on the **held-out fold**, scored once by the checkpoint chosen on a \
                 validation part of the fold's training images (never on the scored images); mean ± std over {} \
                 ({}) × {} seed(s)",
                folds(n),
                match f {
                    super::Folds::LeaveOneObjectOut => "leave-one-object-out".to_string(),
                    super::Folds::LeaveOneFolderOut => "leave-one-folder-out".to_string(),
                    super::Folds::KFold { folds } => format!("{folds}-fold image-wise"),
                },
                seeds
            )
        }
        None => format!(
            "Top-1 rectangle-metric accuracy (%) on the validation split (which also chose the checkpoint), mean ± std \
             over {} seed(s); split {}",
            seeds,
            serde_json::to_string(&b.data.split).expect("serialises")
        ),
    };
    let mut s = format!(
        "# Experiment `{}`\n\n{what}; {budget} (batch {}, lr {}{}), {} PCL steps per encoder{}; data `{}`, input {}², \
         network {}.\n",
        e.kind.name(),
        b.optim.batch_size,
        b.optim.lr,
        e.schedule.map_or(String::new(), |r| format!(", schedule {r:?}")),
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
    if runs.iter().any(|r| r.tta_top1.is_some()) {
        s.push_str(&format!(
            "\nHeld-out top-1 (%) of the chosen checkpoint with test-time augmentation (`{}`: its maps averaged over the transforms; the checkpoint was chosen without):\n",
            serde_json::to_value(b.eval.tta).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default()
        ));
        grid(&mut s, runs, rows, cols, &|r| r.tta_top1.map(|v| 100.0 * v), 1);
        if runs.iter().any(|r| r.val_tta.is_some()) {
            s.push_str("\nWhat decides whether to keep it: the validation part's top-1 with it minus without (points; the chosen checkpoint, the held-out images unseen):\n");
            grid(&mut s, runs, rows, cols, &|r| r.val_tta.map(|(plain, tta)| 100.0 * (tta - plain)), 1);
        }
    }
    s.push_str("\nTraining steps done (the wall-clock budget makes them differ by arm):\n");
    grid(&mut s, runs, rows, cols, &|r| Some(r.steps as f64), 0);
    if let Some(recipe) = &e.recipe {
        s = format!("# Recipe `{}`\n\n{}{}", recipe.name, question(&recipe.question), s);
        for [a, b] in &recipe.compare {
            s.push_str(&paired(runs, a, b, super::arms::FINE_TUNED));
        }
    }
    s
}

/// "1 fold", "2 folds".
fn folds(n: usize) -> String {
    format!("{n} fold{}", if n == 1 { "" } else { "s" })
}

fn question(q: &str) -> String {
    if q.is_empty() {
        String::new()
    } else {
        format!("Question: {q}\n\n")
    }
}

/// Exact two-sided sign test of `a` successes against `b` at p = ½ (McNemar's exact
/// test on the discordant images).
pub fn sign_test(a: u64, b: u64) -> f64 {
    let n = a + b;
    if n == 0 {
        return 1.0;
    }
    // ln C(n, i) summed in logs: exact enough for thousands of images.
    let ln_choose = |i: u64| -> f64 { (1..=i).map(|j| ((n - i + j) as f64).ln() - (j as f64).ln()).sum() };
    let tail: f64 = (0..=a.min(b)).map(|i| (ln_choose(i) - n as f64 * std::f64::consts::LN_2).exp()).sum();
    (2.0 * tail).min(1.0)
}

/// Arm `a` against arm `b` in column `col`, paired: per seed the lead of the fold means
/// over the folds both finished (best and last), their mean ± std over seeds, and image
/// by image over every (seed, fold, image) both scored, with the exact sign test.
pub(super) fn paired(runs: &[RunResult], a: &str, b: &str, col: &str) -> String {
    let of =
        |row: &str| -> Vec<&RunResult> { runs.iter().filter(|r| r.row == row && r.column == col).collect() };
    let (ra, rb) = (of(a), of(b));
    let mut seeds: Vec<u64> = ra.iter().map(|r| r.seed).collect();
    seeds.sort();
    seeds.dedup();
    let (mut best, mut last, mut per_seed) = (Vec::new(), Vec::new(), Vec::new());
    let (mut only_a, mut only_b, mut images) = (0u64, 0u64, 0usize);
    for &seed in &seeds {
        let pairs: Vec<(&RunResult, &RunResult)> = ra
            .iter()
            .filter(|x| x.seed == seed)
            .filter_map(|x| rb.iter().find(|y| y.seed == seed && y.fold == x.fold).map(|y| (*x, *y)))
            .collect();
        if pairs.is_empty() {
            continue;
        }
        let n = pairs.len() as f64;
        let lead = pairs.iter().map(|(x, y)| 100.0 * (x.top1 - y.top1)).sum::<f64>() / n;
        let lead_last = pairs
            .iter()
            .map(|(x, y)| 100.0 * (x.last_top1.unwrap_or(f64::NAN) - y.last_top1.unwrap_or(f64::NAN)))
            .sum::<f64>()
            / n;
        best.push(lead);
        last.push(lead_last);
        per_seed.push(format!("seed {seed}: {lead:+.1} ({})", folds(pairs.len())));
        for (x, y) in pairs {
            let theirs: std::collections::HashMap<&str, bool> =
                y.hits.iter().map(|(id, h)| (id.as_str(), *h)).collect();
            for (id, h) in &x.hits {
                if let Some(&g) = theirs.get(id.as_str()) {
                    images += 1;
                    only_a += u64::from(*h && !g);
                    only_b += u64::from(!*h && g);
                }
            }
        }
    }
    if best.is_empty() {
        return format!("\n{a} − {b}: no seed and fold where both finished.\n");
    }
    let (m, sd) = mean_std(&best);
    let (ml, sdl) = mean_std(&last);
    format!(
        "\n**{a} − {b}**, paired ({col}): {} → **{m:+.1}** ± {sd:.1} over {} seed(s) (`last` {ml:+.1} ± {sdl:.1}); \
         image by image over {images} held-out images: {a} right where {b} is wrong on {only_a}, the reverse on \
         {only_b} (exact two-sided sign test p = {:.2e}; it counts the images' spread, not the training runs', \
         which the seeds measure).\n",
        per_seed.join(", "),
        best.len(),
        sign_test(only_a, only_b),
    )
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sign_test_matches_hand_computed_and_published_values() {
        assert_eq!(sign_test(0, 0), 1.0);
        // 0 of 5: 2 · (1/2)^5.
        assert!((sign_test(0, 5) - 0.0625).abs() < 1e-12);
        assert!((sign_test(5, 0) - 0.0625).abs() < 1e-12);
        // 1 of 4: 2 · (1 + 4) / 16.
        assert!((sign_test(1, 3) - 0.625).abs() < 1e-12);
        assert_eq!(sign_test(3, 3), 1.0);
        // 2 · Σ C(n, i) / 2^n by exact integers: 5.373e-5 for 93 against 45, 0.02353 for 69 against 44.
        assert!((sign_test(93, 45) - 5.373e-5).abs() < 1e-8, "{}", sign_test(93, 45));
        assert!((sign_test(69, 44) - 0.023534).abs() < 1e-6, "{}", sign_test(69, 44));
    }

    fn run(row: &str, seed: u64, fold: usize, top1: f64, hits: &[bool]) -> RunResult {
        let h: Vec<(String, bool)> =
            hits.iter().enumerate().map(|(i, &h)| (format!("f{fold}i{i}"), h)).collect();
        RunResult {
            row: row.into(),
            column: "fine-tuned".into(),
            seed,
            fold: Some(fold),
            top1,
            no_grasp: Some(0.0),
            last_top1: Some(top1 / 2.0),
            tta_top1: None,
            val_tta: None,
            hits: h,
            steps: 1,
            seconds: 1.0,
            dir: "d".into(),
        }
    }

    #[test]
    fn paired_leads_are_per_seed_fold_means_and_the_images_are_counted_once() {
        let runs = vec![
            run("A", 0, 0, 0.5, &[true, true]),
            run("A", 0, 1, 1.0, &[true, false]),
            run("B", 0, 0, 0.0, &[false, false]),
            run("B", 0, 1, 0.5, &[true, true]),
            // A fold B lacks is left out of the pairing.
            run("A", 0, 2, 1.0, &[true, true]),
        ];
        let t = paired(&runs, "A", "B", "fine-tuned");
        // Seed 0: (50 + 50) / 2 = +50 over the two shared folds; last: +25.
        assert!(t.contains("seed 0: +50.0 (2 folds)") && t.contains("**+50.0** ± 0.0 over 1 seed(s)"), "{t}");
        assert!(t.contains("`last` +25.0"), "{t}");
        assert!(t.contains("over 4 held-out images") && t.contains("wrong on 2, the reverse on 1"), "{t}");
        assert!(paired(&runs, "A", "C", "fine-tuned").contains("no seed and fold"));
    }

    /// A miniature runs one fold: the lead is still paired, per seed and image by image.
    #[test]
    fn one_fold_gives_paired_leads() {
        let runs = vec![
            run("A", 0, 0, 0.75, &[true, true, true, false]),
            run("B", 0, 0, 0.25, &[false, true, false, false]),
            run("A", 1, 0, 0.5, &[true, false, true, false]),
            run("B", 1, 0, 0.5, &[false, true, true, false]),
        ];
        let t = paired(&runs, "A", "B", "fine-tuned");
        assert!(
            t.contains("seed 0: +50.0 (1 fold), seed 1: +0.0 (1 fold) → **+25.0** ± 35.4 over 2 seed(s)"),
            "{t}"
        );
        assert!(t.contains("over 8 held-out images") && t.contains("wrong on 3, the reverse on 1"), "{t}");
        assert_eq!((folds(1), folds(2)), ("1 fold".to_string(), "2 folds".to_string()));
    }
}
