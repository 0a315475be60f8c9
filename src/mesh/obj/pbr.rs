//! MTL's Phong-era statements mapped onto the metallic-roughness [`Material`]: `Ks`/`Ns` to
//! metallic and roughness, `bump`/`map_Bump`/`norm` to a tangent-space normal map (height maps
//! converted), and the PBR extension (`Pr`, `Pm`, `map_Pr`, `map_Pm`) read as written. The
//! table of the mapping is in docs/realism.md.
//!
//! Kept apart from `read` because it is a choice of heuristics, not parsing: the parser (tobj)
//! hands over the statements and this file decides what they mean.

use std::sync::Arc;

use image::RgbaImage;

use crate::mesh::{Material, Texture};

/// Below this largest `Ks` channel a material has no specular highlight in Phong terms: it is
/// mapped to a fully rough dielectric whatever its `Ns`.
pub const NO_SPECULAR_KS: f32 = 0.01;
/// A material is taken for a metal when its largest `Ks` channel reaches this ...
pub const METAL_MIN_KS: f32 = 0.5;
/// ... and its `Ks` is tinted: `(max - min) / max` of its channels at least this. A dielectric's
/// highlight is white; only metals colour it (gold, brass, copper). A grey `Ks`, which exporters
/// write for everything, never makes a metal.
pub const METAL_MIN_KS_TINT: f32 = 0.2;
/// A bump map is a height map unless its channels differ by more than this (8-bit units) in
/// some texel: a grey image is heights, a coloured one is already a normal map.
pub const GREY_TOLERANCE: u8 = 2;
/// Slope of the converted normal map per unit of height change across one texel, times the
/// statement's `-bm` multiplier: a height step of 1/4 between neighbours tilts the normal 45°.
pub const BUMP_SLOPE_PER_TEXEL: f32 = 4.0;

/// Perceptual roughness for a Phong exponent `Ns`: `sqrt(2 / (Ns + 2))`, the roughness whose
/// GGX alpha (roughness squared) matches the Blinn-Phong lobe of that exponent.
pub fn roughness_from_shininess(ns: f32) -> f32 {
    if ns.is_finite() && ns >= 0.0 {
        (2.0 / (ns + 2.0)).sqrt().clamp(0.0, 1.0)
    } else {
        1.0
    }
}

/// Sets `metallic` and `roughness` from `Ks` and `Ns`. The base colour stays `Kd` (or the
/// `map_Kd` texture), which Lambert shading uses too.
pub fn apply_phong(material: &mut Material, ks: Option<[f32; 3]>, ns: Option<f32>) {
    let ks = ks.unwrap_or([0.0; 3]).map(|v| {
        if v.is_finite() {
            v.clamp(0.0, 1.0)
        } else {
            0.0
        }
    });
    let ks_max = ks.iter().copied().fold(0.0, f32::max);
    let ks_min = ks.iter().copied().fold(1.0, f32::min);
    material.metallic = 0.0;
    material.roughness = 1.0;
    if ks_max < NO_SPECULAR_KS {
        return;
    }
    material.roughness = ns.map_or(1.0, roughness_from_shininess);
    if ks_max >= METAL_MIN_KS && (ks_max - ks_min) / ks_max >= METAL_MIN_KS_TINT {
        material.metallic = 1.0;
    }
}

/// The `-bm` multiplier of a `bump` statement's options (1 without one).
pub fn bump_multiplier(statement: &str) -> f32 {
    let mut words = statement.split_whitespace();
    while let Some(word) = words.next() {
        if word == "-bm" {
            return words
                .next()
                .and_then(|w| w.parse::<f32>().ok())
                .filter(|v| v.is_finite())
                .unwrap_or(1.0);
        }
    }
    1.0
}

/// Whether every texel has equal channels (within [`GREY_TOLERANCE`]): a height map.
pub fn is_grey(image: &RgbaImage) -> bool {
    image.pixels().all(|p| {
        let [r, g, b, _] = p.0;
        r.abs_diff(g) <= GREY_TOLERANCE && g.abs_diff(b) <= GREY_TOLERANCE
    })
}

/// A tangent-space normal map (glTF's encoding: +x right, +y up the image) from a height map
/// (its red channel, brighter is higher), by central differences that wrap at the borders.
pub fn normal_map_from_heights(heights: &RgbaImage, multiplier: f32) -> RgbaImage {
    let (w, h) = heights.dimensions();
    let at = |x: i64, y: i64| {
        let x = x.rem_euclid(i64::from(w)) as u32;
        let y = y.rem_euclid(i64::from(h)) as u32;
        f32::from(heights.get_pixel(x, y).0[0]) / 255.0
    };
    let slope = BUMP_SLOPE_PER_TEXEL * multiplier;
    RgbaImage::from_fn(w, h, |x, y| {
        let (x, y) = (i64::from(x), i64::from(y));
        let d_right = (at(x + 1, y) - at(x - 1, y)) / 2.0;
        // Image rows run down; the normal map's +y runs up.
        let d_up = (at(x, y - 1) - at(x, y + 1)) / 2.0;
        let n = [-slope * d_right, -slope * d_up, 1.0];
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let encode = |v: f32| ((v / len * 0.5 + 0.5) * 255.0).round().clamp(0.0, 255.0) as u8;
        image::Rgba([encode(n[0]), encode(n[1]), encode(n[2]), 255])
    })
}

