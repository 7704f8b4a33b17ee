//! An experiment as a plan of jobs: every pre-training it needs (PCL encoders,
//! supervised pre-training on synthetic scenes) and every run of its table, each with
//! its folder and the jobs it depends on. [`super::run`] executes the plan in one
//! process; on many machines sharing a filesystem, [`write_plan`] writes it to
//! `plan.json`, [`run_job`] executes one job in any process (its dependencies first), and
//! [`collect`] writes the tables from whatever runs have finished.
//!
//! Two processes never work in the same folder: a job takes `<folder>.lock` (created
//! exclusively, holding `host pid`) before it starts, and a process that finds the lock
//! taken waits for it (then skips the job if its report appeared; a zero-shot cell, a
//! scoring pass, is redone). A lock left by a process that died on the
//! same host is taken over; one left by another host that died must be removed by hand
//! (the waiting message names it). Finished jobs are skipped and half-finished training
//! resumes from its `last` checkpoint, so a job array can be resubmitted as it is.

use super::arms::{arms, Arm};
use super::{
    check, files, finished, fold_ids, hash_of, pcl_config, recipe, result, same_config, slug, synth_config,
    train_once, zero_shot, ExperimentConfig, ExperimentProgress, ExperimentReport, RunResult, SynthPretrain,
};
use crate::config::{Strategy, TrainConfig};
use crate::error::{LearnError, Result};
use crate::pcl::{pretrain, PclConfig, ENCODER_FILE};
use gtpcl_nets::NetworkConfig;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The plan's file in the experiment folder.
pub const PLAN_FILE: &str = "plan.json";
/// The experiment's resolved settings in its folder.
pub const EXPERIMENT_FILE: &str = "experiment.json";

/// What a job does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum JobKind {
    /// Generates synthetic scenes.
    Scenes,
    /// Pre-trains a PCL encoder.
    Pcl,
    /// Supervised pre-training on synthetic scenes.
    Synth,
    /// A run of the table.
    Train,
    /// A synthetic model scored on its fold as it is (a cell of the table).
    ZeroShot,
}

/// One job of the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    /// Its number (`--run K`).
    pub index: usize,
    /// What it does.
    pub kind: JobKind,
    /// In words.
    pub what: String,
    /// Its folder.
    pub dir: PathBuf,
    /// The jobs that must finish first.
    pub depends_on: Vec<usize>,
    /// The command that runs it.
    #[serde(default)]
    pub command: String,
}

/// `plan.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The experiment's settings (also in `experiment.json`).
    pub experiment: ExperimentConfig,
    /// Every job, dependencies before the jobs that need them.
    pub jobs: Vec<Job>,
}

/// How a job runs.
pub(super) enum Step {
    Scenes(recipe::ScenesStage),
    Pcl(Box<PclConfig>),
    Synth(Box<TrainConfig>),
    Train(Box<TrainConfig>),
    ZeroShot(Box<TrainConfig>),
}

/// A job with how to run it and, for the table's runs, its cell.
pub(super) struct Planned {
    pub(super) job: Job,
    pub(super) step: Step,
    pub(super) cell: Option<(usize, u64, Option<usize>)>,
}

/// The run folder of an arm's seed and fold.
fn run_dir(out: &Path, a: &Arm, seed: u64, fold: Option<usize>) -> PathBuf {
    cell_dir(out, &a.row, &a.column, seed, fold)
}

/// The run folder of a self-training arm's teacher for `seed` and `fold`: its fine-tuned run.
fn teacher_dir(out: &Path, st: &recipe::SelfTraining, seed: u64, fold: Option<usize>) -> PathBuf {
    cell_dir(out, &st.teacher, super::arms::FINE_TUNED, seed, fold)
}

/// The run folder of a table cell's seed and fold.
fn cell_dir(out: &Path, row: &str, column: &str, seed: u64, fold: Option<usize>) -> PathBuf {
    out.join("runs").join(format!("{}--{}", slug(row), slug(column))).join(match fold {
        Some(f) => format!("fold{f}-seed{seed}"),
        None => format!("seed{seed}"),
    })
}

