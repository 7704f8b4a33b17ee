//! The paper's experiments (SPEC preamble tables) as repeatable sweeps: each arm (a row
//! × column cell of a table) is trained with N seeds under a step budget, PCL encoders
//! are pre-trained once per (architecture, modality, η, seed) and shared by the arms
//! that use them, and the results are written as `results.md` (mean ± std over seeds),
//! `runs.json` (every run) and PNG plots. Finished runs (a `report.json` in their
//! folder) are skipped, so re-running an experiment resumes it.
//!
//! Accuracy is each run's best validation top-1 over its epochs (the usual way grasp
//! papers report), on the split of the base config.

use crate::config::{Preset, Strategy, TrainConfig};
use crate::error::{LearnError, Result};
use crate::pcl::{pretrain, PclConfig, ENCODER_FILE};
use crate::plot::{self, Chart, Series};
use crate::train::{files, train, Progress, Start, TrainReport};
use gtpcl_data::Modality;
use gtpcl_nets::gt::{Attention, FeedForward, GtConfig};
use gtpcl_nets::NetworkConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Which experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// SSA vs GSA vs GSA + PCL, dense and sparse (Table 2).
    Attention,
    /// ViT / shunted attention × plain FFN / cross-token FFL, with PCL (Table 3).
    Components,
    /// η ∈ {0.2, 0.3, 0.4, 0.5} for GT-PCL, sparse (Table 4).
    Eta,
    /// GT / GT-PCL[J] / GT-PCL × RGB / D / RGB-D, sparse (Table 5).
    Strategy,
    /// Accuracy against the annotation ratio for GT-PCL, GR-ConvNet, GG-CNN (Fig. 2).
    Ratio,
    /// Quality and angle maps of the same images without and with PCL (Fig. 3).
    Maps,
}

impl Kind {
    /// The experiment's name.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Attention => "attention",
            Kind::Components => "components",
            Kind::Eta => "eta",
            Kind::Strategy => "strategy",
            Kind::Ratio => "ratio",
            Kind::Maps => "maps",
        }
    }
}

/// Settings of an experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentConfig {
    /// Which.
    pub kind: Kind,
    /// The base training config (data, split, network preset, optimiser); each arm
    /// changes what it studies.
    pub base: TrainConfig,
    /// Seeds 0..seeds.
    pub seeds: u64,
    /// Optimiser steps per supervised run.
    pub train_steps: u64,
    /// Optimiser steps per PCL pre-training.
    pub pcl_steps: u64,
    /// Images for PCL (default: the base dataset's images, labels unused).
    pub pcl_dir: Option<PathBuf>,
    /// The sparse label ratio (0.3).
    pub sparse_ratio: f64,
}

/// One cell of the table.
#[derive(Debug, Clone)]
struct Arm {
    row: String,
    column: String,
    cfg: TrainConfig,
    /// PCL η when the arm starts from a PCL encoder, with how it uses it.
    pcl: Option<(f64, bool)>,
}

/// One finished run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// Table row.
    pub row: String,
    /// Table column.
    pub column: String,
    /// Seed.
    pub seed: u64,
    /// Best validation top-1.
    pub top1: f64,
    /// The run folder.
    pub dir: PathBuf,
}

fn gt_of(cfg: &TrainConfig) -> GtConfig {
    match &cfg.network {
        NetworkConfig::Gt(g) => g.clone(),
        _ => GtConfig::default(),
    }
}

fn with_gt(base: &TrainConfig, f: impl Fn(&mut GtConfig)) -> TrainConfig {
    let mut c = base.clone();
    let mut g = gt_of(base);
    g.in_channels = c.data.modality.channels() as i64;
    f(&mut g);
    c.network = NetworkConfig::Gt(g);
    c
}

fn with_modality(base: &TrainConfig, m: Modality) -> TrainConfig {
    let mut c = with_gt(base, |_| {});
    c.data.modality = m;
    with_gt(&c, |g| g.in_channels = m.channels() as i64)
}

fn ratio_label(r: f64) -> String {
    format!("r = {r}")
}

