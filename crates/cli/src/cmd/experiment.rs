//! `gtpcl pretrain` (PCL) and `gtpcl experiment` (the paper's sweeps).

use crate::args::{ExperimentArgs, LossPixelsArg, PretrainArgs, ProbeArgs};
use crate::progress::TrainMeter;
use anyhow::{bail, Context, Result};
use gtpcl_learn::config::TrainConfig;
use gtpcl_learn::experiment::{ExperimentConfig, ExperimentProgress, Folds, SynthPretrain};
use gtpcl_learn::pcl::{pretrain as pcl_pretrain, PclConfig};
use gtpcl_learn::run::{EpochRow, Progress};
use gtpcl_nets::NetworkConfig;
use indicatif::{ProgressBar, ProgressStyle};

/// The line printed at the end of each PCL epoch.
fn pcl_line(row: &EpochRow) -> String {
    format!(
        "epoch {:>3}  step {:>6}  PCL loss {:.4}  {:.1} img/s",
        row.epoch + 1,
        row.step,
        row.train_loss,
        row.images_per_s
    )
}

pub fn pretrain(a: PretrainArgs) -> Result<()> {
    let m = a.modality;
    let mut c = PclConfig::new(a.dir.clone(), m);
    c.split_file = a.split_file.clone();
    c.encoder = match a.network.config(m.channels() as i64) {
        NetworkConfig::Gt(g) => g,
        _ => bail!("PCL pre-trains the GT encoder: use --network gt, gt-small or gt-ssa"),
    };
    c.size = a.size;
    c.eta = a.eta;
    c.tau = a.tau;
    c.schedule.epochs = a.epochs;
    c.schedule.max_steps = a.max_steps;
    c.optim.batch_size = a.batch_size;
    c.optim.lr = a.lr;
    c.seed = a.seed;
    c.runtime.threads = a.threads;
    c.runtime.device = a.device;
    if let Some(p) = a.precision {
        c.runtime.precision = p;
    }
    super::warn_if_bf16_emulated(c.runtime.precision, c.runtime.device);
    let mut meter = TrainMeter::new("PCL", Some(pcl_line))
        .with_tensorboard(a.tensorboard.as_deref())
        .context("--tensorboard")?;
    let r = pcl_pretrain(&c, &a.out, a.force, &mut meter);
    meter.finish();
    let r = r.with_context(|| format!("PCL in {} failed", a.out.display()))?;
    if let Some(e) = meter.tensorboard_error() {
        eprintln!("warning: TensorBoard events stopped: {e}");
    }
    println!(
        "done: {} images, {} steps, {:.0} s; loss {:.4} → {:.4}; {:.2} positives per matched cell; encoder in {}",
        r.images,
        r.steps,
        r.seconds,
        r.loss.0,
        r.loss.1,
        r.positives_per_cell,
        r.encoder.display()
    );
    Ok(())
}

/// The experiment's bar over its runs, with the current run's own progress (steps,
/// images/s, its ETA, loss) and the whole plan's ETA in the bar's message; off a terminal,
/// a plain line per run with the plan's ETA, and the run's plain progress lines.
pub(super) struct RunBar {
    pub(super) bar: ProgressBar,
    started: std::time::Instant,
    what: String,
    pub(super) run: TrainMeter,
    terminal: bool,
    /// The whole plan's estimate, once the plan is known.
    eta: Option<crate::eta::PlanEta>,
}

impl RunBar {
    fn show(&self) {
        if self.terminal {
            self.bar.set_message(format!("{}  {}{}", self.what, self.run.summary(), self.all_left()));
        }
    }

    /// `  · all: about 12m left` when the plan is known.
    fn all_left(&self) -> String {
        self.eta.as_ref().map_or(String::new(), |e| {
            format!("  · all: about {} left", crate::progress::duration(e.seconds_left()))
        })
    }
}

impl Progress for RunBar {
    fn training_start(&mut self, total_steps: u64, done: u64, batch: usize, budget_s: Option<f64>) {
        self.run.training_start(total_steps, done, batch, budget_s);
        if let Some(e) = &mut self.eta {
            e.progress(done);
        }
        self.show();
    }
    fn epoch_start(&mut self, epoch: u64, epochs: u64, steps: u64, done: u64, batch: usize) {
        self.run.epoch_start(epoch, epochs, steps, done, batch);
    }
    fn step(&mut self, loss: f64) {
        self.run.step(loss);
        if let Some(e) = &mut self.eta {
            e.step();
        }
        self.show();
    }
    fn validating(&mut self, done: usize, total: usize) {
        self.run.validating(done, total);
        self.show();
    }
    fn epoch_end(&mut self, row: &EpochRow) {
        self.run.epoch_end(row);
    }
}

impl ExperimentProgress for RunBar {
    fn plan(&mut self, jobs: &[gtpcl_learn::experiment::JobWork]) {
        self.eta = Some(crate::eta::PlanEta::new(jobs));
    }

