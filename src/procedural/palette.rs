//! Colour palettes of the procedural families: named sRGB swatches of real materials (woods,
//! metals, fabrics, paints), drawn with a small seeded jitter and handed to meshes as linear RGB.

use super::params::Sampler;
use super::parts::linear_from_srgb;

/// Largest relative change of each sRGB component when a swatch is drawn.
const JITTER_FRACTION: f64 = 0.06;

/// Wood finishes, sRGB.
pub const WOODS: [[f64; 3]; 8] = [
    [0.72, 0.53, 0.34], // oak
    [0.40, 0.26, 0.16], // walnut
    [0.82, 0.68, 0.47], // pine
    [0.55, 0.30, 0.18], // cherry
    [0.87, 0.76, 0.60], // birch
    [0.28, 0.19, 0.13], // dark stain
    [0.92, 0.91, 0.88], // white paint
    [0.13, 0.13, 0.13], // black paint
];

/// Metal and hard plastic finishes, sRGB.
pub const METALS: [[f64; 3]; 5] = [
    [0.78, 0.78, 0.80], // chrome
    [0.60, 0.61, 0.63], // brushed steel
    [0.10, 0.10, 0.11], // black powder coat
    [0.72, 0.58, 0.32], // brass
    [0.90, 0.90, 0.90], // white powder coat
];

/// Upholstery fabrics and leathers, sRGB.
pub const FABRICS: [[f64; 3]; 12] = [
    [0.50, 0.50, 0.52], // grey
    [0.26, 0.26, 0.28], // charcoal
    [0.78, 0.70, 0.58], // beige
    [0.16, 0.21, 0.38], // navy
    [0.27, 0.42, 0.31], // green
    [0.58, 0.16, 0.13], // red
    [0.80, 0.60, 0.22], // mustard
    [0.16, 0.45, 0.48], // teal
    [0.42, 0.25, 0.14], // tan leather
    [0.93, 0.90, 0.82], // cream
    [0.12, 0.11, 0.11], // black leather
    [0.55, 0.45, 0.60], // mauve
];

/// Bedding (sheets, duvets, pillows), sRGB.
pub const BEDDING: [[f64; 3]; 7] = [
    [0.95, 0.95, 0.94], // white
    [0.82, 0.83, 0.85], // light grey
    [0.70, 0.80, 0.90], // pale blue
    [0.90, 0.85, 0.75], // linen
    [0.85, 0.72, 0.74], // dusty pink
    [0.55, 0.62, 0.55], // sage
    [0.30, 0.33, 0.42], // slate
];

/// Car paints, sRGB.
pub const CAR_PAINTS: [[f64; 3]; 11] = [
    [0.93, 0.93, 0.93], // white
    [0.06, 0.06, 0.07], // black
    [0.70, 0.71, 0.73], // silver
    [0.38, 0.39, 0.41], // grey
    [0.65, 0.06, 0.06], // red
    [0.10, 0.25, 0.60], // blue
    [0.07, 0.11, 0.25], // dark blue
    [0.12, 0.32, 0.18], // green
    [0.92, 0.75, 0.10], // yellow
    [0.88, 0.40, 0.08], // orange
    [0.35, 0.24, 0.16], // brown
];

/// Mattress ticking, sRGB.
pub const MATTRESS: [f64; 3] = [0.93, 0.93, 0.90];
/// Tinted glass, sRGB.
pub const GLASS: [f64; 3] = [0.12, 0.16, 0.20];
/// Tyre rubber, sRGB.
pub const RUBBER: [f64; 3] = [0.07, 0.07, 0.07];
/// Alloy wheel rims, sRGB.
pub const ALLOY: [f64; 3] = [0.62, 0.63, 0.65];
/// Unpainted black plastic (bumpers, grilles, casters), sRGB.
pub const BLACK_PLASTIC: [f64; 3] = [0.09, 0.09, 0.10];
/// Headlight lenses, sRGB.
pub const HEADLIGHT: [f64; 3] = [0.90, 0.92, 0.95];
/// Tail-light lenses, sRGB.
pub const TAILLIGHT: [f64; 3] = [0.70, 0.05, 0.05];

/// One swatch of `palette`, jittered, as linear RGB.
pub(crate) fn draw<const N: usize>(sampler: &mut Sampler, palette: &[[f64; 3]; N]) -> [f32; 3] {
    const { assert!(N > 0, "a palette needs a swatch") };
    let index = ((sampler.unit() * N as f64) as usize).min(N - 1);
    jitter(sampler, palette[index])
}

/// A fixed swatch with the same small jitter, as linear RGB.
pub(crate) fn jitter(sampler: &mut Sampler, srgb: [f64; 3]) -> [f32; 3] {
    let scale = 1.0 + sampler.between(-JITTER_FRACTION, JITTER_FRACTION);
    linear_from_srgb(srgb.map(|c| c * scale))
}
