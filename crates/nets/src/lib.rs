//! GT-PCL's networks on libtorch through `tch` (SPEC §4): GT with GSA / SSA / ViT
//! attention and cross-token FFL / plain FFN, and the baselines GR-ConvNet and GG-CNN.
//! All three take `(B, C_in, H, W)` and give the same four maps at input resolution, so
//! every strategy, metric and tool works for each. Parameter names follow the PyTorch
//! reference (`shared/bench/torch_reference.py`): they are the checkpoint format.
#![deny(missing_docs)]

pub mod baselines;
pub mod flops;
pub mod gt;
pub mod init;
pub mod loss;
pub mod precision;
pub mod preset;
pub mod weights;

pub use preset::Preset;

use serde::{Deserialize, Serialize};
use tch::nn;
use tch::Tensor;
use thiserror::Error;

/// Most input channels a network takes (RGB-D is 4; the bound refuses nonsense).
pub const MAX_IN_CHANNELS: i64 = 16;

/// Input channels in 1..=[`MAX_IN_CHANNELS`]: the one check every network uses.
pub fn check_in_channels(c: i64) -> Result<(), NetError> {
    if (1..=MAX_IN_CHANNELS).contains(&c) {
        Ok(())
    } else {
        Err(NetError::config("in_channels", format!("{c} is not in 1..={MAX_IN_CHANNELS}")))
    }
}

/// Errors of network construction and loading.
#[derive(Debug, Error)]
pub enum NetError {
    /// An impossible configuration.
    #[error("network config `{field}`: {msg}")]
    Config {
        /// The field.
        field: String,
        /// Why.
        msg: String,
    },
    /// Weights could not be loaded.
    #[error("{path}: {msg}")]
    Weights {
        /// The file.
        path: String,
        /// Why.
        msg: String,
    },
}

impl NetError {
    /// A config error naming `field`.
    pub fn config(field: &str, msg: String) -> NetError {
        NetError::Config { field: field.into(), msg }
    }
}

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

/// Which network, with its settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "network", rename_all = "kebab-case")]
pub enum NetworkConfig {
    /// GT.
    Gt(gt::GtConfig),
    /// GR-ConvNet.
    GrConvNet {
        /// Input channels.
        in_channels: i64,
        /// Base width (32).
        #[serde(default = "grconvnet_width")]
        channels: i64,
    },
    /// GG-CNN.
    GgCnn {
        /// Input channels.
        in_channels: i64,
        /// Padding of the transposed convolutions (gtpcl's unless imported).
        #[serde(default)]
        layout: baselines::GgCnnLayout,
    },
}

impl NetworkConfig {
    /// Input channels.
    pub fn in_channels(&self) -> i64 {
        match self {
            NetworkConfig::Gt(c) => c.in_channels,
            NetworkConfig::GrConvNet { in_channels, .. } | NetworkConfig::GgCnn { in_channels, .. } => {
                *in_channels
            }
        }
    }

    /// Rejects a config that cannot be built, naming the field: the input channels,
    /// GT's own checks ([`gt::GtConfig::validate`]), GR-ConvNet's width — the checks the
    /// constructors make, run without building anything.
    pub fn validate(&self) -> Result<(), NetError> {
        match self {
            NetworkConfig::Gt(g) => g.validate(),
            NetworkConfig::GrConvNet { in_channels, channels } => {
                check_in_channels(*in_channels)?;
                baselines::check_grconvnet_width(*channels)
            }
            NetworkConfig::GgCnn { in_channels, .. } => check_in_channels(*in_channels),
        }
    }

    /// The network's name as the papers write it: `GT`, `GR-ConvNet`, `GG-CNN`.
    pub fn name(&self) -> &'static str {
        match self {
            NetworkConfig::Gt(_) => "GT",
            NetworkConfig::GrConvNet { .. } => "GR-ConvNet",
            NetworkConfig::GgCnn { .. } => "GG-CNN",
        }
    }

    /// What the input side must be a multiple of: GT's patch embedding and two
    /// downsamplings need 32; the CNNs' two stride-2 stages need 4 (GG-CNN's maps are
    /// fitted to any side; the authors' layout runs at 300).
    pub fn input_multiple(&self) -> usize {
        match self {
            NetworkConfig::Gt(_) => 32,
            NetworkConfig::GrConvNet { .. } | NetworkConfig::GgCnn { .. } => 4,
        }
    }
}

fn grconvnet_width() -> i64 {
    baselines::GRCONVNET_WIDTH
}

/// A built network.
#[derive(Debug)]
pub enum Network {
    /// GT.
    Gt(Box<gt::Gt>),
    /// GR-ConvNet.
    GrConvNet(baselines::GrConvNet),
    /// GG-CNN.
    GgCnn(baselines::GgCnn),
}

