//! `gtpcl bench`: speed figures as medians over repetitions, printed as a table and
//! optionally written as JSON. Targets live here, never in timed tests.

pub mod engines;
pub mod nets;

use crate::args::BenchArgs;
use anyhow::{Context, Result};
use clap::ValueEnum;
use gtpcl_data::formats::{Dataset, ScanOptions};
use gtpcl_data::pipeline::{make_example, PipelineConfig};
use gtpcl_data::targets::make_targets;
use gtpcl_grasp::encoding::INPUT_SIZE;
use gtpcl_grasp::postprocess::{detect_grasps, PostprocessConfig};
use gtpcl_grasp::{iou_exact, iou_raster, Grasp, GraspMaps};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// One measured figure.
#[derive(Debug, Serialize)]
pub struct Figure {
    /// What was measured.
    pub name: String,
    /// Median over repetitions.
    pub median: f64,
    /// Smallest and largest repetition.
    pub min: f64,
    /// Largest repetition.
    pub max: f64,
    /// Unit of the figure.
    pub unit: String,
    /// The aim the issue set, if any, in the same unit.
    pub aim: Option<String>,
}

/// Median, min and max of repetitions.
pub fn stats(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let med = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
    (med, v[0], v[n - 1])
}

fn figure(name: &str, reps: Vec<f64>, unit: &str, aim: Option<&str>) -> Figure {
    let (median, min, max) = stats(reps);
    Figure { name: name.into(), median, min, max, unit: unit.into(), aim: aim.map(String::from) }
}

fn threads(a: Option<usize>) -> usize {
    a.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1)
}

