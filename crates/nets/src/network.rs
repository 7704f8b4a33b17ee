//! The network variants behind one config enum and one built enum: GT, GR-ConvNet and
//! GG-CNN, each `(B, C_in, H, W)` → the four maps at input resolution.

use crate::error::{check_in_channels, NetError};
use crate::output::GraspOutput;
use crate::{baselines, gt};
use serde::{Deserialize, Serialize};
use tch::nn;
use tch::Tensor;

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
    use super::*;
    use crate::gt::{Attention, FeedForward, GtConfig};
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
            NetworkConfig::Gt(GtConfig { dropout: 0.1, ..GtConfig::resize(3) }),
        ] {
            for s in [224, 64, 96] {
                for m in run(&cfg, 3, s).maps() {
                    assert_eq!(m.size(), [2, 1, s, s]);
                }
            }
        }
    }

    #[test]
    fn the_resize_decoder_keeps_the_names_and_prints_no_patch_grid() {
        let vs = nn::VarStore::new(Device::Cpu);
        let _ = Network::new(&vs.root(), &NetworkConfig::Gt(GtConfig::resize(4))).unwrap();
        let v = vs.variables();
        assert_eq!(v["up3.0.weight"].size(), [64, 128, 3, 3]);
        assert_eq!(v["up4.1.running_mean"].size(), [64]);
        assert!(v
            .keys()
            .all(|k| !k.starts_with("up") || crate::gt::DECODER_PREFIXES.iter().any(|p| k.starts_with(p))));
        // A constant feature map gives constant maps away from the border: nothing depends on
        // a pixel's place in its 8×8 patch (the transposed decoder's maps do, by design).
        let net =
            Network::new(&nn::VarStore::new(Device::Cpu).root(), &NetworkConfig::Gt(GtConfig::resize(4)))
                .unwrap();
        let Network::Gt(gt) = &net else { unreachable!() };
        let f = Tensor::ones([1, 128, 8, 8], (Kind::Float, Device::Cpu));
        let q = tch::no_grad(|| gt.decoder.forward_t(&f, false)).quality;
        let inner = q.narrow(2, 8, 48).narrow(3, 8, 48);
        let spread = (inner.max() - inner.min()).double_value(&[]);
        assert!(spread < 1e-5, "{spread}");
        let t = Network::new(&nn::VarStore::new(Device::Cpu).root(), &NetworkConfig::Gt(GtConfig::paper(4)))
            .unwrap();
        let Network::Gt(t) = &t else { unreachable!() };
        let q = tch::no_grad(|| t.decoder.forward_t(&f, false)).quality.narrow(2, 8, 48).narrow(3, 8, 48);
        assert!((q.max() - q.min()).double_value(&[]) > 1e-3, "the paper's decoder repeats its kernel taps");
    }

    #[test]
    fn the_papers_decoder_starts_from_the_same_weights_for_a_seed_as_before_its_variant() {
        // Initialisation draws from one generator in creation order: a decoder that made its
        // layers in another order trained the main job to 72.5% instead of 80.0% with the
        // same seed. These sums are the weights' before the resize variant existed.
        tch::manual_seed(11);
        let vs = nn::VarStore::new(Device::Cpu);
        let _ = Network::new(&vs.root(), &NetworkConfig::Gt(GtConfig::small(4))).unwrap();
        let v = vs.variables();
        let sums: Vec<f64> =
            ["up3.0.weight", "up3.1.weight", "up4.0.weight", "up4.1.weight", "heads.0.weight"]
                .iter()
                .map(|n| v[*n].sum(Kind::Double).double_value(&[]))
                .collect();
        // (A tolerance for the summation order of other CPUs' kernels; another creation order
        // moves them by whole units.)
        for (s, g) in sums.iter().zip(GOLDEN_SUMS) {
            assert!((s - g).abs() < 1e-6, "{sums:?} against {GOLDEN_SUMS:?}");
        }
    }

    const GOLDEN_SUMS: [f64; 5] = [
        -1.6220717492085441,
        36.449972689151764,
        22.36443774773943,
        14.025598227977753,
        -0.22614622116088867,
    ];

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
