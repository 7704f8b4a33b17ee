//! From the camera frame to the robot's base frame, and the pre-grasp (approach) pose.
//!
//! A camera pose (hand-eye calibration) is the camera-to-base transform: a point `p_c`
//! in the camera frame (see [`crate::camera`]: x right, y down, z forward) lies at
//! `p_b = R·p_c + t` in the base frame. It is given either as a 4×4 row-major
//! homogeneous matrix or as a position (metres) and a unit quaternion `(x, y, z, w)` —
//! the order of ROS `geometry_msgs/Pose` and of `tf2`. Orientations compose as
//! `q_b = q_R ⊗ q_c` (Hamilton product). The approach pose is the grasp pose moved
//! `distance` metres back along the gripper's approach axis (its z axis), with the same
//! orientation: where a robot goes before it closes in.

use crate::camera::{GraspPose, Intrinsics};
use serde::{Deserialize, Serialize};

/// Largest deviation of `RᵀR` from the identity accepted in a rotation matrix (float32
/// calibration output is orthonormal to ~1e-6).
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-4;
/// Largest deviation of a quaternion's norm from 1 accepted (it is then normalised).
pub const UNIT_TOLERANCE: f64 = 1e-3;
/// Default approach distance, metres.
pub const DEFAULT_APPROACH_M: f64 = 0.10;

/// A camera pose as it is written in a file or a request.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "a 4×4 row-major camera-to-base matrix, or {\"position\": [x, y, z], \"quaternion\": [x, y, z, w]}"
)]
pub enum CameraPose {
    /// 4×4 homogeneous camera-to-base matrix, row-major (`[[r00, r01, r02, tx], …, [0, 0, 0, 1]]`).
    Matrix([[f64; 4]; 4]),
    /// Camera position in the base frame and its orientation.
    PositionQuaternion(PositionQuaternion),
}

/// Position (metres) and unit quaternion (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PositionQuaternion {
    /// Camera origin in the base frame.
    pub position: [f64; 3],
    /// Camera orientation in the base frame, (x, y, z, w).
    pub quaternion: [f64; 4],
}

/// Why a camera pose is not a rigid transform: its part at fault (`matrix[1][2]`,
/// `quaternion`, …) and what is wrong; a request prefixes its own field (`extrinsics.…`).
pub type FrameError = crate::FieldError;

fn bad(field: impl Into<String>, msg: impl Into<String>) -> FrameError {
    crate::FieldError::new(field, msg)
}

/// A checked camera-to-base rigid transform.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Extrinsics {
    /// Rotation, row-major.
    pub rotation: [[f64; 3]; 3],
    /// Translation, metres.
    pub translation: [f64; 3],
}

impl CameraPose {
    /// Checks the pose (finite, a rotation, a homogeneous last row, a unit quaternion)
    /// and returns the transform.
    pub fn to_extrinsics(&self) -> Result<Extrinsics, FrameError> {
        match self {
            CameraPose::Matrix(m) => {
                for (i, row) in m.iter().enumerate() {
                    for (j, v) in row.iter().enumerate() {
                        if !v.is_finite() {
                            return Err(bad(
                                format!("matrix[{i}][{j}]"),
                                format!("{v} is not a finite number"),
                            ));
                        }
                    }
                }
                if m[3] != [0.0, 0.0, 0.0, 1.0] {
                    return Err(bad("matrix[3]", format!("{:?} must be [0, 0, 0, 1]", m[3])));
                }
                let rotation = [0, 1, 2].map(|i| [m[i][0], m[i][1], m[i][2]]);
                check_rotation(&rotation)?;
                Ok(Extrinsics { rotation, translation: [m[0][3], m[1][3], m[2][3]] })
            }
            CameraPose::PositionQuaternion(p) => {
                if let Some(v) = p.position.iter().find(|v| !v.is_finite()) {
                    return Err(bad("position", format!("{v} is not a finite number")));
                }
                let q = p.quaternion;
                let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                if !n.is_finite() || (n - 1.0).abs() > UNIT_TOLERANCE {
                    return Err(bad(
                        "quaternion",
                        format!("{q:?} has norm {n}, not 1: give (x, y, z, w) of a unit quaternion"),
                    ));
                }
                Ok(Extrinsics { rotation: quat_to_matrix(q.map(|v| v / n)), translation: p.position })
            }
        }
    }
}

