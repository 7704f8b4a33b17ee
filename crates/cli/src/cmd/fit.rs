//! `gtpcl fit`: the best recipe the project knows on the user's own labelled images, into
//! a folder with the model for `predict` and `serve` and a report.

use super::experiment::run_bar;
use crate::args::FitArgs;
use anyhow::{Context, Result};
use gtpcl_learn::experiment::fit::{default_recipe, fit, FitConfig, FitReport, DEFAULT_ARM, FIT_FILE};
use gtpcl_learn::experiment::recipe::Recipe;
use std::fmt::Write as _;
use std::path::PathBuf;

/// `$GTPCL_CACHE`, else `$XDG_CACHE_HOME/gtpcl`, else `~/.cache/gtpcl`.
fn default_cache() -> Result<PathBuf> {
    let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    if let Some(d) = var("GTPCL_CACHE") {
        return Ok(d);
    }
    if let Some(d) = var("XDG_CACHE_HOME") {
        return Ok(d.join("gtpcl"));
    }
    let home = var("HOME").context("no --cache, $GTPCL_CACHE, $XDG_CACHE_HOME or $HOME: give --cache DIR")?;
    Ok(home.join(".cache/gtpcl"))
}

pub fn run(a: FitArgs) -> Result<()> {
    let recipe = match &a.recipe {
        Some(f) => Recipe::load(f)?,
        None => default_recipe(),
    };
    // An arm by its name, in any case.
    let arm = match &a.network {
        Some(n) => recipe
            .arms
            .iter()
            .find(|x| x.name.eq_ignore_ascii_case(n))
            .map(|x| x.name.clone())
            .unwrap_or_else(|| n.clone()),
        // The built-in recipe's best object-disjoint arm; another recipe's first arm.
        None if recipe.arms.iter().any(|x| x.name == DEFAULT_ARM) => DEFAULT_ARM.to_string(),
        None => recipe.arms.first().map(|x| x.name.clone()).unwrap_or_default(),
    };
    let cache = match &a.cache {
        Some(c) => c.clone(),
        None => default_cache()?,
    };
    let cfg = FitConfig {
        data: a.data.clone(),
        recipe,
        arm,
        modality: a.modality,
        label_ratio: a.label_ratio,
        split_file: a.split.clone(),
        cache,
        threads: a.threads,
        level_depth: a.level.choice(),
    };
    super::warn_if_bf16_emulated(cfg.recipe.precision, gtpcl_learn::config::DeviceKind::Cpu);
    eprintln!(
        "fit {} with the {} arm of recipe `{}`; shared stages in {}",
        a.data.display(),
        cfg.arm,
        cfg.recipe.name,
        cfg.cache.display()
    );
    let mut p = run_bar();
    let r = fit(&cfg, &a.out, &mut p);
    p.run.finish();
    p.bar.finish_and_clear();
    let r = r.with_context(|| format!("fit into {} failed", a.out.display()))?;
    // With a held-out part: its worst and best images drawn, by `eval`'s own path.
    let cases = a.out.join("cases.png");
    let drawn = match (&r.config.split_file, r.run.test.is_some()) {
        (Some(split), true) => {
            eval_model(&r, &["--split".as_ref(), split.as_os_str(), "--cases".as_ref(), cases.as_os_str()])?;
            true
        }
        _ => false,
    };
    let mut md = report_markdown(&r);
    if let Some((off, d4)) = choose_tta(&r, &a.out)? {
        let _ = writeln!(
            md,
            "- test-time augmentation, measured on the validation part: off {}, d4 {} → {}",
            pct(off),
            pct(d4),
            if d4 - off >= TTA_GAIN {
                "use `--tta d4` with predict and serve (it gains ≥ 2 points here)"
            } else {
                "not worth its 8 passes here (< 2 points)"
            }
        );
    }
    if drawn {
        md.push_str("\nThe held-out images' worst (top row) and best (bottom row), scored as above:\n\n![worst and best held-out images](cases.png)\n");
    }
    let path = a.out.join("report.md");
    gtpcl_data::io::write_atomic(&path, md.as_bytes())?;
    print!("{md}");
    println!("wrote {}, {} and {}", r.model.display(), path.display(), a.out.join(FIT_FILE).display());
    Ok(())
}

/// `gtpcl eval DATA --checkpoint MODEL EXTRA…` of the fitted model, by the command's own
/// parsing and code.
fn eval_model(r: &FitReport, extra: &[&std::ffi::OsStr]) -> Result<()> {
    let mut argv: Vec<&std::ffi::OsStr> = vec![
        "gtpcl".as_ref(),
        "eval".as_ref(),
        r.config.data.as_os_str(),
        "--checkpoint".as_ref(),
        r.model.as_os_str(),
        // The fit's own files, made again when a fit resumes.
        "--force".as_ref(),
    ];
    argv.extend(extra);
    match <crate::args::Cli as clap::Parser>::try_parse_from(argv)?.command {
        crate::args::Command::Eval(e) => super::eval::run(e),
        _ => unreachable!("an eval command line"),
    }
}

/// The validation gain that makes `d4` worth its eight passes (the rule of results/tta.md).
const TTA_GAIN: f64 = 0.02;

