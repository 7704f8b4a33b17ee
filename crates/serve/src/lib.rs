//! The HTTP grasp service (`gtpcl serve`, and `gtpcl-serve` without libtorch): a model
//! loaded once behind the [`gtpcl_infer::Engine`] trait (a libtorch checkpoint or an ONNX
//! graph), requests decoded by the same code path as `gtpcl predict`
//! ([`gtpcl_infer::request::detect`]).
//!
//! - `POST /v1/grasps` — JSON body with base64 images (see `openapi.json`); answers the
//!   grasps in pixels and, given intrinsics and depth, camera-frame poses.
//! - `GET /v1/model` — the checkpoint's model card. `GET /healthz` — liveness, queue
//!   length, requests served and the process's resident memory.
//!
//! Limits: the body size, the image size (checked from the headers before decoding), a
//! bounded queue in front of the inference workers (a full queue answers 503 at once),
//! and a per-request timeout (503). Every client error is a 4xx JSON object
//! `{"error": …, "field": …}`; a panic inside inference is caught and answered 500,
//! and the worker goes on. Exposed beyond loopback, a bearer token, a per-client rate
//! limit and an access log ([`Access`]); SIGTERM or Ctrl-C stop accepting and finish the
//! requests in flight.

pub mod client;
mod guard;
pub mod openapi;
pub mod start;

pub use guard::Access;

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use base64::Engine;
use gtpcl_grasp::camera::Intrinsics;
use gtpcl_grasp::frames::{CameraPose, DEFAULT_APPROACH_M};
use gtpcl_infer::request::{detect, Crop, DetectOptions, DetectedGrasp};
use gtpcl_infer::{Detector, ModelCard};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The service's routes (method, path); `openapi.json` must describe exactly these.
pub const ROUTES: [(&str, &str); 4] =
    [("get", "/"), ("post", "/v1/grasps"), ("get", "/v1/model"), ("get", "/healthz")];

/// Limits and sizes of the service.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServeConfig {
    /// Largest request body, bytes (64 MiB).
    pub max_body_bytes: usize,
    /// Largest image, pixels (4096²).
    pub max_pixels: u64,
    /// Time from arrival to answer before a request is given up with 503 (30 s).
    pub timeout: Duration,
    /// Requests that may wait for a worker; more are refused with 503 (16).
    pub queue: usize,
}

impl Default for ServeConfig {
    fn default() -> Self {
        ServeConfig {
            max_body_bytes: 64 << 20,
            max_pixels: 4096 * 4096,
            timeout: Duration::from_secs(30),
            queue: 16,
        }
    }
}

/// The body of `POST /v1/grasps`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspRequest {
    /// RGB PNG or JPEG, base64.
    #[serde(default)]
    pub rgb: Option<String>,
    /// Depth, base64: a 16-bit grey PNG in units of `depth_scale` metres, or a float32
    /// TIFF in metres.
    #[serde(default)]
    pub depth: Option<String>,
    /// Metres per unit of a depth PNG (0.001).
    #[serde(default)]
    pub depth_scale: Option<f32>,
    /// Camera intrinsics of the image, pixels.
    #[serde(default)]
    pub intrinsics: Option<Intrinsics>,
    /// Most grasps to return (5).
    #[serde(default)]
    pub grasps: Option<usize>,
    /// Use only this region of the image.
    #[serde(default)]
    pub crop: Option<Crop>,
    /// Camera-to-base transform (a 4×4 row-major matrix or position + quaternion): adds
    /// each grasp's pose in the robot's base frame.
    #[serde(default)]
    pub extrinsics: Option<CameraPose>,
    /// Metres from a grasp back along its approach axis to the pre-grasp pose (0.1).
    #[serde(default)]
    pub approach_distance: Option<f64>,
    /// The gripper's widest opening, millimetres: a grasp whose pose is wider is narrowed
    /// to it (needs intrinsics and depth).
    #[serde(default)]
    pub max_opening_mm: Option<f64>,
    /// Also answer the view's decoded maps as PNG pictures (false).
    #[serde(default)]
    pub maps: bool,
}

