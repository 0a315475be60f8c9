// The material bind group (group 2) and what a fragment reads from it: the surface's shading
// normal (normal-mapped), base colour, metallic, roughness and occlusion, with the procedural
// patterns of the built-in families' material classes. Concatenated after brdf.wgsl and ahead
// of object.wgsl (src/render/shaders.rs).
//
// Lambert shading (`pbr_shading` off) reads only `base_color` and `base_color_texture`, exactly
// as before PBR existed; everything else here is read under PBR shading alone.

struct Material {
    // Base colour, linear RGB (w unused); multiplies the texel.
    base_color: vec4<f32>,
    // (metallic, roughness, normal scale, occlusion strength).
    pbr: vec4<f32>,
    // (pattern feature size in metres, pattern strength in [0, 1], unused, unused).
    pattern: vec4<f32>,
    // The pattern's direction (grain, brushing) in object coordinates, unit (w unused).
    pattern_axis: vec4<f32>,
    // (unused; which maps are attached (MAP_* bits); material class (CLASS_*); pattern seed).
    flags: vec4<u32>,
};

@group(2) @binding(0) var<uniform> material: Material;
// The material's colour texture (sRGB texels, decoded to linear by sampling); 1x1 white when it
// has none.
@group(2) @binding(1) var base_color_texture: texture_2d<f32>;
@group(2) @binding(2) var base_color_sampler: sampler;
// Linear data textures (1x1 white when absent): G roughness, B metallic; tangent-space normal
// (RGB = xyz * 0.5 + 0.5); R occlusion.
@group(2) @binding(3) var metallic_roughness_texture: texture_2d<f32>;
@group(2) @binding(4) var normal_texture: texture_2d<f32>;
@group(2) @binding(5) var occlusion_texture: texture_2d<f32>;

const MAP_METALLIC_ROUGHNESS: u32 = 1u;
const MAP_NORMAL: u32 = 2u;
const MAP_OCCLUSION: u32 = 4u;
const CLASS_NONE: u32 = 0u;
const CLASS_WOOD: u32 = 1u;
const CLASS_FABRIC: u32 = 2u;
const CLASS_LEATHER: u32 = 3u;
const CLASS_METAL: u32 = 4u;
const CLASS_PLASTIC: u32 = 5u;

// Whether materials are shaded physically (`[render] shading = "pbr"`), else by Lambert's law.
// A pipeline constant rather than a uniform for the reason object.wgsl's `rig_lighting` gives:
// a software rasteriser runs both sides of a branch on a uniform, so Lambert frames would pay
// for the PBR code. The renderer's shading is fixed when it is built.
override pbr_shading: bool = false;

// What the lights see of a surface point.
struct Surface {
    // Unit shading normal in camera coordinates, on the viewer's side of the surface.
    normal: vec3<f32>,
    // Base colour, linear RGB: factor times texel times pattern (not the instance's jitter).
    base_colour: vec3<f32>,
    metallic: f32,
    roughness: f32,
    // Ambient occlusion in [0, 1]: the share of indirect light that reaches the point.
    occlusion: f32,
};

// --- Procedural patterns: 3D value noise from an integer hash, evaluated in object metres. ---

fn hash_u32(x: u32) -> u32 {
    var h = x;
    h ^= h >> 16u;
    h *= 0x7feb352du;
    h ^= h >> 15u;
    h *= 0x846ca68bu;
    h ^= h >> 16u;
    return h;
}

// A value in [0, 1] for lattice point `c`.
fn lattice_value(c: vec3<i32>, seed: u32) -> f32 {
    let h = hash_u32(bitcast<u32>(c.x) ^ hash_u32(bitcast<u32>(c.y) ^ hash_u32(bitcast<u32>(c.z) ^ seed)));
    return f32(h >> 8u) / 16777215.0;
}

