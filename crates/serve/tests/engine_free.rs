//! `gtpcl-serve`, the service without libtorch: its binary links no libtorch, and it
//! serves a gtpcl ONNX graph on ONNX Runtime with the grasp the graph's maps put there.
//! The graph is a small fixture in the real format, written with the `onnx` package of
//! the project's `.venv` (scripts/setup.sh): its quality map is a bump at a known pixel,
//! its angle 0 and its width 0.2 (30 px of the view) whatever the image, and its model
//! card rides in the metadata as `gtpcl export --onnx` puts it there.
#![allow(clippy::print_stdout, clippy::print_stderr)] // tests report figures to whoever runs them

use gtpcl_data::image::{DepthImage, RgbImage};
use gtpcl_data::io::{encode_depth_tiff, encode_rgb_png, DepthCompression};
use gtpcl_data::{Format, Modality};
use gtpcl_infer::card::{CardData, CardMetric, ModelCard, CARD_KEY, NORMALISATION};
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const GRAPH_PY: &str = r#"
import sys
import numpy as np
import onnx
from onnx import helper as h, numpy_helper as nh, TensorProto as T
card_path, out, S, bx, by, key = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5]), sys.argv[6]
yy, xx = np.mgrid[0:S, 0:S]
bump = np.exp(-((xx - bx) ** 2 + (yy - by) ** 2) / (2 * 3.0 ** 2)).astype(np.float32).reshape(1, 1, S, S)
c = lambda v, n: nh.from_array(np.asarray(v, dtype=np.float32), n)
i64 = lambda v, n: nh.from_array(np.asarray(v, dtype=np.int64), n)
inits = [nh.from_array(bump, "bump"), c(0.0, "zero"), c(1.0, "one"), c(0.2, "w"), i64([0], "s0"), i64([1], "s1")]
nodes = [
    h.make_node("Slice", ["input", "s0", "s1", "s1"], ["x0"]),
    h.make_node("Mul", ["x0", "zero"], ["z"]),
    h.make_node("Add", ["z", "bump"], ["quality"]),
    h.make_node("Add", ["z", "one"], ["cos"]),
    h.make_node("Add", ["z", "zero"], ["sin"]),
    h.make_node("Add", ["z", "w"], ["width"]),
]
out_info = [h.make_tensor_value_info(n, T.FLOAT, [1, 1, S, S]) for n in ["quality", "cos", "sin", "width"]]
g = h.make_graph(nodes, "bump", [h.make_tensor_value_info("input", T.FLOAT, [1, 4, S, S])], out_info, inits)
m = h.make_model(g, opset_imports=[h.make_opsetid("", 17)])
h.set_model_props(m, {key: open(card_path).read(), "producer": "gtpcl test"})
onnx.checker.check_model(m)
onnx.save(m, out)
"#;

fn card(size: usize) -> ModelCard {
    ModelCard {
        gtpcl_version: "test".into(),
        network: serde_json::json!({"network": "gr-conv-net", "in_channels": 4, "channels": 16}),
        parameters: 0,
        strategy: "GT".into(),
        modality: Modality::Rgbd,
        input_size: size,
        framing: Format::Jacquard.framing(),
        normalisation: NORMALISATION.into(),
        data: CardData {
            dir: "fixture".into(),
            format: Format::Jacquard,
            train_images: 0,
            val_images: 0,
            label_ratio: 1.0,
            split: serde_json::Value::Null,
        },
        metric: CardMetric { config: Default::default(), val_top1: None, epoch: 0 },
        source: None,
    }
}

/// Writes the bump graph for a `size`² view with the bump at view pixel (`bx`, `by`).
fn bump_graph(dir: &Path, size: usize, bx: f64, by: f64) -> PathBuf {
    let python = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    let card_path = dir.join("card.json");
    std::fs::write(&card_path, serde_json::to_string(&card(size)).unwrap()).unwrap();
    let out = dir.join("bump.onnx");
    let st = Command::new(&python)
        .args(["-c", GRAPH_PY])
        .args([card_path.as_os_str(), out.as_os_str()])
        .args([size.to_string(), bx.to_string(), by.to_string(), CARD_KEY.to_string()])
        .status()
        .unwrap_or_else(|e| panic!("{}: {e} (run scripts/setup.sh)", python.display()));
    assert!(st.success(), "the graph fixture was not written");
    out
}