/// The answer of `POST /v1/grasps`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspResponse {
    /// Grasps, best first.
    pub grasps: Vec<DetectedGrasp>,
    /// Size of the image the grasps are in (before any crop), pixels.
    pub image: ImageSize,
    /// The square of that image the network saw (the model's framing), pixels.
    #[serde(default)]
    pub window: Option<gtpcl_data::Window>,
    /// Milliseconds waiting in the queue and running.
    pub timing_ms: Timing,
    /// The view's decoded maps as base64 PNGs (`quality`, `angle`, `opening`), when asked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub maps: Option<std::collections::BTreeMap<String, String>>,
}

/// An image size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImageSize {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
}

/// Where the time went.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Waiting for a worker.
    pub queue: f64,
    /// Decoding, network and post-processing.
    pub inference: f64,
}

/// The answer of `GET /healthz`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Health {
    /// "ok".
    pub status: String,
    /// Requests waiting or running now.
    pub in_flight: usize,
    /// Grasp requests answered 200 since start.
    pub served: u64,
    /// Resident memory of the process, bytes (Linux), if known.
    pub rss_bytes: Option<u64>,
}

/// A JSON error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ApiError {
    /// What is wrong.
    pub error: String,
    /// The request field at fault, when there is one.
    pub field: Option<String>,
    /// HTTP status.
    #[serde(skip)]
    pub status: u16,
}

impl ApiError {
    pub(crate) fn new(status: StatusCode, field: Option<&str>, error: impl Into<String>) -> Self {
        ApiError { error: error.into(), field: field.map(String::from), status: status.as_u16() }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = StatusCode::from_u16(self.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        (status, Json(self)).into_response()
    }
}

struct Job {
    rgb: Option<Vec<u8>>,
    depth: Option<Vec<u8>>,
    opts: DetectOptions,
    maps: bool,
    arrived: Instant,
    reply: tokio::sync::oneshot::Sender<Result<GraspResponse, ApiError>>,
}

struct AppState {
    jobs: SyncSender<Job>,
    card: ModelCard,
    cfg: ServeConfig,
    in_flight: AtomicUsize,
    served: AtomicU64,
}

/// Resident memory of this process (Linux `/proc/self/status`).
pub fn rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn worker(mut p: Detector, jobs: Arc<Mutex<Receiver<Job>>>, timeout: Duration) {
    loop {
        let job = {
            let rx = jobs.lock().expect("job queue lock");
            match rx.recv() {
                Ok(j) => j,
                Err(_) => return,
            }
        };
        let queued = job.arrived.elapsed();
        if job.reply.is_closed() {
            continue; // the handler has answered 503 already
        }
        if queued >= timeout {
            let msg = format!("timed out after {:.1} s in the queue", timeout.as_secs_f64());
            let _ = job.reply.send(Err(ApiError::new(StatusCode::SERVICE_UNAVAILABLE, None, msg)));
            continue;
        }
        let t = Instant::now();
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            detect(&mut p, job.rgb.as_deref(), job.depth.as_deref(), &job.opts)
        }));
        let answer = match result {
            Ok(Ok(d)) => {
                let (width, height) = d.image_size;
                let maps = job.maps.then(|| map_pngs(&d.prediction.maps));
                Ok(GraspResponse {
                    maps,
                    grasps: d.grasps,
                    image: ImageSize { width, height },
                    window: Some(d.window),
                    timing_ms: Timing {
                        queue: queued.as_secs_f64() * 1e3,
                        inference: t.elapsed().as_secs_f64() * 1e3,
                    },
                })
            }
            Ok(Err(e)) => {
                let status = if e.too_large {
                    StatusCode::PAYLOAD_TOO_LARGE
                } else {
                    StatusCode::UNPROCESSABLE_ENTITY
                };
                Err(ApiError::new(status, Some(&e.error.field), e.error.msg))
            }
            Err(_) => Err(ApiError::new(
                StatusCode::INTERNAL_SERVER_ERROR,
                None,
                "inference failed (internal error)",
            )),
        };
        let _ = job.reply.send(answer);
    }
}

