//! PNG line plots for the reports: one or more panels sharing a legend, drawn into an RGB
//! buffer and encoded as PNG. Same data, same bytes.
//!
//! Layout: the title on top, the panels in a grid, the legend in its own column right of the
//! panels (never over data). Each panel has a full frame, outward ticks at round values
//! ([`nice_ticks`]: steps of 1, 2 or 5 times a power of ten, the axis range widened to the
//! outer ticks), light grid lines, tick labels and axis labels in DejaVu Sans ([`super::font`]).
//!
//! A series has its own [`Style`]: colour, dash pattern and hollow marker shape, twelve
//! combinations in [`STYLES`] that differ in all three. Lines are anti-aliased (coverage of a
//! round-capped stroke of the stated width); markers sit on every point of a short series
//! (at most [`MARKER_EVERY_POINT_MAX`] points) and otherwise at [`MARKERS_PER_SERIES`] places
//! along the line, staggered between the series of a panel, so that curves which coincide still
//! show every series' markers and the gaps of the dashed lines show the lines below them.

use super::SimulateError;
use super::font::{self, TextMask, blend, blit};
use crate::dataset::png::encode_rgb;

/// Default size of a one-panel plot in pixels (the legend column included).
pub const DEFAULT_PLOT_SIZE_PX: (u32, u32) = (900, 520);

/// Series with at most this many points get a marker on every point.
pub const MARKER_EVERY_POINT_MAX: usize = 12;

/// Markers along a longer series.
pub const MARKERS_PER_SERIES: usize = 5;

/// Text sizes in pixels (line height).
const TITLE_PX: f32 = 21.0;
const PANEL_TITLE_PX: f32 = 17.0;
const LABEL_PX: f32 = 17.0;
const TICK_PX: f32 = 15.0;
const LEGEND_PX: f32 = 15.0;

/// Space around the figure, between its parts and around text, in pixels.
const PAD_PX: i64 = 12;
/// Length of the outward tick marks.
const TICK_LEN_PX: i64 = 5;
/// Gap between a tick mark and its label.
const TICK_GAP_PX: i64 = 4;
/// Length of the line sample in a legend row.
const LEGEND_SAMPLE_PX: f64 = 40.0;
/// Height of a legend row.
const LEGEND_ROW_PX: i64 = 24;

/// Stroke width of the series.
const SERIES_WIDTH_PX: f64 = 2.0;
/// Marker radius of the first series, the growth per series (in fours: markers of points that
/// coincide nest instead of covering each other), and the width of the outline.
const MARKER_RADIUS_PX: f64 = 4.0;
const MARKER_GROWTH_PX: f64 = 1.1;
const MARKER_WIDTH_PX: f64 = 1.6;

/// The marker radius of the series at `index` in the legend.
fn marker_radius(index: usize) -> f64 {
    MARKER_RADIUS_PX + MARKER_GROWTH_PX * (index % 4) as f64
}

/// Ticks per axis the tick generator aims for, and the bounds it keeps to.
const TARGET_TICKS: usize = 6;
/// Fewest ticks of an axis.
pub const MIN_TICKS: usize = 4;
/// Most ticks of an axis.
pub const MAX_TICKS: usize = 10;

/// Text, frame and grid colours.
const INK: [u8; 3] = [25, 25, 25];
const FRAME: [u8; 3] = [60, 60, 60];
const GRID: [u8; 3] = [228, 228, 228];
const LEGEND_FRAME: [u8; 3] = [190, 190, 190];
const WHITE: [u8; 3] = [255, 255, 255];

/// How a line is drawn between the points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dash {
    /// A continuous line.
    Solid,
    /// Long dashes.
    Dashed,
    /// Round dots.
    Dotted,
    /// Dashes and dots in turn.
    DashDot,
}

impl Dash {
    /// On and off lengths in pixels along the line, repeated; empty for a solid line. A zero
    /// "on" length draws a round dot (the stroke's caps).
    fn pattern(self) -> &'static [f64] {
        match self {
            Dash::Solid => &[],
            Dash::Dashed => &[10.0, 6.0],
            Dash::Dotted => &[0.0, 5.0],
            Dash::DashDot => &[10.0, 5.0, 0.0, 5.0],
        }
    }
}

/// The hollow marker drawn on a series.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Marker {
    /// A circle.
    Circle,
    /// A square.
    Square,
    /// A triangle pointing up.
    TriangleUp,
    /// A diamond.
    Diamond,
    /// A triangle pointing down.
    TriangleDown,
    /// A diagonal cross.
    Cross,
}

/// How a series looks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Style {
    /// Line and marker colour.
    pub colour: [u8; 3],
    /// Dash pattern.
    pub dash: Dash,
    /// Marker shape.
    pub marker: Marker,
}

const fn style(colour: [u8; 3], dash: Dash, marker: Marker) -> Style {
    Style {
        colour,
        dash,
        marker,
    }
}

/// Twelve series styles, each differing from every other in colour and in the pair of dash
/// pattern and marker. The first three take the three solid-to-dotted patterns, the next three
/// the darker shades of the same hues dash-dotted (a value and its reference: simulated and
/// paper); the rest cycle on.
pub const STYLES: [Style; 12] = [
    style([31, 119, 180], Dash::Solid, Marker::Circle),
    style([255, 127, 14], Dash::Dashed, Marker::Square),
    style([44, 160, 44], Dash::Dotted, Marker::TriangleUp),
    style([16, 56, 110], Dash::DashDot, Marker::Diamond),
    style([160, 76, 0], Dash::DashDot, Marker::TriangleDown),
    style([20, 90, 30], Dash::DashDot, Marker::Cross),
    style([214, 39, 40], Dash::Solid, Marker::Diamond),
    style([148, 103, 189], Dash::Dashed, Marker::TriangleDown),
    style([23, 170, 190], Dash::Dotted, Marker::Cross),
    style([120, 20, 22], Dash::DashDot, Marker::Square),
    style([75, 44, 111], Dash::Solid, Marker::TriangleUp),
    style([12, 100, 110], Dash::Dashed, Marker::Circle),
];