fn b64(b: &[u8]) -> String {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(b)
}

#[test]
fn the_binary_links_no_libtorch() {
    let out = Command::new("ldd").arg(env!("CARGO_BIN_EXE_gtpcl-serve")).output().unwrap();
    let libs = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "ldd: {libs}");
    for lib in ["libtorch", "libc10", "libonnxruntime"] {
        assert!(!libs.contains(lib), "gtpcl-serve links {lib}:\n{libs}");
    }
}

#[test]
fn an_onnx_graph_is_served_with_the_grasp_its_maps_hold() {
    let dir = tempfile::tempdir().unwrap();
    // A 128² image resized to the 64² view (the card's framing): view pixel (38, 26) is
    // source pixel (76.5, 52.5) (pixel centres: s = 2v + 0.5), the opening 30 view px is 60.
    let model = bump_graph(dir.path(), 64, 38.0, 26.0);
    let mut child = Command::new(env!("CARGO_BIN_EXE_gtpcl-serve"))
        .args(["--model", model.to_str().unwrap(), "--addr", "127.0.0.1:0", "--threads", "1"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let Some(addr) = line.trim().strip_prefix("listening on http://").map(str::to_string) else {
        let _ = child.kill();
        let err = child.wait_with_output().map(|o| String::from_utf8_lossy(&o.stderr).to_string());
        panic!("gtpcl-serve did not start: {line} {err:?}");
    };
    let rgb = encode_rgb_png(&RgbImage::new(128, 128)).unwrap();
    let depth = encode_depth_tiff(
        &DepthImage::from_raw(128, 128, vec![0.7; 128 * 128]),
        -1.0,
        DepthCompression::None,
    )
    .unwrap();
    let body = serde_json::json!({"rgb": b64(&rgb), "depth": b64(&depth), "grasps": 3});
    let r = gtpcl_serve::client::post_json(&addr, "/v1/grasps", body.to_string().as_bytes()).unwrap();
    assert_eq!(r.status, 200, "{}", r.json());
    let j = r.json();
    let g = &j["grasps"][0];
    let f = |k: &str| g[k].as_f64().unwrap();
    eprintln!("served {g}");
    assert!((f("x") - 76.5).abs() < 1e-6 && (f("y") - 52.5).abs() < 1e-6, "{g}");
    // The quality map is smoothed (a Gaussian of σ 2 px) before peaks are taken: a bump of
    // σ 3 px and height 1 peaks at 3² / (3² + 2²) = 9/13 after it.
    assert!(f("angle").abs() < 1e-6 && (f("opening") - 60.0).abs() < 1e-3, "{g}");
    assert!((f("quality") - 9.0 / 13.0).abs() < 2e-3, "{g}");
    assert_eq!(j["grasps"].as_array().unwrap().len(), 1, "one peak: {j}");
    assert_eq!(j["window"], serde_json::json!({"left_px": 0.0, "top_px": 0.0, "side_px": 128.0}));
    let m = gtpcl_serve::client::get(&addr, "/v1/model").unwrap().json();
    assert_eq!(m, serde_json::to_value(card(64)).unwrap(), "the card is the graph's");
    let bad = gtpcl_serve::client::post_json(&addr, "/v1/grasps", br#"{"rgb": "!!"}"#).unwrap();
    assert_eq!(bad.status, 400);
    let _ = child.kill();
    let _ = child.wait();
}

#[test]
fn a_file_that_is_no_gtpcl_graph_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let run = |model: &Path| {
        let o = Command::new(env!("CARGO_BIN_EXE_gtpcl-serve"))
            .args(["--model", model.to_str().unwrap(), "--addr", "127.0.0.1:0"])
            .output()
            .unwrap();
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    let junk = dir.path().join("model.onnx");
    std::fs::write(&junk, b"not a protobuf at all").unwrap();
    let e = run(&junk);
    assert!(e.contains("model.onnx") && e.contains("ONNX Runtime cannot open it"), "{e}");
    let e = run(&dir.path().join("missing.onnx"));
    assert!(e.contains("missing.onnx") && e.contains("no such file"), "{e}");
}
