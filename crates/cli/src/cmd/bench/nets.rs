//! Network figures of `gtpcl bench`: forward latency at batch 1 (evaluation mode, no
//! gradients) and the training step at batch 16 (forward, Σ Huber over the four maps,
//! backward, Adam — the step `gtpcl train` runs) for GT, GR-ConvNet and GG-CNN at 224²
//! RGB-D, with PyTorch's figures from `shared/bench/torch_reference.py` measured in the
//! same session beside them as ratios (ours / PyTorch; below 1 is faster).

use super::{stats, Figure};
use anyhow::{bail, Context, Result};
use gtpcl_learn::adam::Adam;
use gtpcl_learn::config::{OptimConfig, Preset};
use gtpcl_nets::loss::grasp_loss;
use gtpcl_nets::precision::{with_precision, CpuBf16, Precision};
use gtpcl_nets::Network;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tch::{nn, Device, Kind, Tensor};

/// The networks benchmarked: (our preset, the reference's model name).
pub const NETWORKS: [(Preset, &str); 3] =
    [(Preset::Gt, "gt"), (Preset::GrConvNet, "grconvnet"), (Preset::GgCnn, "ggcnn")];

fn sync(device: Device) {
    if let Device::Cuda(i) = device {
        tch::Cuda::synchronize(i as i64);
    }
}

