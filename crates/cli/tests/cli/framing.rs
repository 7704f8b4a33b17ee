//! One framing rule for `eval`, `predict` and `serve`: the model's card, crops centred on
//! the image unless told otherwise; with the same window the same checkpoint and image
//! give the same grasps through all three (test-time augmentation included).

use super::*;

/// A Cornell-layout folder holding the real raw frame pcd0100 with one hand-written
/// rectangle (the `pcdNNNNcpos.txt` format: four `x y` corner lines a rectangle).
fn one_cornell_frame(dir: &Path) -> Option<PathBuf> {
    let frames = shared_data("cornell-raw-frames/01")?;
    let out = dir.join("cornell/01");
    std::fs::create_dir_all(&out).unwrap();
    for f in ["pcd0100r.png", "pcd0100d.tiff"] {
        std::fs::copy(frames.join(f), out.join(f)).unwrap();
    }
    std::fs::write(out.join("pcd0100cpos.txt"), "280 270\n320 270\n320 290\n280 290\n").unwrap();
    Some(dir.join("cornell"))
}

/// A Jacquard-layout folder holding one real scene's image.
fn one_jacquard_image(dir: &Path) -> Option<(PathBuf, PathBuf, PathBuf)> {
    let samples = shared_data("jacquard-samples")?;
    let scene =
        std::fs::read_dir(&samples).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir()).min()?;
    let name = scene.file_name().unwrap().to_str().unwrap().to_string();
    let out = dir.join("jacquard").join(&name);
    std::fs::create_dir_all(&out).unwrap();
    for suffix in ["RGB.png", "grasps.txt", "mask.png", "perfect_depth.tiff", "stereo_depth.tiff"] {
        let f = format!("0_{name}_{suffix}");
        std::fs::copy(scene.join(&f), out.join(&f)).unwrap();
    }
    let rgb = out.join(format!("0_{name}_RGB.png"));
    let depth = out.join(format!("0_{name}_perfect_depth.tiff"));
    Some((dir.join("jacquard"), rgb, depth))
}

/// Top grasps as (x, y, angle, opening) of a JSON list.
fn grasps(list: &serde_json::Value) -> Vec<[f64; 4]> {
    let f = |g: &serde_json::Value, k: &str| g[k].as_f64().unwrap_or_else(|| panic!("{k} in {g}"));
    list.as_array()
        .unwrap()
        .iter()
        .map(|g| [f(g, "x_px"), f(g, "y_px"), f(g, "angle_rad"), f(g, "opening_px")])
        .collect()
}

fn same(a: &[[f64; 4]], b: &[[f64; 4]], what: &str) {
    let n = a.len().min(b.len());
    assert!(n > 0, "{what}: no grasp to compare ({a:?} / {b:?})");
    for (g, h) in a[..n].iter().zip(&b[..n]) {
        assert!(g.iter().zip(h).all(|(p, q)| (p - q).abs() < 1e-6), "{what}: {g:?} against {h:?}");
    }
}

