//! `gtpcl serve` (the HTTP grasp service) and `gtpcl loadtest` (a bounded load test of
//! a running service).

use crate::args::{LoadtestArgs, ServeArgs};
use anyhow::{bail, Context, Result};
use base64::Engine;
use gtpcl_serve::client;
use serde::Serialize;
use std::io::Write;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

pub fn run(a: ServeArgs) -> Result<()> {
    let settings = a.service.resolve()?; // checked before the models load
    gtpcl_learn::run::set_threads(a.threads);
    let mut detectors = (0..a.service.workers)
        .map(|_| super::load_detector(&a.checkpoint, &a.compute, a.threads))
        .collect::<Result<Vec<_>>>()?;
    let frame = a.frame.resolve(detectors[0].card(), false)?;
    for d in &mut detectors {
        (d.frame, d.tta) = (frame, a.frame.tta);
    }
    eprintln!(
        "engine: {}; framing: {}",
        detectors[0].engine.name(),
        frame.describe(detectors[0].card().input_size)
    );
    gtpcl_serve::start::run(detectors, &a.service.addr, settings, |addr| {
        println!("listening on http://{addr}");
        let _ = std::io::stdout().flush();
    })?;
    Ok(())
}

#[derive(Serialize)]
struct LoadReport {
    requests: usize,
    concurrency: usize,
    /// Requests whose answer was not the expected one (status, or grasps differing from
    /// the first good answer), including failed connections.
    errors: usize,
    bad_requests: usize,
    seconds: f64,
    requests_per_s: f64,
    p50_ms: f64,
    p99_ms: f64,
    max_ms: f64,
    server_rss_before: Option<u64>,
    server_rss_after_warmup: Option<u64>,
    server_rss_after: Option<u64>,
    rss_growth_after_warmup_pct: Option<f64>,
}

fn rss(addr: &str) -> Option<u64> {
    client::get(addr, "/healthz").ok()?.json()["rss_bytes"].as_u64()
}

