//! Bringing a sample to the network's square input, with optional augmentation
//! (SPEC §3).
//!
//! Every view is one affine map `output = A·source + b`, applied to the pixels (by
//! inverse mapping and bilinear sampling) and to the rectangles' corners alike, so image
//! and labels can never drift apart. Coordinates are pixel centres: pixel `i` is at
//! `i`, and a side of `n` pixels spans `[−0.5, n − 0.5]`.
//!
//! Framing (see [`Framing`]): Cornell crops 224 around the mean of the labelled corners,
//! clamped inside the image, with the crop's top-left on whole pixels as in the
//! reference code; Jacquard resizes the whole image. Augmentation then shifts the crop
//! window by up to ±16 output pixels, turns the view by a multiple of 90° and zooms in
//! by 1/z with z in `[0.5, 1]` (z = 0.5 shows half the side, magnified twice), all about
//! the view's centre. The framing uses every labelled rectangle, whatever sparse subset
//! the targets are drawn from, so the input does not depend on the label ratio.

use crate::error::{DataError, Result};
use crate::frame::{Frame, Window};
use crate::image::{DepthImage, RgbImage};
use crate::inpaint::inpaint;
#[cfg(test)]
use crate::sample::Framing;
use crate::sample::Sample;
use gtpcl_grasp::GraspRect;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// `output = a·source + b` (row-major 2×2 `a`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Affine {
    /// Linear part.
    pub a: [[f64; 2]; 2],
    /// Translation.
    pub b: [f64; 2],
}

impl Affine {
    /// Maps a point.
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        [
            self.a[0][0] * p[0] + self.a[0][1] * p[1] + self.b[0],
            self.a[1][0] * p[0] + self.a[1][1] * p[1] + self.b[1],
        ]
    }

    /// The inverse map (the linear part must be invertible).
    pub fn inverse(&self) -> Affine {
        let [[a, b], [c, d]] = self.a;
        let det = a * d - b * c;
        let ia = [[d / det, -b / det], [-c / det, a / det]];
        let ib =
            [-(ia[0][0] * self.b[0] + ia[0][1] * self.b[1]), -(ia[1][0] * self.b[0] + ia[1][1] * self.b[1])];
        Affine { a: ia, b: ib }
    }

    /// Output pixels per source pixel (the square root of |det A|).
    pub fn scale(&self) -> f64 {
        let [[a, b], [c, d]] = self.a;
        (a * d - b * c).abs().sqrt()
    }
}

/// Ranges of the random augmentation (SPEC §3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugmentConfig {
    /// Largest shift of the crop window, output pixels (16).
    pub max_shift: f64,
    /// Turn the view by a random multiple of 90°.
    pub rotate: bool,
    /// Smallest zoom factor z (0.5): the view shows z of the crop's side.
    pub zoom_min: f64,
    /// Largest zoom factor z (1.0).
    pub zoom_max: f64,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        AugmentConfig { max_shift: 16.0, rotate: true, zoom_min: 0.5, zoom_max: 1.0 }
    }
}

impl AugmentConfig {
    /// Rejects impossible ranges.
    pub fn validate(&self) -> Result<()> {
        if !(self.max_shift >= 0.0 && self.max_shift.is_finite()) {
            return Err(DataError::invalid("augment.max_shift", format!("{} must be ≥ 0", self.max_shift)));
        }
        if !(self.zoom_min > 0.0 && self.zoom_min <= self.zoom_max && self.zoom_max <= 1.0) {
            return Err(DataError::invalid(
                "augment.zoom",
                format!("need 0 < zoom_min ≤ zoom_max ≤ 1, got {}..{}", self.zoom_min, self.zoom_max),
            ));
        }
        Ok(())
    }
}

/// One drawn augmentation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Augmentation {
    /// Shift of the crop window, output pixels.
    pub shift: [f64; 2],
    /// Quarter turns, counter-clockwise on screen.
    pub quarter_turns: u8,
    /// Zoom factor z in `(0, 1]`.
    pub zoom: f64,
}

impl Augmentation {
    /// No augmentation (evaluation).
    pub const NONE: Augmentation = Augmentation { shift: [0.0, 0.0], quarter_turns: 0, zoom: 1.0 };

    /// Draws one from `cfg`.
    pub fn random(cfg: &AugmentConfig, rng: &mut impl Rng) -> Self {
        let s = cfg.max_shift;
        let shift = if s > 0.0 { [rng.gen_range(-s..=s), rng.gen_range(-s..=s)] } else { [0.0, 0.0] };
        let quarter_turns = if cfg.rotate { rng.gen_range(0..4u8) } else { 0 };
        let zoom = if cfg.zoom_max > cfg.zoom_min {
            rng.gen_range(cfg.zoom_min..=cfg.zoom_max)
        } else {
            cfg.zoom_max
        };
        Augmentation { shift, quarter_turns, zoom }
    }
}