/// The training config of one run of an arm and the pre-training it starts from
/// (`(what, folder, step)`, in the order they must run).
fn resolve(
    e: &ExperimentConfig,
    a: &Arm,
    seed: u64,
    fold: Option<usize>,
    out: &Path,
) -> (TrainConfig, Vec<(String, PathBuf, Step)>) {
    let mut pre = Vec::new();
    let mut cfg = a.cfg.clone();
    cfg.seed = seed;
    cfg.schedule.max_steps = Some(a.steps.unwrap_or(e.train_steps));
    cfg.schedule.max_minutes = e.budget_minutes;
    cfg.schedule.epochs = cfg.schedule.epochs.max(100_000);
    cfg.schedule.checkpoint_every = None;
    if let Some(r) = e.schedule {
        r.apply(&mut cfg.optim, matches!(cfg.network, NetworkConfig::Gt(_)));
    }
    if let (Some(folds), Some(f)) = (e.folds, fold) {
        cfg.data.split = folds.split(f);
        cfg.data.split_file = None;
        cfg.data.val_fraction = Some(cfg.data.val_fraction.unwrap_or(0.2));
    }
    let shared = e.shared.as_deref().unwrap_or(out);
    if let Some((dir, stage)) = recipe::scenes_of(e) {
        let pcl_on_scenes = a.pcl.is_some() && e.pcl_dir.as_deref() == Some(dir.as_path());
        if pcl_on_scenes || a.synth {
            pre.push(("synthetic scenes".to_string(), dir, Step::Scenes(stage)));
        }
    }
    if let Some((eta, frozen)) = a.pcl {
        let p = pcl_config(e, &cfg, eta, seed);
        let key = format!(
            "{}-{}-eta{eta}-seed{seed}-{:016x}",
            p.modality.name(),
            slug(&format!("{:?}{:?}", p.encoder.attention, p.encoder.ffl)),
            hash_of(&p)
        );
        let pdir = shared.join("pcl").join(key);
        let enc = pdir.join(ENCODER_FILE);
        pre.push((
            format!("PCL η {eta} for {} / {} seed {seed}", a.row, a.column),
            pdir,
            Step::Pcl(Box::new(p)),
        ));
        cfg.strategy = if frozen {
            Strategy::Frozen { encoder: enc, start: None }
        } else {
            Strategy::Joint { encoder: enc }
        };
    }
    if let (true, Some(s)) = (a.synth, &e.synth) {
        let s = &SynthPretrain { steps: a.synth_steps.unwrap_or(s.steps), ..s.clone() };
        let sc = synth_config(s, &cfg, seed);
        let name = match &sc.network {
            NetworkConfig::Gt(_) if matches!(sc.strategy, Strategy::Frozen { .. }) => "gt-pcl",
            NetworkConfig::Gt(_) if matches!(sc.strategy, Strategy::Joint { .. }) => "gt-pcl-j",
            NetworkConfig::Gt(_) => "gt",
            NetworkConfig::GrConvNet { .. } => "gr-convnet",
            NetworkConfig::GgCnn { .. } => "gg-cnn",
        };
        let sdir = shared.join("synth").join(format!(
            "{name}-{}-seed{seed}-{:016x}",
            sc.data.modality.name(),
            hash_of(&TrainConfig {
                runtime: crate::config::Runtime { precision: sc.runtime.precision, ..Default::default() },
                ..sc.clone()
            })
        ));
        let weights = sdir.join(files::LAST);
        pre.push((
            format!("synthetic pre-training for {} seed {seed}", a.row),
            sdir,
            Step::Synth(Box::new(sc)),
        ));
        // Frozen stays frozen over its synthetic decoder; anything else (GT-PCL[J] too,
        // whose PCL start is inside the synthetic weights) fine-tunes every weight.
        cfg.strategy = match &cfg.strategy {
            Strategy::Frozen { encoder, .. } => {
                Strategy::Frozen { encoder: encoder.clone(), start: Some(weights) }
            }
            _ => Strategy::FineTune { weights },
        };
        if let Some(lr) = s.finetune_lr {
            cfg.optim.lr = lr;
        }
        if let Some(p) = s.finetune_loss_pixels {
            cfg.optim.loss_pixels = p;
        }
    }
    if let Some(st) = &a.self_training {
        cfg.data.pseudo = Some(st.pseudo(teacher_dir(out, st, seed, fold).join(files::BEST)));
    }
    (cfg, pre)
}

