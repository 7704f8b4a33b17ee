//! `gtpcl synth`: synthetic scenes, in parallel, deterministic whatever the thread count.

use crate::args::SynthArgs;
use crate::progress::bar;
use anyhow::{bail, Context, Result};
use gtpcl_data::synth::{write_scenes, SynthConfig};
use gtpcl_grasp::trial::Gripper;

/// The file that marks a folder as written by `gtpcl synth` (and holds its settings).
pub const CONFIG_FILE: &str = "synth_config.json";

pub fn run(a: SynthArgs) -> Result<()> {
    let cfg = SynthConfig {
        size: a.size,
        seed: a.seed,
        appearance: a.appearance,
        lab: a.lab_without,
        shapes: a.shapes,
        gripper: Gripper {
            max_opening_mm: a.max_opening_mm,
            friction: a.friction,
            label_clearance_mm: a.label_clearance_mm,
            ..Gripper::default()
        },
        ..SynthConfig::default()
    };
    cfg.validate()?;
    prepare_out(&a.out, a.force)?;
    super::write_json(&a.out.join(CONFIG_FILE), &serde_json::json!({ "scenes": a.scenes, "config": cfg }))?;
    let threads =
        a.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let pb = bar(a.scenes, "scenes", "scenes");
    let labels = write_scenes(&a.out, &cfg, a.scenes, threads, || pb.inc(1))
        .context("cannot write a synthetic scene")?;
    pb.finish();
    println!("wrote {} scenes ({} labels) to {}", a.scenes, labels, a.out.display());
    Ok(())
}

/// An output folder must be new or empty, or `--force` and one `gtpcl synth` wrote.
fn prepare_out(out: &std::path::Path, force: bool) -> Result<()> {
    if out.exists() {
        let non_empty = std::fs::read_dir(out)
            .with_context(|| format!("cannot read {}", out.display()))?
            .next()
            .is_some();
        if non_empty {
            if !force {
                bail!("{} is not empty; pass --force to replace it", out.display());
            }
            if !out.join(CONFIG_FILE).is_file() {
                bail!(
                    "{} was not written by `gtpcl synth` (no {CONFIG_FILE}); refusing to delete it",
                    out.display()
                );
            }
            std::fs::remove_dir_all(out).with_context(|| format!("cannot clear {}", out.display()))?;
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))
}
