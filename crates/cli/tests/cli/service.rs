//! The grasp service end to end and the published GR-ConvNet through import, predict, serve and export.

use super::*;

/// A running `gtpcl serve`, killed when dropped.
pub(super) struct Server {
    child: std::process::Child,
    pub(super) addr: String,
}

impl Server {
    pub(super) fn start(checkpoint: &Path, extra: &[&str]) -> Server {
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

pub(super) fn b64(bytes: &[u8]) -> String {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

pub(super) fn post(addr: &str, body: &serde_json::Value) -> gtpcl_serve::client::Reply {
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
        let z = g["pose"]["position_m"][2].as_f64().unwrap();
        assert!((0.5..2.0).contains(&z), "a table-top depth in metres: {g}");
    }
    // The gripper's range needs the camera's scale: without intrinsics, refused.
    let mut no_k = good.clone();
    no_k["max_opening_mm"] = serde_json::json!(5.0);
    no_k.as_object_mut().unwrap().remove("intrinsics");
    api_error(&post(a, &no_k), 422, Some("max_opening_mm"), "intrinsics");
    let cropped = serde_json::json!({"rgb": b64(&rgb), "depth": b64(&depth), "crop": {"x": 64, "y": 32, "width": 96, "height": 128}});
    let r = post(a, &cropped);
    assert_eq!(r.status, 200, "{}", r.json());
    for g in r.json()["grasps"].as_array().unwrap() {
        let (x, y) = (g["x_px"].as_f64().unwrap(), g["y_px"].as_f64().unwrap());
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
    api_error(
        &post(a, &with(serde_json::json!({"intrinsics": bad_k}))),
        422,
        Some("intrinsics.fx"),
        "must be a positive number",
    );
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
    // Rounded to 0.01 ms: at most two decimals.
    for l in log_text.lines().filter_map(|l| l.split("latency_ms=").nth(1)) {
        let v = l.split_whitespace().next().unwrap();
        assert!(v.split('.').nth(1).is_none_or(|d| d.len() <= 2), "latency_ms={v} in {log_text}");
    }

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

/// The README's path for weights people already have: the GR-ConvNet authors' published
/// Cornell model (`../shared/weights`) imported with one command, then `predict` and
/// `serve` find the same grasp on a real Cornell frame, the overlay is readable, and the
/// imported model exports to ONNX.
#[test]
fn the_published_grconvnet_imports_predicts_serves_and_exports() {
    let (Some(weights), Some(frames)) =
        (shared_file("weights/grconvnet3-cornell-rgbd-ch16.pt"), shared_data("cornell-raw-frames/01"))
    else {
        return;
    };
    let t = tempfile::tempdir().unwrap();
    // Into folders that do not exist yet (a fresh clone has no runs/): import and predict make them.
    let ckpt = t.path().join("runs/imported/grconvnet3.safetensors");
    let out = ok(&["import", s(&weights), "-o", s(&ckpt)]);
    assert!(
        out.contains("torch-legacy") && out.contains("479156 parameters") && out.contains("D, R, G, B"),
        "{out}"
    );
    assert!(fails(&["import", s(&weights), "-o", s(&ckpt)]).contains("--force"));
    let (rgb, depth) = (frames.join("pcd0100r.png"), frames.join("pcd0100d.tiff"));
    let png = t.path().join("pictures/overlay.png");
    let json = t.path().join("grasps.json");
    // A camera 0.9 m above the base frame's (0.4, 0, 0), looking straight down.
    let cam = t.path().join("camera.json");
    std::fs::write(&cam, "[[1, 0, 0, 0.4], [0, -1, 0, 0], [0, 0, -1, 0.9], [0, 0, 0, 1]]").unwrap();
    let k = "585,585,320,240";
    // Every predict of this frame: a model and the same images, then its own flags.
    let predict_with = |model: &Path, extra: &[&str], succeeds: bool| {
        let mut a = vec!["predict", "--checkpoint", s(model), "--rgb", s(&rgb), "--depth", s(&depth)];
        a.extend(extra);
        if succeeds {
            ok(&a)
        } else {
            fails(&a)
        }
    };
    let run = |extra: &[&str], succeeds: bool| predict_with(&ckpt, extra, succeeds);
    run(&["--png", s(&png), "--json", s(&json), "--intrinsics", k, "--camera-pose", s(&cam)], true);
    let p: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let best = &p["grasps"][0];
    let xyz = |g: &serde_json::Value, k: &str| -> Vec<f64> {
        g[k]["position_m"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()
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
        (best["x_px"].as_f64().unwrap(), best["y_px"].as_f64().unwrap(), best["quality"].as_f64().unwrap());
    assert!((250.0..350.0).contains(&x) && (230.0..330.0).contains(&y) && q > 0.5, "{best}");
    let (w, h) = png_size(&png);
    // The 640×480 frame at 2×, the three maps in a column beside it (no empty panel).
    assert!((w, h) == (1280 + 4 + 317, 960), "the overlay is {w}×{h}");

    // bf16 autocast on the same frame finds the same grasp (within a few pixels).
    let bf = t.path().join("grasps-bf16.json");
    run(&["--json", s(&bf), "--precision", "bf16"], true);
    let b: serde_json::Value = serde_json::from_slice(&std::fs::read(&bf).unwrap()).unwrap();
    let (bx, by) = (b["grasps"][0]["x_px"].as_f64().unwrap(), b["grasps"][0]["y_px"].as_f64().unwrap());
    assert!((bx - x).abs() <= 4.0 && (by - y).abs() <= 4.0, "bf16 {bx},{by} vs fp32 {x},{y}");

    let srv = Server::start(&ckpt, &[]);
    let body = serde_json::json!({"rgb": b64(&std::fs::read(&rgb).unwrap()), "depth": b64(&std::fs::read(&depth).unwrap())});
    let r = post(&srv.addr, &body);
    assert_eq!(r.status, 200, "{}", r.json());
    let g = &r.json()["grasps"][0];
    assert_eq!((g["x_px"].as_f64(), g["y_px"].as_f64()), (Some(x), Some(y)), "serve and predict agree: {g}");
    // The same camera pose as position + quaternion (a half turn about x) in a request.
    let mut body = body;
    body["intrinsics"] = serde_json::json!({"fx": 585.0, "fy": 585.0, "cx": 320.0, "cy": 240.0});
    body["extrinsics"] = serde_json::json!({"position": [0.4, 0.0, 0.9], "quaternion": [1.0, 0.0, 0.0, 0.0]});
    let r = post(&srv.addr, &body);
    let g = &r.json()["grasps"][0];
    assert!(near(&xyz(g, "base_pose"), &base) && near(&xyz(g, "base_approach"), &above), "{g}");
    // The gripper's range: the same grasps, each posed one no wider than 5 mm, the wider ones
    // narrowed to exactly that (pixels and pose together).
    let wide = r.json();
    body["max_opening_mm"] = serde_json::json!(5.0);
    let n = post(&srv.addr, &body).json();
    body.as_object_mut().unwrap().remove("max_opening_mm");
    let (gs, ns) = (wide["grasps"].as_array().unwrap(), n["grasps"].as_array().unwrap());
    assert_eq!(gs.len(), ns.len());
    let mut narrowed = 0;
    for (g, c) in gs.iter().zip(ns) {
        assert_eq!((&c["x_px"], &c["y_px"]), (&g["x_px"], &g["y_px"]));
        let (gw, cw) = (g["pose"]["width_m"].as_f64().unwrap(), c["pose"]["width_m"].as_f64().unwrap());
        if gw > 0.005 {
            assert!((cw - 0.005).abs() < 1e-9, "{cw} from {gw}");
            assert!(c["opening_px"].as_f64().unwrap() < g["opening_px"].as_f64().unwrap());
            narrowed += 1;
        } else {
            assert_eq!(cw, gw);
        }
    }
    assert!(narrowed > 0, "no grasp was wider than 5 mm: {wide}");
    body["extrinsics"] = serde_json::json!({"position": [0.4, 0.0, 0.9]});
    api_error(&post(&srv.addr, &body), 400, Some("extrinsics"), "quaternion");
    let m = gtpcl_serve::client::get(&srv.addr, "/v1/model").unwrap();
    assert_eq!(m.status, 200, "{}", m.json());
    drop(srv);

    let onnx = t.path().join("grconvnet3.onnx");
    let out = ok(&["export", "--checkpoint", s(&ckpt), "--onnx", s(&onnx)]);
    assert!(out.contains("checked with ONNX Runtime") && onnx.exists(), "{out}");
    // The graph alone is a model for predict and serve (ONNX Runtime, the card from its
    // metadata): the same grasps as the checkpoint on libtorch, poses included.
    let oj = t.path().join("grasps-onnx.json");
    let on_onnx = |extra: &[&str], succeeds: bool| predict_with(&onnx, extra, succeeds);
    on_onnx(&["--json", s(&oj), "--intrinsics", k, "--camera-pose", s(&cam)], true);
    let o: serde_json::Value = serde_json::from_slice(&std::fs::read(&oj).unwrap()).unwrap();
    assert_eq!((o["engine"].as_str(), p["engine"].as_str()), (Some("onnxruntime"), Some("libtorch")));
    let og = &o["grasps"][0];
    assert_eq!(
        (og["x_px"].as_f64(), og["y_px"].as_f64()),
        (Some(x), Some(y)),
        "ONNX Runtime and libtorch agree: {og}"
    );
    assert!((og["quality"].as_f64().unwrap() - q).abs() < 1e-5 && near(&xyz(og, "base_pose"), &base), "{og}");
    assert_eq!(o["network"], p["network"]);
    let e = on_onnx(&["--precision", "bf16"], false);
    assert!(e.contains("grconvnet3.onnx") && e.contains("fp32"), "{e}");
    let srv = Server::start(&onnx, &[]);
    let body = serde_json::json!({"rgb": b64(&std::fs::read(&rgb).unwrap()), "depth": b64(&std::fs::read(&depth).unwrap())});
    let g = post(&srv.addr, &body).json()["grasps"][0].clone();
    assert_eq!((g["x_px"].as_f64(), g["y_px"].as_f64()), (Some(x), Some(y)), "serve on ONNX Runtime: {g}");
}
