//! Object geometry of the synthetic scenes: 2D primitives with signed distances, placed
//! in a scene frame, each with a height above the table. An object is a union of parts
//! (a mug is a tall annulus wall, a low floor disc and a handle ring), so its top-down
//! height profile can have steps, and the grasp trial can ask which parts stand taller
//! than the fingers' approach height.
//!
//! Units: scene coordinates are image pixels (x = column, y = row); heights are
//! millimetres above the table.

use serde::{Deserialize, Serialize};

/// A 2D primitive in its local frame (centred at the origin).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Primitive {
    /// Disc of radius `r`.
    Circle {
        /// Radius.
        r: f64,
    },
    /// Ellipse with half-axes `a` (local x) and `b` (local y).
    Ellipse {
        /// Half-axis along x.
        a: f64,
        /// Half-axis along y.
        b: f64,
    },
    /// Rectangle of half-sizes `hx`, `hy` with corners rounded by `round`.
    Rect {
        /// Half-size along x.
        hx: f64,
        /// Half-size along y.
        hy: f64,
        /// Corner radius (≤ min(hx, hy)).
        round: f64,
    },
    /// Ring between radii `r_in` and `r_out`.
    Annulus {
        /// Outer radius.
        r_out: f64,
        /// Inner radius.
        r_in: f64,
    },
}

impl Primitive {
    /// Signed distance (negative inside) at local point `p`. Exact for circles,
    /// rectangles and annuli; for ellipses a first-order estimate with the right sign
    /// and zero set, whose gradient is the true normal on the boundary.
    pub fn sdf(&self, p: [f64; 2]) -> f64 {
        match *self {
            Primitive::Circle { r } => p[0].hypot(p[1]) - r,
            Primitive::Ellipse { a, b } => {
                let k = (p[0] / a).hypot(p[1] / b);
                if k < 1e-12 {
                    return -a.min(b);
                }
                // Distance estimate: f / |∇f| for f = k − 1.
                let gx = p[0] / (a * a * k);
                let gy = p[1] / (b * b * k);
                (k - 1.0) / gx.hypot(gy).max(1e-12)
            }
            Primitive::Rect { hx, hy, round } => {
                let r = round.min(hx).min(hy).max(0.0);
                let qx = p[0].abs() - (hx - r);
                let qy = p[1].abs() - (hy - r);
                qx.max(0.0).hypot(qy.max(0.0)) + qx.max(qy).min(0.0) - r
            }
            Primitive::Annulus { r_out, r_in } => {
                let d = p[0].hypot(p[1]);
                (d - r_out).max(r_in - d)
            }
        }
    }

    /// Radius of a disc around the origin that holds the primitive.
    pub fn bound(&self) -> f64 {
        match *self {
            Primitive::Circle { r } => r,
            Primitive::Ellipse { a, b } => a.max(b),
            Primitive::Rect { hx, hy, .. } => hx.hypot(hy),
            Primitive::Annulus { r_out, .. } => r_out,
        }
    }
}

/// A rigid placement: rotation `angle` (radians, counter-clockwise on screen) then
/// translation to `(x, y)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// x (column) of the local origin.
    pub x: f64,
    /// y (row) of the local origin.
    pub y: f64,
    /// Rotation, counter-clockwise on screen.
    pub angle: f64,
}

impl Pose {
    /// Scene point → local point.
    pub fn to_local(&self, p: [f64; 2]) -> [f64; 2] {
        let (dx, dy) = (p[0] - self.x, p[1] - self.y);
        let (s, c) = self.angle.sin_cos();
        // Local x axis on screen is (cos, −sin); local y is (sin, cos) (y down).
        [dx * c - dy * s, dx * s + dy * c]
    }

    /// Local point → scene point.
    pub fn to_scene(&self, q: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.angle.sin_cos();
        [self.x + q[0] * c + q[1] * s, self.y - q[0] * s + q[1] * c]
    }

    /// This pose applied after `inner` (for parts placed in an object's frame).
    pub fn compose(&self, inner: &Pose) -> Pose {
        let o = self.to_scene([inner.x, inner.y]);
        Pose { x: o[0], y: o[1], angle: self.angle + inner.angle }
    }
}

/// One part of an object: a primitive at a pose (in scene pixels) with a flat top.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Part {
    /// Its shape.
    pub primitive: Primitive,
    /// Where it is in the scene.
    pub pose: Pose,
    /// Height of its top above the table, mm.
    pub height_mm: f64,
}

impl Part {
    /// Signed distance at a scene point.
    pub fn sdf(&self, p: [f64; 2]) -> f64 {
        self.primitive.sdf(self.pose.to_local(p))
    }
}

/// The kinds of objects the generator makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObjectKind {
    /// A box (rounded rectangle).
    Box,
    /// An upright cylinder.
    Cylinder,
    /// An elliptic prism.
    Ellipse,
    /// Two boxes in an L.
    LShape,
    /// Two boxes in a T.
    TShape,
    /// An open ring (tape roll).
    Ring,
    /// A mug: ring wall, low floor, handle.
    Mug,
    /// A thin tool: a long handle and a wider head.
    Tool,
    /// A lattice of thin bars lying flat: parallel rails crossed by rungs (a trellis, a
    /// ladder, a rack), its gaps wide enough for a finger.
    Lattice,
    /// A single thin bar lying flat (a pen, a chopstick, a cable tie).
    Rod,
}

