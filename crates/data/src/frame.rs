//! Which square of an image a network sees (DESIGN §3): one rule for training, `eval`,
//! `predict` and `serve`.
//!
//! A model is framed as it was trained: its card's [`Framing`]. Training and the
//! experiments frame every image by its dataset's protocol ([`Frame::protocol`]: a crop
//! is centred on the labelled grasps, the field's Cornell evaluation); an image without
//! labels, as `predict` and `serve` get them, is cropped around its centre or a point the
//! user gives ([`Frame::deploy`]). The user may override the kind, the crop's side and
//! its centre ([`Frame::resolve`]). Whatever the rule, the square it picks is a
//! [`Window`] in source pixels, which `predict` prints, draws and records.

use crate::error::{DataError, Result};
use crate::sample::Framing;
use gtpcl_grasp::GraspRect;
use serde::{Deserialize, Serialize};

/// Where a crop window is centred.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CropCentre {
    /// The mean of the labelled corners (the image centre without labels): the
    /// dataset's protocol.
    Labels,
    /// The image centre.
    Image,
    /// A point of the source image, pixels.
    Point {
        /// Column.
        x: f64,
        /// Row.
        y: f64,
    },
}

impl std::str::FromStr for CropCentre {
    type Err = String;

    /// `labels`, `image` or `X,Y` (source pixels).
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "labels" => Ok(CropCentre::Labels),
            "image" => Ok(CropCentre::Image),
            _ => {
                let xy: Vec<f64> = s
                    .split(',')
                    .map(|v| v.trim().parse::<f64>())
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|_| {
                        format!("`{s}` is not a crop centre: give labels, image or X,Y in source pixels")
                    })?;
                match xy[..] {
                    [x, y] if x.is_finite() && y.is_finite() => Ok(CropCentre::Point { x, y }),
                    _ => {
                        Err(format!("`{s}` is not a crop centre: give labels, image or X,Y in source pixels"))
                    }
                }
            }
        }
    }
}

/// How a view is cut from an image: the framing, and for a crop its centre and side.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Crop or resize.
    pub framing: Framing,
    /// A crop's centre (ignored by a resize).
    pub centre: CropCentre,
    /// A crop's side in source pixels; `None`: the view's side (one source pixel per
    /// view pixel, the Cornell convention).
    pub crop_side: Option<usize>,
    /// Level the table plane out of the view's depth ([`crate::level::level_table`]).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub level_depth: bool,
}

/// The dataset's protocol: what training sees, and what a checkpoint's card records.
impl From<Framing> for Frame {
    fn from(framing: Framing) -> Frame {
        Frame::protocol(framing)
    }
}

impl Frame {
    /// The dataset's protocol: a crop centred on the labels.
    pub fn protocol(framing: Framing) -> Frame {
        Frame { framing, centre: CropCentre::Labels, crop_side: None, level_depth: false }
    }

    /// For images without labels: a crop centred on the image.
    pub fn deploy(framing: Framing) -> Frame {
        Frame { framing, centre: CropCentre::Image, crop_side: None, level_depth: false }
    }

    /// The card's framing (`card`) with the user's overrides; a crop is centred on the
    /// image unless `centre` says otherwise. `--framing`, `--crop-size` and
    /// `--crop-centre` name the fields in errors.
    pub fn resolve(
        card: Framing,
        framing: Option<Framing>,
        crop_side: Option<usize>,
        centre: Option<CropCentre>,
    ) -> Result<Frame> {
        let framing = framing.unwrap_or(card);
        if framing == Framing::Resize && (crop_side.is_some() || centre.is_some()) {
            let flag = if crop_side.is_some() { "crop-size" } else { "crop-centre" };
            return Err(DataError::invalid(
                flag,
                "only a crop has a size and a centre, and this framing is a resize (the model's card's, \
                 or --framing resize); add --framing crop",
            ));
        }
        if crop_side == Some(0) {
            return Err(DataError::invalid("crop-size", "must be at least 1 pixel"));
        }
        Ok(Frame { framing, centre: centre.unwrap_or(CropCentre::Image), crop_side, level_depth: false })
    }

