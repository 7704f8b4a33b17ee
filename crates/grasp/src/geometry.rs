//! Grasps, rectangles and angles (SPEC §1).
//!
//! Image coordinates: x is the column, y the row, y points down. A grasp angle θ is
//! measured counter-clockwise *as seen on screen*: the opening axis is
//! `(cos θ, −sin θ)` in image coordinates, i.e. `θ = atan2(−dy, dx)`. θ and θ + π are
//! the same grasp; angles are kept in `[−π/2, π/2)`.

use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};

/// A point in image coordinates (x = column, y = row, both in pixels).
pub type Point = [f64; 2];

/// Wraps an angle into `[−π/2, π/2)`, the range of a parallel-jaw grasp angle.
pub fn normalize_angle(theta: f64) -> f64 {
    let a = (theta + FRAC_PI_2).rem_euclid(PI) - FRAC_PI_2;
    // rem_euclid can return exactly PI for tiny negative inputs through rounding.
    if a >= FRAC_PI_2 {
        a - PI
    } else {
        a
    }
}

/// Smallest difference between two grasp angles, in `[0, π/2]`:
/// `|((θ1 − θ2 + π/2) mod π) − π/2|`.
pub fn angle_difference(a: f64, b: f64) -> f64 {
    ((a - b + FRAC_PI_2).rem_euclid(PI) - FRAC_PI_2).abs()
}

/// One planar grasp: centre, angle, opening length, jaw size and quality. In JSON its
/// fields carry their units (`x_px`, `y_px`, `angle_rad`, `opening_px`, `jaw_px`, `quality`)
/// everywhere — `predict`, the service, `eval --predictions`, Python — and the older
/// names without units (`x`, `angle`, …) still read.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Grasp {
    /// Centre column (px).
    #[serde(rename = "x_px", alias = "x")]
    pub x: f64,
    /// Centre row (px).
    #[serde(rename = "y_px", alias = "y")]
    pub y: f64,
    /// Angle of the opening axis in radians, `[−π/2, π/2)`, counter-clockwise on screen.
    #[serde(rename = "angle_rad", alias = "angle")]
    pub angle: f64,
    /// Opening length L: distance between the fingers (px).
    #[serde(rename = "opening_px", alias = "opening")]
    pub opening: f64,
    /// Jaw size W: the finger width across the opening axis (px).
    #[serde(rename = "jaw_px", alias = "jaw")]
    pub jaw: f64,
    /// Quality in `[0, 1]` (1 for ground truth).
    pub quality: f64,
}

impl Grasp {
    /// A grasp with quality 1 (a ground-truth label).
    pub fn new(x: f64, y: f64, angle: f64, opening: f64, jaw: f64) -> Self {
        Grasp { x, y, angle: normalize_angle(angle), opening, jaw, quality: 1.0 }
    }

    /// Unit vector of the opening axis in image coordinates: `(cos θ, −sin θ)`.
    pub fn axis(&self) -> Point {
        [self.angle.cos(), -self.angle.sin()]
    }

    /// The four corners; the first edge (p0→p1) is the opening axis (SPEC §1):
    /// `E1,E2 = c ∓ (L/2)(cos θ, −sin θ)`, corners `E ∓ (W/2)(sin θ, cos θ)`.
    pub fn to_rect(&self) -> GraspRect {
        let (s, c) = self.angle.sin_cos();
        let (hx, hy) = (0.5 * self.opening * c, -0.5 * self.opening * s);
        let (nx, ny) = (0.5 * self.jaw * s, 0.5 * self.jaw * c);
        let e1 = [self.x - hx, self.y - hy];
        let e2 = [self.x + hx, self.y + hy];
        GraspRect {
            corners: [
                [e1[0] - nx, e1[1] - ny],
                [e2[0] - nx, e2[1] - ny],
                [e2[0] + nx, e2[1] + ny],
                [e1[0] + nx, e1[1] + ny],
            ],
        }
    }

    /// The same grasp with the opening scaled by `factor` (jaw size kept): the
    /// "compact" middle part that targets are drawn from uses `factor = 1/3`.
    pub fn with_opening_scaled(&self, factor: f64) -> Grasp {
        Grasp { opening: self.opening * factor, ..*self }
    }

    /// The same grasp with its opening at most `max` (jaw size kept): what a gripper asked
    /// to open wider than its range does.
    pub fn with_opening_at_most(&self, max: f64) -> Grasp {
        Grasp { opening: self.opening.min(max), ..*self }
    }
}

/// Refuses a gripper's widest opening (`max_opening_mm`) that is not a positive number of
/// millimetres: the one check of `eval --max-opening-mm`, `predict` and the service.
pub fn check_max_opening_mm(mm: f64) -> Result<(), crate::FieldError> {
    if mm.is_finite() && mm > 0.0 {
        Ok(())
    } else {
        Err(crate::FieldError::new("max_opening_mm", format!("{mm} mm is not a positive width")))
    }
}

/// A grasp rectangle given by its four corners, p0→p1 along the opening axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GraspRect {
    /// Corners in order around the rectangle.
    pub corners: [Point; 4],
}

impl GraspRect {
    /// Centre: the mean of the corners.
    pub fn center(&self) -> Point {
        let mut c = [0.0, 0.0];
        for p in &self.corners {
            c[0] += p[0] * 0.25;
            c[1] += p[1] * 0.25;
        }
        c
    }