impl ObjectKind {
    /// Every kind, in a fixed order: the eight classic kinds first (the generator draws from
    /// these slices, so the order keeps earlier scenes the same), then the thin ones.
    pub const ALL: [ObjectKind; 10] = [
        ObjectKind::Box,
        ObjectKind::Cylinder,
        ObjectKind::Ellipse,
        ObjectKind::LShape,
        ObjectKind::TShape,
        ObjectKind::Ring,
        ObjectKind::Mug,
        ObjectKind::Tool,
        ObjectKind::Lattice,
        ObjectKind::Rod,
    ];

    /// The kinds of every scene set before thin objects existed.
    pub const CLASSIC: &'static [ObjectKind] = ObjectKind::ALL.split_at(8).0;
}

/// Surface pattern of an object or the table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Texture {
    /// Uniform colour with fine noise.
    Plain,
    /// Stripes of `period` pixels at `angle`.
    Stripes {
        /// Period, px.
        period: f64,
        /// Direction, radians.
        angle: f64,
    },
    /// Checkerboard of `cell` pixels.
    Checker {
        /// Cell side, px.
        cell: f64,
    },
    /// Smooth blotches of `scale` pixels.
    Blotches {
        /// Feature size, px.
        scale: f64,
    },
}

/// One object of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Object {
    /// Object index within the scene.
    pub id: usize,
    /// What it is.
    pub kind: ObjectKind,
    /// Its parts (union).
    pub parts: Vec<Part>,
    /// Base colour, linear RGB in `[0, 1]`.
    pub colour: [f64; 3],
    /// Surface pattern.
    pub texture: Texture,
}

impl Object {
    /// Height of the object's top at a scene point, if the point is on it.
    pub fn height_at(&self, p: [f64; 2]) -> Option<f64> {
        let mut h: Option<f64> = None;
        for part in &self.parts {
            if part.sdf(p) <= 0.0 {
                h = Some(h.map_or(part.height_mm, |v| v.max(part.height_mm)));
            }
        }
        h
    }

    /// Signed distance to the union of the parts taller than `z_mm`.
    pub fn sdf_above(&self, p: [f64; 2], z_mm: f64) -> f64 {
        self.parts.iter().filter(|q| q.height_mm > z_mm).map(|q| q.sdf(p)).fold(f64::INFINITY, f64::min)
    }

    /// Tallest part, mm.
    pub fn top_mm(&self) -> f64 {
        self.parts.iter().map(|p| p.height_mm).fold(0.0, f64::max)
    }

    /// Axis-aligned bounds `[xmin, ymin, xmax, ymax]` in scene pixels.
    pub fn bounds(&self) -> [f64; 4] {
        let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
        for p in &self.parts {
            let r = p.primitive.bound();
            b[0] = b[0].min(p.pose.x - r);
            b[1] = b[1].min(p.pose.y - r);
            b[2] = b[2].max(p.pose.x + r);
            b[3] = b[3].max(p.pose.y + r);
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sdf_signs_and_values() {
        let c = Primitive::Circle { r: 10.0 };
        assert!((c.sdf([13.0, 4.0]) - (13f64.hypot(4.0) - 10.0)).abs() < 1e-12);
        assert!((c.sdf([0.0, 0.0]) + 10.0).abs() < 1e-12);
        let r = Primitive::Rect { hx: 10.0, hy: 5.0, round: 0.0 };
        assert_eq!(r.sdf([15.0, 0.0]), 5.0);
        assert_eq!(r.sdf([0.0, 0.0]), -5.0);
        assert!((r.sdf([13.0, 9.0]) - 5.0).abs() < 1e-12);
        let e = Primitive::Ellipse { a: 20.0, b: 10.0 };
        assert!(e.sdf([19.9, 0.0]) < 0.0 && e.sdf([20.1, 0.0]) > 0.0);
        assert!(e.sdf([0.0, 9.9]) < 0.0 && e.sdf([0.0, 10.1]) > 0.0);
        assert!((e.sdf([25.0, 0.0]) - 5.0).abs() < 1e-9);
        let a = Primitive::Annulus { r_out: 10.0, r_in: 6.0 };
        assert!(a.sdf([0.0, 0.0]) > 0.0 && a.sdf([8.0, 0.0]) < 0.0);
    }

    #[test]
    fn pose_round_trip_and_direction() {
        let p = Pose { x: 100.0, y: 50.0, angle: 0.7 };
        let q = p.to_scene(p.to_local([130.0, 20.0]));
        assert!((q[0] - 130.0).abs() < 1e-9 && (q[1] - 20.0).abs() < 1e-9);
        // Local +x of a 90° pose points up on screen.
        let up = Pose { x: 0.0, y: 0.0, angle: std::f64::consts::FRAC_PI_2 }.to_scene([1.0, 0.0]);
        assert!(up[0].abs() < 1e-12 && (up[1] + 1.0).abs() < 1e-12);
    }
}