    fn run_start(&mut self, what: &str, index: usize, total: usize, skipped: bool) {
        if let Some(e) = &mut self.eta {
            e.start(index.saturating_sub(1), skipped);
        }
        self.run.finish();
        self.run = TrainMeter::inner(what);
        self.what = format!("{}{what}", if skipped { "done: " } else { "" });
        self.bar.set_length(total as u64);
        self.bar.set_position(index.saturating_sub(1) as u64);
        self.bar.set_message(self.what.clone());
        if !self.terminal {
            // No bar off a terminal (nohup, CI, a cluster job): one plain line per run.
            let t = self.started.elapsed().as_secs_f64();
            eprintln!(
                "run {index}/{total} at {}: {}{what}{}",
                crate::progress::duration(t),
                if skipped { "already done: " } else { "" },
                self.all_left()
            );
        }
    }

    fn waiting(&mut self, what: &str, holder: &str, lock: &std::path::Path) {
        self.bar.suspend(|| {
            eprintln!(
                "waiting for {what}: another process runs it ({holder}); if that process is gone, \
                 remove {}",
                lock.display()
            )
        });
    }
}

/// The base training config of a GT study: data, modality, the GT preset and view side.
fn gt_base(
    dir: &std::path::Path,
    m: gtpcl_data::Modality,
    network: gtpcl_learn::config::Preset,
    size: usize,
    why: &str,
) -> Result<TrainConfig> {
    let mut base = TrainConfig::new(dir.to_path_buf());
    base.data.modality = m;
    base.network = network.config(m.channels() as i64);
    if !matches!(base.network, NetworkConfig::Gt(_)) {
        bail!("{why}: use --network gt, gt-small or gt-ssa");
    }
    base.data.size = size;
    Ok(base)
}

fn parse_folds(s: &str) -> Result<Folds> {
    match s {
        // CBRGD's object id is its scene: leave-one-scene-out is the same protocol there.
        "leave-one-object-out" | "leave-one-scene-out" | "loo" => Ok(Folds::LeaveOneObjectOut),
        "leave-one-folder-out" => Ok(Folds::LeaveOneFolderOut),
        n => match n.parse::<usize>() {
            Ok(k) if k >= 2 => Ok(Folds::KFold { folds: k }),
            _ => bail!("--folds {n}: expected `leave-one-object-out`, `leave-one-scene-out`, `leave-one-folder-out` or a number of folds ≥ 2"),
        },
    }
}

