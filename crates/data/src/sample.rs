//! The one sample type every dataset loads into, and the reference to a sample's files
//! that a scan produces before anything is decoded.

use crate::image::{DepthImage, GrayImage, RgbImage};
use gtpcl_grasp::GraspRect;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The dataset layouts this crate reads (SPEC §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// Cornell raw layout: `pcdNNNNr.png`, `cpos.txt`, `d.tiff` or the PCD point cloud.
    Cornell,
    /// Jacquard layout: one folder per object, `<scene>_<object>_RGB.png` and companions
    /// (the synthetic scenes too).
    Jacquard,
    /// The ivalab 224×224 Cornell RGB crops with `cls xmin ymin xmax ymax` annotations.
    Ivalab,
    /// REGRAD (V1): `<split>/<scene>/<view>/` views with the grasp part's 2D grasp JSON.
    Regrad,
    /// CBRGD, Cornell-style: a folder per scene with `NNNN.png`, `NNNNcpos.txt`, `NNNNd.tiff`.
    Cbrgd,
}

impl Format {
    /// How an image of this format is brought to the network's square input.
    pub fn framing(self) -> Framing {
        match self {
            Format::Cornell | Format::Cbrgd => Framing::CropAroundLabels,
            Format::Jacquard | Format::Ivalab | Format::Regrad => Framing::Resize,
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Format::Cornell => "cornell",
            Format::Jacquard => "jacquard",
            Format::Ivalab => "ivalab",
            Format::Regrad => "regrad",
            Format::Cbrgd => "cbrgd",
        }
    }
}

/// How the source image maps onto the 224² input (SPEC §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Framing {
    /// Crop 224 around the mean of the labelled corners, clamped inside the image
    /// (the image centre when there are no labels): Cornell's convention.
    CropAroundLabels,
    /// Resize the centred square of the shorter side to 224: Jacquard's whole-image
    /// convention (an exact resize for square images, the identity for 224² crops).
    Resize,
}

/// Which depth file of a Jacquard scene to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JacquardDepth {
    /// `_perfect_depth.tiff`, rendered (the usual choice).
    #[default]
    Perfect,
    /// `_stereo_depth.tiff`, simulated stereo with −1 holes.
    Stereo,
}

/// The files of one sample, found by a scan; nothing is decoded yet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleRef {
    /// The layout.
    pub format: Format,
    /// Unique image id within the dataset (`pcd0100`, `0_1a9f…`).
    pub id: String,
    /// Object id for object-wise splits, when the layout gives one.
    pub object_id: Option<String>,
    /// RGB image.
    pub rgb: Option<PathBuf>,
    /// Depth image (TIFF in metres, or 16-bit PNG in mm for REGRAD).
    pub depth: Option<PathBuf>,
    /// Cornell ASCII PCD point cloud (depth source when `depth` is absent).
    pub point_cloud: Option<PathBuf>,
    /// Grasp label file.
    pub labels: Option<PathBuf>,
    /// Object mask.
    pub mask: Option<PathBuf>,
    /// Synthetic scene description (`_scene.json`).
    pub scene: Option<PathBuf>,
}

/// A rectangle present in a label file but not used, with where and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dropped {
    /// The label file.
    pub path: PathBuf,
    /// 1-based line (JSON: 1-based entry).
    pub line: usize,
    /// Why it was dropped.
    pub reason: String,
}

/// A loaded sample: image channels, depth, rectangles and ids, in source pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Image id.
    pub id: String,
    /// Object id, when known.
    pub object_id: Option<String>,
    /// Layout it came from.
    pub format: Format,
    /// RGB, if loaded.
    pub rgb: Option<RgbImage>,
    /// Depth in metres with NaN holes, if loaded.
    pub depth: Option<DepthImage>,
    /// Object mask, if loaded.
    pub mask: Option<GrayImage>,
    /// Ground-truth rectangles in source pixels.
    pub rects: Vec<GraspRect>,
    /// Rectangles of the label file that were dropped (NaN rows, outside the image).
    pub dropped: Vec<Dropped>,
}

impl Sample {
    /// Width and height of the source image (RGB first, else depth).
    pub fn size(&self) -> Option<(usize, usize)> {
        self.rgb
            .as_ref()
            .map(|i| (i.width, i.height))
            .or_else(|| self.depth.as_ref().map(|d| (d.width, d.height)))
    }
}