    /// This frame with the table levelled out of the depth (`on`), for a model of `modality`;
    /// a model that sees no depth is refused (field `level-depth`).
    pub fn levelled(self, on: bool, modality: crate::Modality) -> Result<Frame> {
        crate::level::check_input(on, modality)?;
        Ok(Frame { level_depth: on, ..self })
    }

    /// This frame levelled (`on`) or not, unchecked: for settings whose modality was
    /// checked where they were read ([`Frame::levelled`] checks).
    pub fn levelled_as(self, on: bool) -> Frame {
        Frame { level_depth: on, ..self }
    }

    /// The square of a `src_w × src_h` image this frame shows in a `size²` view.
    pub fn window(&self, src_w: usize, src_h: usize, rects: &[GraspRect], size: usize) -> Window {
        match self.framing {
            Framing::Resize => {
                let side = src_w.min(src_h).max(1) as f64;
                Window::around([(src_w as f64 - 1.0) / 2.0, (src_h as f64 - 1.0) / 2.0], side)
            }
            Framing::CropAroundLabels => {
                let side = self.crop_side.unwrap_or(size);
                let image_centre = [(src_w as f64 - 1.0) / 2.0, (src_h as f64 - 1.0) / 2.0];
                let c = match self.centre {
                    CropCentre::Labels if !rects.is_empty() => {
                        let mut c = [0.0, 0.0];
                        for r in rects {
                            let rc = r.center();
                            c[0] += rc[0] / rects.len() as f64;
                            c[1] += rc[1] / rects.len() as f64;
                        }
                        c
                    }
                    CropCentre::Labels | CropCentre::Image => image_centre,
                    CropCentre::Point { x, y } => [x, y],
                };
                // The crop's top-left on whole pixels, inside the image where it fits (the
                // reference code's rule); centred on an image smaller than the crop.
                let tl = |c: f64, n: usize| {
                    if n >= side {
                        (c - side as f64 / 2.0).round().clamp(0.0, (n - side) as f64)
                    } else {
                        (n as f64 - side as f64) / 2.0
                    }
                };
                let half = (side as f64 - 1.0) / 2.0;
                Window::around([tl(c[0], src_w) + half, tl(c[1], src_h) + half], side as f64)
            }
        }
    }

    /// In words, for logs: "crop 224² around the image centre".
    pub fn describe(&self, size: usize) -> String {
        let level = if self.level_depth { ", the table levelled out of its depth" } else { "" };
        let what = match self.framing {
            Framing::Resize => format!("the image's centred square resized to {size}²"),
            Framing::CropAroundLabels => {
                let side = self.crop_side.unwrap_or(size);
                let around = match self.centre {
                    CropCentre::Labels => "the labelled grasps (the dataset's protocol)".to_string(),
                    CropCentre::Image => "the image centre".to_string(),
                    CropCentre::Point { x, y } => format!("({x}, {y})"),
                };
                let scale = if side == size { String::new() } else { format!(" resized to {size}²") };
                format!("a {side}² crop around {around}{scale}")
            }
        };
        what + level
    }
}

/// The square of the source image a view shows, in source pixels (the square spans
/// `[left − 0.5, left + side − 0.5]` in pixel-centre coordinates, so `left` is the first
/// pixel's column). It may reach past the image's edge, where the view is padded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// First column.
    pub left_px: f64,
    /// First row.
    pub top_px: f64,
    /// Side, source pixels.
    pub side_px: f64,
}

impl Window {
    fn around(centre: [f64; 2], side: f64) -> Window {
        let half = (side - 1.0) / 2.0;
        Window { left_px: centre[0] - half, top_px: centre[1] - half, side_px: side }
    }

    /// The centre, pixel-centre coordinates.
    pub fn centre(&self) -> [f64; 2] {
        let half = (self.side_px - 1.0) / 2.0;
        [self.left_px + half, self.top_px + half]
    }

