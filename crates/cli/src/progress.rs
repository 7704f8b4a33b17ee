//! Progress for long work: a bar with count, rate and ETA on a terminal, and a plain
//! line every few seconds when stderr is not one (nohup, CI, a cluster job's log), so
//! that a run in a log file can be followed too.
//!
//! The rate and the ETA are computed here (not by indicatif) so both displays show the
//! same figures: the rate counts only the work done by this process (a resumed run does
//! not inflate it), in the unit the command names (images/s, scenes/s), and the ETA
//! covers the whole run, capped by a wall-clock budget when there is one.

use gtpcl_learn::run::{EpochRow, Progress, StartRow};
use gtpcl_learn::tensorboard::EventWriter;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Seconds between plain progress lines off a terminal (`GTPCL_PROGRESS_SECONDS`
/// overrides it; 0 prints a line at every update).
pub const PLAIN_EVERY_S: f64 = 10.0;

fn plain_every() -> Duration {
    let s = std::env::var("GTPCL_PROGRESS_SECONDS")
        .ok()
        .and_then(|v| v.trim().parse::<f64>().ok())
        .filter(|s| s.is_finite() && *s >= 0.0)
        .unwrap_or(PLAIN_EVERY_S);
    Duration::from_secs_f64(s)
}

struct State {
    pos: u64,
    len: u64,
    /// Position when this process started counting (a resumed run starts above 0).
    first: u64,
    msg: String,
    prefix: String,
    last_line: Option<Instant>,
    /// Seconds left of a wall-clock budget, as of `budget_at`.
    budget: Option<(f64, Instant)>,
    /// When counting started.
    started: Instant,
}

/// A progress display over `len` steps (see the module header). Shareable across
/// threads: every method takes `&self`.
pub struct Meter {
    unit: String,
    /// Units (e.g. images) per step, for the rate.
    per_step: f64,
    bar: Option<ProgressBar>,
    /// Off a terminal: print plain lines (false: keep the figures for `summary` only).
    lines: bool,
    every: Duration,
    state: Mutex<State>,
}

/// `1h02m`, `3m05s`, `12s`.
pub fn duration(s: f64) -> String {
    if !s.is_finite() {
        return "?".into();
    }
    let s = s.max(0.0).round() as u64;
    match (s / 3600, (s / 60) % 60, s % 60) {
        (0, 0, sec) => format!("{sec}s"),
        (0, m, sec) => format!("{m}m{sec:02}s"),
        (h, m, _) => format!("{h}h{m:02}m"),
    }
}

impl Meter {
    /// A meter over `len` steps of `per_step` `unit`s each, named `what`.
    pub fn new(len: u64, what: &str, unit: &str, per_step: f64) -> Meter {
        Meter::with(len, what, unit, per_step, std::io::stderr().is_terminal(), true)
    }

    /// A meter that draws nothing on a terminal (its owner shows `summary` in its own
    /// bar) and prints plain lines off one.
    pub fn inner(len: u64, what: &str, unit: &str, per_step: f64) -> Meter {
        let terminal = std::io::stderr().is_terminal();
        Meter::with(len, what, unit, per_step, false, !terminal)
    }

    fn with(len: u64, what: &str, unit: &str, per_step: f64, terminal: bool, lines: bool) -> Meter {
        let bar = terminal.then(|| {
            let pb = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
            pb.set_style(
                ProgressStyle::with_template("{prefix:>10} [{bar:25}] {pos}/{len} {msg}")
                    .expect("static template is valid")
                    .progress_chars("=> "),
            );
            pb.set_prefix(what.to_string());
            pb
        });
        Meter {
            unit: unit.into(),
            per_step,
            bar,
            lines,
            every: plain_every(),
            state: Mutex::new(State {
                pos: 0,
                len,
                first: 0,
                msg: String::new(),
                prefix: what.into(),
                last_line: None,
                budget: None,
                started: Instant::now(),
            }),
        }
    }

    /// A meter over `len` items counted one by one (`unit` per second).
    pub fn items(len: usize, what: &str, unit: &str) -> Meter {
        Meter::new(len as u64, what, unit, 1.0)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Starts counting at `done` of `len` (a resumed run), with `per_step` units per
    /// step and an optional wall-clock budget of `budget_s` seconds left.
    pub fn restart(&self, len: u64, done: u64, budget_s: Option<f64>) {
        let mut s = self.lock();
        (s.len, s.pos, s.first) = (len.max(done), done, done);
        s.budget = budget_s.map(|b| (b, Instant::now()));
        s.started = Instant::now();
        drop(s);
        if let Some(pb) = &self.bar {
            pb.set_length(len.max(done));
            pb.set_position(done);
        }
        self.update(false);
    }

    /// The label shown before the bar (e.g. `epoch 3/40`).
    pub fn set_prefix(&self, p: String) {
        if let Some(pb) = &self.bar {
            pb.set_prefix(p.clone());
        }
        self.lock().prefix = p;
        self.update(false);
    }

    /// What follows the rate and ETA (e.g. the loss).
    pub fn set_message(&self, m: String) {
        self.lock().msg = m;
        self.update(false);
    }

    /// Moves to `pos` steps done.
    pub fn set_position(&self, pos: u64) {
        self.lock().pos = pos;
        self.update(false);
    }

    /// One more step done.
    pub fn inc(&self, n: u64) {
        self.lock().pos += n;
        self.update(false);
    }

    /// Prints `line` (to stdout) without tearing the bar.
    pub fn println(&self, line: &str) {
        match &self.bar {
            Some(pb) => pb.suspend(|| println!("{line}")),
            None => println!("{line}"),
        }
    }

    /// Ends the display; off a terminal a last line says where it got to.
    pub fn finish(&self) {
        match &self.bar {
            Some(pb) => pb.finish_and_clear(),
            None => self.update(true),
        }
    }

    /// Position and length.
    pub fn position(&self) -> (u64, u64) {
        let s = self.lock();
        (s.pos, s.len)
    }

    /// Rate (units/s) and ETA (s) as of now.
    fn figures(&self, s: &State) -> (f64, f64) {
        let t = s.started.elapsed().as_secs_f64();
        let done = s.pos.saturating_sub(s.first) as f64;
        let steps_per_s = if t > 0.0 { done / t } else { 0.0 };
        let left = s.len.saturating_sub(s.pos) as f64;
        let mut eta = if left == 0.0 {
            0.0
        } else if steps_per_s > 0.0 {
            left / steps_per_s
        } else {
            f64::INFINITY
        };
        if let Some((b, at)) = s.budget {
            eta = eta.min((b - at.elapsed().as_secs_f64()).max(0.0));
        }
        (steps_per_s * self.per_step, eta)
    }

    /// `pos/len  rate unit/s  eta …  message`.
    pub fn summary(&self) -> String {
        let s = self.lock();
        format!("{}/{}  {}", s.pos, s.len, self.tail(&s))
    }

    fn tail(&self, s: &State) -> String {
        let (rate, eta) = self.figures(s);
        let figures = format!("{rate:.1} {}/s  eta {}", self.unit, duration(eta));
        if s.msg.is_empty() {
            figures
        } else {
            format!("{figures}  {}", s.msg)
        }
    }

    fn update(&self, last: bool) {
        let mut s = self.lock();
        let tail = self.tail(&s);
        match &self.bar {
            Some(pb) => {
                pb.set_position(s.pos);
                pb.set_message(tail);
            }
            None if !self.lines => {}
            None => {
                let due = match s.last_line {
                    Some(l) => l.elapsed() >= self.every,
                    None => true,
                };
                if last || due {
                    s.last_line = Some(Instant::now());
                    eprintln!(
                        "{}: {}/{} ({:.0}%)  {tail}  [{} elapsed]",
                        s.prefix,
                        s.pos,
                        s.len,
                        100.0 * s.pos as f64 / s.len.max(1) as f64,
                        duration(s.started.elapsed().as_secs_f64())
                    );
                }
            }
        }
    }
}

/// A meter named `what` over `total` items (`unit` per second).
pub fn bar(total: usize, what: &str, unit: &str) -> Meter {
    Meter::items(total, what, unit)
}

/// Training progress (`train`, `pretrain`, each run of `experiment`): one meter over
/// the whole run (images/s, ETA to the last step or the end of the budget), the epoch
/// and the running loss beside it, and one printed line per epoch.
pub struct TrainMeter {
    what: String,
    meter: Option<Meter>,
    /// Draw only through `summary` (inside an experiment's run bar).
    inner: bool,
    total: u64,
    epochs: u64,
    loss: f64,
    n: u64,
    /// The line printed at each epoch's end (`None`: none).
    line: Option<fn(&EpochRow) -> String>,
    /// TensorBoard events, and the first error writing them.
    tensorboard: Option<EventWriter>,
    tb_error: Option<gtpcl_learn::error::LearnError>,
    step: u64,
}

impl TrainMeter {
    /// A meter named `what` that prints `line` at each epoch's end.
    pub fn new(what: &str, line: Option<fn(&EpochRow) -> String>) -> TrainMeter {
        TrainMeter {
            what: what.into(),
            meter: None,
            inner: false,
            total: 0,
            epochs: 0,
            loss: 0.0,
            n: 0,
            line,
            tensorboard: None,
            tb_error: None,
            step: 0,
        }
    }

    /// Also writes TensorBoard events into `dir` (see `gtpcl_learn::tensorboard`).
    pub fn with_tensorboard(mut self, dir: Option<&std::path::Path>) -> gtpcl_learn::error::Result<Self> {
        if let Some(d) = dir {
            self.tensorboard = Some(EventWriter::create(d)?);
        }
        Ok(self)
    }

    /// The first error writing TensorBoard events, if any (training goes on without them).
    pub fn tensorboard_error(&mut self) -> Option<gtpcl_learn::error::LearnError> {
        self.tb_error.take()
    }

    fn log(&mut self, step: u64, scalars: &[(&str, f64)]) {
        if let Some(w) = &mut self.tensorboard {
            if let Err(e) = w.scalars(step, scalars) {
                self.tb_error.get_or_insert(e);
                self.tensorboard = None;
            }
        }
    }

    /// A meter drawn inside its owner's bar (see `Meter::inner`).
    pub fn inner(what: &str) -> TrainMeter {
        TrainMeter { inner: true, ..TrainMeter::new(what, None) }
    }

    /// The figures so far (empty before the run starts).
    pub fn summary(&self) -> String {
        self.meter.as_ref().map(|m| m.summary()).unwrap_or_default()
    }

    /// Ends the display.
    pub fn finish(&mut self) {
        if let Some(m) = self.meter.take() {
            m.finish();
        }
    }
}

impl Progress for TrainMeter {
    fn training_start(&mut self, total_steps: u64, done: u64, batch: usize, budget_s: Option<f64>) {
        self.finish();
        let make = if self.inner { Meter::inner } else { Meter::new };
        let m = make(total_steps, &self.what, "img", batch as f64);
        m.restart(total_steps, done, budget_s);
        self.meter = Some(m);
        self.total = total_steps;
        self.step = done;
    }

    fn epoch_start(&mut self, epoch: u64, epochs: u64, steps: u64, _done: u64, _batch: usize) {
        // A step budget ends the run before the epoch count does: show the epochs it allows.
        self.epochs = epochs.min(self.total.div_ceil(steps.max(1)).max(epoch + 1));
        (self.loss, self.n) = (0.0, 0);
        if let Some(m) = &self.meter {
            m.set_prefix(format!("{} · epoch {}/{}", self.what, epoch + 1, self.epochs));
        }
    }

    fn step(&mut self, loss: f64) {
        if loss.is_nan() {
            // A step without a loss (a synthetic scene written): the count and the rate only.
            self.step += 1;
            if let Some(m) = &self.meter {
                m.inc(1);
            }
            return;
        }
        self.loss += loss;
        self.n += 1;
        self.step += 1;
        self.log(self.step, &[("train/loss", loss)]);
        if let Some(m) = &self.meter {
            // The message first, so the step's update shows the new loss.
            m.lock().msg = format!("loss {:.4}", self.loss / self.n as f64);
            m.inc(1);
        }
    }

    fn validating(&mut self, done: usize, total: usize) {
        if let Some(m) = &self.meter {
            m.set_message(format!("loss {:.4}  validating {done}/{total}", self.loss / self.n.max(1) as f64));
        }
    }

    fn epoch_end(&mut self, row: &EpochRow) {
        let nan = f64::NAN;
        self.log(
            row.step,
            &[
                ("epoch/train_loss", row.train_loss),
                ("val/top1", row.val_top1.unwrap_or(nan)),
                ("val/loss", row.val_loss.unwrap_or(nan)),
                ("speed/images_per_s", row.images_per_s),
            ],
        );
        if let (Some(line), Some(m)) = (self.line, &self.meter) {
            m.println(&line(row));
        }
        if self.meter.as_ref().is_some_and(|m| m.position().0 >= self.total) {
            self.finish();
        }
    }

    fn start_validated(&mut self, row: &StartRow) {
        self.log(0, &[("val/top1", row.val_top1), ("val/loss", row.val_loss.unwrap_or(f64::NAN))]);
        if self.line.is_some() {
            println!(
                "start (the weights trained from): val top-1 {:.1}% (strongest peak {:.1}%), the best to beat",
                100.0 * row.val_top1,
                100.0 * row.val_strongest_peak
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_as_a_person_would_say_them() {
        assert_eq!(duration(0.4), "0s");
        assert_eq!(duration(12.0), "12s");
        assert_eq!(duration(185.0), "3m05s");
        assert_eq!(duration(3720.0), "1h02m");
        assert_eq!(duration(f64::INFINITY), "?");
    }

    #[test]
    fn the_eta_covers_the_whole_run_and_a_budget_caps_it() {
        let m = Meter::new(100, "train", "img", 8.0);
        m.restart(100, 20, None);
        std::thread::sleep(Duration::from_millis(50));
        m.set_position(30);
        let s = m.lock();
        let (rate, eta) = m.figures(&s);
        // 10 steps in ≥ 50 ms: at most 200 steps/s, 8 images each; 70 steps left.
        assert!(rate > 0.0 && rate <= 1600.0 + 1e-9, "{rate}");
        assert!(eta >= 70.0 / 200.0 - 1e-9, "{eta}");
        drop(s);
        m.restart(100, 30, Some(0.01));
        let s = m.lock();
        assert!(m.figures(&s).1 <= 0.01);
    }
}