/// The decoded maps as base64 PNGs (`gtpcl_picture::sheets::map_pictures`).
fn map_pngs(maps: &gtpcl_grasp::postprocess::GraspMaps) -> std::collections::BTreeMap<String, String> {
    let post = gtpcl_grasp::postprocess::PostprocessConfig::default();
    gtpcl_picture::sheets::map_pictures(maps, &post)
        .into_iter()
        .zip(["quality", "angle", "opening"])
        .filter_map(|((_, img), name)| {
            let png = gtpcl_data::io::encode_rgb_png(&img).ok()?;
            Some((name.to_string(), base64::engine::general_purpose::STANDARD.encode(png)))
        })
        .collect()
}

/// The page (`GET /`): drop an image, see the grasps drawn on it with their quality, the
/// maps and the model card; it calls the two routes above from the browser.
pub const PAGE: &str = include_str!("page.html");

async fn page() -> axum::response::Html<&'static str> {
    axum::response::Html(PAGE)
}

/// Builds the router over `detectors` (one inference worker thread each), guarded as
/// `access` says.
pub fn router(detectors: Vec<Detector>, cfg: ServeConfig, access: &Access) -> Router {
    assert!(!detectors.is_empty(), "at least one detector");
    let card = detectors[0].card().clone();
    let (tx, rx) = sync_channel::<Job>(cfg.queue.max(1));
    let rx = Arc::new(Mutex::new(rx));
    for p in detectors {
        let rx = rx.clone();
        std::thread::spawn(move || worker(p, rx, cfg.timeout));
    }
    let state =
        Arc::new(AppState { jobs: tx, card, cfg, in_flight: AtomicUsize::new(0), served: AtomicU64::new(0) });
    Router::new()
        .route("/", get(page))
        .route("/v1/grasps", post(grasps))
        .route("/v1/model", get(model))
        .route("/healthz", get(health))
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(cfg.max_body_bytes))
        .layer(axum::middleware::from_fn_with_state(Arc::new(guard::Guard::new(access)), guard::guard))
        .with_state(state)
}

async fn not_found() -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, None, "no such endpoint; see /v1/grasps, /v1/model, /healthz")
}

async fn method_not_allowed() -> ApiError {
    ApiError::new(StatusCode::METHOD_NOT_ALLOWED, None, "method not allowed on this endpoint")
}

async fn model(State(s): State<Arc<AppState>>) -> Json<ModelCard> {
    Json(s.card.clone())
}

async fn health(State(s): State<Arc<AppState>>) -> Json<Health> {
    Json(Health {
        status: "ok".into(),
        in_flight: s.in_flight.load(Ordering::Relaxed),
        served: s.served.load(Ordering::Relaxed),
        rss_bytes: rss_bytes(),
    })
}

fn decode_b64(field: &str, s: &Option<String>) -> Result<Option<Vec<u8>>, ApiError> {
    match s {
        None => Ok(None),
        Some(t) => base64::engine::general_purpose::STANDARD.decode(t.trim()).map(Some).map_err(|e| {
            ApiError::new(StatusCode::BAD_REQUEST, Some(field), format!("not valid base64: {e}"))
        }),
    }
}

/// Decoded request inputs.
#[derive(Debug, Clone)]
pub struct Inputs {
    /// RGB bytes.
    pub rgb: Option<Vec<u8>>,
    /// Depth bytes.
    pub depth: Option<Vec<u8>>,
    /// Detection options.
    pub opts: DetectOptions,
    /// Whether the maps are answered as pictures.
    pub maps: bool,
}

