//! `gtpcl fit`: a user's folder → a model for predict and serve, the shared stages cached.

use super::*;

/// The built-in recipe's stages at a few steps each (a recipe file, as `--recipe` takes).
const TINY_RECIPE: &str = r#"
name = "tiny"
seeds = 1

[data]
dir = "(replaced by fit)"
modality = "rgbd"
size = 64
folds = { kind = "leave-one-object-out" }
batch_size = 2

[scenes]
scenes = 6
size = 256

[pcl]
steps = 2

[synthetic]
steps = 3
loss = { kind = "balanced", background_per_positive = 3.0 }

[finetune]
steps = 2
lr = 1e-4
loss = { kind = "balanced", background_per_positive = 3.0 }

[[arms]]
name = "GT-PCL[J]"
network = "gt-small"
pcl = "joint"

[[arms]]
name = "GG-CNN"
network = "gg-cnn"
"#;

#[test]
fn fit_makes_a_model_for_predict_reuses_its_cache_and_scores_a_held_out_split() {
    let t = tempfile::tempdir().unwrap();
    let data = tiny_scenes(t.path(), 8);
    let recipe = t.path().join("tiny.toml");
    std::fs::write(&recipe, TINY_RECIPE).unwrap();
    let cache = t.path().join("cache");
    let fit_err = |out: &Path, extra: &[&str]| {
        let mut a = vec!["fit", &data, "--out", s(out), "--recipe", s(&recipe), "--cache", s(&cache)];
        a.extend(extra);
        let o = gtpcl(&a);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        (succeeded(&a, o), err)
    };
    let fit = |out: &Path, extra: &[&str]| fit_err(out, extra).0;
    // The first fit makes the scenes, the PCL encoder and the synthetic stage (an arm
    // named in any case), and says how long the whole pipeline has left at every stage.
    let first = t.path().join("first");
    let (out, err) = fit_err(&first, &["--network", "gt-pcl[j]"]);
    let runs: Vec<&str> = err.lines().filter(|l| l.starts_with("run ")).collect();
    assert!(runs.len() >= 4 && runs.iter().all(|l| l.contains(" · all: about ")), "{err}");
    assert!(out.contains("GT-PCL[J]") && out.contains("no held-out part"), "{out}");
    assert!(out.contains("synthetic scenes") && out.contains("PCL"), "ran them: {out}");
    let model = first.join("model.safetensors");
    let rgb = format!("{data}/{}", any_rgb(&data));
    let depth = rgb.replace("_RGB.png", "_perfect_depth.tiff");
    let card = ok(&["predict", "--checkpoint", s(&model), "--rgb", &rgb, "--depth", &depth]);
    assert!(card.contains("\"grasps\""), "{card}");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(first.join("fit.json")).unwrap()).unwrap();
    assert_eq!(report["modality"], "rgbd", "the modality the images have");
    assert!(std::fs::read_to_string(first.join("report.md")).unwrap().contains("validation top-1"));

    // Another fit of another arm with a held-out split: the scenes come from the cache,
    // and the held-out part is scored with the synthetic stage alone beside it.
    let split = t.path().join("split.json");
    ok(&["dataset", "split", &data, "--kind", "object-wise", "--test-fraction", "0.25", "--out", s(&split)]);
    let second = t.path().join("second");
    let out = fit(&second, &["--split", s(&split), "--network", "GG-CNN"]);
    let reused = out.lines().find(|l| l.starts_with("- reused")).unwrap_or_else(|| panic!("{out}"));
    assert!(reused.contains("synthetic scenes") && !reused.contains("PCL"), "{out}");
    assert!(out.contains("held-out top-1") && out.contains("the synthetic stage alone"), "{out}");
    // Test-time augmentation is measured on the validation part, and the report says whether to use it.
    assert!(out.contains("test-time augmentation, measured on the validation part: off "), "{out}");
    // The held-out part's worst and best images are drawn, and the report shows them.
    let (w, h) = png_size(&second.join("cases.png"));
    assert!(w > 0 && h > 0 && out.contains("![worst and best held-out images](cases.png)"), "{out}");
    // Run again: everything is finished and reused.
    let out = fit(&second, &["--split", s(&split), "--network", "GG-CNN"]);
    assert!(out.contains("ran: nothing"), "{out}");

    let e = fails(&[
        "fit",
        &data,
        "--out",
        s(&t.path().join("x")),
        "--recipe",
        s(&recipe),
        "--network",
        "resnet",
    ]);
    assert!(e.contains("`resnet` is not an arm") && e.contains("GT-PCL[J], GG-CNN"), "{e}");
}

/// The first RGB image of a Jacquard-layout folder, relative to it.
fn any_rgb(data: &str) -> String {
    let mut found: Vec<String> = Vec::new();
    for d in std::fs::read_dir(data).unwrap().flatten().filter(|d| d.path().is_dir()) {
        for f in std::fs::read_dir(d.path()).unwrap().flatten() {
            let name = f.file_name().to_string_lossy().into_owned();
            if name.ends_with("_RGB.png") {
                found.push(format!("{}/{name}", d.file_name().to_string_lossy()));
            }
        }
    }
    found.sort();
    found.into_iter().next().expect("an RGB image")
}
