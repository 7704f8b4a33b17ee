//! Integration tests of the `gtpcl` binary: each runs the real executable on real or
//! generated data in a temporary folder. Shared helpers at the top.
#![allow(clippy::print_stdout, clippy::print_stderr)] // tests report figures to whoever runs them

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the binary. The commands of all tests run one at a time: each uses both cores
/// (its libtorch threads and loaders), so two at once only contend (the file took 121 s
/// with two tests at a time against 87 s one after another); a test that needs
/// processes at once (the plan's) spawns them with [`ok_at_once`].
fn gtpcl(args: &[&str]) -> Output {
    let _turn = gtpcl_turn();
    spawn_gtpcl(args)
}

/// This test's turn to run a command (see [`gtpcl`]).
fn gtpcl_turn() -> std::sync::MutexGuard<'static, ()> {
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn spawn_gtpcl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gtpcl")).args(args).output().expect("the binary runs")
}

fn succeeded(args: &[&str], o: Output) -> String {
    let (out, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "gtpcl {args:?} failed:\n{out}\n{err}");
    out.into_owned()
}

fn ok(args: &[&str]) -> String {
    succeeded(args, gtpcl(args))
}

/// [`ok`] without waiting for the other tests' commands.
fn ok_at_once(args: &[&str]) -> String {
    succeeded(args, spawn_gtpcl(args))
}

