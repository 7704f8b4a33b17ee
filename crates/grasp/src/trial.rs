//! The simulated grasp trial: does a parallel-jaw grasp hold, judged from the scene's
//! exact geometry rather than by rectangle overlap?
//!
//! A grasp (centre, angle, opening L, jaw size W, in image pixels) succeeds when
//! 1. its opening is within the gripper's range;
//! 2. the closing segment crosses an object (the target);
//! 3. both finger pads (finger thickness × W, just outside the opening) land clear of
//!    everything taller than the approach height, which is the target's top minus the
//!    grasp depth (so fingers reach down beside the object, and may stand on the floor of
//!    a mug or inside a ring);
//! 4. closing, each finger's face first touches the target (not a neighbour) before
//!    reaching the centre;
//! 5. at both contacts the surface normal lies within the friction cone
//!    (angle to the closing direction ≤ atan μ).
//!
//! Contacts and normals come from the analytic signed distances of the parts; pad
//! clearance from the rendered height map, as a sensor would see it.

use crate::shape::Object;
use crate::Grasp;
use serde::{Deserialize, Serialize};

/// The parallel-jaw gripper and the physics of a trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gripper {
    /// Largest opening, mm (85, a Robotiq 2F-85).
    pub max_opening_mm: f64,
    /// Smallest opening, mm.
    pub min_opening_mm: f64,
    /// Finger thickness along the closing direction, mm.
    pub finger_thickness_mm: f64,
    /// How far below the target's top the fingertips reach, mm.
    pub grasp_depth_mm: f64,
    /// Fingertips stay at least this high above the table, mm.
    pub min_finger_height_mm: f64,
    /// Coulomb friction coefficient μ.
    pub friction: f64,
    /// Free space left on each side of the object when labels are made, mm.
    pub label_clearance_mm: f64,
}

impl Default for Gripper {
    fn default() -> Self {
        Gripper {
            max_opening_mm: 85.0,
            min_opening_mm: 4.0,
            finger_thickness_mm: 8.0,
            grasp_depth_mm: 15.0,
            min_finger_height_mm: 3.0,
            friction: 0.5,
            label_clearance_mm: 5.0,
        }
    }
}

/// Why a trial failed, or that it succeeded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "verdict", rename_all = "kebab-case")]
pub enum Verdict {
    /// The grasp holds the object.
    Success {
        /// The object held.
        object: usize,
    },
    /// The opening is beyond the gripper's range.
    OpeningOutOfRange {
        /// Requested opening, mm.
        opening_mm: f64,
    },
    /// The closing segment crosses no object.
    NoObject,
    /// A finger pad would land on something (the target or a neighbour), or outside the
    /// image.
    FingerCollision {
        /// 1 or 2.
        finger: u8,
    },
    /// A finger first touches another object than the target.
    NeighbourContact {
        /// 1 or 2.
        finger: u8,
        /// The object touched.
        object: usize,
    },
    /// A finger closes to the centre without touching the target.
    NoContact {
        /// 1 or 2.
        finger: u8,
    },
    /// A contact normal lies outside the friction cone.
    Slip {
        /// 1 or 2.
        finger: u8,
        /// Angle between the normal and the closing direction, degrees.
        angle_deg: f64,
    },
}

impl Verdict {
    /// Whether the grasp held.
    pub fn success(&self) -> bool {
        matches!(self, Verdict::Success { .. })
    }

    /// A word for captions and tables: `held`, `range`, `no object`, `finger`,
    /// `neighbour`, `no contact` or `slip`.
    pub fn word(&self) -> &'static str {
        match self {
            Verdict::Success { .. } => "held",
            Verdict::OpeningOutOfRange { .. } => "range",
            Verdict::NoObject => "no object",
            Verdict::FingerCollision { .. } => "finger",
            Verdict::NeighbourContact { .. } => "neighbour",
            Verdict::NoContact { .. } => "no contact",
            Verdict::Slip { .. } => "slip",
        }
    }
}

/// What a trial needs of a scene: its objects, scale and rendered height map.
#[derive(Debug, Clone)]
pub struct TrialScene<'a> {
    /// Objects.
    pub objects: &'a [Object],
    /// Millimetres per pixel.
    pub mm_per_px: f64,
    /// Height map (mm above the table), row-major `width × height`.
    pub heights: &'a [f32],
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