/// The normal texture of a `bump`/`map_Bump` map: converted when it holds heights, as it is
/// when it is already a normal map.
pub fn bump_to_normal_texture(texture: Texture, multiplier: f32) -> Texture {
    if is_grey(&texture.image) {
        Texture {
            name: texture.name.clone(),
            image: Arc::new(normal_map_from_heights(&texture.image, multiplier)),
        }
    } else {
        texture
    }
}

/// glTF's metallic-roughness texture (green roughness, blue metallic) from MTL's separate
/// `map_Pr` and `map_Pm` maps (their red channel), resized to the larger of the two. A
/// missing map leaves its channel at 1, so the scalar factor alone applies.
pub fn metallic_roughness_texture(
    roughness: Option<&Texture>,
    metallic: Option<&Texture>,
) -> Option<Texture> {
    let size = |t: Option<&Texture>| t.map_or((0, 0), |t| t.image.dimensions());
    let (rw, rh) = size(roughness);
    let (mw, mh) = size(metallic);
    let (w, h) = (rw.max(mw), rh.max(mh));
    if w == 0 || h == 0 {
        return None;
    }
    let channel = |t: Option<&Texture>| {
        t.map(|t| {
            if t.image.dimensions() == (w, h) {
                t.image.as_ref().clone()
            } else {
                image::imageops::resize(
                    t.image.as_ref(),
                    w,
                    h,
                    image::imageops::FilterType::Triangle,
                )
            }
        })
    };
    let r = channel(roughness);
    let m = channel(metallic);
    let image = RgbaImage::from_fn(w, h, |x, y| {
        let g = r.as_ref().map_or(255, |i| i.get_pixel(x, y).0[0]);
        let b = m.as_ref().map_or(255, |i| i.get_pixel(x, y).0[0]);
        image::Rgba([255, g, b, 255])
    });
    let names: Vec<&str> = [roughness, metallic]
        .into_iter()
        .flatten()
        .map(|t| t.name.as_str())
        .collect();
    Some(Texture {
        name: names.join("+"),
        image: Arc::new(image),
    })
}

/// A scalar PBR statement (`Pr 0.4`), clamped to [0, 1]; `None` when absent or not a number.
pub fn unit_parameter(value: Option<&String>) -> Option<f32> {
    value
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse::<f32>().ok())
        .filter(|v| v.is_finite())
        .map(|v| v.clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shininess_maps_to_the_documented_roughness() {
        assert!((roughness_from_shininess(0.0) - 1.0).abs() < 1e-6);
        assert!((roughness_from_shininess(98.0) - 0.02f32.sqrt()).abs() < 1e-6);
        assert_eq!(roughness_from_shininess(f32::NAN), 1.0);
    }

    #[test]
    fn a_bright_tinted_specular_is_a_metal_and_a_grey_one_is_not() {
        let mut m = Material {
            base_color: [0.8, 0.6, 0.2],
            ..Default::default()
        };
        apply_phong(&mut m, Some([0.9, 0.7, 0.3]), Some(200.0));
        assert_eq!(m.metallic, 1.0);
        assert_eq!(m.base_color, [0.8, 0.6, 0.2], "Kd stays the base colour");
        let mut m = Material::default();
        apply_phong(&mut m, Some([0.5; 3]), Some(30.0));
        assert_eq!(m.metallic, 0.0);
        assert!((m.roughness - (2.0f32 / 32.0).sqrt()).abs() < 1e-6);
        let mut m = Material::default();
        apply_phong(&mut m, Some([0.0; 3]), Some(500.0));
        assert_eq!((m.metallic, m.roughness), (0.0, 1.0));
    }

    #[test]
    fn a_height_ramp_tilts_the_normal_against_the_slope() {
        // Heights rising to the right: the normal leans left (-x), not up or down.
        let heights = RgbaImage::from_fn(8, 8, |x, _| {
            let v = (x * 16) as u8;
            image::Rgba([v, v, v, 255])
        });
        let normals = normal_map_from_heights(&heights, 1.0);
        let p = normals.get_pixel(3, 3).0;
        assert!(p[0] < 128, "x {}", p[0]);
        assert!(p[1].abs_diff(128) <= 1, "y {}", p[1]);
        assert!(p[2] > 200, "z {}", p[2]);
        assert!(is_grey(&heights));
        assert!(!is_grey(&normals));
        assert_eq!(bump_multiplier("-bm 0.5 bump.png"), 0.5);
        assert_eq!(bump_multiplier("bump.png"), 1.0);
    }
}
