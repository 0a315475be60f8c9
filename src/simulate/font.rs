//! Text for the PNGs synth draws (plot titles, ticks and legends, contact-sheet captions).
//!
//! The typeface is DejaVu Sans (Bitstream Vera licence, `assets/fonts/LICENSE-DejaVu.txt`),
//! embedded at build time, so no system font is looked up. ab_glyph rasterises each glyph into
//! an anti-aliased coverage mask at its sub-pixel pen position; masks are composited onto RGB8
//! buffers with one fixed rounding rule. Nothing depends on the machine's fonts, threads or
//! locale: the same text gives the same bytes everywhere.

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, GlyphId, PxScale, ScaleFont, point};

/// The embedded typeface, DejaVu Sans 2.37, unmodified.
const FONT_TTF: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// The parsed typeface.
fn font() -> &'static FontRef<'static> {
    static FONT: OnceLock<FontRef<'static>> = OnceLock::new();
    FONT.get_or_init(|| {
        // The file is part of the binary and parsed by a unit test, so this cannot fail at run
        // time unless the build embedded a different file.
        FontRef::try_from_slice(FONT_TTF).expect("the embedded DejaVu Sans parses")
    })
}

/// A line of text as coverage in `[0, 1]` per pixel, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct TextMask {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Coverage per pixel, `width * height` values.
    pub coverage: Vec<f32>,
}

impl TextMask {
    /// The mask turned a quarter turn counter-clockwise (text reading bottom to top, as a y-axis
    /// label).
    pub fn rotated_ccw(&self) -> TextMask {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut coverage = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                // (x, y) goes to (y, w - 1 - x) in the rotated mask of width h.
                coverage[(w - 1 - x) * h + y] = self.coverage[y * w + x];
            }
        }
        TextMask {
            width: self.height,
            height: self.width,
            coverage,
        }
    }
}

/// Each glyph of `text` with the pen position it is drawn at, the pen starting at `start` and
/// moving by kerning and advance, and the pen position after the last glyph.
fn lay_out<F: Font>(
    scaled: &impl ScaleFont<F>,
    text: &str,
    start: f32,
) -> (Vec<(GlyphId, f32)>, f32) {
    let mut pen = start;
    let mut previous = None;
    let mut glyphs = Vec::with_capacity(text.len());
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if let Some(p) = previous {
            pen += scaled.kern(p, id);
        }
        glyphs.push((id, pen));
        pen += scaled.h_advance(id);
        previous = Some(id);
    }
    (glyphs, pen)
}

/// The advance width in pixels of `text` at `size_px` (kerning included).
pub fn text_width(text: &str, size_px: f32) -> f32 {
    lay_out(&font().as_scaled(PxScale::from(size_px)), text, 0.0).1
}

/// The height in pixels of one line at `size_px`: ascent to descent, rounded up.
pub fn text_height(size_px: f32) -> u32 {
    size_px.ceil() as u32
}

/// The distance in pixels from the top of a line to its baseline at `size_px`.
pub fn ascent(size_px: f32) -> f32 {
    font().as_scaled(PxScale::from(size_px)).ascent()
}

/// Rasterises one line of `text` at `size_px` (the line height, ascent minus descent). The
/// mask is [`text_height`] high and wide enough for the advance and any overhang.
pub fn render(text: &str, size_px: f32) -> TextMask {
    let font = font();
    let scale = PxScale::from(size_px);
    let scaled = font.as_scaled(scale);
    let width = text_width(text, size_px).ceil().max(0.0) as u32 + 2;
    let height = text_height(size_px);
    let mut coverage = vec![0.0f32; width as usize * height as usize];
    let baseline = scaled.ascent();
    // One pixel of room on the left for glyphs that overhang their origin.
    for (id, pen) in lay_out(&scaled, text, 1.0).0 {
        let glyph = id.with_scale_and_position(scale, point(pen, baseline));
        let Some(outlined) = font.outline_glyph(glyph) else {
            continue;
        };
        let bounds = outlined.px_bounds();
        let (x0, y0) = (bounds.min.x as i64, bounds.min.y as i64);
        outlined.draw(|gx, gy, c| {
            let (x, y) = (x0 + i64::from(gx), y0 + i64::from(gy));
            if x >= 0 && y >= 0 && x < i64::from(width) && y < i64::from(height) {
                let i = y as usize * width as usize + x as usize;
                coverage[i] = (coverage[i] + c).min(1.0);
            }
        });
    }
    TextMask {
        width,
        height,
        coverage,
    }
}

