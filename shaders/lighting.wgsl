// Environment and punctual light (concatenated with brdf.wgsl, material.wgsl and object.wgsl,
// src/render/shaders.rs; object.wgsl calls these functions and owns the frame, object and
// material groups, this file group 3).
//
// When `rig.mode.x` is 0 the object pass shades as it always has (its own Lambert + ambient
// and the frame's one light) and nothing here is called. When it is 1 a surface point is lit by
//   - the environment: diffuse light from nine spherical-harmonic coefficients (`rig.sh`,
//     already convolved with the cosine lobe and divided by pi, so a white Lambertian surface
//     reflects `sum sh[k] Y_k(n)`), looked up with the normal turned into the environment
//     frame (`rig.environment_from_camera`), times the ambient occlusion;
//   - up to three directional lights, each with a shadow map layer of its own, filtered with
//     a 16-tap Poisson disk of radius `lights[k].shadow.z` in shadow-map UV.
// Under PBR shading (`rig_pbr`) the environment goes through brdf.wgsl's model by the split
// sum: the prefiltered specular chain along the reflected ray times the table's directional
// albedo of the specular lobe, and the harmonics' diffuse light times what the specular lobe
// leaves, (1 - specular albedo) (1 - metallic) base colour; the punctual lights through
// `brdf_punctual`.
//
// Ambient occlusion (when `rig.mode.z` > 0): screen space, on the camera depth of the frame
// drawn first into `view_depth` (context, then objects), the Alchemy estimator (McGuire et al.
// 2011) over 12 points in a disk of `rig.mode.w` metres around the pixel, turned per pixel by
// a fixed hash of its position (deterministic).

struct PunctualLight {
    // Unit vector from the surface towards the light, camera coordinates; w: 1 when it casts
    // shadows.
    direction_in_camera: vec4<f32>,
    // Colour times intensity, linear RGB: a white Lambertian surface facing the light
    // reflects this radiance.
    radiance: vec4<f32>,
    // Camera coordinates to this light's shadow-map clip coordinates.
    light_clip_from_camera: mat4x4<f32>,
    // (unused, depth bias in shadow-map depth units, filter radius in shadow-map UV, normal
    // offset in metres).
    shadow: vec4<f32>,
};

struct LightRig {
    // (1: the rig lights, 0: the frame's own light does; punctual light count; ambient
    // occlusion strength; ambient occlusion radius in metres).
    mode: vec4<f32>,
    // Camera coordinates to the environment frame, rotation only, as columns.
    environment_from_camera: mat3x3<f32>,
    // Diffuse spherical harmonics (rgb, w unused), see above.
    sh: array<vec4<f32>, 9>,
    // (levels of the specular chain - 1, unused, unused, unused).
    specular: vec4<f32>,
    lights: array<PunctualLight, 3>,
};

@group(3) @binding(0) var<uniform> rig: LightRig;
// The GGX-prefiltered environment, equirectangular, one mip level per roughness step.
@group(3) @binding(1) var environment_specular_map: texture_2d<f32>;
@group(3) @binding(2) var environment_sampler: sampler;
// Split-sum table: (scale, bias) on F0 by (n . v, roughness).
@group(3) @binding(3) var environment_brdf_lut: texture_2d<f32>;
// One depth layer per punctual light.
@group(3) @binding(4) var light_shadow_maps: texture_depth_2d_array;
@group(3) @binding(5) var light_shadow_sampler: sampler_comparison;
// Camera z (metres) of the frame, as bits; 0 where nothing was drawn.
@group(3) @binding(6) var view_depth: texture_2d<u32>;

// Samples less than this sine above the tangent plane do not occlude.
const AO_BIAS: f32 = 0.1;

// Unit-disk Poisson points (16) for the shadow filter.
const POISSON_16 = array<vec2<f32>, 16>(
    vec2<f32>(-0.94201624, -0.39906216), vec2<f32>(0.94558609, -0.76890725),
    vec2<f32>(-0.09418410, -0.92938870), vec2<f32>(0.34495938, 0.29387760),
    vec2<f32>(-0.91588581, 0.45771432), vec2<f32>(-0.81544232, -0.87912464),
    vec2<f32>(-0.38277543, 0.27676845), vec2<f32>(0.97484398, 0.75648379),
    vec2<f32>(0.44323325, -0.97511554), vec2<f32>(0.53742981, -0.47373420),
    vec2<f32>(-0.26496911, -0.41893023), vec2<f32>(0.79197514, 0.19090188),
    vec2<f32>(-0.24188840, 0.99706507), vec2<f32>(-0.81409955, 0.91437590),
    vec2<f32>(0.19984126, 0.78641367), vec2<f32>(0.14383161, -0.14100790),
);

