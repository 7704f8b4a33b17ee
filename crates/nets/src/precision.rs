//! Numeric precision of a forward pass: fp32, or bf16 mixed precision through
//! libtorch's CPU autocast (the machinery of PyTorch's `torch.autocast("cpu",
//! dtype=torch.bfloat16)`: matrix products and convolutions in bf16 — AVX-512-BF16 and AMX
//! tiles on CPUs that have them — reductions, norms and losses in fp32, weights kept in
//! fp32). On CUDA the same switch is CUDA autocast to bf16.

use serde::{Deserialize, Serialize};
use tch::Device;

extern "C" {
    fn gtpcl_autocast_cpu_enter(enabled: bool) -> bool;
    fn gtpcl_autocast_cpu_exit(prev: bool);
    fn gtpcl_autocast_cpu_enabled() -> bool;
}

/// Precision of forward passes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// float32 throughout.
    #[default]
    Fp32,
    /// bfloat16 autocast (mixed precision, fp32 weights).
    Bf16,
}

impl Precision {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Precision::Fp32 => "fp32",
            Precision::Bf16 => "bf16",
        }
    }
}

/// Runs `f` with autocast as `p` says on `device`. Outputs made inside may be bf16:
/// callers convert what they keep (`to_kind(Kind::Float)`).
#[allow(unsafe_code)] // the FFI calls into the C++ shim (build.rs); the workspace denies unsafe elsewhere
pub fn with_precision<T>(p: Precision, device: Device, f: impl FnOnce() -> T) -> T {
    match (p, device) {
        (Precision::Fp32, _) => f(),
        (Precision::Bf16, Device::Cpu) => {
            // SAFETY: plain calls into libtorch's thread-local autocast state, paired.
            let prev = unsafe { gtpcl_autocast_cpu_enter(true) };
            let out = f();
            unsafe { gtpcl_autocast_cpu_exit(prev) };
            out
        }
        (Precision::Bf16, _) => tch::autocast(true, f),
    }
}

/// Whether CPU autocast is on in this thread.
#[allow(unsafe_code)] // the FFI call into the C++ shim
pub fn cpu_autocast_enabled() -> bool {
    // SAFETY: reads libtorch's thread-local autocast state.
    unsafe { gtpcl_autocast_cpu_enabled() }
}

#[cfg(test)]
#[allow(clippy::print_stderr)] // the tolerance test reports the differences it measured
mod tests {
    use super::*;
    use tch::{Kind, Tensor};

    #[test]
    fn bf16_autocast_casts_matmuls_and_is_scoped() {
        let a = Tensor::randn([8, 8], (Kind::Float, Device::Cpu));
        assert!(!cpu_autocast_enabled());
        let (k, inside) =
            with_precision(Precision::Bf16, Device::Cpu, || (a.matmul(&a).kind(), cpu_autocast_enabled()));
        assert_eq!(k, Kind::BFloat16);
        assert!(inside && !cpu_autocast_enabled(), "autocast ends with the closure");
        assert_eq!(with_precision(Precision::Fp32, Device::Cpu, || a.matmul(&a).kind()), Kind::Float);
        let exact = a.matmul(&a);
        let mixed = with_precision(Precision::Bf16, Device::Cpu, || a.matmul(&a)).to_kind(Kind::Float);
        let err = (exact - mixed).abs().max().double_value(&[]);
        assert!(err > 0.0 && err < 0.2, "bf16 rounding, not garbage: {err}");
    }

    /// bf16 maps of every network against fp32 on the same weights and input: the
    /// largest difference relative to the fp32 map's range (the stated tolerance of
    /// `--precision bf16`: 3%).
    #[test]
    fn bf16_maps_stay_within_the_stated_tolerance_of_fp32() {
        use crate::{Network, NetworkConfig};
        for (cfg, size) in [
            (NetworkConfig::Gt(Default::default()), 96),
            (NetworkConfig::GrConvNet { in_channels: 4, channels: 32 }, 96),
            (NetworkConfig::GgCnn { in_channels: 4, layout: Default::default() }, 224),
        ] {
            tch::manual_seed(0);
            let vs = tch::nn::VarStore::new(Device::Cpu);
            let net = Network::new(&vs.root(), &cfg).unwrap();
            let x = Tensor::randn([2, 4, size, size], (Kind::Float, Device::Cpu));
            let (a, b) = tch::no_grad(|| {
                (
                    net.forward_t(&x, false),
                    with_precision(Precision::Bf16, Device::Cpu, || net.forward_t(&x, false)).float(),
                )
            });
            for (m, (p, q)) in
                ["quality", "cos", "sin", "width"].iter().zip(a.maps().into_iter().zip(b.maps()))
            {
                assert_eq!(q.kind(), Kind::Float);
                let range = (p.max() - p.min()).double_value(&[]).max(1e-6);
                let rel = (p - q).abs().max().double_value(&[]) / range;
                eprintln!("{cfg:?} {m}: max |bf16 − fp32| / range {rel:.4}");
                assert!(rel < 0.03, "{m}: {rel}");
            }
        }
    }
}
