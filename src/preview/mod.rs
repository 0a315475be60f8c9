//! Contact sheets: a grid of samples from a dataset with their annotations drawn over them,
//! the picture to look at before trusting a dataset.
//!
//! Each tile has two panels. Left: the RGB image with the mask outline (white), the visible 2D
//! box (green), the amodal 2D box (yellow) and the projected 3D box, its edges coloured by the
//! object axis they run along (x red, y green, z blue; corner 0 is the `-x -y -z` corner).
//! Right: the location field as colours (each coordinate mapped from `[-d/2, d/2]` to
//! `[0, 255]`) over a dimmed copy of the image, with the same outline. A caption strip under
//! the panels names the image id and its focal length in millimetres.

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::dataset::{Dataset, ImageAnnotation, InstanceMask, atomic};
use crate::export::{ExportError, IfExists};
use crate::geometry::{BOX_EDGES, Box2};
use crate::simulate::font;

/// Default number of samples on a sheet.
pub const DEFAULT_SAMPLES: usize = 8;
/// Panels wider than this are scaled down to it.
pub const DEFAULT_MAX_PANEL_WIDTH_PX: u32 = 256;
/// Gap between tiles and around the sheet.
const GAP_PX: u32 = 4;
/// Sheet background.
const BACKGROUND: Rgb<u8> = Rgb([24, 24, 24]);
/// Mask outlines.
const OUTLINE: Rgb<u8> = Rgb([255, 255, 255]);
/// Visible 2D boxes.
const VISIBLE_BOX: Rgb<u8> = Rgb([40, 220, 40]);
/// Amodal 2D boxes.
const AMODAL_BOX: Rgb<u8> = Rgb([240, 210, 40]);
/// 3D box edges along the object's x, y and z axes.
const AXIS_COLOURS: [Rgb<u8>; 3] = [Rgb([240, 60, 60]), Rgb([60, 240, 60]), Rgb([70, 120, 255])];
/// How much of the image shows under the location-field colours.
const DIM_FACTOR: f64 = 0.35;
/// Caption text size in pixels (line height), colour, and the space around it.
const CAPTION_PX: f32 = 13.0;
const CAPTION_INK: [u8; 3] = [235, 235, 235];
const CAPTION_PAD_PX: u32 = 3;

/// What a sheet shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SheetOptions {
    /// Samples to show, spread evenly over the dataset.
    pub samples: usize,
    /// Tiles per row; `None` picks a roughly square sheet.
    pub columns: Option<usize>,
    /// Panels wider than this are scaled down.
    pub max_panel_width_px: u32,
}

impl Default for SheetOptions {
    fn default() -> Self {
        Self {
            samples: DEFAULT_SAMPLES,
            columns: None,
            max_panel_width_px: DEFAULT_MAX_PANEL_WIDTH_PX,
        }
    }
}

/// The indices of `samples` images spread evenly over `count` (all of them if fewer).
pub fn pick_samples(count: usize, samples: usize) -> Vec<usize> {
    let n = samples.min(count);
    (0..n).map(|i| i * count / n).collect()
}

/// Draws the contact sheet of a dataset.
pub fn contact_sheet(dataset: &Dataset, options: &SheetOptions) -> Result<RgbImage, ExportError> {
    let picks = pick_samples(dataset.images().len(), options.samples.max(1));
    let mut tiles = Vec::with_capacity(picks.len());
    for &i in &picks {
        tiles.push(tile(
            dataset,
            &dataset.images()[i],
            options.max_panel_width_px,
        )?);
    }
    Ok(arrange(&tiles, options.columns))
}

/// Lays tiles out in a grid.
fn arrange(tiles: &[RgbImage], columns: Option<usize>) -> RgbImage {
    let tile_w = tiles.iter().map(RgbImage::width).max().unwrap_or(1);
    let tile_h = tiles.iter().map(RgbImage::height).max().unwrap_or(1);
    let n = tiles.len().max(1);
    let columns = columns.unwrap_or_else(|| {
        // About square: columns * tile_w ~ rows * tile_h with rows = n / columns; rounded up,
        // since sheets read better wide than tall.
        let c = (n as f64 * f64::from(tile_h) / f64::from(tile_w))
            .sqrt()
            .ceil() as usize;
        c.clamp(1, n)
    });
    let columns = columns.clamp(1, n);
    let rows = n.div_ceil(columns);
    let width = GAP_PX + columns as u32 * (tile_w + GAP_PX);
    let height = GAP_PX + rows as u32 * (tile_h + GAP_PX);
    let mut sheet = RgbImage::from_pixel(width, height, BACKGROUND);
    for (i, t) in tiles.iter().enumerate() {
        let x = GAP_PX + (i % columns) as u32 * (tile_w + GAP_PX);
        let y = GAP_PX + (i / columns) as u32 * (tile_h + GAP_PX);
        image::imageops::replace(&mut sheet, t, i64::from(x), i64::from(y));
    }
    sheet
}

