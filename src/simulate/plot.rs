//! PNG line plots: plotters draws the grid and the series into an RGB buffer, the built-in
//! bitmap font ([`super::font`]) the title, ticks, axis labels and legend, and the image is
//! encoded as PNG. Same data, same bytes.

use plotters::prelude::*;

use super::SimulateError;
use super::font::{draw_text, text_height, text_width};
use crate::dataset::png::encode_rgb;

/// Default plot size in pixels.
pub const DEFAULT_PLOT_SIZE_PX: (u32, u32) = (720, 480);

/// Margins around the plotting area in pixels: left, right, top, bottom.
const MARGINS_PX: (u32, u32, u32, u32) = (84, 24, 48, 64);

/// Font scale of titles and labels.
const LABEL_SCALE: u32 = 2;

/// Font scale of tick labels and the legend.
const TICK_SCALE: u32 = 1;

/// Ticks per axis (intervals).
const TICKS: usize = 5;

/// Length of a dash and of the gap after it, in pixels.
const DASH_PX: u32 = 8;

/// Line width of the series.
const SERIES_WIDTH_PX: u32 = 2;

/// Text, axes and grid colours.
const INK: [u8; 3] = [20, 20, 20];
const GRID: RGBColor = RGBColor(225, 225, 225);
const AXIS: RGBColor = RGBColor(60, 60, 60);

/// Colours of series, used in turn.
pub const PALETTE: [[u8; 3]; 6] = [
    [214, 39, 40],
    [44, 160, 44],
    [31, 119, 180],
    [255, 127, 14],
    [148, 103, 189],
    [23, 190, 207],
];

/// One line of a plot.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// The legend entry.
    pub label: String,
    /// `[x, y]` points, drawn in order; non-finite points are left out.
    pub points: Vec<[f64; 2]>,
    /// Colour.
    pub colour: [u8; 3],
    /// Dashed (the paper's reference curves) or solid.
    pub dashed: bool,
}

/// A line plot.
#[derive(Clone, Debug, PartialEq)]
pub struct LinePlot {
    /// Title above the plot.
    pub title: String,
    /// Label under the x axis.
    pub x_label: String,
    /// Label left of the y axis (written above it).
    pub y_label: String,
    /// The x range shown.
    pub x_range: (f64, f64),
    /// The y range shown.
    pub y_range: (f64, f64),
    /// The lines.
    pub series: Vec<Series>,
}

/// A tick label with as few decimals as the tick spacing needs.
fn tick_label(value: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10()).ceil().max(0.0) as usize
    };
    format!("{value:.decimals$}")
}

fn plot_error(name: &str, detail: impl std::fmt::Display) -> SimulateError {
    SimulateError::Plot {
        name: name.to_owned(),
        detail: detail.to_string(),
    }
}

