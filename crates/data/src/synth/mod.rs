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
mod objects;
mod render;
mod texture;

pub use labels::{make_labels, trial_scene};
pub use look::{Appearance, Backdrop, LabParts, Look};
use objects::make_object;
pub use objects::Shapes;
pub use render::{height_map, render, Rendered};

use crate::error::{DataError, Result};
use crate::formats::jacquard::format_grasp;
use crate::io;
use crate::sparse::keyed_seed;
use gtpcl_grasp::shape::{Object, Pose, Texture};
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
    /// Which parts of the lab look are drawn (every one unless switched off).
    #[serde(default, skip_serializing_if = "LabParts::is_all")]
    pub lab: LabParts,
    /// Which object kinds the scenes draw from ([`Shapes`]). Left out of the settings when
    /// it is the default, so that earlier scenes keep their folders' names.
    #[serde(default, skip_serializing_if = "Shapes::is_default")]
    pub shapes: Shapes,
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
            lab: LabParts::default(),
            shapes: Shapes::Classic,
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
        self.lab.check(self.appearance).or_else(|m| bad("lab", m))?;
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
        let kind = *cfg.shapes.kinds().choose(&mut rng).expect("kinds are not empty");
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
        let (look, board) = look::draw_lab(&mut scene.objects, cfg.size, cfg.lab, &mut rng);
        let texture = if rng.gen_bool(0.7) {
            Texture::Plain
        } else {
            Texture::Blotches { scale: rng.gen_range(60.0..200.0) }
        };
        if cfg.lab.board {
            (scene.table_colour, scene.table_texture) = (board, texture);
        }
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
mod tests;
