//! GT-PCL's networks on libtorch through `tch` (SPEC §4): GT with GSA / SSA / ViT
//! attention and cross-token FFL / plain FFN, and the baselines GR-ConvNet and GG-CNN.
//! All three take `(B, C_in, H, W)` and give the same four maps at input resolution, so
//! every strategy, metric and tool works for each. Parameter names follow the PyTorch
//! reference (`shared/bench/torch_reference.py`): they are the checkpoint format.
#![deny(missing_docs)]

pub mod baselines;
mod error;
pub mod flops;
pub mod gt;
pub mod init;
pub mod loss;
mod network;
mod output;
pub mod precision;
pub mod preset;
pub mod weights;

pub use error::{check_in_channels, NetError, MAX_IN_CHANNELS};
pub use network::{Network, NetworkConfig};
pub use output::{channels_last, stacked_heads, GraspOutput};
pub use preset::Preset;
