//! Training runs: exact resume after kills, the NaN guard, bad configs, a full disk, bf16, progress lines.

use super::*;

/// A small tmpfs, unmounted when dropped; `None` where mounting is not permitted.
struct SmallDisk(PathBuf);

impl SmallDisk {
    fn mount(dir: &Path, bytes: usize) -> Option<SmallDisk> {
        std::fs::create_dir_all(dir).unwrap();
        let st = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes}"), "tmpfs", s(dir)])
            .status()
            .ok()?;
        st.success().then(|| SmallDisk(dir.to_path_buf()))
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn train_writes_a_run_and_resume_after_kills_matches_an_uninterrupted_run() {
    let t = tempfile::tempdir().unwrap();
    let data = tiny_scenes(t.path(), 12);
    let a = t.path().join("a");
    let t0 = std::time::Instant::now();
    let out = ok(&quick_train(&data, s(&a), &["--checkpoint-every", "1"]));
    let uninterrupted = t0.elapsed();
    assert!(out.contains("best val top-1"), "{out}");
    for f in [
        "config.json",
        "metrics.jsonl",
        "last.safetensors",
        "best.safetensors",
        "model_card.json",
        "report.json",
        "report.md",
    ] {
        assert!(a.join(f).is_file(), "{f} missing");
    }
    assert!(png_size(&a.join("curves.png")).1 > 600);
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("model_card.json")).unwrap()).unwrap();
    assert_eq!(card["modality"], "rgbd");
    assert_eq!(card["input_size"], 64);
    assert_eq!(card["data"]["label_ratio"], 0.3);
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["optim"]["lr"], 1e-4);

    // The same run, killed with SIGKILL several times and resumed each time.
    let b = t.path().join("b");
    let args = quick_train(&data, s(&b), &["--checkpoint-every", "1"]);
    // Each process's stderr goes to a file (the last one's is shown if it fails).
    let err_file = t.path().join("child.err");
    let spawn = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_gtpcl"))
            .args(args)
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(&err_file).unwrap())
            .spawn()
            .unwrap()
    };
    let mut child = spawn(&args);
    let mut kills = 0;
    // The uninterrupted run's time is only an estimate (tests run side by side); when a
    // run ends before its first kill, it is started afresh with the kill points halved.
    let mut scale = 1.0;
    // Kill points drawn at random over the run (its start-up included), a new draw on
    // every test run; the seed is printed so that a failing sequence can be replayed.
    use rand::{Rng, SeedableRng};
    let seed: u64 = std::env::var("GTPCL_KILL_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or_else(|| {
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64
    });
    eprintln!("kill points from seed {seed} (GTPCL_KILL_SEED={seed} replays them)");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    while kills < 4 {
        std::thread::sleep(uninterrupted.mul_f64(scale * rng.gen_range(0.2..0.5)));
        if child.try_wait().unwrap().is_some() {
            if kills > 0 || scale < 0.1 {
                break;
            }
            scale /= 2.0;
            child = spawn(&[args.clone(), vec!["--force"]].concat());
            continue;
        }
        child.kill().unwrap();
        child.wait().unwrap();
        kills += 1;
        // A reader never sees part of a checkpoint: it is either absent or whole.
        let resume_args: Vec<&str> = if b.join("last.safetensors").exists() {
            ok(&["eval", &data, "--checkpoint", s(&b.join("last.safetensors")), "--top-k", "1"]);
            vec!["train", "--out", s(&b), "--resume", "--threads", "2"]
        } else {
            let mut v = args.clone();
            v.push("--force");
            v
        };
        child = spawn(&resume_args);
    }
    let status = child.wait().unwrap();
    assert!(
        status.success(),
        "the last run after {kills} kills failed (seed {seed}): {}",
        std::fs::read_to_string(&err_file).unwrap_or_default()
    );
    assert!(kills >= 1, "the run finished before it could be killed; make it longer (seed {seed})");
    assert_eq!(metrics_without_timing(&a), metrics_without_timing(&b), "after {kills} kills (seed {seed})");
    let rows = metrics_without_timing(&a);
    assert_eq!(rows.iter().filter(|r| r["kind"] == "epoch").count(), 6);

    // An existing run is not overwritten without --force.
    let e = fails(&quick_train(&data, s(&a), &[]));
    assert!(e.contains("already holds a run") && e.contains("--force"), "{e}");

    // Eval and predict with the checkpoint.
    let best = a.join("best.safetensors");
    let json = t.path().join("eval.json");
    let cases = t.path().join("cases.png");
    let sub = t.path().join("submission");
    let out = ok(&[
        "eval",
        &data,
        "--checkpoint",
        s(&best),
        "--run-split",
        "--json",
        s(&json),
        "--cases",
        s(&cases),
        "--jacquard-submission",
        s(&sub),
        "--save-predictions",
        s(&t.path().join("saved.json")),
    ]);
    assert!(out.contains("top-1 accuracy") && out.contains("trial success"), "{out}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // One scorer: the same grasps scored from the file give the same report, image by
    // image and trial by trial, as the checkpoint's single pass did.
    let again = t.path().join("again.json");
    let saved = t.path().join("saved.json");
    let split_file = a.join("split.json");
    ok(&["eval", &data, "--predictions", s(&saved), "--split", s(&split_file), "--json", s(&again)]);
    let again: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&again).unwrap()).unwrap();
    assert_eq!(report, again);
    // Openings capped below the gripper's 4 mm minimum: each image's one wide grasp reaches
    // the trial at 1 mm and is out of range there.
    let wide: serde_json::Map<String, serde_json::Value> = report["images"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            let g = serde_json::json!({"x_px": 96.0, "y_px": 96.0, "angle_rad": 0.0, "opening_px": 100.0, "jaw_px": 20.0, "quality": 0.9});
            (e["id"].as_str().unwrap().to_string(), serde_json::json!([g]))
        })
        .collect();
    let (wide_file, capped) = (t.path().join("wide.json"), t.path().join("capped.json"));
    std::fs::write(&wide_file, serde_json::Value::Object(wide).to_string()).unwrap();
    let out = ok(&[
        "eval",
        &data,
        "--predictions",
        s(&wide_file),
        "--split",
        s(&split_file),
        "--max-opening-mm",
        "1",
        "--json",
        s(&capped),
    ]);
    assert!(out.contains("at most 1 mm") && out.contains("trial success   0.0%"), "{out}");
    let capped: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&capped).unwrap()).unwrap();
    for e in capped["images"].as_array().unwrap() {
        let (verdict, mm) = (&e["trial"]["verdict"], e["trial"]["opening_mm"].as_f64());
        assert!(verdict == "opening-out-of-range" && mm.is_some_and(|mm| (mm - 1.0).abs() < 1e-9), "{e}");
    }
    let split: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("split.json")).unwrap()).unwrap();
    assert_eq!(report["summary"]["images"], split["test"].as_array().unwrap().len());
    assert!(png_size(&cases).0 >= 64);
    assert_eq!(std::fs::read_dir(&sub).unwrap().count(), split["test"].as_array().unwrap().len());

    let id = split["test"][0].as_str().unwrap();
    let scene = std::fs::read_dir(&data)
        .unwrap()
        .map(|d| d.unwrap().path())
        .filter(|d| d.is_dir())
        .flat_map(|d| std::fs::read_dir(d).unwrap())
        .map(|f| f.unwrap().path())
        .find(|p| p.to_string_lossy().ends_with(&format!("{id}_RGB.png")))
        .unwrap();
    let depth = PathBuf::from(scene.to_string_lossy().replace("_RGB.png", "_perfect_depth.tiff"));
    let (pj, pp) = (t.path().join("p.json"), t.path().join("p.png"));
    let predict = ["predict", "--checkpoint", s(&best), "--rgb", s(&scene), "--depth", s(&depth)];
    ok(&[&predict[..], &["--json", s(&pj), "--png", s(&pp)]].concat());
    let p: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&pj).unwrap()).unwrap();
    assert!(p["grasps"].is_array());
    // The 192² source enlarged (5×, to 960 px) beside a column of three 317 px maps: readable.
    let (w, h) = png_size(&pp);
    assert_eq!((w, h), (960 + 4 + 317, 960), "overlay {w}×{h}");
    let e = fails(&["predict", "--checkpoint", s(&best), "--rgb", s(&scene)]);
    assert!(e.contains("give --depth"), "{e}");
    let e = fails(&[&predict[..], &["--max-opening-mm", "85"]].concat());
    assert!(e.contains("max_opening_mm") && e.contains("give --intrinsics"), "{e}");
}

