//! `gtpcl predict`: one image (RGB and/or depth) → grasps JSON and an overlay PNG, by
//! the same code path as the HTTP service (`gtpcl_infer::request::detect`), on libtorch or
//! on ONNX Runtime (an `.onnx` model).

use crate::args::PredictArgs;
use anyhow::{Context, Result};
use gtpcl_data::io::{read_bytes, save_rgb_png};
use gtpcl_grasp::camera::Intrinsics;
use gtpcl_grasp::frames::CameraPose;
use gtpcl_grasp::postprocess::PostprocessConfig;
use gtpcl_infer::request::{detect, DetectOptions, DetectedGrasp};
use gtpcl_picture::sheets::{prediction_sheet, sample_display, source_overlay};
use serde::Serialize;

#[derive(Serialize)]
struct Output<'a> {
    checkpoint: String,
    /// The engine that ran it (`libtorch`, `onnxruntime`).
    engine: &'static str,
    network: &'a serde_json::Value,
    modality: &'static str,
    /// The square of the image the network saw, source pixels.
    window: gtpcl_data::Window,
    /// How it was chosen, in words.
    framing: String,
    /// What each number of a grasp is measured in.
    units: serde_json::Value,
    /// Best first, source pixels; angle in radians (counter-clockwise on screen).
    grasps: &'a [DetectedGrasp],
}

/// The units of a grasp's fields, written into predict's JSON beside them.
fn units() -> serde_json::Value {
    serde_json::json!({
        "x_px": "pixels of the source image, column (right)",
        "y_px": "pixels of the source image, row (down)",
        "angle_rad": "radians, counter-clockwise on screen, in [-pi/2, pi/2)",
        "opening_px": "pixels (gripper opening along the angle)",
        "jaw_px": "pixels (jaw size across it)",
        "quality": "network quality in [0, 1], after smoothing",
        "pose": "position_m, width_m, jaw_m in metres and orientation a unit quaternion [x, y, z, w], in the camera frame (with --intrinsics and depth)",
        "base_pose": "the same in the robot's base frame (with --camera-pose)",
    })
}

pub fn run(a: PredictArgs) -> Result<()> {
    super::fresh_outputs([&a.json, &a.png].into_iter().flatten().map(|p| p.as_path()), a.overwrite.force)?;
    let mut p = super::load_detector(&a.checkpoint, &a.compute, None)?;
    p.frame = a.frame.resolve(p.card(), false)?;
    p.tta = a.frame.tta;
    if let Some(dir) = &a.dataset {
        return predict_folder(&mut p, dir, &a);
    }
    let rgb = a.rgb.as_ref().map(|f| read_bytes(f)).transpose()?;
    let depth = a.depth.as_ref().map(|f| read_bytes(f)).transpose()?;
    let intrinsics = match a.intrinsics.as_deref() {
        Some([fx, fy, cx, cy]) => Some(Intrinsics { fx: *fx, fy: *fy, cx: *cx, cy: *cy }),
        Some(_) => anyhow::bail!("--intrinsics takes four numbers: fx,fy,cx,cy"),
        None => None,
    };
    let extrinsics = match &a.camera_pose {
        Some(f) => {
            let text = gtpcl_data::io::read_text(f)?;
            // Its checks (a rotation, a unit quaternion) are detect's, which names the part.
            let pose: CameraPose =
                serde_json::from_str(&text).with_context(|| format!("{}: not a camera pose", f.display()))?;
            Some(pose)
        }
        None => None,
    };
    let opts = DetectOptions {
        grasps: a.grasps,
        intrinsics,
        extrinsics,
        approach_m: a.approach_distance,
        depth_scale: a.depth_scale,
        max_opening_mm: a.max_opening_mm,
        ..Default::default()
    };
    let d = detect(&mut p, rgb.as_deref(), depth.as_deref(), &opts).map_err(|e| {
        let file = match e.error.field.split('.').next().unwrap_or("") {
            "rgb" => a.rgb.as_ref(),
            "depth" => a.depth.as_ref(),
            "extrinsics" => a.camera_pose.as_ref(),
            _ => None,
        }
        .map(|f| format!(" ({})", f.display()));
        let flag = match e.error.field.split('.').next().unwrap_or("") {
            "extrinsics" => "camera-pose".to_string(),
            // The cap is refused for want of the camera, which is what to give.
            "max_opening_mm" if opts.intrinsics.is_none() => "intrinsics".to_string(),
            f => f.replace('_', "-"),
        };
        anyhow::anyhow!("{e}{}; give --{flag}", file.unwrap_or_default())
    })?;
    let out = Output {
        checkpoint: a.checkpoint.display().to_string(),
        engine: p.engine.name(),
        network: &p.card().network,
        modality: p.card().modality.name(),
        window: d.window,
        framing: p.frame.describe(p.card().input_size),
        units: units(),
        grasps: &d.grasps,
    };
    match &a.json {
        Some(path) => {
            super::make_parent(path)?;
            super::write_json(path, &out)?
        }
        None => println!("{}", serde_json::to_string_pretty(&out)?),
    }
    let w = d.window;
    eprintln!(
        "the network saw {}: columns {:.0}..{:.0}, rows {:.0}..{:.0} of the {}×{} image, as {}²",
        p.frame.describe(p.card().input_size),
        w.left_px,
        w.left_px + w.side_px,
        w.top_px,
        w.top_px + w.side_px,
        d.image_size.0,
        d.image_size.1,
        p.card().input_size
    );
    let post = PostprocessConfig::default();
    if let Some(png) = &a.png {
        let pr = &d.prediction;
        let sheet = match sample_display(&d.sample) {
            Some(src) => source_overlay(&src, &pr.view, &pr.maps, &pr.grasps, &post),
            None => prediction_sheet(&pr.view, &pr.maps, &pr.view_grasps, &post),
        };
        super::make_parent(png)?;
        save_rgb_png(png, &sheet)?;
        eprintln!("wrote {}", png.display());
    }
    if d.grasps.is_empty() {
        eprintln!(
            "no grasp: no quality peak above {} at least {} px from the border",
            post.threshold, post.min_distance
        );
    } else if d.grasps.len() < a.grasps {
        eprintln!(
            "{} of the {} grasps asked for: the quality map has only {} peaks above {} (at least {} px apart and from the border)",
            d.grasps.len(),
            a.grasps,
            d.grasps.len(),
            post.threshold,
            post.min_distance
        );
    }
    Ok(())
}

