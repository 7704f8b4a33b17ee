//! The four output maps every network gives, and the layout helpers their heads share.

use tch::nn;
use tch::Tensor;

/// The same NCHW tensor stored channels-last (NHWC), so that libtorch's CPU
/// convolutions run in that layout end to end instead of reordering at each layer; the
/// values and shapes are unchanged.
pub fn channels_last(x: &Tensor) -> Tensor {
    x.permute([0, 2, 3, 1]).contiguous().permute([0, 3, 1, 2])
}

/// The four heads' weights stacked along the output channel, `(4, C, k, k)`, and their
/// biases `(4)` when every head has one: four `C → 1` convolutions as one `C → 4`.
pub fn stacked_heads(heads: &[nn::Conv2D]) -> (Tensor, Option<Tensor>) {
    let w = Tensor::cat(&heads.iter().map(|h| &h.ws).collect::<Vec<_>>(), 0);
    let b = heads.iter().map(|h| h.bs.as_ref()).collect::<Option<Vec<_>>>().map(|v| Tensor::cat(&v, 0));
    (w, b)
}

/// The four output maps, each `(B, 1, H, W)`.
#[derive(Debug)]
pub struct GraspOutput {
    /// Grasp quality.
    pub quality: Tensor,
    /// cos 2θ.
    pub cos: Tensor,
    /// sin 2θ.
    pub sin: Tensor,
    /// Width / 150.
    pub width: Tensor,
}

impl GraspOutput {
    /// Applies four heads (quality, cos, sin, width; each a `C → 1` convolution of
    /// stride 1 without padding, as both baselines' 2×2 heads) to a feature map, as one
    /// convolution with four output channels: one pass over `y` forward and one backward
    /// instead of four (a single-output convolution's backward is oneDNN's slowest case:
    /// the four took a fifth of GR-ConvNet's training step). Each channel is its head's.
    ///
    /// # Shapes
    /// `y`: `(B, C, H, W)` → four `(B, 1, H − k + 1, W − k + 1)`.
    pub fn from_heads(heads: &[nn::Conv2D], y: &Tensor) -> Self {
        let (w, b) = stacked_heads(heads);
        let maps = y.conv2d(&w, b.as_ref(), [1, 1], [0, 0], [1, 1], 1); // (B, 4, H', W')
        let map = |i: i64| maps.narrow(1, i, 1);
        GraspOutput { quality: map(0), cos: map(1), sin: map(2), width: map(3) }
    }

    /// The maps resized (bilinear) to the spatial size of `x` when they differ: the
    /// baselines' strided layers are sized for 224² inputs (where they match exactly)
    /// and come out a few pixels off at other sizes.
    pub fn fit(self, x: &Tensor) -> Self {
        let (h, w) = (x.size()[2], x.size()[3]);
        if self.quality.size()[2..] == [h, w] {
            return self;
        }
        let f = |t: Tensor| t.upsample_bilinear2d([h, w], false, None, None);
        GraspOutput { quality: f(self.quality), cos: f(self.cos), sin: f(self.sin), width: f(self.width) }
    }

    /// The maps as float32 (a no-op unless they were made under bf16 autocast).
    pub fn float(self) -> Self {
        let f = |t: Tensor| if t.kind() == tch::Kind::Float { t } else { t.to_kind(tch::Kind::Float) };
        GraspOutput { quality: f(self.quality), cos: f(self.cos), sin: f(self.sin), width: f(self.width) }
    }

    /// The maps in head order.
    pub fn maps(&self) -> [&Tensor; 4] {
        [&self.quality, &self.cos, &self.sin, &self.width]
    }
}
