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
            "--recipe",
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

/// scripts/bridge.sh SEED 0 ARM in miniature (64², 2 image-wise folds, 2 steps a stage) on
/// `data` (also its synthetic scenes), with more settings in `env`; its output, or the
/// failure's.
fn bridge_sh(data: &str, out: &Path, arm: &str, env: &[(&str, &str)]) -> (bool, String) {
    let _turn = gtpcl_turn();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let o = Command::new("bash")
        .arg(root.join("scripts/bridge.sh"))
        .args(["0", arm])
        .env("B", env!("CARGO_BIN_EXE_gtpcl"))
        .env("DATA", data)
        .env("SYNTH", data)
        .env("OUT", out)
        .env("MODALITY", "rgb")
        .env("FOLDS", "2")
        .env("SIZE", "64")
        .env("SYNTH_STEPS", "2")
        .env("REAL_STEPS", "2")
        .env("PCL_STEPS", "2")
        .envs(env.iter().copied())
        .output()
        .unwrap();
    (
        o.status.success(),
        format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)),
    )
}

/// scripts/bridge_table.py OUT 2 [FINE]: its stdout.
fn bridge_table(out: &Path, fine: &[&str]) -> String {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let o = Command::new("python3")
        .arg(root.join("scripts/bridge_table.py"))
        .arg(out)
        .arg("2")
        .args(fine)
        .output()
        .unwrap();
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// scripts/paired_images.py on two arms' fine-tuning folders of 2 folds: each fold's top-1 is
/// its report's, the discordant images account for the difference, and a missing fold is refused.
fn paired_images_agree_with_the_reports(a: &Path, b: &Path) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let run = |args: &[&Path]| {
        Command::new("python3")
            .arg(root.join("scripts/paired_images.py"))
            .args(args)
            .arg("2")
            .output()
            .unwrap()
    };
    let o = run(&[a, b]);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{text}{}", String::from_utf8_lossy(&o.stderr));
    let top1 = |run: &Path, k: usize| {
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(run.join(format!("fold{k}/report.json"))).unwrap())
                .unwrap();
        100.0 * r["test"]["best"]["topk"][0].as_f64().unwrap()
    };
    for k in 0..2 {
        let row =
            text.lines().find(|l| l.starts_with(&format!("| {k} | "))).unwrap_or_else(|| panic!("{text}"));
        let cells: Vec<f64> = row.split('|').filter_map(|c| c.trim().parse().ok()).collect();
        // fold, images, A top-1, B top-1, only A, only B, p
        assert_eq!(cells.len(), 7, "{row}");
        assert!((cells[2] - top1(a, k)).abs() < 0.051 && (cells[3] - top1(b, k)).abs() < 0.051, "{row}");
        let from_pairs = 100.0 * (cells[4] - cells[5]) / cells[1];
        assert!((cells[2] - cells[3] - from_pairs).abs() < 0.11, "{row}");
        assert!((0.0..=1.0).contains(&cells[6]), "{row}");
    }
    assert!(text.lines().any(|l| l.starts_with("| all | ")), "{text}");
    let missing = run(&[a, &a.join("nowhere")]);
    assert!(!missing.status.success(), "a missing fold was not refused");
    assert!(String::from_utf8_lossy(&missing.stderr).contains("fold0/report.json: no such file"));
}

