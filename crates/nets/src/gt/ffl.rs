//! Feed-forward layers of the MAB (SPEC §4): the cross-token FFL
//! `fc1 (C→4C) → h + depthwise 3×3(h) over the token grid → GELU → fc2 (4C→C)`, and the
//! plain FFN `fc1 → GELU → fc2` of the ablation.

use tch::nn::{self, Module};
use tch::Tensor;

/// Which feed-forward layer a block uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FeedForward {
    /// Cross-token FFL (GT-PCL).
    CrossToken,
    /// Plain FFN (ablation).
    Plain,
}

/// The feed-forward layer.
#[derive(Debug)]
pub struct Ffl {
    fc1: nn::Linear,
    fc2: nn::Linear,
    dw: Option<nn::Conv2D>,
}

impl Ffl {
    /// Builds it for `dim` channels and hidden width `dim × ratio`.
    pub fn new(p: nn::Path, kind: FeedForward, dim: i64, ratio: i64) -> Self {
        let hid = dim * ratio;
        let dw = (kind == FeedForward::CrossToken).then(|| {
            nn::conv2d(
                &p / "dw",
                hid,
                hid,
                3,
                nn::ConvConfig { padding: 1, groups: hid, ..Default::default() },
            )
        });
        Ffl {
            fc1: nn::linear(&p / "fc1", dim, hid, Default::default()),
            fc2: nn::linear(&p / "fc2", hid, dim, Default::default()),
            dw,
        }
    }

    /// # Shapes
    /// `x`: `(B, N = H·W, C)` → `(B, N, C)`.
    pub fn forward(&self, x: &Tensor, h: i64, w: i64) -> Tensor {
        let t = self.fc1.forward(x); // (B, N, 4C)
        let t = match &self.dw {
            Some(dw) => {
                let (b, n, c) = t.size3().expect("(B, N, C)");
                let img = t.view([b, h, w, c]).permute([0, 3, 1, 2]); // (B, 4C, H, W) channels-last view
                &t + dw.forward(&img).permute([0, 2, 3, 1]).reshape([b, n, c]) // (B, N, 4C)
            }
            None => t,
        };
        self.fc2.forward(&t.gelu("none"))
    }
}
