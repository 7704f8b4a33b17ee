//! `gtpcl import`: a published checkpoint → a gtpcl checkpoint with its model card.

use crate::args::ImportArgs;
use anyhow::{Context, Result};
use gtpcl_learn::import::{import_checkpoint, ImportOptions};

pub fn run(a: ImportArgs) -> Result<()> {
    super::fresh_outputs([a.out.as_path()], a.force)?;
    super::make_parent(&a.out)?;
    let framing = a.framing.map(|k| k.framing());
    let opts =
        ImportOptions { modality: a.modality, input_size: a.input_size, framing, level_depth: a.level_depth };
    let r = import_checkpoint(&a.file, &a.out, &opts)
        .with_context(|| format!("cannot import {}", a.file.display()))?;
    let c = &r.card;
    let src = c.source.as_ref().expect("an imported card names its source");
    println!("imported {} ({}, sha256 {})", a.file.display(), src.format, src.sha256);
    if let Some(class) = &src.class {
        println!("  module    {class}");
    }
    println!("  network   {}", serde_json::to_string(&c.network)?);
    println!(
        "  weights   {} tensors, {} parameters (dropped: {})",
        r.tensors,
        c.parameters,
        src.dropped.len()
    );
    println!(
        "  input     {} ({} channels), {}² px, framing {:?}",
        c.modality.name(),
        c.modality.channels(),
        c.input_size,
        c.framing
    );
    if c.level_depth {
        println!("  levelled  the table levelled out of the depth, as eval, predict and serve will");
    }
    println!("  expects   {}", src.preprocessing);
    println!("wrote {}", r.out.display());
    Ok(())
}
