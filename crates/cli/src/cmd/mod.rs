//! One function per subcommand: resolve arguments into library settings, call the
//! library, print or write the result.

mod bench;
mod dataset;
mod eval;
mod experiment;
mod export;
mod fit;
mod import;
mod predict;
mod serve;
mod synth;
mod train;

use crate::args::{Cli, Command, DatasetArgs, DatasetCommand};
use anyhow::{Context, Result};
use gtpcl_data::{Dataset, JacquardDepth, ScanOptions};

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Dataset(DatasetCommand::Inspect(a)) => dataset::inspect(a),
        Command::Dataset(DatasetCommand::Render(a)) => dataset::render(a),
        Command::Dataset(DatasetCommand::Split(a)) => dataset::split(a),
        Command::Synth(a) => synth::run(a),
        Command::Train(a) => train::run(*a),
        Command::Fit(a) => fit::run(a),
        Command::Pretrain(a) => experiment::pretrain(a),
        Command::Experiment(a) => experiment::run(a),
        Command::Probe(a) => experiment::probe(a),
        Command::Eval(a) => eval::run(a),
        Command::Predict(a) => predict::run(a),
        Command::Import(a) => import::run(a),
        Command::Export(a) => export::run(a),
        Command::Serve(a) => serve::run(a),
        Command::Loadtest(a) => serve::loadtest(a),
        Command::Bench(a) => bench::run(a),
        Command::BenchMemoryChild(a) => {
            let (preset, _) = bench::nets::NETWORKS
                .into_iter()
                .find(|(_, m)| *m == a.network)
                .with_context(|| format!("unknown network `{}`", a.network))?;
            bench::nets::memory_child(preset, a.runs, a.threads, a.precision)
        }
    }
}

/// Opens the dataset the arguments name.
pub fn open_dataset(a: &DatasetArgs) -> Result<Dataset> {
    let opts = ScanOptions {
        format: a.format,
        jacquard_depth: if a.stereo { JacquardDepth::Stereo } else { JacquardDepth::Perfect },
        regrad: a.regrad.apply(Default::default()),
    };
    Dataset::open(&a.dir, opts).with_context(|| format!("cannot open dataset {}", a.dir.display()))
}

/// The split a `--kind`/`--split` flag names, with its held-out share, folds and seed.
pub fn split_kind(
    k: crate::args::SplitKindArg,
    test_fraction: f64,
    folds: usize,
    fold: usize,
    seed: u64,
) -> gtpcl_data::split::SplitKind {
    use crate::args::SplitKindArg as A;
    use gtpcl_data::split::SplitKind;
    match k {
        A::ImageWise => SplitKind::ImageWise { test_fraction, seed },
        A::KFold => SplitKind::KFold { folds, fold, seed },
        A::ObjectWise => SplitKind::ObjectWise { test_fraction, seed },
        A::Sorted => SplitKind::Sorted { test_fraction },
        A::LeaveOneObjectOut | A::LeaveOneSceneOut => SplitKind::LeaveOneObjectOut { fold },
        A::LeaveOneFolderOut => SplitKind::LeaveOneFolderOut { fold },
        A::RegradSeen => SplitKind::RegradSeen,
        A::RegradUnseen => SplitKind::RegradUnseen,
    }
}

/// Creates the folder an output file goes into, so that `-o runs/x/model.safetensors`
/// works on a fresh clone, where `runs/` does not exist yet.
pub fn make_parent(path: &std::path::Path) -> Result<()> {
    match path.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(dir) => std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display())),
        None => Ok(()),
    }
}

/// Writes JSON atomically.
/// The one overwrite rule of every command that writes files: each output must not exist
/// yet (a folder: must be empty), unless `--force`. Checked before any work, so a refused
/// command costs nothing and replaces nothing. (`train` and `pretrain` apply it to their run
/// folder; `fit` and `experiment` resume in theirs.)
pub fn fresh_outputs<'a>(paths: impl IntoIterator<Item = &'a std::path::Path>, force: bool) -> Result<()> {
    for p in paths {
        let occupied =
            if p.is_dir() { std::fs::read_dir(p).is_ok_and(|mut d| d.next().is_some()) } else { p.exists() };
        if occupied && !force {
            anyhow::bail!("{} exists; pass --force to replace it", p.display());
        }
    }
    Ok(())
}

