//! Material classes of the procedural families: each part's material gets a class (wood,
//! fabric, leather, metal, plastic), a metallic and roughness, and a procedural pattern (grain,
//! weave, pebbling, brushing, speckle) drawn from the model's seed.
//!
//! The class follows from the palette swatch a part's colour was drawn from (an oak swatch is
//! wood, a chrome one metal, a leather one leather), so the families themselves stay untouched
//! and their geometry and colours keep every byte. The draws use their own stream of the
//! model's seed; the families' samplers never see them. Lambert shading ignores all of it, so
//! only `[render] shading = "pbr"` shows the classes (docs/realism.md).

use super::palette;
use super::params::Sampler;
use super::parts::linear_from_srgb;
use crate::mesh::{MaterialClass, Mesh, ProceduralSurface};
use crate::seed::{Stream, derive_seed};

/// The key under which a model's material draws derive from its seed (within the model pool's
/// stream), so that they are independent of the family's own draws.
const MATERIAL_KEY: u64 = 0x4d41_5452;

/// Largest relative colour scale the palettes' jitter applies (`palette::JITTER_FRACTION`),
/// with a margin for f32 rounding.
const JITTER_MARGIN: f64 = 0.065;

/// How a class of surface is drawn: its ranges of metallic, roughness, pattern size and
/// strength.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Finish {
    /// The class.
    pub class: MaterialClass,
    /// Metallic range.
    pub metallic: (f64, f64),
    /// Perceptual roughness range.
    pub roughness: (f64, f64),
    /// Pattern feature size range, metres.
    pub scale_m: (f64, f64),
    /// Pattern strength range.
    pub strength: (f64, f64),
}

/// Natural wood: grain rings a few millimetres apart, satin lacquer.
pub const WOOD: Finish = Finish {
    class: MaterialClass::Wood,
    metallic: (0.0, 0.0),
    roughness: (0.45, 0.75),
    scale_m: (0.003, 0.010),
    strength: (0.6, 1.0),
};
/// Painted wood and powder coat: a faint speckle under a paint layer.
pub const PAINT: Finish = Finish {
    class: MaterialClass::Plastic,
    metallic: (0.0, 0.0),
    roughness: (0.35, 0.6),
    scale_m: (0.002, 0.006),
    strength: (0.3, 0.7),
};
/// Woven upholstery and bedding.
pub const FABRIC: Finish = Finish {
    class: MaterialClass::Fabric,
    metallic: (0.0, 0.0),
    roughness: (0.85, 1.0),
    scale_m: (0.0015, 0.004),
    strength: (0.5, 1.0),
};
/// Leather: pebbled grain, a soft sheen.
pub const LEATHER: Finish = Finish {
    class: MaterialClass::Leather,
    metallic: (0.0, 0.0),
    roughness: (0.4, 0.65),
    scale_m: (0.0015, 0.004),
    strength: (0.5, 1.0),
};
/// Bare metal: brushed steel, chrome, brass, alloy rims.
pub const METAL: Finish = Finish {
    class: MaterialClass::Metal,
    metallic: (1.0, 1.0),
    roughness: (0.2, 0.45),
    scale_m: (0.0003, 0.001),
    strength: (0.5, 1.0),
};
/// Moulded plastic (casters, bumpers, lenses).
pub const PLASTIC: Finish = Finish {
    class: MaterialClass::Plastic,
    metallic: (0.0, 0.0),
    roughness: (0.3, 0.6),
    scale_m: (0.002, 0.008),
    strength: (0.3, 0.7),
};
/// Clear-coated car paint: smooth and glossy.
pub const CAR_PAINT: Finish = Finish {
    class: MaterialClass::Plastic,
    metallic: (0.0, 0.0),
    roughness: (0.15, 0.35),
    scale_m: (0.002, 0.006),
    strength: (0.2, 0.5),
};
/// Glass stand-in (synth has no transparent class): a very smooth dielectric.
pub const GLASS: Finish = Finish {
    class: MaterialClass::Plastic,
    metallic: (0.0, 0.0),
    roughness: (0.05, 0.12),
    scale_m: (0.002, 0.006),
    strength: (0.0, 0.2),
};
/// Tyre rubber.
pub const RUBBER: Finish = Finish {
    class: MaterialClass::Plastic,
    metallic: (0.0, 0.0),
    roughness: (0.75, 0.95),
    scale_m: (0.001, 0.003),
    strength: (0.4, 0.8),
};

