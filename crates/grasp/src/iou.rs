//! Intersection over union of two rotated rectangles.
//!
//! [`iou_exact`] clips one convex quadrilateral by the other (Sutherland–Hodgman) and
//! compares exact areas; it is the default. [`iou_raster`] counts lattice points of both
//! polygons the way the reference Python code does (`skimage.draw.polygon` on a canvas),
//! kept for parity with published numbers. On rectangles larger than a few pixels the
//! two agree closely.

use crate::geometry::{polygon_signed_area, GraspRect, Point};
use crate::raster::convex_spans_unclipped;
use serde::{Deserialize, Serialize};

/// How the metric computes IoU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum IouMode {
    /// Exact polygon intersection (the default).
    #[default]
    Exact,
    /// Lattice-point counting, as the reference Python code.
    Raster,
}

/// IoU in the chosen mode.
pub fn iou(a: &GraspRect, b: &GraspRect, mode: IouMode) -> f64 {
    match mode {
        IouMode::Exact => iou_exact(a, b),
        IouMode::Raster => iou_raster(a, b),
    }
}

fn bbox(p: &[Point; 4]) -> [f64; 4] {
    let mut b = [p[0][0], p[0][1], p[0][0], p[0][1]];
    for q in &p[1..] {
        b[0] = b[0].min(q[0]);
        b[1] = b[1].min(q[1]);
        b[2] = b[2].max(q[0]);
        b[3] = b[3].max(q[1]);
    }
    b
}

/// The corners in a positive (shoelace) orientation.
fn oriented(r: &GraspRect) -> ([Point; 4], f64) {
    let area = r.signed_area();
    if area < 0.0 {
        let c = r.corners;
        ([c[3], c[2], c[1], c[0]], -area)
    } else {
        (r.corners, area)
    }
}

/// Exact IoU of two rectangles by convex polygon clipping; 0 for degenerate or
/// non-finite rectangles.
pub fn iou_exact(a: &GraspRect, b: &GraspRect) -> f64 {
    if !a.is_finite() || !b.is_finite() {
        return 0.0;
    }
    let (ba, bb) = (bbox(&a.corners), bbox(&b.corners));
    if ba[2] <= bb[0] || bb[2] <= ba[0] || ba[3] <= bb[1] || bb[3] <= ba[1] {
        return 0.0;
    }
    let (pa, area_a) = oriented(a);
    let (pb, area_b) = oriented(b);
    if area_a <= 0.0 || area_b <= 0.0 {
        return 0.0;
    }
    // A convex quad clipped by 4 half-planes has at most 8 vertices.
    let mut buf_in = [[0.0; 2]; 12];
    let mut buf_out = [[0.0; 2]; 12];
    buf_in[..4].copy_from_slice(&pa);
    let mut n = 4;
    for i in 0..4 {
        let (e0, e1) = (pb[i], pb[(i + 1) % 4]);
        let (ex, ey) = (e1[0] - e0[0], e1[1] - e0[1]);
        let side = |p: &Point| ex * (p[1] - e0[1]) - ey * (p[0] - e0[0]);
        let mut m = 0;
        for j in 0..n {
            let (cur, nxt) = (buf_in[j], buf_in[(j + 1) % n]);
            let (sc, sn) = (side(&cur), side(&nxt));
            if sc >= 0.0 {
                buf_out[m] = cur;
                m += 1;
            }
            if (sc >= 0.0) != (sn >= 0.0) {
                let t = sc / (sc - sn);
                buf_out[m] = [cur[0] + t * (nxt[0] - cur[0]), cur[1] + t * (nxt[1] - cur[1])];
                m += 1;
            }
        }
        n = m;
        if n < 3 {
            return 0.0;
        }
        std::mem::swap(&mut buf_in, &mut buf_out);
    }
    let inter = polygon_signed_area(&buf_in[..n]).max(0.0);
    let union = area_a + area_b - inter;
    if union <= 0.0 {
        0.0
    } else {
        (inter / union).clamp(0.0, 1.0)
    }
}

