//! One experiment read against another: the same arms, seeds and folds of two output
//! folders paired, seed by seed and image by image ([`against`]).

use super::{finished, read_report, scored, tables, ExperimentReport};
use crate::error::{LearnError, Result};
use std::path::Path;

/// The runs of `report` (an experiment written to `out`) paired with the runs of the same
/// arm, column, seed and fold that another experiment wrote to `baseline` (the same
/// layout: `runs/<arm>--<column>/fold<F>-seed<S>`), e.g. a recipe that changes one stage
/// against the recipe it changes. A markdown section: for each arm and column both have,
/// the lead paired on each seed and fold and image by image; the runs the baseline lacks
/// are named by their count. Errors when no run pairs.
pub fn against(report: &ExperimentReport, out: &Path, baseline: &Path) -> Result<String> {
    let mut runs = Vec::new();
    let mut missing = 0;
    for r in &report.runs {
        let Ok(rel) = r.dir.strip_prefix(out) else { continue };
        let dir = baseline.join(rel);
        if !finished(&dir) {
            missing += 1;
            continue;
        }
        let b = read_report(&dir)?;
        runs.push(r.clone());
        runs.push(scored(format!("{} (baseline)", r.row), r.column.clone(), r.seed, r.fold, &b, dir));
    }
    if runs.is_empty() {
        return Err(LearnError::config(
            "against",
            format!("{} has no finished run of this experiment's arms, seeds and folds", baseline.display()),
        ));
    }
    let mut pairs: Vec<(String, String)> = Vec::new();
    for r in runs.iter().filter(|r| !r.row.ends_with(" (baseline)")) {
        if !pairs.contains(&(r.row.clone(), r.column.clone())) {
            pairs.push((r.row.clone(), r.column.clone()));
        }
    }
    let mut text = format!(
        "\n## Against `{}`\n\nEach arm here less the same arm there, on the same seeds, folds and held-out images.\n",
        baseline.display()
    );
    for (row, col) in pairs {
        text.push_str(&tables::paired(&runs, &row, &format!("{row} (baseline)"), &col));
    }
    if missing > 0 {
        text.push_str(&format!("\n{missing} run(s) have no finished counterpart there.\n"));
    }
    Ok(text)
}