impl TrialScene<'_> {
    fn height(&self, x: f64, y: f64) -> Option<f32> {
        if x < 0.0 || y < 0.0 {
            return None;
        }
        let (xi, yi) = (x.round() as usize, y.round() as usize);
        (xi < self.width && yi < self.height).then(|| self.heights[yi * self.width + xi])
    }

    /// The approach height for a target object, mm.
    pub fn approach_height(&self, target: &Object, g: &Gripper) -> f64 {
        let top = target.top_mm();
        let z = (top - g.grasp_depth_mm).max(g.min_finger_height_mm);
        if z >= top {
            top * 0.5
        } else {
            z
        }
    }

    /// The object whose footprint the closing segment meets nearest the centre.
    fn target(&self, c: [f64; 2], u: [f64; 2], half: f64) -> Option<usize> {
        let step = 0.5;
        let n = (half / step).ceil() as usize;
        for i in 0..=n {
            let d = i as f64 * step;
            for s in [1.0, -1.0] {
                let p = [c[0] + s * d * u[0], c[1] + s * d * u[1]];
                // The tallest object there wins (it occludes the rest).
                let best = self
                    .objects
                    .iter()
                    .filter_map(|o| o.height_at(p).map(|h| (h, o.id)))
                    .max_by(|a, b| a.0.total_cmp(&b.0));
                if let Some((_, id)) = best {
                    return Some(id);
                }
            }
        }
        None
    }

    /// Signed distance at `p` to everything taller than `z`, and the object it belongs to.
    fn sdf_above(&self, p: [f64; 2], z: f64) -> (f64, usize) {
        let mut best = (f64::INFINITY, usize::MAX);
        for o in self.objects {
            let d = o.sdf_above(p, z);
            if d < best.0 {
                best = (d, o.id);
            }
        }
        best
    }

    /// Runs the trial.
    pub fn trial(&self, grasp: &Grasp, g: &Gripper) -> Verdict {
        let opening_mm = grasp.opening * self.mm_per_px;
        let in_range = (g.min_opening_mm..=g.max_opening_mm).contains(&opening_mm);
        if !in_range || grasp.jaw.is_nan() || grasp.jaw <= 0.0 {
            return Verdict::OpeningOutOfRange { opening_mm };
        }
        let (sin, cos) = grasp.angle.sin_cos();
        let u = [cos, -sin];
        let nrm = [sin, cos];
        let c = [grasp.x, grasp.y];
        let half = grasp.opening / 2.0;
        let Some(target) = self.target(c, u, half) else {
            return Verdict::NoObject;
        };
        let tobj = &self.objects[target];
        let z = self.approach_height(tobj, g) as f32;
        let thick = g.finger_thickness_mm / self.mm_per_px;
        // 3. Pads clear.
        for (finger, s) in [(1u8, -1.0), (2u8, 1.0)] {
            let mut a = half;
            while a <= half + thick + 1e-9 {
                let mut b = -grasp.jaw / 2.0;
                while b <= grasp.jaw / 2.0 + 1e-9 {
                    let p = [c[0] + s * a * u[0] + b * nrm[0], c[1] + s * a * u[1] + b * nrm[1]];
                    match self.height(p[0], p[1]) {
                        Some(h) if h <= z => {}
                        _ => return Verdict::FingerCollision { finger },
                    }
                    b += 1.0;
                }
                a += 1.0;
            }
        }
        // 4. Close each finger along lines across its face; the first touch counts.
        let z = z as f64;
        let lanes = 5;
        for (finger, s) in [(1u8, -1.0f64), (2u8, 1.0f64)] {
            let mut first: Option<(f64, [f64; 2], usize)> = None;
            for lane in 0..lanes {
                let b = (lane as f64 / (lanes - 1) as f64 - 0.5) * grasp.jaw * 0.9;
                let mut a = half;
                while a > 0.0 {
                    let p = [c[0] + s * a * u[0] + b * nrm[0], c[1] + s * a * u[1] + b * nrm[1]];
                    let (d, obj) = self.sdf_above(p, z);
                    if d <= 0.05 {
                        if first.is_none_or(|f| a > f.0) {
                            first = Some((a, p, obj));
                        }
                        break;
                    }
                    a -= (0.9 * d).clamp(0.25, 8.0);
                }
            }
            match first {
                None => return Verdict::NoContact { finger },
                Some((_, _, obj)) if obj != target => {
                    return Verdict::NeighbourContact { finger, object: obj }
                }
                Some((_, p, _)) => {
                    // 5. Friction cone: the outward normal should face the finger.
                    let h = 0.5;
                    let gx = tobj.sdf_above([p[0] + h, p[1]], z) - tobj.sdf_above([p[0] - h, p[1]], z);
                    let gy = tobj.sdf_above([p[0], p[1] + h], z) - tobj.sdf_above([p[0], p[1] - h], z);
                    let gl = gx.hypot(gy);
                    let cosang = if gl > 0.0 { (gx * s * u[0] + gy * s * u[1]) / gl } else { 0.0 };
                    let angle_deg = cosang.clamp(-1.0, 1.0).acos().to_degrees();
                    if angle_deg > g.friction.atan().to_degrees() {
                        return Verdict::Slip { finger, angle_deg };
                    }
                }
            }
        }
        Verdict::Success { object: target }
    }
}
