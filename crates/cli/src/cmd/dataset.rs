//! `gtpcl dataset inspect | render | split`.

use super::{open_dataset, write_json};
use crate::args::{InspectArgs, RenderArgs, SplitArgs};
use crate::progress::bar;
use anyhow::{bail, Context, Result};
use gtpcl_data::formats::{Labels, LoadOptions};
use gtpcl_data::inspect::inspect as scan;
use gtpcl_data::io;
use gtpcl_data::sparse::{keyed_seed, sparse_indices, validate_ratio};
use gtpcl_data::split::make_split;
use gtpcl_data::targets::make_targets;
use gtpcl_data::transform::{make_view, AugmentConfig, Augmentation};
use gtpcl_grasp::encoding::INPUT_SIZE;
use gtpcl_picture::{draw, sheets};
use rand::SeedableRng;
use serde_json::json;

pub fn inspect(a: InspectArgs) -> Result<()> {
    super::fresh_outputs(a.json.as_deref(), a.overwrite.force)?;
    let ds = open_dataset(&a.dataset)?;
    let policy = a.on_bad;
    let pb = bar(ds.samples.len(), "loading", "images");
    let r = scan(&ds, policy, |i, _| pb.set_position(i as u64))
        .context("a sample failed to load (--on-bad stop)")?;
    pb.finish();
    println!("dataset   {} ({})", r.root, r.format);
    println!("images    {}  objects {}", r.images, r.objects);
    let m = &r.modalities;
    println!(
        "files     rgb {}  depth {}  point-cloud {}  labels {}  mask {}  scene {}",
        m.rgb, m.depth, m.point_cloud, m.labels, m.mask, m.scene
    );
    let sizes: Vec<String> = r.sizes.iter().map(|(k, v)| format!("{k} ×{v}")).collect();
    println!("sizes     {}", sizes.join(", "));
    println!(
        "labels    {} labelled images, {} rectangles, per image min {} mean {:.1} max {}",
        r.labelled_images, r.rectangles, r.rects_min, r.rects_mean, r.rects_max
    );
    if let Some((lo, hi)) = r.depth_range {
        println!(
            "depth     {lo:.3} .. {hi:.3} m, holes {:.2}% before inpainting",
            100.0 * r.depth_hole_fraction.unwrap_or(0.0)
        );
    }
    println!("dropped   {} rectangles", r.dropped);
    for d in &r.dropped_examples {
        println!("          {d}");
    }
    println!("bad       {} samples", r.bad.len());
    for (id, e) in &r.bad {
        println!("          {id}: {e}");
    }
    if let Some(p) = &a.json {
        write_json(p, &r)?;
    }
    Ok(())
}