/// eval (one-image dataset), predict and serve of `ckpt` on one image; returns predict's JSON.
fn through_all_three(
    t: &Path,
    ckpt: &Path,
    data: &Path,
    rgb: &Path,
    depth: &Path,
    flags: &[&str],
) -> serde_json::Value {
    let saved = t.join("eval-predictions.json");
    // Called once per model and framing, over the same files.
    let mut a = vec!["eval", s(data), "--checkpoint", s(ckpt), "--save-predictions", s(&saved), "--force"];
    a.extend(flags);
    let report = ok(&a);
    assert!(report.contains("framing "), "eval names its framing:\n{report}");
    let saved: serde_json::Value = serde_json::from_slice(&std::fs::read(&saved).unwrap()).unwrap();
    let from_eval = grasps(saved.as_object().unwrap().values().next().unwrap());

    // predict over the folder writes eval's predictions format, with the same grasps, and
    // eval of that file gives eval's report.
    let folder = t.join("predict-folder.json");
    let mut a =
        vec!["predict", "--checkpoint", s(ckpt), "--dataset", s(data), "--json", s(&folder), "--force"];
    a.extend(flags);
    ok(&a);
    let f: serde_json::Value = serde_json::from_slice(&std::fs::read(&folder).unwrap()).unwrap();
    same(
        &grasps(f.as_object().unwrap().values().next().unwrap()),
        &from_eval,
        "predict --dataset against eval",
    );
    let top1 = |r: &str| r.lines().find(|l| l.starts_with("top-1")).map(str::to_string);
    assert_eq!(
        top1(&ok(&["eval", s(data), "--predictions", s(&folder)])),
        top1(&report),
        "eval of predict's file"
    );

    let json = t.join("predict.json");
    let mut a = vec!["predict", "--checkpoint", s(ckpt), "--rgb", s(rgb), "--depth", s(depth)];
    a.extend(["--json", s(&json), "--grasps", "5", "--force"]);
    a.extend(flags);
    ok(&a);
    let p: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    same(&grasps(&p["grasps"]), &from_eval, "predict against eval");

    let srv = super::service::Server::start(ckpt, flags);
    let body = serde_json::json!({
        "rgb": super::service::b64(&std::fs::read(rgb).unwrap()),
        "depth": super::service::b64(&std::fs::read(depth).unwrap()),
        "grasps": 5,
    });
    let r = super::service::post(&srv.addr, &body);
    assert_eq!(r.status, 200, "{}", r.json());
    same(&grasps(&r.json()["grasps"]), &from_eval, "serve against eval");
    assert_eq!(r.json()["window"], p["window"], "serve and predict report the same window");
    p
}

