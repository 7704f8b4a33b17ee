//! From the four network maps to grasps (SPEC §7).
//!
//! angle = ½·atan2(sin, cos), width = 150 × width map; Gaussian smoothing of quality
//! (σ 2), angle (σ 2) and width (σ 1) with the reference's conventions (kernel truncated
//! at 4σ, edges extended by the nearest value, as `skimage.filters.gaussian`); peaks are
//! local maxima of quality over a `(2·d+1)²` window, above 0.2, at least `d = 20` px from
//! the border and at least `d` px apart (Chebyshev distance, as `peak_local_max`), taken
//! best first. Each peak gives a grasp with `L` = width there and `W = L/2`.

use crate::encoding::{decode_angle, decode_width, PREDICTED_JAW_RATIO};
use crate::geometry::Grasp;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use thiserror::Error;

/// A malformed set of maps.
#[derive(Debug, Error, PartialEq)]
pub enum MapError {
    /// A map's length is not `width × height`.
    #[error("map `{map}` has {len} values, expected {width}×{height} = {}", width * height)]
    WrongLength {
        /// Which map.
        map: &'static str,
        /// Its length.
        len: usize,
        /// Expected width.
        width: usize,
        /// Expected height.
        height: usize,
    },
}

/// The four output maps of a network, row-major `height × width` each.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspMaps {
    /// Map width (columns).
    pub width: usize,
    /// Map height (rows).
    pub height: usize,
    /// Grasp quality, ideally in `[0, 1]`.
    pub quality: Vec<f32>,
    /// cos 2θ.
    pub cos: Vec<f32>,
    /// sin 2θ.
    pub sin: Vec<f32>,
    /// Opening / 150.
    pub opening: Vec<f32>,
}

impl GraspMaps {
    /// Checks that every map has `width × height` values.
    pub fn new(
        width: usize,
        height: usize,
        quality: Vec<f32>,
        cos: Vec<f32>,
        sin: Vec<f32>,
        opening: Vec<f32>,
    ) -> Result<Self, MapError> {
        for (map, v) in [("quality", &quality), ("cos", &cos), ("sin", &sin), ("width", &opening)] {
            if v.len() != width * height {
                return Err(MapError::WrongLength { map, len: v.len(), width, height });
            }
        }
        Ok(GraspMaps { width, height, quality, cos, sin, opening })
    }
}

/// How the angle map is smoothed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AngleSmoothing {
    /// Smooth the decoded angle image, as the reference code does (SPEC §7). Averaging
    /// across the ±90° wrap can give a wrong angle at such pixels.
    #[default]
    Angle,
    /// Smooth the cos 2θ and sin 2θ maps, then decode: free of the wrap problem.
    Vector,
}

/// Settings of map decoding and peak picking; the defaults are SPEC §7's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PostprocessConfig {
    /// σ of the quality smoothing (2).
    pub quality_sigma: f32,
    /// σ of the angle smoothing (2).
    pub angle_sigma: f32,
    /// σ of the width smoothing (1).
    pub width_sigma: f32,
    /// What the angle smoothing acts on.
    pub angle_smoothing: AngleSmoothing,
    /// Minimum distance between peaks and from the border, px (20).
    pub min_distance: usize,
    /// Peaks must have quality above this (0.2).
    pub threshold: f32,
    /// Each grasp's opening is the decoded width times this (1; the jaw size stays the
    /// unscaled width's): more clearance for the fingers than the network predicts, which
    /// the rectangle metric does not ask for and a real closing does. Not written when 1.
    #[serde(skip_serializing_if = "is_one")]
    pub opening_scale: f32,
}

fn is_one(v: &f32) -> bool {
    *v == 1.0
}

impl Default for PostprocessConfig {
    fn default() -> Self {
        PostprocessConfig {
            quality_sigma: 2.0,
            angle_sigma: 2.0,
            width_sigma: 1.0,
            angle_smoothing: AngleSmoothing::Angle,
            min_distance: 20,
            threshold: 0.2,
            opening_scale: 1.0,
        }
    }
}

/// Largest smoothing σ, px: the kernel reaches 4σ, and maps are a few hundred pixels.
pub const MAX_SIGMA: f32 = 64.0;

