//! Progress bars (indicatif) for long work: count, rate and ETA.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `total` items; hidden when stderr is not a terminal.
pub fn bar(total: usize, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(total as u64);
    pb.set_style(
        ProgressStyle::with_template("{msg:>10} [{bar:30}] {pos}/{len} {per_sec} eta {eta}")
            .expect("static template is valid")
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}
