//! PCL pre-training and the experiments in miniature: folds, plans run by several processes.

use super::*;

#[test]
fn pretrain_then_a_frozen_encoder_and_every_experiment_in_miniature() {
    let t = tempfile::tempdir().unwrap();
    let data = tiny_scenes(t.path(), 8);
    let pcl = t.path().join("pcl");
    let out = ok(&[
        "pretrain",
        &data,
        "--out",
        s(&pcl),
        "--network",
        "gt-small",
        "--size",
        "64",
        "--max-steps",
        "3",
        "--batch-size",
        "4",
        "--threads",
        "2",
    ]);
    assert!(out.contains("positives per matched cell"), "{out}");
    assert_eq!(png_size(&pcl.join("pairs.png")), (2 * 64 + 4, 64), "the two views side by side");
    let enc = pcl.join("encoder.safetensors");
    let frozen = t.path().join("frozen");
    ok(&quick_train(&data, s(&frozen), &["--max-steps", "2", "--frozen-encoder", s(&enc)]));
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(frozen.join("model_card.json")).unwrap()).unwrap();
    assert_eq!(card["strategy"], "GT-PCL");
    // The frozen encoder over a whole-network start (the GT-PCL bridge's second stage).
    let bridge = t.path().join("bridge");
    let start = frozen.join("last.safetensors");
    ok(&quick_train(
        &data,
        s(&bridge),
        &["--max-steps", "2", "--frozen-encoder", s(&enc), "--init-from", s(&start)],
    ));
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(bridge.join("config.json")).unwrap()).unwrap();
    assert_eq!(
        (cfg["strategy"]["kind"].as_str(), cfg["strategy"]["start"].as_str()),
        (Some("frozen"), Some(s(&start)))
    );
    let e = fails(&quick_train(&data, s(&t.path().join("x")), &["--frozen-encoder", &data]));
    assert!(e.contains("strategy") || e.contains("safetensors") || e.contains(&data), "{e}");

    // Linear probes of the PCL encoder and of a trained GT beside the pixel and random
    // floors, on 2 image-wise folds; the same numbers on a second run.
    let probe = t.path().join("probe");
    let pcl_set = format!("pcl={}", s(&enc));
    let gt_set = format!("trained={}", s(&frozen.join("last.safetensors")));
    let mut args =
        vec!["probe", &data, "--out", s(&probe), "--network", "gt-small", "--size", "64", "--folds", "2"];
    args.extend(["--encoder", &pcl_set, "--encoder", &gt_set, "--threads", "2"]);
    let out = ok(&args);
    assert!(
        out.contains("| pixels | 256 |") && out.contains("| pcl | 64 |") && out.contains("| trained |"),
        "{out}"
    );
    let report = std::fs::read_to_string(probe.join("probe.json")).unwrap();
    let r: serde_json::Value = serde_json::from_str(&report).unwrap();
    let scores = r["scores"].as_array().unwrap();
    assert_eq!(scores.len(), 4 * 2);
    assert!(scores.iter().all(|s| (0.0..=1.0).contains(&s["test_auc"].as_f64().unwrap())));
    assert_eq!(png_size(&probe.join("probe.png")), (6 * 64 + 5 * 4, 64 + 11));
    args.push("--force");
    ok(&args);
    assert_eq!(std::fs::read_to_string(probe.join("probe.json")).unwrap(), report);
    let e = fails(&["probe", &data, "--out", s(&t.path().join("p2")), "--encoder", s(&enc)]);
    assert!(e.contains("NAME=FILE"), "{e}");

    for name in ["attention", "components", "eta", "strategy", "ratio", "maps", "arms"] {
        let dir = t.path().join(format!("exp-{name}"));
        let owned = tiny_experiment(name, &data, &dir, "2", "0.25");
        let args = strs(&owned);
        let out = ok(&args);
        if name == "maps" {
            assert!(png_size(&dir.join("maps.png")).0 > 64 * 4, "{name}");
        } else {
            assert!(out.contains(" ± "), "{name}: {out}");
            let md = std::fs::read_to_string(dir.join("results.md")).unwrap();
            assert!(md.contains("mean ± std over 1 seed"), "{md}");
            assert!(png_size(&dir.join(format!("{name}.png"))).0 == 720);
        }
        let runs: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("runs.json")).unwrap()).unwrap();
        let n = runs["runs"].as_array().unwrap().len();
        assert_eq!(
            n,
            [6, 4, 4, 9, 20, 2, 5][["attention", "components", "eta", "strategy", "ratio", "maps", "arms"]
                .iter()
                .position(|x| *x == name)
                .unwrap()]
        );
        if name == "eta" {
            // Re-running skips every finished run and gives the same table.
            let again = ok(&args);
            assert_eq!(again, out);
        }
    }
}