impl PostprocessConfig {
    /// Rejects settings that cannot be applied (negative, non-finite or huge σ, a
    /// threshold outside [0, 1)), naming the field.
    pub fn validate(&self) -> Result<(), crate::FieldError> {
        use crate::FieldError as E;
        for (f, s) in [
            ("quality_sigma", self.quality_sigma),
            ("angle_sigma", self.angle_sigma),
            ("width_sigma", self.width_sigma),
        ] {
            if !(0.0..=MAX_SIGMA).contains(&s) {
                return Err(E::new(f, format!("{s} is not in [0, {MAX_SIGMA}]")));
            }
        }
        if !(0.0..1.0).contains(&self.threshold) {
            return Err(E::new("threshold", format!("{} is not in [0, 1)", self.threshold)));
        }
        if !(self.opening_scale > 0.0 && self.opening_scale <= 4.0) {
            return Err(E::new("opening_scale", format!("{} is not in (0, 4]", self.opening_scale)));
        }
        if self.min_distance > 100_000 {
            return Err(E::new("min_distance", format!("{} px is more than any image", self.min_distance)));
        }
        Ok(())
    }
}

/// Smoothed, decoded maps: quality, angle (radians) and opening (px).
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedMaps {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Smoothed quality.
    pub quality: Vec<f32>,
    /// Smoothed angle, radians.
    pub angle: Vec<f32>,
    /// Smoothed opening, px.
    pub opening: Vec<f32>,
}

/// Decodes and smooths the maps.
pub fn decode_maps(maps: &GraspMaps, cfg: &PostprocessConfig) -> DecodedMaps {
    let (w, h) = (maps.width, maps.height);
    let mut scratch = vec![0.0f32; w * h];
    let mut quality = maps.quality.clone();
    gaussian_blur(&mut quality, w, h, cfg.quality_sigma, &mut scratch);
    let angle = match cfg.angle_smoothing {
        AngleSmoothing::Angle => {
            let mut a: Vec<f32> = maps.cos.iter().zip(&maps.sin).map(|(&c, &s)| decode_angle(c, s)).collect();
            gaussian_blur(&mut a, w, h, cfg.angle_sigma, &mut scratch);
            a
        }
        AngleSmoothing::Vector => {
            let (mut c, mut s) = (maps.cos.clone(), maps.sin.clone());
            gaussian_blur(&mut c, w, h, cfg.angle_sigma, &mut scratch);
            gaussian_blur(&mut s, w, h, cfg.angle_sigma, &mut scratch);
            c.iter().zip(&s).map(|(&c, &s)| decode_angle(c, s)).collect()
        }
    };
    let mut opening: Vec<f32> = maps.opening.iter().map(|&v| decode_width(v)).collect();
    gaussian_blur(&mut opening, w, h, cfg.width_sigma, &mut scratch);
    DecodedMaps { width: w, height: h, quality, angle, opening }
}

/// The `max_grasps` best grasps of a set of maps, best first.
pub fn detect_grasps(maps: &GraspMaps, cfg: &PostprocessConfig, max_grasps: usize) -> Vec<Grasp> {
    let d = decode_maps(maps, cfg);
    grasps_from_decoded(&d, cfg, max_grasps)
}

/// Peaks of already decoded maps, as grasps, best first.
pub fn grasps_from_decoded(d: &DecodedMaps, cfg: &PostprocessConfig, max_grasps: usize) -> Vec<Grasp> {
    peak_local_max(&d.quality, d.width, d.height, cfg.min_distance, cfg.threshold, max_grasps)
        .into_iter()
        .map(|(x, y)| {
            let i = y * d.width + x;
            let opening = d.opening[i] as f64;
            let (open, jaw) = (opening * cfg.opening_scale as f64, opening * PREDICTED_JAW_RATIO);
            Grasp {
                quality: d.quality[i] as f64,
                ..Grasp::new(x as f64, y as f64, d.angle[i] as f64, open, jaw)
            }
        })
        .collect()
}

/// Local maxima `(col, row)` of `img`, best first: equal to the maximum of their
/// `(2d+1)²` neighbourhood, above `threshold`, at least `d` from the border, and at
/// least `d` apart from every better peak (Chebyshev distance). NaN is never a peak.
pub fn peak_local_max(
    img: &[f32],
    width: usize,
    height: usize,
    d: usize,
    threshold: f32,
    max_peaks: usize,
) -> Vec<(usize, usize)> {
    if max_peaks == 0 || width <= 2 * d || height <= 2 * d {
        return Vec::new();
    }
    let clean: Vec<f32> = img.iter().map(|&v| if v.is_nan() { f32::NEG_INFINITY } else { v }).collect();
    let maxed = max_filter(&clean, width, height, d);
    let mut cands: Vec<(f32, usize, usize)> = Vec::new();
    for y in d..height - d {
        for x in d..width - d {
            let v = clean[y * width + x];
            if v > threshold && v == maxed[y * width + x] {
                cands.push((v, x, y));
            }
        }
    }
    // Best first; ties in raster order, so the result is deterministic.
    cands.sort_by(|a, b| b.0.total_cmp(&a.0).then((a.2, a.1).cmp(&(b.2, b.1))));
    let mut out: Vec<(usize, usize)> = Vec::new();
    for (_, x, y) in cands {
        let far = out.iter().all(|&(px, py)| px.abs_diff(x).max(py.abs_diff(y)) >= d);
        if far {
            out.push((x, y));
            if out.len() == max_peaks {
                break;
            }
        }
    }
    out
}