/// Every job of the experiment in the order one process runs them; a pre-training
/// shared by several runs is one job.
pub(super) fn plan_jobs(e: &ExperimentConfig, out: &Path) -> Result<Vec<Planned>> {
    check(e)?;
    let mut folds = fold_ids(e.folds, &e.base)?;
    if let Some(n) = e.recipe.as_ref().and_then(|r| r.data.first_folds) {
        folds.truncate(n);
    }
    let arms = arms(e);
    let mut jobs: Vec<Planned> = Vec::new();
    let mut by_dir: HashMap<PathBuf, usize> = HashMap::new();
    for seed in 0..e.seeds {
        for &fold in &folds {
            for (ai, a) in arms.iter().enumerate() {
                let (cfg, pre) = resolve(e, a, seed, fold, out);
                let mut deps = Vec::new();
                for (what, dir, step) in pre {
                    let i = match by_dir.get(&dir) {
                        Some(&i) => i,
                        None => {
                            let kind = match step {
                                Step::Scenes(_) => JobKind::Scenes,
                                Step::Pcl(_) => JobKind::Pcl,
                                _ => JobKind::Synth,
                            };
                            let index = jobs.len();
                            let job = Job {
                                index,
                                kind,
                                what,
                                dir: dir.clone(),
                                depends_on: deps.clone(),
                                command: String::new(),
                            };
                            jobs.push(Planned { job, step, cell: None });
                            by_dir.insert(dir, index);
                            index
                        }
                    };
                    deps.push(i);
                }
                let what = match fold {
                    Some(f) => format!("{} / {} fold {f} seed {seed}", a.row, a.column),
                    None => format!("{} / {} seed {seed}", a.row, a.column),
                };
                let (kind, step) = if a.zero_shot {
                    (JobKind::ZeroShot, Step::ZeroShot(Box::new(cfg)))
                } else {
                    (JobKind::Train, Step::Train(Box::new(cfg)))
                };
                if let Some(st) = &a.self_training {
                    let teacher = teacher_dir(out, st, seed, fold);
                    // The teacher's run and what it needs, so that `--run` of this job
                    // alone (a job array's task) has everything before it.
                    if let Some(&t) = by_dir.get(&teacher) {
                        for d in jobs[t].job.depends_on.clone().into_iter().chain([t]) {
                            if !deps.contains(&d) {
                                deps.push(d);
                            }
                        }
                    }
                }
                let index = jobs.len();
                let dir = run_dir(out, a, seed, fold);
                by_dir.insert(dir.clone(), index);
                let job = Job { index, kind, what, dir, depends_on: deps, command: String::new() };
                jobs.push(Planned { job, step, cell: Some((ai, seed, fold)) });
            }
        }
    }
    Ok(jobs)
}

/// What job `p` is to a progress view: its kind, network and units of work.
pub(super) fn work(p: &Planned) -> super::JobWork {
    let (network, units, size) = match &p.step {
        Step::Scenes(s) => (None, s.scenes as u64, s.size),
        Step::Pcl(c) => (Some("GT"), c.schedule.max_steps.unwrap_or(0), c.size),
        Step::Synth(c) | Step::Train(c) => {
            (Some(c.network.name()), c.schedule.max_steps.unwrap_or(0), c.data.size)
        }
        Step::ZeroShot(c) => (Some(c.network.name()), 0, c.data.size),
    };
    let finished = p.job.kind != JobKind::ZeroShot && finished(&p.job.dir);
    super::JobWork { kind: p.job.kind, network, units, size, finished }
}

/// Writes `experiment.json` into `out`, or checks that the one there holds the same
/// settings (a plan's jobs and its collection must all be of one experiment).
pub(super) fn claim(e: &ExperimentConfig, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|err| LearnError::io(out, err))?;
    let path = out.join(EXPERIMENT_FILE);
    let json = serde_json::to_string_pretty(e).expect("serialises");
    match std::fs::read_to_string(&path) {
        Ok(old) if old == json => Ok(()),
        Ok(_) => Err(LearnError::config(
            "experiment",
            format!(
                "{} holds another experiment's settings (every process of a plan needs the same flags, \
                 --threads included); use a new --out",
                path.display()
            ),
        )),
        Err(_) => Ok(gtpcl_data::io::write_atomic(&path, json.as_bytes())?),
    }
}

