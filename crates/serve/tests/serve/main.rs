//! The service's integration tests: `gtpcl-serve`, the service without libtorch
//! ([`engine_free`]), and its page in a real headless browser ([`page`]). Both serve a
//! small ONNX graph written here in the real format with the `onnx` package of the
//! project's `.venv` (scripts/setup.sh): its quality map is a bump at a known pixel, its
//! angle 0 and its width 0.2 (30 px of the view) whatever the image, and its model card
//! rides in the metadata as `gtpcl export --onnx` puts it there.
#![allow(clippy::print_stdout, clippy::print_stderr)] // tests report figures to whoever runs them

mod engine_free;
mod page;

use gtpcl_data::image::{DepthImage, RgbImage};
use gtpcl_data::io::{encode_depth_tiff, encode_rgb_png, DepthCompression};
use gtpcl_infer::card::{ModelCard, CARD_KEY};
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

pub fn card(size: usize) -> ModelCard {
    let net = serde_json::json!({"network": "gr-conv-net", "in_channels": 4, "channels": 16});
    ModelCard::untrained(net, 0, size, "fixture")
}

/// Writes the bump graph for a `size`² view with the bump at view pixel (`bx`, `by`).
pub fn bump_graph(dir: &Path, size: usize, bx: f64, by: f64) -> PathBuf {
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

pub fn b64(b: &[u8]) -> String {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(b)
}

/// A running `gtpcl-serve` (killed when dropped).
pub struct Service {
    child: std::process::Child,
    /// Its `host:port`.
    pub addr: String,
}

impl Service {
    /// Starts `gtpcl-serve --model model` on a free loopback port with `extra` flags.
    pub fn start(model: &Path, extra: &[&str]) -> Service {
        let mut child = Command::new(env!("CARGO_BIN_EXE_gtpcl-serve"))
            .args(["--model", model.to_str().unwrap(), "--addr", "127.0.0.1:0", "--threads", "1"])
            .args(extra)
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
        Service { child, addr }
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A 128² black RGB PNG and a flat 0.7 m depth TIFF, as request bytes.
pub fn flat_images() -> (Vec<u8>, Vec<u8>) {
    let rgb = encode_rgb_png(&RgbImage::new(128, 128)).unwrap();
    let depth = encode_depth_tiff(
        &DepthImage::from_raw(128, 128, vec![0.7; 128 * 128]),
        -1.0,
        DepthCompression::None,
    )
    .unwrap();
    (rgb, depth)
}