fn arms(e: &ExperimentConfig) -> Vec<Arm> {
    let b = &e.base;
    let sparse = |c: &TrainConfig, r: f64| {
        let mut c = c.clone();
        c.data.label_ratio = r;
        c
    };
    let arm = |row: &str, column: &str, cfg: TrainConfig, pcl: Option<(f64, bool)>| Arm {
        row: row.into(),
        column: column.into(),
        cfg,
        pcl,
    };
    let mut out = Vec::new();
    match e.kind {
        Kind::Attention => {
            for (col, r) in [("dense", 1.0), ("sparse", e.sparse_ratio)] {
                out.push(arm("SSA", col, sparse(&with_gt(b, |g| g.attention = Attention::Ssa), r), None));
                out.push(arm("GSA", col, sparse(&with_gt(b, |g| g.attention = Attention::Gsa), r), None));
                out.push(arm(
                    "GSA + PCL",
                    col,
                    sparse(&with_gt(b, |g| g.attention = Attention::Gsa), r),
                    Some((0.4, true)),
                ));
            }
        }
        Kind::Components => {
            for (att, an) in [(Attention::Vit, "ViT attention"), (Attention::Gsa, "shunted attention")] {
                for (ffl, fname) in
                    [(FeedForward::Plain, "plain FFN"), (FeedForward::CrossToken, "cross-token FFL")]
                {
                    let c = sparse(
                        &with_gt(b, |g| {
                            g.attention = att;
                            g.ffl = ffl;
                        }),
                        e.sparse_ratio,
                    );
                    out.push(arm(an, fname, c, Some((0.4, true))));
                }
            }
        }
        Kind::Eta => {
            for eta in [0.2, 0.3, 0.4, 0.5] {
                out.push(arm(
                    &format!("η = {eta}"),
                    "GT-PCL",
                    sparse(&with_gt(b, |_| {}), e.sparse_ratio),
                    Some((eta, true)),
                ));
            }
        }
        Kind::Strategy => {
            for (m, col) in [(Modality::Rgb, "RGB"), (Modality::Depth, "D"), (Modality::Rgbd, "RGB-D")] {
                let c = sparse(&with_modality(b, m), e.sparse_ratio);
                out.push(arm("GT", col, c.clone(), None));
                out.push(arm("GT-PCL[J]", col, c.clone(), Some((0.4, false))));
                out.push(arm("GT-PCL", col, c, Some((0.4, true))));
            }
        }
        Kind::Ratio => {
            for r in [1.0, 0.7, 0.5, 0.3, 0.1] {
                let ch = b.data.modality.channels() as i64;
                out.push(arm("GT-PCL", &ratio_label(r), sparse(&with_gt(b, |_| {}), r), Some((0.4, true))));
                for (p, name) in [(Preset::GrConvNet, "GR-ConvNet"), (Preset::GgCnn, "GG-CNN")] {
                    let mut c = sparse(b, r);
                    c.network = p.config(ch);
                    c.strategy = Strategy::Scratch;
                    out.push(arm(name, &ratio_label(r), c, None));
                }
            }
        }
        Kind::Maps => {
            let c = sparse(&with_gt(b, |_| {}), e.sparse_ratio);
            out.push(arm("GT", "maps", c.clone(), None));
            out.push(arm("GT-PCL", "maps", c, Some((0.4, true))));
        }
    }
    out
}

fn slug(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_alphanumeric() { c.to_ascii_lowercase() } else { '-' }).collect()
}

fn pcl_config(e: &ExperimentConfig, arm: &TrainConfig, eta: f64, seed: u64) -> PclConfig {
    let mut p = PclConfig::new(e.pcl_dir.clone().unwrap_or_else(|| arm.data.dir.clone()), arm.data.modality);
    p.format = if e.pcl_dir.is_some() { None } else { arm.data.format };
    p.jacquard_depth = arm.data.jacquard_depth;
    p.size = arm.data.size;
    p.encoder = gt_of(arm);
    p.eta = eta;
    p.optim = crate::config::OptimConfig { lr: arm.optim.lr.max(1e-4), ..arm.optim };
    p.schedule =
        crate::config::Schedule { epochs: 100_000, max_steps: Some(e.pcl_steps), ..Default::default() };
    p.seed = seed;
    p.runtime = arm.runtime;
    p
}