/// Writes `plan.json` (and `experiment.json`) into `out` without running anything;
/// `command(k)` is the command line that runs job `k`.
pub fn write_plan(e: &ExperimentConfig, out: &Path, command: &dyn Fn(usize) -> String) -> Result<Plan> {
    let jobs = plan_jobs(e, out)?;
    claim(e, out)?;
    let plan = Plan {
        experiment: e.clone(),
        jobs: jobs.into_iter().map(|p| Job { command: command(p.job.index), ..p.job }).collect(),
    };
    let json = serde_json::to_string_pretty(&plan).expect("serialises");
    gtpcl_data::io::write_atomic(&out.join(PLAN_FILE), json.as_bytes())?;
    Ok(plan)
}

/// Runs job `k` of the plan (its dependencies first, each unless finished or running
/// elsewhere, which it then waits for). Returns the jobs it ran itself.
pub fn run_job(
    e: &ExperimentConfig,
    out: &Path,
    k: usize,
    progress: &mut dyn ExperimentProgress,
) -> Result<Vec<usize>> {
    let jobs = plan_jobs(e, out)?;
    let Some(target) = jobs.get(k) else {
        return Err(LearnError::config(
            "experiment.run",
            format!("job {k}: the plan has {} jobs (0..{})", jobs.len(), jobs.len()),
        ));
    };
    claim(e, out)?;
    let mut ran = Vec::new();
    for &d in target.job.depends_on.iter().chain([&k]) {
        if execute(&jobs[d], jobs.len(), progress)? {
            ran.push(d);
        }
    }
    Ok(ran)
}

/// Runs one job under its lock; `false` when it was already finished (by anyone).
pub(super) fn execute(p: &Planned, total: usize, progress: &mut dyn ExperimentProgress) -> Result<bool> {
    let j = &p.job;
    // A zero-shot cell is a scoring pass: redone every time (its folder is not keyed
    // by the synthetic model's settings), like the rest of the table's summary.
    let skip = j.kind != JobKind::ZeroShot && finished(&j.dir);
    if j.kind != JobKind::ZeroShot {
        progress.run_start(&j.what, j.index + 1, total, skip);
    }
    if skip {
        if let Step::Train(c) | Step::Synth(c) = &p.step {
            same_config(&j.dir, c)?;
        }
        return Ok(false);
    }
    let Some(_lock) = Lock::take(&j.dir, j.kind != JobKind::ZeroShot, &j.what, progress)? else {
        return Ok(false);
    };
    match &p.step {
        Step::Scenes(s) => {
            if !finished(&j.dir) {
                recipe::make_scenes(s, &j.dir, progress)?;
            }
        }
        Step::Pcl(c) => {
            if !finished(&j.dir) {
                pretrain(c, &j.dir, true, progress)?;
            }
        }
        Step::Synth(c) | Step::Train(c) => {
            train_once(c, &j.dir, progress)?;
        }
        Step::ZeroShot(c) => {
            zero_shot(c, &j.dir)?;
        }
    }
    Ok(true)
}

/// The table from the runs that have finished in `out`: `results.md`, `runs.json` and
/// the PNG, with how many of the table's runs are still missing.
pub fn collect(e: &ExperimentConfig, out: &Path) -> Result<(ExperimentReport, usize)> {
    let jobs = plan_jobs(e, out)?;
    claim(e, out)?;
    collect_jobs(e, out, &jobs)
}

pub(super) fn collect_jobs(
    e: &ExperimentConfig,
    out: &Path,
    jobs: &[Planned],
) -> Result<(ExperimentReport, usize)> {
    let arms = arms(e);
    let mut runs: Vec<RunResult> = Vec::new();
    let mut missing = 0;
    for p in jobs {
        let Some((ai, seed, fold)) = p.cell else { continue };
        if !finished(&p.job.dir) {
            missing += 1;
            continue;
        }
        let r = super::read_report(&p.job.dir)?;
        runs.push(result(&arms[ai], seed, fold, &r, p.job.dir.clone()));
    }
    Ok((super::write_tables(e, out, runs)?, missing))
}

/// An exclusive lock on a job's folder (the file and the `host pid` line it holds),
/// removed when dropped if it is still ours.
struct Lock(PathBuf, String);