#[test]
fn the_bridge_recipe_runs_every_stage_resumes_and_its_table_reads_the_folders() {
    // scripts/bridge.sh (the README's #13 tables) in miniature: PCL, the synthetic stage,
    // zero-shot scoring and fine-tuning on two image-wise folds; then scripts/bridge_table.py.
    let t = tempfile::tempdir().unwrap();
    let data = tiny_scenes(t.path(), 4);
    let out = t.path().join("bridge");
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let bridge_with = |arm: &str, env: &[(&str, &str)]| {
        let (ok, text) = bridge_sh(&data, &out, arm, env);
        assert!(ok, "bridge.sh 0 {arm} failed:\n{text}");
        text
    };
    let bridge = |arm: &str| bridge_with(arm, &[]);
    bridge("j");
    for k in 0..2 {
        assert!(out.join(format!("s0/zero-j{k}.json")).is_file());
        let report = std::fs::read_to_string(out.join(format!("s0/bridge-j/fold{k}/report.json"))).unwrap();
        assert!(report.contains("\"test\""), "{report}");
        let cfg = std::fs::read_to_string(out.join(format!("s0/bridge-j/fold{k}/config.json"))).unwrap();
        assert!(cfg.contains("synth-j/last.safetensors"), "{cfg}");
        // The fine-tuning validated its starting weights before its first step.
        let metrics =
            std::fs::read_to_string(out.join(format!("s0/bridge-j/fold{k}/metrics.jsonl"))).unwrap();
        assert!(metrics.starts_with("{\"kind\":\"start\""), "{metrics}");
    }
    assert!(out.join("s0/pcl/encoder.safetensors").is_file());
    // A second run finds every stage finished and trains nothing.
    let again = bridge("j");
    assert!(!again.contains("step"), "{again}");
    let bad =
        Command::new("bash").arg(root.join("scripts/bridge.sh")).args(["0", "resnet"]).output().unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("unknown arm resnet"));
    // scripts/bridge_table.py on the run folders, with its optional fine-tuning name.
    let table_of = |fine: &[&str]| bridge_table(&out, fine);
    let table = table_of(&[]);
    assert!(table.contains("## GT-PCL[J]") && table.contains("seed 0: zero-shot"), "{table}");
    assert!(table.contains("fine: mean over 1 seeds"), "{table}");
    // The `last` checkpoints beside `best`: per seed and their mean over the seeds.
    assert!(table.contains(") | last ") && table.contains("last: mean over 1 seeds"), "{table}");
    assert!(!table.contains("GT-PCL[J] - "), "a lead printed with one arm:\n{table}");
    // A second arm on the same seed: the table gives GT-PCL[J]'s paired lead over it.
    bridge("gg");
    let table = table_of(&[]);
    let lead = table.lines().find(|l| l.starts_with("GT-PCL[J] - GG-CNN, fine-tuned: seed 0 "));
    assert!(table.contains("## GG-CNN") && lead.is_some_and(|l| l.ends_with(" over 1 seeds")), "{table}");
    assert!(table.lines().any(|l| l.starts_with("GT-PCL[J] - GG-CNN, last: seed 0 ")), "{table}");

    // A variant of the fine-tuning (the balanced loss) in folders of its own, on the same
    // PCL and synthetic stages.
    let synth_report = out.join("s0/synth-j/report.json");
    let before = std::fs::metadata(&synth_report).unwrap().modified().unwrap();
    bridge_with("j", &[("FINE_LOSS", "balanced"), ("FINE", "bal")]);
    assert_eq!(
        std::fs::metadata(&synth_report).unwrap().modified().unwrap(),
        before,
        "the synthetic stage reran"
    );
    let cfg = std::fs::read_to_string(out.join("s0/bal-j/fold1/config.json")).unwrap();
    assert!(cfg.contains("\"balanced\""), "{cfg}");
    let table = table_of(&["bal"]);
    assert!(table.contains("seed 0: zero-shot"), "{table}");
    // Every label kept (LABEL_RATIO), again in folders of its own.
    bridge_with("gg", &[("LABEL_RATIO", "1"), ("FINE", "dense")]);
    let cfg = std::fs::read_to_string(out.join("s0/dense-gg/fold0/config.json")).unwrap();
    assert!(cfg.contains("\"label_ratio\": 1.0"), "{cfg}");
    let cfg = std::fs::read_to_string(out.join("s0/bal-j/fold0/config.json")).unwrap();
    assert!(cfg.contains("\"label_ratio\": 0.3"), "{cfg}");
}