/// What the experiment found.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExperimentReport {
    /// The settings.
    pub config: ExperimentConfig,
    /// Every run.
    pub runs: Vec<RunResult>,
    /// The table as markdown.
    pub table: String,
}

/// Callbacks of an experiment (which run starts; each run's own progress).
pub trait ExperimentProgress: Progress {
    /// A run starts (`skipped` when it was already finished).
    fn run_start(&mut self, _what: &str, _index: usize, _total: usize, _skipped: bool) {}
}

/// A finished run is reused only when it was made with the same settings (runtime
/// aside); otherwise the output folder belongs to another experiment configuration.
fn same_config(dir: &Path, cfg: &TrainConfig) -> Result<()> {
    let path = dir.join(files::CONFIG);
    let text = std::fs::read_to_string(&path).map_err(|e| LearnError::io(&path, e))?;
    let old: TrainConfig = serde_json::from_str(&text)
        .map_err(|e| LearnError::ConfigFile { path: path.clone(), msg: e.to_string() })?;
    if (TrainConfig { runtime: cfg.runtime, ..old }) != *cfg {
        return Err(LearnError::config(
            "experiment",
            format!(
                "{} was trained with other settings (budget, network, data…); use a new --out",
                dir.display()
            ),
        ));
    }
    Ok(())
}

fn finished(dir: &Path) -> bool {
    dir.join(files::REPORT).is_file()
}

/// Runs (or resumes) an experiment into `out`.
pub fn run(
    e: &ExperimentConfig,
    out: &Path,
    progress: &mut dyn ExperimentProgress,
) -> Result<ExperimentReport> {
    if e.seeds == 0 || e.train_steps == 0 || e.pcl_steps == 0 {
        return Err(LearnError::config("experiment", "seeds, train steps and PCL steps must be at least 1"));
    }
    std::fs::create_dir_all(out).map_err(|err| LearnError::io(out, err))?;
    let json = serde_json::to_string_pretty(e).expect("serialises");
    gtpcl_data::io::write_atomic(&out.join("experiment.json"), json.as_bytes())?;
    let arms = arms(e);
    let total = arms.len() * e.seeds as usize;
    let mut runs = Vec::new();
    let mut k = 0;
    for seed in 0..e.seeds {
        for a in &arms {
            k += 1;
            let mut cfg = a.cfg.clone();
            cfg.seed = seed;
            cfg.schedule.max_steps = Some(e.train_steps);
            cfg.schedule.epochs = cfg.schedule.epochs.max(100_000);
            cfg.schedule.checkpoint_every = None;
            if let Some((eta, frozen)) = a.pcl {
                let p = pcl_config(e, &cfg, eta, seed);
                let key = format!(
                    "{}-{}-eta{eta}-seed{seed}-{:016x}",
                    p.modality.name(),
                    slug(&format!("{:?}{:?}", p.encoder.attention, p.encoder.ffl)),
                    gtpcl_data::sparse::keyed_seed(0, &serde_json::to_string(&p).expect("serialises"))
                );
                let pdir = out.join("pcl").join(key);
                let skip = finished(&pdir);
                progress.run_start(
                    &format!("PCL η {eta} for {} / {} seed {seed}", a.row, a.column),
                    k,
                    total,
                    skip,
                );
                if !skip {
                    pretrain(&p, &pdir, true, progress)?;
                }
                let enc = pdir.join(ENCODER_FILE);
                cfg.strategy =
                    if frozen { Strategy::Frozen { encoder: enc } } else { Strategy::Joint { encoder: enc } };
            }
            let dir = out
                .join("runs")
                .join(format!("{}--{}", slug(&a.row), slug(&a.column)))
                .join(format!("seed{seed}"));
            let skip = finished(&dir);
            if skip {
                same_config(&dir, &cfg)?;
            }
            progress.run_start(&format!("{} / {} seed {seed}", a.row, a.column), k, total, skip);
            if !skip {
                let start = if dir.join(files::LAST).is_file() {
                    Start::Resume
                } else {
                    Start::Fresh { force: true }
                };
                train(&cfg, &dir, start, progress)?;
            }
            let text =
                std::fs::read_to_string(dir.join(files::REPORT)).map_err(|err| LearnError::io(&dir, err))?;
            let r: TrainReport = serde_json::from_str(&text).map_err(|err| LearnError::ConfigFile {
                path: dir.join(files::REPORT),
                msg: err.to_string(),
            })?;
            runs.push(RunResult {
                row: a.row.clone(),
                column: a.column.clone(),
                seed,
                top1: r.best.map_or(0.0, |b| b.0),
                dir: dir.clone(),
            });
        }
    }
    let (rows, cols) = axes(&arms);
    let table = table_markdown(e, &runs, &rows, &cols);
    gtpcl_data::io::write_atomic(&out.join("results.md"), table.as_bytes())?;
    let report = ExperimentReport { config: e.clone(), runs, table };
    let json = serde_json::to_string_pretty(&report).expect("serialises");
    gtpcl_data::io::write_atomic(&out.join("runs.json"), json.as_bytes())?;
    if e.kind == Kind::Maps {
        let png = out.join("maps.png");
        gtpcl_data::io::save_rgb_png(&png, &maps_picture(&report.runs)?)?;
        return Ok(report);
    }
    let chart = chart(e, &report.runs, &rows, &cols);
    gtpcl_data::io::save_rgb_png(
        &out.join(format!("{}.png", e.kind.name())),
        &plot::render(&chart, 720, 420),
    )?;
    Ok(report)
}