impl Drop for Lock {
    fn drop(&mut self) {
        if std::fs::read_to_string(&self.0).is_ok_and(|h| h == self.1) {
            let _ = std::fs::remove_file(&self.0);
        }
    }
}

fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .or_else(|_| std::env::var("HOSTNAME"))
        .unwrap_or_else(|_| "unknown-host".into())
}

impl Lock {
    /// Takes `<dir>.lock`, waiting while another live process holds it. `None` when the
    /// job finished meanwhile (and `skip_finished`).
    fn take(
        dir: &Path,
        skip_finished: bool,
        what: &str,
        progress: &mut dyn ExperimentProgress,
    ) -> Result<Option<Lock>> {
        let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let path = dir.with_file_name(format!("{name}.lock"));
        let parent = path.parent().unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent).map_err(|err| LearnError::io(parent, err))?;
        let me = format!("{} {}", host(), std::process::id());
        let mut told = false;
        loop {
            if skip_finished && finished(dir) {
                return Ok(None);
            }
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    let lock = Lock(path.clone(), me.clone());
                    if let Err(err) = f.write_all(me.as_bytes()).and_then(|_| f.sync_all()) {
                        let _ = std::fs::remove_file(&path);
                        return Err(LearnError::io(&path, err));
                    }
                    return Ok(Some(lock));
                }
                Err(err) if err.kind() == std::io::ErrorKind::AlreadyExists => {
                    let holder = std::fs::read_to_string(&path).unwrap_or_default();
                    if stale(&holder, &path) {
                        // Removed only if it still holds what was judged stale: another
                        // process may have taken it over meanwhile.
                        if std::fs::read_to_string(&path).is_ok_and(|h| h == holder) {
                            let _ = std::fs::remove_file(&path);
                        }
                        continue;
                    }
                    if !told {
                        progress.waiting(what, &holder, &path);
                        told = true;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(500));
                }
                Err(err) => return Err(LearnError::io(&path, err)),
            }
        }
    }
}

/// Whether a lock's holder (`host pid`) is a process of this host that has ended (judged
/// only where `/proc` tells), or the lock has stayed empty for a minute (its writer died
/// between creating and writing it).
fn stale(holder: &str, path: &Path) -> bool {
    if !Path::new("/proc/self").exists() {
        return false;
    }
    let mut it = holder.split_whitespace();
    match (it.next(), it.next().and_then(|p| p.parse::<u32>().ok())) {
        (Some(h), Some(pid)) => h == host() && !Path::new(&format!("/proc/{pid}")).exists(),
        _ if holder.is_empty() => std::fs::metadata(path)
            .and_then(|m| m.modified())
            .is_ok_and(|t| t.elapsed().is_ok_and(|d| d.as_secs() > 60)),
        // Not ours to judge.
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lock_of_a_dead_process_on_this_host_is_stale() {
        let t = tempfile::tempdir().unwrap();
        let p = t.path().join("x.lock");
        std::fs::write(&p, "").unwrap();
        assert!(!stale(&format!("{} {}", host(), std::process::id()), &p));
        assert!(stale(&format!("{} {}", host(), u32::MAX - 1), &p));
        assert!(!stale("another-host 1", &p));
        assert!(!stale("", &p), "an empty lock just created is being written");
    }

    #[test]
    fn a_held_lock_is_exclusive_and_released_on_drop() {
        struct Quiet;
        impl crate::run::Progress for Quiet {}
        impl ExperimentProgress for Quiet {}
        let t = tempfile::tempdir().unwrap();
        let dir = t.path().join("run");
        let a = Lock::take(&dir, true, "a", &mut Quiet).unwrap().unwrap();
        assert!(t.path().join("run.lock").is_file());
        // Another take would wait: the report appearing ends the wait without a lock.
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(files::REPORT), "{}").unwrap();
        assert!(Lock::take(&dir, true, "b", &mut Quiet).unwrap().is_none());
        // A lock that is no longer ours (taken over) is left alone on drop.
        std::fs::write(t.path().join("run.lock"), "other-host 7").unwrap();
        drop(a);
        assert_eq!(std::fs::read_to_string(t.path().join("run.lock")).unwrap(), "other-host 7");
    }
}