/// One line of a plot.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// The legend entry.
    pub label: String,
    /// `[x, y]` points, drawn in order; a non-finite point breaks the line.
    pub points: Vec<[f64; 2]>,
    /// How it looks.
    pub style: Style,
}

/// One panel: axes and the lines in them.
#[derive(Clone, Debug, PartialEq)]
pub struct LinePlot {
    /// Title above the panel (of the figure, for a one-panel figure); may be empty.
    pub title: String,
    /// Label under the x axis.
    pub x_label: String,
    /// Label left of the y axis, reading upwards.
    pub y_label: String,
    /// The x range the data needs; the axis widens it to round ticks.
    pub x_range: (f64, f64),
    /// The y range the data needs; the axis widens it to round ticks.
    pub y_range: (f64, f64),
    /// The lines.
    pub series: Vec<Series>,
}

/// Panels in a grid under one title, with one legend for all of them (entries in first
/// appearance, one per label).
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// Title above the panels.
    pub title: String,
    /// The panels, row by row.
    pub panels: Vec<LinePlot>,
    /// Panels per row.
    pub columns: usize,
}

/// Round tick positions of an axis.
#[derive(Clone, Debug, PartialEq)]
pub struct Ticks {
    /// The tick spacing: 1, 2 or 5 times a power of ten.
    pub step: f64,
    /// The tick values, ascending; the first at or below the range's start, the last at or
    /// above its end.
    pub values: Vec<f64>,
}

impl Ticks {
    /// The axis range: first to last tick.
    pub fn range(&self) -> (f64, f64) {
        (
            self.values.first().copied().unwrap_or(0.0),
            self.values.last().copied().unwrap_or(1.0),
        )
    }

    /// A tick label with as many decimals as the step needs (none for steps of 1 and more).
    pub fn label(&self, value: f64) -> String {
        let decimals = (-self.step.log10().floor()).max(0.0) as usize;
        let text = format!("{value:.decimals$}");
        // No "-0" for a tick that is zero up to rounding.
        if text
            .trim_start_matches('-')
            .chars()
            .all(|c| c == '0' || c == '.')
        {
            text.trim_start_matches('-').to_owned()
        } else {
            text
        }
    }
}

/// Round ticks covering `[lo, hi]`: the "nice numbers" rule. Of the steps `{1, 2, 5} x 10^k`
/// that give between [`MIN_TICKS`] and [`MAX_TICKS`] ticks from `floor(lo / step)` to
/// `ceil(hi / step)`, the one whose count is nearest six (the larger step on a tie). A range
/// that is empty or not finite is widened to one around its value first.
pub fn nice_ticks(lo: f64, hi: f64) -> Ticks {
    let (mut lo, mut hi) = if lo.is_finite() && hi.is_finite() {
        (lo.min(hi), lo.max(hi))
    } else {
        (0.0, 1.0)
    };
    if hi - lo <= f64::EPSILON * hi.abs().max(lo.abs()).max(1.0) {
        let half = if lo == 0.0 { 1.0 } else { 0.1 * lo.abs() };
        (lo, hi) = (lo - half, hi + half);
    }
    let span = hi - lo;
    let mut best: Option<(usize, f64, i64, i64)> = None;
    let top = span.log10().floor() as i32 + 1;
    for k in (top - 3..=top).rev() {
        for m in [5.0, 2.0, 1.0] {
            let step = m * 10f64.powi(k);
            // A little slack so that 0.3 / 0.1 counts as 3, not 2.9999.
            let first = (lo / step + 1e-9).floor() as i64;
            let last = (hi / step - 1e-9).ceil() as i64;
            let count = (last - first + 1) as usize;
            if !(MIN_TICKS..=MAX_TICKS).contains(&count) {
                continue;
            }
            let better = match best {
                None => true,
                Some((c, ..)) => count.abs_diff(TARGET_TICKS) < c.abs_diff(TARGET_TICKS),
            };
            if better {
                best = Some((count, step, first, last));
            }
        }
    }
    let (_, step, first, last) = best.unwrap_or_else(|| {
        // Unreachable for finite spans (some step gives 4 to 10 ticks); kept total.
        let step = 10f64.powi(top - 1);
        (
            0,
            step,
            (lo / step).floor() as i64,
            (hi / step).ceil() as i64,
        )
    });
    Ticks {
        step,
        values: (first..=last).map(|i| i as f64 * step).collect(),
    }
}

/// A rectangle in pixels, `[x0, x1) x [y0, y1)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    /// Left edge.
    pub x0: i64,
    /// Top edge.
    pub y0: i64,
    /// Right edge (exclusive).
    pub x1: i64,
    /// Bottom edge (exclusive).
    pub y1: i64,
}

impl Rect {
    /// Whether the two rectangles share a pixel.
    pub fn intersects(&self, other: &Rect) -> bool {
        self.x0 < other.x1 && other.x0 < self.x1 && self.y0 < other.y1 && other.y0 < self.y1
    }

    fn grown(&self, by: i64) -> Rect {
        Rect {
            x0: self.x0 - by,
            y0: self.y0 - by,
            x1: self.x1 + by,
            y1: self.y1 + by,
        }
    }
}