pub fn write_json(path: &std::path::Path, value: &impl serde::Serialize) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    gtpcl_data::io::write_atomic(path, text.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))
}

/// What a bf16 run on this machine's CPU should be told before it starts: `None` unless
/// `precision` is bf16 on the CPU and `cpu` has no bf16 units.
pub fn bf16_warning(
    precision: gtpcl_nets::precision::Precision,
    device: gtpcl_learn::config::DeviceKind,
    cpu: Option<gtpcl_nets::precision::CpuBf16>,
) -> Option<&'static str> {
    use gtpcl_learn::config::DeviceKind;
    use gtpcl_nets::precision::{CpuBf16, Precision};
    match (precision, device, cpu) {
        (Precision::Bf16, DeviceKind::Cpu, Some(CpuBf16::Emulated)) => Some(
            "warning: --precision bf16 on a CPU without bf16 units (no avx512_bf16 or amx_bf16 in \
             /proc/cpuinfo): libtorch emulates it, many times slower than fp32 (GT's training step 18× \
             on an AVX2 EPYC; `gtpcl bench --only nets --precision bf16` measures it here). \
             --precision fp32 is the fast choice on this machine.",
        ),
        _ => None,
    }
}

/// Prints [`bf16_warning`] for this machine to stderr.
pub fn warn_if_bf16_emulated(
    precision: gtpcl_nets::precision::Precision,
    device: gtpcl_learn::config::DeviceKind,
) {
    if let Some(w) = bf16_warning(precision, device, gtpcl_nets::precision::CpuBf16::detect()) {
        eprintln!("{w}");
    }
}

/// The model at `path` behind its engine: an ONNX graph (`.onnx`, from `gtpcl export
/// --onnx`) on ONNX Runtime, anything else a checkpoint on libtorch. `threads` are
/// ONNX Runtime's intra-op threads (None: one per core); libtorch's are set process-wide.
pub fn load_detector(
    path: &std::path::Path,
    compute: &crate::args::ComputeArgs,
    threads: Option<usize>,
) -> Result<gtpcl_infer::Detector> {
    let (device, precision) = (compute.device, compute.precision);
    use gtpcl_learn::config::DeviceKind;
    use gtpcl_nets::precision::Precision;
    if is_onnx(path) {
        if device != DeviceKind::Cpu || precision != Precision::Fp32 {
            anyhow::bail!(
                "{}: an ONNX graph runs on ONNX Runtime's CPU engine in fp32 here; drop --device and \
                 --precision, or give the checkpoint for libtorch",
                path.display()
            );
        }
        let opts = gtpcl_infer::onnx::OnnxOptions { threads: threads.unwrap_or(0), ..Default::default() };
        let e = gtpcl_infer::onnx::OnnxEngine::load(path, &opts).context("cannot load the ONNX graph")?;
        return Ok(gtpcl_infer::Detector::new(Box::new(e)));
    }
    let mut p =
        gtpcl_learn::infer::Predictor::load(path, device.resolve()?).context("cannot load the checkpoint")?;
    p.precision = precision;
    warn_if_bf16_emulated(precision, device);
    Ok(p.into_detector())
}

/// Whether `path` names an ONNX graph (by its extension).
pub fn is_onnx(path: &std::path::Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("onnx"))
}

#[cfg(test)]
mod tests {
    use super::bf16_warning;
    use gtpcl_learn::config::DeviceKind;
    use gtpcl_nets::precision::{CpuBf16, Precision};

    #[test]
    fn only_emulated_bf16_on_the_cpu_is_warned_of() {
        let w = bf16_warning(Precision::Bf16, DeviceKind::Cpu, Some(CpuBf16::Emulated)).unwrap();
        assert!(w.contains("--precision fp32") && w.contains("avx512_bf16"), "{w}");
        for cpu in [Some(CpuBf16::Avx512), Some(CpuBf16::Amx), Some(CpuBf16::Arm), None] {
            assert_eq!(bf16_warning(Precision::Bf16, DeviceKind::Cpu, cpu), None, "{cpu:?}");
        }
        assert_eq!(bf16_warning(Precision::Fp32, DeviceKind::Cpu, Some(CpuBf16::Emulated)), None);
        assert_eq!(bf16_warning(Precision::Bf16, DeviceKind::Cuda, Some(CpuBf16::Emulated)), None);
    }
}
