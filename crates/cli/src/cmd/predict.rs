//! `gtpcl predict`: one image (RGB and/or depth) → grasps JSON and an overlay PNG.

use crate::args::PredictArgs;
use anyhow::{bail, Context, Result};
use gtpcl_data::io::{load_depth_png_mm, load_depth_tiff, load_rgb_png, save_rgb_png};
use gtpcl_data::{Format, Sample};
use gtpcl_grasp::postprocess::PostprocessConfig;
use gtpcl_learn::infer::Predictor;
use gtpcl_learn::pictures::prediction_sheet;
use serde::Serialize;

#[derive(Serialize)]
struct Output<'a> {
    checkpoint: String,
    network: &'a gtpcl_nets::NetworkConfig,
    modality: &'static str,
    /// Best first, source pixels; angle in radians (counter-clockwise on screen).
    grasps: &'a [gtpcl_grasp::Grasp],
}

pub fn run(a: PredictArgs) -> Result<()> {
    let device = super::train::device(a.device).resolve()?;
    let p = Predictor::load(&a.checkpoint, device).context("cannot load the checkpoint")?;
    let m = p.card.modality;
    if m.uses_rgb() && a.rgb.is_none() {
        bail!("this model takes {} input: give --rgb", m.name());
    }
    if m.uses_depth() && a.depth.is_none() {
        bail!("this model takes {} input: give --depth", m.name());
    }
    let rgb = match (&a.rgb, m.uses_rgb()) {
        (Some(path), true) => Some(load_rgb_png(path)?),
        _ => None,
    };
    let depth = match (&a.depth, m.uses_depth()) {
        (Some(path), true) => Some(match path.extension().and_then(|e| e.to_str()) {
            Some("png") | Some("PNG") => load_depth_png_mm(path, a.depth_scale)?,
            _ => load_depth_tiff(path)?,
        }),
        _ => None,
    };
    if let (Some(r), Some(d)) = (&rgb, &depth) {
        if (r.width, r.height) != (d.width, d.height) {
            bail!(
                "the RGB image is {}×{} but the depth image is {}×{}",
                r.width,
                r.height,
                d.width,
                d.height
            );
        }
    }
    let sample = Sample {
        id: "input".into(),
        object_id: None,
        format: Format::Jacquard,
        rgb,
        depth,
        mask: None,
        rects: Vec::new(),
        dropped: Vec::new(),
    };
    let post = PostprocessConfig::default();
    let pred = p.predict(&sample, &post, a.grasps.max(1))?;
    let out = Output {
        checkpoint: a.checkpoint.display().to_string(),
        network: &p.card.network,
        modality: m.name(),
        grasps: &pred.grasps,
    };
    let json = serde_json::to_string_pretty(&out)?;
    match &a.json {
        Some(path) => super::write_json(path, &out)?,
        None => println!("{json}"),
    }
    if let Some(png) = &a.png {
        save_rgb_png(png, &prediction_sheet(&pred.view, &pred.maps, &pred.view_grasps, &post))?;
        eprintln!("wrote {}", png.display());
    }
    if pred.grasps.is_empty() {
        eprintln!(
            "no grasp: no quality peak above {} at least {} px from the border",
            post.threshold, post.min_distance
        );
    }
    Ok(())
}