/// Where the parts of a figure go.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// The data area of each panel (inside the frame), in the figure's order.
    pub data: Vec<Rect>,
    /// The legend box (empty when there is nothing to list).
    pub legend: Option<Rect>,
    /// The ticks of each panel: x, y.
    pub ticks: Vec<(Ticks, Ticks)>,
}

fn plot_error(name: &str, detail: impl std::fmt::Display) -> SimulateError {
    SimulateError::Plot {
        name: name.to_owned(),
        detail: detail.to_string(),
    }
}

/// The legend entries of a figure: one per label, in first appearance.
fn legend_entries(figure: &Figure) -> Vec<(&str, Style)> {
    let mut entries: Vec<(&str, Style)> = Vec::new();
    for s in figure.panels.iter().flat_map(|p| &p.series) {
        if !entries.iter().any(|(l, _)| *l == s.label) {
            entries.push((&s.label, s.style));
        }
    }
    entries
}

fn text_w(text: &str, size_px: f32) -> i64 {
    font::text_width(text, size_px).ceil() as i64
}

fn text_h(size_px: f32) -> i64 {
    i64::from(font::text_height(size_px))
}

/// Lays a figure out on `width x height` pixels.
pub fn layout(figure: &Figure, (width, height): (u32, u32)) -> Result<Layout, SimulateError> {
    let name = figure.title.as_str();
    if figure.panels.is_empty() {
        return Err(plot_error(name, "no panels"));
    }
    let mut ticks = Vec::new();
    for p in &figure.panels {
        let ((x0, x1), (y0, y1)) = (p.x_range, p.y_range);
        if !(x0.is_finite() && x1.is_finite() && y0.is_finite() && y1.is_finite())
            || x1 <= x0
            || y1 < y0
        {
            return Err(plot_error(
                name,
                format!("empty or invalid range x {x0}..{x1}, y {y0}..{y1}"),
            ));
        }
        ticks.push((nice_ticks(x0, x1), nice_ticks(y0, y1)));
    }
    let entries = legend_entries(figure);
    let legend_w = entries
        .iter()
        .map(|(l, _)| text_w(l, LEGEND_PX))
        .max()
        .map(|w| w + LEGEND_SAMPLE_PX as i64 + 3 * PAD_PX / 2 + PAD_PX);
    let columns = figure.columns.clamp(1, figure.panels.len());
    let rows = figure.panels.len().div_ceil(columns);
    let (w, h) = (i64::from(width), i64::from(height));
    let title_h = if figure.title.is_empty() {
        PAD_PX
    } else {
        text_h(TITLE_PX) + 2 * PAD_PX
    };
    let legend_space = legend_w.map_or(0, |lw| lw + PAD_PX);
    let cell_w = (w - PAD_PX - legend_space) / columns as i64;
    let cell_h = (h - title_h) / rows as i64;
    let y_tick_w = figure
        .panels
        .iter()
        .zip(&ticks)
        .flat_map(|(_, (_, yt))| yt.values.iter().map(|&v| text_w(&yt.label(v), TICK_PX)))
        .max()
        .unwrap_or(0);
    let left = PAD_PX + text_h(LABEL_PX) + PAD_PX + y_tick_w + TICK_GAP_PX + TICK_LEN_PX;
    let bottom =
        TICK_LEN_PX + TICK_GAP_PX + text_h(TICK_PX) + PAD_PX / 2 + text_h(LABEL_PX) + PAD_PX;
    let panel_title = figure.panels.len() > 1 && figure.panels.iter().any(|p| !p.title.is_empty());
    let top = if panel_title {
        text_h(PANEL_TITLE_PX) + PAD_PX / 2
    } else {
        PAD_PX / 2
    };
    let mut data = Vec::new();
    for i in 0..figure.panels.len() {
        let (c, r) = ((i % columns) as i64, (i / columns) as i64);
        let cx = PAD_PX + c * cell_w;
        let cy = title_h + r * cell_h;
        let rect = Rect {
            x0: cx + left,
            y0: cy + top,
            x1: cx + cell_w - PAD_PX,
            y1: cy + cell_h - bottom,
        };
        if rect.x1 - rect.x0 < 40 || rect.y1 - rect.y0 < 40 {
            return Err(plot_error(name, format!("{width}x{height} is too small")));
        }
        data.push(rect);
    }
    let legend = legend_w.map(|lw| {
        let x0 = w - PAD_PX - lw;
        let y0 = data[0].y0;
        Rect {
            x0,
            y0,
            x1: x0 + lw,
            y1: y0 + PAD_PX / 2 + LEGEND_ROW_PX * entries.len() as i64 + PAD_PX / 2,
        }
    });
    if let Some(l) = &legend
        && (l.y1 > h || data.iter().any(|d| d.grown(TICK_LEN_PX).intersects(l)))
    {
        return Err(plot_error(
            name,
            format!("{width}x{height} has no room for the legend"),
        ));
    }
    Ok(Layout {
        data,
        legend,
        ticks,
    })
}