#[test]
fn a_non_finite_loss_stops_the_run_and_keeps_the_last_good_checkpoint() {
    let t = tempfile::tempdir().unwrap();
    let data = tiny_scenes(t.path(), 6);
    let run = t.path().join("nan");
    let e = fails(&quick_train(&data, s(&run), &["--lr", "1e30", "--checkpoint-every", "1"]));
    assert!(e.contains("the loss is") && e.contains("last good checkpoint is kept"), "{e}");
    let last = run.join("last.safetensors");
    assert!(last.is_file());
    ok(&["eval", &data, "--checkpoint", s(&last), "--top-k", "1"]);
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn train_with_a_teacher_adds_its_pseudo_labels_and_reports_their_precision() {
    let t = tempfile::tempdir().unwrap();
    let data = tiny_scenes(t.path(), 6);
    let teacher = t.path().join("teacher");
    let ggcnn = |out: &Path, extra: &[&str]| -> Vec<String> {
        let o = s(out).to_string();
        let mut v: Vec<String> = tiny_ggcnn(&data, &o, &["--label-ratio", "0.3", "--val-fraction", "0.3"])
            .iter()
            .map(|x| x.to_string())
            .collect();
        v.extend(extra.iter().map(|x| x.to_string()));
        v
    };
    ok(&strs(&ggcnn(&teacher, &[])));
    let best = teacher.join("best.safetensors");
    let student = t.path().join("student");
    let extra = ["--teacher", s(&best), "--pseudo-threshold", "0.000001", "--pseudo-per-image", "2"];
    ok(&strs(&ggcnn(&student, &[&extra[..], &["--teacher-tta", "flip"]].concat())));
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(student.join("pseudo_labels.json")).unwrap()).unwrap();
    assert_eq!(file["settings"]["per_image"], 2);
    assert_eq!(file["settings"]["tta"], "flip");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(student.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["pseudo"], file["summary"]);
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(student.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["data"]["pseudo"]["teacher"], s(&best));
    // eval's peak threshold: above every quality, no image gets a grasp; outside [0, 1), refused.
    let o = ok(&["eval", &data, "--checkpoint", s(&best), "--threshold", "0.99999"]);
    let images = o.lines().find_map(|l| l.strip_prefix("images")).unwrap().trim().to_string();
    assert!(o.contains(&format!("no prediction   {images} images")), "{o}");
    let e = fails(&["eval", &data, "--checkpoint", s(&best), "--threshold", "1.5"]);
    assert!(e.contains("--threshold") && e.contains("[0, 1)"), "{e}");
    let e = fails(&["train", &data, "--out", s(&t.path().join("x")), "--pseudo-threshold", "0.5"]);
    assert!(e.contains("--teacher"), "{e}");
    let e = fails(&strs(&ggcnn(&t.path().join("y"), &["--teacher", s(&best), "--pseudo-threshold", "2"])));
    assert!(e.contains("data.pseudo.threshold"), "{e}");
}

