//! Training targets (SPEC §3): from zeros, each rectangle's middle third along the
//! opening axis (same centre and angle, `L/3` long, full jaw size) is filled with
//! quality 1, angle θ and width L; later rectangles overwrite earlier ones. The maps
//! the network regresses are quality, cos 2θ, sin 2θ and width/150 clipped to `[0, 1]`,
//! encoded by `gtpcl_grasp::encoding`, the same module the decoder uses. Outside every
//! rectangle the angle is 0, so cos 2θ = 1 there, as in the reference code.

use gtpcl_grasp::encoding::{encode_angle, encode_width, TARGET_OPENING_FRACTION};
use gtpcl_grasp::raster::convex_spans;
use gtpcl_grasp::GraspRect;

/// The four target maps of one view, row-major `size × size` each.
#[derive(Debug, Clone, PartialEq)]
pub struct Targets {
    /// Side in pixels.
    pub size: usize,
    /// 1 inside a rectangle's middle third, else 0.
    pub quality: Vec<f32>,
    /// cos 2θ.
    pub cos: Vec<f32>,
    /// sin 2θ.
    pub sin: Vec<f32>,
    /// Opening / 150, clipped to `[0, 1]`.
    pub width: Vec<f32>,
}

/// Draws the targets of `rects` (view coordinates) on a `size²` grid.
pub fn make_targets(rects: &[GraspRect], size: usize) -> Targets {
    let n = size * size;
    let mut quality = vec![0.0f32; n];
    let mut angle = vec![0.0f32; n];
    let mut opening = vec![0.0f32; n];
    for r in rects {
        let g = r.to_grasp();
        let compact = g.with_opening_scaled(TARGET_OPENING_FRACTION).to_rect();
        for (row, c0, c1) in convex_spans(&compact.corners, size, size) {
            let span = row * size + c0..=row * size + c1;
            quality[span.clone()].fill(1.0);
            angle[span.clone()].fill(g.angle as f32);
            opening[span].fill(g.opening as f32);
        }
    }
    let (cos, sin): (Vec<f32>, Vec<f32>) = angle.iter().map(|&a| encode_angle(a)).unzip();
    let width = opening.into_iter().map(encode_width).collect();
    Targets { size, quality, cos, sin, width }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gtpcl_grasp::postprocess::{detect_grasps, PostprocessConfig};
    use gtpcl_grasp::{angle_difference, Grasp, GraspMaps};

    #[test]
    fn middle_third_is_filled() {
        let g = Grasp::new(50.0, 50.0, 0.0, 60.0, 10.0);
        let t = make_targets(&[g.to_rect()], 100);
        // Middle third: x in [40, 60], y in [45, 55].
        assert_eq!(t.quality[50 * 100 + 40], 1.0);
        assert_eq!(t.quality[50 * 100 + 60], 1.0);
        assert_eq!(t.quality[50 * 100 + 61], 0.0);
        assert_eq!(t.quality[50 * 100 + 30], 0.0);
        assert_eq!(t.quality[45 * 100 + 50], 1.0);
        assert_eq!(t.quality[44 * 100 + 50], 0.0);
        assert_eq!(t.width[50 * 100 + 50], 60.0 / 150.0);
        assert_eq!(t.cos[0], 1.0, "background angle 0 → cos 1");
        let filled: f32 = t.quality.iter().sum();
        assert_eq!(filled, 21.0 * 11.0);
    }

    #[test]
    fn later_rectangles_overwrite() {
        let a = Grasp::new(50.0, 50.0, 0.0, 60.0, 10.0).to_rect();
        let b = Grasp::new(50.0, 50.0, 0.5, 30.0, 10.0).to_rect();
        let t = make_targets(&[a, b], 100);
        let (c, s) = encode_angle(0.5);
        assert_eq!((t.cos[5050], t.sin[5050]), (c, s));
        assert_eq!(t.width[5050], 30.0 / 150.0);
    }

    #[test]
    fn targets_decode_to_their_grasp() {
        let g = Grasp::new(110.0, 90.0, -0.6, 66.0, 24.0);
        let t = make_targets(&[g.to_rect()], 224);
        let maps = GraspMaps::new(224, 224, t.quality, t.cos, t.sin, t.width).unwrap();
        let found = detect_grasps(&maps, &PostprocessConfig::default(), 1);
        let p = found[0];
        assert!((p.x - 110.0).abs() <= 1.0 && (p.y - 90.0).abs() <= 1.0, "{p:?}");
        assert!(angle_difference(p.angle, -0.6) < 0.02);
        assert!((p.opening - 66.0).abs() < 1.0);
    }
}
