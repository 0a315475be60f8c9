//! The metallic-roughness BRDF of `shaders/brdf.wgsl`, on the CPU in f64: the reference that
//! tests hold rendered pixels to, and a statement of the model in Rust. Every function mirrors
//! the WGSL function of the same name; the constants are the shader's.

use nalgebra::Vector3;

/// Specular reflectance at normal incidence of a dielectric (index of refraction 1.5).
pub const DIELECTRIC_F0: f64 = 0.04;
/// The smallest perceptual roughness the shader uses.
pub const MIN_ROUGHNESS: f64 = 0.045;
/// The smallest n.v the visibility term sees.
pub const MIN_N_DOT_V: f64 = 1e-4;

/// GGX normal distribution for `alpha` = roughness².
pub fn distribution_ggx(n_dot_h: f64, alpha: f64) -> f64 {
    let a2 = alpha * alpha;
    let d = n_dot_h * n_dot_h * (a2 - 1.0) + 1.0;
    a2 / (std::f64::consts::PI * d * d)
}

/// Smith's height-correlated masking-shadowing as the visibility `G / (4 n.l n.v)`.
pub fn visibility_smith_ggx_correlated(n_dot_v: f64, n_dot_l: f64, alpha: f64) -> f64 {
    let a2 = alpha * alpha;
    let ggx_v = n_dot_l * (n_dot_v * n_dot_v * (1.0 - a2) + a2).sqrt();
    let ggx_l = n_dot_v * (n_dot_l * n_dot_l * (1.0 - a2) + a2).sqrt();
    0.5 / (ggx_v + ggx_l).max(1e-12)
}

/// Schlick's Fresnel: `f0` at normal incidence rising to 1 at grazing.
pub fn fresnel_schlick(f0: Vector3<f64>, v_dot_h: f64) -> Vector3<f64> {
    let m = (1.0 - v_dot_h).clamp(0.0, 1.0);
    f0 + (Vector3::repeat(1.0) - f0) * m.powi(5)
}

/// 0.04 for a dielectric, the base colour for a metal, mixed by `metallic`.
pub fn specular_f0(base_colour: Vector3<f64>, metallic: f64) -> Vector3<f64> {
    Vector3::repeat(DIELECTRIC_F0) * (1.0 - metallic) + base_colour * metallic
}

/// `f(v, l) * max(n.l, 0)` for unit `n`, `v` (towards the eye), `l` (towards the light): the
/// reflected radiance per unit irradiance perpendicular to the light.
pub fn brdf_punctual(
    n: Vector3<f64>,
    v: Vector3<f64>,
    l: Vector3<f64>,
    base_colour: Vector3<f64>,
    metallic: f64,
    roughness: f64,
) -> Vector3<f64> {
    let n_dot_l = n.dot(&l);
    if n_dot_l <= 0.0 {
        return Vector3::zeros();
    }
    let n_dot_v = n.dot(&v).max(MIN_N_DOT_V);
    let h = (v + l).normalize();
    let n_dot_h = n.dot(&h).clamp(0.0, 1.0);
    let v_dot_h = v.dot(&h).clamp(0.0, 1.0);
    let r = roughness.clamp(MIN_ROUGHNESS, 1.0);
    let alpha = r * r;
    let f = fresnel_schlick(specular_f0(base_colour, metallic), v_dot_h);
    let specular = f
        * (distribution_ggx(n_dot_h, alpha)
            * visibility_smith_ggx_correlated(n_dot_v, n_dot_l, alpha));
    let diffuse = (Vector3::repeat(1.0) - f).component_mul(&base_colour)
        * ((1.0 - metallic) / std::f64::consts::PI);
    (diffuse + specular) * n_dot_l
}

/// Karis' analytic fit of the specular lobe's directional albedo: `(scale, bias)` on f0.
pub fn specular_albedo_terms(n_dot_v: f64, roughness: f64) -> (f64, f64) {
    let c0 = [-1.0, -0.0275, -0.572, 0.022];
    let c1 = [1.0, 0.0425, 1.04, -0.04];
    let r: Vec<f64> = (0..4).map(|i| roughness * c0[i] + c1[i]).collect();
    let a004 = (r[0] * r[0]).min((-9.28 * n_dot_v).exp2()) * r[0] + r[1];
    (-1.04 * a004 + r[2], 1.04 * a004 + r[3])
}

