//! Transformer-style initialisation of GT, as the shunted-transformer family starts its
//! encoders (PVT / Shunted Transformer `_init_weights`): linear weights truncated-normal
//! with σ 0.02 (cut at ±2σ) and zero bias; ordinary and depthwise convolutions of the
//! encoder normal with σ = √(2 / fan-out), fan-out = out-channels × k × k / groups, and
//! zero bias; layer norms one and zero (libtorch's default already). The decoder's
//! transposed convolutions and batch norms keep libtorch's default; the four 1×1 heads
//! get σ 0.02 weights and zero bias, so every map starts near the empty target
//! (fan-out init would give a 1-channel head σ √2 and outputs of several units).
//! The default init (`tch`'s, i.e. PyTorch's Kaiming-uniform) is what the parity tests
//! and the paper's recipe use.

use crate::gt::DECODER_PREFIXES;
use tch::{nn, Tensor};

/// Depthwise convolutions of GT (one input channel per group).
fn depthwise(name: &str) -> bool {
    name.contains(".local.") || name.contains(".dw.")
}

/// Fills `t` with a normal(0, σ) truncated to ±2σ (inverse-CDF sampling, as
/// `torch.nn.init.trunc_normal_` does).
fn trunc_normal(t: &mut Tensor, std: f64) {
    // Φ(±2) = 0.5 (1 ± erf(2 / √2)); sample u in [2Φ(−2) − 1, 2Φ(2) − 1], then erfinv.
    let lo = libm_erf(-2.0 / std::f64::consts::SQRT_2);
    let hi = -lo;
    let _ = t.uniform_(lo, hi);
    let _ = t.erfinv_();
    let _ = t.g_mul_scalar_(std * std::f64::consts::SQRT_2);
    let _ = t.clamp_(-2.0 * std, 2.0 * std);
}

/// erf by the Abramowitz–Stegun 7.1.26 approximation (|error| < 1.5e-7: only the
/// truncation bounds depend on it).
fn libm_erf(x: f64) -> f64 {
    let s = x.signum();
    let x = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let y = 1.0
        - (((((1.061_405_429 * t - 1.453_152_027) * t) + 1.421_413_741) * t - 0.284_496_736) * t
            + 0.254_829_592)
            * t
            * (-x * x).exp();
    s * y
}

/// Re-initialises a GT network's variables in `vs` transformer-style (see the module
/// doc). Uses libtorch's generator, so `tch::manual_seed` before it makes it repeatable.
pub fn transformer_init(vs: &nn::VarStore) {
    let all = vs.variables();
    // Norm layers: their `.weight` is 1-D (their `.bias` keeps libtorch's zero).
    let norms: std::collections::HashSet<String> = all
        .iter()
        .filter(|(n, t)| t.dim() == 1 && n.ends_with(".weight"))
        .map(|(n, _)| n.trim_end_matches(".weight").to_string())
        .collect();
    let mut vars: Vec<(String, Tensor)> = all.into_iter().collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    tch::no_grad(|| {
        for (name, mut t) in vars {
            let decoder = DECODER_PREFIXES.iter().any(|p| name.starts_with(p));
            let head = name.starts_with("heads.");
            if !name.ends_with(".weight") {
                if name.ends_with(".bias")
                    && (head || !decoder)
                    && !norms.contains(name.trim_end_matches(".bias"))
                {
                    let _ = t.zero_();
                }
                continue;
            }
            let dims = t.size();
            match dims.len() {
                2 => trunc_normal(&mut t, 0.02),
                4 if head => trunc_normal(&mut t, 0.02),
                4 if !decoder => {
                    let groups = if depthwise(&name) { dims[0] } else { 1 };
                    let fan_out = (dims[0] * dims[2] * dims[3] / groups).max(1) as f64;
                    let _ = t.normal_(0.0, (2.0 / fan_out).sqrt());
                }
                _ => {}
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gt::GtConfig;
    use crate::{Network, NetworkConfig};
    use tch::Device;

    #[test]
    fn linear_layers_get_sigma_002_and_convolutions_fan_out() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let _net = Network::new(&vs.root(), &NetworkConfig::Gt(GtConfig::default())).unwrap();
        let before = vs.variables();
        let up3 = before["up3.0.weight"].copy();
        transformer_init(&vs);
        let v = vs.variables();
        let std = |n: &str| v[n].std(true).double_value(&[]);
        let fc1 = "stage1.0.ffl.fc1.weight";
        assert!((std(fc1) - 0.02 * 0.88).abs() < 0.002, "truncated at 2σ: σ·0.88, got {}", std(fc1));
        assert!(v[fc1].abs().max().double_value(&[]) <= 0.04 + 1e-6);
        assert_eq!(v["stage1.0.ffl.fc1.bias"].abs().max().double_value(&[]), 0.0);
        // The stem: 64 out × 7 × 7 → σ = √(2 / 3136).
        assert!((std("stem.0.weight") - (2.0f64 / 3136.0).sqrt()).abs() < 0.003);
        // A depthwise conv: fan-out 3 × 3.
        let dw = v.keys().find(|k| k.contains(".ffl.dw.") && k.ends_with(".weight")).unwrap().clone();
        assert!((std(&dw) - (2.0f64 / 9.0).sqrt()).abs() < 0.05, "{dw}: {}", std(&dw));
        // Layer norms stay one / zero; the decoder's transposed convs are untouched.
        assert_eq!(v["norm1.weight"].min().double_value(&[]), 1.0);
        assert_eq!(v["norm1.bias"].abs().max().double_value(&[]), 0.0);
        assert!(v["up3.0.weight"].equal(&up3));
        assert_eq!(v["heads.0.bias"].abs().max().double_value(&[]), 0.0);
        assert!(std("heads.0.weight") < 0.03);
    }

    #[test]
    fn erf_is_accurate_enough() {
        for (x, want) in [(0.0, 0.0), (0.5, 0.520_499_877_8), (1.5, 0.966_105_146_5), (-2.0, -0.995_322_265)]
        {
            assert!((libm_erf(x) - want).abs() < 2e-7, "erf({x})");
        }
    }
}
