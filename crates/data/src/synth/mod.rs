//! Synthetic top-down RGB-D grasp scenes in the Jacquard layout, with exact geometry,
//! dense analytic labels and simulated grasp trials: the embedded default dataset.
//!
//! A scene is a table plane seen from above (slightly tilted, 1.0–1.3 m away) with one to
//! four objects of varied shapes ([`gtpcl_grasp::shape::ObjectKind`]), sizes, heights, colours,
//! textures and poses, sometimes overlapping (the taller occludes). Rendering gives:
//! RGB with Lambertian shading of a bevelled height map and soft shadows, perfect depth
//! (metres, float32 LZW TIFF), stereo-like depth with noise and −1 holes at depth edges
//! and in random blobs, and the object mask. Labels are antipodal grasps across each
//! object's local width at several jaw sizes, kept only when they pass the simulated
//! [`gtpcl_grasp::trial`]; they are written as Jacquard `grasps.txt` lines. A `_scene.json` side file
//! holds the exact shapes, so trials can be rerun on any predicted grasp.
//!
//! Every scene draws from its own generator keyed by (seed, scene index): the same seed
//! gives byte-identical files whatever the number of threads.

mod labels;
mod look;
mod render;
mod texture;

pub use labels::{make_labels, trial_scene};
pub use look::{Appearance, Backdrop, Look};
pub use render::{height_map, render, Rendered};
use texture::{random_colour, random_texture};

use crate::error::{DataError, Result};
use crate::formats::jacquard::format_grasp;
use crate::io;
use crate::sparse::keyed_seed;
use gtpcl_grasp::shape::{Object, ObjectKind, Part, Pose, Primitive, Texture};
use gtpcl_grasp::trial::Gripper;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// Settings of the generator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SynthConfig {
    /// Image side, px (1024 like Jacquard).
    pub size: usize,
    /// Width of the table area seen, mm.
    pub field_of_view_mm: f64,
    /// Most objects in a scene.
    pub max_objects: usize,
    /// Chance that a scene has a single object.
    pub single_object_chance: f64,
    /// Chance that an object may overlap those already placed.
    pub overlap_chance: f64,
    /// Most labels kept per scene.
    pub max_labels: usize,
    /// Jaw sizes of the labels, mm.
    pub jaw_sizes_mm: [f64; 3],
    /// Spacing of candidate grasp centres, mm.
    pub candidate_spacing_mm: f64,
    /// Angle step of candidates, degrees.
    pub candidate_angle_step_deg: f64,
    /// The gripper the labels are made for.
    pub gripper: Gripper,
    /// Compression of the depth TIFFs.
    pub depth_compression: io::DepthCompression,
    /// Base seed.
    pub seed: u64,
    /// How the scenes look ([`Appearance`]); the geometry and labels are the same under
    /// every appearance. Left out of the settings when it is the default, so that earlier
    /// scenes keep their folders' names.
    #[serde(default, skip_serializing_if = "Appearance::is_default")]
    pub appearance: Appearance,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            size: 1024,
            field_of_view_mm: 300.0,
            max_objects: 4,
            single_object_chance: 0.5,
            overlap_chance: 0.2,
            max_labels: 300,
            jaw_sizes_mm: [10.0, 15.0, 20.0],
            candidate_spacing_mm: 6.0,
            candidate_angle_step_deg: 15.0,
            gripper: Gripper::default(),
            depth_compression: io::DepthCompression::None,
            seed: 0,
            appearance: Appearance::Studio,
        }
    }
}