#[test]
fn eval_predict_and_serve_frame_an_image_alike_for_a_crop_model_and_a_resize_model() {
    let t = tempfile::tempdir().unwrap();
    let (Some(weights), Some(cornell), Some((jacquard, j_rgb, j_depth))) = (
        shared_file("weights/grconvnet3-cornell-rgbd-ch16.pt"),
        one_cornell_frame(t.path()),
        one_jacquard_image(t.path()),
    ) else {
        return;
    };
    // The published Cornell GR-ConvNet (its card: a 224² crop), and the same weights
    // imported as a model of whole resized frames (Jacquard's framing).
    let (crop_model, resize_model) = (t.path().join("crop.safetensors"), t.path().join("resize.safetensors"));
    ok(&["import", s(&weights), "-o", s(&crop_model)]);
    let out = ok(&["import", s(&weights), "-o", s(&resize_model), "--framing", "resize"]);
    assert!(out.contains("framing Resize"), "{out}");

    // The Cornell-framed model on a 1024² Jacquard image: a 224² crop at the image centre
    // (eval used to resize the whole image, as the Jacquard protocol does, and scored 0%
    // where predict found the grasp).
    let p = through_all_three(t.path(), &crop_model, &jacquard, &j_rgb, &j_depth, &[]);
    let w = &p["window"];
    assert_eq!(
        (w["left_px"].as_f64(), w["top_px"].as_f64(), w["side_px"].as_f64()),
        (Some(400.0), Some(400.0), Some(224.0)),
        "{w}"
    );
    // A larger crop around a given point, with test-time augmentation: the same through
    // all three.
    let flags = ["--crop-size", "400", "--crop-centre", "600,500", "--tta", "d4"];
    let p = through_all_three(t.path(), &crop_model, &jacquard, &j_rgb, &j_depth, &flags);
    assert_eq!(p["window"]["side_px"].as_f64(), Some(400.0), "{}", p["window"]);
    assert!(p["framing"].as_str().unwrap().contains("400² crop around (600, 500)"), "{}", p["framing"]);

    // Levelling the table out of the depth: Jacquard's camera is tilted, its table a ramp
    // across the image. The same through all three, said in the framing, and other grasps.
    let plain = through_all_three(t.path(), &resize_model, &jacquard, &j_rgb, &j_depth, &[]);
    let level = through_all_three(t.path(), &resize_model, &jacquard, &j_rgb, &j_depth, &["--level-depth"]);
    assert!(
        level["framing"].as_str().unwrap().contains("the table levelled out of its depth"),
        "{}",
        level["framing"]
    );
    assert!(!plain["framing"].as_str().unwrap().contains("levelled"), "{}", plain["framing"]);
    assert_ne!(grasps(&plain["grasps"]), grasps(&level["grasps"]), "levelling changed nothing");
    // A model whose card says it learned levelled is levelled unless told not to.
    let levelled_model = t.path().join("levelled.safetensors");
    let out = ok(&["import", s(&weights), "-o", s(&levelled_model), "--framing", "resize", "--level-depth"]);
    assert!(out.contains("levelled"), "{out}");
    let predict = |flags: &[&str]| {
        let json = t.path().join("levelled.json");
        let mut a =
            vec!["predict", "--checkpoint", s(&levelled_model), "--rgb", s(&j_rgb), "--depth", s(&j_depth)];
        a.extend(["--json", s(&json), "--grasps", "5", "--force"]);
        a.extend(flags);
        ok(&a);
        serde_json::from_slice::<serde_json::Value>(&std::fs::read(&json).unwrap()).unwrap()
    };
    let by_card = predict(&[]);
    same(&grasps(&by_card["grasps"]), &grasps(&level["grasps"]), "a levelled card against --level-depth");
    assert!(by_card["framing"].as_str().unwrap().contains("levelled"), "{}", by_card["framing"]);
    let off = predict(&["--no-level-depth"]);
    same(&grasps(&off["grasps"]), &grasps(&plain["grasps"]), "--no-level-depth against a plain card");

    // The Jacquard-framed model on a 640×480 Cornell frame: the centred 480² resized.
    let (rgb, depth) = (cornell.join("01/pcd0100r.png"), cornell.join("01/pcd0100d.tiff"));
    let p = through_all_three(t.path(), &resize_model, &cornell, &rgb, &depth, &[]);
    let w = &p["window"];
    assert_eq!(
        (w["left_px"].as_f64(), w["top_px"].as_f64(), w["side_px"].as_f64()),
        (Some(80.0), Some(0.0), Some(480.0)),
        "{w}"
    );

    // An ensemble of a model with itself is the model; models framed differently are refused.
    let top1 = |out: &str| out.lines().find(|l| l.starts_with("top-1")).unwrap_or("").to_string();
    let one = ok(&["eval", s(&jacquard), "--checkpoint", s(&crop_model)]);
    let two = ok(&["eval", s(&jacquard), "--checkpoint", s(&crop_model), "--ensemble", s(&crop_model)]);
    assert!(two.contains("the mean of 2 models' maps") && top1(&one) == top1(&two), "{one}\n{two}");
    let e = fails(&["eval", s(&jacquard), "--checkpoint", s(&crop_model), "--ensemble", s(&resize_model)]);
    assert!(e.contains("--ensemble") && e.contains("resize.safetensors") && e.contains("Resize"), "{e}");

    // The dataset's protocol is eval's to ask for; predict has no labels to centre on, and
    // a resize has no crop to size.
    let out = ok(&["eval", s(&cornell), "--checkpoint", s(&crop_model), "--crop-centre", "labels"]);
    assert!(out.contains("around the labelled grasps"), "{out}");
    let e = fails(&["predict", "--checkpoint", s(&crop_model), "--rgb", s(&rgb), "--crop-centre", "labels"]);
    assert!(e.contains("--crop-centre labels") && e.contains("no labels"), "{e}");
    let e = fails(&["predict", "--checkpoint", s(&resize_model), "--rgb", s(&rgb), "--crop-size", "300"]);
    assert!(e.contains("--crop-size") && e.contains("--framing crop"), "{e}");
    let e = fails(&["predict", "--checkpoint", s(&crop_model), "--rgb", s(&rgb), "--crop-centre", "middle"]);
    assert!(e.contains("labels, image or X,Y"), "{e}");
}
