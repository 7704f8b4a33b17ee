//! Dense antipodal labels of a scene, each kept only if it passes the simulated trial.

use super::{Scene, SynthConfig};
use gtpcl_grasp::trial::{TrialScene, Verdict};
use gtpcl_grasp::Grasp;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The trial view of a rendered scene.
pub fn trial_scene<'a>(scene: &'a Scene, heights: &'a [f32]) -> TrialScene<'a> {
    TrialScene {
        objects: &scene.objects,
        mm_per_px: scene.mm_per_px,
        heights,
        width: scene.size,
        height: scene.size,
    }
}

/// Antipodal label candidates that pass the trial: for centres on a grid over each
/// object and angles in steps, the chord of the object's part above the approach height
/// through the centre is measured, the grasp is centred on the chord with the label
/// clearance on both sides, and kept, at each jaw size, if the trial succeeds.
/// At most `cfg.max_labels` are returned (a seeded sample), in a fixed order.
pub fn make_labels(scene: &Scene, heights: &[f32], cfg: &SynthConfig) -> Vec<Grasp> {
    let ts = trial_scene(scene, heights);
    let g = &scene.gripper;
    let mmpp = scene.mm_per_px;
    let step = cfg.candidate_spacing_mm / mmpp;
    let clearance = g.label_clearance_mm / mmpp;
    let angles: Vec<f64> = (0..(180.0 / cfg.candidate_angle_step_deg).round() as usize)
        .map(|k| (-90.0 + k as f64 * cfg.candidate_angle_step_deg).to_radians())
        .collect();
    let mut out = Vec::new();
    for o in &scene.objects {
        let z = ts.approach_height(o, g);
        let b = o.bounds();
        let mut y = b[1] + step / 2.0;
        while y < b[3] {
            let mut x = b[0] + step / 2.0;
            while x < b[2] {
                if o.sdf_above([x, y], z) < 0.0 {
                    for &a in &angles {
                        let (s, c) = a.sin_cos();
                        let u = [c, -s];
                        let exit = |dir: f64| {
                            let mut t = 0.0;
                            loop {
                                let p = [x + dir * t * u[0], y + dir * t * u[1]];
                                let d = o.sdf_above(p, z);
                                if d >= 0.0 || t > scene.size as f64 {
                                    return t;
                                }
                                t += (-0.9 * d).max(0.25);
                            }
                        };
                        let (tp, tm) = (exit(1.0), exit(-1.0));
                        let shift = (tp - tm) / 2.0;
                        let centre = [x + shift * u[0], y + shift * u[1]];
                        let opening = tp + tm + 2.0 * clearance;
                        for &jaw_mm in &cfg.jaw_sizes_mm {
                            // The angle as drawn (not wrapped): the trial walks the axis as given.
                            let tg = Grasp {
                                x: centre[0],
                                y: centre[1],
                                angle: a,
                                opening,
                                jaw: jaw_mm / mmpp,
                                quality: 1.0,
                            };
                            if let Verdict::Success { object } = ts.trial(&tg, g) {
                                if object == o.id {
                                    out.push(Grasp::new(centre[0], centre[1], a, opening, tg.jaw));
                                }
                            }
                        }
                    }
                }
                x += step;
            }
            y += step;
        }
    }
    if out.len() > cfg.max_labels {
        let mut rng = ChaCha8Rng::seed_from_u64(scene.seed ^ 0x1ABE1);
        out.shuffle(&mut rng);
        out.truncate(cfg.max_labels);
    }
    out
}
