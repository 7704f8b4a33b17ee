//! The page at `GET /` in a real headless browser (Debian's `chromium` driven through
//! `chromedriver`, W3C WebDriver over HTTP): the test gives the page's file inputs an RGB
//! and a depth image, waits for the page to draw the answer, takes a screenshot and finds
//! the top grasp's green centre mark at the pixel the API returns for the same images.
//! Without chromium and chromedriver the test says so and passes, unless
//! `GTPCL_REQUIRE_BROWSER=1` (CI installs them and sets it); `GTPCL_PAGE_SCREENSHOT=FILE`
//! keeps the screenshot.

use super::{b64, bump_graph, flat_images, Service};
use gtpcl_serve::client::{request, Reply};
use serde_json::{json, Value};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Driver {
    child: Child,
    addr: String,
    session: String,
}

impl Driver {
    fn call(&self, method: &str, path: &str, body: &Value) -> Value {
        let path = format!("/session/{}{path}", self.session);
        let r: Reply =
            request(&self.addr, method, &path, "application/json", body.to_string().as_bytes()).unwrap();
        assert_eq!(r.status, 200, "{method} {path}: {}", r.json());
        r.json()["value"].clone()
    }

    fn script(&self, js: &str) -> Value {
        self.call("POST", "/execute/sync", &json!({"script": js, "args": []}))
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = request(&self.addr, "DELETE", &format!("/session/{}", self.session), "application/json", b"");
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// chromedriver on a free port with a headless chromium session, or None when either is
/// missing (and the browser is not required).
fn driver() -> Option<Driver> {
    let (chromium, chromedriver) = (Path::new("/usr/bin/chromium"), Path::new("/usr/bin/chromedriver"));
    if !chromium.exists() || !chromedriver.exists() {
        let why = "no /usr/bin/chromium or /usr/bin/chromedriver (apt-get install chromium chromium-driver)";
        assert!(std::env::var("GTPCL_REQUIRE_BROWSER").as_deref() != Ok("1"), "{why}");
        eprintln!("skipping the browser test: {why}");
        return None;
    }
    let port = free_port();
    let child = Command::new(chromedriver)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let addr = format!("127.0.0.1:{port}");
    let t = Instant::now();
    while request(&addr, "GET", "/status", "application/json", b"")
        .map_or(true, |r| !r.json()["value"]["ready"].as_bool().unwrap_or(false))
    {
        assert!(t.elapsed() < Duration::from_secs(20), "chromedriver did not start");
        std::thread::sleep(Duration::from_millis(100));
    }
    let caps = json!({"capabilities": {"alwaysMatch": {"browserName": "chrome", "goog:chromeOptions": {
        "binary": chromium,
        "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--window-size=1400,1000", "--force-device-scale-factor=1"]}}}});
    let r = request(&addr, "POST", "/session", "application/json", caps.to_string().as_bytes()).unwrap();
    assert_eq!(r.status, 200, "no browser session: {}", r.json());
    let session = r.json()["value"]["sessionId"].as_str().unwrap().to_string();
    Some(Driver { child, addr, session })
}

#[test]
fn the_page_draws_the_top_grasp_where_the_api_puts_it() {
    let Some(d) = driver() else { return };
    let dir = tempfile::tempdir().unwrap();
    let model = bump_graph(dir.path(), 64, 38.0, 26.0);
    let srv = Service::start(&model, &[]);
    let (rgb, depth) = flat_images();
    let (rgb_path, depth_path) = (dir.path().join("scene_rgb.png"), dir.path().join("scene_depth.tiff"));
    std::fs::write(&rgb_path, &rgb).unwrap();
    std::fs::write(&depth_path, &depth).unwrap();
    // What the API answers for these images.
    let body = json!({"rgb": b64(&rgb), "depth": b64(&depth)});
    let api =
        gtpcl_serve::client::post_json(&srv.addr, "/v1/grasps", body.to_string().as_bytes()).unwrap().json();
    let (gx, gy) = (api["grasps"][0]["x_px"].as_f64().unwrap(), api["grasps"][0]["y_px"].as_f64().unwrap());

    d.call("POST", "/url", &json!({"url": format!("http://{}/", srv.addr)}));
    let wait = |js: &str, want: &str| {
        let t = Instant::now();
        loop {
            let v = d.script(js);
            if v.as_str().is_some_and(|s| s.contains(want)) {
                return;
            }
            assert!(t.elapsed() < Duration::from_secs(30), "the page never showed {want}: {v}");
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    wait("return document.getElementById('status').textContent", "drop an image");
    assert!(d
        .script("return document.getElementById('card').textContent")
        .as_str()
        .unwrap()
        .contains("gr-conv-net"));
    for (id, file) in [("#rgb", &rgb_path), ("#depth", &depth_path)] {
        let el = d.call("POST", "/element", &json!({"using": "css selector", "value": id}));
        let el = el.as_object().unwrap().values().next().unwrap().as_str().unwrap().to_string();
        d.call("POST", &format!("/element/{el}/value"), &json!({"text": file.to_str().unwrap()}));
    }
    wait("return document.body.dataset.done || ''", "1");
    let status = d.script("return document.getElementById('status').textContent");
    assert!(status.as_str().unwrap().starts_with("1 grasp"), "{status}");
    // The canvas shows the image at its own size: page pixel = canvas corner + image pixel.
    let at = d.script(
        "const r = document.getElementById('view').getBoundingClientRect(); return [r.left, r.top, r.width];",
    );
    let (left, top, width) = (at[0].as_f64().unwrap(), at[1].as_f64().unwrap(), at[2].as_f64().unwrap());
    assert_eq!(width, 128.0, "the canvas is the image's size");
    let shot = d.call("GET", "/screenshot", &json!({}));
    let png = {
        use base64::Engine;
        base64::engine::general_purpose::STANDARD.decode(shot.as_str().unwrap()).unwrap()
    };
    if let Some(keep) = std::env::var_os("GTPCL_PAGE_SCREENSHOT") {
        std::fs::write(keep, &png).unwrap(); // a picture of the page for whoever asked
    }
    let img = gtpcl_data::io::rgb_from_bytes(Path::new("screenshot"), &png).unwrap();
    let px = |x: f64, y: f64| {
        let (x, y) = ((left + x).floor() as usize, (top + y).floor() as usize);
        let i = 3 * (y * img.width + x);
        [img.data[i], img.data[i + 1], img.data[i + 2]]
    };
    // The top grasp's mark (#00d000, radius 5) at the API's centre; the black image elsewhere.
    let c = px(gx, gy);
    assert!(c[1] > 150 && c[0] < 80 && c[2] < 80, "at the API's grasp ({gx}, {gy}) the page shows {c:?}");
    let far = px(15.0, 110.0);
    assert!(far[1] < 60, "far from the grasp the page shows {far:?}");
    // The three map pictures came with the answer.
    let maps = d.script("return String(document.querySelectorAll('#maps img').length)");
    assert_eq!(maps.as_str(), Some("3"));
}