#[test]
fn the_bridge_recipe_without_a_synthetic_stage_pretrains_on_each_folds_own_images() {
    // PCL_ON=fold, SYNTH_STEPS=0: per fold, PCL on that fold's training images only, then
    // training on its sparse labels from that encoder (GT-PCL[J]) or from scratch (GT).
    let t = tempfile::tempdir().unwrap();
    let data = tiny_scenes(t.path(), 4);
    let out = t.path().join("domain");
    let env = [("PCL_ON", "fold"), ("SYNTH_STEPS", "0")];
    for arm in ["j", "gt"] {
        let (ok, text) = bridge_sh(&data, &out, arm, &env);
        assert!(ok, "bridge.sh 0 {arm} failed:\n{text}");
    }
    for k in 0..2 {
        let pcl = std::fs::read_to_string(out.join(format!("s0/pcl-fold{k}/config.json"))).unwrap();
        assert!(pcl.contains(&format!("fold{k}.json")), "PCL on the fold's split: {pcl}");
        let r = read_json(&out.join(format!("s0/pcl-fold{k}/report.json")));
        let split = read_json(&out.join(format!("folds/fold{k}.json")));
        assert_eq!(r["images"], split["train"].as_array().unwrap().len(), "the held-out images left out");
        let cfg = std::fs::read_to_string(out.join(format!("s0/bridge-j/fold{k}/config.json"))).unwrap();
        assert!(cfg.contains(&format!("pcl-fold{k}/encoder.safetensors")), "{cfg}");
        assert!(!out.join(format!("s0/zero-j{k}.json")).exists(), "no zero-shot without a synthetic stage");
    }
    assert!(!out.join("s0/synth-j").exists() && !out.join("s0/pcl").exists());
    let table = bridge_table(&out, &[]);
    assert!(table.contains("seed 0: zero-shot - | fine-tuned"), "{table}");
    assert!(table.contains("no synthetic stage") && table.contains(", PCL "), "{table}");
    assert!(table.lines().any(|l| l.starts_with("GT-PCL[J] - GT, fine-tuned: seed 0 ")), "{table}");
    paired_images_agree_with_the_reports(&out.join("s0/bridge-j"), &out.join("s0/bridge-gt"));
    let curves = bridge_table(&out, &["bridge", "--curves"]);
    let by_epoch =
        curves.lines().filter(|l| l.contains("validation top-1 by epoch, mean over 2 fold runs: "));
    assert_eq!(by_epoch.count(), 2, "one validation curve per arm:\n{curves}");
    // PRECISION=bf16 reaches every stage (the per-fold PCL and the fine-tuning); fp32 is the default.
    let fp32 = std::fs::read_to_string(out.join("s0/bridge-gt/fold0/config.json")).unwrap();
    assert!(fp32.contains("\"precision\": \"fp32\""), "{fp32}");
    let half = t.path().join("bf16");
    let (ok, text) = bridge_sh(&data, &half, "j", &[env[0], env[1], ("PRECISION", "bf16")]);
    assert!(ok, "bridge.sh 0 j in bf16 failed:\n{text}");
    for stage in ["pcl-fold1", "bridge-j/fold1"] {
        let cfg = std::fs::read_to_string(half.join(format!("s0/{stage}/config.json"))).unwrap();
        assert!(cfg.contains("\"precision\": \"bf16\""), "{stage}: {cfg}");
    }
    // A synthetic stage per fold is refused, not run.
    let (ok, text) = bridge_sh(&data, &out, "j", &[("PCL_ON", "fold")]);
    assert!(!ok && text.contains("PCL_ON=fold needs SYNTH_STEPS=0"), "{text}");
    // FOLD=K trains that fold only (two arms interleaved fold by fold); a fold the split lacks
    // is refused before anything runs.
    let (ok, text) = bridge_sh(&data, &out, "gt", &[env[1], ("FOLD", "1"), ("FINE", "one")]);
    assert!(ok, "bridge.sh 0 gt with FOLD=1 failed:\n{text}");
    assert!(out.join("s0/one-gt/fold1/report.json").is_file() && !out.join("s0/one-gt/fold0").exists());
    let (ok, text) = bridge_sh(&data, &out, "gt", &[env[1], ("FOLD", "2"), ("FINE", "two")]);
    assert!(!ok && text.contains("FOLD 2: not a fold of 0..1"), "{text}");
    assert!(!out.join("s0/two-gt").exists(), "a refused FOLD trained");
}
