//! Sheets of samples and predictions: the sample sheet `dataset render` writes, the
//! overlay `predict` writes (the source image at its own resolution with the ranked
//! grasps, then the decoded quality, angle and width maps at ≥ 512 px), the compact view
//! sheet, and the grid of worst and best cases that `eval` writes.

use crate::draw::{
    colour_map, cyclic, diverging, draw_line, draw_rect, hstack, viridis, vstack, JAW_COLOUR, OPENING_COLOUR,
};
use crate::font::draw_text;
use gtpcl_data::image::{depth_to_gray, RgbImage};
use gtpcl_data::targets::Targets;
use gtpcl_data::transform::View;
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

/// The decoded maps of a view as pictures, each `view.size`²: quality (viridis 0…1),
/// angle (the cyclic [`cyclic`] wheel, period 180°) and opening (viridis 0 … 150 px), with
/// their titles. `predict`'s sheets and the service's page draw these.
pub fn map_pictures(maps: &GraspMaps, post: &PostprocessConfig) -> [(&'static str, RgbImage); 3] {
    let d = decode_maps(maps, post);
    let width: Vec<f32> = d.opening.iter().map(|w| w / WIDTH_SCALE).collect();
    let s = maps.width;
    [
        ("quality 0–1", colour_map(&d.quality, s, viridis)),
        ("angle, cyclic over 180°", colour_map(&d.angle, s, cyclic)),
        ("opening 0–150 px", colour_map(&width, s, viridis)),
    ]
}

fn draw_grasps(img: &mut RgbImage, grasps: &[Grasp], best: [u8; 3]) {
    for (i, g) in grasps.iter().enumerate().rev() {
        let c = if i == 0 { best } else { OTHER };
        draw_rect(img, &g.to_rect(), c, c);
    }
}

/// The view with `grasps` (view pixels, best first; the best in green) beside the
/// [`map_pictures`], each panel titled.
pub fn prediction_sheet(
    view: &View,
    maps: &GraspMaps,
    grasps: &[Grasp],
    post: &PostprocessConfig,
) -> RgbImage {
    let mut img = view.display_rgb();
    draw_grasps(&mut img, grasps, BEST);
    draw_text(&mut img, 4, 4, "grasps", [255, 255, 255], 1);
    let mut panels = vec![img];
    for (t, mut p) in map_pictures(maps, post) {
        draw_text(&mut p, 4, 4, t.split(' ').next().unwrap_or(t), [255, 255, 255], 1);
        panels.push(p);
    }
    hstack(&panels, 4)
}

/// The sample sheet: the view with its rectangles (jaws red, opening edges blue), the
/// depth (if any), then the four target maps quality, cos 2θ, sin 2θ (blue −1 … red +1)
/// and width/150 (viridis 0 … 1).
/// At most `max_rects` rectangles are drawn (evenly spaced through the list), so dense
/// label sets stay readable; the targets use all of them.
pub fn render_view(view: &View, targets: &Targets, max_rects: usize) -> RgbImage {
    let s = view.size;
    let mut img = view.display_rgb();
    let stride = view.rects.len().div_ceil(max_rects.max(1)).max(1);
    for r in view.rects.iter().step_by(stride) {
        draw_rect(&mut img, r, OPENING_COLOUR, JAW_COLOUR);
    }
    let mut panels = vec![img];
    if let (Some(d), true) = (&view.depth, view.rgb.is_some()) {
        let g = depth_to_gray(d);
        let mut p = RgbImage::new(s, s);
        for (i, v) in g.iter().enumerate() {
            p.data[3 * i..3 * i + 3].fill(*v);
        }
        panels.push(p);
    }
    panels.push(colour_map(&targets.quality, s, viridis));
    panels.push(colour_map(&targets.cos, s, diverging));
    panels.push(colour_map(&targets.sin, s, diverging));
    panels.push(colour_map(&targets.width, s, viridis));
    hstack(&panels, 4)
}

/// Smallest side of each panel of [`source_overlay`], pixels.
pub const MIN_PANEL: usize = 512;

/// Smallest side of a map beside the overlay's picture, px.
pub const MIN_MAP_PANEL: usize = 256;

/// `img` (square) resized to `side`² by nearest neighbour (map pixels stay visible as pixels).
fn resize_square(img: &RgbImage, side: usize) -> RgbImage {
    let mut data = Vec::with_capacity(side * side * 3);
    for y in 0..side {
        for x in 0..side {
            let i = 3 * ((y * img.height / side) * img.width + x * img.width / side);
            data.extend_from_slice(&img.data[i..i + 3]);
        }
    }
    RgbImage::from_raw(side, side, data)
}

/// Where a label of `w × h` px may go near `at` without covering one already placed:
/// above-right, below-right, above-left, below-left, then further down the right side.
fn free_spot(at: [f64; 2], w: i64, h: i64, placed: &[[i64; 4]], bounds: (i64, i64)) -> (i64, i64) {
    let (x, y) = (at[0] as i64, at[1] as i64);
    let mut tries = vec![(x + 8, y - 8 - h), (x + 8, y + 8), (x - 8 - w, y - 8 - h), (x - 8 - w, y + 8)];
    tries.extend((1..12).map(|k| (x + 8, y + 8 + k * (h + 2))));
    let clamp = |(a, b): (i64, i64)| (a.clamp(0, (bounds.0 - w).max(0)), b.clamp(0, (bounds.1 - h).max(0)));
    let free =
        |(a, b): (i64, i64)| placed.iter().all(|r| a + w <= r[0] || r[2] <= a || b + h <= r[1] || r[3] <= b);
    tries.iter().map(|&t| clamp(t)).find(|&t| free(t)).unwrap_or_else(|| clamp(tries[0]))
}

/// `img` enlarged `k` times (nearest neighbour: map pixels stay visible as pixels).
fn upscale(img: &RgbImage, k: usize) -> RgbImage {
    if k <= 1 {
        return img.clone();
    }
    let (w, h) = (img.width * k, img.height * k);
    let mut data = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            let i = 3 * ((y / k) * img.width + x / k);
            data.extend_from_slice(&img.data[i..i + 3]);
        }
    }
    RgbImage::from_raw(w, h, data)
}