#[test]
fn bad_training_configs_name_the_field_or_line() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("run");
    let e = fails(&["train", "nowhere", "--out", s(&out), "--lr=-1"]);
    assert!(e.contains("optim.lr"), "{e}");
    let toml = t.path().join("c.toml");
    std::fs::write(&toml, "[data]\ndir = \"x\"\n[network]\nnetwork = \"gt\"\nin_channels = 4\nwidht = 3\n")
        .unwrap();
    let e = fails(&["train", "--config", s(&toml), "--out", s(&out)]);
    // The network table is one tagged value: the parser points at its header line.
    assert!(e.contains("c.toml") && e.contains("widht") && e.contains("line 3"), "{e}");
    std::fs::write(
        &toml,
        "[data]\ndir = \"x\"\nmodality = \"rgb\"\n[network]\nnetwork = \"gg-cnn\"\nin_channels = 4\n",
    )
    .unwrap();
    let e = fails(&["train", "--config", s(&toml), "--out", s(&out)]);
    assert!(e.contains("network.in_channels") && e.contains("rgb"), "{e}");
    let e = fails(&["train", "--out", s(&t.path().join("none")), "--resume"]);
    assert!(e.contains("nothing to resume"), "{e}");
    let e = fails(&["eval", "x", "--checkpoint", s(&toml)]);
    assert!(e.contains("cannot open dataset") || e.contains("c.toml"), "{e}");
}

