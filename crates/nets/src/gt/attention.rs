//! Token mixers of the Multi-scale Attention Block (SPEC §4).
//!
//! - **GSA** (grouped-query shunted attention, the paper's): two granularity groups,
//!   each with h/2 heads, its own query projector (C → C/2) and its own K-V source on a
//!   grid reduced by r_g: `GELU(LN(conv r×r stride r (x)))`, a linear C → C giving K and V
//!   (C/2 each), and a depthwise 3×3 conv added to V on the reduced grid.
//! - **SSA** (single-query): the same with one query projector shared by both groups.
//! - **ViT**: plain multi-head self-attention over all tokens, no reduction.
//!
//! Parameter names are those of `shared/bench/torch_reference.py` (`q.0`, `sr.1`, …).

use super::patch::conv_tokens;
use tch::nn::{self, Module};
use tch::Tensor;

/// Which attention a block uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Attention {
    /// Grouped-query shunted attention (GT-PCL).
    Gsa,
    /// Single-query shunted attention (ablation).
    Ssa,
    /// Standard multi-head self-attention (component ablation).
    Vit,
}

/// Shunted attention with two granularities, or plain MHSA.
#[derive(Debug)]
pub struct TokenAttention {
    kind: Attention,
    heads: i64,
    dim: i64,
    q: Vec<nn::Linear>,
    sr: Vec<nn::Conv2D>,
    norm: Vec<nn::LayerNorm>,
    kv: Vec<nn::Linear>,
    local: Vec<nn::Conv2D>,
    qkv: Option<nn::Linear>,
    proj: nn::Linear,
    ratios: [i64; 2],
}

fn ln(p: nn::Path, dim: i64) -> nn::LayerNorm {
    nn::layer_norm(p, vec![dim], nn::LayerNormConfig { eps: 1e-6, ..Default::default() })
}

impl TokenAttention {
    /// Builds the mixer for `dim` channels, `heads` heads and the two reduction ratios.
    pub fn new(p: nn::Path, kind: Attention, dim: i64, heads: i64, ratios: [i64; 2]) -> Self {
        let half = dim / 2;
        let mut t = TokenAttention {
            kind,
            heads,
            dim,
            q: Vec::new(),
            sr: Vec::new(),
            norm: Vec::new(),
            kv: Vec::new(),
            local: Vec::new(),
            qkv: None,
            proj: nn::linear(&p / "proj", dim, dim, Default::default()),
            ratios,
        };
        match kind {
            Attention::Vit => t.qkv = Some(nn::linear(&p / "qkv", dim, 3 * dim, Default::default())),
            Attention::Gsa | Attention::Ssa => {
                let nq = if kind == Attention::Gsa { 2 } else { 1 };
                for g in 0..nq {
                    t.q.push(nn::linear(&p / "q" / g, dim, half, Default::default()));
                }
                for (g, &r) in ratios.iter().enumerate() {
                    let cfg = nn::ConvConfig { stride: r, ..Default::default() };
                    t.sr.push(nn::conv2d(&p / "sr" / g, dim, dim, r, cfg));
                    t.norm.push(ln(&p / "norm" / g, dim));
                    t.kv.push(nn::linear(&p / "kv" / g, dim, dim, Default::default()));
                    let dw = nn::ConvConfig { padding: 1, groups: half, ..Default::default() };
                    t.local.push(nn::conv2d(&p / "local" / g, half, half, 3, dw));
                }
            }
        }
        t
    }