/// One sample's tile: the annotated image and the location-field panel side by side.
pub fn tile(
    dataset: &Dataset,
    image: &ImageAnnotation,
    max_panel_width_px: u32,
) -> Result<RgbImage, ExportError> {
    let rgb = dataset.rgb(image)?;
    let mask = dataset.mask(image)?;
    let lf = if image.objects.is_empty() {
        Vec::new()
    } else {
        dataset.location_field(image)?
    };
    let scale = (f64::from(max_panel_width_px.max(1)) / f64::from(image.width)).min(1.0);
    let w = ((f64::from(image.width) * scale).round() as u32).max(1);
    let h = ((f64::from(image.height) * scale).round() as u32).max(1);
    let base = if scale < 1.0 {
        image::imageops::resize(&rgb, w, h, image::imageops::FilterType::Triangle)
    } else {
        rgb
    };
    // Nearest sample of the full-resolution data under a panel pixel.
    let source_index = |x: u32, y: u32| {
        let sx = (((f64::from(x) + 0.5) / scale) as u32).min(image.width - 1);
        let sy = (((f64::from(y) + 0.5) / scale) as u32).min(image.height - 1);
        sy as usize * image.width as usize + sx as usize
    };
    let ids: Vec<u32> = (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .map(|(x, y)| mask.ids[source_index(x, y)])
        .collect();
    let small_mask = InstanceMask {
        width: w,
        height: h,
        ids,
    };

    let mut left = base.clone();
    let mut right = RgbImage::from_fn(w, h, |x, y| {
        let p = base.get_pixel(x, y);
        Rgb(p.0.map(|c| (f64::from(c) * DIM_FACTOR) as u8))
    });
    for (x, y, px) in right.enumerate_pixels_mut() {
        let id = small_mask.id_at(i64::from(x), i64::from(y));
        if id == 0 {
            continue;
        }
        if let Some(object) = image.objects.iter().find(|o| o.instance_id == id) {
            let p = lf[source_index(x, y)];
            *px = Rgb(std::array::from_fn(|k| {
                let d = object.dims[k].max(f64::MIN_POSITIVE);
                ((f64::from(p[k]) / d + 0.5) * 255.0)
                    .round()
                    .clamp(0.0, 255.0) as u8
            }));
        }
    }
    for panel in [&mut left, &mut right] {
        draw_outlines(panel, &small_mask);
    }
    for object in &image.objects {
        if let Some(b) = object.bbox_visible {
            draw_box(&mut left, &b, scale, VISIBLE_BOX);
        }
        draw_box(&mut left, &object.bbox_amodal, scale, AMODAL_BOX);
        for [a, b] in BOX_EDGES {
            let axis = (a ^ b).trailing_zeros() as usize;
            let p = object.box_corners_2d[a].map(|c| c * scale);
            let q = object.box_corners_2d[b].map(|c| c * scale);
            draw_line(&mut left, p, q, AXIS_COLOURS[axis]);
        }
    }
    let caption_h = font::text_height(CAPTION_PX) + 2 * CAPTION_PAD_PX;
    let mut out = RgbImage::from_pixel(2 * w + GAP_PX / 2, h + caption_h, BACKGROUND);
    image::imageops::replace(&mut out, &left, 0, 0);
    image::imageops::replace(&mut out, &right, i64::from(w + GAP_PX / 2), 0);
    let (ow, oh) = out.dimensions();
    font::draw_text(
        out.as_mut(),
        ow,
        oh,
        (i64::from(CAPTION_PAD_PX), i64::from(h + CAPTION_PAD_PX)),
        &caption(image),
        CAPTION_INK,
        CAPTION_PX,
    );
    Ok(out)
}

/// The caption of a tile: image id and focal length in millimetres.
pub fn caption(image: &ImageAnnotation) -> String {
    format!("image {}  f {:.1} mm", image.image_id, image.f_mm)
}

/// Marks pixels of an instance whose 4-neighbour belongs to another instance or background.
fn draw_outlines(panel: &mut RgbImage, mask: &InstanceMask) {
    for y in 0..i64::from(mask.height) {
        for x in 0..i64::from(mask.width) {
            let id = mask.id_at(x, y);
            if id == 0 {
                continue;
            }
            let edge = [(1, 0), (-1, 0), (0, 1), (0, -1)]
                .iter()
                .any(|&(dx, dy)| mask.id_at(x + dx, y + dy) != id);
            if edge {
                panel.put_pixel(x as u32, y as u32, OUTLINE);
            }
        }
    }
}

/// Draws a 2D box given in full-resolution pixel edges.
fn draw_box(panel: &mut RgbImage, b: &Box2, scale: f64, colour: Rgb<u8>) {
    let (x0, y0) = (b.x_min * scale, b.y_min * scale);
    // The last covered pixel's centre, so a box ending at the image edge stays visible.
    let (x1, y1) = (b.x_max * scale - 1.0, b.y_max * scale - 1.0);
    for (p, q) in [
        ([x0, y0], [x1, y0]),
        ([x1, y0], [x1, y1]),
        ([x1, y1], [x0, y1]),
        ([x0, y1], [x0, y0]),
    ] {
        draw_line(panel, p, q, colour);
    }
}

/// Draws a segment between two continuous points, clipped to the panel.
pub fn draw_line(panel: &mut RgbImage, p: [f64; 2], q: [f64; 2], colour: Rgb<u8>) {
    let (w, h) = (f64::from(panel.width()), f64::from(panel.height()));
    let Some((p, q)) = clip_segment(p, q, [0.0, 0.0, w, h]) else {
        return;
    };
    let steps = (q[0] - p[0]).abs().max((q[1] - p[1]).abs()).ceil().max(1.0) as usize;
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let x = (p[0] + t * (q[0] - p[0])).floor();
        let y = (p[1] + t * (q[1] - p[1])).floor();
        if x >= 0.0 && y >= 0.0 && x < w && y < h {
            panel.put_pixel(x as u32, y as u32, colour);
        }
    }
}