impl SynthConfig {
    /// Rejects impossible settings.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, m: String| Err(DataError::invalid(format!("synth.{f}"), m));
        if !(64..=8192).contains(&self.size) {
            return bad("size", format!("{} is not in 64..=8192", self.size));
        }
        if !(self.field_of_view_mm > 50.0 && self.field_of_view_mm.is_finite()) {
            return bad("field_of_view_mm", format!("{} must exceed 50", self.field_of_view_mm));
        }
        if self.max_objects == 0 || self.max_objects > 8 {
            return bad("max_objects", format!("{} is not in 1..=8", self.max_objects));
        }
        let g = &self.gripper;
        if !(g.max_opening_mm > g.min_opening_mm && g.min_opening_mm > 0.0) {
            return bad(
                "gripper",
                format!("opening range {}..{} mm is empty", g.min_opening_mm, g.max_opening_mm),
            );
        }
        if !(0.0..=40.0).contains(&g.label_clearance_mm) {
            return bad("gripper.label_clearance_mm", format!("{} is not in 0..=40", g.label_clearance_mm));
        }
        if !(g.friction > 0.0 && g.friction.is_finite()) {
            return bad("gripper.friction", format!("{} must be positive", g.friction));
        }
        if !(self.candidate_spacing_mm > 0.5 && self.candidate_angle_step_deg >= 1.0) {
            return bad("candidates", "spacing must exceed 0.5 mm and the angle step 1°".into());
        }
        Ok(())
    }

    /// Millimetres per pixel.
    pub fn mm_per_px(&self) -> f64 {
        self.field_of_view_mm / self.size as f64
    }
}

/// One scene: everything needed to render it again and to run trials on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Scene name (also the Jacquard object id and folder).
    pub name: String,
    /// Image side, px.
    pub size: usize,
    /// Millimetres per pixel.
    pub mm_per_px: f64,
    /// Camera-to-table distance at the image centre, m.
    pub table_depth_m: f64,
    /// Table tilt: depth change per pixel along x and y, m.
    pub tilt_m_per_px: [f64; 2],
    /// Table colour (linear RGB).
    pub table_colour: [f64; 3],
    /// Table texture.
    pub table_texture: Texture,
    /// Light direction (unit, towards the light; z up).
    pub light: [f64; 3],
    /// The objects.
    pub objects: Vec<Object>,
    /// The gripper the labels were made for.
    pub gripper: Gripper,
    /// Generator seed of this scene.
    pub seed: u64,
    /// The lab appearance's look (`None`: the studio appearance).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub look: Option<Look>,
}

/// Builds an object of `kind` centred at `pose`, sizes drawn in mm and converted to px.
fn make_object(id: usize, kind: ObjectKind, pose: Pose, mmpp: f64, rng: &mut ChaCha8Rng) -> Object {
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
    };
    Object { id, kind, parts, colour: random_colour(rng), texture: random_texture(rng) }
}

/// Draws scene `index` of the configuration.
pub fn generate_scene(cfg: &SynthConfig, index: usize) -> Scene {
    let seed = keyed_seed(cfg.seed, &format!("scene-{index}"));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mmpp = cfg.mm_per_px();
    let s = cfg.size as f64;
    let n =
        if rng.gen_bool(cfg.single_object_chance) { 1 } else { rng.gen_range(2..=cfg.max_objects.max(2)) };
    let mut objects: Vec<Object> = Vec::new();
    let mut tries = 0;
    while objects.len() < n && tries < 200 {
        tries += 1;
        let kind = *ObjectKind::ALL.choose(&mut rng).expect("kinds are not empty");
        let spread = if n == 1 { 0.12 } else { 0.3 };
        let pose = Pose {
            x: s * rng.gen_range(0.5 - spread..0.5 + spread),
            y: s * rng.gen_range(0.5 - spread..0.5 + spread),
            angle: rng.gen_range(-PI..PI),
        };
        let o = make_object(objects.len(), kind, pose, mmpp, &mut rng);
        let b = o.bounds();
        if b[0] < 0.05 * s || b[1] < 0.05 * s || b[2] > 0.95 * s || b[3] > 0.95 * s {
            continue;
        }
        let may_overlap = rng.gen_bool(cfg.overlap_chance);
        let clear = objects.iter().all(|q| {
            let c = q.bounds();
            b[2] + 15.0 < c[0] || c[2] + 15.0 < b[0] || b[3] + 15.0 < c[1] || c[3] + 15.0 < b[1]
        });
        if clear || may_overlap {
            objects.push(o);
        }
    }
    let az = rng.gen_range(-PI..PI);
    let el: f64 = rng.gen_range(0.9..1.3);
    let grey = rng.gen_range(0.55..0.85);
    let tint = [rng.gen_range(0.95..1.05), rng.gen_range(0.95..1.05), rng.gen_range(0.9..1.05)];
    let mut scene = Scene {
        name: format!("synth{index:05}"),
        size: cfg.size,
        mm_per_px: mmpp,
        table_depth_m: rng.gen_range(1.0..1.3),
        tilt_m_per_px: [rng.gen_range(-5e-5..5e-5) * 1024.0 / s, rng.gen_range(-5e-5..5e-5) * 1024.0 / s],
        table_colour: [grey * tint[0], grey * tint[1], grey * tint[2]],
        table_texture: if rng.gen_bool(0.5) {
            Texture::Blotches { scale: rng.gen_range(20.0..80.0) }
        } else {
            Texture::Plain
        },
        light: [el.cos() * az.cos() * 0.6, el.cos() * az.sin() * 0.6, el.sin()],
        objects,
        gripper: cfg.gripper,
        seed,
        look: None,
    };
    // Its own generator, drawn after the geometry: the same objects under every look.
    let mut rng = ChaCha8Rng::seed_from_u64(keyed_seed(cfg.seed, &format!("look-{index}")));
    let lab = match cfg.appearance {
        Appearance::Studio => false,
        Appearance::Lab => true,
        Appearance::Mixed => keyed_seed(cfg.seed, &format!("look-coin-{index}")) % 2 == 1,
    };
    if lab {
        let (look, board) = look::draw_lab(&mut scene.objects, cfg.size, &mut rng);
        scene.table_colour = board;
        scene.table_texture = if rng.gen_bool(0.7) {
            Texture::Plain
        } else {
            Texture::Blotches { scale: rng.gen_range(60.0..200.0) }
        };
        scene.look = Some(look);
    }
    scene
}

