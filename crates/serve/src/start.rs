//! Starting the service from command-line settings: the flags both `gtpcl serve` and the
//! libtorch-free `gtpcl-serve` take ([`ServiceArgs`]), checked into a [`ServeConfig`] and an
//! [`Access`], and [`run`], which listens and serves until SIGTERM or Ctrl-C.

use crate::{router, serve, Access, ServeConfig};
use gtpcl_infer::Detector;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use thiserror::Error;

/// The service's own settings (the model and its engine are the binary's).
#[derive(Debug, Clone, clap::Args)]
pub struct ServiceArgs {
    /// Address to listen on (port 0 picks a free port; the address is printed).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: String,
    /// Inference workers (each holds a copy of the model).
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Requests that may wait for a worker; more get 503 at once.
    #[arg(long, default_value_t = 16)]
    pub queue: usize,
    /// Seconds from arrival to answer before 503.
    #[arg(long, default_value_t = 30.0)]
    pub timeout_s: f64,
    /// Largest request body, MiB.
    #[arg(long, default_value_t = 64)]
    pub max_body_mib: usize,
    /// Largest image, megapixels.
    #[arg(long, default_value_t = 16.8)]
    pub max_megapixels: f64,
    /// Bearer token every request but /healthz must carry (`Authorization: Bearer T`);
    /// required to listen on anything but loopback.
    #[arg(long, conflicts_with = "token_file")]
    pub token: Option<String>,
    /// File whose first line is the token (keeps it out of the process list).
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// Requests per second per client address (average); beyond it 429.
    #[arg(long)]
    pub rate_limit: Option<f64>,
    /// Largest burst per client (default: twice --rate-limit).
    #[arg(long, requires = "rate_limit")]
    pub burst: Option<f64>,
}

/// Why the service did not start or stopped.
#[derive(Debug, Error)]
pub enum StartError {
    /// A setting is impossible.
    #[error("{0}")]
    Settings(String),
    /// The token file cannot be read or is empty.
    #[error("{path}: {msg}")]
    TokenFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// The address cannot be listened on.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address as given.
        addr: String,
        /// The system's reason.
        source: std::io::Error,
    },
    /// A non-loopback address without a token.
    #[error("{0} is reachable from other machines: give --token or --token-file (or listen on 127.0.0.1)")]
    Exposed(SocketAddr),
    /// The runtime or the server failed.
    #[error("the server stopped: {0}")]
    Io(#[from] std::io::Error),
}

impl ServiceArgs {
    /// The limits and the access rules these flags give, checked.
    pub fn resolve(&self) -> Result<(ServeConfig, Access), StartError> {
        if self.workers == 0
            || self.queue == 0
            || !self.timeout_s.is_finite()
            || self.timeout_s <= 0.0
            || self.max_body_mib == 0
            || !self.max_megapixels.is_finite()
            || self.max_megapixels <= 0.0
        {
            return Err(StartError::Settings(
                "--workers, --queue, --timeout-s, --max-body-mib and --max-megapixels must be positive"
                    .into(),
            ));
        }
        let cfg = ServeConfig {
            max_body_bytes: self.max_body_mib << 20,
            max_pixels: (self.max_megapixels * 1e6) as u64,
            timeout: Duration::from_secs_f64(self.timeout_s),
            queue: self.queue,
        };
        let token = match &self.token_file {
            Some(f) => {
                let text = std::fs::read_to_string(f)
                    .map_err(|e| StartError::TokenFile { path: f.clone(), msg: e.to_string() })?;
                Some(text.lines().next().map(|l| l.trim().to_string()).filter(|t| !t.is_empty()).ok_or_else(
                    || StartError::TokenFile { path: f.clone(), msg: "empty token file".into() },
                )?)
            }
            None => self.token.clone(),
        };
        let access = Access { token, rate_per_s: self.rate_limit, burst: self.burst };
        access.validate().map_err(|e| StartError::Settings(format!("--token / --rate-limit: {e}")))?;
        Ok((cfg, access))
    }
}

/// Listens on `addr` and serves `detectors` (one worker each) with the limits and access rules
/// [`ServiceArgs::resolve`] gave, until SIGTERM or Ctrl-C, with one access-log line per
/// request on stderr (target `gtpcl::access`). `on_listening` gets the bound address before
/// the first request is taken.
pub fn run(
    detectors: Vec<Detector>,
    addr: &str,
    (cfg, access): (ServeConfig, Access),
    on_listening: impl FnOnce(SocketAddr),
) -> Result<(), StartError> {
    if detectors.is_empty() {
        return Err(StartError::Settings("no model to serve".into()));
    }
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(tracing_subscriber::filter::LevelFilter::INFO)
        .with_ansi(false)
        .try_init();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .map_err(|source| StartError::Bind { addr: addr.to_string(), source })?;
        let addr = listener.local_addr()?;
        if !addr.ip().is_loopback() && access.token.is_none() {
            return Err(StartError::Exposed(addr));
        }
        on_listening(addr);
        serve(listener, router(detectors, cfg, &access)).await?;
        Ok(())
    })
}
