//! The ETA of a whole plan (an experiment's or `fit`'s jobs, which differ a hundredfold in
//! cost): each job left is its units of work (scenes, optimiser steps) times a rate in
//! seconds a unit — measured on the jobs of the same kind and network this process has run,
//! else on the same network's other training stage, else a prior for a 2-core CPU — and the
//! running job's rest at its own rate.

use gtpcl_learn::experiment::plan::JobKind;
use gtpcl_learn::experiment::JobWork;
use std::collections::HashMap;
use std::time::Instant;

type Key = (JobKind, Option<&'static str>);

/// Where a plan stands.
pub struct PlanEta {
    jobs: Vec<JobWork>,
    measured: HashMap<Key, f64>,
    /// The running job (0-based), when it runs here, its start and units done.
    current: Option<(usize, Instant, u64)>,
}

/// Seconds a unit on a 2-core CPU before anything is measured: a 1024² scene, or an optimiser
/// step of batch 8 on 128² views (scaled by the pixels of other sides).
fn prior(kind: JobKind, network: Option<&str>, size: usize) -> f64 {
    let (base, side) = match (kind, network) {
        (JobKind::Scenes, _) => (0.25, 1024.0),
        (JobKind::Pcl, _) => (0.5, 128.0),
        (_, Some("GR-ConvNet")) => (0.8, 128.0),
        (_, Some("GG-CNN")) => (0.08, 128.0),
        _ => (0.4, 128.0),
    };
    base * (size.max(1) as f64 / side).powi(2)
}

impl PlanEta {
    /// The plan's jobs, in the order they run.
    pub fn new(jobs: &[JobWork]) -> Self {
        PlanEta { jobs: jobs.to_vec(), measured: HashMap::new(), current: None }
    }

    /// Job `index` (0-based) starts, or is skipped as finished; the one before it, if it ran
    /// here, gives its kind's rate.
    pub fn start(&mut self, index: usize, skipped: bool) {
        if let Some((i, t0, _)) = self.current.take() {
            let j = &self.jobs[i];
            if j.units > 0 {
                self.measured.insert((j.kind, j.network), t0.elapsed().as_secs_f64() / j.units as f64);
            }
        }
        // Every job before this one is done, whether it ran here or was skipped.
        let before = index.min(self.jobs.len());
        self.jobs[..before].iter_mut().for_each(|j| j.finished = true);
        if let Some(j) = self.jobs.get_mut(index) {
            j.finished |= skipped;
            if !skipped {
                self.current = Some((index, Instant::now(), 0));
            }
        }
    }

    /// The running job has done `units` (its restart point, or one more).
    pub fn progress(&mut self, units: u64) {
        if let Some((_, _, done)) = &mut self.current {
            *done = units;
        }
    }

    /// The running job has done one more unit.
    pub fn step(&mut self) {
        if let Some((_, _, done)) = &mut self.current {
            *done += 1;
        }
    }

    /// Units done by the running job.
    #[cfg(test)]
    fn done(&self) -> u64 {
        self.current.map_or(0, |c| c.2)
    }

    fn rate(&self, j: &JobWork) -> f64 {
        let other = match j.kind {
            JobKind::Synth => Some(JobKind::Train),
            JobKind::Train => Some(JobKind::Synth),
            _ => None,
        };
        self.measured
            .get(&(j.kind, j.network))
            .or_else(|| other.and_then(|k| self.measured.get(&(k, j.network))))
            .copied()
            .unwrap_or_else(|| prior(j.kind, j.network, j.size))
    }

    /// Seconds left of the whole plan.
    pub fn seconds_left(&self) -> f64 {
        let mut left = 0.0;
        for (i, j) in self.jobs.iter().enumerate().filter(|(_, j)| !j.finished && j.units > 0) {
            left += match self.current {
                Some((c, t0, done)) if c == i && done > 0 => {
                    t0.elapsed().as_secs_f64() / done as f64 * j.units.saturating_sub(done) as f64
                }
                Some((c, _, done)) if c == i => self.rate(j) * j.units.saturating_sub(done) as f64,
                _ => self.rate(j) * j.units as f64,
            };
        }
        left
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(kind: JobKind, network: Option<&'static str>, units: u64) -> JobWork {
        JobWork {
            kind,
            network,
            units,
            size: if kind == JobKind::Scenes { 1024 } else { 128 },
            finished: false,
        }
    }

    #[test]
    fn priors_then_measured_rates_then_the_running_jobs_own() {
        let jobs = [
            job(JobKind::Scenes, None, 100),
            job(JobKind::Synth, Some("GT"), 200),
            job(JobKind::ZeroShot, Some("GT"), 0),
            job(JobKind::Train, Some("GT"), 100),
        ];
        let mut e = PlanEta::new(&jobs);
        // Nothing measured: 100 × 0.25 + 300 × 0.4.
        assert!((e.seconds_left() - (25.0 + 120.0)).abs() < 1e-9, "{}", e.seconds_left());
        // Scenes skipped (finished before): only the training stages are left.
        e.start(0, true);
        assert!((e.seconds_left() - 120.0).abs() < 1e-9);
        // The synthetic stage runs; its rate, once measured, is the fine-tuning's too.
        e.start(1, false);
        e.measured.insert((JobKind::Synth, Some("GT")), 0.1);
        e.current = None;
        e.jobs[1].finished = true;
        assert!((e.seconds_left() - 10.0).abs() < 1e-9, "{}", e.seconds_left());
        // A running job with units done goes at its own pace.
        e.start(3, false);
        e.progress(50);
        let left = e.seconds_left();
        assert!((0.0..1.0).contains(&left), "{left}");
        assert_eq!(e.done(), 50);
        // A finished job skipped after it: the jobs that ran before count no more.
        let mut f = PlanEta::new(&jobs);
        f.start(0, false);
        f.start(1, true);
        assert!((f.seconds_left() - 100.0 * 0.4).abs() < 0.5, "{}", f.seconds_left());
        // A kind never run and no other stage of its network: the prior.
        let gr = PlanEta::new(&[job(JobKind::Train, Some("GR-ConvNet"), 10)]);
        assert!((gr.seconds_left() - 8.0).abs() < 1e-9);
    }
}