/// The files of one written scene.
#[derive(Debug, Clone, PartialEq)]
pub struct WrittenScene {
    /// The scene's folder.
    pub dir: PathBuf,
    /// Number of labels written.
    pub labels: usize,
}

/// Generates, renders, labels and writes scene `index` under `out` in the Jacquard layout:
/// `out/<name>/0_<name>_{RGB.png, perfect_depth.tiff, stereo_depth.tiff, mask.png,
/// grasps.txt, scene.json}`. Every file is written atomically.
pub fn write_scene(out: &Path, cfg: &SynthConfig, index: usize) -> Result<WrittenScene> {
    let scene = generate_scene(cfg, index);
    let r = render(&scene);
    let labels = make_labels(&scene, &r.heights, cfg);
    let dir = out.join(&scene.name);
    std::fs::create_dir_all(&dir).map_err(|e| DataError::io(&dir, e))?;
    let f = |s: &str| dir.join(format!("0_{}_{s}", scene.name));
    io::save_rgb_png(&f("RGB.png"), &r.rgb)?;
    io::save_depth_tiff(&f("perfect_depth.tiff"), &r.depth, -1.0, cfg.depth_compression)?;
    io::save_depth_tiff(&f("stereo_depth.tiff"), &r.stereo, -1.0, cfg.depth_compression)?;
    io::save_gray_png(&f("mask.png"), &r.mask)?;
    let mut text = String::new();
    for g in &labels {
        text.push_str(&format_grasp(g));
        text.push('\n');
    }
    io::write_atomic(&f("grasps.txt"), text.as_bytes())?;
    let json =
        serde_json::to_string_pretty(&scene).map_err(|e| DataError::invalid("scene", e.to_string()))?;
    io::write_atomic(&f("scene.json"), json.as_bytes())?;
    Ok(WrittenScene { dir, labels: labels.len() })
}

/// Writes scenes `0..scenes` under `out` ([`write_scene`]) on `threads` threads; each
/// scene is keyed by its index, so the files are the same whatever the thread count.
/// `done` is called once per written scene, as they finish. Returns the labels written;
/// the first error stops the other threads.
pub fn write_scenes(
    out: &Path,
    cfg: &SynthConfig,
    scenes: usize,
    threads: usize,
    mut done: impl FnMut(),
) -> Result<usize> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::scope(|s| {
        for _ in 0..threads.clamp(1, scenes.max(1)) {
            let (tx, next) = (tx.clone(), &next);
            s.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= scenes {
                    break;
                }
                let r = write_scene(out, cfg, i);
                let failed = r.is_err();
                if tx.send(r).is_err() || failed {
                    next.store(usize::MAX / 2, Ordering::Relaxed);
                    break;
                }
            });
        }
        drop(tx);
        let mut labels = 0;
        for r in rx {
            labels += r?.labels;
            done();
        }
        Ok(labels)
    })
}

