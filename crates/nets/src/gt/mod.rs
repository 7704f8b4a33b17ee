//! GT: the grasp transformer of GT-PCL (SPEC §4) — a Multi-scale-Attention-Block
//! encoder and a transposed-convolution decoder with four 1×1 heads.
//!
//! Paper: "GT-PCL" (grasp transformer pre-trained by pixel-wise contrastive learning,
//! for sparse grasp annotations). Reference code: `shared/bench/torch_reference.py`,
//! whose state-dict names these modules keep, so weights move without a remap table.
//!
//! Input `(B, C_in, 224, 224)` (RGB, D or D+RGB, normalised as SPEC §3); output the four
//! maps quality, cos 2θ, sin 2θ, width/150, each `(B, 1, 224, 224)`. The encoder alone
//! gives the `(B, 128, 28, 28)` feature map that PCL trains.

pub mod attention;
pub mod block;
pub mod ffl;
pub mod patch;

pub use attention::Attention;
pub use ffl::FeedForward;

use crate::{GraspOutput, NetError};
use block::Mab;
use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::Tensor;

/// Most channels of a stage (the paper uses 64 and 128): bounds what a config file or
/// checkpoint can ask libtorch to allocate.
pub const MAX_DIM: i64 = 4096;
/// Most blocks per stage (the paper uses 2).
pub const MAX_DEPTH: usize = 64;
/// Largest K-V reduction ratio (the paper's largest is 8).
pub const MAX_RATIO: i64 = 64;
/// Largest feed-forward expansion (the paper uses 4).
pub const MAX_MLP_RATIO: i64 = 16;

/// Every knob of GT; the defaults are the paper's (fields left out of a config file
/// take them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GtConfig {
    /// Input channels (3 RGB, 1 depth, 4 RGB-D).
    pub in_channels: i64,
    /// Channels of stage 1 and stage 2 (64, 128).
    pub dims: [i64; 2],
    /// Blocks per stage (2, 2).
    pub depths: [usize; 2],
    /// Heads per stage (4, 8); even, half per granularity group.
    pub heads: [i64; 2],
    /// K-V reduction ratios of the two groups, per stage ((4, 8), (2, 4)).
    pub ratios: [[i64; 2]; 2],
    /// Hidden width of the feed-forward layer as a multiple of C (4).
    pub mlp_ratio: i64,
    /// Attention of every block.
    pub attention: Attention,
    /// Feed-forward layer of every block.
    pub ffl: FeedForward,
    /// Dropout before the heads (0 or 0.1).
    pub dropout: f64,
    /// How the decoder upsamples (the paper's transposed convolutions unless said; not
    /// written then, so the paper's configs read and hash as before).
    #[serde(skip_serializing_if = "Upsampling::is_transposed")]
    pub upsampling: Upsampling,
}

/// How GT's decoder brings the encoder's 1/8 map back to the input size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Upsampling {
    /// The paper's: transposed convolutions with kernel = stride (4, then 2). Each pixel of
    /// an output block has its own kernel tap, so the maps can print the 8-pixel patch grid.
    #[default]
    Transposed,
    /// Bilinear resizes (×4, then ×2), each followed by a 3×3 convolution (resize-convolution):
    /// every output pixel is made the same way, so no grid; about 4× the decoder's FLOPs.
    Resize,
}

impl Upsampling {
    /// Whether this is the paper's.
    pub fn is_transposed(&self) -> bool {
        *self == Upsampling::Transposed
    }
}

impl Default for GtConfig {
    fn default() -> Self {
        GtConfig {
            in_channels: 4,
            dims: [64, 128],
            depths: [2, 2],
            heads: [4, 8],
            ratios: [[4, 8], [2, 4]],
            mlp_ratio: 4,
            attention: Attention::Gsa,
            ffl: FeedForward::CrossToken,
            dropout: 0.0,
            upsampling: Upsampling::Transposed,
        }
    }
}

impl GtConfig {
    /// GT as the paper sizes it (C 64/128, 2+2 blocks, GSA, cross-token FFL).
    pub fn paper(in_channels: i64) -> GtConfig {
        GtConfig { in_channels, ..Default::default() }
    }

    /// A smaller GT for CPU demos: C 32/64, 1+1 blocks, heads 2/4.
    pub fn small(in_channels: i64) -> GtConfig {
        GtConfig { in_channels, dims: [32, 64], depths: [1, 1], heads: [2, 4], ..Default::default() }
    }

    /// The paper's GT with a resize-convolution decoder ([`Upsampling::Resize`]).
    pub fn resize(in_channels: i64) -> GtConfig {
        GtConfig { in_channels, upsampling: Upsampling::Resize, ..Default::default() }
    }