/// Every palette swatch (sRGB) with the finish its parts get.
fn swatches() -> Vec<([f64; 3], Finish)> {
    let mut out = Vec::new();
    for (i, &w) in palette::WOODS.iter().enumerate() {
        // The last two "woods" are white and black paint.
        out.push((w, if i < 6 { WOOD } else { PAINT }));
    }
    for (i, &m) in palette::METALS.iter().enumerate() {
        // Black and white powder coat are paint over metal.
        out.push((m, if i == 2 || i == 4 { PAINT } else { METAL }));
    }
    for (i, &f) in palette::FABRICS.iter().enumerate() {
        out.push((f, if i == 8 || i == 10 { LEATHER } else { FABRIC }));
    }
    out.extend(palette::BEDDING.iter().map(|&b| (b, FABRIC)));
    out.extend(palette::CAR_PAINTS.iter().map(|&c| (c, CAR_PAINT)));
    out.extend([
        (palette::MATTRESS, FABRIC),
        (palette::GLASS, GLASS),
        (palette::RUBBER, RUBBER),
        (palette::ALLOY, METAL),
        (palette::BLACK_PLASTIC, PLASTIC),
        (palette::HEADLIGHT, GLASS),
        (palette::TAILLIGHT, GLASS),
    ]);
    out
}

/// The finish of a linear-RGB colour: that of the swatch it is a jittered copy of (the palettes
/// jitter by one scale on all channels), or [`PLASTIC`] for a colour from no palette.
pub fn finish_of(linear: [f32; 3]) -> Finish {
    // Back to sRGB, where the jitter scales the swatch.
    let srgb = linear.map(|c| crate::mesh::color::srgb_encode(c) as f64 / 255.0);
    let mut best: Option<(f64, Finish)> = None;
    for (swatch, finish) in swatches() {
        let ss: f64 = swatch.iter().map(|s| s * s).sum();
        if ss <= 0.0 {
            continue;
        }
        let scale = swatch.iter().zip(&srgb).map(|(s, c)| s * c).sum::<f64>() / ss;
        if (scale - 1.0).abs() > JITTER_MARGIN {
            continue;
        }
        let residual: f64 = swatch
            .iter()
            .zip(&srgb)
            .map(|(s, c)| (c - s * scale).powi(2))
            .sum();
        if best.is_none_or(|(r, _)| residual < r) {
            best = Some((residual, finish));
        }
    }
    // 8-bit re-encoding leaves at most ~0.003 per channel.
    match best {
        Some((residual, finish)) if residual < 3.0 * 0.006f64.powi(2) => finish,
        _ => PLASTIC,
    }
}

/// The unit object-frame axis along which a material's triangles have the most edge length:
/// the grain of a leg runs up it, of a table top along its long side.
fn dominant_axis(mesh: &Mesh, material: u32) -> [f32; 3] {
    let mut length = [0.0f64; 3];
    for (t, &m) in mesh.triangles.iter().zip(&mesh.triangle_materials) {
        if m != material {
            continue;
        }
        for k in 0..3 {
            let a = mesh.positions[t[k] as usize];
            let b = mesh.positions[t[(k + 1) % 3] as usize];
            for axis in 0..3 {
                length[axis] += f64::from((a[axis] - b[axis]).abs());
            }
        }
    }
    let mut axis = [0.0; 3];
    let best = (0..3)
        .max_by(|&i, &j| length[i].total_cmp(&length[j]))
        .unwrap_or(1);
    axis[best] = 1.0;
    axis
}