/// The sample as a person sees it: its RGB, else its depth in grey.
pub fn sample_display(sample: &gtpcl_data::Sample) -> Option<RgbImage> {
    if let Some(rgb) = &sample.rgb {
        return Some(rgb.clone());
    }
    let d = sample.depth.as_ref()?;
    let g = depth_to_gray(&d.data);
    Some(RgbImage::from_raw(d.width, d.height, g.iter().flat_map(|&v| [v, v, v]).collect()))
}

/// The picture `predict` writes: on top the source image (enlarged to at least
/// [`MIN_PANEL`] px on its shorter side when smaller) with the window the network saw
/// (white) and every grasp (source pixels, best first) drawn thick and labelled with its
/// rank and quality (each label where no other is), the jaws as thick bars; beside it the
/// [`map_pictures`] of the view in a column, each a third of the picture's height, titled.
pub fn source_overlay(
    source: &RgbImage,
    view: &View,
    maps: &GraspMaps,
    grasps: &[Grasp],
    post: &PostprocessConfig,
) -> RgbImage {
    // Enlarged until the picture is ≥ MIN_PANEL on its shorter side and tall enough for a
    // column of three maps of ≥ MIN_MAP_PANEL beside it.
    let k = MIN_PANEL
        .div_ceil(source.width.min(source.height).max(1))
        .max((3 * MIN_MAP_PANEL + 8).div_ceil(source.height.max(1)));
    let kf = k as f64;
    let mut top = upscale(source, k);
    let scaled = |p: [f64; 2]| [p[0] * kf + (kf - 1.0) / 2.0, p[1] * kf + (kf - 1.0) / 2.0];
    // The view window's corners in source pixels.
    let inv = view.affine.inverse();
    let e = view.size as f64 - 0.5;
    let win = [[-0.5, -0.5], [e, -0.5], [e, e], [-0.5, e]].map(|c| scaled(inv.apply(c)));
    for i in 0..4 {
        draw_line(&mut top, win[i], win[(i + 1) % 4], [255, 255, 255], 1);
    }
    let text_scale = if top.width >= 1000 { 3 } else { 2 };
    // Rectangles first (the best on top), labels after, each where no other label is.
    for (i, g) in grasps.iter().enumerate().rev() {
        let c = if i == 0 { BEST } else { OTHER };
        let cs = g.to_rect().corners.map(scaled);
        for j in 0..4 {
            if j % 2 == 1 {
                // A jaw (1→2, 3→0): a thick bar with a dark rim, so the fingers read as such.
                draw_line(&mut top, cs[j], cs[(j + 1) % 4], [0, 0, 0], 7);
                draw_line(&mut top, cs[j], cs[(j + 1) % 4], c, 4);
            } else {
                draw_line(&mut top, cs[j], cs[(j + 1) % 4], c, 1);
            }
        }
        let at = scaled([g.x, g.y]);
        draw_line(&mut top, [at[0] - 3.0, at[1]], [at[0] + 3.0, at[1]], c, 3);
    }
    let mut placed: Vec<[i64; 4]> = Vec::new();
    let bounds = (top.width as i64, top.height as i64);
    for (i, g) in grasps.iter().enumerate() {
        let c = if i == 0 { BEST } else { OTHER };
        let label = format!("{} {:.2}", i + 1, g.quality);
        let (w, h) = (crate::font::text_width(&label, text_scale) as i64 + 2, 8 * text_scale as i64 + 2);
        let (lx, ly) = free_spot(scaled([g.x, g.y]), w, h, &placed, bounds);
        placed.push([lx, ly, lx + w, ly + h]);
        draw_text(&mut top, lx + 1, ly + 1, &label, [0, 0, 0], text_scale);
        draw_text(&mut top, lx, ly, &label, c, text_scale);
    }
    let title = format!(
        "{} {} (RANK QUALITY), SOURCE {}X{} PX",
        grasps.len(),
        if grasps.len() == 1 { "GRASP" } else { "GRASPS" },
        source.width,
        source.height
    );
    draw_text(&mut top, 9, 9, &title, [0, 0, 0], text_scale);
    draw_text(&mut top, 8, 8, &title, [255, 255, 255], text_scale);
    // The three maps in a column beside the picture, each a third of its height (≥
    // MIN_MAP_PANEL by the enlargement above): no empty panel, whatever the image's shape.
    let side = (top.height.saturating_sub(8)) / 3;
    let map_scale = if side >= 400 { 2 } else { 1 };
    let mut panels = Vec::with_capacity(3);
    for (t, p) in map_pictures(maps, post) {
        let mut p = resize_square(&p, side);
        draw_text(&mut p, 5, 5, t, [0, 0, 0], map_scale);
        draw_text(&mut p, 4, 4, t, [255, 255, 255], map_scale);
        panels.push(p);
    }
    hstack(&[top, vstack(&panels, 4)], 4)
}