fn check_rotation(r: &[[f64; 3]; 3]) -> Result<(), FrameError> {
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            if (dot - want).abs() > ORTHONORMAL_TOLERANCE {
                return Err(bad(
                    "matrix",
                    format!("the upper-left 3×3 block is not a rotation (columns {i} · {j} = {dot:.6})"),
                ));
            }
        }
    }
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    if det < 0.0 {
        return Err(bad(
            "matrix",
            "the upper-left 3×3 block is a reflection (determinant −1), not a rotation",
        ));
    }
    Ok(())
}

/// The rotation matrix of a unit quaternion (x, y, z, w).
pub fn quat_to_matrix([x, y, z, w]: [f64; 4]) -> [[f64; 3]; 3] {
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

/// The unit quaternion (x, y, z, w, with w ≥ 0) of a rotation matrix (Shepperd's method).
pub fn matrix_to_quat(r: &[[f64; 3]; 3]) -> [f64; 4] {
    let tr = r[0][0] + r[1][1] + r[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [(r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s, s / 4.0]
    } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
        let s = (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt() * 2.0;
        [s / 4.0, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s, (r[2][1] - r[1][2]) / s]
    } else if r[1][1] > r[2][2] {
        let s = (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt() * 2.0;
        [(r[0][1] + r[1][0]) / s, s / 4.0, (r[1][2] + r[2][1]) / s, (r[0][2] - r[2][0]) / s]
    } else {
        let s = (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt() * 2.0;
        [(r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, s / 4.0, (r[1][0] - r[0][1]) / s]
    };
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
    q.map(|v| sign * v / n)
}

/// Hamilton product `a ⊗ b` of quaternions (x, y, z, w): rotate by `b`, then by `a`.
pub fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let [ax, ay, az, aw] = a;
    let [bx, by, bz, bw] = b;
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

fn mat_vec(r: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
}

impl Extrinsics {
    /// A camera-frame point in the base frame.
    pub fn to_base(&self, p: [f64; 3]) -> [f64; 3] {
        let q = mat_vec(&self.rotation, p);
        [0, 1, 2].map(|i| q[i] + self.translation[i])
    }

    /// A base-frame point in the camera frame.
    pub fn to_camera(&self, p: [f64; 3]) -> [f64; 3] {
        let d = [0, 1, 2].map(|i| p[i] - self.translation[i]);
        let r = &self.rotation;
        [0, 1, 2].map(|i| r[0][i] * d[0] + r[1][i] * d[1] + r[2][i] * d[2])
    }

    /// A camera-frame grasp pose in the base frame (widths unchanged).
    pub fn pose_to_base(&self, pose: &GraspPose) -> GraspPose {
        let q = quat_mul(matrix_to_quat(&self.rotation), pose.orientation);
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        GraspPose { position: self.to_base(pose.position), orientation: q.map(|v| v / n), ..*pose }
    }
}

/// The pose `distance` metres back along its own approach (z) axis.
pub fn approach_pose(pose: &GraspPose, distance: f64) -> GraspPose {
    let z = mat_vec(&quat_to_matrix(pose.orientation), [0.0, 0.0, 1.0]);
    GraspPose { position: [0, 1, 2].map(|i| pose.position[i] - distance * z[i]), ..*pose }
}

impl Intrinsics {
    /// The pixel a camera-frame point (z > 0) projects to.
    pub fn project(&self, p: [f64; 3]) -> [f64; 2] {
        [self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::grasp_pose;
    use crate::Grasp;
    use std::f64::consts::FRAC_PI_2;

    const K: Intrinsics = Intrinsics { fx: 500.0, fy: 500.0, cx: 320.0, cy: 240.0 };

    fn near(a: &[f64], b: &[f64]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
    }

    fn pose(m: [[f64; 4]; 4]) -> Extrinsics {
        CameraPose::Matrix(m).to_extrinsics().unwrap()
    }

    const I4: [[f64; 4]; 4] =
        [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];

    #[test]
    fn the_identity_changes_nothing() {
        let g = grasp_pose(&Grasp::new(420.0, 290.0, 0.3, 60.0, 20.0), 1.0, &K).unwrap();
        let b = pose(I4).pose_to_base(&g);
        assert!(near(&b.position, &g.position) && near(&b.orientation, &g.orientation));
        assert_eq!((b.width_m, b.jaw_m), (g.width_m, g.jaw_m));
    }

    #[test]
    fn a_quarter_turn_about_z_and_a_translation() {
        // Base x = camera y… : R turns camera axes +90° about z; the camera sits at (0.5, 0, 0.8).
        let m = [[0.0, -1.0, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.8], [0.0, 0.0, 0.0, 1.0]];
        let e = pose(m);
        // 100 px right, 50 px down at 1 m: camera (0.2, 0.1, 1.0) → R: (−0.1, 0.2, 1.0) → + t.
        let theta = FRAC_PI_2 / 3.0; // 30°: the camera-frame gripper is turned −30° about z
        let g = grasp_pose(&Grasp::new(420.0, 290.0, theta, 60.0, 20.0), 1.0, &K).unwrap();
        let b = e.pose_to_base(&g);
        assert!(near(&b.position, &[0.4, 0.2, 1.8]), "{:?}", b.position);
        // +90° then −30° about the same axis: +60° about z.
        let h = (FRAC_PI_2 / 1.5) / 2.0;
        assert!(near(&b.orientation, &[0.0, 0.0, h.sin(), h.cos()]), "{:?}", b.orientation);
        // The same transform given as position + quaternion.
        let pq = CameraPose::PositionQuaternion(PositionQuaternion {
            position: [0.5, 0.0, 0.8],
            quaternion: [0.0, 0.0, (FRAC_PI_2 / 2.0).sin(), (FRAC_PI_2 / 2.0).cos()],
        });
        let e2 = pq.to_extrinsics().unwrap();
        assert!(e2.rotation.iter().zip(&e.rotation).all(|(a, b)| near(a, b)));
    }

    #[test]
    fn a_camera_looking_down_gives_an_approach_from_above() {
        // Camera 0.9 m above the base origin's (0.4, 0) looking straight down: camera z = −base z,
        // camera x = base x, camera y = −base y (a half turn about x).
        let m = [[1.0, 0.0, 0.0, 0.4], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.9], [0.0, 0.0, 0.0, 1.0]];
        let e = pose(m);
        let g = grasp_pose(&Grasp::new(320.0, 240.0, 0.0, 50.0, 20.0), 0.5, &K).unwrap();
        let b = e.pose_to_base(&g);
        assert!(near(&b.position, &[0.4, 0.0, 0.4]));
        // The gripper's approach axis points down in the base frame; 10 cm back is above.
        let a = approach_pose(&b, 0.1);
        assert!(near(&a.position, &[0.4, 0.0, 0.5]), "{:?}", a.position);
        assert!(near(&a.orientation, &b.orientation));
        // Approach in the camera frame, then to the base frame: the same pose.
        let a2 = e.pose_to_base(&approach_pose(&g, 0.1));
        assert!(near(&a2.position, &a.position) && near(&a2.orientation, &a.orientation));
    }

    #[test]
    fn base_to_camera_to_pixel_round_trips() {
        let m = [[0.0, -1.0, 0.0, 0.5], [1.0, 0.0, 0.0, 0.1], [0.0, 0.0, 1.0, 0.8], [0.0, 0.0, 0.0, 1.0]];
        let e = pose(m);
        let g = Grasp::new(401.5, 177.25, 0.7, 60.0, 20.0);
        let p = grasp_pose(&g, 0.73, &K).unwrap();
        let base = e.to_base(p.position);
        let uv = K.project(e.to_camera(base));
        assert!(near(&uv, &[401.5, 177.25]), "{uv:?}");
        // Quaternion ↔ matrix both ways.
        let q = matrix_to_quat(&e.rotation);
        let r = quat_to_matrix(q);
        assert!(r.iter().zip(&e.rotation).all(|(a, b)| near(a, b)));
    }

    #[test]
    fn bad_poses_name_the_part() {
        let mut m = I4;
        m[1][2] = f64::NAN;
        assert_eq!(CameraPose::Matrix(m).to_extrinsics().unwrap_err().field, "matrix[1][2]");
        let mut m = I4;
        m[3] = [0.0, 0.0, 1.0, 1.0];
        assert_eq!(CameraPose::Matrix(m).to_extrinsics().unwrap_err().field, "matrix[3]");
        let mut m = I4;
        m[0][0] = 2.0;
        assert!(CameraPose::Matrix(m).to_extrinsics().unwrap_err().msg.contains("not a rotation"));
        let mut m = I4;
        m[2][2] = -1.0;
        assert!(CameraPose::Matrix(m).to_extrinsics().unwrap_err().msg.contains("reflection"));
        let q = CameraPose::PositionQuaternion(PositionQuaternion {
            position: [0.0; 3],
            quaternion: [0.0, 0.0, 90.0, 1.0],
        });
        let e = q.to_extrinsics().unwrap_err();
        assert!(e.field == "quaternion" && e.msg.contains("unit"), "{e}");
    }
}