fn time_ms(device: Device, runs: usize, warmup: usize, mut f: impl FnMut()) -> Vec<f64> {
    for _ in 0..warmup {
        f();
    }
    sync(device);
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            sync(device);
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

/// Our forward (batch 1 and 8) and training-step (batch `train_batch`) times in ms, in
/// `precision` (bf16: autocast around forward and loss, the loss on fp32 maps, backward
/// and Adam on fp32 weights — as `gtpcl train --precision bf16`).
pub fn ours(
    preset: Preset,
    size: i64,
    runs: usize,
    train_batch: i64,
    device: Device,
    precision: Precision,
) -> Result<[Vec<f64>; 3]> {
    tch::manual_seed(0);
    let vs = nn::VarStore::new(device);
    let net = Network::new(&vs.root(), &preset.config(4))?;
    let opts = (Kind::Float, device);
    let x1 = Tensor::randn([1, 4, size, size], opts);
    let fwd = time_ms(device, runs, 3, || {
        let _ = tch::no_grad(|| with_precision(precision, device, || net.forward_t(&x1, false).float()));
    });
    let x8 = Tensor::randn([8, 4, size, size], opts);
    let fwd8 = time_ms(device, (runs / 2).max(3), 1, || {
        let _ = tch::no_grad(|| with_precision(precision, device, || net.forward_t(&x8, false).float()));
    });
    let params: Vec<(String, Tensor)> =
        vs.variables().into_iter().filter(|(_, t)| t.requires_grad()).collect();
    let mut adam = Adam::new(params, OptimConfig::default());
    let xb = Tensor::randn([train_batch, 4, size, size], opts);
    let ys = [(); 4].map(|_| Tensor::rand([train_batch, 1, size, size], opts));
    let step = time_ms(device, (runs / 2).max(3), 1, || {
        adam.zero_grad();
        let loss = with_precision(precision, device, || {
            grasp_loss(&net.forward_t(&xb, true).float(), &ys, &Default::default())
        });
        loss.backward();
        adam.step();
    });
    Ok([fwd, fwd8, step])
}

/// The child process of the memory figure: the reference's workload (forward at batch
/// 1, then training steps at batch 16) and nothing else.
pub fn memory_child(preset: Preset, runs: usize, threads: usize, precision: Precision) -> Result<()> {
    tch::set_num_threads(threads as i32);
    ours(preset, 224, runs, 16, Device::Cpu, precision)?;
    println!("{}", serde_json::json!({ "peak_rss_bytes": peak_rss() }));
    Ok(())
}

/// Runs a command to its end and returns its stdout and the peak resident memory it
/// reported of itself: the last line of stdout `{"peak_rss_bytes": N}`.
pub fn run_measured(cmd: &mut std::process::Command) -> Result<(String, u64)> {
    let out = cmd.output().with_context(|| format!("cannot run {cmd:?}"))?;
    if !out.status.success() {
        bail!("{cmd:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let rss = stdout
        .lines()
        .rev()
        .find_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()?["peak_rss_bytes"].as_u64())
        .with_context(|| format!("{cmd:?} did not report its peak memory"))?;
    Ok((stdout, rss))
}

/// This process's peak resident memory (Linux `VmHWM`), bytes.
pub fn peak_rss() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: u64 = s.lines().find(|l| l.starts_with("VmHWM:"))?.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Runs the reference script in-process through `runpy`, then prints its own peak
/// memory (`resource.getrusage`, kilobytes on Linux) as the last line.
const PY_MEASURED: &str = "import json, resource, runpy, sys\n\
sys.argv = sys.argv[1:]\n\
runpy.run_path(sys.argv[0], run_name='__main__')\n\
print(json.dumps({'peak_rss_bytes': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))\n";

/// PyTorch's forward and train-step medians (ms) and peak memory (bytes) from the
/// reference script: forward at batch 1, then training steps at batch 16.
pub fn reference(
    python: &Path,
    script: &Path,
    model: &str,
    threads: usize,
    runs: usize,
    precision: Precision,
) -> Result<(f64, f64, u64)> {
    let (stdout, rss) = run_measured(
        std::process::Command::new(python)
            .args(["-c", PY_MEASURED])
            .arg(script)
            .args(["--model", model, "--channels", "4", "--size", "224", "--threads", &threads.to_string()])
            .args(["--runs", &runs.to_string(), "--precision", precision.name()]),
    )?;
    let (mut fwd, mut step) = (None, None);
    for line in stdout.lines() {
        let v: serde_json::Value =
            serde_json::from_str(line).with_context(|| format!("reference printed `{line}`"))?;
        match v["what"].as_str() {
            Some("forward") => fwd = v["median_ms"].as_f64(),
            Some("train_step") => step = v["median_ms"].as_f64(),
            _ => {}
        }
    }
    match (fwd, step) {
        (Some(f), Some(s)) => Ok((f, s, rss)),
        _ => bail!("the reference printed no forward/train_step figures"),
    }
}

/// Where the reference lives and which Python runs it.
pub struct Reference {
    /// Python with torch (the project's `.venv/bin/python`).
    pub python: PathBuf,
    /// `torch_reference.py`.
    pub script: PathBuf,
}

/// Measures every network, ours in `precision` and (when `reference` is given)
/// PyTorch's in fp32 and in bf16 autocast (fp32 only where the CPU has no bf16 units), in
/// this session; figures are appended to
/// `figs`, and the ratio table (ours against PyTorch's faster mode) is returned as
/// markdown.
pub fn run(
    figs: &mut Vec<Figure>,
    threads: usize,
    runs: usize,
    only: &[Preset],
    reference_of: Option<&Reference>,
    device: Device,
    precision: Precision,
) -> Result<String> {
    tch::set_num_threads(threads as i32);
    let p = precision.name();
    let mut md = format!(
        "| network | forward b1 ours {p} (ms) | PyTorch fp32 | PyTorch bf16 | ratio to the faster | forward b8 ours (ms) | \
         train step b16 ours {p} (ms) | PyTorch fp32 | PyTorch bf16 | ratio to the faster | peak memory ours (MiB) | \
         PyTorch (faster mode) | ratio |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let exe = std::env::current_exe()?;
    let mib = |b: u64| b as f64 / 1048576.0;
    for (preset, model) in NETWORKS.into_iter().filter(|(p, _)| only.is_empty() || only.contains(p)) {
        let name = preset.config(4).name();
        let [fwd, fwd8, step] = ours(preset, 224, runs, 16, device, precision)?;
        let f = stats(fwd);
        let f8 = stats(fwd8);
        let st = stats(step);
        let (_, our_rss) = run_measured(
            std::process::Command::new(&exe)
                .args(["bench-memory-child", "--network", model, "--runs", &runs.to_string()])
                .args(["--threads", &threads.to_string(), "--precision", p]),
        )?; // host memory of a CPU run (the PyTorch reference is CPU-only)
            // A reference that fails costs its own cells (named on stderr), not the table; where
            // the CPU has no bf16 units PyTorch's bf16 is emulated (minutes a network) and is not run.
        let no_bf16 = CpuBf16::detect() == Some(CpuBf16::Emulated);
        let measure = |r: &Reference, prec: Precision| {
            reference(&r.python, &r.script, model, threads, runs, prec)
                .map_err(|e| eprintln!("bench: PyTorch {} {model}: {e:#}", prec.name()))
                .ok()
        };
        let (pt32, pt16) = match reference_of {
            Some(r) => {
                (measure(r, Precision::Fp32), if no_bf16 { None } else { measure(r, Precision::Bf16) })
            }
            None => (None, None),
        };
        let faster = |pick: fn(&(f64, f64, u64)) -> f64| match (pt32, pt16) {
            (Some(a), Some(b)) => Some(pick(&a).min(pick(&b))),
            (Some(a), None) | (None, Some(a)) => Some(pick(&a)),
            (None, None) => None,
        };
        let (fwd_best, step_best) = (faster(|r| r.0), faster(|r| r.1));
        let mem_best = match (pt32, pt16) {
            (Some(a), Some(b)) => Some(if b.1 < a.1 { b.2 } else { a.2 }),
            (Some(a), None) | (None, Some(a)) => Some(a.2),
            (None, None) => None,
        };
        let fig = |what: &str, (median, min, max): (f64, f64, f64), unit: &str, aim: Option<String>| Figure {
            name: format!(
                "{name} {what} 224² RGB-D ({}, {p})",
                if device.is_cuda() { "cuda".to_string() } else { format!("{threads} thr") }
            ),
            median,
            min,
            max,
            unit: unit.into(),
            aim,
        };
        let vs = |t: Option<f64>, ours: f64, digits: usize| {
            let pick = |r: (f64, f64, u64)| if digits == 1 { r.0 } else { r.1 };
            let show = |r: Option<(f64, f64, u64)>, why: &str| {
                r.map_or(why.to_string(), |r| format!("{:.digits$}", pick(r)))
            };
            let bf = if no_bf16 { "not run (no bf16 units)" } else { "failed" };
            t.map(|best| {
                format!(
                    "PyTorch fp32 {} / bf16 {} ms, ratio to the faster {:.2}",
                    show(pt32, "failed"),
                    show(pt16, bf),
                    ours / best
                )
            })
        };
        let ours_mib = mib(our_rss);
        figs.push(fig("forward b1", f, "ms", vs(fwd_best, f.0, 1)));
        figs.push(fig("forward b8", f8, "ms", None));
        figs.push(fig("train step b16", st, "ms", vs(step_best, st.0, 0)));
        figs.push(fig(
            "peak memory, fwd b1 + train b16",
            (ours_mib, ours_mib, ours_mib),
            "MiB",
            mem_best.map(|m| format!("PyTorch {:.0} MiB, ratio {:.2}", mib(m), ours_mib / mib(m))),
        ));
        // FLOPs from the layer shapes; a training step costs ≈ 3 forwards (forward, and the
        // backward's gradients of inputs and of weights).
        let gflop = gtpcl_nets::flops::forward_flops(&preset.config(4), 224) as f64 / 1e9;
        let peak = peak_gflops(threads, precision);
        let of_peak = |g: f64| {
            peak.as_ref()
                .map(|(pk, how)| format!("{:.0}% of the {p} peak {pk:.0} GFLOP/s ({how})", 100.0 * g / pk))
        };
        figs.push(fig("GFLOP per forward (layer shapes)", (gflop, gflop, gflop), "GFLOP", None));
        let g1 = gflop / (f.0 / 1e3);
        figs.push(fig("forward b1 achieved", (g1, g1, g1), "GFLOP/s", of_peak(g1)));
        let gs = 3.0 * 16.0 * gflop / (st.0 / 1e3);
        figs.push(fig("train step b16 achieved (≈3× forward)", (gs, gs, gs), "GFLOP/s", of_peak(gs)));
        let cell = |v: Option<f64>, p: usize| v.map_or("–".to_string(), |v| format!("{v:.p$}"));
        let bf_cell = |v: Option<f64>, p: usize| match (v, no_bf16 && reference_of.is_some()) {
            (None, true) => "not run (no bf16 units)".to_string(),
            (v, _) => cell(v, p),
        };
        md.push_str(&format!(
            "| {name} | {:.1} | {} | {} | {} | {:.1} | {:.0} | {} | {} | {} | {ours_mib:.0} | {} | {} |\n",
            f.0,
            cell(pt32.map(|r| r.0), 1),
            bf_cell(pt16.map(|r| r.0), 1),
            cell(fwd_best.map(|t| f.0 / t), 2),
            f8.0,
            st.0,
            cell(pt32.map(|r| r.1), 0),
            bf_cell(pt16.map(|r| r.1), 0),
            cell(step_best.map(|t| st.0 / t), 2),
            cell(mem_best.map(mib), 0),
            cell(mem_best.map(|m| ours_mib / mib(m)), 2),
        ));
    }
    Ok(md)
}

/// The machine's peak for `threads` cores in `precision`, GFLOP/s, and how it was
/// reckoned. fp32: vector lanes from the CPU flags (AVX-512: 16, AVX2: 8, else 4) × 2
/// (fused multiply-add) × 2 FMA units per core (an assumption: server cores of the
/// AVX-512 era have two) × the clock `/proc/cpuinfo` reports now (turbo may run higher).
/// bf16: with AMX-BF16, one TMUL per core doing a 16×32 by 32×16 tile product (16·16·32
/// multiply-adds) every 16 cycles, i.e. 1024 FLOP per cycle per core (Intel's figure for
/// Sapphire Rapids); with only AVX-512-BF16 (or Arm's BF16), twice the fp32 lanes; without
/// bf16 units ([`CpuBf16::Emulated`]) the fp32 peak, which emulation does not reach. `None` off Linux.
pub fn peak_gflops(threads: usize, precision: Precision) -> Option<(f64, String)> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let flags = info.lines().find(|l| l.starts_with("flags"))?;
    let lanes = if flags.contains(" avx512f") {
        16.0
    } else if flags.contains(" avx2") {
        8.0
    } else {
        4.0
    };
    let mhz: f64 = info.lines().find(|l| l.starts_with("cpu MHz"))?.split(':').nth(1)?.trim().parse().ok()?;
    let ghz = mhz / 1e3;
    Some(match precision {
        Precision::Fp32 => (
            threads as f64 * lanes * 2.0 * 2.0 * ghz,
            format!("{threads} cores × {lanes} lanes × 2 FMA × 2 units × {ghz:.2} GHz"),
        ),
        Precision::Bf16 => match CpuBf16::from_cpuinfo(&info)? {
            CpuBf16::Amx => {
                (threads as f64 * 1024.0 * ghz, format!("{threads} cores × AMX 1024 FLOP/cycle × {ghz:.2} GHz"))
            }
            CpuBf16::Avx512 | CpuBf16::Arm => (
                threads as f64 * lanes * 2.0 * 2.0 * 2.0 * ghz,
                format!("{threads} cores × {} bf16 lanes × 2 FMA × 2 units × {ghz:.2} GHz", 2.0 * lanes),
            ),
            // Emulated bf16 runs on the fp32 units at best.
            CpuBf16::Emulated => (
                threads as f64 * lanes * 2.0 * 2.0 * ghz,
                format!(
                    "no bf16 units, emulated: the fp32 peak, {threads} cores × {lanes} lanes × 2 FMA × 2 units × {ghz:.2} GHz"
                ),
            ),
        },
    })
}

/// The `predict` path on a real Jacquard sample (PNG + TIFF on disk → grasps), split
/// into load (read, then `decode_inputs` as `predict` and the service call it: checks,
/// both images decoded at once), preprocess (frame, inpaint, normalise), network (GT at
/// 224² RGB-D, batch 1, in `precision`) and post-process (smoothing, peaks); medians in ms.
pub fn predict_path(
    ds: &gtpcl_data::Dataset,
    threads: usize,
    runs: usize,
    precision: Precision,
) -> Result<Vec<Figure>> {
    use gtpcl_data::io::read_bytes;
    use gtpcl_data::transform::{make_view, Augmentation};
    use gtpcl_grasp::postprocess::{detect_grasps, PostprocessConfig};
    use gtpcl_infer::request::{decode_inputs, DetectOptions};
    tch::set_num_threads(threads as i32);
    let r = ds.samples.first().context("the dataset is empty")?;
    let (rgb_path, depth_path) = (r.rgb.clone().context("no RGB")?, r.depth.clone().context("no depth")?);
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = Network::new(&vs.root(), &Preset::Gt.config(4))?;
    let post = PostprocessConfig::default();
    let opts = DetectOptions::default();
    let mut phases: [Vec<f64>; 5] = Default::default();
    for i in 0..runs + 1 {
        let t = Instant::now();
        let (rgb, depth) = (read_bytes(&rgb_path)?, read_bytes(&depth_path)?);
        let sample = decode_inputs(gtpcl_data::Modality::Rgbd, Some(&rgb), Some(&depth), &opts)
            .map_err(|e| anyhow::anyhow!("{}: {e}", rgb_path.display()))?
            .sample;
        let t_load = t.elapsed();
        let view = make_view(&sample, ds.format.framing(), &Augmentation::NONE, 224)?;
        let x = Tensor::from_slice(&view.input(gtpcl_data::Modality::Rgbd)?).view([1, 4, 224, 224]);
        let t_pre = t.elapsed();
        let out =
            tch::no_grad(|| with_precision(precision, Device::Cpu, || net.forward_t(&x, false).float()));
        let maps = gtpcl_learn::infer::output_maps(&out).remove(0);
        let t_net = t.elapsed();
        let g = detect_grasps(&maps, &post, 5);
        std::hint::black_box(g);
        let t_all = t.elapsed();
        if i == 0 {
            continue; // warm-up
        }
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        phases[0].push(ms(t_load));
        phases[1].push(ms(t_pre - t_load));
        phases[2].push(ms(t_net - t_pre));
        phases[3].push(ms(t_all - t_net));
        phases[4].push(ms(t_all));
    }
    let net = format!("network (GT, {})", precision.name());
    let names = ["load (read; decode PNG ∥ TIFF)", "preprocess", &net, "post-process", "total"];
    Ok(names
        .iter()
        .zip(phases)
        .map(|(n, v)| {
            let (median, min, max) = stats(v);
            Figure {
                name: format!("predict 1024² → grasps: {n}"),
                median,
                min,
                max,
                unit: "ms".into(),
                aim: None,
            }
        })
        .collect())
}