/// Exact rotation matrix of `k` quarter turns counter-clockwise on screen (y down).
fn quarter_turn(k: u8) -> [[f64; 2]; 2] {
    match k % 4 {
        0 => [[1.0, 0.0], [0.0, 1.0]],
        1 => [[0.0, 1.0], [-1.0, 0.0]],
        2 => [[-1.0, 0.0], [0.0, -1.0]],
        _ => [[0.0, -1.0], [1.0, 0.0]],
    }
}

/// The affine map from a `src_w × src_h` source to a `size²` view.
pub fn view_affine(
    src_w: usize,
    src_h: usize,
    frame: impl Into<Frame>,
    rects: &[GraspRect],
    aug: &Augmentation,
    size: usize,
) -> Affine {
    let half = (size as f64 - 1.0) / 2.0;
    let window = frame.into().window(src_w, src_h, rects, size);
    let (centre, scale) = (window.centre(), size as f64 / window.side_px);
    let r = quarter_turn(aug.quarter_turns);
    let k = scale / aug.zoom;
    let a = [[r[0][0] * k, r[0][1] * k], [r[1][0] * k, r[1][1] * k]];
    // The crop window moves by `shift` output pixels, i.e. shift/scale source pixels.
    let c = [centre[0] + aug.shift[0] / scale, centre[1] + aug.shift[1] / scale];
    let b = [half - (a[0][0] * c[0] + a[0][1] * c[1]), half - (a[1][0] * c[0] + a[1][1] * c[1])];
    Affine { a, b }
}

/// Which channels feed the network (SPEC §3: RGB-D stacks depth first).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Modality {
    /// R, G, B.
    Rgb,
    /// Depth alone.
    Depth,
    /// D, R, G, B.
    #[default]
    Rgbd,
}

impl Modality {
    /// Input channels.
    pub fn channels(self) -> usize {
        match self {
            Modality::Rgb => 3,
            Modality::Depth => 1,
            Modality::Rgbd => 4,
        }
    }

    /// Needs the RGB image.
    pub fn uses_rgb(self) -> bool {
        self != Modality::Depth
    }

    /// Needs the depth image.
    pub fn uses_depth(self) -> bool {
        self != Modality::Rgb
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Modality::Rgb => "rgb",
            Modality::Depth => "depth",
            Modality::Rgbd => "rgbd",
        }
    }
}

/// A sample warped to the square view, before normalisation.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    /// Side in pixels.
    pub size: usize,
    /// RGB in `[0, 1]`, planar `3 × size × size`, if the sample had RGB.
    pub rgb: Option<Vec<f32>>,
    /// Depth in metres, holes inpainted, `size × size`, if the sample had depth.
    pub depth: Option<Vec<f32>>,
    /// Every rectangle of the sample in view coordinates.
    pub rects: Vec<GraspRect>,
    /// The same rectangles in source pixels, as labelled (what the metric scores).
    pub source_rects: Vec<GraspRect>,
    /// The source → view map.
    pub affine: Affine,
    /// The square of the source the view shows before augmentation.
    pub window: Window,
}

/// Warps a sample into a `size²` view.
pub fn make_view(sample: &Sample, frame: impl Into<Frame>, aug: &Augmentation, size: usize) -> Result<View> {
    let (w, h) = sample
        .size()
        .ok_or_else(|| DataError::invalid(format!("sample {}", sample.id), "has neither RGB nor depth"))?;
    let frame = frame.into();
    let affine = view_affine(w, h, frame, &sample.rects, aug, size);
    let inv = affine.inverse();
    let rgb = sample.rgb.as_ref().map(|img| warp_rgb(img, &inv, size));
    let depth = match &sample.depth {
        Some(d) => {
            let mut v = warp_depth(d, &inv, size);
            if !inpaint(&mut v) {
                return Err(DataError::invalid(
                    format!("sample {}", sample.id),
                    "depth has no valid pixel in the view",
                ));
            }
            if frame.level_depth {
                crate::level::level_table(&mut v.data, size);
            }
            Some(v.data)
        }
        None => None,
    };
    let rects = sample.rects.iter().map(|r| r.transformed(affine.a, affine.b)).collect();
    let window = frame.window(w, h, &sample.rects, size);
    Ok(View { size, rgb, depth, rects, source_rects: sample.rects.clone(), affine, window })
}

