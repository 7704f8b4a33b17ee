//! Pictures of predictions: the overlay `predict` writes (the view with its grasps, then
//! the decoded quality, angle and width maps) and the grid of worst and best cases that
//! `eval` writes. No tensor engine.

use gtpcl_data::font::draw_text;
use gtpcl_data::image::RgbImage;
use gtpcl_data::transform::View;
use gtpcl_data::viz::{colour_map, diverging, draw_rect, hstack, viridis, vstack};
use gtpcl_grasp::encoding::WIDTH_SCALE;
use gtpcl_grasp::postprocess::{decode_maps, GraspMaps, PostprocessConfig};
use gtpcl_grasp::Grasp;

/// Colour of the best grasp.
pub const BEST: [u8; 3] = [40, 220, 60];
/// Colour of the other grasps.
pub const OTHER: [u8; 3] = [250, 200, 30];
/// Colour of ground-truth rectangles.
pub const TRUTH: [u8; 3] = [150, 150, 150];
/// Colour of a wrong top-1 grasp.
pub const WRONG: [u8; 3] = [230, 40, 40];

fn draw_grasps(img: &mut RgbImage, grasps: &[Grasp], best: [u8; 3]) {
    for (i, g) in grasps.iter().enumerate().rev() {
        let c = if i == 0 { best } else { OTHER };
        draw_rect(img, &g.to_rect(), c, c);
    }
}

/// The view with `grasps` (view pixels, best first; the best in green) beside the
/// smoothed quality (viridis 0…1), angle (blue −90° … red +90°) and opening
/// (viridis 0 … 150 px) maps, each panel titled.
pub fn prediction_sheet(
    view: &View,
    maps: &GraspMaps,
    grasps: &[Grasp],
    post: &PostprocessConfig,
) -> RgbImage {
    let s = view.size;
    let mut img = view.display_rgb();
    draw_grasps(&mut img, grasps, BEST);
    let d = decode_maps(maps, post);
    let angle: Vec<f32> = d.angle.iter().map(|a| a / std::f32::consts::FRAC_PI_2).collect();
    let width: Vec<f32> = d.opening.iter().map(|w| w / WIDTH_SCALE).collect();
    let mut panels = vec![
        img,
        colour_map(&d.quality, s, viridis),
        colour_map(&angle, s, diverging),
        colour_map(&width, s, viridis),
    ];
    for (p, t) in panels.iter_mut().zip(["GRASPS", "QUALITY", "ANGLE", "WIDTH"]) {
        draw_text(p, 4, 4, t, [255, 255, 255], 1);
    }
    hstack(&panels, 4)
}

/// One case of an evaluation grid.
#[derive(Debug, Clone)]
pub struct Case {
    /// Caption (id and IoU).
    pub caption: String,
    /// The view.
    pub view: View,
    /// Predicted grasps, view pixels, best first.
    pub grasps: Vec<Grasp>,
    /// Whether the top-1 grasp is correct.
    pub correct: bool,
}

/// Rows of cases: ground truth in grey, the top-1 grasp green when correct and red when
/// wrong, `per_row` views per row.
pub fn case_grid(cases: &[Case], per_row: usize) -> RgbImage {
    let tiles: Vec<RgbImage> = cases
        .iter()
        .map(|c| {
            let mut img = c.view.display_rgb();
            for r in &c.view.rects {
                draw_rect(&mut img, r, TRUTH, TRUTH);
            }
            draw_grasps(&mut img, &c.grasps[..c.grasps.len().min(1)], if c.correct { BEST } else { WRONG });
            draw_text(&mut img, 3, 3, &c.caption, [255, 255, 255], 1);
            img
        })
        .collect();
    let rows: Vec<RgbImage> = tiles.chunks(per_row.max(1)).map(|r| hstack(r, 4)).collect();
    if rows.is_empty() {
        return RgbImage::new(1, 1);
    }
    vstack(&rows, 4)
}