    /// Angle of the first edge, `atan2(−dy, dx)`, wrapped into `[−π/2, π/2)`.
    pub fn angle(&self) -> f64 {
        let [p0, p1, ..] = self.corners;
        normalize_angle((-(p1[1] - p0[1])).atan2(p1[0] - p0[0]))
    }

    /// Opening length: the length of the first edge.
    pub fn opening(&self) -> f64 {
        let [p0, p1, ..] = self.corners;
        (p1[0] - p0[0]).hypot(p1[1] - p0[1])
    }

    /// Jaw size: the length of the second edge.
    pub fn jaw(&self) -> f64 {
        let [_, p1, p2, _] = self.corners;
        (p2[0] - p1[0]).hypot(p2[1] - p1[1])
    }

    /// The grasp this rectangle describes (quality 1).
    pub fn to_grasp(&self) -> Grasp {
        let c = self.center();
        Grasp::new(c[0], c[1], self.angle(), self.opening(), self.jaw())
    }

    /// Signed area by the shoelace formula (positive when the corners run
    /// counter-clockwise in a y-up frame, i.e. clockwise on screen).
    pub fn signed_area(&self) -> f64 {
        polygon_signed_area(&self.corners)
    }

    /// Whether every coordinate is finite.
    pub fn is_finite(&self) -> bool {
        self.corners.iter().flatten().all(|v| v.is_finite())
    }

    /// The rectangle with every corner mapped by the affine map
    /// `p ↦ A·p + b` (`a` row-major 2×2).
    pub fn transformed(&self, a: [[f64; 2]; 2], b: Point) -> GraspRect {
        let mut corners = self.corners;
        for p in &mut corners {
            *p = [a[0][0] * p[0] + a[0][1] * p[1] + b[0], a[1][0] * p[0] + a[1][1] * p[1] + b[1]];
        }
        GraspRect { corners }
    }
}

/// Shoelace signed area of a polygon.
pub(crate) fn polygon_signed_area(pts: &[Point]) -> f64 {
    let n = pts.len();
    let mut s = 0.0;
    for i in 0..n {
        let (a, b) = (pts[i], pts[(i + 1) % n]);
        s += a[0] * b[1] - b[0] * a[1];
    }
    0.5 * s
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_grasp_writes_its_units_in_its_names_and_reads_the_old_names() {
        let g = Grasp { quality: 0.5, ..Grasp::new(1.0, 2.0, 0.25, 30.0, 10.0) };
        let v = serde_json::to_value(g).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"x_px": 1.0, "y_px": 2.0, "angle_rad": 0.25, "opening_px": 30.0, "jaw_px": 10.0, "quality": 0.5})
        );
        let old = r#"{"x": 1.0, "y": 2.0, "angle": 0.25, "opening": 30.0, "jaw": 10.0, "quality": 0.5}"#;
        assert_eq!(serde_json::from_str::<Grasp>(old).unwrap(), g);
        assert_eq!(serde_json::from_value::<Grasp>(v).unwrap(), g);
    }

    #[test]
    fn axis_aligned_rectangle_by_hand() {
        // θ = 0: opening along +x, 40 px long, jaw 20 px, centred at (100, 50).
        let r = Grasp::new(100.0, 50.0, 0.0, 40.0, 20.0).to_rect();
        assert_eq!(r.corners, [[80.0, 40.0], [120.0, 40.0], [120.0, 60.0], [80.0, 60.0]]);
    }

    #[test]
    fn counter_clockwise_on_screen() {
        // θ = +90°: the opening axis points up on screen, i.e. towards smaller y.
        let g = Grasp::new(0.0, 0.0, std::f64::consts::FRAC_PI_2, 10.0, 2.0);
        assert!((g.angle + FRAC_PI_2).abs() < 1e-12, "90° wraps to −90°");
        let r = Grasp::new(0.0, 0.0, 0.5, 10.0, 2.0).to_rect();
        let [p0, p1, ..] = r.corners;
        assert!(p1[1] < p0[1], "a positive angle climbs on screen");
    }

    #[test]
    fn angle_difference_by_hand() {
        let d = |a: f64, b: f64| angle_difference(a.to_radians(), b.to_radians()).to_degrees();
        assert!((d(10.0, -10.0) - 20.0).abs() < 1e-9);
        assert!((d(85.0, -85.0) - 10.0).abs() < 1e-9, "wraps through ±90°");
        assert!(d(30.0, 210.0) < 1e-9, "θ and θ+π are the same grasp");
        assert!((d(0.0, 90.0) - 90.0).abs() < 1e-9);
    }

    proptest! {
        #[test]
        fn round_trip_is_exact(x in -500.0..500.0f64, y in -500.0..500.0f64,
                               t in -1.5..1.5f64, l in 1.0..300.0f64, w in 1.0..150.0f64) {
            let g = Grasp::new(x, y, t, l, w);
            let back = g.to_rect().to_grasp();
            prop_assert!((back.x - x).abs() < 1e-4);
            prop_assert!((back.y - y).abs() < 1e-4);
            prop_assert!(angle_difference(back.angle, g.angle) < 1e-4);
            prop_assert!((back.opening - l).abs() < 1e-4);
            prop_assert!((back.jaw - w).abs() < 1e-4);
        }

        #[test]
        fn normalized_angles_stay_in_range(t in -100.0..100.0f64) {
            let a = normalize_angle(t);
            prop_assert!((-FRAC_PI_2..FRAC_PI_2).contains(&a));
            prop_assert!(angle_difference(a, t) < 1e-9);
        }
    }
}