/// Maximum over a `(2r+1)²` window clipped to the image (equal to edge-replicating
/// padding): a monotonic queue along each row, then an element-wise maximum over the
/// rows of the window, which runs over contiguous memory.
pub fn max_filter(img: &[f32], width: usize, height: usize, r: usize) -> Vec<f32> {
    let mut tmp = vec![0.0f32; img.len()];
    let mut dq = VecDeque::new();
    for y in 0..height {
        let row = y * width..(y + 1) * width;
        max_1d(&img[row.clone()], &mut tmp[row], r, &mut dq);
    }
    let mut out = vec![f32::NEG_INFINITY; img.len()];
    for y in 0..height {
        let dst = &mut out[y * width..(y + 1) * width];
        for yy in y.saturating_sub(r)..=(y + r).min(height - 1) {
            let src = &tmp[yy * width..(yy + 1) * width];
            dst.iter_mut().zip(src).for_each(|(d, &s)| *d = d.max(s));
        }
    }
    out
}

fn max_1d(src: &[f32], dst: &mut [f32], r: usize, dq: &mut VecDeque<usize>) {
    let n = src.len();
    dq.clear();
    let mut next = 0;
    for (i, out) in dst.iter_mut().enumerate().take(n) {
        let hi = (i + r).min(n - 1);
        while next <= hi {
            while dq.back().is_some_and(|&b| src[b] <= src[next]) {
                dq.pop_back();
            }
            dq.push_back(next);
            next += 1;
        }
        let lo = i.saturating_sub(r);
        while dq.front().is_some_and(|&f| f < lo) {
            dq.pop_front();
        }
        *out = src[dq[0]];
    }
}

/// Normalised Gaussian taps for `sigma`, radius `round(4σ)` (scipy's `truncate=4`).
pub fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let radius = (4.0 * sigma + 0.5) as usize;
    let mut k: Vec<f32> = (0..=2 * radius)
        .map(|i| {
            let x = i as f32 - radius as f32;
            (-0.5 * x * x / (sigma * sigma)).exp()
        })
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k
}