// Spherical-harmonic basis up to band 2 (the order of `rig.sh`; see src/render/ibl.rs).
fn sh_basis(d: vec3<f32>) -> array<f32, 9> {
    return array<f32, 9>(
        0.282094792,
        0.488602512 * d.y,
        0.488602512 * d.z,
        0.488602512 * d.x,
        1.092548431 * d.x * d.y,
        1.092548431 * d.y * d.z,
        0.315391565 * (3.0 * d.z * d.z - 1.0),
        1.092548431 * d.x * d.z,
        0.546274215 * (d.x * d.x - d.y * d.y),
    );
}

// The radiance a white Lambertian surface with camera-space unit normal `normal` reflects of
// the environment.
fn environment_diffuse(normal: vec3<f32>) -> vec3<f32> {
    let basis = sh_basis(rig.environment_from_camera * normal);
    var sum = vec3<f32>(0.0);
    for (var k = 0; k < 9; k++) {
        sum += rig.sh[k].rgb * basis[k];
    }
    return max(sum, vec3<f32>(0.0));
}

// Equirectangular coordinates of a unit direction of the environment frame.
fn environment_uv(d: vec3<f32>) -> vec2<f32> {
    let phi = atan2(d.x, -d.z);
    let theta = acos(clamp(d.y, -1.0, 1.0));
    return vec2<f32>(0.5 + phi / (2.0 * PI), theta / PI);
}

// Prefiltered radiance arriving along the camera-space unit direction `reflected` for GGX
// roughness `roughness` in [0, 1].
fn environment_specular(reflected: vec3<f32>, roughness: f32) -> vec3<f32> {
    let uv = environment_uv(rig.environment_from_camera * reflected);
    return textureSampleLevel(environment_specular_map, environment_sampler, uv,
        roughness * rig.specular.x).rgb;
}

// Split-sum (scale, bias) on F0 for `n_dot_v` and `roughness`. The coordinates stay within
// the outer texel centres: the environment sampler repeats along u, which must not blend
// n . v = 1 with n . v = 0.
fn environment_brdf(n_dot_v: f32, roughness: f32) -> vec2<f32> {
    let half_texel = 0.5 / vec2<f32>(textureDimensions(environment_brdf_lut));
    let uv = clamp(vec2<f32>(n_dot_v, roughness), half_texel, vec2<f32>(1.0) - half_texel);
    return textureSampleLevel(environment_brdf_lut, environment_sampler, uv, 0.0).rg;
}

// The fraction of punctual light `k` reaching `point_in_camera` (unit shading `normal`): 1
// without a shadow or outside its map.
fn punctual_light_reaching(k: u32, point_in_camera: vec3<f32>, normal: vec3<f32>) -> f32 {
    let light = rig.lights[k];
    if (light.direction_in_camera.w == 0.0) {
        return 1.0;
    }
    let p = point_in_camera + normal * light.shadow.w;
    let clip = light.light_clip_from_camera * vec4<f32>(p, 1.0);
    let ndc = clip.xyz / clip.w;
    let uv = vec2<f32>(ndc.x * 0.5 + 0.5, 0.5 - ndc.y * 0.5);
    if (any(uv < vec2<f32>(0.0)) || any(uv > vec2<f32>(1.0)) || ndc.z < 0.0 || ndc.z > 1.0) {
        return 1.0;
    }
    var lit = 0.0;
    for (var s = 0; s < 16; s++) {
        lit += textureSampleCompareLevel(light_shadow_maps, light_shadow_sampler,
            uv + POISSON_16[s] * light.shadow.z, i32(k), ndc.z - light.shadow.y);
    }
    return lit / 16.0;
}

// The camera-space point seen at integer pixel `pixel`, or z = 0 where nothing was drawn.
fn view_point(pixel: vec2<i32>, intrinsics: vec4<f32>) -> vec3<f32> {
    let z = bitcast<f32>(textureLoad(view_depth, pixel, 0).r);
    let centre = vec2<f32>(pixel) + vec2<f32>(0.5);
    return vec3<f32>((centre.x - intrinsics.y) / intrinsics.x * z,
        (centre.y - intrinsics.z) / intrinsics.x * z, z);
}

