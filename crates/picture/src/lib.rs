//! Pictures for people, without the tensor engine: what `gtpcl` writes as PNG beside
//! its JSON.
//!
//! - [`draw`]: colour maps (viridis, blue–white–red), lines, grasp rectangles (jaws and
//!   opening edges), panels side by side and stacked.
//! - [`font`]: labels in DejaVu Sans (an embedded subset) through `ab_glyph`.
//! - [`sheets`]: the sample sheet (`dataset render`), the prediction sheet and source
//!   overlay (`predict`), the grid of worst and best cases (`eval`).
//! - [`plot`]: line charts with error bars (training curves, accuracy against the
//!   annotation ratio) drawn by `plotters` in the same font.
//!
//! Images are [`gtpcl_data::image::RgbImage`]s; PNG encoding is `gtpcl_data::io`'s.
#![deny(missing_docs)]

pub mod draw;
pub mod font;
pub mod plot;
pub mod sheets;
