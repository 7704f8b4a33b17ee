//! GT-PCL inference without a tensor engine of its own (Li et al., "GT-PCL", the grasp
//! detector of this project; SPEC §3 preprocessing, §6 post-processing): image bytes →
//! checked and decoded images ([`request`]) → the view the network saw
//! ([`gtpcl_data::Frame`]) → the network behind the [`Engine`] trait → the four maps
//! (averaged over [`tta`] transforms) → grasps → camera- and robot-frame poses.
//!
//! Two engines implement [`Engine`]: libtorch (`gtpcl_learn::infer::Predictor`, the engine
//! that also trains) and ONNX Runtime ([`onnx::OnnxEngine`], a graph from `gtpcl export
//! --onnx`, the library loaded at run time). This crate depends on neither libtorch nor
//! any tensor crate, so a service built on it alone (`gtpcl-serve`) deploys without them.

pub mod card;
pub mod engine;
pub mod error;
pub mod onnx;
pub mod request;
pub mod tta;

pub use card::ModelCard;
pub use engine::{map_grasp, Detector, Engine, Prediction};
pub use error::{InferError, Result};
pub use tta::Tta;
