// Metallic-roughness BRDF (glTF 2.0's model), linear RGB. Concatenated ahead of the object
// pass's other files (src/render/shaders.rs); pure functions, no bindings. `src/render/brdf.rs`
// is the same arithmetic on the CPU, the reference the tests hold the rendered pixels to.
//
// f(v, l) = diffuse + specular with
//   diffuse  = (1 - F) * (1 - metallic) * base_colour / pi                   (Lambert)
//   specular = F * D * V                                                      (Cook-Torrance)
//   D = GGX (Trowbridge-Reitz) with alpha = roughness^2
//   V = Smith height-correlated visibility, G / (4 n.l n.v) folded in
//   F = Schlick with F0 = mix(0.04, base_colour, metallic)
// Energy: the diffuse lobe only gets what the Fresnel term did not reflect, and metals have
// none; so a white surface never reflects more than it receives (up to the specular lobe's
// missing multiple scattering, a loss at high roughness).

const PI: f32 = 3.14159265358979;
// Specular reflectance at normal incidence of every dielectric (index of refraction 1.5).
const DIELECTRIC_F0: f32 = 0.04;
// The smallest perceptual roughness: a perfect mirror's GGX lobe is a delta no rasteriser can
// sample, and alpha below ~1e-3 overflows f32 in D.
const MIN_ROUGHNESS: f32 = 0.045;
// n.v never reaches 0 in the visibility term (silhouettes, normal-mapped back faces).
const MIN_N_DOT_V: f32 = 1e-4;

// GGX normal distribution D(h) for alpha = roughness^2.
fn distribution_ggx(n_dot_h: f32, alpha: f32) -> f32 {
    let a2 = alpha * alpha;
    let d = n_dot_h * n_dot_h * (a2 - 1.0) + 1.0;
    return a2 / (PI * d * d);
}

// Smith's height-correlated masking-shadowing, as the visibility V = G / (4 n.l n.v).
fn visibility_smith_ggx_correlated(n_dot_v: f32, n_dot_l: f32, alpha: f32) -> f32 {
    let a2 = alpha * alpha;
    let ggx_v = n_dot_l * sqrt(n_dot_v * n_dot_v * (1.0 - a2) + a2);
    let ggx_l = n_dot_v * sqrt(n_dot_l * n_dot_l * (1.0 - a2) + a2);
    return 0.5 / max(ggx_v + ggx_l, 1e-12);
}

// Schlick's Fresnel: f0 at normal incidence rising to 1 at grazing.
fn fresnel_schlick(f0: vec3<f32>, v_dot_h: f32) -> vec3<f32> {
    let m = clamp(1.0 - v_dot_h, 0.0, 1.0);
    let m2 = m * m;
    return f0 + (vec3<f32>(1.0) - f0) * (m2 * m2 * m);
}

// Specular reflectance at normal incidence: 0.04 for dielectrics, the base colour for metals.
fn specular_f0(base_colour: vec3<f32>, metallic: f32) -> vec3<f32> {
    return mix(vec3<f32>(DIELECTRIC_F0), base_colour, metallic);
}

// The BRDF times the cosine, f(v, l) * max(n.l, 0), for one punctual light: the reflected
// radiance per unit irradiance arriving perpendicular to the light. `n`, `v` (towards the
// eye) and `l` (towards the light) are unit vectors in one frame.
fn brdf_punctual(
    n: vec3<f32>,
    v: vec3<f32>,
    l: vec3<f32>,
    base_colour: vec3<f32>,
    metallic: f32,
    roughness: f32,
) -> vec3<f32> {
    let n_dot_l = dot(n, l);
    if (n_dot_l <= 0.0) {
        return vec3<f32>(0.0);
    }
    let n_dot_v = max(dot(n, v), MIN_N_DOT_V);
    let h = normalize(v + l);
    let n_dot_h = clamp(dot(n, h), 0.0, 1.0);
    let v_dot_h = clamp(dot(v, h), 0.0, 1.0);
    let r = clamp(roughness, MIN_ROUGHNESS, 1.0);
    let alpha = r * r;
    let f = fresnel_schlick(specular_f0(base_colour, metallic), v_dot_h);
    let specular = f * (distribution_ggx(n_dot_h, alpha)
        * visibility_smith_ggx_correlated(n_dot_v, n_dot_l, alpha));
    let diffuse = (vec3<f32>(1.0) - f) * (1.0 - metallic) * base_colour / PI;
    return (diffuse + specular) * n_dot_l;
}

// The split-sum scale and bias of the specular lobe's directional albedo: the hemisphere
// integral of F * D * V * n.l is f0 * x + y (Karis' analytic fit for mobile, "Physically
// Based Shading on Mobile", 2014).
fn specular_albedo_terms(n_dot_v: f32, roughness: f32) -> vec2<f32> {
    let c0 = vec4<f32>(-1.0, -0.0275, -0.572, 0.022);
    let c1 = vec4<f32>(1.0, 0.0425, 1.04, -0.04);
    let r = roughness * c0 + c1;
    let a004 = min(r.x * r.x, exp2(-9.28 * n_dot_v)) * r.x + r.y;
    return vec2<f32>(-1.04, 1.04) * a004 + r.zw;
}

// The reflectance under uniform light from every direction of the hemisphere (radiance 1):
// the diffuse lobe's share plus the specular lobe's directional albedo. Times a uniform
// ambient radiance this is the ambient term of the object pass.
fn brdf_uniform_ambient(
    n: vec3<f32>,
    v: vec3<f32>,
    base_colour: vec3<f32>,
    metallic: f32,
    roughness: f32,
) -> vec3<f32> {
    let n_dot_v = clamp(dot(n, v), MIN_N_DOT_V, 1.0);
    let terms = specular_albedo_terms(n_dot_v, clamp(roughness, MIN_ROUGHNESS, 1.0));
    let specular = specular_f0(base_colour, metallic) * terms.x + vec3<f32>(terms.y);
    let diffuse = (vec3<f32>(1.0) - specular) * (1.0 - metallic) * base_colour;
    return diffuse + specular;
}