/// Fig. 3: for up to three validation images (seed 0), the view with each model's best
/// grasp, then the quality and angle maps of GT (no PCL) and of GT-PCL, one row each.
fn maps_picture(runs: &[RunResult]) -> Result<gtpcl_data::image::RgbImage> {
    use crate::infer::Predictor;
    use gtpcl_data::viz::{colour_map, diverging, hstack, viridis, vstack};
    use gtpcl_grasp::postprocess::{decode_maps, PostprocessConfig};
    let pick = |row: &str| runs.iter().find(|r| r.row == row && r.seed == 0).map(|r| r.dir.clone());
    let (Some(plain), Some(pcl)) = (pick("GT"), pick("GT-PCL")) else {
        return Err(LearnError::config("experiment", "maps needs the GT and GT-PCL runs of seed 0"));
    };
    let ck = crate::checkpoint::load(&plain.join(files::BEST))?;
    let ds = crate::train::open_dataset(&ck.config)?;
    let split = crate::train::resolve_split(&ds, &ck.config)?;
    let idx = crate::train::positions(&ds, &split.test)?;
    let models = [
        Predictor::load(&plain.join(files::BEST), tch::Device::Cpu)?,
        Predictor::load(&pcl.join(files::BEST), tch::Device::Cpu)?,
    ];
    let post = PostprocessConfig::default();
    let pcfg = ck.config.data.pipeline(0, false);
    let mut rows = Vec::new();
    for &i in idx.iter().take(3) {
        let ex = gtpcl_data::pipeline::make_example(&ds, i, &pcfg, 0, false)?;
        let s = pcfg.size as i64;
        let x = tch::Tensor::from_slice(&ex.input).view([1, pcfg.modality.channels() as i64, s, s]);
        let mut panels = vec![ex.view.display_rgb()];
        for (k, m) in models.iter().enumerate() {
            let maps = crate::infer::output_maps(&m.forward(&x)).remove(0);
            let d = decode_maps(&maps, &post);
            let angle: Vec<f32> = d.angle.iter().map(|a| a / std::f32::consts::FRAC_PI_2).collect();
            let mut q = colour_map(&d.quality, pcfg.size, viridis);
            if let Some(best) = gtpcl_grasp::postprocess::detect_grasps(&maps, &post, 1).first() {
                let c = crate::plot::PALETTE[k];
                gtpcl_data::viz::draw_rect(&mut panels[0], &best.to_rect(), c, c);
            }
            let label = if k == 0 { "GT (BLUE)" } else { "GT-PCL (ORANGE)" };
            gtpcl_data::font::draw_text(&mut q, 3, 3, label, [255, 255, 255], 1);
            panels.push(q);
            panels.push(colour_map(&angle, pcfg.size, diverging));
        }
        rows.push(hstack(&panels, 4));
    }
    if rows.is_empty() {
        return Err(LearnError::config("experiment", "the split has no validation images for the maps"));
    }
    Ok(vstack(&rows, 4))
}