// Ambient occlusion at the fragment `frag_xy` (framebuffer coordinates) showing the camera
// point `p` with unit normal `normal`: 1 = open, 0 = closed.
fn ambient_occlusion(frag_xy: vec2<f32>, p: vec3<f32>, normal: vec3<f32>,
    intrinsics: vec4<f32>) -> f32 {
    let strength = rig.mode.z;
    if (strength <= 0.0 || p.z <= 0.0) {
        return 1.0;
    }
    let size = vec2<i32>(textureDimensions(view_depth));
    let radius_m = rig.mode.w;
    let radius_px = min(intrinsics.x * radius_m / p.z, 96.0);
    if (radius_px < 1.0) {
        return 1.0;
    }
    // A fixed per-pixel turn of the pattern (interleaved gradient noise).
    let turn = 2.0 * PI * fract(52.9829189 * fract(dot(floor(frag_xy),
        vec2<f32>(0.06711056, 0.00583715))));
    let c = cos(turn);
    let s = sin(turn);
    var sum = 0.0;
    let count = 12;
    for (var k = 0; k < count; k++) {
        // A spiral of radii sqrt((k + 0.5) / count) and golden-angle steps.
        let r = sqrt((f32(k) + 0.5) / f32(count)) * radius_px;
        let a = f32(k) * 2.39996323;
        let o = vec2<f32>(cos(a), sin(a));
        let offset = vec2<f32>(o.x * c - o.y * s, o.x * s + o.y * c) * r;
        let pixel = vec2<i32>(floor(frag_xy + offset));
        if (any(pixel < vec2<i32>(0)) || any(pixel >= size)) {
            continue;
        }
        let q = view_point(pixel, intrinsics);
        if (q.z <= 0.0) {
            continue;
        }
        let v = q - p;
        let vv = dot(v, v);
        if (vv > radius_m * radius_m || vv < 1e-10) {
            continue;
        }
        // The sine of the sample's elevation above the tangent plane, less a bias against
        // the tessellation of curved surfaces, fading out towards the radius.
        sum += max(dot(v, normal) * inverseSqrt(vv) - AO_BIAS, 0.0)
            * (1.0 - vv / (radius_m * radius_m));
    }
    // Half the disk lies behind an open surface: twice the mean is the occluded share.
    let occlusion = 2.0 * sum / f32(count);
    return clamp(1.0 - strength * occlusion, 0.0, 1.0);
}

// Environment (times ambient occlusion) plus the punctual lights, for a white Lambertian
// surface: multiply by the albedo for the reflected radiance.
fn rig_diffuse(point_in_camera: vec3<f32>, normal: vec3<f32>, frag_xy: vec2<f32>,
    intrinsics: vec4<f32>) -> vec3<f32> {
    var light = environment_diffuse(normal)
        * ambient_occlusion(frag_xy, point_in_camera, normal, intrinsics);
    let count = u32(rig.mode.y);
    for (var k = 0u; k < count; k++) {
        let l = rig.lights[k];
        let cosine = max(dot(normal, l.direction_in_camera.xyz), 0.0);
        if (cosine > 0.0) {
            light += l.radiance.rgb * cosine * punctual_light_reaching(k, point_in_camera, normal);
        }
    }
    return light;
}

// The radiance a metallic-roughness surface (brdf.wgsl) at `point_in_camera` reflects towards
// `v` under the rig. `geometric_normal` (shadow offsets, ambient occlusion) and `n` (the
// shading normal) are unit, camera coordinates. The environment by the split sum: with the
// specular lobe's directional albedo `s = f0 * scale + bias` from the table, diffuse
// `(1 - s) (1 - metallic) base_colour E(n)` plus specular `s` times the prefiltered radiance
// along the reflection, both times the ambient and the material's occlusion (so a white
// dielectric in a uniform environment reflects exactly that environment); each punctual light
// through `brdf_punctual`, whose irradiance is pi times its radiance (a white Lambertian facing
// it reflects its radiance, as under Lambert shading), times the light reaching the point.
fn rig_pbr(point_in_camera: vec3<f32>, geometric_normal: vec3<f32>, n: vec3<f32>,
    v: vec3<f32>, base_colour: vec3<f32>, metallic: f32, roughness: f32, occlusion: f32,
    frag_xy: vec2<f32>, intrinsics: vec4<f32>) -> vec3<f32> {
    let r = clamp(roughness, MIN_ROUGHNESS, 1.0);
    let n_dot_v = clamp(dot(n, v), MIN_N_DOT_V, 1.0);
    let terms = environment_brdf(n_dot_v, r);
    let specular_albedo = specular_f0(base_colour, metallic) * terms.x + vec3<f32>(terms.y);
    let diffuse = (vec3<f32>(1.0) - specular_albedo) * (1.0 - metallic) * base_colour
        * environment_diffuse(n);
    let specular = specular_albedo * environment_specular(reflect(-v, n), r);
    var radiance = (diffuse + specular) * (occlusion
        * ambient_occlusion(frag_xy, point_in_camera, geometric_normal, intrinsics));
    let count = u32(rig.mode.y);
    for (var k = 0u; k < count; k++) {
        let l = rig.lights[k];
        let reflected = brdf_punctual(n, v, l.direction_in_camera.xyz, base_colour, metallic,
            roughness);
        if (any(reflected > vec3<f32>(0.0))) {
            radiance += l.radiance.rgb * reflected
                * (PI * punctual_light_reaching(k, point_in_camera, geometric_normal));
        }
    }
    return radiance;
}

// The depth pre-pass of ambient occlusion: camera z as bits.
@fragment
fn fs_view_depth(in: VertexOutput) -> @location(0) vec4<u32> {
    return vec4<u32>(bitcast<u32>(in.point_in_camera.z), 0u, 0u, 0u);
}