/// The four source pixels (flat indices) and bilinear weights that view pixel `(x, y)`
/// samples from a `w × h` source, edges extended.
fn bilinear_taps(inv: &Affine, x: usize, y: usize, w: usize, h: usize) -> [(usize, f32); 4] {
    let p = inv.apply([x as f64, y as f64]);
    let sx = p[0].clamp(0.0, w as f64 - 1.0);
    let sy = p[1].clamp(0.0, h as f64 - 1.0);
    let (x0, y0) = (sx.floor() as usize, sy.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((sx - x0 as f64) as f32, (sy - y0 as f64) as f32);
    [
        (y0 * w + x0, (1.0 - fx) * (1.0 - fy)),
        (y0 * w + x1, fx * (1.0 - fy)),
        (y1 * w + x0, (1.0 - fx) * fy),
        (y1 * w + x1, fx * fy),
    ]
}

/// Bilinear RGB warp (edges extended), planar output in `[0, 1]`.
fn warp_rgb(img: &RgbImage, inv: &Affine, size: usize) -> Vec<f32> {
    let n = size * size;
    let mut out = vec![0.0f32; 3 * n];
    for y in 0..size {
        for x in 0..size {
            let taps = bilinear_taps(inv, x, y, img.width, img.height);
            for c in 0..3 {
                let v: f32 = taps.iter().map(|&(i, k)| k * img.data[3 * i + c] as f32).sum();
                out[c * n + y * size + x] = v / 255.0;
            }
        }
    }
    out
}

/// Bilinear depth warp that ignores NaN holes (weights renormalised over the valid
/// neighbours); a pixel with no valid neighbour stays a hole.
fn warp_depth(d: &DepthImage, inv: &Affine, size: usize) -> DepthImage {
    let mut out = vec![f32::NAN; size * size];
    for y in 0..size {
        for x in 0..size {
            let (mut s, mut wt) = (0.0f32, 0.0f32);
            for (i, k) in bilinear_taps(inv, x, y, d.width, d.height) {
                let v = d.data[i];
                if !v.is_nan() && k > 0.0 {
                    s += k * v;
                    wt += k;
                }
            }
            if wt > 1e-6 {
                out[y * size + x] = s / wt;
            }
        }
    }
    DepthImage::from_raw(size, size, out)
}

impl View {
    /// The normalised network input, planar `channels × size × size` (SPEC §3): RGB is
    /// `x/255` minus the image's mean (over all three channels, as the reference code);
    /// depth is depth minus its mean, clipped to `[−1, 1]`; RGB-D stacks D, R, G, B.
    pub fn input(&self, modality: Modality) -> Result<Vec<f32>> {
        let n = self.size * self.size;
        let mut out = Vec::with_capacity(modality.channels() * n);
        if modality.uses_depth() {
            let d = self.depth.as_ref().ok_or_else(|| {
                DataError::invalid("modality", "depth requested but the sample has no depth")
            })?;
            let mean = (d.iter().map(|&v| v as f64).sum::<f64>() / n as f64) as f32;
            out.extend(d.iter().map(|&v| (v - mean).clamp(-1.0, 1.0)));
        }
        if modality.uses_rgb() {
            let c = self.rgb.as_ref().ok_or_else(|| {
                DataError::invalid("modality", "RGB requested but the sample has no RGB image")
            })?;
            let mean = (c.iter().map(|&v| v as f64).sum::<f64>() / c.len() as f64) as f32;
            out.extend(c.iter().map(|&v| v - mean));
        }
        Ok(out)
    }

    /// The view's RGB as an 8-bit image (grey depth when there is no RGB), for display.
    pub fn display_rgb(&self) -> RgbImage {
        let n = self.size * self.size;
        let mut img = RgbImage::new(self.size, self.size);
        if let Some(c) = &self.rgb {
            for i in 0..n {
                for k in 0..3 {
                    img.data[3 * i + k] = (c[k * n + i] * 255.0).round().clamp(0.0, 255.0) as u8;
                }
            }
        } else if let Some(d) = &self.depth {
            let g = crate::image::depth_to_gray(d);
            for (px, &v) in img.data.chunks_exact_mut(3).zip(&g) {
                px.fill(v);
            }
        }
        img
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gtpcl_grasp::Grasp;

    fn rect(x: f64, y: f64, deg: f64) -> GraspRect {
        Grasp::new(x, y, deg.to_radians(), 40.0, 20.0).to_rect()
    }

    #[test]
    fn cornell_crop_is_a_whole_pixel_translation() {
        let a = view_affine(
            640,
            480,
            Framing::CropAroundLabels,
            &[rect(300.4, 200.0, 0.0)],
            &Augmentation::NONE,
            224,
        );
        assert_eq!(a.a, [[1.0, 0.0], [0.0, 1.0]]);
        // top-left = round(300.4 − 112) = 188, round(200 − 112) = 88
        assert_eq!(a.b, [-188.0, -88.0]);
        // Clamped inside the image near the border.
        let a = view_affine(
            640,
            480,
            Framing::CropAroundLabels,
            &[rect(630.0, 5.0, 0.0)],
            &Augmentation::NONE,
            224,
        );
        assert_eq!(a.b, [-(640.0 - 224.0), 0.0]);
    }

    #[test]
    fn jacquard_resize_maps_corners_to_corners() {
        let a = view_affine(1024, 1024, Framing::Resize, &[], &Augmentation::NONE, 224);
        let p = a.apply([-0.5, -0.5]);
        let q = a.apply([1023.5, 1023.5]);
        assert!((p[0] + 0.5).abs() < 1e-9 && (q[1] - 223.5).abs() < 1e-9);
    }

    #[test]
    fn quarter_turn_turns_rect_angles() {
        let r = rect(512.0, 512.0, 10.0);
        let aug = Augmentation { quarter_turns: 1, ..Augmentation::NONE };
        let a = view_affine(1024, 1024, Framing::Resize, &[], &aug, 224);
        let g = r.transformed(a.a, a.b).to_grasp();
        assert!(
            (g.angle.to_degrees() - (10.0 - 90.0)).abs() < 1e-9
                || (g.angle.to_degrees() - 100.0).abs() < 1e-9
        );
        let expected = gtpcl_grasp::normalize_angle((100.0f64).to_radians());
        assert!(gtpcl_grasp::angle_difference(g.angle, expected) < 1e-9);
        assert!((g.opening - 40.0 * 224.0 / 1024.0).abs() < 1e-9);
        assert!((g.x - 111.5).abs() < 0.2);
    }

    #[test]
    fn zoom_magnifies_and_shift_moves() {
        let aug = Augmentation { zoom: 0.5, ..Augmentation::NONE };
        let a = view_affine(224, 224, Framing::Resize, &[], &aug, 224);
        assert!((a.scale() - 2.0).abs() < 1e-12);
        let aug = Augmentation { shift: [10.0, 0.0], ..Augmentation::NONE };
        let a = view_affine(224, 224, Framing::Resize, &[], &aug, 224);
        // Moving the window right moves the content left.
        assert!((a.apply([100.0, 100.0])[0] - 90.0).abs() < 1e-9);
    }

    #[test]
    fn pixels_follow_rectangles() {
        // A bright dot at a rectangle's centre stays at the rectangle's centre after any
        // augmentation.
        let mut img = RgbImage::new(64, 64);
        for y in 40..43 {
            for x in 20..23 {
                img.put(x, y, [255, 255, 255]);
            }
        }
        let sample = Sample {
            id: "t".into(),
            object_id: None,
            format: crate::sample::Format::Jacquard,
            rgb: Some(img),
            depth: None,
            mask: None,
            rects: vec![Grasp::new(21.0, 41.0, 0.3, 10.0, 5.0).to_rect()],
            dropped: vec![],
        };
        for k in 0..4 {
            let aug = Augmentation { shift: [3.0, -2.0], quarter_turns: k, zoom: 0.8 };
            let v = make_view(&sample, Framing::Resize, &aug, 64).unwrap();
            let c = v.rects[0].center();
            let (x, y) = (c[0].round() as usize, c[1].round() as usize);
            assert!(v.rgb.as_ref().unwrap()[y * 64 + x] > 0.9, "turn {k}: centre at {c:?}");
        }
    }

    #[test]
    fn normalisation() {
        let v = View {
            size: 2,
            rgb: Some(vec![0.2, 0.4, 0.6, 0.8, 0.2, 0.4, 0.6, 0.8, 0.2, 0.4, 0.6, 0.8]),
            depth: Some(vec![0.5, 0.5, 3.5, 0.5]),
            rects: vec![],
            source_rects: vec![],
            affine: view_affine(2, 2, Framing::Resize, &[], &Augmentation::NONE, 2),
            window: Frame::from(Framing::Resize).window(2, 2, &[], 2),
        };
        let x = v.input(Modality::Rgbd).unwrap();
        assert_eq!(x.len(), 16);
        assert_eq!(&x[..4], &[-0.75, -0.75, 1.0, -0.75]);
        assert!((x[4] + 0.3).abs() < 1e-6);
        assert!(v.input(Modality::Rgb).unwrap().len() == 12);
    }
}