/// Liang-Barsky: the part of segment `p q` inside `[x0, y0, x1, y1]`; `None` if none is.
pub fn clip_segment(p: [f64; 2], q: [f64; 2], rect: [f64; 4]) -> Option<([f64; 2], [f64; 2])> {
    if !(p.iter().chain(&q).all(|v| v.is_finite())) {
        return None;
    }
    let d = [q[0] - p[0], q[1] - p[1]];
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (denominator, numerator) in [
        (-d[0], p[0] - rect[0]),
        (d[0], rect[2] - p[0]),
        (-d[1], p[1] - rect[1]),
        (d[1], rect[3] - p[1]),
    ] {
        if denominator == 0.0 {
            if numerator < 0.0 {
                return None;
            }
        } else {
            let t = numerator / denominator;
            if denominator < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    (t0 <= t1).then(|| {
        (
            [p[0] + t0 * d[0], p[1] + t0 * d[1]],
            [p[0] + t1 * d[0], p[1] + t1 * d[1]],
        )
    })
}

/// Draws a dataset's contact sheet and writes it as PNG to `out`, atomically. `out` is checked
/// before drawing: never a file of the dataset, and an existing file only with
/// [`IfExists::Replace`].
pub fn write_contact_sheet(
    dataset: &Dataset,
    options: &SheetOptions,
    out: &Path,
    if_exists: IfExists,
) -> Result<(u32, u32), ExportError> {
    crate::export::check_file_output(dataset.root(), out, if_exists)?;
    let sheet = contact_sheet(dataset, options)?;
    let png = crate::export::encode_rgb8(out, sheet.width(), sheet.height(), sheet.as_raw())?;
    atomic::write_file(out, &png, if_exists)?;
    Ok(sheet.dimensions())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_spread_evenly() {
        assert_eq!(pick_samples(10, 5), vec![0, 2, 4, 6, 8]);
        assert_eq!(pick_samples(3, 8), vec![0, 1, 2]);
        assert!(pick_samples(0, 8).is_empty());
    }

    #[test]
    fn segments_are_clipped_to_the_panel() {
        let r = [0.0, 0.0, 10.0, 10.0];
        let (p, q) = clip_segment([-10.0, 5.0], [20.0, 5.0], r).expect("crosses");
        assert_eq!((p, q), ([0.0, 5.0], [10.0, 5.0]));
        assert!(clip_segment([-5.0, -5.0], [-1.0, 20.0], r).is_none());
        assert!(clip_segment([f64::NAN, 0.0], [1.0, 1.0], r).is_none());
        // A segment far past the panel costs nothing and draws the visible part only.
        let mut panel = RgbImage::new(10, 10);
        draw_line(&mut panel, [-1e9, 2.5], [1e9, 2.5], Rgb([255, 0, 0]));
        let red = panel.pixels().filter(|p| p.0 == [255, 0, 0]).count();
        assert_eq!(red, 10);
    }

    #[test]
    fn tiles_are_arranged_in_a_grid() {
        let tiles = vec![RgbImage::from_pixel(20, 10, Rgb([9, 9, 9])); 5];
        let sheet = arrange(&tiles, Some(2));
        assert_eq!(
            sheet.dimensions(),
            (GAP_PX + 2 * (20 + GAP_PX), GAP_PX + 3 * (10 + GAP_PX))
        );
        assert_eq!(sheet.get_pixel(GAP_PX, GAP_PX).0, [9, 9, 9]);
        assert_eq!(sheet.get_pixel(0, 0), &BACKGROUND);
    }
}
