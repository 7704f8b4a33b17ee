//! Datasets, synthetic scenes, evaluation, the released REGRAD / CBRGD layouts, bench.

use super::*;

#[test]
fn inspect_reports_real_counts() {
    let (Some(jq), Some(cornell)) = (shared_data("jacquard-samples"), shared_data("cornell-ivalab-rgb224"))
    else {
        return;
    };
    let out = ok(&["dataset", "inspect", s(&jq)]);
    assert!(out.contains("images    28  objects 6"), "{out}");
    assert!(out.contains("bad       0 samples"), "{out}");
    let out = ok(&["dataset", "inspect", s(&cornell)]);
    assert!(out.contains("images    493"), "{out}");
    assert!(out.contains("dropped   7 rectangles"), "{out}");
}

#[test]
fn render_writes_png_and_json() {
    let Some(jq) = shared_data("jacquard-samples") else { return };
    let t = tempfile::tempdir().unwrap();
    let png = t.path().join("sheet.png");
    ok(&["dataset", "render", s(&jq), "--index", "2", "-o", s(&png), "--augment", "--label-ratio", "0.3"]);
    // View + depth + 4 maps, 224 px each, 4 px gaps.
    assert_eq!(png_size(&png), (6 * 224 + 5 * 4, 224));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(t.path().join("sheet.json")).unwrap()).unwrap();
    assert_eq!(j["label_ratio"], 0.3);
    assert!(j["kept_rectangles"].as_u64().unwrap() < j["grasps_in_view"].as_array().unwrap().len() as u64);
    let e = fails(&["dataset", "render", s(&jq), "--id", "nope", "-o", s(&png), "--force"]);
    assert!(e.contains("no sample with id `nope`") && e.contains("ids here look like"), "{e}");
    // Part of an id: the ids that contain it.
    let e = fails(&["dataset", "render", s(&jq), "--id", "1a9fa4c2", "-o", s(&png), "--force"]);
    assert!(e.contains("ids containing it"), "{e}");
}

#[test]
fn split_files_are_reproducible() {
    let Some(jq) = shared_data("jacquard-samples") else { return };
    let t = tempfile::tempdir().unwrap();
    let (a, b) = (t.path().join("a.json"), t.path().join("b.json"));
    for p in [&a, &b] {
        ok(&[
            "dataset",
            "split",
            s(&jq),
            "--kind",
            "object-wise",
            "--test-fraction",
            "0.17",
            "--seed",
            "4",
            "-o",
            s(p),
        ]);
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&a).unwrap()).unwrap();
    assert_eq!(j["train"].as_array().unwrap().len() + j["test"].as_array().unwrap().len(), 28);
}

#[test]
fn synth_then_eval_with_oracle_and_bad_predictions() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("syn");
    ok(&["synth", "--out", s(&out), "--scenes", "3", "--size", "256", "--seed", "2"]);
    assert!(out.join("synth_config.json").is_file());
    // Not over an existing folder without --force; never over a foreign one.
    let e = fails(&["synth", "--out", s(&out), "--scenes", "1", "--size", "256"]);
    assert!(e.contains("pass --force"), "{e}");
    ok(&["synth", "--out", s(&out), "--scenes", "3", "--size", "256", "--seed", "2", "--force"]);
    let foreign = t.path().join("mine");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("thesis.tex"), "keep me").unwrap();
    let e = fails(&["synth", "--out", s(&foreign), "--scenes", "1", "--force"]);
    assert!(e.contains("refusing to delete"), "{e}");
    assert!(foreign.join("thesis.tex").is_file());

    // Oracle predictions: each scene's first label.
    let mut oracle = serde_json::Map::new();
    let mut far = serde_json::Map::new();
    for e in std::fs::read_dir(&out).unwrap() {
        let dir = e.unwrap().path();
        if !dir.is_dir() {
            continue;
        }
        let name = dir.file_name().unwrap().to_string_lossy().into_owned();
        let id = format!("0_{name}");
        let text = std::fs::read_to_string(dir.join(format!("{id}_grasps.txt"))).unwrap();
        let Some(line) = text.lines().next() else { continue };
        let v: Vec<f64> = line.split(';').map(|x| x.parse().unwrap()).collect();
        let g = serde_json::json!({"x": v[0], "y": v[1], "angle": -v[2].to_radians(), "opening": v[3], "jaw": v[4], "quality": 1.0});
        oracle.insert(id.clone(), serde_json::json!([g]));
        let off = serde_json::json!({"x": 5.0, "y": 5.0, "angle": 0.0, "opening": 40.0, "jaw": 10.0, "quality": 1.0});
        far.insert(id, serde_json::json!([off]));
    }
    let (po, pf) = (t.path().join("oracle.json"), t.path().join("far.json"));
    std::fs::write(&po, serde_json::Value::Object(oracle).to_string()).unwrap();
    std::fs::write(&pf, serde_json::Value::Object(far).to_string()).unwrap();
    let report = t.path().join("eval.json");
    let o = ok(&["eval", s(&out), "--predictions", s(&po), "--json", s(&report)]);
    assert!(o.contains("top-1 accuracy  100.0%"), "{o}");
    assert!(o.contains("trial success   100.0%"), "{o}");
    let o = ok(&["eval", s(&out), "--predictions", s(&pf)]);
    assert!(o.contains("top-1 accuracy  0.0%") && o.contains("trial success   0.0%"), "{o}");
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(j["images"].as_array().unwrap().len(), 3);
    // Trial verdicts drawn on a rendered scene.
    let png = t.path().join("trial.png");
    ok(&["dataset", "render", s(&out), "--index", "0", "--grasps", s(&po), "-o", s(&png)]);
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(t.path().join("trial.json")).unwrap()).unwrap();
    assert_eq!(side["trials"][0]["verdict"]["verdict"], "success");
    // A malformed predictions file names itself.
    std::fs::write(&pf, "{\"0_synth00000\": [{\"x\": 1}]}").unwrap();
    let e = fails(&["eval", s(&out), "--predictions", s(&pf)]);
    assert!(e.contains("far.json:1"), "{e}");
}

