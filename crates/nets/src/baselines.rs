//! The CNN baselines of the paper's comparisons (SPEC §4), with the same four-map output
//! at input resolution.
//!
//! - **GR-ConvNet** (Kumra et al., "Antipodal robotic grasping using generative residual
//!   convolutional neural network", ch = 32): conv 9×9 → two stride-2 convs → 5 residual
//!   blocks at 128 → two transposed convs → transposed conv 9×9 → four 2×2 heads.
//! - **GG-CNN** (Morrison et al., "Closing the loop for robotic grasping"), sized for a
//!   224 input: three strided convs and three transposed convs, ReLU after each, four 2×2
//!   heads.
//!
//! Module names follow the reference's `nn.Sequential` indices (`body.3.c1`, `body.10`).

use crate::{check_in_channels as check_in, GraspOutput, NetError, NetworkConfig};
use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::Tensor;

/// Largest base width of GR-ConvNet (32 in the paper).
pub const MAX_GRCONVNET_CHANNELS: i64 = 512;

/// GR-ConvNet's base width in 1..=[`MAX_GRCONVNET_CHANNELS`].
pub fn check_grconvnet_width(ch: i64) -> Result<(), NetError> {
    if (1..=MAX_GRCONVNET_CHANNELS).contains(&ch) {
        Ok(())
    } else {
        Err(NetError::config("channels", format!("{ch} is not in 1..={MAX_GRCONVNET_CHANNELS}")))
    }
}

impl NetworkConfig {
    /// GR-ConvNet as its paper sizes it (base width 32).
    pub fn grconvnet(in_channels: i64) -> NetworkConfig {
        NetworkConfig::GrConvNet { in_channels, channels: GRCONVNET_WIDTH }
    }

    /// GG-CNN with gtpcl's 224 padding layout.
    pub fn ggcnn(in_channels: i64) -> NetworkConfig {
        NetworkConfig::GgCnn { in_channels, layout: GgCnnLayout::default() }
    }
}

/// GR-ConvNet's base width in the paper.
pub const GRCONVNET_WIDTH: i64 = 32;

fn conv(p: nn::Path, i: i64, o: i64, k: i64, stride: i64, padding: i64) -> nn::Conv2D {
    nn::conv2d(p, i, o, k, nn::ConvConfig { stride, padding, ..Default::default() })
}

fn tconv(
    p: nn::Path,
    i: i64,
    o: i64,
    k: i64,
    stride: i64,
    padding: i64,
    output_padding: i64,
) -> nn::ConvTranspose2D {
    nn::conv_transpose2d(
        p,
        i,
        o,
        k,
        nn::ConvTransposeConfig { stride, padding, output_padding, ..Default::default() },
    )
}

#[derive(Debug)]
struct Residual {
    c1: nn::Conv2D,
    b1: nn::BatchNorm,
    c2: nn::Conv2D,
    b2: nn::BatchNorm,
}

impl Residual {
    fn new(p: nn::Path, c: i64) -> Self {
        Residual {
            c1: conv(&p / "c1", c, c, 3, 1, 1),
            b1: nn::batch_norm2d(&p / "b1", c, Default::default()),
            c2: conv(&p / "c2", c, c, 3, 1, 1),
            b2: nn::batch_norm2d(&p / "b2", c, Default::default()),
        }
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let y = self.c1.forward(x).apply_t(&self.b1, train).relu();
        x + self.c2.forward(&y).apply_t(&self.b2, train)
    }
}

/// GR-ConvNet.
#[derive(Debug)]
pub struct GrConvNet {
    convs: Vec<(nn::Conv2D, nn::BatchNorm)>,
    res: Vec<Residual>,
    ups: Vec<(nn::ConvTranspose2D, nn::BatchNorm)>,
    last: nn::ConvTranspose2D,
    heads: Vec<nn::Conv2D>,
}

