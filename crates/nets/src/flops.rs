//! Floating-point operations of one forward pass, counted from the layer shapes (a
//! multiply-add is 2 FLOPs): convolutions (transposed ones by their input pixels),
//! linear layers and the attention products Q Kᵀ and A V. Normalisation, activations,
//! softmax, residual additions and biases are left out, as PyTorch's
//! `torch.utils.flop_counter.FlopCounterMode` leaves them out; the test checks the count
//! against it on the reference networks (less the attention products, which its CPU
//! path of `scaled_dot_product_attention` does not count: about 9% of GT's FLOPs at
//! 224). `gtpcl bench` divides the count by the measured time.

use crate::baselines::GgCnnLayout;
use crate::gt::{Attention, FeedForward, GtConfig};
use crate::NetworkConfig;

/// FLOPs of a convolution `k×k`, `cin → cout`, `groups`, giving an `oh × ow` map.
fn conv(oh: i64, ow: i64, k: i64, cin: i64, cout: i64, groups: i64) -> u64 {
    (2 * oh * ow * k * k * (cin / groups) * cout) as u64
}

/// FLOPs of a transposed convolution over an `ih × iw` input.
fn conv_t(ih: i64, iw: i64, k: i64, cin: i64, cout: i64) -> u64 {
    (2 * ih * iw * k * k * cin * cout) as u64
}

/// Output side of a convolution.
fn out(i: i64, k: i64, s: i64, p: i64) -> i64 {
    (i + 2 * p - k) / s + 1
}

/// Output side of a transposed convolution.
fn out_t(i: i64, k: i64, s: i64, p: i64, op: i64) -> i64 {
    (i - 1) * s - 2 * p + k + op
}

/// FLOPs of the attention products (Q Kᵀ and A V) of one GT block.
fn products(g: &GtConfig, stage: usize, h: i64, w: i64) -> u64 {
    let c = g.dims[stage];
    let n = h * w;
    match g.attention {
        Attention::Vit => 2 * (2 * n * n * c) as u64,
        Attention::Gsa | Attention::Ssa => g.ratios[stage]
            .iter()
            .map(|&r| {
                let m = out(h, r, r, 0) * out(w, r, r, 0);
                2 * (2 * n * m * (c / 2)) as u64
            })
            .sum(),
    }
}

/// FLOPs of one GT block on an `h × w` token grid of width `c`.
fn block(g: &GtConfig, stage: usize, h: i64, w: i64) -> u64 {
    let c = g.dims[stage];
    let n = h * w;
    let lin = |rows: i64, i: i64, o: i64| (2 * rows * i * o) as u64;
    let mut f = 0;
    match g.attention {
        Attention::Vit => f += lin(n, c, 3 * c),
        Attention::Gsa | Attention::Ssa => {
            let groups_q = if g.attention == Attention::Gsa { 2 } else { 1 };
            f += groups_q * lin(n, c, c / 2);
            for &r in &g.ratios[stage] {
                let (rh, rw) = (out(h, r, r, 0), out(w, r, r, 0));
                let m = rh * rw;
                f += conv(rh, rw, r, c, c, 1); // spatial reduction
                f += lin(m, c, c); // K and V
                f += conv(rh, rw, 3, c / 2, c / 2, c / 2); // local depthwise on V
            }
        }
    }
    f += products(g, stage, h, w); // Q Kᵀ and A V
    f += lin(n, c, c); // output projection
    let hid = c * g.mlp_ratio;
    f += lin(n, c, hid) + lin(n, hid, c);
    if g.ffl == FeedForward::CrossToken {
        f += conv(h, w, 3, hid, hid, hid);
    }
    f
}

/// FLOPs of GT for an `s × s` input.
fn gt(g: &GtConfig, s: i64) -> u64 {
    let [d1, d2] = g.dims;
    let s2 = out(s, 7, 2, 3);
    let s4 = out(s2, 2, 2, 0);
    let s8 = out(s4, 3, 2, 1);
    let mut f = conv(s2, s2, 7, g.in_channels, d1, 1) + conv(s4, s4, 2, d1, d1, 1);
    f += (0..g.depths[0]).map(|_| block(g, 0, s4, s4)).sum::<u64>();
    f += conv(s8, s8, 3, d1, d2, 1);
    f += (0..g.depths[1]).map(|_| block(g, 1, s8, s8)).sum::<u64>();
    f += match g.upsampling {
        crate::gt::Upsampling::Transposed => conv_t(s8, s8, 4, d2, d2) + conv_t(4 * s8, 4 * s8, 2, d2, d1),
        crate::gt::Upsampling::Resize => {
            conv(4 * s8, 4 * s8, 3, d2, d1, 1) + conv(8 * s8, 8 * s8, 3, d1, d1, 1)
        }
    };
    f + 4 * conv(8 * s8, 8 * s8, 1, d1, 1, 1)
}