#[test]
fn errors_name_the_input_and_exit_non_zero() {
    let e = fails(&["dataset", "inspect", "/no/such/folder"]);
    assert!(e.starts_with("error: cannot open dataset /no/such/folder"), "{e}");
    assert!(e.contains("caused by: /no/such/folder: missing dataset folder"), "{e}");
    let Some(jq) = shared_data("jacquard-samples") else { return };
    let t = tempfile::tempdir().unwrap();
    let e = fails(&["dataset", "render", s(&jq), "--label-ratio", "0", "-o", s(&t.path().join("x.png"))]);
    assert!(e.contains("label_ratio"), "{e}");
}

#[test]
fn bench_prints_figures() {
    let t = tempfile::tempdir().unwrap();
    let j = t.path().join("bench.json");
    let out = ok(&["bench", "--only", "iou,postprocess,trial", "--reps", "1", "--json", s(&j)]);
    assert!(out.contains("IoU exact") && out.contains("post-process") && out.contains("trials"), "{out}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 4);
}

/// The synthetic scenes of `scenes` rewritten in REGRAD V1's released layout (JPEG RGB,
/// depth PNG in mm, camera_info.json with the release's spelling, `<view>.json` beside
/// the view) and in CBRGD's (a folder per scene, `NNNN.png`, `NNNNd.tiff`, `NNNNcpos.txt`).
fn released_layouts(scenes: &Path, regrad: &Path, cbrgd: &Path) {
    use gtpcl_data::io;
    use gtpcl_grasp::Grasp;
    let mut names: Vec<String> = std::fs::read_dir(scenes)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let parts = ["train", "train", "seen_valid", "unseen_valid"];
    for (k, name) in names.iter().enumerate() {
        let base = scenes.join(name).join(format!("0_{name}"));
        let rgb = io::load_rgb(Path::new(&format!("{}_RGB.png", base.display()))).unwrap();
        let depth =
            io::load_depth_tiff(Path::new(&format!("{}_perfect_depth.tiff", base.display()))).unwrap();
        let lines = std::fs::read_to_string(format!("{}_grasps.txt", base.display())).unwrap();
        let grasps: Vec<Grasp> = lines
            .lines()
            .map(|l| {
                let v: Vec<f64> = l.split(';').map(|x| x.parse().unwrap()).collect();
                Grasp::new(v[0], v[1], -v[2].to_radians(), v[3], v[4])
            })
            .collect();
        // REGRAD: OpenCV 3.x boxes, angle of the w side in [−90, 0), clockwise; the
        // focal length makes 0.12 m far wider than any box, so the longer side opens.
        let view = regrad.join(parts[k % 4]).join(k.to_string()).join("1");
        std::fs::create_dir_all(&view).unwrap();
        std::fs::write(view.join("rgb.jpg"), io::encode_rgb_jpeg(&rgb, 95).unwrap()).unwrap();
        std::fs::write(view.join("depth.png"), io::encode_depth_png(&depth, 1e-3).unwrap()).unwrap();
        let cam = r#"{"intrinisic": [1e5, 0, 96, 0, 1e5, 96, 0, 0, 1], "extrinsic": [[1,0,0,0],[0,1,0,0],[0,0,1,1],[0,0,0,1]]}"#;
        std::fs::write(view.join("camera_info.json"), cam).unwrap();
        let boxes: Vec<serde_json::Value> = grasps
            .iter()
            .filter(|g| g.opening > g.jaw)
            .map(|g| {
                let cv = -g.angle.to_degrees(); // clockwise angle of the opening side
                let (w, h, t) = if cv < 0.0 { (g.opening, g.jaw, cv) } else { (g.jaw, g.opening, cv - 90.0) };
                serde_json::json!([1.0, [[g.x, g.y], [w, h], t], [0.9, 0.5, 0.5, 1.9]])
            })
            .collect();
        std::fs::write(view.with_file_name("1.json"), serde_json::Value::Array(boxes).to_string()).unwrap();
        if k == 0 {
            // A second view of the scene without a grasp file, as the release has.
            let v2 = view.with_file_name("2");
            std::fs::create_dir_all(&v2).unwrap();
            for f in ["rgb.jpg", "depth.png", "camera_info.json"] {
                std::fs::copy(view.join(f), v2.join(f)).unwrap();
            }
        }
        // CBRGD: Cornell's four corners per rectangle.
        let scene = cbrgd.join(["tabletop", "floor", "tablecloth"][k % 3]);
        std::fs::create_dir_all(&scene).unwrap();
        let n = format!("{:04}", k + 1);
        std::fs::write(scene.join(format!("{n}.png")), io::encode_rgb_png(&rgb).unwrap()).unwrap();
        let tiff = io::encode_depth_tiff(&depth, -1.0, io::DepthCompression::Lzw).unwrap();
        std::fs::write(scene.join(format!("{n}d.tiff")), tiff).unwrap();
        let cpos: String = grasps
            .iter()
            .flat_map(|g| g.to_rect().corners)
            .map(|[x, y]| format!("{x:.2} {y:.2}\n"))
            .collect();
        std::fs::write(scene.join(format!("{n}cpos.txt")), cpos).unwrap();
    }
}

#[test]
fn regrad_and_cbrgd_in_their_released_layouts_inspect_split_train_and_evaluate() {
    let t = tempfile::tempdir().unwrap();
    let scenes = tiny_scenes(t.path(), 6);
    let (rg, cb) = (t.path().join("regrad"), t.path().join("cbrgd"));
    released_layouts(Path::new(&scenes), &rg, &cb);

    let o = ok(&["dataset", "inspect", s(&rg)]);
    assert!(o.contains("regrad"), "{o}");
    let j = t.path().join("inspect.json");
    ok(&["dataset", "inspect", s(&rg), "--json", s(&j)]);
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
    assert_eq!((r["images"].as_u64(), r["modalities"]["labels"].as_u64()), (Some(7), Some(6)), "{r}");
    let sheet = t.path().join("view.png");
    ok(&["dataset", "render", s(&rg), "--id", "train/0/1", "-o", s(&sheet)]);
    assert!(png_size(&sheet).0 > 0);
    let split = t.path().join("unseen.json");
    ok(&["dataset", "split", s(&rg), "--kind", "regrad-unseen", "-o", s(&split)]);
    let sp: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&split).unwrap()).unwrap();
    assert_eq!(sp["train"], serde_json::json!(["train/0/1", "train/1/1", "train/4/1", "train/5/1"]), "{sp}");
    assert_eq!(sp["test"], serde_json::json!(["unseen_valid/3/1"]));

    let run = t.path().join("rg-run");
    ok(&tiny_ggcnn(s(&rg), s(&run), &["--split", "regrad-seen", "--regrad-min-vertical", "0.6"]));
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["data"]["split"]["kind"], "regrad-seen");
    assert_eq!(cfg["data"]["regrad"]["min_vertical"], 0.6);
    let ckpt = run.join("best.safetensors");
    let o = ok(&["eval", s(&rg), "--checkpoint", s(&ckpt)]);
    assert!(o.contains("images          6"), "{o}");
    for part in ["seen_valid", "train", "unseen_valid"] {
        assert!(o.lines().any(|l| l.trim_start().starts_with(part) && l.contains("top-1 of")), "{part}: {o}");
    }
    let e = fails(&[
        "train",
        s(&cb),
        "--out",
        s(&t.path().join("x")),
        "--split",
        "regrad-seen",
        "--max-steps",
        "1",
    ]);
    assert!(e.contains("train/") && e.contains("seen_valid/"), "{e}");

    let o = ok(&["dataset", "inspect", s(&cb)]);
    assert!(o.contains("cbrgd"), "{o}");
    // The one overwrite rule: an output that exists is refused before any work, --force replaces it.
    let render = ["dataset", "render", s(&cb), "--id", "floor/0002", "-o", s(&sheet)];
    let before = std::fs::read(&sheet).unwrap();
    let e = fails(&render);
    assert!(e.contains("view.png exists; pass --force"), "{e}");
    assert_eq!(std::fs::read(&sheet).unwrap(), before, "nothing replaced");
    ok(&[&render[..], &["--force"]].concat());
    let run = t.path().join("cb-run");
    ok(&tiny_ggcnn(s(&cb), s(&run), &["--split", "leave-one-scene-out", "--fold", "1"]));
    let sp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("split.json")).unwrap()).unwrap();
    // Scenes sorted: floor, tablecloth, tabletop; fold 1 holds out the tablecloth.
    assert_eq!(sp["test"], serde_json::json!(["tablecloth/0003", "tablecloth/0006"]), "{sp}");
    ok(&["eval", s(&cb), "--checkpoint", s(&run.join("best.safetensors")), "--run-split"]);
}