#[test]
fn folds_choose_on_training_objects_and_score_the_held_out_object_once() {
    let t = tempfile::tempdir().unwrap();
    let data = tiny_scenes(t.path(), 4); // one object per scene
    let run = t.path().join("loo");
    let out = ok(&quick_train(
        &data,
        s(&run),
        &[
            "--split",
            "leave-one-object-out",
            "--fold",
            "2",
            "--val-fraction",
            "0.3",
            "--max-steps",
            "3",
            "--schedule",
            "tuned",
        ],
    ));
    assert!(out.contains("held-out test (1 images, never used for selection)"), "{out}");
    let split: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("split.json")).unwrap()).unwrap();
    let ids = |k: &str| -> Vec<String> {
        split[k].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect()
    };
    let (train, val, test) = (ids("train"), ids("val"), ids("test"));
    assert_eq!((train.len(), val.len(), test.len()), (2, 1, 1), "{split}");
    assert!(val.iter().chain(&test).all(|id| !train.contains(id)) && val[0] != test[0]);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["test"]["images"], 1);
    assert!(report["test"]["best"]["topk"].is_array() && report["test"]["last"]["no_grasp"].is_number());
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["optim"]["decay"], "cosine");
    assert_eq!(config["optim"]["init"], "trunc-normal");
    let md = std::fs::read_to_string(run.join("report.md")).unwrap();
    assert!(
        md.contains("held-out test top-1 (best / last)") && md.contains("1 held-out test images"),
        "{md}"
    );
    // `eval --run-split` scores the held-out part, not the validation part.
    let e = ok(&["eval", &data, "--checkpoint", s(&run.join("best.safetensors")), "--run-split"]);
    assert!(e.contains("images          1"), "{e}");

    // A minutes budget ends the run long before its epochs.
    let quick = t.path().join("minutes");
    ok(&quick_train(&data, s(&quick), &["--budget-minutes", "0.0001"]));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(quick.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["steps"], 1, "{r}");

    // The real-data yardstick in miniature: every arm on every fold, PCL and synthetic
    // pre-training from other scenes, the zero-shot and fine-tuned bridge columns.
    let other = t.path().join("other");
    ok(&["synth", "--out", s(&other), "--scenes", "3", "--size", "192", "--seed", "6"]);
    let exp = t.path().join("exp-arms");
    let mut args = vec![
        "experiment",
        "arms",
        &data,
        "--out",
        s(&exp),
        "--folds",
        "leave-one-object-out",
        "--seeds",
        "1",
        "--budget-steps",
        "1",
        "--pcl-steps",
        "1",
        "--synth-data",
        s(&other),
        "--synth-steps",
        "1",
        "--network",
        "gt-small",
        "--size",
        "64",
        "--batch-size",
        "4",
        "--threads",
        "2",
    ];
    let e = fails(&args);
    assert!(e.contains("pcl_dir") && e.contains("--pcl-data"), "{e}");
    args.extend(["--pcl-data", s(&other)]);
    let out = ok(&args);
    assert!(out.contains("held-out fold") && out.contains("synthetic only (zero-shot)"), "{out}");
    let runs: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(exp.join("runs.json")).unwrap()).unwrap();
    let runs = runs["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 15 * 4);
    for f in 0..4 {
        assert_eq!(runs.iter().filter(|r| r["fold"] == f).count(), 15);
    }
    // GT-PCL's bridge: its decoder pre-trained on the synthetic scenes over the frozen
    // PCL encoder, then fine-tuned with the encoder still frozen.
    let synth: Vec<String> = std::fs::read_dir(exp.join("synth"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(synth.iter().any(|n| n.starts_with("gt-pcl-rgbd")), "{synth:?}");
    assert!(synth.iter().any(|n| n.starts_with("gt-pcl-j-")), "{synth:?}");
    assert!(runs.iter().all(|r| r["no_grasp"].is_number()));
    let md = std::fs::read_to_string(exp.join("results.md")).unwrap();
    for row in ["| GT-PCL |", "| GT-PCL[J] |"] {
        let line = md.lines().find(|l| l.starts_with(row)).unwrap_or_else(|| panic!("{md}"));
        assert!(!line.contains("| – |"), "{row} has every column, the bridge included: {line}");
    }
    assert!(
        md.contains("4 folds (leave-one-object-out) × 1 seed(s)") && md.contains("Images with no grasp"),
        "{md}"
    );

    // Image-wise k-fold (the Cornell crops' protocol), without the synthetic columns.
    let kf = t.path().join("exp-kfold");
    ok(&[
        "experiment",
        "arms",
        &data,
        "--out",
        s(&kf),
        "--folds",
        "2",
        "--seeds",
        "1",
        "--budget-steps",
        "1",
        "--pcl-steps",
        "1",
        "--pcl-data",
        s(&other),
        "--network",
        "gt-small",
        "--size",
        "64",
        "--batch-size",
        "4",
        "--threads",
        "2",
        "--loss-pixels",
        "balanced",
    ]);
    let md = std::fs::read_to_string(kf.join("results.md")).unwrap();
    assert!(md.contains("2 folds (2-fold image-wise)") && !md.contains("zero-shot"), "{md}");
    // Every run of the table trained with the balanced loss.
    let configs: Vec<String> = walk_files(&kf.join("runs"))
        .into_iter()
        .filter(|p| p.ends_with("config.json"))
        .map(|p| std::fs::read_to_string(p).unwrap())
        .collect();
    assert!(!configs.is_empty() && configs.iter().all(|c| c.contains("\"balanced\"")), "{configs:?}");
    let e = fails(&["experiment", "arms", &data, "--out", s(&kf), "--folds", "one"]);
    assert!(e.contains("--folds one"), "{e}");
}

#[test]
fn a_plan_run_out_of_order_by_three_processes_at_once_gives_the_one_go_table() {
    let t = tempfile::tempdir().unwrap();
    let data = tiny_scenes(t.path(), 6);
    let args = |out: &Path| tiny_experiment("eta", &data, out, "1", "0.34");
    let with = |base: Vec<String>, more: &[&str]| -> Vec<String> {
        base.into_iter().chain(more.iter().map(|m| m.to_string())).collect()
    };
    let one_go = t.path().join("one-go");
    ok(&strs(&args(&one_go)));

    let spread = t.path().join("spread");
    let plan_file = t.path().join("plan.json");
    let out = ok(&strs(&with(args(&spread), &["--plan", s(&plan_file)])));
    assert!(out.contains("8 jobs: 4 runs of the table and 4 pre-trainings"), "{out}");
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&plan_file).unwrap()).unwrap();
    let jobs = plan["jobs"].as_array().unwrap();
    assert_eq!(jobs.len(), 8);
    for j in jobs {
        let c = j["command"].as_str().unwrap();
        assert!(c.ends_with(&format!("--run {}", j["index"])) && !c.contains("--plan"), "{c}");
        if j["kind"] == "train" {
            let deps = j["depends_on"].as_array().unwrap();
            assert!(deps.len() == 1 && jobs[deps[0].as_u64().unwrap() as usize]["kind"] == "pcl", "{j}");
        }
    }
    assert!(!spread.join("runs").exists(), "a plan runs nothing");
    let early = ok(&strs(&with(args(&spread), &["--collect"])));
    assert!(early.contains("4 run(s) of the table have not finished yet"), "{early}");

    // Three processes, each its own order: backwards, forwards, the train jobs first;
    // each job's PCL dependency is run by whoever comes first, the others wait for it.
    let orders: [Vec<usize>; 3] = [(0..8).rev().collect(), (0..8).collect(), vec![1, 3, 5, 7, 0, 2, 4, 6]];
    std::thread::scope(|sc| {
        for order in &orders {
            let base = args(&spread);
            sc.spawn(move || {
                for k in order {
                    let a = with(base.clone(), &["--run", &k.to_string()]);
                    ok_at_once(&a.iter().map(String::as_str).collect::<Vec<_>>());
                }
            });
        }
    });
    let leftovers: Vec<_> = walk_files(&spread).into_iter().filter(|p| s(p).ends_with(".lock")).collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    ok(&strs(&with(args(&spread), &["--collect"])));
    let table = |d: &Path| std::fs::read_to_string(d.join("results.md")).unwrap();
    assert_eq!(table(&spread), table(&one_go));
    // Another experiment's settings in the same folder are refused.
    let mut other = with(args(&spread), &["--run", "0"]);
    other[8] = "3".into(); // --budget-steps
    let e = fails(&strs(&other));
    assert!(e.contains("another experiment's settings"), "{e}");
}