/// Reads a `_scene.json` side file.
pub fn load_scene(path: &Path) -> Result<Scene> {
    let text = io::read_text(path)?;
    let s: Scene =
        serde_json::from_str(&text).map_err(|e| DataError::parse(path, e.line(), e.to_string()))?;
    if s.size == 0 || s.size > io::MAX_IMAGE_SIDE as usize || s.mm_per_px.is_nan() || s.mm_per_px <= 0.0 {
        return Err(DataError::parse(
            path,
            1,
            format!("size {} / mm_per_px {} are not a valid scene", s.size, s.mm_per_px),
        ));
    }
    if s.objects.iter().enumerate().any(|(i, o)| o.id != i) {
        return Err(DataError::parse(path, 1, "object ids must be 0, 1, 2, … in order"));
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::{Dataset, LoadOptions, ScanOptions};
    use crate::Format;
    use gtpcl_grasp::trial::Verdict;
    use gtpcl_grasp::Grasp;

    /// A 512² scene at 0.5 mm/px with a 100 × 30 mm box, 40 mm tall, centred at
    /// (256, 256) and lying along x, plus any extra parts as neighbours.
    fn box_scene(neighbours: &[Part]) -> (Scene, Vec<f32>) {
        let part = Part {
            primitive: Primitive::Rect { hx: 100.0, hy: 30.0, round: 0.0 },
            pose: Pose { x: 256.0, y: 256.0, angle: 0.0 },
            height_mm: 40.0,
        };
        let mut objects = vec![Object {
            id: 0,
            kind: ObjectKind::Box,
            parts: vec![part],
            colour: [0.8, 0.2, 0.2],
            texture: Texture::Plain,
        }];
        for (i, p) in neighbours.iter().enumerate() {
            objects.push(Object {
                id: i + 1,
                kind: ObjectKind::Box,
                parts: vec![*p],
                colour: [0.2, 0.8, 0.2],
                texture: Texture::Plain,
            });
        }
        let scene = Scene {
            name: "hand".into(),
            size: 512,
            mm_per_px: 0.5,
            table_depth_m: 1.0,
            tilt_m_per_px: [0.0, 0.0],
            table_colour: [0.7, 0.7, 0.7],
            table_texture: Texture::Plain,
            light: [0.0, 0.0, 1.0],
            objects,
            gripper: Gripper::default(),
            seed: 0,
            look: None,
        };
        let h = render(&scene).heights;
        (scene, h)
    }

    fn try_grasp(scene: &Scene, h: &[f32], deg: f64, opening_mm: f64, jaw_mm: f64, g: &Gripper) -> Verdict {
        let tg = Grasp {
            x: 256.0,
            y: 256.0,
            angle: deg.to_radians(),
            opening: opening_mm / 0.5,
            jaw: jaw_mm / 0.5,
            quality: 1.0,
        };
        trial_scene(scene, h).trial(&tg, g)
    }

    #[test]
    fn across_the_short_side_succeeds() {
        let (s, h) = box_scene(&[]);
        let v = try_grasp(&s, &h, 90.0, 40.0, 15.0, &Gripper::default());
        assert_eq!(v, Verdict::Success { object: 0 });
    }

    #[test]
    fn along_the_long_side_fails() {
        let (s, h) = box_scene(&[]);
        let g = Gripper::default();
        // 100 mm + clearance is beyond the 85 mm gripper.
        assert!(matches!(try_grasp(&s, &h, 0.0, 110.0, 15.0, &g), Verdict::OpeningOutOfRange { .. }));
        // Within range, the fingers land on the box itself.
        assert!(matches!(try_grasp(&s, &h, 0.0, 80.0, 15.0, &g), Verdict::FingerCollision { .. }));
    }

    #[test]
    fn a_finger_landing_on_a_neighbour_fails() {
        // The upper pad spans y 200..216; a neighbour box covering y 195..215 is under it.
        let n = Part {
            primitive: Primitive::Rect { hx: 40.0, hy: 10.0, round: 0.0 },
            pose: Pose { x: 256.0, y: 205.0, angle: 0.0 },
            height_mm: 30.0,
        };
        let (s, h) = box_scene(&[n]);
        assert!(matches!(
            try_grasp(&s, &h, 90.0, 40.0, 15.0, &Gripper::default()),
            Verdict::FingerCollision { finger: 2 }
        ));
        // A thin plate between the pad and the box is touched first.
        let plate = Part {
            primitive: Primitive::Rect { hx: 40.0, hy: 2.0, round: 0.0 },
            pose: Pose { x: 256.0, y: 221.0, angle: 0.0 },
            height_mm: 30.0,
        };
        let (s, h) = box_scene(&[plate]);
        assert_eq!(
            try_grasp(&s, &h, 90.0, 40.0, 15.0, &Gripper::default()),
            Verdict::NeighbourContact { finger: 2, object: 1 }
        );
        // A low neighbour below the approach height (40 − 15 = 25 mm) is no obstacle.
        let low = Part { height_mm: 10.0, ..n };
        let (s, h) = box_scene(&[low]);
        assert!(try_grasp(&s, &h, 90.0, 40.0, 15.0, &Gripper::default()).success());
    }

    #[test]
    fn a_slanted_grasp_slips_unless_friction_is_high() {
        // 40° off the box's normal: outside a μ = 0.5 cone (26.6°), inside μ = 1 (45°).
        let (s, h) = box_scene(&[]);
        let g = Gripper::default();
        assert!(
            matches!(try_grasp(&s, &h, 130.0, 55.0, 5.0, &g), Verdict::Slip { angle_deg, .. } if (angle_deg - 40.0).abs() < 2.0)
        );
        let grippy = Gripper { friction: 1.0, ..g };
        assert!(try_grasp(&s, &h, 130.0, 55.0, 5.0, &grippy).success());
    }

    #[test]
    fn empty_table_is_no_object() {
        let (s, h) = box_scene(&[]);
        let tg = Grasp::new(60.0, 60.0, 0.0, 60.0, 20.0);
        assert_eq!(trial_scene(&s, &h).trial(&tg, &Gripper::default()), Verdict::NoObject);
    }

    fn small() -> SynthConfig {
        SynthConfig { size: 256, seed: 5, ..Default::default() }
    }

    #[test]
    fn same_seed_same_bytes() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let cfg = small();
        for i in 0..2 {
            let wa = write_scene(a.path(), &cfg, i).unwrap();
            let wb = write_scene(b.path(), &cfg, i).unwrap();
            let mut names: Vec<_> =
                std::fs::read_dir(&wa.dir).unwrap().map(|e| e.unwrap().file_name()).collect();
            names.sort();
            assert_eq!(names.len(), 6);
            for n in names {
                assert_eq!(
                    std::fs::read(wa.dir.join(&n)).unwrap(),
                    std::fs::read(wb.dir.join(&n)).unwrap(),
                    "{n:?}"
                );
            }
        }
        let other = SynthConfig { seed: 6, ..cfg };
        let wc = write_scene(b.path(), &other, 0).unwrap();
        assert_ne!(
            std::fs::read(wc.dir.join("0_synth00000_RGB.png")).unwrap(),
            std::fs::read(a.path().join("synth00000/0_synth00000_RGB.png")).unwrap()
        );
    }

    #[test]
    fn written_labels_pass_their_own_trial_and_load() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = small();
        let mut total = 0;
        for i in 0..4 {
            total += write_scene(dir.path(), &cfg, i).unwrap().labels;
        }
        assert!(total > 50, "{total} labels");
        let ds = Dataset::open(dir.path(), ScanOptions::default()).unwrap();
        assert_eq!(ds.format, Format::Jacquard);
        assert_eq!(ds.samples.len(), 4);
        for (i, r) in ds.samples.iter().enumerate() {
            let scene = load_scene(r.scene.as_ref().unwrap()).unwrap();
            let heights = render(&scene).heights;
            let ts = trial_scene(&scene, &heights);
            let Ok(sample) = ds.load(i, &LoadOptions { mask: true, ..Default::default() }) else {
                // A scene where no grasp passed has an empty label file: it must say so.
                assert_eq!(std::fs::read_to_string(r.labels.as_ref().unwrap()).unwrap(), "");
                continue;
            };
            assert!(sample.depth.as_ref().unwrap().range().unwrap().0 > 0.5);
            assert!(sample.mask.unwrap().data.contains(&255));
            for rect in &sample.rects {
                let g = rect.to_grasp();
                let v = ts.trial(&g, &scene.gripper);
                assert!(v.success(), "{}: label {g:?} fails its trial: {v:?}", sample.id);
            }
        }
    }

    #[test]
    fn the_lab_appearance_changes_the_colours_only() {
        let studio = small();
        let lab = SynthConfig { appearance: Appearance::Lab, ..studio };
        let mut differ = 0;
        for i in 0..3 {
            let (a, b) = (generate_scene(&studio, i), generate_scene(&lab, i));
            assert!(a.look.is_none() && b.look.is_some());
            assert_eq!(a.objects.len(), b.objects.len());
            for (p, q) in a.objects.iter().zip(&b.objects) {
                assert_eq!((&p.parts, p.kind), (&q.parts, q.kind));
            }
            let (ra, rb) = (render(&a), render(&b));
            assert_eq!((&ra.depth.data, &ra.mask.data), (&rb.depth.data, &rb.mask.data));
            assert_eq!(make_labels(&a, &ra.heights, &studio), make_labels(&b, &rb.heights, &lab));
            differ += usize::from(ra.rgb.data != rb.rgb.data);
            // The board is white: the median table pixel is bright.
            let mut table: Vec<u8> = rb
                .mask
                .data
                .iter()
                .zip(rb.rgb.data.chunks(3))
                .filter(|(m, _)| **m == 0)
                .map(|(_, p)| p[1])
                .collect();
            table.sort_unstable();
            assert!(table[table.len() / 2] > 170, "scene {i}: median table green {}", table[table.len() / 2]);
        }
        assert_eq!(differ, 3);
        // Mixed: each scene is exactly one of the two.
        let mixed = SynthConfig { appearance: Appearance::Mixed, ..studio };
        let looks: Vec<bool> = (0..12)
            .map(|i| {
                let m = generate_scene(&mixed, i);
                let same = |other: &SynthConfig| {
                    let o = generate_scene(other, i);
                    (o.look.is_some(), o.objects.iter().map(|p| p.colour).collect::<Vec<_>>())
                        == (m.look.is_some(), m.objects.iter().map(|p| p.colour).collect())
                };
                assert!(same(&studio) != same(&lab), "scene {i}");
                m.look.is_some()
            })
            .collect();
        assert!(looks.contains(&true) && looks.contains(&false), "{looks:?}");
        // Its settings name it; the studio's leave it out (earlier folders keep their hash).
        assert!(serde_json::to_string(&lab).unwrap().contains("\"appearance\":\"lab\""));
        assert!(!serde_json::to_string(&studio).unwrap().contains("appearance"));
        let back: Scene =
            serde_json::from_str(&serde_json::to_string(&generate_scene(&lab, 0)).unwrap()).unwrap();
        assert_eq!(back, generate_scene(&lab, 0));
    }

    #[test]
    fn stereo_depth_has_holes_perfect_has_none() {
        let cfg = small();
        let s = generate_scene(&cfg, 1);
        let r = render(&s);
        assert_eq!(r.depth.holes(), 0);
        assert!(r.stereo.holes() > 0);
        let (lo, hi) = r.depth.range().unwrap();
        assert!(lo >= 0.85 && hi <= 1.35, "{lo}..{hi}");
    }

    #[test]
    fn bad_configs_are_refused() {
        assert!(SynthConfig { size: 10, ..Default::default() }.validate().is_err());
        let g = Gripper { friction: -1.0, ..Default::default() };
        assert!(SynthConfig { gripper: g, ..Default::default() }
            .validate()
            .unwrap_err()
            .to_string()
            .contains("friction"));
        assert!(SynthConfig::default().validate().is_ok());
    }
}