pub fn loadtest(a: LoadtestArgs) -> Result<()> {
    super::fresh_outputs(a.json.as_deref(), a.overwrite.force)?;
    let b64 = |p: &std::path::Path| -> Result<String> {
        Ok(base64::engine::general_purpose::STANDARD.encode(gtpcl_data::io::read_bytes(p)?))
    };
    let mut body = serde_json::Map::new();
    if let Some(p) = &a.rgb {
        body.insert("rgb".into(), b64(p)?.into());
    }
    if let Some(p) = &a.depth {
        body.insert("depth".into(), b64(p)?.into());
    }
    if let Some(k) = &a.intrinsics {
        if k.len() != 4 {
            bail!("--intrinsics takes fx,fy,cx,cy");
        }
        body.insert("intrinsics".into(), serde_json::json!({"fx": k[0], "fy": k[1], "cx": k[2], "cy": k[3]}));
    }
    let body = serde_json::to_vec(&body)?;
    if !(0.0..=1.0).contains(&a.bad_share) {
        bail!("--bad-share {} is not in [0, 1]", a.bad_share);
    }
    // Bad requests: (body, expected status), taken in turn.
    let huge_png = {
        let mut b = b"\x89PNG\r\n\x1a\n\0\0\0\x0dIHDR".to_vec();
        b.extend(100_000u32.to_be_bytes());
        b.extend(100_000u32.to_be_bytes());
        b.extend([8, 2, 0, 0, 0, 0, 0, 0, 0]);
        base64::engine::general_purpose::STANDARD.encode(b)
    };
    let bad: [(Vec<u8>, u16); 3] = [
        (br#"{"rgb": "***not base64***"}"#.to_vec(), 400),
        (br#"{"rgb": "", "bogus": 1}"#.to_vec(), 400),
        (serde_json::to_vec(&serde_json::json!({"rgb": huge_png, "depth": huge_png}))?, 413),
    ];
    let is_bad = |k: usize| ((k + 1) as f64 * a.bad_share).floor() > (k as f64 * a.bad_share).floor();
    let warmup = a.warmup.unwrap_or((a.requests / 10).clamp(1, 100)).min(a.requests);
    let before = rss(&a.addr).with_context(|| format!("no service answers /healthz at {}", a.addr))?;
    let reference: Mutex<Option<serde_json::Value>> = Mutex::new(None);
    let after_warmup: Mutex<Option<u64>> = Mutex::new(None);
    let next = AtomicUsize::new(0);
    let (errors, sent_bad, done) = (AtomicUsize::new(0), AtomicUsize::new(0), AtomicUsize::new(0));
    let lat = Mutex::new(Vec::with_capacity(a.requests));
    let pb = crate::progress::bar(a.requests, "requests", "requests");
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..a.concurrency.max(1) {
            s.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                if k >= a.requests {
                    break;
                }
                let (payload, want) = if is_bad(k) {
                    sent_bad.fetch_add(1, Ordering::Relaxed);
                    let (b, w) = &bad[k % bad.len()];
                    (b.as_slice(), *w)
                } else {
                    (body.as_slice(), 200)
                };
                let t = Instant::now();
                let reply = client::request_with(
                    &a.addr,
                    "POST",
                    "/v1/grasps",
                    "application/json",
                    payload,
                    a.token.as_deref(),
                );
                let right = match reply {
                    Ok(r) if r.status == want && want != 200 => true,
                    Ok(r) if r.status == 200 && want == 200 => {
                        // Every good request must get the same grasps as the first.
                        let grasps = r.json()["grasps"].clone();
                        let mut first = reference.lock().expect("reference lock");
                        first.get_or_insert_with(|| grasps.clone()) == &grasps
                    }
                    _ => false,
                };
                if !right {
                    errors.fetch_add(1, Ordering::Relaxed);
                }
                lat.lock().expect("latency lock").push(t.elapsed().as_secs_f64() * 1e3);
                if done.fetch_add(1, Ordering::Relaxed) + 1 == warmup {
                    *after_warmup.lock().expect("rss lock") = rss(&a.addr);
                }
                pb.inc(1);
            });
        }
    });
    let seconds = t0.elapsed().as_secs_f64();
    pb.finish();
    let mut l = lat.into_inner().expect("latency lock");
    l.sort_by(f64::total_cmp);
    let q = |f: f64| l[((l.len() as f64 * f).ceil() as usize).clamp(1, l.len()) - 1];
    let warm = after_warmup.into_inner().expect("rss lock");
    let after = rss(&a.addr);
    let r = LoadReport {
        requests: a.requests,
        concurrency: a.concurrency,
        errors: errors.into_inner(),
        bad_requests: sent_bad.into_inner(),
        seconds,
        requests_per_s: a.requests as f64 / seconds,
        p50_ms: q(0.5),
        p99_ms: q(0.99),
        max_ms: q(1.0),
        server_rss_before: Some(before),
        server_rss_after_warmup: warm,
        server_rss_after: after,
        rss_growth_after_warmup_pct: warm.zip(after).map(|(w, e)| 100.0 * (e as f64 - w as f64) / w as f64),
    };
    let mib = |b: Option<u64>| b.map_or("?".into(), |b| format!("{:.1} MiB", b as f64 / 1048576.0));
    println!(
        "{} requests, {} at a time ({} malformed or oversized): {:.1} req/s, p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms, {} errors; server memory {} → {} after {warmup} → {} ({:+.1}% after warm-up)",
        r.requests,
        r.concurrency,
        r.bad_requests,
        r.requests_per_s,
        r.p50_ms,
        r.p99_ms,
        r.max_ms,
        r.errors,
        mib(r.server_rss_before),
        mib(r.server_rss_after_warmup),
        mib(r.server_rss_after),
        r.rss_growth_after_warmup_pct.unwrap_or(f64::NAN),
    );
    if let Some(p) = &a.json {
        super::write_json(p, &r)?;
    }
    if r.errors > 0 {
        bail!("{} of {} requests got a wrong answer or none", r.errors, r.requests);
    }
    Ok(())
}
