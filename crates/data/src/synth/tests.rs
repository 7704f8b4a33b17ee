//! The generator's tests: hand-built scenes for the trial, determinism, labels, looks.

use super::*;
use crate::formats::{Dataset, LoadOptions, ScanOptions};
use crate::Format;
use gtpcl_grasp::shape::{ObjectKind, Part, Primitive};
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
        let mut names: Vec<_> = std::fs::read_dir(&wa.dir).unwrap().map(|e| e.unwrap().file_name()).collect();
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
    // A part switched off leaves the others as they were drawn with every part on.
    let plain = SynthConfig { lab: LabParts::without("highlights,backdrop").unwrap(), ..lab };
    assert!(plain.validate().is_ok());
    assert!(SynthConfig { lab: plain.lab, ..studio }.validate().is_err());
    for i in 0..3 {
        let (full, part) = (generate_scene(&lab, i), generate_scene(&plain, i));
        let (f, p) = (full.look.clone().unwrap(), part.look.clone().unwrap());
        assert!(p.gloss.iter().all(|g| *g == 0.0) && p.backdrop.is_none());
        assert_eq!((f.exposure, f.noise, f.shininess), (p.exposure, p.noise, p.shininess));
        assert_eq!(full.table_colour, part.table_colour);
        let colours = |s: &Scene| s.objects.iter().map(|o| o.colour).collect::<Vec<_>>();
        assert_eq!(colours(&full), colours(&part));
    }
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

#[test]
fn the_classic_shapes_are_the_default_and_keep_the_settings_as_they_were() {
    let cfg = SynthConfig::default();
    assert_eq!(cfg.shapes, Shapes::Classic);
    let json = serde_json::to_string(&cfg).unwrap();
    assert!(!json.contains("shapes"), "the default is left out of the settings: {json}");
    let thin = SynthConfig { shapes: Shapes::WithThin, ..cfg };
    assert!(serde_json::to_string(&thin).unwrap().contains("\"shapes\":\"with-thin\""));
    assert_eq!("with-thin".parse::<Shapes>(), Ok(Shapes::WithThin));
    assert!("thin".parse::<Shapes>().unwrap_err().contains("classic or with-thin"));
    // Classic scenes never draw a thin kind; with thin ones, both thin kinds come up.
    let kinds = |c: &SynthConfig| -> Vec<ObjectKind> {
        (0..60).flat_map(|i| generate_scene(c, i).objects.into_iter().map(|o| o.kind)).collect()
    };
    assert!(kinds(&small()).iter().all(|k| ObjectKind::CLASSIC.contains(k)));
    let with = kinds(&SynthConfig { shapes: Shapes::WithThin, ..small() });
    for k in [ObjectKind::Lattice, ObjectKind::Rod] {
        assert!(with.contains(&k), "{k:?} in {with:?}");
    }
}

#[test]
fn a_lattice_is_thin_bars_and_its_labels_close_across_one_bar() {
    let cfg = SynthConfig { shapes: Shapes::WithThin, size: 512, ..Default::default() };
    let scene = (0..400)
        .map(|i| generate_scene(&cfg, i))
        .find(|s| s.objects.len() == 1 && s.objects[0].kind == ObjectKind::Lattice)
        .expect("a scene of one lattice");
    let o = &scene.objects[0];
    assert!(o.parts.len() >= 4, "rails and rungs: {:?}", o.parts);
    for p in &o.parts {
        let Primitive::Rect { hx, hy, .. } = p.primitive else { panic!("a bar is a rectangle: {p:?}") };
        let width_mm = 2.0 * hx.min(hy) * scene.mm_per_px;
        assert!((3.0..=7.0).contains(&width_mm), "a bar {width_mm} mm wide");
    }
    let labels = make_labels(&scene, &render(&scene).heights, &cfg);
    assert!(labels.len() > 20, "{} labels", labels.len());
    // Most labels hold one bar: its width and the clearance on each side.
    let one_bar_mm = 7.0 + 2.0 * cfg.gripper.label_clearance_mm + 0.5;
    let across = labels.iter().filter(|g| g.opening * scene.mm_per_px <= one_bar_mm).count();
    assert!(2 * across > labels.len(), "{across} of {} labels across one bar", labels.len());
}