/// An RGB8 image being drawn.
struct Canvas {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl Canvas {
    fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            rgb: vec![255; 3 * width as usize * height as usize],
        }
    }

    fn blend(&mut self, x: i64, y: i64, colour: [u8; 3], alpha: f32) {
        if x < 0 || y < 0 || x >= i64::from(self.width) || y >= i64::from(self.height) {
            return;
        }
        let i = 3 * (y as usize * self.width as usize + x as usize);
        blend(&mut self.rgb[i..i + 3], colour, alpha);
    }

    fn fill(&mut self, r: Rect, colour: [u8; 3]) {
        for y in r.y0..r.y1 {
            for x in r.x0..r.x1 {
                self.blend(x, y, colour, 1.0);
            }
        }
    }

    /// A one-pixel line along a row or column, ends included.
    fn rule(&mut self, (xa, ya): (i64, i64), (xb, yb): (i64, i64), colour: [u8; 3]) {
        for y in ya.min(yb)..=ya.max(yb) {
            for x in xa.min(xb)..=xa.max(xb) {
                self.blend(x, y, colour, 1.0);
            }
        }
    }

    fn frame(&mut self, r: Rect, colour: [u8; 3]) {
        self.rule((r.x0, r.y0), (r.x1 - 1, r.y0), colour);
        self.rule((r.x0, r.y1 - 1), (r.x1 - 1, r.y1 - 1), colour);
        self.rule((r.x0, r.y0), (r.x0, r.y1 - 1), colour);
        self.rule((r.x1 - 1, r.y0), (r.x1 - 1, r.y1 - 1), colour);
    }

    fn text(&mut self, mask: &TextMask, (x, y): (i64, i64), colour: [u8; 3]) {
        blit(&mut self.rgb, self.width, self.height, mask, (x, y), colour);
    }
}

/// Anti-aliased strokes: coverage per pixel, the maximum over every piece drawn, so that
/// overlapping pieces of one stroke do not darken each other. Composited once.
struct Strokes {
    clip: Rect,
    width: i64,
    coverage: Vec<f32>,
}

impl Strokes {
    fn new(clip: Rect) -> Self {
        let width = clip.x1 - clip.x0;
        let n = (width * (clip.y1 - clip.y0)).max(0) as usize;
        Self {
            clip,
            width,
            coverage: vec![0.0; n],
        }
    }

