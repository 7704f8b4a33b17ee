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

/// How this CPU runs bf16 matrix products: what `--precision bf16` costs here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CpuBf16 {
    /// AMX tiles (`amx_bf16`: Intel Sapphire Rapids and later).
    Amx,
    /// AVX-512 bf16 dot products (`avx512_bf16`: AMD Zen 4 and later, Intel Cooper Lake).
    Avx512,
    /// Arm's BF16 extension (`bf16` among the `Features`).
    Arm,
    /// No bf16 units: libtorch emulates the bf16 products, and that costs more than
    /// fp32 itself (measured on an AVX2 AMD EPYC, Zen 3, 2 threads: GT's training step
    /// 18× and its forward 10.7× the fp32 time; `gtpcl bench --only nets --precision bf16`).
    Emulated,
}

impl CpuBf16 {
    /// From the text of `/proc/cpuinfo`: the first `flags` (x86) or `Features` (Arm)
    /// line; `None` when there is neither.
    pub fn from_cpuinfo(cpuinfo: &str) -> Option<CpuBf16> {
        let line = cpuinfo.lines().find(|l| l.starts_with("flags") || l.starts_with("Features"))?;
        let words: Vec<&str> = line.split(':').nth(1)?.split_whitespace().collect();
        let has = |w: &str| words.contains(&w);
        Some(if has("amx_bf16") {
            CpuBf16::Amx
        } else if has("avx512_bf16") {
            CpuBf16::Avx512
        } else if line.starts_with("Features") && has("bf16") {
            CpuBf16::Arm
        } else {
            CpuBf16::Emulated
        })
    }

    /// This machine's, from `/proc/cpuinfo`; `None` where it cannot be read (not Linux).
    pub fn detect() -> Option<CpuBf16> {
        CpuBf16::from_cpuinfo(&std::fs::read_to_string("/proc/cpuinfo").ok()?)
    }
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

    #[test]
    fn bf16_units_are_read_off_the_cpuinfo_flags() {
        let x86 =
            |flags: &str| format!("processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 {flags}\n");
        // This workplace's Zen 3 guest (AVX2 only) and Zen 4 guest (AVX-512 with bf16).
        assert_eq!(CpuBf16::from_cpuinfo(&x86("avx avx2 fma f16c sha_ni vaes")), Some(CpuBf16::Emulated));
        assert_eq!(
            CpuBf16::from_cpuinfo(&x86("avx2 avx512f avx512bw avx512_bf16 avx512_vnni")),
            Some(CpuBf16::Avx512)
        );
        // AVX-512 without the bf16 instructions (Skylake-SP) emulates too.
        assert_eq!(CpuBf16::from_cpuinfo(&x86("avx2 avx512f avx512bw avx512_vnni")), Some(CpuBf16::Emulated));
        assert_eq!(CpuBf16::from_cpuinfo(&x86("avx512_bf16 amx_bf16 amx_tile amx_int8")), Some(CpuBf16::Amx));
        // A word, not a substring: `avx512_bf16x` is not `avx512_bf16`.
        assert_eq!(CpuBf16::from_cpuinfo(&x86("avx512_bf16x")), Some(CpuBf16::Emulated));
        // Arm: `bf16` among the Features; an x86 flags line's `bf16` would not count.
        assert_eq!(CpuBf16::from_cpuinfo("Features\t: fp asimd sve bf16 i8mm\n"), Some(CpuBf16::Arm));
        assert_eq!(CpuBf16::from_cpuinfo("Features\t: fp asimd\n"), Some(CpuBf16::Emulated));
        assert_eq!(CpuBf16::from_cpuinfo(&x86("avx2 bf16")), Some(CpuBf16::Emulated));
        assert_eq!(CpuBf16::from_cpuinfo("processor\t: 0\n"), None);
    }
}
