//! From a planar grasp in pixels to a 6-DoF grasp pose in the camera frame, for robots.
//!
//! Camera frame: the pinhole convention of ROS / OpenCV — x right, y down, z forward
//! along the optical axis, metres. A pixel (u, v) at depth z back-projects to
//! `((u − cx)·z / fx, (v − cy)·z / fy, z)`. The gripper frame has its z axis along the
//! approach direction, here the camera's z (a top-down grasp), and its x axis along the
//! opening (finger-to-finger) direction. The image angle θ is counter-clockwise on
//! screen (y down), so the opening direction in the camera frame is (cos θ, −sin θ, 0)
//! and the gripper frame is the camera frame turned by −θ about z: the quaternion
//! `(x, y, z, w) = (0, 0, −sin(θ/2), cos(θ/2))`. Widths convert along their own image
//! direction: `L_m = L_px · z · √((cos θ / fx)² + (sin θ / fy)²)`.
//!
//! The grasp's depth is the median of the valid depths in a small window around its
//! centre (holes are NaN and skipped), so one missing pixel does not lose the grasp.

use crate::Grasp;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Pinhole intrinsics in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    /// Focal length along x.
    pub fx: f64,
    /// Focal length along y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
}

/// Why a pose cannot be made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CameraError {
    /// Intrinsics that are not finite, or focal lengths that are not positive
    /// (`intrinsics.fx`: …).
    #[error(transparent)]
    BadIntrinsics(#[from] crate::FieldError),
    /// No valid depth near the grasp centre.
    #[error("no valid depth within {radius} px of ({x:.1}, {y:.1})")]
    NoDepth {
        /// Centre x.
        x: f64,
        /// Centre y.
        y: f64,
        /// Search radius.
        radius: usize,
    },
}

impl Intrinsics {
    /// Checks that every value is finite and the focal lengths are positive.
    pub fn validate(&self) -> Result<(), crate::FieldError> {
        for (field, value, positive) in
            [("fx", self.fx, true), ("fy", self.fy, true), ("cx", self.cx, false), ("cy", self.cy, false)]
        {
            if !value.is_finite() || (positive && value <= 0.0) {
                let need = if positive { "a positive number" } else { "a finite number" };
                return Err(crate::FieldError::new(
                    format!("intrinsics.{field}"),
                    format!("{value} must be {need}"),
                ));
            }
        }
        Ok(())
    }

    /// Back-projects pixel (u, v) at depth z (metres).
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        [(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z]
    }

    /// Metres spanned by `px` pixels along image direction θ at depth z.
    pub fn length_m(&self, px: f64, theta: f64, z: f64) -> f64 {
        px * z * ((theta.cos() / self.fx).powi(2) + (theta.sin() / self.fy).powi(2)).sqrt()
    }
}

/// A grasp pose in the camera frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GraspPose {
    /// Grasp centre on the surface, metres (`position_m`; `position` still reads).
    #[serde(rename = "position_m", alias = "position")]
    pub position: [f64; 3],
    /// Gripper orientation as a unit quaternion (x, y, z, w); gripper z = approach
    /// (camera z), gripper x = opening direction.
    pub orientation: [f64; 4],
    /// Opening width, metres.
    pub width_m: f64,
    /// Jaw (finger) size, metres.
    pub jaw_m: f64,
}

/// Pixels searched around the centre for a valid depth.
pub const DEPTH_WINDOW: usize = 2;

/// The median valid depth in the (2r+1)² window around (x, y) of a `width × height`
/// depth image (metres, NaN or ≤ 0 = hole).
pub fn depth_at(depth: &[f32], width: usize, height: usize, x: f64, y: f64, r: usize) -> Option<f64> {
    if !(x.is_finite() && y.is_finite()) {
        return None;
    }
    let (cx, cy) = (x.round() as i64, y.round() as i64);
    let mut vals: Vec<f64> = Vec::new();
    for yy in cy - r as i64..=cy + r as i64 {
        for xx in cx - r as i64..=cx + r as i64 {
            if xx < 0 || yy < 0 || xx >= width as i64 || yy >= height as i64 {
                continue;
            }
            let d = depth[yy as usize * width + xx as usize];
            if d.is_finite() && d > 0.0 {
                vals.push(d as f64);
            }
        }
    }
    if vals.is_empty() {
        return None;
    }
    vals.sort_by(f64::total_cmp);
    Some(vals[vals.len() / 2])
}