// Smooth 3D value noise in [0, 1] with unit lattice spacing.
fn value_noise(p: vec3<f32>, seed: u32) -> f32 {
    let cell = floor(p);
    let f = p - cell;
    let w = f * f * (vec3<f32>(3.0) - 2.0 * f);
    let c = vec3<i32>(cell);
    let x00 = mix(lattice_value(c, seed), lattice_value(c + vec3<i32>(1, 0, 0), seed), w.x);
    let x10 = mix(lattice_value(c + vec3<i32>(0, 1, 0), seed), lattice_value(c + vec3<i32>(1, 1, 0), seed), w.x);
    let x01 = mix(lattice_value(c + vec3<i32>(0, 0, 1), seed), lattice_value(c + vec3<i32>(1, 0, 1), seed), w.x);
    let x11 = mix(lattice_value(c + vec3<i32>(0, 1, 1), seed), lattice_value(c + vec3<i32>(1, 1, 1), seed), w.x);
    return mix(mix(x00, x10, w.y), mix(x01, x11, w.y), w.z);
}

// Distance to the nearest of one jittered feature point per unit cell (the 2 x 2 x 2 cells
// around `p`): cellular noise for leather's pebbles, about 0.5 on average.
fn cellular(p: vec3<f32>, seed: u32) -> f32 {
    let base = vec3<i32>(floor(p - vec3<f32>(0.5)));
    var nearest = 4.0;
    for (var k = 0; k < 8; k++) {
        let c = base + vec3<i32>(k & 1, (k >> 1u) & 1, (k >> 2u) & 1);
        let jitter = vec3<f32>(
            lattice_value(c, seed),
            lattice_value(c, seed ^ 0x51ed27u),
            lattice_value(c, seed ^ 0x2c1b3cu),
        );
        nearest = min(nearest, length(vec3<f32>(c) + jitter - p));
    }
    return nearest;
}

// Two unit vectors perpendicular to unit `a` and to each other.
fn perpendiculars(a: vec3<f32>) -> mat2x3<f32> {
    var helper = vec3<f32>(1.0, 0.0, 0.0);
    if (abs(a.x) > 0.9) {
        helper = vec3<f32>(0.0, 1.0, 0.0);
    }
    let u = normalize(cross(a, helper));
    return mat2x3<f32>(u, cross(a, u));
}

// The class pattern at `p` (object metres) with object-frame normal `n`: (colour factor,
// roughness offset), both about their mean (1, 0) so that fading a pattern out keeps the
// surface's average look.
fn class_pattern(code: u32, p: vec3<f32>, n: vec3<f32>) -> vec2<f32> {
    let scale = max(material.pattern.x, 1e-5);
    let seed = material.flags.w;
    let axis = material.pattern_axis.xyz;
    let q = p / scale;
    var out = vec2<f32>(1.0, 0.0);
    switch (code) {
        case CLASS_WOOD: {
            // Growth rings around an axis through a seed-drawn pith, warped by low-frequency
            // noise, plus fine streaks along the grain.
            let pith = vec3<f32>(lattice_value(vec3<i32>(1, 2, 3), seed),
                lattice_value(vec3<i32>(4, 5, 6), seed), 0.0) * 40.0;
            let across = perpendiculars(axis);
            let radial = vec2<f32>(dot(q, across[0]), dot(q, across[1])) + pith.xy;
            let along = dot(q, axis);
            let warp = 2.0 * value_noise(vec3<f32>(radial * 0.08, along * 0.02), seed);
            let ring = fract(length(radial) + warp);
            // Late wood: a dark band over the last third of each ring.
            let late = smoothstep(0.6, 0.95, ring);
            let streak = value_noise(vec3<f32>(radial * 3.0, along * 0.05), seed ^ 0x9e37u);
            out = vec2<f32>(1.0 - 0.35 * (late - 0.3) - 0.12 * (streak - 0.5), 0.08 * (late - 0.3));
        }
        case CLASS_FABRIC: {
            // Plain weave on the plane facing the dominant normal axis: warp and weft threads
            // alternate over and under.
            let m = abs(n);
            var uv = q.xy;
            if (m.x >= m.y && m.x >= m.z) {
                uv = q.yz;
            } else if (m.y >= m.z) {
                uv = q.xz;
            }
            let thread = 0.5 + 0.5 * cos(2.0 * PI * uv);
            let over = step(0.5, fract(0.5 * (floor(uv.x) + floor(uv.y))));
            let height = mix(thread.y, thread.x, over);
            let fuzz = value_noise(q * 4.0, seed);
            out = vec2<f32>(1.0 + 0.3 * (height - 0.5) + 0.06 * (fuzz - 0.5), 0.0);
        }
        case CLASS_LEATHER: {
            // Pebbles: the crevices between cells are darker and rougher.
            let crevice = smoothstep(0.35, 0.75, cellular(q, seed));
            out = vec2<f32>(1.0 - 0.25 * (crevice - 0.4), 0.15 * (crevice - 0.4));
        }
        case CLASS_METAL: {
            // Brushing: noise stretched 60 times along the brushing direction.
            let across = perpendiculars(axis);
            let s = vec3<f32>(dot(q, across[0]), dot(q, across[1]), dot(q, axis) / 60.0);
            let streak = value_noise(s, seed);
            out = vec2<f32>(1.0 + 0.10 * (streak - 0.5), 0.20 * (streak - 0.5));
        }
        case CLASS_PLASTIC: {
            let speckle = value_noise(q, seed);
            out = vec2<f32>(1.0 + 0.05 * (speckle - 0.5), 0.06 * (speckle - 0.5));
        }
        default: {}
    }
    return out;
}