pub(super) fn run_bar() -> RunBar {
    let bar = ProgressBar::new(1);
    bar.set_style(
        ProgressStyle::with_template("runs [{bar:25}] {pos}/{len}  {elapsed} eta {eta}  {msg}")
            .expect("static template is valid")
            .progress_chars("=> "),
    );
    let terminal = std::io::IsTerminal::is_terminal(&std::io::stderr());
    if !terminal {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    RunBar {
        bar,
        started: std::time::Instant::now(),
        what: String::new(),
        run: TrainMeter::inner(""),
        terminal,
        eta: None,
    }
}

/// The experiment of a recipe file (scaled down with --miniature).
fn from_recipe(a: &ExperimentArgs, file: &std::path::Path) -> Result<ExperimentConfig> {
    let mut r = gtpcl_learn::experiment::recipe::Recipe::load(file)?;
    if a.miniature {
        r = r.miniature();
    }
    let mut e = r.experiment(a.shared.as_deref().unwrap_or(&a.out));
    e.base.runtime.threads = a.threads;
    super::warn_if_bf16_emulated(e.base.runtime.precision, e.base.runtime.device);
    Ok(e)
}

pub fn run(a: ExperimentArgs) -> Result<()> {
    let e = match (&a.config, a.name, &a.dir) {
        (Some(file), _, _) => from_recipe(&a, file)?,
        (None, Some(kind), Some(dir)) => from_flags(&a, kind, dir)?,
        _ => bail!("give an experiment's name and dataset folder, or --config RECIPE"),
    };
    let kind = e.kind;
    use gtpcl_learn::experiment::plan;
    let failed = || format!("experiment {} in {} failed", kind.name(), a.out.display());
    if let Some(file) = &a.plan {
        let mut args: Vec<String> = std::env::args_os().map(|a| a.to_string_lossy().into_owned()).collect();
        if let Ok(exe) = std::env::current_exe() {
            args[0] = exe.to_string_lossy().into_owned();
        }
        let cwd = std::env::current_dir().context("cannot read the working directory")?;
        let cd = format!("cd {} && ", quote(&cwd.to_string_lossy()));
        let p = plan::write_plan(&e, &a.out, &|k| format!("{cd}{}", job_command(&args, k)))
            .with_context(failed)?;
        let json = serde_json::to_string_pretty(&p).expect("serialises");
        gtpcl_data::io::write_atomic(file, json.as_bytes())
            .with_context(|| format!("cannot write {}", file.display()))?;
        let runs = p.jobs.iter().filter(|j| matches!(j.kind, plan::JobKind::Train | plan::JobKind::ZeroShot));
        println!(
            "wrote {} ({} jobs: {} runs of the table and {} pre-trainings they share); run each with its \
             `command` (--run K), then --collect",
            file.display(),
            p.jobs.len(),
            runs.clone().count(),
            p.jobs.len() - runs.count()
        );
        return Ok(());
    }
    let mut p = run_bar();
    if let Some(k) = a.run {
        let ran = plan::run_job(&e, &a.out, k, &mut p).with_context(failed)?;
        p.run.finish();
        p.bar.finish_and_clear();
        println!("job {k}: ran {} job(s) {ran:?} (the others were finished)", ran.len());
        return Ok(());
    }
    let (mut r, missing) = if a.collect {
        plan::collect(&e, &a.out).with_context(failed)?
    } else {
        (gtpcl_learn::experiment::run(&e, &a.out, &mut p).with_context(failed)?, 0)
    };
    p.run.finish();
    p.bar.finish_and_clear();
    if let Some(b) = &a.against {
        r.table.push_str(&gtpcl_learn::experiment::against(&r, &a.out, b).context("--against")?);
        gtpcl_data::io::write_atomic(&a.out.join("results.md"), r.table.as_bytes())?;
    }
    println!("{}", r.table);
    if missing > 0 {
        println!("{missing} run(s) of the table have not finished yet");
    }
    println!("wrote {}/results.md, runs.json and {}.png", a.out.display(), kind.name());
    Ok(())
}

/// The experiment of the flags.
fn from_flags(
    a: &ExperimentArgs,
    kind: gtpcl_learn::experiment::Kind,
    dir: &std::path::Path,
) -> Result<ExperimentConfig> {
    let folds = a.folds.as_deref().map(parse_folds).transpose()?;
    let mut base = gt_base(dir, a.modality, a.network, a.size, "the experiments vary GT")?;
    base.data.split = super::split_kind(a.split, a.test_fraction, 5, 0, 0);
    base.optim.batch_size = a.batch_size;
    base.optim.lr = a.lr;
    base.runtime.threads = a.threads;
    base.data.regrad = a.regrad.apply(base.data.regrad.clone());
    if let Some(p) = a.loss_pixels {
        base.optim.loss_pixels = p.pixels();
    }
    if let Some(p) = a.precision {
        base.runtime.precision = p;
    }
    super::warn_if_bf16_emulated(base.runtime.precision, base.runtime.device);
    if folds.is_some() {
        base.data.val_fraction = Some(a.val_fraction);
    }
    Ok(ExperimentConfig {
        kind,
        base,
        seeds: a.seeds,
        train_steps: a.budget_steps,
        pcl_steps: a.pcl_steps,
        pcl_dir: a.pcl_data.clone(),
        sparse_ratio: a.sparse_ratio,
        folds,
        budget_minutes: a.budget_minutes,
        synth: a.synth_data.clone().map(|dir| SynthPretrain {
            dir,
            steps: a.synth_steps,
            minutes: a.synth_minutes,
            finetune_lr: a.finetune_lr,
            finetune_loss_pixels: a.finetune_loss_pixels.map(LossPixelsArg::pixels),
        }),
        schedule: a.schedule,
        recipe: None,
        shared: None,
    })
}

/// This process's command line (the binary by its absolute path) with `--plan FILE`
/// replaced by `--run K`, quoted for a POSIX shell; run from the plan's working folder.
fn job_command(args: &[String], k: usize) -> String {
    let mut out = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if a == "--plan" {
            it.next();
        } else if !a.starts_with("--plan=") {
            out.push(quote(a));
        }
    }
    out.push(format!("--run {k}"));
    out.join(" ")
}

fn quote(a: &str) -> String {
    let plain = !a.is_empty() && a.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c));
    if plain {
        a.to_string()
    } else {
        format!("'{}'", a.replace('\'', "'\\''"))
    }
}

pub fn probe(a: ProbeArgs) -> Result<()> {
    use gtpcl_learn::probe::{run_probe, Features, ProbeConfig, ProbeSet};
    let mut base = gt_base(&a.dir, a.modality, a.network, a.size, "the probes read GT's encoder")?;
    base.data.label_ratio = a.label_ratio;
    base.seed = a.seed;
    base.runtime.threads = a.threads;
    let mut sets = vec![
        ProbeSet { label: "pixels".into(), features: Features::Pixels },
        ProbeSet { label: "random".into(), features: Features::Random },
    ];
    for e in &a.encoders {
        let Some((name, file)) = e.split_once('=') else {
            bail!("--encoder {e}: expected NAME=FILE");
        };
        if sets.iter().any(|s| s.label == name) {
            bail!("--encoder {e}: the name `{name}` is used twice");
        }
        sets.push(ProbeSet { label: name.into(), features: Features::Encoder { path: file.into() } });
    }
    let cfg = ProbeConfig { base, folds: Some(parse_folds(&a.folds)?), sets, ridge: a.ridge };
    let mut p = run_bar();
    let r = run_probe(&cfg, &a.out, a.force, &mut p)
        .with_context(|| format!("probe in {} failed", a.out.display()))?;
    p.run.finish();
    p.bar.finish_and_clear();
    println!("{}", r.table);
    println!("wrote {}/probe.md, probe.json and probe.png", a.out.display());
    Ok(())
}