/// An experiment in miniature: 1 seed, 2 steps per run and per PCL encoder, gt-small at 64².
#[rustfmt::skip] // flag and value on one line
fn tiny_experiment(name: &str, data: &str, out: &Path, threads: &str, test_fraction: &str) -> Vec<String> {
    let v = [
        "experiment", name, data, "--out", s(out), "--seeds", "1", "--budget-steps", "2", "--pcl-steps", "2",
        "--network", "gt-small", "--size", "64", "--batch-size", "4", "--threads", threads,
        "--split", "image-wise", "--test-fraction", test_fraction,
    ];
    v.iter().map(|a| a.to_string()).collect()
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

fn walk_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk_files(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// Every recipe file of `recipes/` in miniature (`--miniature`: one seed, one fold, a few
/// steps and scenes, every stage run) on the real data it names: the table holds every arm
/// and comparison, a rerun trains nothing, and `--collect` writes the same table.
#[test]
fn every_recipe_runs_in_miniature_and_its_table_holds_its_arms_and_comparisons() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let Some(base) = shared_data("") else { return };
    let mut files: Vec<PathBuf> = std::fs::read_dir(root.join("recipes"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 3, "{files:?}");
    let t = tempfile::tempdir().unwrap();
    // One folder of shared stages for all: recipes with the same scenes reuse them.
    let shared_stages = t.path().join("shared");
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        let recipe: toml::Value = toml::from_str(&text).unwrap();
        let name = recipe["name"].as_str().unwrap();
        assert_eq!(Some(name), file.file_stem().and_then(|s| s.to_str()), "a recipe is named by its file");
        // The recipe's data path is from the repository root; here from wherever the data is.
        let local = t.path().join(format!("{name}.toml"));
        std::fs::write(&local, text.replace("\"../shared/data/", &format!("\"{}/", base.display()))).unwrap();
        let out = t.path().join(name);
        let args = [
            "experiment",
            "--config",
            s(&local),
            "--miniature",
            "--shared",
            s(&shared_stages),
            "--out",
            s(&out),
        ];
        let table = ok(&args);
        assert!(table.contains(&format!("# Recipe `{name}`")), "{table}");
        // A recipe's test-time augmentation scores the folds a second time, in a section of its own.
        if let Some(tta) = recipe.get("tta").and_then(|v| v.as_str()) {
            let at = table
                .find(&format!("with test-time augmentation (`{tta}`"))
                .unwrap_or_else(|| panic!("{name}: no TTA section:\n{table}"));
            for arm in recipe["arms"].as_array().unwrap() {
                assert!(table[at..].contains(&format!("| {} |", arm["name"].as_str().unwrap())), "{name}");
            }
            // Beside it, what the validation part (not the held-out images) says of it.
            assert!(table[at..].contains("What decides whether to keep it"), "{name}:\n{table}");
        }
        for arm in recipe["arms"].as_array().unwrap() {
            let arm = arm["name"].as_str().unwrap();
            assert!(table.contains(&format!("| {arm} |")), "{name}: no row {arm}:\n{table}");
        }
        for pair in recipe["compare"].as_array().unwrap() {
            let (a, b) = (pair[0].as_str().unwrap(), pair[1].as_str().unwrap());
            let line = table.lines().find(|l| l.starts_with(&format!("**{a} − {b}**, paired")));
            let line = line.unwrap_or_else(|| panic!("{name}: no {a} − {b}:\n{table}"));
            // A miniature's one fold still gives a paired lead.
            assert!(
                line.contains("seed 0: ") && line.contains("(1 fold)") && line.contains("sign test p = "),
                "{line}"
            );
        }
        if recipe.get("synthetic").is_some() {
            assert!(table.contains("zero-shot"), "{name}: the synthetic stage is scored as it is:\n{table}");
        }
        let results = std::fs::read_to_string(out.join("results.md")).unwrap();
        assert_eq!(
            results.trim(),
            table.lines().take_while(|l| !l.starts_with("wrote ")).collect::<Vec<_>>().join("\n").trim()
        );
        // A rerun finds every job finished (each job's plain line off a terminal says so);
        // --collect writes the same table.
        let o = gtpcl(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        let jobs: Vec<&str> = err.lines().filter(|l| l.starts_with("run ")).collect();
        assert!(o.status.success() && !jobs.is_empty(), "{name}: {err}");
        assert!(jobs.iter().all(|l| l.contains(": already done: ")), "{name}: the rerun trained:\n{err}");
        let mut collect = args.to_vec();
        collect.push("--collect");
        ok(&collect);
        assert_eq!(std::fs::read_to_string(out.join("results.md")).unwrap(), results);
    }
    // The scenes were made once for every recipe that names the same ones: one folder a look.
    let looks: std::collections::BTreeSet<String> = files
        .iter()
        .map(|f| toml::from_str::<toml::Value>(&std::fs::read_to_string(f).unwrap()).unwrap())
        .filter_map(|r| r.get("scenes").map(|s| format!("{:?} {:?}", s.get("appearance"), s.get("lab"))))
        .collect();
    let scenes: Vec<_> = std::fs::read_dir(shared_stages.join("scenes")).unwrap().collect();
    assert_eq!(scenes.len(), looks.len(), "{scenes:?} for {looks:?}");
    // One recipe against another: the arms they share paired seed by seed and image by image.
    let (a, b) = (t.path().join("cornell-appearance"), t.path().join("cornell-folders"));
    let local = t.path().join("cornell-appearance.toml");
    let run = |baseline: &Path, good: bool| {
        let (shared, out) = (s(&shared_stages), s(&a));
        let v = ["experiment", "--config", s(&local), "--miniature", "--shared", shared, "--out", out];
        let v = [&v[..], &["--collect", "--against", s(baseline)]].concat();
        if good {
            ok(&v)
        } else {
            fails(&v)
        }
    };
    let against = run(&b, true);
    assert!(against.contains(&format!("## Against `{}`", b.display())), "{against}");
    for arm in ["GT-PCL[J]", "GR-ConvNet"] {
        assert!(
            against.contains(&format!("**{arm} − {arm} (baseline)**, paired (zero-shot): seed 0: ")),
            "{against}"
        );
    }
    assert!(std::fs::read_to_string(a.join("results.md")).unwrap().contains("## Against"));
    let err = run(&t.path().join("nowhere"), false);
    assert!(err.contains("nowhere") && err.contains("no finished run"), "{err}");
    // A flag the recipe sets is refused beside it, not silently overridden.
    let err =
        fails(&["experiment", "--config", s(&files[0]), "--seeds", "5", "--out", s(&t.path().join("x"))]);
    assert!(err.contains("--seeds") && err.contains("--config"), "{err}");
    let err = fails(&["experiment", "--out", s(&t.path().join("x"))]);
    assert!(err.contains("--config") || err.contains("<NAME>"), "{err}");
}

/// The recipes in folders of `recipes/` (studies of one question, e.g. `recipes/look/`, not
/// run in miniature here): each is named by its file and makes a plan.
#[test]
fn every_recipe_in_a_folder_of_recipes_makes_a_plan() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../recipes");
    let Some(base) = shared_data("") else { return };
    let t = tempfile::tempdir().unwrap();
    let mut n = 0;
    for dir in std::fs::read_dir(&root).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir()) {
        for file in std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()) {
            if file.extension().is_none_or(|x| x != "toml") {
                continue;
            }
            let text = std::fs::read_to_string(&file).unwrap();
            let recipe: toml::Value = toml::from_str(&text).unwrap();
            let name = recipe["name"].as_str().unwrap();
            assert_eq!(
                Some(name),
                file.file_stem().and_then(|s| s.to_str()),
                "a recipe is named by its file"
            );
            // The recipe's data path is from the repository root; here from wherever the data is.
            let local = t.path().join(format!("{name}.toml"));
            std::fs::write(&local, text.replace("\"../shared/data/", &format!("\"{}/", base.display())))
                .unwrap();
            let plan = t.path().join(format!("{name}.plan.json"));
            let out = t.path().join(name);
            ok(&["experiment", "--config", s(&local), "--out", s(&out), "--plan", s(&plan)]);
            assert!(std::fs::read_to_string(&plan).unwrap().contains("\"zero-shot\""), "{name}");
            n += 1;
        }
    }
    assert!(n >= 5, "{n} recipes in folders");
}