// The surface at a fragment: `uv` its texture coordinates, `point_in_object` its object-frame
// position (metres), `normal` the unit interpolated normal in camera coordinates already turned
// to the viewer's side, `tangent` the triangle's tangent in camera coordinates (w: the
// bitangent's handedness, +1 or -1). Call it from uniform control flow (it takes derivatives).
fn material_surface(
    uv: vec2<f32>,
    point_in_object: vec3<f32>,
    normal: vec3<f32>,
    tangent: vec4<f32>,
) -> Surface {
    var s: Surface;
    let maps = material.flags.y;
    let texel = textureSample(base_color_texture, base_color_sampler, uv).rgb;
    let mr = textureSample(metallic_roughness_texture, base_color_sampler, uv);
    let encoded_normal = textureSample(normal_texture, base_color_sampler, uv).xyz;
    let occlusion = textureSample(occlusion_texture, base_color_sampler, uv).r;
    // The pattern fades to its mean where one feature spans less than two pixels, so it never
    // aliases into moire.
    let footprint_m = length(fwidth(point_in_object));
    s.base_colour = material.base_color.rgb * texel;
    s.metallic = material.pbr.x;
    s.roughness = material.pbr.y;
    if ((maps & MAP_METALLIC_ROUGHNESS) != 0u) {
        s.roughness *= mr.g;
        s.metallic *= mr.b;
    }
    s.occlusion = 1.0;
    if ((maps & MAP_OCCLUSION) != 0u) {
        s.occlusion = 1.0 + material.pbr.w * (occlusion - 1.0);
    }
    s.normal = normal;
    if ((maps & MAP_NORMAL) != 0u) {
        let t = normalize(tangent.xyz - normal * dot(normal, tangent.xyz));
        let b = cross(normal, t) * tangent.w;
        var m = encoded_normal * 2.0 - vec3<f32>(1.0);
        m = vec3<f32>(m.xy * material.pbr.z, m.z);
        let mapped = t * m.x + b * m.y + normal * m.z;
        if (dot(mapped, mapped) > 1e-12) {
            s.normal = normalize(mapped);
        }
    }
    let code = material.flags.z;
    if (code != CLASS_NONE) {
        let fade = 1.0 - smoothstep(0.25, 0.5, footprint_m / max(material.pattern.x, 1e-5));
        let normal_in_object = object.object_from_camera_rotation * normal;
        let pattern = class_pattern(code, point_in_object, normal_in_object);
        let amount = material.pattern.y * fade;
        s.base_colour *= max(1.0 + amount * (pattern.x - 1.0), 0.0);
        s.roughness += amount * pattern.y;
    }
    s.roughness = clamp(s.roughness, 0.0, 1.0);
    s.metallic = clamp(s.metallic, 0.0, 1.0);
    return s;
}
