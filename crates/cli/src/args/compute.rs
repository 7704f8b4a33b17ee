//! Where and how `eval`, `predict` and `serve` run a model: the device and the precision.

use clap::Args;
use gtpcl_learn::config::DeviceKind;
use gtpcl_nets::precision::Precision;

/// The device and precision of a model's forward passes.
#[derive(Debug, Clone, Copy, Args)]
pub struct ComputeArgs {
    /// Compute device (a checkpoint on libtorch; an ONNX graph runs on ONNX Runtime's CPU).
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: DeviceKind,
    /// Forward passes in fp32 or bf16 autocast (AVX-512-BF16 / AMX on the CPU; an ONNX graph
    /// runs in fp32).
    #[arg(long, value_enum, default_value = "fp32")]
    pub precision: Precision,
}