/// `predict --dataset DIR`: every image of the folder through the same detector, the grasps
/// (source pixels, best first) written as `{id: [grasps]}` — `eval`'s predictions format.
fn predict_folder(p: &mut gtpcl_infer::Detector, dir: &std::path::Path, a: &PredictArgs) -> Result<()> {
    use gtpcl_data::{Dataset, ScanOptions};
    let Some(out) = &a.json else {
        anyhow::bail!(
            "--dataset needs --json FILE for the predictions (`eval DIR --predictions FILE` scores them)"
        );
    };
    if a.max_opening_mm.is_some() {
        anyhow::bail!(
            "--max-opening-mm needs each image's scale (--intrinsics and depth), which --dataset has not; `eval DIR --predictions FILE --max-opening-mm MM` applies it to synthetic scenes"
        );
    }
    let ds = Dataset::open(dir, ScanOptions::default())
        .with_context(|| format!("cannot open dataset {}", dir.display()))?;
    // Labels are not needed (an unlabelled folder is fine) and do not move the window: the
    // network sees what it would see of the image alone.
    let opts = gtpcl_data::LoadOptions::for_modality(p.card().modality, gtpcl_data::Labels::Optional);
    let post = PostprocessConfig::default();
    eprintln!("{} images; the network sees {}", ds.samples.len(), p.frame.describe(p.card().input_size));
    let pb = crate::progress::bar(ds.samples.len(), "predicting", "images");
    let mut all = std::collections::BTreeMap::new();
    let (mut empty, mut labelled) = (0, 0);
    for i in 0..ds.samples.len() {
        let sample = ds.load(i, &opts)?;
        labelled += usize::from(!sample.rects.is_empty());
        let pr = p
            .predict(&sample, &post, a.grasps)
            .with_context(|| format!("{}: image {}", dir.display(), sample.id))?;
        empty += usize::from(pr.grasps.is_empty());
        all.insert(sample.id.clone(), pr.grasps);
        pb.inc(1);
    }
    pb.finish();
    super::make_parent(out)?;
    super::write_json(out, &all)?;
    eprintln!(
        "wrote {} ({} images, {empty} without a grasp above {})",
        out.display(),
        all.len(),
        post.threshold
    );
    if labelled > 0 {
        eprintln!(
            "{labelled} of them labelled: `gtpcl eval {} --predictions {}` scores them",
            dir.display(),
            out.display()
        );
    }
    Ok(())
}