impl Network {
    /// Builds the network with its variables at the root of `p`.
    pub fn new(p: &nn::Path, cfg: &NetworkConfig) -> Result<Self, NetError> {
        Ok(match cfg {
            NetworkConfig::Gt(c) => Network::Gt(Box::new(gt::Gt::new(p, c)?)),
            NetworkConfig::GrConvNet { in_channels, channels } => {
                Network::GrConvNet(baselines::GrConvNet::new(p, *in_channels, *channels)?)
            }
            NetworkConfig::GgCnn { in_channels, layout } => {
                Network::GgCnn(baselines::GgCnn::new(p, *in_channels, *layout)?)
            }
        })
    }

    /// # Shapes
    /// `x`: `(B, C_in, H, W)` → four maps `(B, 1, H, W)`.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> GraspOutput {
        match self {
            Network::Gt(n) => n.forward_t(x, train),
            Network::GrConvNet(n) => n.forward_t(x, train),
            Network::GgCnn(n) => n.forward_t(x, train),
        }
    }

    /// The GT network, if this is one.
    pub fn as_gt(&self) -> Option<&gt::Gt> {
        match self {
            Network::Gt(n) => Some(n),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::gt::{Attention, FeedForward, GtConfig};
    use super::*;
    use tch::{Device, Kind};

    fn run(cfg: &NetworkConfig, c: i64, s: i64) -> GraspOutput {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = Network::new(&vs.root(), cfg).unwrap();
        tch::no_grad(|| net.forward_t(&Tensor::randn([2, c, s, s], (Kind::Float, Device::Cpu)), false))
    }

    #[test]
    fn every_variant_keeps_the_input_size() {
        for (attention, ffl) in [
            (Attention::Gsa, FeedForward::CrossToken),
            (Attention::Ssa, FeedForward::Plain),
            (Attention::Vit, FeedForward::CrossToken),
            (Attention::Vit, FeedForward::Plain),
        ] {
            let cfg = NetworkConfig::Gt(GtConfig {
                in_channels: 1,
                attention,
                ffl,
                dropout: 0.1,
                ..Default::default()
            });
            for m in run(&cfg, 1, 96).maps() {
                assert_eq!(m.size(), [2, 1, 96, 96], "{attention:?} {ffl:?}");
            }
        }
        for cfg in [
            NetworkConfig::GrConvNet { in_channels: 3, channels: 8 },
            NetworkConfig::GgCnn { in_channels: 3, layout: Default::default() },
        ] {
            for s in [224, 64, 96] {
                for m in run(&cfg, 3, s).maps() {
                    assert_eq!(m.size(), [2, 1, s, s]);
                }
            }
        }
    }

    #[test]
    fn encoder_gives_the_pcl_feature_map() {
        let vs = nn::VarStore::new(Device::Cpu);
        let gt = gt::Gt::new(&vs.root(), &GtConfig::default()).unwrap();
        let f = tch::no_grad(|| {
            gt.encoder.forward_t(&Tensor::zeros([1, 4, 224, 224], (Kind::Float, Device::Cpu)), false)
        });
        assert_eq!(f.size(), [1, 128, 28, 28]);
    }

    #[test]
    fn parameter_names_are_the_references() {
        let vs = nn::VarStore::new(Device::Cpu);
        let _ = Network::new(&vs.root(), &NetworkConfig::Gt(GtConfig::default())).unwrap();
        let names = vs.variables();
        for n in [
            "stem.0.weight",
            "stem.1.running_var",
            "stage1.0.attn.q.1.weight",
            "stage2.1.attn.local.0.weight",
            "stage2.1.ffl.dw.weight",
            "up3.0.weight",
            "heads.3.bias",
        ] {
            assert!(names.contains_key(n), "{n} missing");
        }
        assert!(!names.contains_key("stem.0.bias"), "the stem conv has no bias");
        let params: i64 = vs.trainable_variables().iter().map(|t| t.numel() as i64).sum();
        assert!((1_000_000..3_000_000).contains(&params), "{params} parameters");
    }

    #[test]
    fn impossible_configs_are_refused() {
        let vs = nn::VarStore::new(Device::Cpu);
        let bad = GtConfig { dims: [64, 100], heads: [4, 8], ..Default::default() };
        let e = gt::Gt::new(&vs.root(), &bad).unwrap_err().to_string();
        assert!(e.contains("dims[1]") && e.contains("100 channels do not divide into 8 heads"), "{e}");
        let odd = GtConfig { dims: [63, 128], heads: [3, 8], ..Default::default() };
        assert!(gt::Gt::new(&vs.root(), &odd).unwrap_err().to_string().contains("granularity"));
        assert!(baselines::GgCnn::new(&vs.root(), 0, Default::default()).is_err());
    }
}
