//! How a scene looks, apart from its geometry: the generator's [`Appearance`] and, for the
//! lab appearance, the [`Look`] a scene draws.
//!
//! The lab appearance moves the scenes' RGB towards lab photographs such as Cornell's
//! (#46 item 3): a white board under the objects with a darker surface past one of its
//! edges, dark, neutral and metallic objects among the coloured ones, specular highlights,
//! and the camera's exposure, white balance and sensor noise. It is drawn from a generator
//! of its own, after the geometry, so a scene has the same objects, depth and labels under
//! every appearance: two appearances compare image by image.

use super::texture::random_colour;
use gtpcl_grasp::shape::Object;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The look of the generator's scenes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Appearance {
    /// Saturated colours on mid-grey tables, matte, a perfect camera (the scenes of every
    /// study before 2026-12-24).
    #[default]
    Studio,
    /// Lab photographs: a white board, a darker surface past an edge, dark and metallic
    /// objects among coloured ones, highlights, exposure, white balance and noise.
    Lab,
    /// Each scene studio or lab by a fair draw of its own (the same scenes as either look
    /// otherwise): more variety rather than more realism.
    Mixed,
}

impl Appearance {
    /// Every appearance.
    pub const ALL: [Appearance; 3] = [Appearance::Studio, Appearance::Lab, Appearance::Mixed];

    /// The name settings and files use.
    pub fn name(self) -> &'static str {
        match self {
            Appearance::Studio => "studio",
            Appearance::Lab => "lab",
            Appearance::Mixed => "mixed",
        }
    }

    /// Whether this is the default (which the generator's settings then leave out, so
    /// that the folders of earlier scenes keep their names).
    pub fn is_default(&self) -> bool {
        *self == Appearance::default()
    }
}

impl std::str::FromStr for Appearance {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Appearance::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| format!("`{s}` is not an appearance: give studio, lab or mixed"))
    }
}

/// Which parts of the lab look are drawn (every one unless switched off): to measure each
/// part on its own. A part switched off leaves the studio look's value; the others are
/// drawn exactly as with every part on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LabParts {
    /// The white board under the objects (off: the studio table).
    pub board: bool,
    /// The darker surface past one of the board's edges.
    pub backdrop: bool,
    /// Dark, neutral and metallic objects among the coloured ones (off: the studio colours).
    pub palette: bool,
    /// Specular highlights.
    pub highlights: bool,
    /// Exposure, white balance and sensor noise.
    pub camera: bool,
}

impl Default for LabParts {
    fn default() -> Self {
        LabParts { board: true, backdrop: true, palette: true, highlights: true, camera: true }
    }
}

impl LabParts {
    /// The part names, as `--lab-without` takes them.
    pub const NAMES: [&'static str; 5] = ["board", "backdrop", "palette", "highlights", "camera"];

    /// Whether every part is drawn (the settings then leave the field out).
    pub fn is_all(&self) -> bool {
        *self == LabParts::default()
    }

    /// Refuses parts switched off under an appearance that never draws the lab look.
    pub fn check(&self, appearance: Appearance) -> Result<(), String> {
        if appearance == Appearance::Studio && !self.is_all() {
            return Err("parts of the lab look are switched off, but the appearance is studio".into());
        }
        Ok(())
    }

    /// Every part but those named in `without` (comma-separated, or empty).
    pub fn without(without: &str) -> Result<LabParts, String> {
        let mut p = LabParts::default();
        for name in without.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            let flag = match name {
                "board" => &mut p.board,
                "backdrop" => &mut p.backdrop,
                "palette" => &mut p.palette,
                "highlights" => &mut p.highlights,
                "camera" => &mut p.camera,
                _ => {
                    return Err(format!(
                        "`{name}` is not a part of the lab look: give {}",
                        LabParts::NAMES.join(", ")
                    ))
                }
            };
            *flag = false;
        }
        Ok(p)
    }
}

/// A surface past a straight edge of the board: the pixels `p` with
/// `(p − centre) · (cos angle, sin angle) > offset` show it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Backdrop {
    /// Direction of the edge's normal, radians.
    pub angle: f64,
    /// Distance of the edge from the image centre, px.
    pub offset: f64,
    /// Its colour (linear RGB).
    pub colour: [f64; 3],
}

impl Backdrop {
    /// Whether pixel `(x, y)` of an `n²` image lies past the edge.
    pub fn covers(&self, x: f64, y: f64, n: usize) -> bool {
        let c = (n as f64 - 1.0) / 2.0;
        (x - c) * self.angle.cos() + (y - c) * self.angle.sin() > self.offset
    }
}

/// A scene's look under the lab appearance (the object colours themselves are in the
/// objects).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Look {
    /// The surface past the board's edge, if one is in view.
    pub backdrop: Option<Backdrop>,
    /// Specular strength of each object (0: matte), by object id.
    pub gloss: Vec<f64>,
    /// Blinn–Phong exponent of each object's highlight, by object id.
    pub shininess: Vec<f64>,
    /// Exposure: a factor on every channel.
    pub exposure: f64,
    /// White balance: a factor per channel.
    pub white_balance: [f64; 3],
    /// Sensor noise, standard deviation in 8-bit levels.
    pub noise: f64,
}

