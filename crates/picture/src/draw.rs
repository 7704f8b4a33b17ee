//! Drawing primitives: colour maps, lines, grasp rectangles, panels side by side.

use gtpcl_data::image::RgbImage;
use gtpcl_grasp::GraspRect;

/// Colours of drawn rectangles: the jaw (finger) edges and the opening-axis edges.
pub const JAW_COLOUR: [u8; 3] = [230, 40, 40];
/// Colour of the opening-axis edges.
pub const OPENING_COLOUR: [u8; 3] = [40, 120, 255];

/// Viridis-like colour of `t` in `[0, 1]`.
pub fn viridis(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    lerp_stops(&STOPS, t)
}

/// Blue–white–red colour of `t` in `[−1, 1]`.
pub fn diverging(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 3] = [[40.0, 70.0, 200.0], [245.0, 245.0, 245.0], [200.0, 40.0, 40.0]];
    lerp_stops(&STOPS, (t + 1.0) / 2.0)
}

/// A cyclic colour of an angle `θ` in radians, period π (a grasp at θ and at θ ± π is the
/// same grasp): a hue wheel over 2θ, so −90° and +90° — the same vertical grasp — share a
/// colour and near-vertical grasps on either side look alike. 0° red, ±45° yellow-green /
/// violet, ±90° cyan.
pub fn cyclic(theta: f32) -> [u8; 3] {
    if !theta.is_finite() {
        return [0, 0, 0];
    }
    let h = (2.0 * theta).rem_euclid(std::f32::consts::TAU) / std::f32::consts::TAU * 6.0;
    let x = 1.0 - ((h % 2.0) - 1.0).abs();
    let (r, g, b) = match h as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    let c = |v: f32| (40.0 + 200.0 * v).round() as u8;
    [c(r), c(g), c(b)]
}

fn lerp_stops(stops: &[[f32; 3]], t: f32) -> [u8; 3] {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let f = t * (stops.len() - 1) as f32;
    let i = (f.floor() as usize).min(stops.len() - 2);
    let u = f - i as f32;
    let c = |k: usize| (stops[i][k] * (1.0 - u) + stops[i + 1][k] * u).round() as u8;
    [c(0), c(1), c(2)]
}

/// A map drawn through a colour function.
pub fn colour_map(values: &[f32], size: usize, f: impl Fn(f32) -> [u8; 3]) -> RgbImage {
    let mut img = RgbImage::new(size, size);
    for (i, &v) in values.iter().enumerate() {
        img.data[3 * i..3 * i + 3].copy_from_slice(&f(v));
    }
    img
}

/// A straight line of the given thickness (Bresenham, clipped).
pub fn draw_line(img: &mut RgbImage, a: [f64; 2], b: [f64; 2], c: [u8; 3], thick: i64) {
    if !(a.iter().chain(&b).all(|v| v.is_finite() && v.abs() < 1e6)) {
        return;
    }
    let (mut x0, mut y0) = (a[0].round() as i64, a[1].round() as i64);
    let (x1, y1) = (b[0].round() as i64, b[1].round() as i64);
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let mut err = dx + dy;
    let r = thick / 2;
    loop {
        for oy in -r..=(thick - 1 - r) {
            for ox in -r..=(thick - 1 - r) {
                img.put(x0 + ox, y0 + oy, c);
            }
        }
        if x0 == x1 && y0 == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x0 += sx;
        }
        if e2 <= dx {
            err += dx;
            y0 += sy;
        }
    }
}

/// Draws a rectangle: jaw edges (p1→p2, p3→p0) in `jaw`, opening edges in `opening`.
pub fn draw_rect(img: &mut RgbImage, r: &GraspRect, opening: [u8; 3], jaw: [u8; 3]) {
    let c = r.corners;
    draw_line(img, c[0], c[1], opening, 1);
    draw_line(img, c[2], c[3], opening, 1);
    draw_line(img, c[1], c[2], jaw, 2);
    draw_line(img, c[3], c[0], jaw, 2);
}

/// Lays panels out left to right with a gap, on a dark background.
pub fn hstack(panels: &[RgbImage], gap: usize) -> RgbImage {
    let h = panels.iter().map(|p| p.height).max().unwrap_or(0);
    let w = panels.iter().map(|p| p.width).sum::<usize>() + gap * panels.len().saturating_sub(1);
    let mut out = RgbImage::from_raw(w, h, vec![24; w * h * 3]);
    let mut x = 0;
    for p in panels {
        out.blit(p, x, 0);
        x += p.width + gap;
    }
    out
}

/// Lays rows of panels top to bottom with a gap.
pub fn vstack(rows: &[RgbImage], gap: usize) -> RgbImage {
    let w = rows.iter().map(|p| p.width).max().unwrap_or(0);
    let h = rows.iter().map(|p| p.height).sum::<usize>() + gap * rows.len().saturating_sub(1);
    let mut out = RgbImage::from_raw(w, h, vec![24; w * h * 3]);
    let mut y = 0;
    for p in rows {
        out.blit(p, 0, y);
        y += p.height + gap;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_maps() {
        let mut img = RgbImage::new(10, 10);
        draw_line(&mut img, [0.0, 0.0], [9.0, 9.0], [255, 0, 0], 1);
        assert_eq!(img.get(5, 5), [255, 0, 0]);
        assert_eq!(img.get(5, 4), [0, 0, 0]);
        draw_line(&mut img, [f64::NAN, 0.0], [9.0, 9.0], [0, 255, 0], 1);
        assert_eq!(viridis(0.0), [68, 1, 84]);
        assert_eq!(viridis(1.0), [253, 231, 37]);
        assert_eq!(diverging(0.0), [245, 245, 245]);
        let s = hstack(&[RgbImage::new(3, 2), RgbImage::new(4, 5)], 1);
        assert_eq!((s.width, s.height), (8, 5));
    }

    #[test]
    fn the_angle_colours_wrap_at_a_half_turn() {
        use std::f32::consts::{FRAC_PI_2, PI};
        assert_eq!(cyclic(FRAC_PI_2 - 1e-4), cyclic(-FRAC_PI_2 + 1e-4), "two near-vertical grasps");
        assert_eq!(cyclic(0.3), cyclic(0.3 + PI));
        assert_eq!(cyclic(0.0), [240, 40, 40]);
        assert_ne!(cyclic(0.0), cyclic(FRAC_PI_2));
    }
}