fn axes(arms: &[Arm]) -> (Vec<String>, Vec<String>) {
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
    runs.iter().filter(|r| r.row == row && r.column == col).map(|r| 100.0 * r.top1).collect()
}

fn table_markdown(e: &ExperimentConfig, runs: &[RunResult], rows: &[String], cols: &[String]) -> String {
    let b = &e.base;
    let mut s = format!(
        "# Experiment `{}`\n\nTop-1 rectangle-metric accuracy (%) on the validation split, mean ± std over {} seed(s); \
         {} training steps per run (batch {}, lr {}), {} PCL steps per encoder; data `{}`, split {}, input {}², \
         network {}.\n\n| | {} |\n|---|{}\n",
        e.kind.name(),
        e.seeds,
        e.train_steps,
        b.optim.batch_size,
        b.optim.lr,
        e.pcl_steps,
        b.data.dir.display(),
        serde_json::to_string(&b.data.split).expect("serialises"),
        b.data.size,
        match &b.network {
            NetworkConfig::Gt(g) => format!("GT (C {:?}, blocks {:?})", g.dims, g.depths),
            other => format!("{other:?}"),
        },
        cols.join(" | "),
        "---|".repeat(cols.len())
    );
    for r in rows {
        s.push_str(&format!("| {r} |"));
        for c in cols {
            let v = cell(runs, r, c);
            if v.is_empty() {
                s.push_str(" – |");
            } else {
                let (m, sd) = mean_std(&v);
                s.push_str(&format!(" {m:.1} ± {sd:.1} |"));
            }
        }
        s.push('\n');
    }
    s
}

fn chart(e: &ExperimentConfig, runs: &[RunResult], rows: &[String], cols: &[String]) -> Chart {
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
            Series { name: r.to_uppercase(), points: pts, spread: Some(sd) }
        })
        .collect();
    let x_label = if e.kind == Kind::Ratio {
        "ANNOTATION RATIO R".to_string()
    } else {
        cols.iter()
            .enumerate()
            .map(|(i, c)| format!("{}={}", i + 1, c.to_uppercase()))
            .collect::<Vec<_>>()
            .join("  ")
    };
    Chart {
        title: format!("{}: TOP-1 % (MEAN ± STD)", e.kind.name().to_uppercase()),
        x_label,
        y_label: "TOP-1 %".into(),
        series,
        y_range: Some((0.0, 100.0)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> ExperimentConfig {
        ExperimentConfig {
            kind: Kind::Strategy,
            base: TrainConfig::new("d".into()),
            seeds: 1,
            train_steps: 1,
            pcl_steps: 1,
            pcl_dir: None,
            sparse_ratio: 0.3,
        }
    }

    #[test]
    fn every_experiment_has_the_papers_arms() {
        let count = |k: Kind| arms(&ExperimentConfig { kind: k, ..base() }).len();
        assert_eq!(count(Kind::Attention), 6);
        assert_eq!(count(Kind::Components), 4);
        assert_eq!(count(Kind::Eta), 4);
        assert_eq!(count(Kind::Strategy), 9);
        assert_eq!(count(Kind::Ratio), 15);
        assert_eq!(count(Kind::Maps), 2);
        for a in arms(&base()) {
            a.cfg.validate().unwrap_or_else(|e| panic!("{} / {}: {e}", a.row, a.column));
            assert_eq!(a.cfg.data.label_ratio, 0.3);
        }
        let strat = arms(&base());
        let d = strat.iter().find(|a| a.column == "D").unwrap();
        assert_eq!(d.cfg.data.modality, Modality::Depth);
        assert!(matches!(&d.cfg.network, NetworkConfig::Gt(g) if g.in_channels == 1));
    }

    #[test]
    fn means_and_spreads() {
        assert_eq!(mean_std(&[1.0, 3.0]), (2.0, 2f64.sqrt()));
        assert_eq!(mean_std(&[5.0]), (5.0, 0.0));
    }
}
