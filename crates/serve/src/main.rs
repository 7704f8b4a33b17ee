//! `gtpcl-serve`: the grasp service without libtorch. It serves an ONNX graph written by
//! `gtpcl export --onnx` (the model card rides in its metadata) on ONNX Runtime, whose
//! library is loaded at start (`$GTPCL_ONNXRUNTIME`, beside the binary, or the project's
//! `.venv`). Same API, limits and access rules as `gtpcl serve`; a checkpoint needs
//! `gtpcl serve` (libtorch).
#![allow(clippy::print_stdout, clippy::print_stderr)]

use clap::Parser;
use gtpcl_infer::onnx::{GraphOptimisation, OnnxEngine, OnnxOptions};
use gtpcl_infer::{Detector, Tta};
use gtpcl_serve::start::{run, ServiceArgs};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// The GT-PCL grasp service on ONNX Runtime (no libtorch): POST /v1/grasps, GET /v1/model,
/// GET /healthz, described by openapi.json.
#[derive(Debug, Parser)]
#[command(name = "gtpcl-serve", version)]
struct Cli {
    /// The ONNX graph (`gtpcl export --checkpoint C --onnx model.onnx`).
    #[arg(long, required_unless_present = "healthcheck")]
    model: Option<PathBuf>,
    /// Ask the service at HOST:PORT for /healthz and exit 0 if it answers 200, else 1 (a
    /// container's HEALTHCHECK: the image needs no curl).
    #[arg(long, value_name = "HOST:PORT", conflicts_with = "model")]
    healthcheck: Option<String>,
    /// Test-time augmentation: maps averaged over flips and quarter turns (2, 4 or 8 passes).
    #[arg(long, value_enum, default_value = "off")]
    tta: Tta,
    #[command(flatten)]
    level: gtpcl_infer::card::LevelArgs,
    /// ONNX Runtime's intra-op threads per worker (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// ONNX Runtime's graph optimisation when the model loads.
    #[arg(long, value_enum, default_value = "all")]
    graph_optimisation: GraphOptimisation,
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(addr) = &cli.healthcheck {
        return match gtpcl_serve::client::get(addr, "/healthz") {
            Ok(r) if r.status == 200 => ExitCode::SUCCESS,
            Ok(r) => {
                eprintln!("{addr}/healthz answered {}", r.status);
                ExitCode::FAILURE
            }
            Err(e) => {
                eprintln!("{addr}/healthz: {e}");
                ExitCode::FAILURE
            }
        };
    }
    match start(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn start(cli: &Cli) -> Result<(), Box<dyn std::error::Error>> {
    let model = cli.model.as_ref().expect("clap requires --model");
    let settings = cli.service.resolve()?; // checked before the models load
    let opts = OnnxOptions { threads: cli.threads.unwrap_or(0), optimisation: cli.graph_optimisation };
    let mut detectors = Vec::with_capacity(cli.service.workers);
    for _ in 0..cli.service.workers.max(1) {
        let mut d = Detector::new(Box::new(OnnxEngine::load(model, &opts)?));
        d.tta = cli.tta;
        let level = d.card().levelling(cli.level.choice());
        d.frame = d.frame.levelled(level, d.card().modality).map_err(|e| match e {
            gtpcl_data::DataError::Invalid(f) => format!("--{}: {}", f.field, f.msg),
            e => e.to_string(),
        })?;
        detectors.push(d);
    }
    let lib = gtpcl_infer::onnx::load_library()?;
    let card = detectors[0].card();
    eprintln!(
        "engine: onnxruntime ({}); model: {} {} {}²; framing: {}",
        lib.display(),
        card.network_name(),
        card.modality.name(),
        card.input_size,
        detectors[0].frame.describe(card.input_size)
    );
    run(detectors, &cli.service.addr, settings, |addr| {
        println!("listening on http://{addr}");
        let _ = std::io::stdout().flush();
    })?;
    Ok(())
}