#[test]
fn a_full_disk_fails_the_run_with_a_clear_error_and_keeps_the_last_good_checkpoint() {
    let t = tempfile::tempdir().unwrap();
    let data = tiny_scenes(t.path(), 8);
    let Some(disk) = SmallDisk::mount(&t.path().join("disk"), 10 << 20) else {
        // CI sets this, so that there the test runs or fails, never skips.
        assert!(
            std::env::var_os("GTPCL_REQUIRE_FULL_DISK_TEST").is_none(),
            "mounting a tmpfs is not permitted here, and GTPCL_REQUIRE_FULL_DISK_TEST is set"
        );
        eprintln!("SKIPPED: mounting a tmpfs is not permitted here (needs root)");
        return;
    };
    // gt-small checkpoints are ~4 MB (weights + Adam moments): `last` and its temporary
    // file fit in 10 MB, but at the epoch's end `best` + `last` + the new `last` do not.
    let run = disk.0.join("run");
    let e = fails(&quick_train(&data, s(&run), &["--checkpoint-every", "1"]));
    assert!(e.contains("No space left on device"), "{e}");
    assert!(
        e.contains("last.safetensors") || e.contains("best.safetensors"),
        "the error names the file: {e}"
    );
    let leftovers: Vec<String> = std::fs::read_dir(&run)
        .unwrap()
        .map(|f| f.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "partial files left: {leftovers:?}");
    ok(&["eval", &data, "--checkpoint", s(&run.join("last.safetensors")), "--top-k", "1"]);
}

/// `--precision bf16` trains (autocast forward, fp32 loss and Adam), writes its precision
/// into the run's resolved config, and is deterministic: the same seed gives the same log.
#[test]
fn bf16_training_is_recorded_and_reproducible() {
    let t = tempfile::tempdir().unwrap();
    let data = tiny_scenes(t.path(), 6);
    let (a, b) = (t.path().join("a"), t.path().join("b"));
    for run in [&a, &b] {
        ok(&quick_train(&data, s(run), &["--max-steps", "3", "--precision", "bf16"]));
    }
    let cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["runtime"]["precision"], "bf16", "{cfg}");
    assert_eq!(metrics_without_timing(&a), metrics_without_timing(&b));
}

#[test]
fn off_a_terminal_long_commands_print_plain_progress_lines() {
    // stderr is a pipe here, as under nohup, CI or a cluster job: no bar, plain lines
    // with the whole run's position, rate and ETA (every update with the interval at 0).
    let t = tempfile::tempdir().unwrap();
    let scenes = tiny_scenes(t.path(), 6);
    let out = t.path().join("run");
    let tb = t.path().join("tb");
    let args = tiny_ggcnn(&scenes, s(&out), &["--tensorboard", s(&tb)]);
    let o = {
        let _turn = gtpcl_turn();
        Command::new(env!("CARGO_BIN_EXE_gtpcl"))
            .args(&args)
            .env("GTPCL_PROGRESS_SECONDS", "0")
            .output()
            .expect("the binary runs")
    };
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("train · epoch")).collect();
    assert!(lines.len() >= 3, "one line per step at interval 0:\n{err}");
    let last = lines.last().unwrap();
    assert!(last.contains(": 3/3 (100%)") && last.contains("img/s") && last.contains("eta 0s"), "{last}");
    assert!(!err.contains('\r') && !err.contains('\u{1b}'), "no terminal control codes in a log:\n{err:?}");
    // --tensorboard: one event file with the version record, 3 step losses and the epochs'.
    let files: Vec<_> = std::fs::read_dir(&tb).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let name = files[0].file_name().unwrap().to_string_lossy().into_owned();
    assert!(name.starts_with("events.out.tfevents."), "{name}");
    let bytes = std::fs::read(&files[0]).unwrap();
    let count = |tag: &[u8]| bytes.windows(tag.len()).filter(|w| *w == tag).count();
    assert_eq!((count(b"brain.Event:2"), count(b"train/loss")), (1, 3));
    assert!(count(b"epoch/train_loss") >= 1);
}