/// FLOPs of GR-ConvNet (base width `c`) for an `s × s` input.
fn grconvnet(cin: i64, c: i64, s: i64) -> u64 {
    let a = out(s, 9, 1, 4);
    let b = out(a, 4, 2, 1);
    let q = out(b, 4, 2, 1);
    let mut f = conv(a, a, 9, cin, c, 1) + conv(b, b, 4, c, 2 * c, 1) + conv(q, q, 4, 2 * c, 4 * c, 1);
    f += 10 * conv(q, q, 3, 4 * c, 4 * c, 1);
    let u1 = out_t(q, 4, 2, 1, 1);
    let u2 = out_t(u1, 4, 2, 2, 1);
    f += conv_t(q, q, 4, 4 * c, 2 * c) + conv_t(u1, u1, 4, 2 * c, c) + conv_t(u2, u2, 9, c, c);
    let o = out(u2, 2, 1, 0);
    f + 4 * conv(o, o, 2, c, 1, 1)
}

/// FLOPs of GG-CNN for an `s × s` input.
fn ggcnn(cin: i64, layout: GgCnnLayout, s: i64) -> u64 {
    let (op1, pad3) = match layout {
        GgCnnLayout::Spec224 => (0, 2),
        GgCnnLayout::Published => (1, 3),
    };
    let a = out(s, 9, 3, 3);
    let b = out(a, 5, 2, 2);
    let c = out(b, 3, 2, 1);
    let mut f = conv(a, a, 9, cin, 32, 1) + conv(b, b, 5, 32, 16, 1) + conv(c, c, 3, 16, 8, 1);
    let u1 = out_t(c, 3, 2, 1, op1);
    let u2 = out_t(u1, 5, 2, 2, 1);
    let u3 = out_t(u2, 9, 3, pad3, 1);
    f += conv_t(c, c, 3, 8, 8) + conv_t(u1, u1, 5, 8, 16) + conv_t(u2, u2, 9, 16, 32);
    let o = out(u3, 2, 1, 0);
    f + 4 * conv(o, o, 2, 32, 1, 1)
}

/// The part of [`forward_flops`] that is attention products (Q Kᵀ, A V): 0 for the CNNs.
pub fn attention_flops(cfg: &NetworkConfig, size: i64) -> u64 {
    let NetworkConfig::Gt(g) = cfg else { return 0 };
    let s4 = out(out(size, 7, 2, 3), 2, 2, 0);
    let s8 = out(s4, 3, 2, 1);
    g.depths[0] as u64 * products(g, 0, s4, s4) + g.depths[1] as u64 * products(g, 1, s8, s8)
}

/// FLOPs of one forward pass of `cfg` on one `size × size` image.
pub fn forward_flops(cfg: &NetworkConfig, size: i64) -> u64 {
    match cfg {
        NetworkConfig::Gt(g) => gt(g, size),
        NetworkConfig::GrConvNet { in_channels, channels } => grconvnet(*in_channels, *channels, size),
        NetworkConfig::GgCnn { in_channels, layout } => ggcnn(*in_channels, *layout, size),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_counted_layers() {
        // A 3×3 conv 2 → 4 on a 5×5 output: 5·5·9·2·4 multiply-adds.
        assert_eq!(conv(5, 5, 3, 2, 4, 1), 2 * 5 * 5 * 9 * 2 * 4);
        // Depthwise: one input channel per output channel.
        assert_eq!(conv(5, 5, 3, 4, 4, 4), 2 * 5 * 5 * 9 * 4);
        // GG-CNN's 224 → 74 → 37 → 19 → 37 → 74 → 225 → 224 (SPEC §4).
        assert_eq!((out(224, 9, 3, 3), out(74, 5, 2, 2), out(37, 3, 2, 1)), (74, 37, 19));
        assert_eq!((out_t(19, 3, 2, 1, 0), out_t(37, 5, 2, 2, 1), out_t(74, 9, 3, 2, 1)), (37, 74, 225));
        // GR-ConvNet's 56 → 113 → 225.
        assert_eq!((out_t(56, 4, 2, 1, 1), out_t(113, 4, 2, 2, 1)), (113, 225));
        // The GG-CNN authors' 300 → 100 → 50 → 25 → 50 → 100 → 301 → 300.
        assert_eq!((out(300, 9, 3, 3), out(100, 5, 2, 2), out(50, 3, 2, 1)), (100, 50, 25));
        assert_eq!((out_t(25, 3, 2, 1, 1), out_t(50, 5, 2, 2, 1), out_t(100, 9, 3, 3, 1)), (50, 100, 301));
    }
}
