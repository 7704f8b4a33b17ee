//! Scan conversion of convex polygons onto the pixel grid.
//!
//! A pixel `(col, row)` belongs to a polygon when the lattice point `(x = col, y = row)`
//! lies inside it or on its boundary, the rule of `skimage.draw.polygon` that the
//! reference code draws targets and computes its rasterised IoU with. Both uses here go
//! through [`convex_spans`], so targets and the parity IoU agree.

use crate::geometry::Point;

/// The inclusive column range `[start, end]` a convex polygon covers on lattice row `y`,
/// or `None` when the row misses it.
pub fn convex_row_range(poly: &[Point], y: f64) -> Option<(f64, f64)> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let (ymin, ymax) = if a[1] < b[1] { (a[1], b[1]) } else { (b[1], a[1]) };
        if y < ymin || y > ymax {
            continue;
        }
        if a[1] == b[1] {
            lo = lo.min(a[0].min(b[0]));
            hi = hi.max(a[0].max(b[0]));
        } else {
            let x = a[0] + (y - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            lo = lo.min(x);
            hi = hi.max(x);
        }
    }
    (lo <= hi).then_some((lo, hi))
}

/// Integer pixel spans `(row, col_start, col_end_inclusive)` of a convex polygon, clipped
/// to a `width × height` image (pass `usize::MAX`-like bounds for no clipping through
/// [`convex_spans_unclipped`]).
pub fn convex_spans(poly: &[Point], width: usize, height: usize) -> Vec<(usize, usize, usize)> {
    let mut out = Vec::new();
    if width == 0 || height == 0 {
        return out;
    }
    for (row, c0, c1) in convex_spans_unclipped(poly) {
        if row < 0 || row >= height as i64 {
            continue;
        }
        let c0 = c0.max(0);
        let c1 = c1.min(width as i64 - 1);
        if c0 <= c1 {
            out.push((row as usize, c0 as usize, c1 as usize));
        }
    }
    out
}

/// Integer spans `(row, col_start, col_end_inclusive)` of a convex polygon on the whole
/// lattice (negative rows and columns included).
pub fn convex_spans_unclipped(poly: &[Point]) -> impl Iterator<Item = (i64, i64, i64)> + '_ {
    let (mut ymin, mut ymax) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in poly {
        ymin = ymin.min(p[1]);
        ymax = ymax.max(p[1]);
    }
    let (r0, r1) =
        if ymin.is_finite() && ymax.is_finite() { (ymin.ceil() as i64, ymax.floor() as i64) } else { (1, 0) };
    (r0..=r1).filter_map(move |row| {
        let (lo, hi) = convex_row_range(poly, row as f64)?;
        let (c0, c1) = (lo.ceil() as i64, hi.floor() as i64);
        (c0 <= c1).then_some((row, c0, c1))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_covers_its_lattice_points() {
        let sq = [[1.0, 1.0], [4.0, 1.0], [4.0, 3.0], [1.0, 3.0]];
        let spans = convex_spans(&sq, 10, 10);
        assert_eq!(spans, vec![(1, 1, 4), (2, 1, 4), (3, 1, 4)]);
        let clipped = convex_spans(&sq, 3, 2);
        assert_eq!(clipped, vec![(1, 1, 2)]);
    }

    #[test]
    fn diamond_rows() {
        let d = [[2.0, 0.0], [4.0, 2.0], [2.0, 4.0], [0.0, 2.0]];
        let spans: Vec<_> = convex_spans_unclipped(&d).collect();
        assert_eq!(spans, vec![(0, 2, 2), (1, 1, 3), (2, 0, 4), (3, 1, 3), (4, 2, 2)]);
    }
}