pub fn render(a: RenderArgs) -> Result<()> {
    super::fresh_outputs([a.out.as_path(), &a.out.with_extension("json")], a.overwrite.force)?;
    validate_ratio(a.label_ratio)?;
    let ds = open_dataset(&a.dataset)?;
    let index = match (&a.id, a.index) {
        (Some(id), _) => {
            ds.index_of(id).with_context(|| {
                // The ids that contain what was given, else the first few: what an id looks like here.
                let ids: Vec<&str> = ds.samples.iter().map(|s| s.id.as_str()).collect();
                let near: Vec<&str> = ids.iter().copied().filter(|s| s.contains(id.as_str())).collect();
                let (what, ids) =
                    if near.is_empty() { ("ids here look like", ids) } else { ("ids containing it", near) };
                let shown: Vec<String> = ids.iter().take(3).map(|i| format!("`{i}`")).collect();
                let more = ids.len().saturating_sub(3);
                let more = if more > 0 { format!(" and {more} more") } else { String::new() };
                format!(
                    "no sample with id `{id}` in {} ({what}: {}{more})",
                    ds.root.display(),
                    shown.join(", ")
                )
            })?
        }
        (None, Some(i)) if i < ds.samples.len() => i,
        (None, Some(i)) => bail!("--index {i} is past the last of {} samples", ds.samples.len()),
        (None, None) => 0,
    };
    let r = &ds.samples[index];
    let opts = LoadOptions {
        rgb: r.rgb.is_some(),
        depth: r.depth.is_some() || r.point_cloud.is_some(),
        mask: false,
        labels: Labels::Optional,
    };
    let sample = ds.load(index, &opts)?;
    let aug = if a.augment {
        let key = format!("{}#{}", sample.id, a.epoch);
        Augmentation::random(
            &AugmentConfig::default(),
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(keyed_seed(a.seed, &key)),
        )
    } else {
        Augmentation::NONE
    };
    let view = make_view(&sample, ds.format.framing(), &aug, INPUT_SIZE)?;
    let kept: Vec<_> = sparse_indices(view.rects.len(), a.label_ratio, a.seed, &sample.id)
        .into_iter()
        .map(|i| view.rects[i])
        .collect();
    let targets = make_targets(&kept, INPUT_SIZE);
    let mut sheet = sheets::render_view(&view, &targets, a.max_rects);
    let verdicts = match &a.grasps {
        Some(p) => judge_grasps(p, r, &sample.id, &view, &mut sheet)?,
        None => Vec::new(),
    };
    io::save_rgb_png(&a.out, &sheet).with_context(|| format!("cannot write {}", a.out.display()))?;
    let side = a.out.with_extension("json");
    let grasps: Vec<_> = view.rects.iter().map(|r| r.to_grasp()).collect();
    write_json(
        &side,
        &json!({
            "id": sample.id,
            "panels": ["view with rectangles (jaws red, opening edges blue)", "depth (if RGB and depth)", "quality", "cos 2θ", "sin 2θ", "width / 150"],
            "augmentation": aug,
            "affine_source_to_view": view.affine,
            "label_ratio": a.label_ratio,
            "kept_rectangles": kept.len(),
            "grasps_in_view": grasps,
            "dropped": sample.dropped,
            "trials": verdicts,
        }),
    )?;
    println!(
        "wrote {} and {} ({} rectangles, {} kept for targets)",
        a.out.display(),
        side.display(),
        view.rects.len(),
        kept.len()
    );
    Ok(())
}

pub fn split(a: SplitArgs) -> Result<()> {
    super::fresh_outputs([a.out.as_path()], a.overwrite.force)?;
    let ds = open_dataset(&a.dataset)?;
    let kind = super::split_kind(a.kind, a.test_fraction, a.folds, a.fold, a.seed);
    let items: Vec<_> = ds.split_items();
    let s = make_split(&items, kind)?;
    s.save(&a.out).with_context(|| format!("cannot write {}", a.out.display()))?;
    println!("wrote {}: {} train, {} test images", a.out.display(), s.train.len(), s.test.len());
    Ok(())
}

/// Draws the sample's grasps from a predictions file on the first panel, green when the
/// simulated trial succeeds and orange when it fails, and returns the verdicts.
fn judge_grasps(
    path: &std::path::Path,
    r: &gtpcl_data::SampleRef,
    id: &str,
    view: &gtpcl_data::transform::View,
    sheet: &mut gtpcl_data::image::RgbImage,
) -> Result<Vec<serde_json::Value>> {
    use gtpcl_data::synth::{height_map, load_scene, trial_scene};
    let preds = gtpcl_data::evaluate::load_predictions(path)?;
    let grasps = preds.get(id).with_context(|| format!("{} has no grasps for `{id}`", path.display()))?;
    let scene_path = r
        .scene
        .as_ref()
        .with_context(|| format!("`{id}` has no _scene.json: trials need a synthetic scene"))?;
    let scene = load_scene(scene_path)?;
    let (heights, _) = height_map(&scene);
    let ts = trial_scene(&scene, &heights);
    let mut out = Vec::new();
    for g in grasps {
        let v = ts.trial(g, &scene.gripper);
        let colour = if v.success() { [40, 220, 60] } else { [255, 150, 0] };
        let rect = g.to_rect().transformed(view.affine.a, view.affine.b);
        draw::draw_rect(sheet, &rect, colour, colour);
        out.push(json!({ "grasp": g, "verdict": v }));
    }
    Ok(out)
}
