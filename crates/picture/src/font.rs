//! Text for labels on pictures (axes, titles, legends, captions): DejaVu Sans, embedded
//! as a 25 KB subset (ASCII, Latin-1 signs such as ± ° ² ×, Greek, dashes, arrows,
//! ≤ ≥ ≈ ∞ −; licence in `assets/DejaVu-LICENSE.txt`), rasterised by `ab_glyph` with
//! anti-aliased edges blended onto the picture. So "η = 0.2" and "σ" draw as written;
//! a character outside the subset draws as the font's empty box.

use ab_glyph::{point, Font, FontRef, PxScale, ScaleFont};
use gtpcl_data::image::RgbImage;
use std::sync::OnceLock;

/// The embedded font file.
pub(crate) const FONT: &[u8] = include_bytes!("../assets/DejaVuSans-subset.ttf");

/// Pixel size of the font at scale 1 (the em height).
pub const PX: f32 = 12.0;
/// Height of a line of text at scale 1, pixels (ascent to descent).
pub const HEIGHT: usize = 14;

fn font() -> &'static FontRef<'static> {
    static F: OnceLock<FontRef<'static>> = OnceLock::new();
    F.get_or_init(|| FontRef::try_from_slice(FONT).expect("the embedded font parses (a unit test checks it)"))
}

/// The glyphs of `text` laid out on one line from x = 0, with the baseline at `ascent`.
fn layout(text: &str, scale: usize) -> (Vec<ab_glyph::Glyph>, f32) {
    let f = font().as_scaled(PxScale::from(PX * scale.max(1) as f32));
    let mut x = 0.0;
    let mut prev = None;
    let mut out = Vec::with_capacity(text.len());
    for c in text.chars() {
        let id = f.glyph_id(c);
        if let Some(p) = prev {
            x += f.kern(p, id);
        }
        out.push(id.with_scale_and_position(f.scale(), point(x, f.ascent())));
        x += f.h_advance(id);
        prev = Some(id);
    }
    (out, x)
}

/// Width of `text` in pixels at `scale`.
pub fn text_width(text: &str, scale: usize) -> usize {
    layout(text, scale).1.ceil() as usize
}

/// Draws `text` with the top-left corner of its line at (x, y), clipped to the image.
pub fn draw_text(img: &mut RgbImage, x: i64, y: i64, text: &str, colour: [u8; 3], scale: usize) {
    for g in layout(text, scale).0 {
        let Some(outline) = font().outline_glyph(g) else { continue };
        let b = outline.px_bounds();
        outline.draw(|gx, gy, coverage| {
            let (px, py) = (x + b.min.x as i64 + gx as i64, y + b.min.y as i64 + gy as i64);
            if px < 0 || py < 0 || px as usize >= img.width || py as usize >= img.height {
                return;
            }
            let a = coverage.clamp(0.0, 1.0);
            let old = img.get(px as usize, py as usize);
            let mix = |o: u8, c: u8| (o as f32 * (1.0 - a) + c as f32 * a).round() as u8;
            img.put(px, py, [mix(old[0], colour[0]), mix(old[1], colour[1]), mix(old[2], colour[2])]);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ink(img: &RgbImage) -> Vec<(usize, usize)> {
        let mut v = Vec::new();
        for y in 0..img.height {
            for x in 0..img.width {
                if img.get(x, y) != [0, 0, 0] {
                    v.push((x, y));
                }
            }
        }
        v
    }

    #[test]
    fn text_lands_inside_its_box_and_clips() {
        let mut img = RgbImage::new(60, 40);
        draw_text(&mut img, 2, 2, "H", [255, 0, 0], 2);
        let px = ink(&img);
        let w = text_width("H", 2);
        assert!(!px.is_empty());
        assert!(
            px.iter().all(|&(x, y)| (2..3 + w).contains(&x) && (2..2 + 2 * HEIGHT).contains(&y)),
            "{px:?}"
        );
        // The stems of an "H" at 24 px cover whole pixels ((nearly) pure red there) and
        // its edges are anti-aliased.
        assert!(px.iter().any(|&(x, y)| img.get(x, y)[0] >= 250 && img.get(x, y)[1] == 0));
        assert!(px.iter().any(|&(x, y)| (20..200).contains(&img.get(x, y)[0])));
        draw_text(&mut img, 50, 15, "WIDE TEXT", [1, 1, 1], 2); // clipped, no panic
        draw_text(&mut img, -30, -30, "off", [1, 1, 1], 1);
    }

    #[test]
    fn greek_and_signs_have_glyphs_and_widths_grow_with_scale() {
        let f = font();
        for c in "η σ τ θ ± ° ² × → ≤ − 0.2 Aa".chars().filter(|c| *c != ' ') {
            assert_ne!(f.glyph_id(c).0, 0, "{c:?} is missing from the subset");
        }
        let mut img = RgbImage::new(80, 20);
        draw_text(&mut img, 0, 0, "η", [255, 255, 255], 1);
        assert!(!ink(&img).is_empty(), "η draws");
        let (one, two) = (text_width("η = 0.2", 1), text_width("η = 0.2", 2));
        assert!(one > 20 && (2 * one).abs_diff(two) <= 2, "{one} {two}");
    }
}