impl GrConvNet {
    /// Builds GR-ConvNet with base width `ch` (32 in the paper).
    pub fn new(p: &nn::Path, in_channels: i64, ch: i64) -> Result<Self, NetError> {
        check_in(in_channels)?;
        check_grconvnet_width(ch)?;
        let b = p / "body";
        let bn = |q: nn::Path, c| nn::batch_norm2d(q, c, Default::default());
        let convs = vec![
            (conv(&b / 0 / 0, in_channels, ch, 9, 1, 4), bn(&b / 0 / 1, ch)),
            (conv(&b / 1 / 0, ch, 2 * ch, 4, 2, 1), bn(&b / 1 / 1, 2 * ch)),
            (conv(&b / 2 / 0, 2 * ch, 4 * ch, 4, 2, 1), bn(&b / 2 / 1, 4 * ch)),
        ];
        let res = (3..8).map(|i| Residual::new(&b / i, 4 * ch)).collect();
        let ups = vec![
            (tconv(&b / 8 / 0, 4 * ch, 2 * ch, 4, 2, 1, 1), bn(&b / 8 / 1, 2 * ch)),
            (tconv(&b / 9 / 0, 2 * ch, ch, 4, 2, 2, 1), bn(&b / 9 / 1, ch)),
        ];
        Ok(GrConvNet {
            convs,
            res,
            ups,
            last: tconv(&b / 10, ch, ch, 9, 1, 4, 0),
            heads: (0..4).map(|i| conv(p / "heads" / i, ch, 1, 2, 1, 0)).collect(),
        })
    }

    /// # Shapes
    /// `x`: `(B, C_in, H, W)`, H and W multiples of 4 → four maps `(B, 1, H, W)`.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> GraspOutput {
        let mut y = crate::channels_last(x);
        for (c, b) in &self.convs {
            y = c.forward(&y).apply_t(b, train).relu();
        } // (B, 128, H/4, W/4)
        for r in &self.res {
            y = r.forward_t(&y, train);
        }
        for (c, b) in &self.ups {
            y = c.forward(&y).apply_t(b, train).relu();
        } // (B, 32, H+1, W+1)
        let y = self.last.forward(&y);
        GraspOutput::from_heads(&self.heads, &y).fit(x) // 2×2 heads: (B, 1, H, W)
    }
}

/// How GG-CNN's transposed convolutions are padded (the weights are the same shapes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GgCnnLayout {
    /// gtpcl's, sized so that a 224² input gives 224² maps (SPEC §4).
    #[default]
    Spec224,
    /// The GG-CNN authors' (`dougsm/ggcnn`, also in GR-ConvNet's repository): padding /
    /// output padding (1, 1), (2, 1), (3, 1), so that a 300² input gives 300² maps. What
    /// their published weights were trained with (`gtpcl import`).
    Published,
}

/// GG-CNN sized for a 224 input.
#[derive(Debug)]
pub struct GgCnn {
    convs: Vec<nn::Conv2D>,
    ups: Vec<nn::ConvTranspose2D>,
    heads: Vec<nn::Conv2D>,
}

impl GgCnn {
    /// Builds GG-CNN with the given padding layout.
    pub fn new(p: &nn::Path, in_channels: i64, layout: GgCnnLayout) -> Result<Self, NetError> {
        check_in(in_channels)?;
        let b = p / "body";
        let (op1, pad3) = match layout {
            GgCnnLayout::Spec224 => (0, 2),
            GgCnnLayout::Published => (1, 3),
        };
        Ok(GgCnn {
            convs: vec![
                conv(&b / 0, in_channels, 32, 9, 3, 3),
                conv(&b / 2, 32, 16, 5, 2, 2),
                conv(&b / 4, 16, 8, 3, 2, 1),
            ],
            ups: vec![
                tconv(&b / 6, 8, 8, 3, 2, 1, op1),
                tconv(&b / 8, 8, 16, 5, 2, 2, 1),
                tconv(&b / 10, 16, 32, 9, 3, pad3, 1),
            ],
            heads: (0..4).map(|i| conv(p / "heads" / i, 32, 1, 2, 1, 0)).collect(),
        })
    }

    /// # Shapes
    /// `x`: `(B, C_in, 224, 224)` → four maps `(B, 1, 224, 224)` (224 → 74 → 37 → 19 →
    /// 37 → 74 → 225, then 2×2 heads); in the published layout `(B, C_in, 300, 300)` →
    /// `(B, 1, 300, 300)` (100 → 50 → 25 → 50 → 100 → 301, then 2×2 heads).
    pub fn forward_t(&self, x: &Tensor, _train: bool) -> GraspOutput {
        let mut y = crate::channels_last(x);
        for c in &self.convs {
            y = c.forward(&y).relu();
        }
        for c in &self.ups {
            y = c.forward(&y).relu();
        }
        GraspOutput::from_heads(&self.heads, &y).fit(x)
    }
}
