//! The objects of the synthetic scenes: which kinds a generator draws ([`Shapes`]) and how
//! each kind is built from parts, sizes drawn in millimetres.
//!
//! The thin kinds (#46 item 3) are for the objects the classic eight lack: on the Jacquard
//! folds a lattice of bars 3–5 mm wide was missed by every fine-tuned model. A lattice is
//! parallel rails crossed by rungs, lying flat; a rod is a single bar. Their labels come
//! from the same antipodal search and trial as every other kind's.

use super::texture::{random_colour, random_texture};
use gtpcl_grasp::shape::{Object, ObjectKind, Part, Pose, Primitive};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The object kinds a generator draws from, each with the same chance.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Shapes {
    /// The eight kinds of every scene set before 2026-12-25 ([`ObjectKind::CLASSIC`]).
    #[default]
    Classic,
    /// The classic kinds and the thin ones, lattices and rods ([`ObjectKind::ALL`]).
    WithThin,
}

impl Shapes {
    /// Every set.
    pub const ALL: [Shapes; 2] = [Shapes::Classic, Shapes::WithThin];

    /// The name settings and files use.
    pub fn name(self) -> &'static str {
        match self {
            Shapes::Classic => "classic",
            Shapes::WithThin => "with-thin",
        }
    }

    /// The kinds drawn, in the fixed order the draw uses.
    pub fn kinds(self) -> &'static [ObjectKind] {
        match self {
            Shapes::Classic => ObjectKind::CLASSIC,
            Shapes::WithThin => &ObjectKind::ALL,
        }
    }

    /// Whether this is the default (which the generator's settings then leave out).
    pub fn is_default(&self) -> bool {
        *self == Shapes::default()
    }
}

impl std::str::FromStr for Shapes {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Shapes::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| format!("`{s}` is not a shape set: give classic or with-thin"))
    }
}

/// Builds an object of `kind` centred at `pose`, sizes drawn in mm and converted to px.
pub(super) fn make_object(
    id: usize,
    kind: ObjectKind,
    pose: Pose,
    mmpp: f64,
    rng: &mut ChaCha8Rng,
) -> Object {
    let px = |mm: f64| mm / mmpp;
    let part = |primitive, local: Pose, height_mm| Part { primitive, pose: pose.compose(&local), height_mm };
    let at = |x: f64, y: f64| Pose { x, y, angle: 0.0 };
    let h = rng.gen_range(20.0..110.0);
    let parts = match kind {
        ObjectKind::Box => {
            let (hx, hy) = (px(rng.gen_range(12.0..60.0)), px(rng.gen_range(10.0..35.0)));
            vec![part(Primitive::Rect { hx, hy, round: px(rng.gen_range(0.5..4.0)) }, at(0.0, 0.0), h)]
        }
        ObjectKind::Cylinder => {
            vec![part(Primitive::Circle { r: px(rng.gen_range(12.0..38.0)) }, at(0.0, 0.0), h)]
        }
        ObjectKind::Ellipse => {
            let a = px(rng.gen_range(18.0..55.0));
            vec![part(Primitive::Ellipse { a, b: a * rng.gen_range(0.35..0.8) }, at(0.0, 0.0), h * 0.6)]
        }
        ObjectKind::LShape | ObjectKind::TShape => {
            let len = px(rng.gen_range(30.0..65.0));
            let w = px(rng.gen_range(8.0..18.0));
            let hh = h * 0.5;
            let bar = Primitive::Rect { hx: len, hy: w, round: px(1.0) };
            let stem_len = px(rng.gen_range(20.0..50.0));
            let stem = Primitive::Rect { hx: w, hy: stem_len, round: px(1.0) };
            let x = if kind == ObjectKind::LShape { -len + w } else { 0.0 };
            vec![part(bar, at(0.0, 0.0), hh), part(stem, at(x, stem_len - w), hh)]
        }
        ObjectKind::Ring => {
            let r_out = px(rng.gen_range(20.0..42.0));
            let wall = px(rng.gen_range(4.0..12.0));
            vec![part(
                Primitive::Annulus { r_out, r_in: r_out - wall },
                at(0.0, 0.0),
                rng.gen_range(15.0..50.0),
            )]
        }
        ObjectKind::Mug => {
            let r_out = px(rng.gen_range(22.0..40.0));
            let wall = px(rng.gen_range(2.5..5.0));
            let hr = px(rng.gen_range(9.0..15.0));
            let hw = px(rng.gen_range(2.5..4.0));
            vec![
                part(Primitive::Annulus { r_out, r_in: r_out - wall }, at(0.0, 0.0), h.max(60.0)),
                part(Primitive::Circle { r: r_out - wall }, at(0.0, 0.0), 6.0),
                part(
                    Primitive::Annulus { r_out: hr, r_in: hr - hw },
                    at(r_out + hr - 1.5 * hw, 0.0),
                    h.max(60.0) * 0.75,
                ),
            ]
        }
        ObjectKind::Tool => {
            let handle_len = px(rng.gen_range(45.0..90.0));
            let handle_w = px(rng.gen_range(5.0..11.0));
            let head_len = px(rng.gen_range(12.0..28.0));
            let head_w = px(rng.gen_range(12.0..30.0));
            let hh = rng.gen_range(12.0..30.0);
            vec![
                part(
                    Primitive::Rect { hx: handle_len, hy: handle_w, round: handle_w * 0.8 },
                    at(0.0, 0.0),
                    hh,
                ),
                part(
                    Primitive::Rect { hx: head_len, hy: head_w, round: px(2.0) },
                    at(handle_len + head_len * 0.8, 0.0),
                    hh * 0.6,
                ),
            ]
        }
        ObjectKind::Lattice => {
            // Rails along local x, `rails` of them `gap` apart centre to centre, crossed by
            // rungs along y; `w` is a bar's half-width; the rails run past the end rungs and the rungs
            // past the outer rails.
            let rails = if rng.gen_bool(0.25) { 3 } else { 2 };
            let half_len = px(rng.gen_range(40.0..85.0));
            let w = px(rng.gen_range(1.5..3.5));
            let gap = px(rng.gen_range(20.0..38.0));
            let rungs = rng.gen_range(2..=5usize);
            let rail_past = px(rng.gen_range(0.0..10.0));
            let rung_past = px(rng.gen_range(0.0..12.0));
            let hh = rng.gen_range(6.0..18.0);
            let rung_h = hh * rng.gen_range(0.6..1.0);
            let span_y = gap * (rails - 1) as f64;
            let mut parts: Vec<Part> = (0..rails)
                .map(|i| {
                    let y = -span_y / 2.0 + gap * i as f64;
                    part(Primitive::Rect { hx: half_len, hy: w, round: w * 0.3 }, at(0.0, y), hh)
                })
                .collect();
            let first = -half_len + rail_past + w;
            let step = (2.0 * (half_len - rail_past - w)) / (rungs - 1) as f64;
            let rung = Primitive::Rect { hx: w, hy: span_y / 2.0 + w + rung_past, round: w * 0.3 };
            parts.extend((0..rungs).map(|k| part(rung, at(first + step * k as f64, 0.0), rung_h)));
            parts
        }
        ObjectKind::Rod => {
            let half_len = px(rng.gen_range(30.0..85.0));
            let w = px(rng.gen_range(1.5..4.5));
            let hh = (2.0 * w * mmpp).max(4.0);
            vec![part(Primitive::Rect { hx: half_len, hy: w, round: w * 0.9 }, at(0.0, 0.0), hh)]
        }
    };
    Object { id, kind, parts, colour: random_colour(rng), texture: random_texture(rng) }
}