    /// A segment with round caps, `stroke_px` wide; a zero-length one is a dot.
    fn capsule(&mut self, p: [f64; 2], q: [f64; 2], stroke_px: f64) {
        let r = stroke_px / 2.0;
        let reach = r + 1.0;
        let x_lo = ((p[0].min(q[0]) - reach).floor() as i64).max(self.clip.x0);
        let x_hi = ((p[0].max(q[0]) + reach).ceil() as i64).min(self.clip.x1 - 1);
        let y_lo = ((p[1].min(q[1]) - reach).floor() as i64).max(self.clip.y0);
        let y_hi = ((p[1].max(q[1]) + reach).ceil() as i64).min(self.clip.y1 - 1);
        let d = [q[0] - p[0], q[1] - p[1]];
        let length_sq = d[0] * d[0] + d[1] * d[1];
        for y in y_lo..=y_hi {
            for x in x_lo..=x_hi {
                let c = [x as f64 + 0.5, y as f64 + 0.5];
                let t = if length_sq > 0.0 {
                    (((c[0] - p[0]) * d[0] + (c[1] - p[1]) * d[1]) / length_sq).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let e = [c[0] - p[0] - t * d[0], c[1] - p[1] - t * d[1]];
                let distance = (e[0] * e[0] + e[1] * e[1]).sqrt();
                let a = (r + 0.5 - distance).clamp(0.0, 1.0) as f32;
                if a > 0.0 {
                    let i = ((y - self.clip.y0) * self.width + (x - self.clip.x0)) as usize;
                    self.coverage[i] = self.coverage[i].max(a);
                }
            }
        }
    }

    /// A polyline with a dash pattern, the pattern running on across its corners.
    fn polyline(&mut self, points: &[[f64; 2]], dash: Dash, stroke_px: f64) {
        let pattern = dash.pattern();
        if pattern.is_empty() {
            for pair in points.windows(2) {
                self.capsule(pair[0], pair[1], stroke_px);
            }
            return;
        }
        // Position in the pattern: which piece, and how far into it.
        let (mut piece, mut into) = (0usize, 0.0f64);
        for pair in points.windows(2) {
            let (p, q) = (pair[0], pair[1]);
            let length = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
            let at = |s: f64| {
                let t = if length > 0.0 { s / length } else { 0.0 };
                [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]
            };
            let mut s = 0.0;
            loop {
                let left = pattern[piece] - into;
                if s + left <= length {
                    // The piece ends on this segment (a dot of length zero included).
                    if piece % 2 == 0 {
                        self.capsule(at(s), at(s + left), stroke_px);
                    }
                    s += left;
                    piece = (piece + 1) % pattern.len();
                    into = 0.0;
                } else {
                    if piece % 2 == 0 {
                        self.capsule(at(s), at(length), stroke_px);
                    }
                    into += length - s;
                    break;
                }
            }
        }
    }

    /// A circle of radius `r` around `c`, its outline `stroke_px` wide (square roots only, so
    /// the same bytes on every machine).
    fn ring(&mut self, c: [f64; 2], r: f64, stroke_px: f64) {
        let half = stroke_px / 2.0;
        let reach = r + half + 1.0;
        let x_lo = ((c[0] - reach).floor() as i64).max(self.clip.x0);
        let x_hi = ((c[0] + reach).ceil() as i64).min(self.clip.x1 - 1);
        let y_lo = ((c[1] - reach).floor() as i64).max(self.clip.y0);
        let y_hi = ((c[1] + reach).ceil() as i64).min(self.clip.y1 - 1);
        for y in y_lo..=y_hi {
            for x in x_lo..=x_hi {
                let (dx, dy) = (x as f64 + 0.5 - c[0], y as f64 + 0.5 - c[1]);
                let distance = ((dx * dx + dy * dy).sqrt() - r).abs();
                let a = (half + 0.5 - distance).clamp(0.0, 1.0) as f32;
                if a > 0.0 {
                    let i = ((y - self.clip.y0) * self.width + (x - self.clip.x0)) as usize;
                    self.coverage[i] = self.coverage[i].max(a);
                }
            }
        }
    }

    /// A hollow marker centred on `c`.
    fn marker(&mut self, c: [f64; 2], marker: Marker, r: f64) {
        let w = MARKER_WIDTH_PX;
        let closed = |s: &mut Self, corners: &[[f64; 2]]| {
            for (i, a) in corners.iter().enumerate() {
                let b = corners[(i + 1) % corners.len()];
                s.capsule([c[0] + a[0], c[1] + a[1]], [c[0] + b[0], c[1] + b[1]], w);
            }
        };
        match marker {
            Marker::Circle => self.ring(c, r, w),
            Marker::Square => {
                let s = 0.85 * r;
                closed(self, &[[-s, -s], [s, -s], [s, s], [-s, s]]);
            }
            Marker::TriangleUp => {
                closed(self, &[[0.0, -1.15 * r], [r, 0.7 * r], [-r, 0.7 * r]]);
            }
            Marker::TriangleDown => {
                closed(self, &[[0.0, 1.15 * r], [r, -0.7 * r], [-r, -0.7 * r]]);
            }
            Marker::Diamond => {
                let s = 1.15 * r;
                closed(self, &[[0.0, -s], [s, 0.0], [0.0, s], [-s, 0.0]]);
            }
            Marker::Cross => {
                let s = 0.8 * r;
                self.capsule([c[0] - s, c[1] - s], [c[0] + s, c[1] + s], w + 0.4);
                self.capsule([c[0] - s, c[1] + s], [c[0] + s, c[1] - s], w + 0.4);
            }
        }
    }

    fn composite(&self, canvas: &mut Canvas, colour: [u8; 3]) {
        for (i, &a) in self.coverage.iter().enumerate() {
            if a > 0.0 {
                let (x, y) = (i as i64 % self.width, i as i64 / self.width);
                canvas.blend(self.clip.x0 + x, self.clip.y0 + y, colour, a);
            }
        }
    }
}

/// The maps from data to pixel coordinates of one panel.
struct Axes {
    rect: Rect,
    x: (f64, f64),
    y: (f64, f64),
}

impl Axes {
    fn px(&self, [x, y]: [f64; 2]) -> [f64; 2] {
        let r = &self.rect;
        // Pixel centres of the first and last column / row are the range's ends.
        let (left, right) = (r.x0 as f64 + 0.5, (r.x1 - 1) as f64 + 0.5);
        let (top, bottom) = (r.y0 as f64 + 0.5, (r.y1 - 1) as f64 + 0.5);
        [
            left + (x - self.x.0) / (self.x.1 - self.x.0) * (right - left),
            bottom - (y - self.y.0) / (self.y.1 - self.y.0) * (bottom - top),
        ]
    }
}

/// Where the markers of series `index` of `count` go: every point of a short series, else
/// points along the line at staggered x positions (linear interpolation between points).
fn marker_points(points: &[[f64; 2]], index: usize, count: usize) -> Vec<[f64; 2]> {
    let finite: Vec<[f64; 2]> = points
        .iter()
        .copied()
        .filter(|p| p[0].is_finite() && p[1].is_finite())
        .collect();
    if finite.len() <= MARKER_EVERY_POINT_MAX {
        return finite;
    }
    let (x_lo, x_hi) = (finite[0][0], finite[finite.len() - 1][0]);
    let mut out = Vec::new();
    for k in 0..MARKERS_PER_SERIES {
        let f = (k as f64 + (index as f64 + 0.5) / count.max(1) as f64) / MARKERS_PER_SERIES as f64;
        let x = x_lo + f * (x_hi - x_lo);
        if let Some(pair) = finite
            .windows(2)
            .find(|w| (w[0][0] <= x && x <= w[1][0]) || (w[1][0] <= x && x <= w[0][0]))
        {
            let (a, b) = (pair[0], pair[1]);
            let t = if b[0] != a[0] {
                (x - a[0]) / (b[0] - a[0])
            } else {
                0.0
            };
            out.push([x, a[1] + t * (b[1] - a[1])]);
        }
    }
    out
}

/// The finite runs of a series (a non-finite point ends a run).
fn runs(points: &[[f64; 2]]) -> Vec<Vec<[f64; 2]>> {
    let mut out: Vec<Vec<[f64; 2]>> = vec![Vec::new()];
    for p in points {
        if p[0].is_finite() && p[1].is_finite() {
            if let Some(run) = out.last_mut() {
                run.push(*p);
            }
        } else if out.last().is_some_and(|r| !r.is_empty()) {
            out.push(Vec::new());
        }
    }
    out.retain(|r| !r.is_empty());
    out
}

/// Draws one line sample of a style between two pixel positions, marker in the middle.
fn draw_sample(
    canvas: &mut Canvas,
    clip: Rect,
    a: [f64; 2],
    b: [f64; 2],
    style: &Style,
    radius: f64,
) {
    let mut strokes = Strokes::new(clip);
    strokes.polyline(&[a, b], style.dash, SERIES_WIDTH_PX);
    strokes.marker(
        [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0],
        style.marker,
        radius,
    );
    strokes.composite(canvas, style.colour);
}

/// Draws one panel; `legend` is the figure's legend, which sets each series' marker size and
/// stagger.
fn draw_panel(
    canvas: &mut Canvas,
    plot: &LinePlot,
    rect: Rect,
    ticks: &(Ticks, Ticks),
    titled: bool,
    legend: &[(&str, Style)],
) {
    let (xt, yt) = ticks;
    let axes = Axes {
        rect,
        x: xt.range(),
        y: yt.range(),
    };
    // Grid at the inner ticks, then the frame over it.
    for &v in &xt.values {
        let x = axes.px([v, axes.y.0])[0].floor() as i64;
        canvas.rule((x, rect.y0), (x, rect.y1 - 1), GRID);
    }
    for &v in &yt.values {
        let y = axes.px([axes.x.0, v])[1].floor() as i64;
        canvas.rule((rect.x0, y), (rect.x1 - 1, y), GRID);
    }
    canvas.frame(rect, FRAME);
    let tick_h = text_h(TICK_PX);
    for &v in &xt.values {
        let x = axes.px([v, axes.y.0])[0].floor() as i64;
        canvas.rule((x, rect.y1), (x, rect.y1 - 1 + TICK_LEN_PX), FRAME);
        let label = font::render(&xt.label(v), TICK_PX);
        canvas.text(
            &label,
            (
                x - i64::from(label.width) / 2,
                rect.y1 + TICK_LEN_PX + TICK_GAP_PX,
            ),
            INK,
        );
    }
    for &v in &yt.values {
        let y = axes.px([axes.x.0, v])[1].floor() as i64;
        canvas.rule((rect.x0 - TICK_LEN_PX, y), (rect.x0 - 1, y), FRAME);
        let label = font::render(&yt.label(v), TICK_PX);
        canvas.text(
            &label,
            (
                rect.x0 - TICK_LEN_PX - TICK_GAP_PX - i64::from(label.width) + 1,
                y - tick_h / 2 - 1,
            ),
            INK,
        );
    }
    let x_label = font::render(&plot.x_label, LABEL_PX);
    canvas.text(
        &x_label,
        (
            (rect.x0 + rect.x1) / 2 - i64::from(x_label.width) / 2,
            rect.y1 + TICK_LEN_PX + TICK_GAP_PX + tick_h + PAD_PX / 2,
        ),
        INK,
    );
    let y_tick_w = yt
        .values
        .iter()
        .map(|&v| text_w(&yt.label(v), TICK_PX))
        .max()
        .unwrap_or(0);
    let y_label = font::render(&plot.y_label, LABEL_PX).rotated_ccw();
    canvas.text(
        &y_label,
        (
            rect.x0 - TICK_LEN_PX - TICK_GAP_PX - y_tick_w - PAD_PX - i64::from(y_label.width),
            (rect.y0 + rect.y1) / 2 - i64::from(y_label.height) / 2,
        ),
        INK,
    );
    if titled && !plot.title.is_empty() {
        let title = font::render(&plot.title, PANEL_TITLE_PX);
        canvas.text(
            &title,
            (
                (rect.x0 + rect.x1) / 2 - i64::from(title.width) / 2,
                rect.y0 - PAD_PX / 2 - i64::from(title.height),
            ),
            INK,
        );
    }
    // Series: lines, then markers, each series composited on its own so that later series
    // show over earlier ones only where they have ink.
    // Lines clip a stroke's width outside the frame, so that one along an edge shows whole.
    let clip = rect.grown(SERIES_WIDTH_PX.ceil() as i64);
    let marker_clip = rect.grown(marker_radius(3).ceil() as i64 + 2);
    let count = legend.len();
    for s in &plot.series {
        let index = legend.iter().position(|(l, _)| *l == s.label).unwrap_or(0);
        let mut strokes = Strokes::new(clip);
        for run in runs(&s.points) {
            let px: Vec<[f64; 2]> = run.iter().map(|&p| axes.px(p)).collect();
            if px.len() == 1 {
                strokes.capsule(px[0], px[0], SERIES_WIDTH_PX);
            }
            strokes.polyline(&px, s.style.dash, SERIES_WIDTH_PX);
        }
        strokes.composite(canvas, s.style.colour);
        let mut marks = Strokes::new(marker_clip);
        for p in marker_points(&s.points, index, count) {
            let q = axes.px(p);
            let inside = |v: f64, lo: i64, hi: i64| v >= lo as f64 - 0.5 && v <= hi as f64 + 0.5;
            if inside(q[0], rect.x0, rect.x1) && inside(q[1], rect.y0, rect.y1) {
                marks.marker(q, s.style.marker, marker_radius(index));
            }
        }
        marks.composite(canvas, s.style.colour);
    }
}

/// Draws a figure and encodes it as PNG of `width x height` pixels.
pub fn render_figure(
    figure: &Figure,
    (width, height): (u32, u32),
) -> Result<Vec<u8>, SimulateError> {
    let name = figure.title.as_str();
    let layout = layout(figure, (width, height))?;
    let mut canvas = Canvas::new(width, height);
    if !figure.title.is_empty() {
        let title = font::render(&figure.title, TITLE_PX);
        canvas.text(
            &title,
            ((i64::from(width) - i64::from(title.width)) / 2, PAD_PX),
            INK,
        );
    }
    let titled = figure.panels.len() > 1;
    let legend = legend_entries(figure);
    for ((plot, rect), ticks) in figure.panels.iter().zip(&layout.data).zip(&layout.ticks) {
        draw_panel(&mut canvas, plot, *rect, ticks, titled, &legend);
    }
    if let Some(l) = layout.legend {
        canvas.fill(l, WHITE);
        canvas.frame(l, LEGEND_FRAME);
        let whole = Rect {
            x0: 0,
            y0: 0,
            x1: i64::from(width),
            y1: i64::from(height),
        };
        for (k, (label, style)) in legend.iter().enumerate() {
            let row_y = l.y0 + PAD_PX / 2 + k as i64 * LEGEND_ROW_PX;
            let mid = row_y as f64 + LEGEND_ROW_PX as f64 / 2.0;
            let x = (l.x0 + PAD_PX) as f64;
            draw_sample(
                &mut canvas,
                whole,
                [x, mid],
                [x + LEGEND_SAMPLE_PX, mid],
                style,
                marker_radius(k),
            );
            let text = font::render(label, LEGEND_PX);
            canvas.text(
                &text,
                (
                    l.x0 + PAD_PX + LEGEND_SAMPLE_PX as i64 + PAD_PX / 2,
                    row_y + (LEGEND_ROW_PX - i64::from(text.height)) / 2,
                ),
                INK,
            );
        }
    }
    encode_rgb(width, height, &canvas.rgb).map_err(|e| plot_error(name, e))
}

/// Draws a one-panel plot (its title the figure's) and encodes it as PNG.
pub fn render_png(plot: &LinePlot, size: (u32, u32)) -> Result<Vec<u8>, SimulateError> {
    let figure = Figure {
        title: plot.title.clone(),
        panels: vec![LinePlot {
            title: String::new(),
            ..plot.clone()
        }],
        columns: 1,
    };
    render_figure(&figure, size)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_plot(series: usize) -> LinePlot {
        LinePlot {
            title: "Acc_Rt by initial f".to_owned(),
            x_label: "threshold e_Rt".to_owned(),
            y_label: "Acc_Rt [%]".to_owned(),
            x_range: (0.0, 1.0),
            y_range: (0.0, 100.0),
            series: (0..series)
                .map(|k| Series {
                    label: format!("series {k}"),
                    // Every series the same curve: they must all stay visible.
                    points: (0..=20)
                        .map(|i| {
                            let x = f64::from(i) / 20.0;
                            [x, 100.0 * x.sqrt()]
                        })
                        .collect(),
                    style: STYLES[k % STYLES.len()],
                })
                .collect(),
        }
    }

    fn decode(png: &[u8]) -> image::RgbImage {
        image::load_from_memory(png).expect("valid PNG").to_rgb8()
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        // Ranges over many magnitudes, offsets and signs.
        let mut checked = 0;
        for e in -6..=6 {
            for a in 0..40 {
                for b in 1..40 {
                    let scale = 10f64.powi(e);
                    let lo = (f64::from(a) - 20.0) * 0.37 * scale;
                    let hi = lo + f64::from(b) * f64::from(b) * 0.113 * scale;
                    let t = nice_ticks(lo, hi);
                    let mantissa = t.step / 10f64.powf(t.step.log10().floor());
                    assert!(
                        [1.0, 2.0, 5.0].iter().any(|m| (mantissa - m).abs() < 1e-9),
                        "{lo}..{hi}: step {}",
                        t.step
                    );
                    let n = t.values.len();
                    assert!(
                        (MIN_TICKS..=MAX_TICKS).contains(&n),
                        "{lo}..{hi}: {n} ticks"
                    );
                    let slack = 1e-9 * t.step;
                    assert!(
                        t.values[0] <= lo + slack,
                        "{lo}..{hi}: starts {}",
                        t.values[0]
                    );
                    assert!(
                        t.values[n - 1] >= hi - slack,
                        "{lo}..{hi}: ends {}",
                        t.values[n - 1]
                    );
                    // Ticks are multiples of the step, one step apart, and no whole step
                    // beyond the range.
                    for pair in t.values.windows(2) {
                        assert!((pair[1] - pair[0] - t.step).abs() < 1e-9 * t.step);
                    }
                    assert!(t.values[0] > lo - t.step && t.values[n - 1] < hi + t.step);
                    checked += 1;
                }
            }
        }
        assert!(checked > 10_000);
        // The cases the old plots got wrong, and the usual ones.
        assert_eq!(
            nice_ticks(0.0, 1.0).values,
            vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        assert_eq!(nice_ticks(0.0, 1.0).label(0.6000000000000001), "0.6");
        assert_eq!(nice_ticks(0.0, 100.0).step, 20.0);
        assert_eq!(nice_ticks(0.0, 1.43).values, vec![0.0, 0.5, 1.0, 1.5]);
        assert_eq!(nice_ticks(0.4, 1.3).step, 0.2);
        let t = nice_ticks(-0.3, 0.0);
        assert_eq!((t.step, t.label(-1e-18)), (0.05, "0.00".to_owned()));
        assert_eq!(nice_ticks(0.0, 40.0).label(20.0), "20");
        // Degenerate ranges still get ticks around the value.
        assert!(nice_ticks(2.0, 2.0).values.len() >= MIN_TICKS);
        assert!(nice_ticks(f64::NAN, 1.0).values.len() >= MIN_TICKS);
    }

    #[test]
    fn plots_are_deterministic_pngs_of_the_asked_size() {
        let plot = sample_plot(2);
        let a = render_png(&plot, (640, 400)).expect("draws");
        assert_eq!(a, render_png(&plot, (640, 400)).expect("draws"));
        let rgb = decode(&a);
        assert_eq!(rgb.dimensions(), (640, 400));
        let bad = LinePlot {
            x_range: (1.0, 1.0),
            ..plot.clone()
        };
        assert!(render_png(&bad, (640, 400)).is_err());
        assert!(render_png(&plot, (120, 80)).is_err());
    }

    #[test]
    fn the_legend_stays_outside_the_data_and_lists_every_series() {
        for n in [1, 6, 12] {
            let figure = Figure {
                title: "t".to_owned(),
                panels: vec![sample_plot(n), sample_plot(n)],
                columns: 2,
            };
            for size in [DEFAULT_PLOT_SIZE_PX, (1100, 720)] {
                let l = layout(&figure, size).expect("fits");
                let legend = l.legend.expect("a legend");
                for d in &l.data {
                    assert!(
                        !legend.intersects(d),
                        "{n} series, {size:?}: {legend:?} on {d:?}"
                    );
                }
                assert!(legend.y1 - legend.y0 >= LEGEND_ROW_PX * n as i64);
                assert!(legend.x1 <= i64::from(size.0) && legend.y1 <= i64::from(size.1));
            }
        }
    }

    #[test]
    fn twelve_identical_series_stay_distinguishable() {
        // Styles differ in colour and in (dash, marker).
        for (i, a) in STYLES.iter().enumerate() {
            for b in &STYLES[i + 1..] {
                assert_ne!(a.colour, b.colour);
                assert_ne!((a.dash, a.marker), (b.dash, b.marker));
            }
        }
        let plot = sample_plot(12);
        let size = DEFAULT_PLOT_SIZE_PX;
        let rgb = decode(&render_png(&plot, size).expect("draws"));
        let l = layout(
            &Figure {
                title: plot.title.clone(),
                panels: vec![plot.clone()],
                columns: 1,
            },
            size,
        )
        .expect("fits");
        let data = l.data[0];
        // Each series' own colour shows, at full strength, inside the data area although all
        // twelve lines coincide.
        for s in &plot.series {
            let shown = (data.y0..data.y1)
                .flat_map(|y| (data.x0..data.x1).map(move |x| (x, y)))
                .filter(|&(x, y)| rgb.get_pixel(x as u32, y as u32).0 == s.style.colour)
                .count();
            assert!(shown >= 10, "{}: {shown} pixels of its colour", s.label);
        }
    }

    #[test]
    fn labels_put_ink_where_they_are() {
        let plot = sample_plot(1);
        let size = DEFAULT_PLOT_SIZE_PX;
        let rgb = decode(&render_png(&plot, size).expect("draws"));
        let figure = Figure {
            title: plot.title.clone(),
            panels: vec![plot.clone()],
            columns: 1,
        };
        let l = layout(&figure, size).expect("fits");
        let dark = |r: Rect| {
            (r.y0..r.y1)
                .flat_map(|y| (r.x0..r.x1).map(move |x| (x, y)))
                .filter(|&(x, y)| rgb.get_pixel(x as u32, y as u32).0.iter().all(|&c| c < 100))
                .count()
        };
        // The title, centred in its band.
        let title_w = text_w(&plot.title, TITLE_PX);
        let cx = i64::from(size.0) / 2;
        let title = Rect {
            x0: cx - title_w / 2,
            y0: PAD_PX,
            x1: cx + title_w / 2,
            y1: PAD_PX + text_h(TITLE_PX),
        };
        assert!(dark(title) > 50, "title ink {}", dark(title));
        // The legend's label, right of its sample.
        let legend = l.legend.expect("legend");
        let text = Rect {
            x0: legend.x0 + PAD_PX + LEGEND_SAMPLE_PX as i64,
            y0: legend.y0,
            x1: legend.x1,
            y1: legend.y1,
        };
        assert!(dark(text) > 20, "legend ink {}", dark(text));
        // The x tick labels under the frame, nowhere else in that band left of the data.
        let d = l.data[0];
        let ticks = Rect {
            x0: d.x0 - 20,
            y0: d.y1 + TICK_LEN_PX,
            x1: d.x1 + 20,
            y1: d.y1 + TICK_LEN_PX + TICK_GAP_PX + text_h(TICK_PX),
        };
        assert!(dark(ticks) > 30, "tick ink {}", dark(ticks));
        let blank = Rect {
            x0: 0,
            y0: d.y1 + TICK_LEN_PX,
            x1: PAD_PX,
            y1: d.y1 + 40,
        };
        assert_eq!(dark(blank), 0);
    }

    #[test]
    fn dashes_terminate_and_leave_gaps() {
        // Many short segments far from the origin: the pattern must still move on.
        let clip = Rect {
            x0: 0,
            y0: 0,
            x1: 400,
            y1: 20,
        };
        for dash in [Dash::Solid, Dash::Dashed, Dash::Dotted, Dash::DashDot] {
            let mut strokes = Strokes::new(clip);
            let points: Vec<[f64; 2]> = (0..=3000)
                .map(|i| [10.0 + 0.1 * f64::from(i), 10.0])
                .collect();
            strokes.polyline(&points, dash, SERIES_WIDTH_PX);
            let row: Vec<f32> = (0..400)
                .map(|x| strokes.coverage[(10 * 400 + x) as usize])
                .collect();
            let inked = row[10..310].iter().filter(|&&a| a > 0.5).count();
            match dash {
                Dash::Solid => assert_eq!(inked, 300),
                _ => assert!(
                    (40..280).contains(&inked),
                    "{dash:?}: {inked} of 300 px inked"
                ),
            }
            assert!(row[320..].iter().all(|&a| a == 0.0));
        }
    }

    #[test]
    fn markers_are_staggered_on_long_series_and_on_every_point_of_short_ones() {
        let long: Vec<[f64; 2]> = (0..=20).map(|i| [f64::from(i), 1.0]).collect();
        let a = marker_points(&long, 0, 3);
        let b = marker_points(&long, 1, 3);
        assert_eq!(a.len(), MARKERS_PER_SERIES);
        assert!(a.iter().zip(&b).all(|(p, q)| (p[0] - q[0]).abs() > 1.0));
        let short = [[0.0, 1.0], [1.0, f64::NAN], [2.0, 3.0]];
        assert_eq!(marker_points(&short, 2, 3), vec![[0.0, 1.0], [2.0, 3.0]]);
        assert_eq!(runs(&short).len(), 2);
    }
}
