//! Integration tests of the `gtpcl` binary: each runs the real executable on real or
//! generated data in a temporary folder. Shared helpers here, the tests in the modules.
#![allow(clippy::print_stdout, clippy::print_stderr)] // tests report figures to whoever runs them

mod data;
mod docs;
mod experiments;
mod fit;
mod framing;
mod service;
mod training;

// The real data and weights in `../shared`: a test that needs them skips where they are
// absent, and fails instead where `GTPCL_REQUIRE_SHARED_DATA=1` (CI).
use gtpcl_testing::{shared_data, shared_file};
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
    gtpcl_testing::turn()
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

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn png_size(p: &Path) -> (u32, u32) {
    let b = std::fs::read(p).unwrap();
    assert_eq!(&b[1..4], b"PNG");
    (u32::from_be_bytes(b[16..20].try_into().unwrap()), u32::from_be_bytes(b[20..24].try_into().unwrap()))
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

/// A 3-step GG-CNN run at 64² (the layouts' end-to-end check, not a learning test).
fn tiny_ggcnn<'a>(data: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec!["train", data, "--out", out, "--network", "gg-cnn", "--size", "64", "--batch-size", "2"];
    v.extend(["--max-steps", "3", "--epochs", "100", "--seed", "1", "--threads", "2"]);
    v.extend_from_slice(extra);
    v
}