    /// GT with single-query shunted attention (the SSA row of Table 2).
    pub fn ssa(in_channels: i64) -> GtConfig {
        GtConfig { in_channels, attention: Attention::Ssa, ..Default::default() }
    }

    /// Rejects impossible settings with a message naming the field.
    pub fn validate(&self) -> Result<(), NetError> {
        let bad = |field: &str, msg: String| Err(NetError::config(field, msg));
        crate::check_in_channels(self.in_channels)?;
        for s in 0..2 {
            let (d, h) = (self.dims[s], self.heads[s]);
            if d <= 0 || h <= 0 || d % h != 0 {
                return bad(&format!("dims[{s}]"), format!("{d} channels do not divide into {h} heads"));
            }
            if self.attention != Attention::Vit && (h % 2 != 0 || d % 2 != 0) {
                return bad(
                    &format!("heads[{s}]"),
                    format!("{h} heads cannot split into two granularity groups"),
                );
            }
            if d > MAX_DIM {
                return bad(&format!("dims[{s}]"), format!("{d} is more than {MAX_DIM} channels"));
            }
            if self.ratios[s].iter().any(|&r| !(1..=MAX_RATIO).contains(&r)) {
                return bad(
                    &format!("ratios[{s}]"),
                    format!("{:?} must be in 1..={MAX_RATIO}", self.ratios[s]),
                );
            }
            if self.depths[s] > MAX_DEPTH {
                return bad(
                    &format!("depths[{s}]"),
                    format!("{} is more than {MAX_DEPTH} blocks", self.depths[s]),
                );
            }
        }
        if !(1..=MAX_MLP_RATIO).contains(&self.mlp_ratio) {
            return bad("mlp_ratio", format!("{} is not in 1..={MAX_MLP_RATIO}", self.mlp_ratio));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout", format!("{} is not in [0, 1)", self.dropout));
        }
        Ok(())
    }
}

/// The encoder: stem, stage 1, patch merge, stage 2.
#[derive(Debug)]
pub struct GtEncoder {
    stem_conv: nn::Conv2D,
    stem_bn: nn::BatchNorm,
    stem_patch: nn::Conv2D,
    stem_norm: nn::LayerNorm,
    stage1: Vec<Mab>,
    norm1: nn::LayerNorm,
    embed2: nn::Conv2D,
    embed2_norm: nn::LayerNorm,
    stage2: Vec<Mab>,
    norm2: nn::LayerNorm,
}

fn ln(p: nn::Path, dim: i64) -> nn::LayerNorm {
    nn::layer_norm(p, vec![dim], nn::LayerNormConfig { eps: 1e-6, ..Default::default() })
}

impl GtEncoder {
    /// Builds the encoder under `p` (names `stem.0`, `stage1.0.attn.q.0`, …).
    pub fn new(p: &nn::Path, c: &GtConfig) -> Self {
        let [d1, d2] = c.dims;
        let stem = p / "stem";
        let block = |q: nn::Path, s: usize| {
            Mab::new(q, c.attention, c.ffl, c.dims[s], c.heads[s], c.ratios[s], c.mlp_ratio)
        };
        GtEncoder {
            stem_conv: nn::conv2d(
                &stem / 0,
                c.in_channels,
                d1,
                7,
                nn::ConvConfig { stride: 2, padding: 3, bias: false, ..Default::default() },
            ),
            stem_bn: nn::batch_norm2d(&stem / 1, d1, Default::default()),
            stem_patch: nn::conv2d(&stem / 3, d1, d1, 2, nn::ConvConfig { stride: 2, ..Default::default() }),
            stem_norm: ln(p / "stem_norm", d1),
            stage1: (0..c.depths[0]).map(|i| block(p / "stage1" / i, 0)).collect(),
            norm1: ln(p / "norm1", d1),
            embed2: nn::conv2d(
                p / "embed2",
                d1,
                d2,
                3,
                nn::ConvConfig { stride: 2, padding: 1, ..Default::default() },
            ),
            embed2_norm: ln(p / "embed2_norm", d2),
            stage2: (0..c.depths[1]).map(|i| block(p / "stage2" / i, 1)).collect(),
            norm2: ln(p / "norm2", d2),
        }
    }