    /// Moved by `(dx, dy)` pixels (into the full image of a crop).
    pub fn offset(&self, dx: f64, dy: f64) -> Window {
        Window { left_px: self.left_px + dx, top_px: self.top_px + dy, ..*self }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gtpcl_grasp::Grasp;

    #[test]
    fn the_protocol_crop_is_the_reference_crop_around_the_labels() {
        // One rectangle centred at (300, 200): a 224 crop's top-left is (188, 88).
        let r = Grasp::new(300.0, 200.0, 0.3, 40.0, 20.0).to_rect();
        let w = Frame::protocol(Framing::CropAroundLabels).window(640, 480, &[r], 224);
        assert_eq!((w.left_px, w.top_px, w.side_px), (188.0, 88.0, 224.0));
        // Near the edge it is clamped inside the image.
        let r = Grasp::new(620.0, 10.0, 0.0, 30.0, 10.0).to_rect();
        let w = Frame::protocol(Framing::CropAroundLabels).window(640, 480, &[r], 224);
        assert_eq!((w.left_px, w.top_px), (416.0, 0.0));
        // Deployed, the labels do not move it: the image centre 319.5, 239.5 → 208, 128.
        let w = Frame::deploy(Framing::CropAroundLabels).window(640, 480, &[r], 224);
        assert_eq!((w.left_px, w.top_px), (208.0, 128.0));
        assert_eq!(w.centre(), [319.5, 239.5]);
    }

    #[test]
    fn a_resize_shows_the_centred_square_of_the_shorter_side() {
        let w = Frame::deploy(Framing::Resize).window(640, 480, &[], 224);
        assert_eq!((w.left_px, w.top_px, w.side_px), (80.0, 0.0, 480.0));
    }

    #[test]
    fn levelling_needs_a_model_that_sees_depth() {
        use crate::Modality;
        let f = Frame::deploy(Framing::Resize);
        let on = f.levelled(true, Modality::Rgbd).unwrap();
        assert!(on.level_depth && on.describe(128).ends_with(", the table levelled out of its depth"));
        assert_eq!(f.levelled(false, Modality::Rgb).unwrap(), f);
        match f.levelled(true, Modality::Rgb) {
            Err(DataError::Invalid(e)) => assert!(e.field == "level-depth" && e.msg.contains("rgb"), "{e}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_point_and_a_side_make_a_larger_crop() {
        let f = Frame::resolve(
            Framing::Resize,
            Some(Framing::CropAroundLabels),
            Some(512),
            "600,400".parse().ok(),
        )
        .unwrap();
        let w = f.window(1024, 1024, &[], 224);
        assert_eq!((w.left_px, w.top_px, w.side_px), (344.0, 144.0, 512.0));
        assert!(
            f.describe(224).contains("512² crop around (600, 400) resized to 224²"),
            "{}",
            f.describe(224)
        );
    }

    #[test]
    fn a_resize_has_no_crop_settings_and_centres_parse_or_are_named() {
        let e = Frame::resolve(Framing::Resize, None, Some(300), None).unwrap_err().to_string();
        assert!(e.contains("crop-size") && e.contains("--framing crop"), "{e}");
        let e = Frame::resolve(Framing::CropAroundLabels, None, Some(0), None).unwrap_err().to_string();
        assert!(e.contains("crop-size"), "{e}");
        assert_eq!("labels".parse::<CropCentre>(), Ok(CropCentre::Labels));
        assert_eq!(" 3.5, 4".parse::<CropCentre>(), Ok(CropCentre::Point { x: 3.5, y: 4.0 }));
        for bad in ["", "1", "1,2,3", "a,b", "nan,1", "centre"] {
            let e = bad.parse::<CropCentre>().unwrap_err();
            assert!(e.contains("labels, image or X,Y"), "{bad}: {e}");
        }
        let f = Frame::resolve(Framing::CropAroundLabels, None, None, None).unwrap();
        assert_eq!(f, Frame::deploy(Framing::CropAroundLabels));
    }
}