/// In-place separable Gaussian blur with nearest-edge extension; `sigma ≤ 0` is a no-op.
/// Both passes run tap by tap over contiguous rows, so the inner loops vectorise.
pub fn gaussian_blur(img: &mut [f32], width: usize, height: usize, sigma: f32, scratch: &mut Vec<f32>) {
    if sigma <= 0.0 || width == 0 || height == 0 {
        return;
    }
    let k = gaussian_kernel(sigma);
    let r = k.len() / 2;
    scratch.clear();
    scratch.resize(img.len(), 0.0);
    // Rows: img → scratch.
    let mut line = vec![0.0f32; width + 2 * r];
    for y in 0..height {
        let src = &img[y * width..(y + 1) * width];
        line[..r].fill(src[0]);
        line[r..r + width].copy_from_slice(src);
        line[r + width..].fill(src[width - 1]);
        let dst = &mut scratch[y * width..(y + 1) * width];
        for (t, &kt) in k.iter().enumerate() {
            dst.iter_mut().zip(&line[t..t + width]).for_each(|(d, &s)| *d += kt * s);
        }
    }
    // Columns: scratch → img, one output row at a time.
    for y in 0..height {
        let dst = &mut img[y * width..(y + 1) * width];
        dst.fill(0.0);
        for (t, &kt) in k.iter().enumerate() {
            let yy = (y + t).saturating_sub(r).min(height - 1);
            let src = &scratch[yy * width..(yy + 1) * width];
            dst.iter_mut().zip(src).for_each(|(d, &s)| *d += kt * s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoding::{encode_angle, encode_width, INPUT_SIZE};

    fn maps_with_blob(cx: usize, cy: usize, theta: f32, opening: f32) -> GraspMaps {
        let n = INPUT_SIZE;
        let mut q = vec![0.0; n * n];
        let (mut c, mut s) = (vec![1.0; n * n], vec![0.0; n * n]);
        let mut w = vec![0.0; n * n];
        for y in cy - 4..=cy + 4 {
            for x in cx - 4..=cx + 4 {
                let i = y * n + x;
                q[i] = 1.0;
                (c[i], s[i]) = encode_angle(theta);
                w[i] = encode_width(opening);
            }
        }
        GraspMaps::new(n, n, q, c, s, w).unwrap()
    }

    #[test]
    fn a_blob_decodes_to_its_grasp() {
        let m = maps_with_blob(100, 80, 0.4, 45.0);
        let gs = detect_grasps(&m, &PostprocessConfig::default(), 5);
        assert_eq!(gs.len(), 1);
        let g = gs[0];
        assert_eq!((g.x, g.y), (100.0, 80.0));
        assert!((g.angle - 0.4).abs() < 0.02, "{}", g.angle);
        assert!((g.opening - 45.0).abs() < 0.5);
        assert!((g.jaw - g.opening / 2.0).abs() < 1e-9);
        // A wider opening, the same jaws and place; the default is not written.
        let wide = PostprocessConfig { opening_scale: 1.25, ..Default::default() };
        let w = detect_grasps(&m, &wide, 5)[0];
        assert!(
            (w.opening - 1.25 * g.opening).abs() < 1e-9 && w.jaw == g.jaw && (w.x, w.angle) == (g.x, g.angle)
        );
        assert!(!serde_json::to_string(&PostprocessConfig::default()).unwrap().contains("opening_scale"));
        assert!(PostprocessConfig { opening_scale: 0.0, ..wide }.validate().is_err());
    }

    #[test]
    fn peaks_near_border_or_below_threshold_are_dropped() {
        let m = maps_with_blob(12, 100, 0.0, 30.0);
        assert!(detect_grasps(&m, &PostprocessConfig::default(), 5).is_empty());
        let mut m = maps_with_blob(100, 100, 0.0, 30.0);
        m.quality.iter_mut().for_each(|v| *v *= 0.15);
        assert!(detect_grasps(&m, &PostprocessConfig::default(), 5).is_empty());
    }

    #[test]
    fn peaks_are_spaced_and_ordered() {
        let n = 120;
        let mut q = vec![0.0f32; n * n];
        q[50 * n + 50] = 0.9;
        q[50 * n + 60] = 0.8; // 10 px away from a better peak: suppressed
        q[50 * n + 85] = 0.7; // 25 px from the suppressed one: its own local maximum
        q[20 * n + 50] = 0.5; // a plateau of two equal maxima 5 px apart: one is kept
        q[20 * n + 55] = 0.5;
        let p = peak_local_max(&q, n, n, 20, 0.2, 10);
        assert_eq!(p, vec![(50, 50), (85, 50), (50, 20)]);
        let nanmap = vec![f32::NAN; n * n];
        assert!(peak_local_max(&nanmap, n, n, 20, 0.2, 10).is_empty());
    }

    #[test]
    fn max_filter_matches_brute_force() {
        let (w, h, r) = (13, 9, 3);
        let img: Vec<f32> = (0..w * h).map(|i| ((i * 7919) % 31) as f32).collect();
        let fast = max_filter(&img, w, h, r);
        for y in 0..h {
            for x in 0..w {
                let mut m = f32::NEG_INFINITY;
                for yy in y.saturating_sub(r)..=(y + r).min(h - 1) {
                    for xx in x.saturating_sub(r)..=(x + r).min(w - 1) {
                        m = m.max(img[yy * w + xx]);
                    }
                }
                assert_eq!(fast[y * w + x], m);
            }
        }
    }

    #[test]
    fn gaussian_preserves_constants_and_mass() {
        let (w, h) = (30, 20);
        let mut c = vec![3.0f32; w * h];
        let mut s = Vec::new();
        gaussian_blur(&mut c, w, h, 2.0, &mut s);
        assert!(c.iter().all(|v| (v - 3.0).abs() < 1e-5));
        let mut d = vec![0.0f32; w * h];
        d[10 * w + 15] = 1.0;
        gaussian_blur(&mut d, w, h, 1.0, &mut s);
        let sum: f32 = d.iter().sum();
        assert!((sum - 1.0).abs() < 1e-5);
        assert_eq!(gaussian_kernel(2.0).len(), 17);
    }

    #[test]
    fn wrong_map_length_is_an_error() {
        let e = GraspMaps::new(4, 4, vec![0.0; 16], vec![0.0; 16], vec![0.0; 15], vec![0.0; 16]);
        assert!(matches!(e, Err(MapError::WrongLength { map: "sin", len: 15, .. })));
    }
}