    /// The feature map PCL trains.
    ///
    /// # Shapes
    /// `x`: `(B, C_in, H, W)` → `(B, 128, H/8, W/8)`.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let t = self.stem_conv.forward(&crate::channels_last(x)).apply_t(&self.stem_bn, train).relu(); // (B, 64, H/2, W/2)
        let (t, h, w) = patch::conv_nchw_to_tokens(&t, &self.stem_patch, 2); // (B, HW/16, 64)
        let mut t = self.stem_norm.forward(&t);
        for blk in &self.stage1 {
            t = blk.forward(&t, h, w);
        }
        let t = self.norm1.forward(&t); // (B, HW/16, 64)
        let (b, _, c) = t.size3().expect("(B, N, C)");
        let img = t.view([b, h, w, c]).permute([0, 3, 1, 2]); // (B, 64, H/4, W/4) channels-last view
        let t = self.embed2.forward(&img); // (B, 128, H/8, W/8)
        let (b, c, h, w) = t.size4().expect("(B, C, H, W)");
        let mut t = self.embed2_norm.forward(&t.permute([0, 2, 3, 1]).reshape([b, h * w, c])); // (B, HW/64, 128)
        for blk in &self.stage2 {
            t = blk.forward(&t, h, w);
        }
        self.norm2.forward(&t).view([b, h, w, c]).permute([0, 3, 1, 2]) // (B, 128, H/8, W/8) channels-last view
    }
}

/// The decoder and heads: transposed convs k4 s4 and k2 s2 (or resize-convolutions) with BN
/// and ReLU, then four 1×1 convs.
#[derive(Debug)]
pub struct GtDecoder {
    up: Up,
    up3_bn: nn::BatchNorm,
    up4_bn: nn::BatchNorm,
    heads: Vec<nn::Conv2D>,
    dropout: f64,
}

/// The two upsampling layers, as [`Upsampling`] says.
#[derive(Debug)]
enum Up {
    Transposed(nn::ConvTranspose2D, nn::ConvTranspose2D),
    Resize(nn::Conv2D, nn::Conv2D),
}

impl GtDecoder {
    /// Builds the decoder under `p` (names `up3.0`, `up4.1`, `heads.2`, …).
    pub fn new(p: &nn::Path, c: &GtConfig) -> Self {
        let d2 = c.dims[1];
        let d1 = c.dims[0];
        let tcfg = |k| nn::ConvTransposeConfig { stride: k, ..Default::default() };
        let ccfg = nn::ConvConfig { padding: 1, ..Default::default() };
        // The same names either way (`up3.0`, `up3.1`, …): the encoder / decoder split and
        // the frozen strategy go by them. Made in the paper decoder's order (up3's
        // convolution, its batch norm, then up4's): initialisation draws from one generator
        // in creation order, so the same seed gives the same weights as before the variant.
        let bn = |name: &str, channels| nn::batch_norm2d(p / name / 1, channels, Default::default());
        let (up, up3_bn, up4_bn) = match c.upsampling {
            Upsampling::Transposed => {
                let up3 = nn::conv_transpose2d(p / "up3" / 0, d2, d2, 4, tcfg(4));
                let up3_bn = bn("up3", d2);
                let up4 = nn::conv_transpose2d(p / "up4" / 0, d2, d1, 2, tcfg(2));
                (Up::Transposed(up3, up4), up3_bn, bn("up4", d1))
            }
            Upsampling::Resize => {
                let up3 = nn::conv2d(p / "up3" / 0, d2, d1, 3, ccfg);
                let up3_bn = bn("up3", d1);
                let up4 = nn::conv2d(p / "up4" / 0, d1, d1, 3, ccfg);
                (Up::Resize(up3, up4), up3_bn, bn("up4", d1))
            }
        };
        GtDecoder {
            up,
            up3_bn,
            up4_bn,
            heads: (0..4).map(|i| nn::conv2d(p / "heads" / i, d1, 1, 1, Default::default())).collect(),
            dropout: c.dropout,
        }
    }

