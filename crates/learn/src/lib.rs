//! Training and inference of GT-PCL's networks on libtorch (SPEC §5, §7).
//!
//! Data flow: a [`config::TrainConfig`] (TOML or flags, validated, written beside the
//! run) names the data, split, network, strategy and schedule; [`train::train`] feeds
//! batches made by worker threads ([`loader`]) from `gtpcl_data::pipeline` into the
//! network, steps [`adam::Adam`], validates each epoch by the rectangle metric and writes
//! [`checkpoint`]s (one safetensors file: weights, optimizer state, config, model card)
//! atomically. [`infer::Predictor`] rebuilds a network from a checkpoint and turns images
//! into grasps for `eval`, `predict` and the service. Nothing here prints: progress goes
//! through [`run::Progress`]; [`run`] owns the run folder (files, typed metric rows) that
//! training, PCL and the [`experiment`]s share.
#![deny(missing_docs)]

pub mod adam;
pub mod checkpoint;
pub mod config;
pub mod error;
pub mod experiment;
pub mod export;
pub mod import;
pub mod infer;
pub mod loader;
pub mod pcl;
pub mod probe;
pub mod run;
pub mod tensorboard;
pub mod train;
pub mod tta;

pub use error::{LearnError, Result};

/// Test support shared by the crate's unit tests.
#[cfg(test)]
pub(crate) mod testing {
    /// libtorch's generator is one per process and the test harness runs tests on
    /// threads: every test that seeds it (a training or PCL run: `tch::manual_seed`, then
    /// the draws of weight initialisation and dropout) holds this turn for its whole run,
    /// so that no other test's seed lands between its seed and its draws.
    pub(crate) fn libtorch_turn() -> std::sync::MutexGuard<'static, ()> {
        gtpcl_testing::turn()
    }
}
