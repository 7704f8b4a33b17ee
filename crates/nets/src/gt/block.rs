//! The Multi-scale Attention Block: `x ← x + Attention(LN(x)); x ← x + FFL(LN(x))`.

use super::attention::{Attention, TokenAttention};
use super::ffl::{FeedForward, Ffl};
use tch::nn::{self, Module};
use tch::Tensor;

/// One MAB.
#[derive(Debug)]
pub struct Mab {
    n1: nn::LayerNorm,
    n2: nn::LayerNorm,
    attn: TokenAttention,
    ffl: Ffl,
}

impl Mab {
    /// Builds a block of `dim` channels.
    pub fn new(
        p: nn::Path,
        attention: Attention,
        ffl: FeedForward,
        dim: i64,
        heads: i64,
        ratios: [i64; 2],
        mlp_ratio: i64,
    ) -> Self {
        let ln = |q| nn::layer_norm(q, vec![dim], nn::LayerNormConfig { eps: 1e-6, ..Default::default() });
        Mab {
            n1: ln(&p / "n1"),
            n2: ln(&p / "n2"),
            attn: TokenAttention::new(&p / "attn", attention, dim, heads, ratios),
            ffl: Ffl::new(&p / "ffl", ffl, dim, mlp_ratio),
        }
    }

    /// # Shapes
    /// `x`: `(B, H·W, C)` → `(B, H·W, C)`.
    pub fn forward(&self, x: &Tensor, h: i64, w: i64) -> Tensor {
        let x = x + self.attn.forward(&self.n1.forward(x), h, w);
        &x + self.ffl.forward(&self.n2.forward(&x), h, w)
    }
}