    /// # Shapes
    /// `f`: `(B, 128, h, w)` → four maps `(B, 1, 8h, 8w)`.
    pub fn forward_t(&self, f: &Tensor, train: bool) -> GraspOutput {
        let (up3, up4) = match &self.up {
            Up::Transposed(a, b) => (a, b),
            Up::Resize(a, b) => return self.forward_resize(f, a, b, train),
        };
        // Both transposed convolutions have kernel = stride: one product each, on pixels
        // as rows that are never rearranged (batch norm, ReLU and the 1×1 heads act per
        // pixel, so their order does not matter); only the four maps are put in place.
        let (b, c, h, w) = f.size4().expect("(B, C, h, w)");
        let x = f.permute([0, 2, 3, 1]).reshape([b * h * w, c]); // rows (B, h, w)
        let y = bn_rows(&self.up3_bn, &patch::conv_transpose_rows(&x, up3, 4), train).relu(); // rows (B, h, w, a, b), 128
        let y = bn_rows(&self.up4_bn, &patch::conv_transpose_rows(&y, up4, 2), train).relu(); // rows (…, a', b'), 64
        let y = if self.dropout > 0.0 { y.dropout(self.dropout, train) } else { y };
        // The four 1×1 heads as one (64 → 4) product.
        let (wh, bh) = crate::stacked_heads(&self.heads);
        let wh = wh.flatten(1, -1); // (4, 64): 1×1 kernels
                                    // Row (n, y, x, a, b, a', b') is pixel (8y + 2a + a', 8x + 2b + b').
        let maps =
            y.linear(&wh, bh.as_ref()).view(&[b, h, w, 4, 4, 2, 2, 4][..]).permute([0, 7, 1, 3, 5, 2, 4, 6]);
        let maps = maps.reshape([b, 4, 8 * h, 8 * w]); // (B, 4, H, W)
        let map = |i: i64| maps.narrow(1, i, 1); // (B, 1, H, W)
        GraspOutput { quality: map(0), cos: map(1), sin: map(2), width: map(3) }
    }

    /// The resize-convolution decoder: `(B, 128, h, w)` → ×4 bilinear → 3×3 conv → BN, ReLU
    /// `(B, 64, 4h, 4w)` → ×2 bilinear → 3×3 conv → BN, ReLU `(B, 64, 8h, 8w)` → the heads.
    fn forward_resize(&self, f: &Tensor, c3: &nn::Conv2D, c4: &nn::Conv2D, train: bool) -> GraspOutput {
        use tch::nn::ModuleT;
        let (h, w) = (f.size()[2], f.size()[3]);
        let y = f.upsample_bilinear2d([4 * h, 4 * w], false, None, None).apply(c3);
        let y = self.up3_bn.forward_t(&y, train).relu();
        let y = y.upsample_bilinear2d([8 * h, 8 * w], false, None, None).apply(c4);
        let y = self.up4_bn.forward_t(&y, train).relu();
        let y = if self.dropout > 0.0 { y.dropout(self.dropout, train) } else { y };
        GraspOutput::from_heads(&self.heads, &y)
    }
}

/// A decoder batch norm (built with the default config, as [`GtDecoder::new`] builds
/// them) on pixels as rows `(P, C)`: per channel over every pixel of the batch, exactly
/// what it computes on `(B, C, H, W)`.
fn bn_rows(bn: &nn::BatchNorm, x: &Tensor, train: bool) -> Tensor {
    let c = nn::BatchNormConfig::default();
    Tensor::batch_norm(
        x,
        bn.ws.as_ref(),
        bn.bs.as_ref(),
        Some(&bn.running_mean),
        Some(&bn.running_var),
        train,
        c.momentum,
        c.eps,
        c.cudnn_enabled,
    )
}

/// Name prefixes of the decoder's variables; every other variable of GT is the
/// encoder's (the part PCL pre-trains and the GT-PCL strategy freezes).
pub const DECODER_PREFIXES: [&str; 3] = ["up3.", "up4.", "heads."];

/// Whether variable `name` of GT belongs to the encoder.
pub fn is_encoder_var(name: &str) -> bool {
    !DECODER_PREFIXES.iter().any(|p| name.starts_with(p))
}

/// The whole GT network.
#[derive(Debug)]
pub struct Gt {
    /// The encoder (frozen by the GT-PCL strategy).
    pub encoder: GtEncoder,
    /// The decoder and heads.
    pub decoder: GtDecoder,
}

impl Gt {
    /// Builds GT with its variables under `p` after checking the configuration.
    pub fn new(p: &nn::Path, c: &GtConfig) -> Result<Self, NetError> {
        c.validate()?;
        Ok(Gt { encoder: GtEncoder::new(p, c), decoder: GtDecoder::new(p, c) })
    }

    /// # Shapes
    /// `x`: `(B, C_in, H, W)`, H and W multiples of 32 → four maps `(B, 1, H, W)`.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> GraspOutput {
        self.decoder.forward_t(&self.encoder.forward_t(x, train), train)
    }

    /// The GT-PCL forward: the encoder in evaluation mode without gradients (batch-norm
    /// statistics fixed, nothing recorded for backward), the decoder as `train` says.
    ///
    /// # Shapes
    /// As [`Gt::forward_t`].
    pub fn forward_frozen_encoder(&self, x: &Tensor, train: bool) -> GraspOutput {
        let f = tch::no_grad(|| self.encoder.forward_t(x, false));
        self.decoder.forward_t(&f, train)
    }
}