/// Draws the plot and encodes it as PNG of `width x height` pixels.
pub fn render_png(plot: &LinePlot, (width, height): (u32, u32)) -> Result<Vec<u8>, SimulateError> {
    let name = plot.title.as_str();
    let (x0, x1) = plot.x_range;
    let (y0, y1) = plot.y_range;
    if !(x0.is_finite() && x1.is_finite() && y0.is_finite() && y1.is_finite() && x1 > x0 && y1 > y0)
    {
        return Err(plot_error(
            name,
            format!("empty or invalid range x {x0}..{x1}, y {y0}..{y1}"),
        ));
    }
    let (left, right, top, bottom) = MARGINS_PX;
    if width <= left + right || height <= top + bottom {
        return Err(plot_error(name, format!("{width}x{height} is too small")));
    }
    let mut rgb = vec![255u8; 3 * width as usize * height as usize];
    // Ticks and the series' legend positions in pixels, found while plotters draws.
    let mut x_ticks: Vec<(i32, String)> = Vec::new();
    let mut y_ticks: Vec<(i32, String)> = Vec::new();
    let area_px;
    {
        let backend = BitMapBackend::with_buffer(&mut rgb, (width, height));
        let root = backend.into_drawing_area();
        let mut chart = ChartBuilder::on(&root)
            .margin_left(left)
            .margin_right(right)
            .margin_top(top)
            .margin_bottom(bottom)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| plot_error(name, e))?;
        let x_step = (x1 - x0) / TICKS as f64;
        let y_step = (y1 - y0) / TICKS as f64;
        for i in 0..=TICKS {
            let x = x0 + i as f64 * x_step;
            let y = y0 + i as f64 * y_step;
            chart
                .draw_series(LineSeries::new([(x, y0), (x, y1)], GRID))
                .map_err(|e| plot_error(name, e))?;
            chart
                .draw_series(LineSeries::new([(x0, y), (x1, y)], GRID))
                .map_err(|e| plot_error(name, e))?;
            x_ticks.push((chart.backend_coord(&(x, y0)).0, tick_label(x, x_step)));
            y_ticks.push((chart.backend_coord(&(x0, y)).1, tick_label(y, y_step)));
        }
        chart
            .draw_series(LineSeries::new([(x0, y1), (x0, y0), (x1, y0)], AXIS))
            .map_err(|e| plot_error(name, e))?;
        for s in &plot.series {
            let colour = RGBColor(s.colour[0], s.colour[1], s.colour[2]);
            let style = colour.stroke_width(SERIES_WIDTH_PX);
            let points: Vec<(f64, f64)> = s
                .points
                .iter()
                .filter(|p| p[0].is_finite() && p[1].is_finite())
                .map(|p| (p[0].clamp(x0, x1), p[1].clamp(y0, y1)))
                .collect();
            if s.dashed {
                chart
                    .draw_series(DashedLineSeries::new(points, DASH_PX, DASH_PX, style))
                    .map_err(|e| plot_error(name, e))?;
            } else {
                chart
                    .draw_series(LineSeries::new(points, style))
                    .map_err(|e| plot_error(name, e))?;
            }
        }
        area_px = (
            chart.backend_coord(&(x0, y1)),
            chart.backend_coord(&(x1, y0)),
        );
        root.present().map_err(|e| plot_error(name, e))?;
    }
    let ((px0, py0), (px1, py1)) = area_px;
    let text = |rgb: &mut [u8], x: i64, y: i64, s: &str, scale: u32| {
        draw_text(rgb, width, height, (x, y), s, INK, scale);
    };
    let tick_h = i64::from(text_height(TICK_SCALE));
    for (x, label) in &x_ticks {
        let w = i64::from(text_width(label, TICK_SCALE));
        text(
            &mut rgb,
            i64::from(*x) - w / 2,
            i64::from(py1) + 6,
            label,
            TICK_SCALE,
        );
    }
    for (y, label) in &y_ticks {
        let w = i64::from(text_width(label, TICK_SCALE));
        text(
            &mut rgb,
            i64::from(px0) - 6 - w,
            i64::from(*y) - tick_h / 2,
            label,
            TICK_SCALE,
        );
    }
    let label_h = i64::from(text_height(LABEL_SCALE));
    let title_w = i64::from(text_width(&plot.title, LABEL_SCALE));
    text(
        &mut rgb,
        (i64::from(width) - title_w) / 2,
        (i64::from(top) - label_h) / 2 - 4,
        &plot.title,
        LABEL_SCALE,
    );
    let xl_w = i64::from(text_width(&plot.x_label, LABEL_SCALE));
    text(
        &mut rgb,
        i64::from(px0 + px1) / 2 - xl_w / 2,
        i64::from(py1) + 6 + tick_h + 10,
        &plot.x_label,
        LABEL_SCALE,
    );
    text(
        &mut rgb,
        8,
        i64::from(py0) - label_h - 6,
        &plot.y_label,
        TICK_SCALE.max(1),
    );
    // Legend, bottom right inside the plotting area.
    let line_px: i64 = 24;
    let row_h = tick_h + 6;
    let legend_w = plot
        .series
        .iter()
        .map(|s| i64::from(text_width(&s.label, TICK_SCALE)))
        .max()
        .unwrap_or(0)
        + line_px
        + 12;
    let mut y = i64::from(py1) - 8 - row_h * plot.series.len() as i64;
    let x = i64::from(px1) - 8 - legend_w;
    for s in &plot.series {
        for dx in 0..line_px {
            if s.dashed && (dx / i64::from(DASH_PX / 2)) % 2 == 1 {
                continue;
            }
            for dy in 0..i64::from(SERIES_WIDTH_PX) {
                let (px, py) = (x + dx, y + tick_h / 2 + dy);
                if px >= 0 && py >= 0 && px < i64::from(width) && py < i64::from(height) {
                    let i = 3 * (py as usize * width as usize + px as usize);
                    rgb[i..i + 3].copy_from_slice(&s.colour);
                }
            }
        }
        text(&mut rgb, x + line_px + 6, y, &s.label, TICK_SCALE);
        y += row_h;
    }
    encode_rgb(width, height, &rgb).map_err(|e| plot_error(name, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_are_deterministic_pngs_of_the_asked_size() {
        let plot = LinePlot {
            title: "Acc_Rt".to_owned(),
            x_label: "threshold".to_owned(),
            y_label: "Acc_Rt".to_owned(),
            x_range: (0.0, 1.0),
            y_range: (0.0, 1.0),
            series: vec![
                Series {
                    label: "f GT".to_owned(),
                    points: vec![[0.0, 0.0], [0.5, 0.9], [1.0, 1.0]],
                    colour: PALETTE[0],
                    dashed: false,
                },
                Series {
                    label: "paper".to_owned(),
                    points: vec![[0.0, 0.0], [0.5, f64::NAN], [1.0, 0.8]],
                    colour: PALETTE[1],
                    dashed: true,
                },
            ],
        };
        let a = render_png(&plot, (320, 240)).expect("draws");
        assert_eq!(a, render_png(&plot, (320, 240)).expect("draws"));
        let decoded = image::load_from_memory(&a).expect("valid PNG");
        assert_eq!((decoded.width(), decoded.height()), (320, 240));
        // The red series is drawn somewhere.
        let rgb = decoded.to_rgb8();
        assert!(rgb.pixels().any(|p| p.0 == PALETTE[0]));
        let bad = LinePlot {
            x_range: (1.0, 1.0),
            ..plot
        };
        assert!(render_png(&bad, (320, 240)).is_err());
    }
}
