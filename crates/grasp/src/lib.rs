//! Planar (4-DoF) grasp geometry and the rectangle metric of GT-PCL (SPEC §1, §7).
//!
//! Data flow: a network emits four maps (quality, cos 2θ, sin 2θ, width / 150);
//! [`postprocess`] smooths them and picks peaks, giving [`Grasp`]s; [`metric`] compares
//! those with ground-truth [`GraspRect`]s by angle difference and rotated-rectangle
//! [`iou`]; [`camera`] and [`frames`] turn a grasp into a 6-DoF pose in the camera's and
//! the robot's frame. The constants that encode a grasp into maps live in [`encoding`], used both
//! by the target maker (crate `gtpcl-data`) and by the decoder here.
//!
//! This crate has no tensor engine and no I/O.
#![deny(missing_docs)]

pub mod camera;
pub mod encoding;
pub mod frames;
pub mod geometry;
pub mod iou;
pub mod metric;
pub mod postprocess;
pub mod raster;
pub mod shape;
pub mod trial;

pub use geometry::{angle_difference, normalize_angle, Grasp, GraspRect, Point};
pub use iou::{iou, iou_exact, iou_raster, IouMode};
pub use metric::{evaluate_image, MetricConfig, MetricSummary};
pub use postprocess::{GraspMaps, MapError, PostprocessConfig};

/// A field that is wrong — a setting out of range, a request's part, a pose's entry — named
/// with why: the one shape of "field: message" errors in every crate (``  `optim.lr`: -1 is
/// not positive ``), which the crates' own error enums wrap.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{field}`: {msg}")]
pub struct FieldError {
    /// The field, dotted where it is nested (`optim.lr`, `intrinsics.fx`, `extrinsics.quaternion`).
    pub field: String,
    /// Why it is refused.
    pub msg: String,
}

impl FieldError {
    /// The error of `field`.
    pub fn new(field: impl Into<String>, msg: impl Into<String>) -> Self {
        FieldError { field: field.into(), msg: msg.into() }
    }
}