/// Blends `colour` over one RGB8 pixel with coverage `alpha` in `[0, 1]`.
pub fn blend(pixel: &mut [u8], colour: [u8; 3], alpha: f32) {
    let a = alpha.clamp(0.0, 1.0);
    if a <= 0.0 {
        return;
    }
    for (p, c) in pixel.iter_mut().zip(colour) {
        let v = f32::from(*p) + (f32::from(c) - f32::from(*p)) * a;
        *p = v.round().clamp(0.0, 255.0) as u8;
    }
}

/// Composites a mask onto an RGB8 buffer of `width x height` with its top-left corner at
/// `(x, y)`; pixels outside the buffer are skipped.
pub fn blit(
    rgb: &mut [u8],
    width: u32,
    height: u32,
    mask: &TextMask,
    (x, y): (i64, i64),
    colour: [u8; 3],
) {
    for my in 0..i64::from(mask.height) {
        let py = y + my;
        if py < 0 || py >= i64::from(height) {
            continue;
        }
        for mx in 0..i64::from(mask.width) {
            let px = x + mx;
            if px < 0 || px >= i64::from(width) {
                continue;
            }
            let a = mask.coverage[(my * i64::from(mask.width) + mx) as usize];
            let i = 3 * (py as usize * width as usize + px as usize);
            blend(&mut rgb[i..i + 3], colour, a);
        }
    }
}

/// Draws one line of `text` at `size_px` into an RGB8 buffer of `width x height`, the top-left
/// corner of its line box at `(x, y)`.
pub fn draw_text(
    rgb: &mut [u8],
    width: u32,
    height: u32,
    (x, y): (i64, i64),
    text: &str,
    colour: [u8; 3],
    size_px: f32,
) {
    // `render` leaves one pixel of room left of the pen.
    blit(
        rgb,
        width,
        height,
        &render(text, size_px),
        (x - 1, y),
        colour,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inked(text: &str, size_px: f32) -> (Vec<u8>, u32, u32) {
        let (w, h) = (
            text_width(text, size_px).ceil() as u32 + 8,
            text_height(size_px) + 8,
        );
        let mut rgb = vec![255u8; (3 * w * h) as usize];
        draw_text(&mut rgb, w, h, (4, 4), text, [0, 0, 0], size_px);
        (rgb, w, h)
    }

    #[test]
    fn the_embedded_font_parses_and_has_latin_glyphs() {
        let f = FontRef::try_from_slice(FONT_TTF).expect("parses");
        for c in "Acc_Rt MedErr_f x10 0123456789 -.%()".chars() {
            assert_ne!(f.glyph_id(c).0, 0, "{c:?} has no glyph");
        }
    }

    #[test]
    fn text_is_deterministic_anti_aliased_and_stays_in_its_box() {
        for size in [11.0, 14.0, 20.0] {
            let (a, w, h) = inked("Acc_Rt (0.5) f_mm", size);
            let (b, ..) = inked("Acc_Rt (0.5) f_mm", size);
            assert_eq!(a, b, "same text, same bytes at {size} px");
            let mut dark = 0;
            let mut grey = 0;
            for y in 0..h {
                for x in 0..w {
                    let v = a[(3 * (y * w + x)) as usize];
                    if v < 255 {
                        // Ink only inside the line box (1 px of slack for overhang).
                        assert!(
                            x + 1 >= 4 && x < w - 3 && y >= 4 && y < h - 4,
                            "ink at {x},{y}"
                        );
                    }
                    dark += usize::from(v < 64);
                    grey += usize::from((64..192).contains(&v));
                }
            }
            assert!(dark > 20, "{size} px: {dark} dark pixels");
            // Anti-aliased: edges are partly covered.
            assert!(grey > 10, "{size} px: {grey} grey pixels");
        }
        // Different text, different ink; the width grows with the text.
        assert_ne!(render("0.2", 14.0), render("0.5", 14.0));
        assert!(text_width("MedErr_Rt x10", 14.0) > text_width("MedErr", 14.0));
        assert!((text_width("ab", 28.0) - 2.0 * text_width("ab", 14.0)).abs() < 0.5);
    }

    #[test]
    fn rotation_is_a_quarter_turn() {
        let m = render("Acc", 14.0);
        let r = m.rotated_ccw();
        assert_eq!((r.width, r.height), (m.height, m.width));
        // The first column of the text is the bottom row of the rotated mask.
        for y in 0..m.height {
            assert_eq!(
                m.coverage[(y * m.width) as usize],
                r.coverage[((m.width - 1) * r.width + y) as usize]
            );
        }
        assert_eq!(r.rotated_ccw().rotated_ccw().rotated_ccw(), m);
    }
}