/// The chosen checkpoint's validation top-1 without and with `d4` (by `eval`'s own path), when
/// the run has a validation part.
fn choose_tta(r: &FitReport, out: &std::path::Path) -> Result<Option<(f64, f64)>> {
    use gtpcl_data::split::Split;
    let path = r.run.dir.join("split.json");
    let text = gtpcl_data::io::read_text(&path)?;
    let split: Split =
        serde_json::from_str(&text).with_context(|| format!("{}: not a split", path.display()))?;
    if split.val.is_empty() {
        return Ok(None);
    }
    let val = out.join("validation-split.json");
    let as_test = Split { test: split.val.clone(), val: Vec::new(), ..split };
    super::write_json(&val, &as_test)?;
    let mut top1 = Vec::new();
    for tta in ["off", "d4"] {
        let json = out.join(format!("validation-tta-{tta}.json"));
        // Both passes through eval (the card's framing), not the training's validation figure,
        // whose framing is the dataset's protocol: the two must be scored alike.
        eval_model(
            r,
            &[
                "--split".as_ref(),
                val.as_os_str(),
                "--tta".as_ref(),
                tta.as_ref(),
                "--json".as_ref(),
                json.as_os_str(),
            ],
        )?;
        let v: serde_json::Value = serde_json::from_str(&gtpcl_data::io::read_text(&json)?)?;
        top1.push(
            v["top1_accuracy"].as_f64().with_context(|| format!("{}: no top1_accuracy", json.display()))?,
        );
    }
    Ok(Some((top1[0], top1[1])))
}

fn pct(x: f64) -> String {
    format!("{:.1}%", 100.0 * x)
}

/// The report: the model, what ran and what the cache gave, validation and held-out
/// accuracy, the images it got right and wrong.
fn report_markdown(r: &FitReport) -> String {
    let c = &r.card;
    let mut s = String::new();
    let _ = writeln!(s, "# gtpcl fit of {}\n", r.config.data.display());
    let _ = writeln!(
        s,
        "- model: `{}` — {} ({} parameters), {} input {}², framing {:?}{}",
        r.model.display(),
        r.config.arm,
        c.parameters,
        r.modality.name(),
        c.input_size,
        c.framing,
        if c.level_depth {
            ", the table levelled out of its depth (predict and serve level too)"
        } else {
            ""
        }
    );
    let _ = writeln!(
        s,
        "- images: {} training, {} validating (they chose the checkpoint); label share {}",
        r.run.images.0, r.run.images.1, r.config.label_ratio
    );
    let _ = writeln!(
        s,
        "- ran: {}",
        if r.ran.is_empty() { "nothing (all finished)".into() } else { r.ran.join("; ") }
    );
    if !r.reused.is_empty() {
        let _ = writeln!(s, "- reused (cache or an earlier call): {}", r.reused.join("; "));
    }
    let _ = writeln!(s, "- fine-tuning: {} steps, {:.0} s", r.run.steps, r.run.train_seconds);
    match r.run.best {
        Some((v, epoch)) => {
            let _ = writeln!(s, "- validation top-1 of the chosen checkpoint: {} (epoch {epoch})", pct(v));
        }
        None => {
            let _ = writeln!(s, "- no validation score (the last weights are the model)");
        }
    }
    match r.run.test.as_ref().and_then(|t| t.best.as_ref().map(|b| (t.images, b))) {
        Some((n, b)) => {
            let _ = writeln!(
                s,
                "- **held-out top-1: {}** of {n} images (no grasp on {}){}",
                pct(b.topk.first().copied().unwrap_or(0.0)),
                pct(b.no_grasp),
                match r.zero_shot.as_ref().and_then(|z| z.test.as_ref()) {
                    Some(z) => format!(
                        "; the synthetic stage alone: {}",
                        pct(z.last.topk.first().copied().unwrap_or(0.0))
                    ),
                    None => String::new(),
                }
            );
            let hits: Vec<&str> =
                b.images.iter().filter(|i| i.1 == Some(0)).map(|i| i.0.as_str()).take(5).collect();
            let misses: Vec<&str> =
                b.images.iter().filter(|i| i.1.is_none()).map(|i| i.0.as_str()).take(5).collect();
            let _ = writeln!(s, "- right at top-1 (first 5): {}", hits.join(", "));
            let _ = writeln!(s, "- no match in the top {} (first 5): {}", b.topk.len(), misses.join(", "));
            let split = r.config.split_file.as_deref().map_or("SPLIT".into(), |p| p.display().to_string());
            let _ = writeln!(
                s,
                "  (all of them: `gtpcl eval {} --checkpoint {} --split {split} --json eval.json`)",
                r.config.data.display(),
                r.model.display()
            );
        }
        None => {
            let _ =
                writeln!(s, "- no held-out part (give --split FILE from `gtpcl dataset split` to score one)");
        }
    }
    let _ = writeln!(
        s,
        "\nUse it: `gtpcl predict --checkpoint {} --rgb IMAGE.png …`, `gtpcl serve --checkpoint {}`.",
        r.model.display(),
        r.model.display()
    );
    s
}