pub fn run(a: BenchArgs) -> Result<()> {
    super::fresh_outputs(
        [&a.markdown, &a.json].into_iter().flatten().map(|p| p.as_path()),
        a.overwrite.force,
    )?;
    let want = |n: &str| a.only.is_empty() || a.only.iter().any(|o| o == n);
    // Refused before any benchmark runs, not after minutes of the others.
    if let Some(p) = a.network.iter().find(|p| !nets::NETWORKS.iter().any(|(n, _)| n == *p)) {
        anyhow::bail!(
            "--network {}: the network figures compare gt, gr-conv-net and gg-cnn with the reference",
            p.to_possible_value().map_or_else(String::new, |v| v.get_name().to_string())
        );
    }
    let reps = a.reps.max(1);
    let mut figs = Vec::new();
    let groups = ["data", "iou", "postprocess", "extra", "predict", "nets", "engines"];
    let meter = crate::progress::Meter::items(
        groups.iter().filter(|g| **g == "extra" || want(g)).count(),
        "bench",
        "groups",
    );
    let next = |what: &str| {
        meter.set_message(what.to_string());
    };
    if want("data") {
        next("data");
        let dir = a.dataset.clone().unwrap_or_else(|| PathBuf::from("../shared/data/jacquard-samples"));
        let ds = Dataset::open(&dir, ScanOptions::default())
            .with_context(|| format!("pipeline benchmark needs a Jacquard folder: {}", dir.display()))?;
        figs.push(bench_pipeline(&ds, threads(a.threads), reps, false)?);
        figs.push(bench_pipeline(&ds, 1, reps.min(3), false)?);
        figs.push(bench_pipeline(&ds, threads(a.threads), reps, true)?);
        meter.inc(1);
    }
    if want("iou") {
        next("iou");
        figs.extend(bench_iou(reps));
        meter.inc(1);
    }
    if want("postprocess") {
        next("postprocess");
        figs.push(bench_postprocess(reps));
        meter.inc(1);
    }
    next("synth, targets, loss, memory");
    figs.extend(extra_benches(&a, &want, reps)?);
    meter.inc(1);
    let mut table = None;
    if want("predict") {
        next("predict");
        let dir = a.dataset.clone().unwrap_or_else(|| PathBuf::from("../shared/data/jacquard-samples"));
        let ds = Dataset::open(&dir, ScanOptions::default())
            .with_context(|| format!("predict benchmark needs a Jacquard folder: {}", dir.display()))?;
        figs.extend(nets::predict_path(&ds, threads(a.threads), reps, a.precision)?);
        meter.inc(1);
    }
    if want("nets") {
        next("networks");
        let reference = a.compare_torch.then(|| nets::Reference {
            python: a.python.clone().unwrap_or_else(gtpcl_learn::export::default_python),
            script: a
                .torch_reference
                .clone()
                .unwrap_or_else(|| PathBuf::from("../shared/bench/torch_reference.py")),
        });
        let device = a.device.resolve()?;
        if device.is_cuda() && reference.is_some() {
            anyhow::bail!("--compare-torch runs the CPU-only reference: compare on the CPU");
        }
        let (t, runs) = (threads(a.threads), a.net_runs.max(3));
        table = Some(nets::run(&mut figs, t, runs, &a.network, reference.as_ref(), device, a.precision)?);
    }
    let mut engine_table = None;
    if want("engines") {
        next("engines");
        let dir = a.dataset.clone().unwrap_or_else(|| PathBuf::from("../shared/data/jacquard-samples"));
        let ds = Dataset::open(&dir, ScanOptions::default())
            .with_context(|| format!("the engines benchmark needs a Jacquard folder: {}", dir.display()))?;
        let r = ds.samples.first().context("the dataset is empty")?;
        let (rgb, depth) = (r.rgb.clone().context("no RGB")?, r.depth.clone().context("no depth")?);
        let script =
            a.torch_reference.clone().unwrap_or_else(|| PathBuf::from("../shared/bench/torch_reference.py"));
        let setup = engines::Setup {
            python: a.python.clone().unwrap_or_else(gtpcl_learn::export::default_python),
            reference: a.compare_torch.then_some(script.as_path()),
            threads: threads(a.threads),
            runs: a.net_runs.max(3),
        };
        tch::set_num_threads(setup.threads as i32);
        engine_table = Some(engines::run(&mut figs, &setup, (&rgb, &depth))?);
        meter.inc(1);
    }
    meter.finish();
    println!("{:<48} {:>12} {:>12} {:>12}  {:<10} aim", "benchmark", "median", "min", "max", "unit");
    for f in &figs {
        println!(
            "{:<48} {:>12.3} {:>12.3} {:>12.3}  {:<10} {}",
            f.name,
            f.median,
            f.min,
            f.max,
            f.unit,
            f.aim.as_deref().unwrap_or("")
        );
    }
    let tables: Vec<&String> = table.iter().chain(&engine_table).collect();
    for t in &tables {
        println!("\n{t}");
    }
    if let (Some(p), false) = (&a.markdown, tables.is_empty()) {
        let all: Vec<&str> = tables.iter().map(|t| t.as_str()).collect();
        gtpcl_data::io::write_atomic(p, all.join("\n").as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(p) = &a.json {
        super::write_json(p, &figs)?;
    }
    Ok(())
}

/// Synthetic scenes per second at 1024² (render + labels + all files written), and
/// simulated trials per second.
fn extra_benches(a: &BenchArgs, want: &dyn Fn(&str) -> bool, reps: usize) -> Result<Vec<Figure>> {
    use gtpcl_data::synth::{generate_scene, height_map, trial_scene, write_scene, SynthConfig};
    let mut out = Vec::new();
    let cfg = SynthConfig::default();
    if want("synth") {
        let t = threads(a.threads);
        let dir = std::env::temp_dir().join(format!("gtpcl-bench-synth-{}", std::process::id()));
        let per_rep = 2 * t;
        let mut rates = Vec::new();
        for rep in 0..reps.min(3) {
            let start = Instant::now();
            std::thread::scope(|s| -> Result<()> {
                let hs: Vec<_> = (0..t)
                    .map(|w| {
                        let dir = &dir;
                        let cfg = &cfg;
                        s.spawn(move || -> Result<()> {
                            for i in (w..per_rep).step_by(t) {
                                write_scene(dir, cfg, rep * per_rep + i)?;
                            }
                            Ok(())
                        })
                    })
                    .collect();
                for h in hs {
                    h.join().map_err(|_| anyhow::anyhow!("a synth worker panicked"))??;
                }
                Ok(())
            })?;
            rates.push(per_rep as f64 / start.elapsed().as_secs_f64());
        }
        let _ = std::fs::remove_dir_all(&dir);
        out.push(figure(&format!("synth: 1024² scenes written ({t} thr)"), rates, "scenes/s", Some("≥ 5")));
    }
    if want("trial") {
        let scene = generate_scene(&cfg, 3);
        let (heights, _) = height_map(&scene);
        let ts = trial_scene(&scene, &heights);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let b = scene.objects[0].bounds();
        let grasps: Vec<Grasp> = (0..2000)
            .map(|_| Grasp {
                x: rng.gen_range(b[0]..b[2]),
                y: rng.gen_range(b[1]..b[3]),
                angle: rng.gen_range(-1.57..1.57),
                opening: rng.gen_range(40.0..250.0),
                jaw: rng.gen_range(20.0..60.0),
                quality: 1.0,
            })
            .collect();
        let mut rates = Vec::new();
        for _ in 0..reps {
            let start = Instant::now();
            let ok = grasps.iter().filter(|g| ts.trial(g, &scene.gripper).success()).count();
            std::hint::black_box(ok);
            rates.push(grasps.len() as f64 / start.elapsed().as_secs_f64() / 1e3);
        }
        out.push(figure("simulated grasp trials (1 thr)", rates, "k trials/s", None));
    }
    Ok(out)
}

/// Training samples per second: load + augment + targets, RGB-D, `threads` workers.
/// `cached`: through the decoded-sample cache training uses (`runtime.cache_mib`, 2 GiB),
/// after one uncounted pass that fills it — what the epochs after the first see.
fn bench_pipeline(ds: &Dataset, threads: usize, reps: usize, cached: bool) -> Result<Figure> {
    let cfg = PipelineConfig { label_ratio: 0.3, ..Default::default() };
    let ds = &if cached { ds.clone().with_cache(2048 << 20) } else { ds.clone() };
    let n = ds.samples.len().max(2 * threads);
    let mut rates = Vec::new();
    for rep in 0..reps + cached as usize {
        let t = Instant::now();
        let errors = std::thread::scope(|s| {
            let handles: Vec<_> = (0..threads)
                .map(|w| {
                    s.spawn(move || {
                        let mut bad = 0;
                        for i in (w..n).step_by(threads) {
                            bad += make_example(ds, i % ds.samples.len(), &cfg, rep as u64, true).is_err()
                                as usize;
                        }
                        bad
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap_or(1)).sum::<usize>()
        });
        anyhow::ensure!(errors == 0, "{errors} samples failed to load");
        if !(cached && rep == 0) {
            rates.push(n as f64 / t.elapsed().as_secs_f64());
        }
    }
    let what = if cached { ", decoded-sample cache" } else { "" };
    Ok(figure(
        &format!("pipeline: Jacquard 1024² → 224² RGB-D ({threads} thr{what})"),
        rates,
        "samples/s",
        (threads > 1).then_some(if cached { "≥ 200" } else { "≥ 100" }),
    ))
}

/// Rotated-rectangle IoU pairs per second, exact and raster, on overlapping pairs.
fn bench_iou(reps: usize) -> Vec<Figure> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let pairs: Vec<_> = (0..20_000)
        .map(|_| {
            let a = Grasp::new(
                rng.gen_range(50.0..170.0),
                rng.gen_range(50.0..170.0),
                rng.gen_range(-1.5..1.5),
                rng.gen_range(20.0..80.0),
                rng.gen_range(10.0..40.0),
            );
            let b = Grasp::new(
                a.x + rng.gen_range(-15.0..15.0),
                a.y + rng.gen_range(-15.0..15.0),
                a.angle + rng.gen_range(-0.5..0.5),
                a.opening * rng.gen_range(0.7..1.3),
                a.jaw,
            );
            (a.to_rect(), b.to_rect())
        })
        .collect();
    let mut out = Vec::new();
    for (name, f, aim) in [
        ("IoU exact (convex clipping)", iou_exact as fn(&_, &_) -> f64, Some("≥ 5 M")),
        ("IoU raster (lattice count)", iou_raster, None),
    ] {
        let mut rates = Vec::new();
        for _ in 0..reps {
            let t = Instant::now();
            let mut s = 0.0;
            let rounds = if aim.is_some() { 20 } else { 2 };
            for _ in 0..rounds {
                for (a, b) in &pairs {
                    s += f(std::hint::black_box(a), std::hint::black_box(b));
                }
            }
            std::hint::black_box(s);
            rates.push((rounds * pairs.len()) as f64 / t.elapsed().as_secs_f64() / 1e6);
        }
        out.push(figure(name, rates, "M pairs/s", aim));
    }
    out
}

/// Post-processing of one 224² map set (smooth, decode, peaks → grasps).
fn bench_postprocess(reps: usize) -> Figure {
    let rects: Vec<_> = [(60.0, 60.0, 0.3), (150.0, 80.0, -0.9), (110.0, 160.0, 1.2)]
        .iter()
        .map(|&(x, y, t)| Grasp::new(x, y, t, 50.0, 20.0).to_rect())
        .collect();
    let t = make_targets(&rects, INPUT_SIZE);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let noisy: Vec<f32> = t.quality.iter().map(|q| q * 0.9 + rng.gen_range(0.0..0.1)).collect();
    let maps = GraspMaps::new(INPUT_SIZE, INPUT_SIZE, noisy, t.cos, t.sin, t.width).expect("sizes match");
    let cfg = PostprocessConfig::default();
    let mut times = Vec::new();
    for _ in 0..reps.max(5) * 4 {
        let t = Instant::now();
        std::hint::black_box(detect_grasps(&maps, &cfg, 5));
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    figure("post-process one 224² map set → top-5 grasps", times, "ms", Some("≤ 2"))
}