/// Gives every material of a procedural model (built from `seed`) its class, metallic,
/// roughness and pattern. Colours, names and geometry are unchanged.
pub fn assign(mesh: &mut Mesh, seed: u64) {
    let mut sampler = Sampler::new(derive_seed(seed, Stream::ModelPool, &[MATERIAL_KEY]));
    let axes: Vec<[f32; 3]> = (0..mesh.materials.len() as u32)
        .map(|m| dominant_axis(mesh, m))
        .collect();
    for (material, axis) in mesh.materials.iter_mut().zip(axes) {
        let finish = finish_of(material.base_color);
        let mut draw = |(lo, hi): (f64, f64)| sampler.between(lo, hi.max(lo));
        material.metallic = draw(finish.metallic) as f32;
        material.roughness = draw(finish.roughness) as f32;
        let scale_m = draw(finish.scale_m) as f32;
        let strength = draw(finish.strength) as f32;
        material.procedural = Some(ProceduralSurface {
            class: finish.class,
            scale_m,
            strength,
            axis,
            seed: (sampler.unit() * f64::from(u32::MAX)) as u32,
        });
    }
}

/// The linear colour of an sRGB swatch, as the palettes hand it out unjittered.
pub fn swatch_linear(srgb: [f64; 3]) -> [f32; 3] {
    linear_from_srgb(srgb)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Category;

    #[test]
    fn swatches_map_to_their_class_through_the_jitter() {
        for scale in [0.94, 1.0, 1.06] {
            let jittered = |s: [f64; 3]| swatch_linear(s.map(|c| c * scale));
            assert_eq!(
                finish_of(jittered(palette::WOODS[0])),
                WOOD,
                "oak at {scale}"
            );
            assert_eq!(finish_of(jittered(palette::METALS[0])), METAL, "chrome");
            assert_eq!(
                finish_of(jittered(palette::FABRICS[8])),
                LEATHER,
                "tan leather"
            );
            assert_eq!(finish_of(jittered(palette::FABRICS[3])), FABRIC, "navy");
            assert_eq!(finish_of(jittered(palette::RUBBER)), RUBBER, "tyre");
        }
        assert_eq!(finish_of([0.0, 1.0, 0.0]), PLASTIC, "no palette's colour");
    }

    #[test]
    fn every_model_gets_classes_deterministically_and_in_range() {
        for category in Category::ALL {
            for seed in 0..12 {
                let a = crate::procedural::build_model(category, seed).mesh;
                let b = crate::procedural::build_model(category, seed).mesh;
                assert_eq!(a, b);
                for m in &a.materials {
                    let p = m.procedural.expect("a class");
                    let finish = swatches()
                        .into_iter()
                        .map(|(_, f)| f)
                        .chain([PLASTIC])
                        .find(|f| {
                            f.class == p.class
                                && (f.roughness.0..=f.roughness.1).contains(&f64::from(m.roughness))
                                && (f.scale_m.0..=f.scale_m.1).contains(&f64::from(p.scale_m))
                        });
                    assert!(finish.is_some(), "{category:?} {seed} {}: {m:?}", m.name);
                    assert!((0.0..=1.0).contains(&m.metallic));
                    assert_eq!(p.axis.iter().map(|a| a * a).sum::<f32>(), 1.0);
                }
            }
        }
        // Wooden chairs exist and their wood is wood: some seed draws a wood frame.
        let wooden = (0..40).any(|seed| {
            crate::procedural::build_model(Category::Chair, seed)
                .mesh
                .materials
                .iter()
                .any(|m| m.procedural.is_some_and(|p| p.class == MaterialClass::Wood))
        });
        assert!(wooden);
    }
}
