//! `gtpcl-serve`: its binary links no libtorch, and it serves a gtpcl ONNX graph on ONNX
//! Runtime with the grasp the graph's maps put there.

use super::{b64, bump_graph, card, flat_images, Service};
use std::path::Path;
use std::process::Command;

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
    let srv = Service::start(&model, &[]);
    let addr = srv.addr.clone();
    let (rgb, depth) = flat_images();
    let body = serde_json::json!({"rgb": b64(&rgb), "depth": b64(&depth), "grasps": 3});
    let r = gtpcl_serve::client::post_json(&addr, "/v1/grasps", body.to_string().as_bytes()).unwrap();
    assert_eq!(r.status, 200, "{}", r.json());
    let j = r.json();
    let g = &j["grasps"][0];
    let f = |k: &str| g[k].as_f64().unwrap();
    eprintln!("served {g}");
    assert!((f("x_px") - 76.5).abs() < 1e-6 && (f("y_px") - 52.5).abs() < 1e-6, "{g}");
    // The quality map is smoothed (a Gaussian of σ 2 px) before peaks are taken: a bump of
    // σ 3 px and height 1 peaks at 3² / (3² + 2²) = 9/13 after it.
    assert!(f("angle_rad").abs() < 1e-6 && (f("opening_px") - 60.0).abs() < 1e-3, "{g}");
    assert!((f("quality") - 9.0 / 13.0).abs() < 2e-3, "{g}");
    assert_eq!(j["grasps"].as_array().unwrap().len(), 1, "one peak: {j}");
    assert_eq!(j["window"], serde_json::json!({"left_px": 0.0, "top_px": 0.0, "side_px": 128.0}));
    let m = gtpcl_serve::client::get(&addr, "/v1/model").unwrap().json();
    assert_eq!(m, serde_json::to_value(card(64)).unwrap(), "the card is the graph's");
    let bad = gtpcl_serve::client::post_json(&addr, "/v1/grasps", br#"{"rgb": "!!"}"#).unwrap();
    assert_eq!(bad.status, 400);
    // The maps as pictures, when asked: PNGs of the 64² view.
    let body = serde_json::json!({"rgb": b64(&rgb), "depth": b64(&depth), "maps": true});
    let m = gtpcl_serve::client::post_json(&addr, "/v1/grasps", body.to_string().as_bytes()).unwrap().json();
    for k in ["quality", "angle", "opening"] {
        use base64::Engine;
        let png = base64::engine::general_purpose::STANDARD.decode(m["maps"][k].as_str().unwrap()).unwrap();
        let img = gtpcl_data::io::rgb_from_bytes(Path::new(k), &png).unwrap();
        assert_eq!((img.width, img.height), (64, 64), "{k}");
    }
    // The container's healthcheck: 0 while it answers, 1 once it is gone.
    let health = |addr: &str| {
        Command::new(env!("CARGO_BIN_EXE_gtpcl-serve"))
            .args(["--healthcheck", addr])
            .status()
            .unwrap()
            .success()
    };
    assert!(health(&addr));
    drop(srv);
    assert!(!health(&addr));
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