fn fails(args: &[&str]) -> String {
    let o = gtpcl(args);
    assert!(!o.status.success(), "gtpcl {args:?} should fail");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn shared(sub: &str) -> String {
    let base = std::env::var_os("GTPCL_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    let p = base.join(sub);
    assert!(p.is_dir(), "real data folder {} is missing", p.display());
    p.to_string_lossy().into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn png_size(p: &Path) -> (u32, u32) {
    let b = std::fs::read(p).unwrap();
    assert_eq!(&b[1..4], b"PNG");
    (u32::from_be_bytes(b[16..20].try_into().unwrap()), u32::from_be_bytes(b[20..24].try_into().unwrap()))
}

#[test]
fn inspect_reports_real_counts() {
    let out = ok(&["dataset", "inspect", &shared("jacquard-samples")]);
    assert!(out.contains("images    28  objects 6"), "{out}");
    assert!(out.contains("bad       0 samples"), "{out}");
    let out = ok(&["dataset", "inspect", &shared("cornell-ivalab-rgb224")]);
    assert!(out.contains("images    493"), "{out}");
    assert!(out.contains("dropped   7 rectangles"), "{out}");
}

#[test]
fn render_writes_png_and_json() {
    let t = tempfile::tempdir().unwrap();
    let png = t.path().join("sheet.png");
    ok(&[
        "dataset",
        "render",
        &shared("jacquard-samples"),
        "--index",
        "2",
        "-o",
        s(&png),
        "--augment",
        "--label-ratio",
        "0.3",
    ]);
    // View + depth + 4 maps, 224 px each, 4 px gaps.
    assert_eq!(png_size(&png), (6 * 224 + 5 * 4, 224));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(t.path().join("sheet.json")).unwrap()).unwrap();
    assert_eq!(j["label_ratio"], 0.3);
    assert!(j["kept_rectangles"].as_u64().unwrap() < j["grasps_in_view"].as_array().unwrap().len() as u64);
    let e = fails(&["dataset", "render", &shared("jacquard-samples"), "--id", "nope", "-o", s(&png)]);
    assert!(e.contains("no sample with id `nope`"), "{e}");
}

#[test]
fn split_files_are_reproducible() {
    let t = tempfile::tempdir().unwrap();
    let (a, b) = (t.path().join("a.json"), t.path().join("b.json"));
    for p in [&a, &b] {
        ok(&[
            "dataset",
            "split",
            &shared("jacquard-samples"),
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
    let t = tempfile::tempdir().unwrap();
    let e = fails(&[
        "dataset",
        "render",
        &shared("jacquard-samples"),
        "--label-ratio",
        "0",
        "-o",
        s(&t.path().join("x.png")),
    ]);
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

/// A small synthetic dataset for training tests (Jacquard layout), made once per test.
fn tiny_scenes(dir: &Path, n: usize) -> String {
    let out = dir.join("scenes");
    ok(&["synth", "--out", s(&out), "--scenes", &n.to_string(), "--size", "192", "--seed", "5"]);
    out.to_string_lossy().into_owned()
}

/// Training flags of a quick deterministic run.
fn quick_train<'a>(data: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "train",
        data,
        "--out",
        out,
        "--network",
        "gt-small",
        "--size",
        "64",
        "--batch-size",
        "4",
        "--epochs",
        "6",
        "--seed",
        "3",
        "--threads",
        "2",
        "--label-ratio",
        "0.3",
    ];
    v.extend_from_slice(extra);
    v
}

/// The reproducible fields of a metrics log (wall-clock rates removed).
fn metrics_without_timing(run: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v.as_object_mut().unwrap().remove("images_per_s");
            v.as_object_mut().unwrap().remove("phase_ms");
            v
        })
        .collect()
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
    let spawn = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_gtpcl"))
            .args(args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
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
    assert!(child.wait().unwrap().success());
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
    ok(&[
        "predict",
        "--checkpoint",
        s(&best),
        "--rgb",
        s(&scene),
        "--depth",
        s(&depth),
        "--json",
        s(&pj),
        "--png",
        s(&pp),
    ]);
    let p: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&pj).unwrap()).unwrap();
    assert!(p["grasps"].is_array());
    // The 192² source enlarged to ≥ 512 px above three ≥ 512 px maps: readable.
    let (w, h) = png_size(&pp);
    assert!(w >= 3 * 512 && h >= 2 * 512, "overlay {w}×{h}");
    let e = fails(&["predict", "--checkpoint", s(&best), "--rgb", s(&scene)]);
    assert!(e.contains("give --depth"), "{e}");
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

/// A running `gtpcl serve`, killed when dropped.
struct Server {
    child: std::process::Child,
    addr: String,
}

impl Server {
    fn start(checkpoint: &Path, extra: &[&str]) -> Server {
        Server::spawn(checkpoint, extra, std::process::Stdio::null())
    }

    /// Like [`Server::start`], with stderr (the access log) written to `log`.
    fn start_logged(checkpoint: &Path, extra: &[&str], log: &Path) -> Server {
        Server::spawn(checkpoint, extra, std::fs::File::create(log).unwrap().into())
    }

    fn spawn(checkpoint: &Path, extra: &[&str], stderr: std::process::Stdio) -> Server {
        use std::io::BufRead;
        let mut child = Command::new(env!("CARGO_BIN_EXE_gtpcl"))
            .args(["serve", "--checkpoint", s(checkpoint), "--addr", "127.0.0.1:0", "--threads", "1"])
            .args(extra)
            .stdout(std::process::Stdio::piped())
            .stderr(stderr)
            .spawn()
            .unwrap();
        let mut line = String::new();
        std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        let addr =
            line.trim().strip_prefix("listening on http://").unwrap_or_else(|| panic!("{line}")).to_string();
        Server { child, addr }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn b64(bytes: &[u8]) -> String {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

fn post(addr: &str, body: &serde_json::Value) -> gtpcl_serve::client::Reply {
    gtpcl_serve::client::post_json(addr, "/v1/grasps", body.to_string().as_bytes()).unwrap()
}

/// Asserts a 4xx/5xx JSON error with this status, naming `field` (if given) and saying `says`.
fn api_error(r: &gtpcl_serve::client::Reply, status: u16, field: Option<&str>, says: &str) {
    let v = r.json();
    assert_eq!(r.status, status, "{v}");
    let doc = gtpcl_serve::openapi::spec();
    let schema = &doc["components"]["schemas"]["Error"];
    gtpcl_serve::openapi::validate(&doc, schema, &v, "error").unwrap();
    if let Some(f) = field {
        assert_eq!(v["field"], f, "{v}");
    }
    assert!(v["error"].as_str().unwrap().contains(says), "{v}");
}

#[test]
fn the_grasp_service_answers_every_endpoint_and_every_bad_input() {
    use gtpcl_serve::client::get;
    use gtpcl_serve::openapi::{response_schema, spec, validate};
    let t = tempfile::tempdir().unwrap();
    let data = tiny_scenes(t.path(), 6);
    let run = t.path().join("run");
    ok(&quick_train(&data, s(&run), &["--max-steps", "2"]));
    let ckpt = run.join("best.safetensors");
    let scene = std::fs::read_dir(&data).unwrap().map(|d| d.unwrap().path()).find(|d| d.is_dir()).unwrap();
    let file = |suffix: &str| {
        std::fs::read_dir(&scene)
            .unwrap()
            .map(|f| f.unwrap().path())
            .find(|p| p.to_string_lossy().ends_with(suffix))
            .unwrap()
    };
    let rgb = std::fs::read(file("_RGB.png")).unwrap();
    let depth = std::fs::read(file("_perfect_depth.tiff")).unwrap();
    let mask = std::fs::read(file("_mask.png")).unwrap(); // an 8-bit PNG: not a depth PNG
    let srv = Server::start(&ckpt, &["--max-body-mib", "1", "--max-megapixels", "0.1", "--queue", "2"]);
    let a = srv.addr.as_str();
    let doc = spec();

    let h = get(a, "/healthz").unwrap();
    assert_eq!(h.status, 200);
    validate(&doc, &response_schema(&doc, "get", "/healthz", "200").unwrap(), &h.json(), "healthz").unwrap();
    let m = get(a, "/v1/model").unwrap();
    assert_eq!(m.status, 200);
    validate(&doc, &response_schema(&doc, "get", "/v1/model", "200").unwrap(), &m.json(), "model").unwrap();
    assert_eq!(m.json()["input_size"], 64);
    api_error(&get(a, "/v2/nothing").unwrap(), 404, None, "no such endpoint");
    api_error(&get(a, "/v1/grasps").unwrap(), 405, None, "method not allowed");

    let k = serde_json::json!({"fx": 300.0, "fy": 300.0, "cx": 96.0, "cy": 96.0});
    let good = serde_json::json!({"rgb": b64(&rgb), "depth": b64(&depth), "intrinsics": k, "grasps": 3});
    let r = post(a, &good);
    assert_eq!(r.status, 200, "{}", r.json());
    let v = r.json();
    validate(&doc, &response_schema(&doc, "post", "/v1/grasps", "200").unwrap(), &v, "grasps").unwrap();
    assert_eq!(v["image"]["width"], 192);
    for g in v["grasps"].as_array().unwrap() {
        let z = g["pose"]["position"][2].as_f64().unwrap();
        assert!((0.5..2.0).contains(&z), "a table-top depth in metres: {g}");
    }
    let cropped = serde_json::json!({"rgb": b64(&rgb), "depth": b64(&depth), "crop": {"x": 64, "y": 32, "width": 96, "height": 128}});
    let r = post(a, &cropped);
    assert_eq!(r.status, 200, "{}", r.json());
    for g in r.json()["grasps"].as_array().unwrap() {
        let (x, y) = (g["x"].as_f64().unwrap(), g["y"].as_f64().unwrap());
        assert!((64.0..160.0).contains(&x) && (32.0..160.0).contains(&y), "grasp outside the crop: {g}");
        assert!(g["pose"].is_null(), "no intrinsics, no pose");
    }

    // Every malformed request gets a JSON error that says what is wrong.
    let with = |patch: serde_json::Value| {
        let mut v = serde_json::json!({"rgb": b64(&rgb), "depth": b64(&depth)});
        for (k, x) in patch.as_object().unwrap() {
            v[k] = x.clone();
        }
        v
    };
    let raw = |body: &[u8]| gtpcl_serve::client::post_json(a, "/v1/grasps", body).unwrap();
    api_error(&raw(b"{\"rgb\": "), 400, None, "not a valid grasp request");
    api_error(&raw(b"[1, 2]"), 400, None, "not a valid grasp request");
    api_error(
        &raw(b"{\"intrinsics\": {\"fx\": NaN, \"fy\": 1, \"cx\": 0, \"cy\": 0}}"),
        400,
        None,
        "not a valid",
    );
    api_error(&raw(b"{\"depth_scale\": 1e999}"), 400, None, "not a valid");
    api_error(&post(a, &with(serde_json::json!({"bogus": 1}))), 400, None, "unknown field `bogus`");
    api_error(&post(a, &with(serde_json::json!({"rgb": "***"}))), 400, Some("rgb"), "not valid base64");
    api_error(
        &post(a, &with(serde_json::json!({"rgb": b64(b"hello")}))),
        422,
        Some("rgb"),
        "neither a PNG, a TIFF nor a JPEG",
    );
    api_error(&post(a, &with(serde_json::json!({"rgb": b64(&rgb[..200])}))), 422, Some("rgb"), "PNG");
    api_error(
        &post(a, &with(serde_json::json!({"rgb": b64(&depth)}))),
        422,
        Some("rgb"),
        "must be a PNG or a JPEG",
    );
    api_error(&post(a, &with(serde_json::json!({"depth": b64(&mask)}))), 422, Some("depth"), "16-bit");
    api_error(
        &post(a, &with(serde_json::json!({"depth": serde_json::Value::Null}))),
        422,
        Some("depth"),
        "needs a depth image",
    );
    api_error(&post(a, &serde_json::json!({})), 422, Some("rgb"), "needs an RGB image (PNG or JPEG)");
    let small = gtpcl_data::io::encode_depth_tiff(
        &gtpcl_data::image::DepthImage::from_raw(100, 100, vec![0.8; 10_000]),
        0.0,
        gtpcl_data::io::DepthCompression::None,
    )
    .unwrap();
    api_error(
        &post(a, &with(serde_json::json!({"depth": b64(&small)}))),
        422,
        Some("depth"),
        "is 100×100 but the RGB image is 192×192",
    );
    let bad_k = serde_json::json!({"fx": 0.0, "fy": 300.0, "cx": 96.0, "cy": 96.0});
    api_error(&post(a, &with(serde_json::json!({"intrinsics": bad_k}))), 422, Some("intrinsics"), "`fx`");
    api_error(
        &post(a, &with(serde_json::json!({"intrinsics": {"fx": 1.0}}))),
        400,
        None,
        "missing field `fy`",
    );
    api_error(&post(a, &with(serde_json::json!({"grasps": 0}))), 422, Some("grasps"), "1..=100");
    api_error(&post(a, &with(serde_json::json!({"grasps": -3}))), 400, None, "not a valid");
    api_error(
        &post(a, &with(serde_json::json!({"depth_scale": -1.0}))),
        422,
        Some("depth_scale"),
        "positive",
    );
    let out = serde_json::json!({"x": 180, "y": 0, "width": 64, "height": 64});
    api_error(
        &post(a, &with(serde_json::json!({"crop": out}))),
        422,
        Some("crop"),
        "inside the 192×192 image",
    );
    let big = gtpcl_data::io::encode_rgb_png(&gtpcl_data::image::RgbImage::new(400, 400)).unwrap();
    api_error(
        &post(a, &with(serde_json::json!({"rgb": b64(&big)}))),
        413,
        Some("rgb"),
        "more than the limit",
    );
    let huge = vec![b' '; 2 << 20];
    api_error(&raw(&huge), 413, None, "larger than the limit");

    // The queue is bounded: a burst gets 200s and, when the queue is full, 503s — nothing else.
    let codes: Vec<u16> = std::thread::scope(|sc| {
        let hs: Vec<_> = (0..10).map(|_| sc.spawn(|| post(a, &good).status)).collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(codes.iter().all(|c| *c == 200 || *c == 503), "{codes:?}");
    assert!(codes.contains(&200));
    let h = get(a, "/healthz").unwrap().json();
    assert_eq!(h["status"], "ok", "alive after all of it");
    assert_eq!(h["served"].as_u64().unwrap(), 2 + codes.iter().filter(|c| **c == 200).count() as u64);

    // A bounded load test against the live server: no errors.
    let out = ok(&[
        "loadtest",
        "--addr",
        a,
        "--rgb",
        s(&file("_RGB.png")),
        "--depth",
        s(&file("_perfect_depth.tiff")),
        "--requests",
        "24",
        "--concurrency",
        "2",
        "--bad-share",
        "0.25",
    ]);
    // The soak test in miniature: a quarter malformed or oversized, each answered as it
    // should be, every good answer the same.
    assert!(
        out.contains("24 requests")
            && out.contains("(6 malformed or oversized)")
            && out.contains(" 0 errors"),
        "{out}"
    );
    drop(srv);

    // A request that cannot be answered in time gets 503.
    let slow = Server::start(&ckpt, &["--timeout-s", "0.000001"]);
    api_error(&post(&slow.addr, &good), 503, None, "timed out");
    drop(slow);

    // Exposed: anything but loopback needs a token.
    let e = fails(&["serve", "--checkpoint", s(&ckpt), "--addr", "0.0.0.0:0"]);
    assert!(e.contains("reachable from other machines") && e.contains("--token"), "{e}");
    // With a token (from a file) and a rate limit, every request logged on stderr.
    let (tok, log) = (t.path().join("token"), t.path().join("access.log"));
    std::fs::write(&tok, "s3cret\n").unwrap();
    let args = ["--token-file", s(&tok), "--rate-limit", "0.5", "--burst", "2"];
    let guarded = Server::start_logged(&ckpt, &args, &log);
    let a = guarded.addr.as_str();
    let with = |token: Option<&str>| {
        gtpcl_serve::client::request_with(a, "GET", "/v1/model", "text/plain", b"", token).unwrap()
    };
    assert_eq!(get(a, "/healthz").unwrap().status, 200, "the liveness probe needs no token");
    let no = with(None);
    api_error(&no, 401, Some("authorization"), "Bearer");
    assert_eq!(no.header("www-authenticate"), Some("Bearer"));
    assert_eq!(with(Some("wrong")).status, 401);
    assert_eq!(with(Some("s3cret")).status, 200);
    // The burst of 2 is spent (healthz and the authorised call; refused calls take
    // nothing); the rate refills one every 2 s.
    let limited = with(Some("s3cret"));
    api_error(&limited, 429, None, "rate limit");
    assert!(limited.header("retry-after").is_some_and(|v| v.parse::<u64>().is_ok_and(|s| s >= 1)));
    drop(guarded);
    let log_text = std::fs::read_to_string(&log).unwrap();
    assert!(log_text.contains("unauthorised") && log_text.contains("status=401"), "{log_text}");
    assert!(log_text.contains("path=\"/v1/model\"") && log_text.contains("status=429"), "{log_text}");
    assert!(log_text.contains("client=127.0.0.1:") && log_text.contains("latency_ms="), "{log_text}");

    // SIGTERM: the request in flight is answered, then the server exits cleanly.
    let srv = Server::start_logged(&ckpt, &[], &log);
    let addr = srv.addr.clone();
    let body = good.clone();
    let pending = std::thread::spawn(move || post(&addr, &body));
    let a = srv.addr.as_str();
    let t0 = std::time::Instant::now();
    while get(a, "/healthz").unwrap().json()["in_flight"] == 0
        && !pending.is_finished()
        && t0.elapsed().as_secs() < 10
    {
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let mut srv = srv;
    Command::new("kill").args(["-TERM", &srv.child.id().to_string()]).status().unwrap();
    assert_eq!(pending.join().unwrap().status, 200, "the request in flight is finished");
    assert!(srv.child.wait().unwrap().success(), "SIGTERM is a clean exit");
    assert!(std::fs::read_to_string(&log).unwrap().contains("shutting down"));
}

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
    ]);
    let md = std::fs::read_to_string(kf.join("results.md")).unwrap();
    assert!(md.contains("2 folds (2-fold image-wise)") && !md.contains("zero-shot"), "{md}");
    let e = fails(&["experiment", "arms", &data, "--out", s(&kf), "--folds", "one"]);
    assert!(e.contains("--folds one"), "{e}");
}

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

/// The README's path for weights people already have: the GR-ConvNet authors' published
/// Cornell model (`../shared/weights`) imported with one command, then `predict` and
/// `serve` find the same grasp on a real Cornell frame, the overlay is readable, and the
/// imported model exports to ONNX.
#[test]
fn the_published_grconvnet_imports_predicts_serves_and_exports() {
    let weights = PathBuf::from(shared("")).join("../weights/grconvnet3-cornell-rgbd-ch16.pt");
    if !weights.exists() {
        eprintln!("skipped: {} is not here", weights.display());
        return;
    }
    let t = tempfile::tempdir().unwrap();
    let ckpt = t.path().join("grconvnet3.safetensors");
    let out = ok(&["import", s(&weights), "-o", s(&ckpt)]);
    assert!(
        out.contains("torch-legacy") && out.contains("479156 parameters") && out.contains("D, R, G, B"),
        "{out}"
    );
    assert!(fails(&["import", s(&weights), "-o", s(&ckpt)]).contains("--force"));
    let frames = PathBuf::from(shared("cornell-raw-frames/01"));
    let (rgb, depth) = (frames.join("pcd0100r.png"), frames.join("pcd0100d.tiff"));
    let png = t.path().join("overlay.png");
    let json = t.path().join("grasps.json");
    // A camera 0.9 m above the base frame's (0.4, 0, 0), looking straight down.
    let cam = t.path().join("camera.json");
    std::fs::write(&cam, "[[1, 0, 0, 0.4], [0, -1, 0, 0], [0, 0, -1, 0.9], [0, 0, 0, 1]]").unwrap();
    let k = "585,585,320,240";
    // Every predict of this frame: the same checkpoint and images, then its own flags.
    let run = |extra: &[&str], succeeds: bool| {
        let mut a = vec!["predict", "--checkpoint", s(&ckpt), "--rgb", s(&rgb), "--depth", s(&depth)];
        a.extend(extra);
        if succeeds {
            ok(&a)
        } else {
            fails(&a)
        }
    };
    run(&["--png", s(&png), "--json", s(&json), "--intrinsics", k, "--camera-pose", s(&cam)], true);
    let p: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let best = &p["grasps"][0];
    let xyz = |g: &serde_json::Value, k: &str| -> Vec<f64> {
        g[k]["position"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()
    };
    let (c, base, above) = (xyz(best, "pose"), xyz(best, "base_pose"), xyz(best, "base_approach"));
    let near = |u: &[f64], v: &[f64]| u.iter().zip(v).all(|(p, q)| (p - q).abs() < 1e-9);
    assert!(near(&base, &[0.4 + c[0], -c[1], 0.9 - c[2]]), "camera {c:?} → base {base:?}");
    assert!(near(&above, &[base[0], base[1], base[2] + 0.1]), "approach {above:?} is 10 cm above {base:?}");
    let bad = t.path().join("bad-camera.json");
    std::fs::write(&bad, r#"{"position": [0, 0, 1], "quaternion": [0, 0, 0, 2]}"#).unwrap();
    let e = run(&["--intrinsics", k, "--camera-pose", s(&bad)], false);
    assert!(e.contains("bad-camera.json") && e.contains("quaternion") && e.contains("norm 2"), "{e}");
    // The remote control lies near (300, 280) in the 640×480 frame.
    let (x, y, q) =
        (best["x"].as_f64().unwrap(), best["y"].as_f64().unwrap(), best["quality"].as_f64().unwrap());
    assert!((250.0..350.0).contains(&x) && (230.0..330.0).contains(&y) && q > 0.5, "{best}");
    let (w, h) = png_size(&png);
    assert!(w >= 1280 && h >= 960 + 512, "the overlay is {w}×{h}");

    // bf16 autocast on the same frame finds the same grasp (within a few pixels).
    let bf = t.path().join("grasps-bf16.json");
    run(&["--json", s(&bf), "--precision", "bf16"], true);
    let b: serde_json::Value = serde_json::from_slice(&std::fs::read(&bf).unwrap()).unwrap();
    let (bx, by) = (b["grasps"][0]["x"].as_f64().unwrap(), b["grasps"][0]["y"].as_f64().unwrap());
    assert!((bx - x).abs() <= 4.0 && (by - y).abs() <= 4.0, "bf16 {bx},{by} vs fp32 {x},{y}");

    let srv = Server::start(&ckpt, &[]);
    let body = serde_json::json!({"rgb": b64(&std::fs::read(&rgb).unwrap()), "depth": b64(&std::fs::read(&depth).unwrap())});
    let r = post(&srv.addr, &body);
    assert_eq!(r.status, 200, "{}", r.json());
    let g = &r.json()["grasps"][0];
    assert_eq!((g["x"].as_f64(), g["y"].as_f64()), (Some(x), Some(y)), "serve and predict agree: {g}");
    // The same camera pose as position + quaternion (a half turn about x) in a request.
    let mut body = body;
    body["intrinsics"] = serde_json::json!({"fx": 585.0, "fy": 585.0, "cx": 320.0, "cy": 240.0});
    body["extrinsics"] = serde_json::json!({"position": [0.4, 0.0, 0.9], "quaternion": [1.0, 0.0, 0.0, 0.0]});
    let r = post(&srv.addr, &body);
    let g = &r.json()["grasps"][0];
    assert!(near(&xyz(g, "base_pose"), &base) && near(&xyz(g, "base_approach"), &above), "{g}");
    body["extrinsics"] = serde_json::json!({"position": [0.4, 0.0, 0.9]});
    api_error(&post(&srv.addr, &body), 400, Some("extrinsics"), "quaternion");
    let m = gtpcl_serve::client::get(&srv.addr, "/v1/model").unwrap();
    assert_eq!(m.status, 200, "{}", m.json());
    drop(srv);

    let onnx = t.path().join("grconvnet3.onnx");
    let out = ok(&["export", "--checkpoint", s(&ckpt), "--onnx", s(&onnx)]);
    assert!(out.contains("checked with ONNX Runtime") && onnx.exists(), "{out}");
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

/// A 3-step GG-CNN run at 64² (the layouts' end-to-end check, not a learning test).
fn tiny_ggcnn<'a>(data: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec!["train", data, "--out", out, "--network", "gg-cnn", "--size", "64", "--batch-size", "2"];
    v.extend(["--max-steps", "3", "--epochs", "100", "--seed", "1", "--threads", "2"]);
    v.extend_from_slice(extra);
    v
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
    ok(&["dataset", "render", s(&cb), "--id", "floor/0002", "-o", s(&sheet)]);
    let run = t.path().join("cb-run");
    ok(&tiny_ggcnn(s(&cb), s(&run), &["--split", "leave-one-scene-out", "--fold", "1"]));
    let sp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("split.json")).unwrap()).unwrap();
    // Scenes sorted: floor, tablecloth, tabletop; fold 1 holds out the tablecloth.
    assert_eq!(sp["test"], serde_json::json!(["tablecloth/0003", "tablecloth/0006"]), "{sp}");
    ok(&["eval", s(&cb), "--checkpoint", s(&run.join("best.safetensors")), "--run-split"]);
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
