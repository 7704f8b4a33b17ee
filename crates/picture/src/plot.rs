//! Line charts as PNG: training curves, accuracy against the annotation ratio. Drawn by
//! `plotters` into an RGB buffer: axes with round ticks, a light grid, one coloured line
//! per series with markers and optional ± bars (clipped to the plot), a legend and a
//! title, in the embedded DejaVu Sans ([`crate::font`]).

use crate::font::{draw_text, FONT};
use gtpcl_data::image::RgbImage;
use plotters::prelude::*;
use std::sync::Once;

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

/// What stopped a chart from being drawn (plotters' own error, as text).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("cannot draw the chart `{title}`: {msg}")]
pub struct PlotError {
    /// The chart's title.
    pub title: String,
    /// What plotters said.
    pub msg: String,
}

/// The family name the embedded font is registered under with plotters.
const FAMILY: &str = "gtpcl-sans";

fn register_font() {
    static ONCE: Once = Once::new();
    // The bytes are the font `crate::font` parses too (its unit test checks they do);
    // were registration to fail, plotters' text calls would return errors, not panic.
    ONCE.call_once(|| drop(plotters::style::register_font(FAMILY, FontStyle::Normal, FONT)));
}

/// The smallest and largest finite value, widened when they coincide.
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

/// A round tick spacing for a span: 1, 2 or 5 × 10^k, about five ticks.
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

/// A tick label with as many decimals as the spacing needs (none for whole steps).
fn fmt_tick(v: f64, step: f64) -> String {
    if step >= 1.0 {
        format!("{v:.0}")
    } else {
        let d = (-step.log10().floor()) as usize;
        format!("{v:.d$}")
    }
}

/// Series with at most this many points get a marker at each point.
const MARKERS_UP_TO: usize = 40;

fn colour(c: [u8; 3]) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// Renders `chart` on a `width × height` white canvas.
pub fn render(chart: &Chart, width: usize, height: usize) -> Result<RgbImage, PlotError> {
    let mut data = vec![255; width * height * 3];
    draw(chart, &mut data, width, height).map_err(|msg| PlotError { title: chart.title.clone(), msg })?;
    let mut img = RgbImage::from_raw(width, height, data);
    if chart.series.iter().all(|s| s.points.iter().all(|p| !(p.0.is_finite() && p.1.is_finite()))) {
        draw_text(&mut img, 70, height as i64 / 2, "no data", [0, 0, 0], 2);
    }
    Ok(img)
}

fn draw(chart: &Chart, buf: &mut [u8], width: usize, height: usize) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<_>| e.to_string();
    register_font();
    let root = BitMapBackend::with_buffer(buf, (width as u32, height as u32)).into_drawing_area();
    let finite = |s: &Series| -> Vec<(usize, (f64, f64))> {
        s.points.iter().copied().enumerate().filter(|(_, p)| p.0.is_finite() && p.1.is_finite()).collect()
    };
    let spread =
        |s: &Series, i: usize| s.spread.as_ref().and_then(|v| v.get(i)).copied().filter(|e| e.is_finite());
    let xs = range(chart.series.iter().flat_map(|s| finite(s).into_iter().map(|(_, p)| p.0)));
    let ys = chart.y_range.or_else(|| {
        range(chart.series.iter().flat_map(|s| {
            finite(s).into_iter().flat_map(move |(i, p)| {
                let e = spread(s, i).unwrap_or(0.0);
                [p.1 - e, p.1 + e]
            })
        }))
    });
    let mut builder = ChartBuilder::on(&root);
    builder.caption(&chart.title, (FAMILY, 17)).margin(12).x_label_area_size(40).y_label_area_size(56);
    let (Some((x0, x1)), Some((y0, y1))) = (xs, ys) else {
        return Ok(());
    };
    let pad = 0.03 * (x1 - x0); // points on the first and last x stay off the axes
    let mut c = builder.build_cartesian_2d(x0 - pad..x1 + pad, y0..y1).map_err(e)?;
    let (xs, ys) = (nice_step(x1 - x0), nice_step(y1 - y0));
    let (x_fmt, y_fmt) = (|v: &f64| fmt_tick(*v, xs), |v: &f64| fmt_tick(*v, ys));
    c.configure_mesh()
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .x_desc(&chart.x_label)
        .y_desc(&chart.y_label)
        .label_style((FAMILY, 12))
        .axis_desc_style((FAMILY, 13))
        .light_line_style(TRANSPARENT)
        .bold_line_style(RGBColor(225, 225, 225))
        .draw()
        .map_err(e)?;
    for (k, s) in chart.series.iter().enumerate() {
        let col = colour(PALETTE[k % PALETTE.len()]);
        let pts = finite(s);
        c.draw_series(LineSeries::new(pts.iter().map(|&(_, p)| p), col.stroke_width(2)))
            .map_err(e)?
            .label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(3)));
        if pts.len() <= MARKERS_UP_TO {
            c.draw_series(pts.iter().map(|&(_, p)| Circle::new(p, 3, col.filled()))).map_err(e)?;
        }
        let clip = |v: f64| v.clamp(y0, y1); // bars stop at the plot edges
        c.draw_series(pts.iter().filter_map(|&(i, (x, y))| {
            let d = spread(s, i)?;
            Some(ErrorBar::new_vertical(x, clip(y - d), clip(y), clip(y + d), col.stroke_width(1), 7))
        }))
        .map_err(e)?;
    }
    if !chart.series.is_empty() {
        c.configure_series_labels()
            .label_font((FAMILY, 12))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_numbers() {
        assert_eq!(nice_step(1.0), 0.2);
        assert_eq!(nice_step(100.0), 20.0);
        assert_eq!(fmt_tick(0.4, 0.2), "0.4");
        assert_eq!(fmt_tick(40.0, 20.0), "40");
    }

    #[test]
    fn lines_are_drawn_in_their_colour_and_empty_charts_say_so() {
        let chart = Chart {
            title: "Loss".into(),
            x_label: "step".into(),
            y_label: "loss".into(),
            series: vec![Series {
                name: "train".into(),
                points: vec![(0.0, 1.0), (10.0, 0.5)],
                spread: None,
            }],
            y_range: None,
        };
        let img = render(&chart, 400, 300).unwrap();
        let blue = img.data.chunks(3).filter(|p| p == &PALETTE[0]).count();
        assert!(blue > 100, "{blue} line pixels");
        let empty = render(&Chart { series: vec![], ..chart }, 200, 150).unwrap();
        assert!(empty.data.contains(&0), "the no-data text is drawn");
    }

    #[test]
    fn titles_are_drawn_in_the_font_and_bad_points_are_left_out() {
        let chart = Chart {
            title: "η = 0.2 ± 0.1".into(),
            x_label: "r".into(),
            y_label: "top-1 %".into(),
            series: vec![Series {
                name: "GT-PCL".into(),
                points: vec![(0.1, 20.0), (0.3, f64::NAN), (0.5, 70.0)],
                spread: Some(vec![50.0, 1.0, f64::INFINITY]),
            }],
            y_range: Some((0.0, 100.0)),
        };
        let img = render(&chart, 400, 300).unwrap();
        // The caption's glyphs: dark pixels in the top band, which is otherwise white.
        let dark = (0..30 * 400).filter(|&i| img.data[3 * i] < 100).count();
        assert!(dark > 30, "{dark} caption pixels");
        // Nothing of the line colour outside the plot area's rows (bars are clipped).
        let stray = (0..12 * 400).filter(|&i| img.data[3 * i..3 * i + 3] == PALETTE[0]).count();
        assert_eq!(stray, 0);
    }
}