    /// Mixes tokens.
    ///
    /// # Shapes
    /// `x`: `(B, N = H·W, C)` → `(B, N, C)`.
    pub fn forward(&self, x: &Tensor, h: i64, w: i64) -> Tensor {
        let (b, n, c) = x.size3().expect("tokens are (B, N, C)");
        let hd = self.dim / self.heads;
        if let Some(qkv) = &self.qkv {
            let t = qkv.forward(x).reshape([b, n, 3, self.heads, hd]).permute([2, 0, 3, 1, 4]);
            // (3, B, heads, N, hd)
            let (q, k, v) = (t.get(0), t.get(1), t.get(2));
            let o = attend(&q, &k, &v, hd); // (B, heads, N, hd)
            return self.proj.forward(&o.transpose(1, 2).reshape([b, n, c]));
        }
        let gh = self.heads / 2;
        let half = c / 2;
        // GSA's two query projectors as one product: (B, N, C), group g in columns g·C/2…
        let q_all = if self.kind == Attention::Gsa {
            let wq = Tensor::cat(&[&self.q[0].ws, &self.q[1].ws], 0);
            let bq = match (&self.q[0].bs, &self.q[1].bs) {
                (Some(a), Some(b)) => Some(Tensor::cat(&[a, b], 0)),
                _ => None,
            };
            x.linear(&wq, bq.as_ref())
        } else {
            self.q[0].forward(x) // (B, N, C/2), shared by both groups
        };
        let mut outs = Vec::with_capacity(2);
        for g in 0..2 {
            let q = if self.kind == Attention::Gsa {
                q_all.narrow(-1, g as i64 * half, half)
            } else {
                q_all.shallow_clone()
            };
            let q = q.reshape([b, n, gh, hd]).transpose(1, 2); // (B, gh, N, hd)
            let r = self.ratios[g];
            let (red, rh, rw) = if h % r == 0 && w % r == 0 {
                (conv_tokens(x, h, w, &self.sr[g], r), h / r, w / r) // (B, M, C)
            } else {
                let img = x.view([b, h, w, c]).permute([0, 3, 1, 2]); // (B, C, H, W) channels-last view
                let red = self.sr[g].forward(&img); // (B, C, h', w')
                let (rh, rw) = (red.size()[2], red.size()[3]);
                (red.permute([0, 2, 3, 1]).reshape([b, rh * rw, c]), rh, rw) // (B, M, C)
            };
            let red = self.norm[g].forward(&red).gelu("none"); // (B, M, C)
            let kv = self.kv[g].forward(&red); // (B, M, C): K in the first half, V in the second
            let m = rh * rw;
            let k = kv.narrow(-1, 0, half); // (B, M, C/2)
            let v = kv.narrow(-1, half, half); // (B, M, C/2)
            let vimg = v.view([b, rh, rw, half]).permute([0, 3, 1, 2]); // (B, C/2, h', w') view
            let v = &v + self.local[g].forward(&vimg).permute([0, 2, 3, 1]).reshape([b, m, half]);
            let k = k.reshape([b, m, gh, hd]).transpose(1, 2); // (B, gh, M, hd)
            let v = v.reshape([b, m, gh, hd]).transpose(1, 2); // (B, gh, M, hd)
            let o = attend(&q, &k, &v, hd); // (B, gh, N, hd)
            outs.push(o.transpose(1, 2).reshape([b, n, half]));
        }
        self.proj.forward(&Tensor::cat(&outs, -1))
    }
}

/// Score matrices of at most this many entries per head (N queries × M keys) are
/// attended by the explicit product on the CPU; larger ones by the fused kernel.
/// Measured on 2 cores, bf16, batch 16, forward + backward: N × M = 3136 × 49: fused
/// 41 ms, explicit 26; 784 × 196: 48 / 39; 784 × 49: 32 / 12; but 3136 × 196: 86 / 103.
pub const EXPLICIT_ATTENTION_MAX_SCORES: i64 = 200_000;

/// `softmax(q kᵀ / √d) v` over the last two dimensions. By libtorch's fused kernel (no
/// N × M score matrix is kept for backward), except for small score matrices on the CPU
/// ([`EXPLICIT_ATTENTION_MAX_SCORES`]), where the explicit product is faster: the fused
/// CPU kernel's blocks are sized for longer key sequences and wider heads than GT's.
fn attend(q: &Tensor, k: &Tensor, v: &Tensor, hd: i64) -> Tensor {
    let scale = 1.0 / (hd as f64).sqrt();
    let (n, m) = (q.size()[2], k.size()[2]);
    if q.device() == tch::Device::Cpu && n * m <= EXPLICIT_ATTENTION_MAX_SCORES {
        return (q * scale).matmul(&k.transpose(-2, -1)).softmax(-1, None).matmul(v);
    }
    Tensor::scaled_dot_product_attention::<Tensor>(q, k, v, None, 0.0, false, scale, false)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn the_explicit_and_the_fused_attention_agree() {
        tch::manual_seed(3);
        let opts = (Kind::Float, Device::Cpu);
        let (q, k, v) = (
            Tensor::randn([2, 2, 50, 16], opts),
            Tensor::randn([2, 2, 7, 16], opts),
            Tensor::randn([2, 2, 7, 16], opts),
        );
        let explicit = attend(&q, &k, &v, 16); // 50 × 7 scores: the explicit path
        let fused = Tensor::scaled_dot_product_attention::<Tensor>(&q, &k, &v, None, 0.0, false, 0.25, false);
        let d = (&explicit - &fused).abs().max().double_value(&[]);
        assert!(d < 1e-5, "{d}");
    }
}
