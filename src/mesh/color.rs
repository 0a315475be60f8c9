//! Colour encodings of materials: base colours are linear RGB, texels sRGB 8-bit. The sRGB
//! transfer functions (IEC 61966-2-1) in both directions, used by every part of synth that
//! converts between the two.

/// sRGB8 to linear, as a table.
pub fn srgb_decode_table() -> [f32; 256] {
    std::array::from_fn(|i| {
        let c = i as f32 / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    })
}

/// Linear (clamped to [0, 1]) to sRGB8, rounded.
pub fn srgb_encode(linear: f32) -> u8 {
    let c = linear.clamp(0.0, 1.0);
    let s = if c <= 0.003_130_8 {
        c * 12.92
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0).round() as u8
}
