//! Writes the seed corpora: `gtpcl-fuzz-seeds [--out fuzz/corpus] [--shared ../shared/data]`
//! puts each target's seeds into `OUT/<target>/` (existing files are kept, so a corpus
//! grown by fuzzing survives a rerun).
#![allow(clippy::print_stdout, clippy::print_stderr)] // a binary reports what it wrote
use anyhow::{bail, Context, Result};
use std::path::PathBuf;

fn main() -> Result<()> {
    let mut out = PathBuf::from("fuzz/corpus");
    let mut shared: Option<PathBuf> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--out" => out = value()?.into(),
            "--shared" => shared = Some(value()?.into()),
            _ => bail!("unknown argument `{a}`; usage: gtpcl-fuzz-seeds [--out DIR] [--shared DIR]"),
        }
    }
    if let Some(s) = &shared {
        if !s.is_dir() {
            bail!("--shared {}: not a folder", s.display());
        }
    }
    let seeds = gtpcl_fuzzing::seeds::seeds(shared.as_deref())?;
    for s in &seeds {
        let dir = out.join(s.target.name());
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        gtpcl_data::io::write_atomic(&dir.join(&s.name), &s.bytes)?;
    }
    println!("{} seeds for {} targets in {}", seeds.len(), gtpcl_fuzzing::Target::ALL.len(), out.display());
    Ok(())
}