/// Rasterised IoU: the number of lattice points inside both rectangles over the number
/// inside either (the reference code's `skimage.draw.polygon` canvas count). Computed
/// row by row from the polygons' spans, so it costs O(rows), not O(area).
pub fn iou_raster(a: &GraspRect, b: &GraspRect) -> f64 {
    if !a.is_finite() || !b.is_finite() {
        return 0.0;
    }
    let sa: Vec<_> = convex_spans_unclipped(&a.corners).collect();
    let sb: Vec<_> = convex_spans_unclipped(&b.corners).collect();
    let count = |s: &[(i64, i64, i64)]| s.iter().map(|&(_, c0, c1)| c1 - c0 + 1).sum::<i64>();
    let (na, nb) = (count(&sa), count(&sb));
    if na + nb == 0 {
        return 0.0;
    }
    let mut inter = 0i64;
    let (mut i, mut j) = (0, 0);
    while i < sa.len() && j < sb.len() {
        let (ra, a0, a1) = sa[i];
        let (rb, b0, b1) = sb[j];
        match ra.cmp(&rb) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                inter += (a1.min(b1) - a0.max(b0) + 1).max(0);
                i += 1;
                j += 1;
            }
        }
    }
    inter as f64 / (na + nb - inter) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Grasp;
    use proptest::prelude::*;

    fn rect(x: f64, y: f64, deg: f64, l: f64, w: f64) -> GraspRect {
        Grasp::new(x, y, deg.to_radians(), l, w).to_rect()
    }

    #[test]
    fn equal_rectangles_have_iou_one() {
        let r = rect(50.0, 60.0, 17.0, 40.0, 20.0);
        assert!((iou_exact(&r, &r) - 1.0).abs() < 1e-12);
        assert!((iou_raster(&r, &r) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn disjoint_rectangles_have_iou_zero() {
        let a = rect(0.0, 0.0, 0.0, 10.0, 10.0);
        let b = rect(100.0, 0.0, 30.0, 10.0, 10.0);
        assert_eq!(iou_exact(&a, &b), 0.0);
        assert_eq!(iou_raster(&a, &b), 0.0);
    }

    #[test]
    fn half_shifted_square_by_hand() {
        // Two 20×20 squares, one shifted by 10: intersection 200, union 600.
        let a = rect(0.0, 0.0, 0.0, 20.0, 20.0);
        let b = rect(10.0, 0.0, 0.0, 20.0, 20.0);
        assert!((iou_exact(&a, &b) - 1.0 / 3.0).abs() < 1e-12);
        // Lattice count: 21×21 each, 11×21 shared → 231 / 651.
        assert!((iou_raster(&a, &b) - 231.0 / 651.0).abs() < 1e-12);
    }

    #[test]
    fn cross_of_two_bars() {
        // A 40×10 bar and the same bar turned 90°: intersection 100, union 700.
        let a = rect(0.0, 0.0, 0.0, 40.0, 10.0);
        let b = rect(0.0, 0.0, 90.0, 40.0, 10.0);
        assert!((iou_exact(&a, &b) - 100.0 / 700.0).abs() < 1e-12);
    }

    #[test]
    fn corner_order_does_not_matter() {
        let a = rect(5.0, 5.0, 33.0, 30.0, 12.0);
        let mut rev = a;
        rev.corners.reverse();
        let b = rect(9.0, 2.0, -10.0, 25.0, 15.0);
        assert!((iou_exact(&a, &b) - iou_exact(&rev, &b)).abs() < 1e-12);
    }

    #[test]
    fn degenerate_and_nan_are_zero() {
        let a = rect(0.0, 0.0, 0.0, 10.0, 0.0);
        let b = rect(0.0, 0.0, 0.0, 10.0, 10.0);
        assert_eq!(iou_exact(&a, &b), 0.0);
        let mut n = b;
        n.corners[0][0] = f64::NAN;
        assert_eq!(iou_exact(&n, &b), 0.0);
        assert_eq!(iou_raster(&n, &b), 0.0);
    }

    fn arb_rect(min_side: f64) -> impl Strategy<Value = GraspRect> {
        (0.0..200.0f64, 0.0..200.0f64, -90.0..90.0f64, min_side..120.0, min_side..80.0)
            .prop_map(|(x, y, t, l, w)| rect(x, y, t, l, w))
    }

    proptest! {
        #[test]
        fn symmetric_and_bounded(a in arb_rect(1.0), b in arb_rect(1.0)) {
            let (ab, ba) = (iou_exact(&a, &b), iou_exact(&b, &a));
            prop_assert!((ab - ba).abs() < 1e-9);
            prop_assert!((0.0..=1.0).contains(&ab));
            let r = iou_raster(&a, &b);
            prop_assert!((0.0..=1.0).contains(&r));
        }

        #[test]
        fn invariant_under_common_motion(a in arb_rect(1.0), b in arb_rect(1.0),
                                          phi in -3.2..3.2f64, tx in -500.0..500.0f64, ty in -500.0..500.0f64) {
            let (s, c) = phi.sin_cos();
            let m = [[c, -s], [s, c]];
            let (a2, b2) = (a.transformed(m, [tx, ty]), b.transformed(m, [tx, ty]));
            prop_assert!((iou_exact(&a, &b) - iou_exact(&a2, &b2)).abs() < 1e-9);
        }

        #[test]
        fn exact_and_raster_agree_on_large_rectangles(
            (a, b) in (arb_rect(10.0), -15.0..15.0f64, -15.0..15.0f64, -20.0..20.0f64, 0.8..1.25f64)
                .prop_map(|(a, dx, dy, dt, s)| {
                    let g = a.to_grasp();
                    let b = Grasp::new(g.x + dx, g.y + dy, g.angle + dt.to_radians(), g.opening * s, g.jaw * s);
                    (a, b.to_rect())
                })) {
            // Counting lattice points misplaces up to about one pixel along each edge, so the
            // two differ by up to ~1 px over the shortest side (300 000 random pairs here:
            // at most 1.13 / side; 0.08 for 10-px jaws). The bound leaves margin over that.
            let (e, r) = (iou_exact(&a, &b), iou_raster(&a, &b));
            let side = [a.opening(), a.jaw(), b.opening(), b.jaw()].into_iter().fold(f64::INFINITY, f64::min);
            prop_assert!((e - r).abs() < 1.5 / side, "exact {e} raster {r}, shortest side {side}");
        }
    }
}