/// One case of an evaluation grid.
#[derive(Debug, Clone)]
pub struct Case {
    /// Caption (id and IoU), a line per `\n`.
    pub caption: String,
    /// The view.
    pub view: View,
    /// Predicted grasps, view pixels, best first.
    pub grasps: Vec<Grasp>,
    /// Whether the top-1 grasp is correct.
    pub correct: bool,
}

/// Rows of cases: ground truth in grey (at most 16 rectangles a view), the top-1 grasp
/// green when correct and red when wrong, `per_row` views per row, views under 224 px
/// enlarged.
pub fn case_grid(cases: &[Case], per_row: usize) -> RgbImage {
    let tiles: Vec<RgbImage> = cases
        .iter()
        .map(|c| {
            let mut img = c.view.display_rgb();
            // A synthetic scene has hundreds of labels: an even sample of 16 keeps the object visible.
            let step = c.view.rects.len().div_ceil(16).max(1);
            for r in c.view.rects.iter().step_by(step) {
                draw_rect(&mut img, r, TRUTH, TRUTH);
            }
            draw_grasps(&mut img, &c.grasps[..c.grasps.len().min(1)], if c.correct { BEST } else { WRONG });
            // Small views are enlarged (nearest pixel) so that the captions fit.
            let mut img = upscale(&img, 224usize.div_ceil(img.width.max(1)));
            for (k, line) in c.caption.lines().enumerate() {
                draw_text(&mut img, 3, 3 + 10 * k as i64, line, [255, 255, 255], 1);
            }
            img
        })
        .collect();
    let rows: Vec<RgbImage> = tiles.chunks(per_row.max(1)).map(|r| hstack(r, 4)).collect();
    if rows.is_empty() {
        return RgbImage::new(1, 1);
    }
    vstack(&rows, 4)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_of_grasps_at_one_place_do_not_cover_each_other() {
        let mut placed: Vec<[i64; 4]> = Vec::new();
        for _ in 0..6 {
            let (x, y) = free_spot([100.0, 100.0], 40, 12, &placed, (400, 400));
            let r = [x, y, x + 40, y + 12];
            for p in &placed {
                assert!(r[2] <= p[0] || p[2] <= r[0] || r[3] <= p[1] || p[3] <= r[1], "{r:?} covers {p:?}");
            }
            placed.push(r);
        }
        // Near the border a label stays inside the picture.
        let (x, y) = free_spot([398.0, 2.0], 40, 12, &[], (400, 400));
        assert!((0..=360).contains(&x) && (0..=388).contains(&y), "({x}, {y})");
    }

    #[test]
    fn the_overlay_has_no_empty_panel_for_wide_or_square_images() {
        use gtpcl_data::transform::{make_view, Augmentation};
        for (w, h) in [(640, 480), (1024, 1024), (300, 900), (192, 192), (900, 120)] {
            let sample = gtpcl_data::Sample {
                id: "t".into(),
                object_id: None,
                format: gtpcl_data::Format::Jacquard,
                rgb: Some(RgbImage::new(w, h)),
                depth: None,
                mask: None,
                rects: Vec::new(),
                dropped: Vec::new(),
            };
            let view = make_view(&sample, gtpcl_data::Framing::Resize, &Augmentation::NONE, 64).unwrap();
            let n = 64 * 64;
            let maps =
                GraspMaps::new(64, 64, vec![0.5; n], vec![1.0; n], vec![0.0; n], vec![0.2; n]).unwrap();
            let g = Grasp { quality: 0.9, ..Grasp::new(w as f64 / 2.0, h as f64 / 2.0, 0.3, 60.0, 20.0) };
            let src = RgbImage::new(w, h);
            let img = source_overlay(&src, &view, &maps, &[g, g], &PostprocessConfig::default());
            let k = MIN_PANEL.div_ceil(w.min(h)).max((3 * MIN_MAP_PANEL + 8).div_ceil(h));
            let side = (h * k - 8) / 3;
            // The picture and a column of three maps as tall as it: nothing empty, and the
            // maps readable.
            assert!(side >= MIN_MAP_PANEL && w.min(h) * k >= MIN_PANEL, "{w}×{h}");
            assert_eq!((img.width, img.height), (w * k + 4 + side, h * k), "{w}×{h}");
        }
    }
}
