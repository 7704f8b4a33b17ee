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

/// A setting outside its range, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{field}`: {msg}")]
pub struct SettingError {
    /// The field.
    pub field: &'static str,
    /// Why it is refused.
    pub msg: String,
}

impl SettingError {
    /// A setting error.
    pub fn new(field: &'static str, msg: String) -> Self {
        SettingError { field, msg }
    }
}