/// The camera-frame pose of grasp `g` (source pixels) whose centre lies at depth `z`.
pub fn grasp_pose(g: &Grasp, z: f64, k: &Intrinsics) -> Result<GraspPose, CameraError> {
    k.validate()?;
    let position = k.back_project(g.x, g.y, z);
    let half = -g.angle / 2.0;
    let orientation = [0.0, 0.0, half.sin(), half.cos()];
    Ok(GraspPose {
        position,
        orientation,
        width_m: k.length_m(g.opening, g.angle, z),
        jaw_m: k.length_m(g.jaw, g.angle + std::f64::consts::FRAC_PI_2, z),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    const K: Intrinsics = Intrinsics { fx: 500.0, fy: 500.0, cx: 320.0, cy: 240.0 };

    fn near(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn a_grasp_at_the_principal_point_at_half_a_metre() {
        let p = grasp_pose(&Grasp::new(320.0, 240.0, 0.0, 100.0, 50.0), 0.5, &K).unwrap();
        assert_eq!(p.position, [0.0, 0.0, 0.5]);
        assert_eq!(p.orientation, [0.0, 0.0, 0.0, 1.0]);
        // 100 px at 0.5 m with f = 500 px: 0.1 m; the 50 px jaw: 0.05 m.
        assert!(near(p.width_m, 0.1) && near(p.jaw_m, 0.05));
    }

    #[test]
    fn off_centre_and_rotated_grasps() {
        // 100 px right and 50 px down at 1 m: (0.2, 0.1, 1.0).
        let theta = FRAC_PI_2 / 1.5; // 60°, counter-clockwise on screen
        let p = grasp_pose(&Grasp::new(420.0, 290.0, theta, 60.0, 20.0), 1.0, &K).unwrap();
        assert!(near(p.position[0], 0.2) && near(p.position[1], 0.1) && near(p.position[2], 1.0));
        // A −60° turn about the camera z axis: (0, 0, −sin 30°, cos 30°).
        assert!(near(p.orientation[2], -0.5) && near(p.orientation[3], 3f64.sqrt() / 2.0));
        // It takes the camera x axis to the opening direction (cos θ, −sin θ, 0) (y down).
        let [_, _, qz, qw] = p.orientation;
        let x_axis = [1.0 - 2.0 * qz * qz, 2.0 * qz * qw, 0.0];
        assert!(near(x_axis[0], theta.cos()) && near(x_axis[1], -theta.sin()));
        let n: f64 = p.orientation.iter().map(|v| v * v).sum();
        assert!(near(n, 1.0));
        // Width conversion uses fy along a vertical opening.
        let k2 = Intrinsics { fy: 1000.0, ..K };
        let q = grasp_pose(&Grasp::new(320.0, 240.0, FRAC_PI_2, 100.0, 10.0), 0.5, &k2).unwrap();
        assert!(near(q.width_m, 0.05) && near(q.jaw_m, 0.01));
    }

    #[test]
    fn bad_intrinsics_and_holes_are_named() {
        let bad = Intrinsics { fx: 0.0, ..K };
        let e = grasp_pose(&Grasp::new(1.0, 1.0, 0.0, 1.0, 1.0), 1.0, &bad).unwrap_err().to_string();
        assert!(e.contains("fx") && e.contains("positive"), "{e}");
        let nan = Intrinsics { cy: f64::NAN, ..K };
        assert!(nan.validate().unwrap_err().to_string().contains("cy"));
        let mut d = vec![f32::NAN; 25];
        assert_eq!(depth_at(&d, 5, 5, 2.0, 2.0, 1), None);
        d[2 * 5 + 3] = 0.7;
        d[2 * 5 + 1] = 0.5;
        d[3 * 5 + 2] = 0.9;
        assert_eq!(depth_at(&d, 5, 5, 2.0, 2.0, 1), Some(0.699999988079071));
        assert_eq!(depth_at(&d, 5, 5, f64::NAN, 2.0, 1), None);
    }
}
