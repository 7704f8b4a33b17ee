//! Grasp datasets for GT-PCL: formats, preprocessing, targets, sparse labels, splits
//! (SPEC §2, §3, §7); pictures of them are drawn by `gtpcl-picture`.
//!
//! Data flow: [`formats::Dataset::open`] scans a folder of a known layout into
//! [`sample::SampleRef`]s; loading gives a [`sample::Sample`] (RGB, depth in metres with
//! NaN holes, rectangles in source pixels); [`transform::make_view`] frames, augments
//! and inpaints it into a 224² [`transform::View`]; [`targets::make_targets`] draws the
//! four target maps; [`pipeline::make_example`] chains all of it with the sparse label
//! subset. No tensor engine here.
#![deny(missing_docs)]

pub mod error;
pub mod evaluate;
pub mod formats;
pub mod frame;
pub mod image;
pub mod inpaint;
pub mod inspect;
pub mod io;
pub mod level;
pub mod pipeline;
pub mod sample;
pub mod sparse;
pub mod split;
pub mod synth;
pub mod targets;
pub mod transform;

pub use error::{DataError, Result};
pub use formats::{BadSamples, Dataset, Labels, LoadOptions, ScanOptions};
pub use frame::{CropCentre, Frame, Window};
pub use sample::{Format, Framing, JacquardDepth, Sample, SampleRef};
pub use transform::Modality;