/// Draws the lab look of a scene and recolours its objects (where `parts.palette`): returns
/// the look and the board's colour. Every value is drawn whatever `parts` says, so a part
/// switched off leaves the others as they are with every part on.
pub(super) fn draw_lab(
    objects: &mut [Object],
    size: usize,
    parts: LabParts,
    rng: &mut ChaCha8Rng,
) -> (Look, [f64; 3]) {
    let white = rng.gen_range(0.85..1.0);
    let board = [white * rng.gen_range(0.98..1.02), white, white * rng.gen_range(0.93..1.0)];
    let backdrop = rng.gen_bool(0.75).then(|| {
        let grey = rng.gen_range(0.3..0.7);
        Backdrop {
            angle: rng.gen_range(-PI..PI),
            offset: size as f64 * rng.gen_range(0.2..0.6),
            colour: [grey * rng.gen_range(0.95..1.08), grey, grey * rng.gen_range(0.9..1.02)],
        }
    });
    let mut gloss = Vec::with_capacity(objects.len());
    let mut shininess = Vec::with_capacity(objects.len());
    for o in objects.iter_mut() {
        let kind = rng.gen_range(0.0..1.0);
        let (colour, g) = if kind < 0.4 {
            // Dark plastic, rubber or paint: near black, nearly neutral.
            let v = rng.gen_range(0.03..0.25);
            (tinted(v, rng.gen_range(0.0..0.25), rng), rng.gen_range(0.05..0.4))
        } else if kind < 0.6 {
            // Metal and light grey plastic.
            let v = rng.gen_range(0.45..0.85);
            (tinted(v, rng.gen_range(0.0..0.1), rng), rng.gen_range(0.3..0.8))
        } else {
            (random_colour(rng), rng.gen_range(0.0..0.35))
        };
        if parts.palette {
            o.colour = colour;
        }
        gloss.push(if parts.highlights { g } else { 0.0 });
        shininess.push(rng.gen_range(20.0..120.0));
    }
    let (exposure, white_balance, noise) = (
        rng.gen_range(0.9..1.2),
        [rng.gen_range(0.96..1.04), 1.0, rng.gen_range(0.95..1.04)],
        rng.gen_range(0.5..3.0),
    );
    let look = Look {
        backdrop: backdrop.filter(|_| parts.backdrop),
        gloss,
        shininess,
        exposure: if parts.camera { exposure } else { 1.0 },
        white_balance: if parts.camera { white_balance } else { [1.0; 3] },
        noise: if parts.camera { noise } else { 0.0 },
    };
    (look, board)
}

/// A colour of brightness `v` and saturation `s` at a random hue.
fn tinted(v: f64, s: f64, rng: &mut ChaCha8Rng) -> [f64; 3] {
    let h = rng.gen_range(0.0..2.0 * PI);
    let k = [0.0, 2.0 * PI / 3.0, 4.0 * PI / 3.0].map(|p| v * (1.0 + s * (h - p).cos()));
    k.map(|c| c.clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_backdrop_covers_the_far_side_of_its_edge() {
        // The edge's normal points right (+x), 100 px from the centre of a 401² image.
        let b = Backdrop { angle: 0.0, offset: 100.0, colour: [0.5; 3] };
        assert!(b.covers(350.0, 200.0, 401));
        assert!(!b.covers(250.0, 200.0, 401));
        assert!(!b.covers(50.0, 200.0, 401));
        // Normal pointing down (+y).
        let b = Backdrop { angle: PI / 2.0, ..b };
        assert!(b.covers(200.0, 350.0, 401) && !b.covers(350.0, 200.0, 401));
    }

    #[test]
    fn appearance_names_read_back() {
        for a in Appearance::ALL {
            assert_eq!(a.name().parse::<Appearance>().unwrap(), a);
            assert_eq!(serde_json::to_string(&a).unwrap(), format!("\"{}\"", a.name()));
        }
        assert!("cornell".parse::<Appearance>().unwrap_err().contains("studio, lab or mixed"));
        assert!(Appearance::Studio.is_default() && !Appearance::Lab.is_default());
    }

    #[test]
    fn lab_parts_are_switched_off_by_name() {
        assert!(LabParts::without("").unwrap().is_all());
        let p = LabParts::without("highlights, camera").unwrap();
        assert_eq!(p, LabParts { highlights: false, camera: false, ..LabParts::default() });
        assert!(LabParts::without("shadows").unwrap_err().contains("board, backdrop"));
        let toml_like: LabParts = serde_json::from_str(r#"{"backdrop": false}"#).unwrap();
        assert_eq!(toml_like, LabParts { backdrop: false, ..LabParts::default() });
        assert!(serde_json::from_str::<LabParts>(r#"{"shadows": false}"#).is_err());
    }

    #[test]
    fn a_tint_keeps_its_brightness_and_range() {
        use rand::SeedableRng;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..100 {
            let c = tinted(0.1, 0.25, &mut rng);
            let mean = c.iter().sum::<f64>() / 3.0;
            assert!((mean - 0.1).abs() < 1e-9 && c.iter().all(|v| (0.0..=1.0).contains(v)), "{c:?}");
        }
    }
}
