//! What makes the service safe to expose: a bearer token, a per-client rate limit, and
//! one access-log line per request (through `tracing`, target `gtpcl::access`: method,
//! path, status, latency, client).
//!
//! With a token, every route but `GET /healthz` (a container's liveness probe) needs
//! `Authorization: Bearer <token>`; anything else is answered 401 and logged at warn
//! level. The rate limit is a token bucket per client address: `rate` requests per
//! second on average, bursts of up to `burst`; beyond it 429 with `Retry-After`.

use crate::ApiError;
use axum::extract::{ConnectInfo, Request, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Clients whose buckets are remembered at most; beyond, full (idle) buckets are dropped.
const MAX_CLIENTS: usize = 10_000;

/// Who may call the service, and how often.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Access {
    /// Bearer token every request (but `/healthz`) must carry.
    pub token: Option<String>,
    /// Requests per second per client address (average).
    pub rate_per_s: Option<f64>,
    /// Largest burst per client (default: twice the rate, at least 1).
    pub burst: Option<f64>,
}

impl Access {
    /// Checks the settings: a token that is not empty, a positive finite rate and burst.
    pub fn validate(&self) -> Result<(), String> {
        if let Some(t) = &self.token {
            if t.trim().is_empty() || t.chars().any(|c| c.is_whitespace() || c.is_control()) {
                return Err("the token must be non-empty, without spaces or control characters".into());
            }
        }
        for (name, v) in [("rate limit", self.rate_per_s), ("burst", self.burst)] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(format!("the {name} must be a positive number, not {v}"));
                }
            }
        }
        Ok(())
    }
}

pub(crate) struct Guard {
    token: Option<Vec<u8>>,
    rate: Option<(f64, f64)>,
    buckets: Mutex<HashMap<IpAddr, (f64, Instant)>>,
}

impl Guard {
    pub(crate) fn new(a: &Access) -> Self {
        let rate = a.rate_per_s.map(|r| (r, a.burst.unwrap_or((2.0 * r).max(1.0))));
        Guard {
            token: a.token.as_ref().map(|t| t.as_bytes().to_vec()),
            rate,
            buckets: Mutex::new(HashMap::new()),
        }
    }

    fn authorised(&self, req: &Request) -> bool {
        let Some(want) = &self.token else { return true };
        if req.uri().path() == "/healthz" {
            return true;
        }
        let got = req
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.as_bytes().strip_prefix(b"Bearer "))
            .unwrap_or_default();
        // Length and content compared without an early exit.
        got.len() == want.len() && got.iter().zip(want).fold(0u8, |acc, (a, b)| acc | (a ^ b)) == 0
    }

    /// Takes one request from `client`'s bucket; `Err(seconds)` to wait when it is empty.
    fn take(&self, client: IpAddr) -> Result<(), f64> {
        let Some((rate, burst)) = self.rate else { return Ok(()) };
        let now = Instant::now();
        let mut b = self.buckets.lock().expect("rate-limit lock");
        if b.len() >= MAX_CLIENTS && !b.contains_key(&client) {
            b.retain(|_, (tokens, at)| *tokens + at.elapsed().as_secs_f64() * rate < burst);
        }
        let (tokens, at) = b.entry(client).or_insert((burst, now));
        *tokens = (*tokens + now.duration_since(*at).as_secs_f64() * rate).min(burst);
        *at = now;
        if *tokens >= 1.0 {
            *tokens -= 1.0;
            Ok(())
        } else {
            Err((1.0 - *tokens) / rate)
        }
    }
}

/// The middleware: authorise, rate-limit, run, log.
pub(crate) async fn guard(State(g): State<Arc<Guard>>, req: Request, next: Next) -> Response {
    let t = Instant::now();
    let client = req.extensions().get::<ConnectInfo<SocketAddr>>().map(|c| c.0);
    let (method, path) = (req.method().clone(), req.uri().path().to_string());
    let ip = client.map_or(IpAddr::from([0, 0, 0, 0]), |c| c.ip());
    let resp = if !g.authorised(&req) {
        let mut r = ApiError::new(
            StatusCode::UNAUTHORIZED,
            Some("authorization"),
            "missing or wrong token: send `Authorization: Bearer <token>`",
        )
        .into_response();
        r.headers_mut().insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        r
    } else if let Err(wait) = g.take(ip) {
        let mut r =
            ApiError::new(StatusCode::TOO_MANY_REQUESTS, None, format!("rate limit: retry in {wait:.2} s"))
                .into_response();
        r.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from(wait.ceil().max(1.0) as u64));
        r
    } else {
        next.run(req).await
    };
    let status = resp.status().as_u16();
    // Milliseconds to two decimals (10 µs): what a log reader can use, not 0.07037199999999999.
    let ms = (t.elapsed().as_secs_f64() * 1e5).round() / 100.0;
    let client = client.map_or_else(|| "-".to_string(), |c| c.to_string());
    if status == 401 {
        tracing::warn!(target: "gtpcl::access", %method, path, status, latency_ms = ms, %client, "unauthorised");
    } else {
        tracing::info!(target: "gtpcl::access", %method, path, status, latency_ms = ms, %client, "request");
    }
    resp
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn the_bucket_allows_a_burst_then_the_rate() {
        let g = Guard::new(&Access { rate_per_s: Some(20.0), burst: Some(3.0), ..Access::default() });
        let ip = IpAddr::from([10, 0, 0, 1]);
        assert!((0..3).all(|_| g.take(ip).is_ok()));
        let wait = g.take(ip).unwrap_err();
        assert!(wait > 0.0 && wait <= 0.05 + 1e-9, "{wait}");
        // Another client has its own bucket; after 1/20 s one more request passes.
        assert!(g.take(IpAddr::from([10, 0, 0, 2])).is_ok());
        std::thread::sleep(Duration::from_millis(60));
        assert!(g.take(ip).is_ok());
    }

    #[test]
    fn settings_are_checked() {
        assert!(Access { token: Some("a b".into()), ..Access::default() }.validate().is_err());
        assert!(Access { token: Some(String::new()), ..Access::default() }.validate().is_err());
        assert!(Access { rate_per_s: Some(0.0), ..Access::default() }.validate().is_err());
        assert!(Access { rate_per_s: Some(f64::NAN), ..Access::default() }.validate().is_err());
        assert!(Access { token: Some("s3cret".into()), rate_per_s: Some(5.0), burst: None }
            .validate()
            .is_ok());
    }
}