/// The reflectance under uniform unit radiance from the whole hemisphere.
pub fn brdf_uniform_ambient(
    n: Vector3<f64>,
    v: Vector3<f64>,
    base_colour: Vector3<f64>,
    metallic: f64,
    roughness: f64,
) -> Vector3<f64> {
    let n_dot_v = n.dot(&v).clamp(MIN_N_DOT_V, 1.0);
    let (scale, bias) = specular_albedo_terms(n_dot_v, roughness.clamp(MIN_ROUGHNESS, 1.0));
    let specular = specular_f0(base_colour, metallic) * scale + Vector3::repeat(bias);
    let diffuse = (Vector3::repeat(1.0) - specular).component_mul(&base_colour) * (1.0 - metallic);
    diffuse + specular
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Directional albedo by numerical integration over the hemisphere (midpoint rule in
    /// cos theta and phi), for the energy checks.
    fn albedo(v: Vector3<f64>, base: Vector3<f64>, metallic: f64, roughness: f64) -> Vector3<f64> {
        let n = Vector3::z();
        let (rings, segments) = (400, 200);
        let mut sum = Vector3::zeros();
        for i in 0..rings {
            let cos_t = (i as f64 + 0.5) / rings as f64;
            let sin_t = (1.0 - cos_t * cos_t).sqrt();
            for j in 0..segments {
                let phi = 2.0 * std::f64::consts::PI * (j as f64 + 0.5) / segments as f64;
                let l = Vector3::new(sin_t * phi.cos(), sin_t * phi.sin(), cos_t);
                // d omega = d(cos theta) d phi; brdf_punctual already carries n.l.
                sum += brdf_punctual(n, v, l, base, metallic, roughness);
            }
        }
        sum * (2.0 * std::f64::consts::PI / (rings * segments) as f64)
    }

    #[test]
    fn a_white_surface_never_reflects_more_than_it_receives() {
        // Energy conservation, at normal and oblique view, rough and smooth, dielectric and
        // metal: within 3 %, since the diffuse lobe's (1 - F) is taken per half-vector, not
        // as the specular lobe's exact complement (measured up to 2.5 % over at 60° and
        // roughness 0.3, on a dielectric), plus the integration's own error.
        for view_deg in [0.0f64, 60.0] {
            let t = view_deg.to_radians();
            let v = Vector3::new(t.sin(), 0.0, t.cos());
            for roughness in [0.3, 0.7, 1.0] {
                for metallic in [0.0, 1.0] {
                    let a = albedo(v, Vector3::repeat(1.0), metallic, roughness);
                    assert!(
                        a.x <= 1.03,
                        "view {view_deg} r {roughness} m {metallic}: {a}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_ambient_fit_follows_the_integrated_albedo() {
        // The uniform ambient term against the integral of the punctual BRDF: within 0.15.
        // Karis' mobile fit is coarse: it gives smooth metals too little (measured 0.12 under
        // the integral at roughness 0.3, base 0.8); environment lighting replaces it.
        for roughness in [0.3, 0.6, 1.0] {
            for metallic in [0.0, 1.0] {
                let base = Vector3::new(0.8, 0.5, 0.2);
                let v = Vector3::new(0.5f64.sqrt(), 0.0, 0.5f64.sqrt());
                let integrated = albedo(v, base, metallic, roughness);
                let fitted = brdf_uniform_ambient(Vector3::z(), v, base, metallic, roughness);
                let error = (integrated - fitted).abs().max();
                assert!(
                    error < 0.15,
                    "r {roughness} m {metallic}: {integrated} vs {fitted}"
                );
            }
        }
    }

    #[test]
    fn fresnel_at_grazing_goes_to_one_for_dielectrics_and_metals() {
        let dielectric = specular_f0(Vector3::repeat(0.5), 0.0);
        let metal = specular_f0(Vector3::new(0.9, 0.6, 0.2), 1.0);
        assert!((fresnel_schlick(dielectric, 1.0) - dielectric).norm() < 1e-12);
        assert!((fresnel_schlick(dielectric, 0.0) - Vector3::repeat(1.0)).norm() < 1e-12);
        assert!((fresnel_schlick(metal, 0.0) - Vector3::repeat(1.0)).norm() < 1e-12);
        assert!((dielectric - Vector3::repeat(0.04)).norm() < 1e-12);
    }
}