/// Turns the JSON body into detection inputs.
pub fn parse_request(body: &[u8], cfg: &ServeConfig) -> Result<Inputs, ApiError> {
    let de = &mut serde_json::Deserializer::from_slice(body);
    let req: GraspRequest = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let field = (path != ".").then_some(path.as_str());
        ApiError::new(
            StatusCode::BAD_REQUEST,
            field,
            format!("the body is not a valid grasp request: {}", e.inner()),
        )
    })?;
    let rgb = decode_b64("rgb", &req.rgb)?;
    let depth = decode_b64("depth", &req.depth)?;
    let opts = DetectOptions {
        grasps: req.grasps.unwrap_or(5),
        intrinsics: req.intrinsics,
        extrinsics: req.extrinsics,
        approach_m: req.approach_distance.unwrap_or(DEFAULT_APPROACH_M),
        depth_scale: req.depth_scale.unwrap_or(0.001),
        crop: req.crop,
        max_pixels: cfg.max_pixels,
        max_opening_mm: req.max_opening_mm,
    };
    Ok(Inputs { rgb, depth, opts, maps: req.maps })
}

struct InFlight<'a>(&'a AtomicUsize);
impl Drop for InFlight<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::Relaxed);
    }
}

async fn grasps(
    State(s): State<Arc<AppState>>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<GraspResponse>, ApiError> {
    let arrived = Instant::now();
    let body = body.map_err(|r| {
        let status = r.status();
        let msg = if status == StatusCode::PAYLOAD_TOO_LARGE {
            format!("the body is larger than the limit of {} bytes", s.cfg.max_body_bytes)
        } else {
            r.body_text()
        };
        ApiError::new(status, None, msg)
    })?;
    let Inputs { rgb, depth, opts, maps } = parse_request(&body, &s.cfg)?;
    s.in_flight.fetch_add(1, Ordering::Relaxed);
    let _guard = InFlight(&s.in_flight);
    let (reply, answer) = tokio::sync::oneshot::channel();
    match s.jobs.try_send(Job { rgb, depth, opts, maps, arrived, reply }) {
        Ok(()) => {}
        Err(TrySendError::Full(_)) => {
            return Err(ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                None,
                "the queue is full; retry later",
            ))
        }
        Err(TrySendError::Disconnected(_)) => {
            return Err(ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, None, "no inference worker"))
        }
    }
    let left = s.cfg.timeout.saturating_sub(arrived.elapsed());
    match tokio::time::timeout(left, answer).await {
        Ok(Ok(Ok(r))) => {
            s.served.fetch_add(1, Ordering::Relaxed);
            Ok(Json(r))
        }
        Ok(Ok(Err(e))) => Err(e),
        Ok(Err(_)) => {
            Err(ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, None, "the worker dropped the request"))
        }
        Err(_) => Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            None,
            format!("timed out after {:.1} s", s.cfg.timeout.as_secs_f64()),
        )),
    }
}

/// Serves `router` on `listener` until SIGTERM or Ctrl-C; then stops accepting and
/// finishes the requests in flight.
pub async fn serve(listener: tokio::net::TcpListener, router: Router) -> std::io::Result<()> {
    let app = router.into_make_service_with_connect_info::<std::net::SocketAddr>();
    axum::serve(listener, app)
        .with_graceful_shutdown(async {
            #[cfg(unix)]
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(mut term) => {
                    tokio::select! {
                        _ = tokio::signal::ctrl_c() => {}
                        _ = term.recv() => {}
                    }
                }
                Err(_) => {
                    let _ = tokio::signal::ctrl_c().await;
                }
            }
            #[cfg(not(unix))]
            let _ = tokio::signal::ctrl_c().await;
            tracing::info!(target: "gtpcl::access", "shutting down: finishing the requests in flight");
        })
        .await
}
