//! Integration tests of the `gtpcl` binary: each runs the real executable on real or
//! generated data in a temporary folder. Shared helpers at the top.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn gtpcl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gtpcl")).args(args).output().expect("the binary runs")
}

fn ok(args: &[&str]) -> String {
    let o = gtpcl(args);
    let (out, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "gtpcl {args:?} failed:\n{out}\n{err}");
    out.into_owned()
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
