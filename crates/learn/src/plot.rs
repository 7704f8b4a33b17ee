//! Line charts as PNG: training curves, accuracy against annotation ratio. Axes with
//! ticks and numbers, one coloured line per series with markers and optional ± bars,
//! a legend and a title. No tensor engine.

use gtpcl_data::font::{draw_text, text_width, HEIGHT};
use gtpcl_data::image::RgbImage;
use gtpcl_data::viz::draw_line;

/// Distinct line colours.
pub const PALETTE: [[u8; 3]; 6] =
    [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75]];

/// One line.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// (x, y) points, drawn in order.
    pub points: Vec<(f64, f64)>,
    /// Half-height of an error bar per point (e.g. the std over seeds), if any.
    pub spread: Option<Vec<f64>>,
}

/// A chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Chart {
    /// Title above the plot.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
    /// Fixed y range, else fitted to the data.
    pub y_range: Option<(f64, f64)>,
}

fn nice_step(span: f64) -> f64 {
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    mag * if f < 1.5 {
        1.0
    } else if f < 3.0 {
        2.0
    } else if f < 7.0 {
        5.0
    } else {
        10.0
    }
}

fn fmt_tick(v: f64, step: f64) -> String {
    if step >= 1.0 {
        format!("{v:.0}")
    } else {
        let d = (-step.log10().floor()) as usize;
        format!("{v:.d$}")
    }
}

fn range(vals: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = vals
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return None;
    }
    if hi - lo < 1e-12 {
        let pad = if lo.abs() > 0.0 { lo.abs() * 0.1 } else { 1.0 };
        return Some((lo - pad, hi + pad));
    }
    Some((lo, hi))
}

/// Renders `chart` on a `width × height` white canvas.
pub fn render(chart: &Chart, width: usize, height: usize) -> RgbImage {
    let mut img = RgbImage::from_raw(width, height, vec![255; width * height * 3]);
    let black = [0, 0, 0];
    let grey = [220, 220, 220];
    let (left, right, top, bottom) = (70i64, 20i64, 44i64, 45i64);
    let (pw, ph) = (width as i64 - left - right, height as i64 - top - bottom);
    draw_text(&mut img, left, 4, &chart.title, black, 2);
    let xs = range(chart.series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let ys = chart.y_range.or_else(|| {
        range(chart.series.iter().flat_map(|s| {
            s.points.iter().enumerate().flat_map(move |(i, p)| {
                let e = s.spread.as_ref().and_then(|v| v.get(i)).copied().unwrap_or(0.0);
                [p.1 - e, p.1 + e]
            })
        }))
    });
    let (Some((x0, x1)), Some((y0, y1))) = (xs, ys) else {
        draw_text(&mut img, left, top + ph / 2, "no data", black, 2);
        return img;
    };
    let px = |x: f64| left as f64 + (x - x0) / (x1 - x0) * pw as f64;
    let py = |y: f64| (top + ph) as f64 - (y - y0) / (y1 - y0) * ph as f64;
    for (step, horizontal) in [(nice_step(y1 - y0), true), (nice_step(x1 - x0), false)] {
        let (lo, hi) = if horizontal { (y0, y1) } else { (x0, x1) };
        let mut v = (lo / step).ceil() * step;
        while v <= hi + step * 1e-9 {
            let label = fmt_tick(v, step);
            if horizontal {
                let y = py(v);
                draw_line(&mut img, [left as f64, y], [(left + pw) as f64, y], grey, 1);
                let w = text_width(&label, 1) as i64;
                draw_text(&mut img, left - 6 - w, y as i64 - HEIGHT as i64 / 2, &label, black, 1);
            } else {
                let x = px(v);
                draw_line(&mut img, [x, (top + ph) as f64], [x, (top + ph + 4) as f64], black, 1);
                let w = text_width(&label, 1) as i64;
                draw_text(&mut img, x as i64 - w / 2, top + ph + 8, &label, black, 1);
            }
            v += step;
        }
    }
    let (l, t, r, b) = (left as f64, top as f64, (left + pw) as f64, (top + ph) as f64);
    draw_line(&mut img, [l, b], [r, b], black, 1);
    draw_line(&mut img, [l, t], [l, b], black, 1);
    let xw = text_width(&chart.x_label, 1) as i64;
    draw_text(&mut img, left + pw / 2 - xw / 2, top + ph + 24, &chart.x_label, black, 1);
    draw_text(&mut img, 4, top - HEIGHT as i64 - 2, &chart.y_label, black, 1);
    for (k, s) in chart.series.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let pts: Vec<[f64; 2]> = s.points.iter().map(|&(x, y)| [px(x), py(y)]).collect();
        for w in pts.windows(2) {
            draw_line(&mut img, w[0], w[1], c, 2);
        }
        for (i, p) in pts.iter().enumerate() {
            draw_line(&mut img, [p[0] - 2.0, p[1]], [p[0] + 2.0, p[1]], c, 3);
            if let Some(e) = s.spread.as_ref().and_then(|v| v.get(i)) {
                let clamp = |v: f64| v.clamp(t, b); // bars stop at the plot edges
                let (lo, hi) = (clamp(py(s.points[i].1 - e)), clamp(py(s.points[i].1 + e)));
                draw_line(&mut img, [p[0], lo], [p[0], hi], c, 1);
                draw_line(&mut img, [p[0] - 3.0, lo], [p[0] + 3.0, lo], c, 1);
                draw_line(&mut img, [p[0] - 3.0, hi], [p[0] + 3.0, hi], c, 1);
            }
        }
        let ly = top + 6 + k as i64 * (HEIGHT as i64 + 6);
        let lx = left + pw - 150;
        let mid = (ly + HEIGHT as i64 / 2) as f64;
        draw_line(&mut img, [lx as f64, mid], [(lx + 16) as f64, mid], c, 3);
        draw_text(&mut img, lx + 22, ly, &s.name, black, 1);
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_are_drawn_in_their_colour_and_empty_charts_say_so() {
        let chart = Chart {
            title: "LOSS".into(),
            x_label: "step".into(),
            y_label: "LOSS".into(),
            series: vec![Series {
                name: "TRAIN".into(),
                points: vec![(0.0, 1.0), (10.0, 0.5)],
                spread: None,
            }],
            y_range: None,
        };
        let img = render(&chart, 400, 300);
        let blue = img.data.chunks(3).filter(|p| p == &PALETTE[0]).count();
        assert!(blue > 100, "{blue} line pixels");
        let empty = render(&Chart { series: vec![], ..chart }, 200, 150);
        assert!(empty.data.contains(&0), "the NO DATA text is drawn");
    }

    #[test]
    fn ticks_are_round_numbers() {
        assert_eq!(nice_step(1.0), 0.2);
        assert_eq!(nice_step(100.0), 20.0);
        assert_eq!(fmt_tick(0.4, 0.2), "0.4");
    }
}
