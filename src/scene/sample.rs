//! Per-sample draws from a scene: focal length, viewpoint, object size and placement, light
//! and background, and the pose construction that turns them into `camera_from_object`.
//!
//! # Draw order
//!
//! [`SceneSpec::sample_view`] draws, in this order and always the same number of values
//! ([`DRAWS_PER_VIEW`] `next_u64` calls) whatever the branch taken, so that changing one key
//! never shifts the draws of another: focal length (1); azimuth (1); elevation (1); in-plane
//! rotation (1); apparent size (1); placement x, y (2); truncation decision, direction,
//! radius (3); ambient, intensity, light azimuth, light elevation, colour r, g, b (7);
//! background kind, two colours, angle, cell size, octaves, seed (11).
//!
//! # Pose construction
//!
//! The camera looks at the object from `d = (sin az cos el, sin el, cos az cos el)` (object
//! frame). `R0` has rows `x_cam, y_cam, z_cam` in object coordinates: `z_cam = -d`,
//! `y_cam` = the component of `-y_obj` orthogonal to `z_cam`, normalised, which is
//! `(sin el sin az, -cos el, sin el cos az)`, and `x_cam = y_cam x z_cam`; then the roll
//! `Rz(inplane) * R0` about the optical axis. The distance along the ray is
//! `D = f_px * |dims| / (apparent_size * image_diagonal_px)`, so focal length and distance vary
//! together (the focal ambiguity). With `Q` the minimal rotation taking `(0, 0, 1)` to the
//! unit ray through the placement pixel `(u, v)`, `R = Q * Rz * R0` and `t = Q * (0, 0, D)`:
//! the box centre projects exactly onto `(u, v)` and the camera centre is `D * d` in object
//! coordinates.

use std::f64::consts::TAU;

use nalgebra::{Matrix3, Point2, Rotation3, Vector3};
use rand::Rng;

use crate::camera::{Intrinsics, Pose};
use crate::scene::background::Background;
use crate::scene::distribution::unit;
use crate::scene::spec::{LightingSpec, SceneSpec};

/// How many `next_u64` draws one [`SceneSpec::sample_view`] consumes, whatever the scene.
pub const DRAWS_PER_VIEW: usize = 28;

/// The bounding sphere of the box has radius `|dims| / 2`: half the diagonal.
const BOUNDING_SPHERE_RADIUS_IN_DIAGONALS: f64 = 0.5;

/// The light of one sample: an ambient term and one directional light.
///
/// Suggested shading (linear): `albedo * (ambient + intensity * color * max(0, n . l))` with
/// `l = direction_in_camera` and `n` the camera-space normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// Unit vector in camera coordinates pointing from the surface towards the light.
    pub direction_in_camera: Vector3<f64>,
    /// Linear RGB colour of the directional light, channel mean 1.
    pub color: [f32; 3],
    /// Intensity of the directional light (linear).
    pub intensity: f32,
    /// Ambient intensity (linear, white).
    pub ambient: f32,
}

/// Everything one sample draws from the scene, given the model's box dimensions.
#[derive(Clone, Debug, PartialEq)]
pub struct SampledView {
    /// The camera: focal length drawn from `camera.focal_mm`, principal point at the centre.
    pub intrinsics: Intrinsics,
    /// `camera_from_object`.
    pub pose: Pose,
    /// Azimuth of the view, radians.
    pub azimuth_rad: f64,
    /// Elevation of the view, radians.
    pub elevation_rad: f64,
    /// Roll about the optical axis, radians.
    pub inplane_rad: f64,
    /// The realised apparent size: `f_px * |dims| / (distance_m * image_diagonal_px)`. Equal to
    /// the drawn value unless `pose.near_clearance` moved the camera back.
    pub apparent_size: f64,
    /// Distance from the camera centre to the box centre along the ray, metres (`|t|`).
    pub distance_m: f64,
    /// The pixel position the box centre projects to.
    pub centre_px: Point2<f64>,
    /// Whether the centre was placed by `pose.truncation_placement` rather than `pose.placement`.
    pub truncation_placed: bool,
    /// The light.
    pub light: Light,
    /// The background.
    pub background: Background,
}

impl SceneSpec {
    /// Draws one view for a model whose 3D box has dimensions `box_dims` (metres, positive).
    /// The draws follow a fixed order and always consume [`DRAWS_PER_VIEW`] values; the draw
    /// order and the pose construction ([`centred_rotation`], [`pose_through_pixel`]) are
    /// documented in `docs/scene.md`.
    pub fn sample_view(&self, rng: &mut impl Rng, box_dims: Vector3<f64>) -> SampledView {
        let image = *self.image();
        self.sample_view_in(rng, box_dims, image.width, image.height)
    }

    /// [`SceneSpec::sample_view`] in a frame of `width` x `height` pixels instead of the
    /// scene's image size: the virtual frame of `[camera.crop]` (the same draws).
    pub fn sample_view_in(
        &self,
        rng: &mut impl Rng,
        box_dims: Vector3<f64>,
        width: u32,
        height: u32,
    ) -> SampledView {
        let image = crate::scene::spec::ImageSpec { width, height };
        let pose_spec = self.pose();

        let f_mm = self.camera().focal_mm.sample_mm(rng);
        let intrinsics = Intrinsics::from_f_mm(f_mm, image.width, image.height);

        let azimuth_rad = pose_spec.azimuth_deg.sample(rng).to_radians();
        let elevation_rad = pose_spec.elevation_deg.sample(rng).to_radians();
        let inplane_rad = pose_spec.inplane_deg.sample(rng).to_radians();
        let drawn_size = pose_spec.apparent_size.sample(rng);

        let offset_x = pose_spec.placement.sample(rng);
        let offset_y = pose_spec.placement.sample(rng);
        let truncation_placed = unit(rng) < pose_spec.truncation_probability;
        let truncation_direction_rad = TAU * unit(rng);
        let truncation_radius = pose_spec.truncation_placement.sample(rng);
        let (half_width, half_height) =
            (f64::from(image.width) / 2.0, f64::from(image.height) / 2.0);
        let centre_px = if truncation_placed {
            Point2::new(
                intrinsics.cx + truncation_radius * half_width * truncation_direction_rad.cos(),
                intrinsics.cy + truncation_radius * half_height * truncation_direction_rad.sin(),
            )
        } else {
            Point2::new(
                intrinsics.cx + offset_x * f64::from(image.width),
                intrinsics.cy + offset_y * f64::from(image.height),
            )
        };

        let ray = intrinsics.ray(centre_px.x, centre_px.y);
        let diagonal_m = box_dims.norm();
        let drawn_distance_m =
            intrinsics.f_px * diagonal_m / (drawn_size * intrinsics.diagonal_px());
        let min_distance_m =
            diagonal_m * (BOUNDING_SPHERE_RADIUS_IN_DIAGONALS + pose_spec.near_clearance) / ray.z;
        let (distance_m, apparent_size) = if min_distance_m > drawn_distance_m {
            (
                min_distance_m,
                drawn_size * drawn_distance_m / min_distance_m,
            )
        } else {
            (drawn_distance_m, drawn_size)
        };

        let centred = centred_rotation(azimuth_rad, elevation_rad, inplane_rad);
        let pose = pose_through_pixel(&intrinsics, &centred, distance_m, centre_px);
        let light = sample_light(self.lighting(), rng, azimuth_rad, &pose.rotation);
        let background = Background::sample(self.background(), rng, image.width, image.height);

        SampledView {
            intrinsics,
            pose,
            azimuth_rad,
            elevation_rad,
            inplane_rad,
            apparent_size,
            distance_m,
            centre_px,
            truncation_placed,
            light,
            background,
        }
    }
}

/// The unit direction, in object coordinates, from the object towards the camera:
/// `(sin az cos el, sin el, cos az cos el)`.
pub fn view_direction(azimuth_rad: f64, elevation_rad: f64) -> Vector3<f64> {
    let (sin_az, cos_az) = azimuth_rad.sin_cos();
    let (sin_el, cos_el) = elevation_rad.sin_cos();
    Vector3::new(sin_az * cos_el, sin_el, cos_az * cos_el)
}

/// `Rz(inplane) * R0`: the rotation of a camera that looks at the object's origin from
/// `view_direction(az, el)` with the object's up pointing up in the image, rolled about the
/// optical axis. Positive `inplane_rad` turns the image content clockwise as displayed.
pub fn centred_rotation(azimuth_rad: f64, elevation_rad: f64, inplane_rad: f64) -> Rotation3<f64> {
    let (sin_az, cos_az) = azimuth_rad.sin_cos();
    let (sin_el, cos_el) = elevation_rad.sin_cos();
    let z_cam = -view_direction(azimuth_rad, elevation_rad);
    // The normalised component of -y_obj orthogonal to z_cam, in closed form (defined at the
    // poles too, where it follows the azimuth).
    let y_cam = Vector3::new(sin_el * sin_az, -cos_el, sin_el * cos_az);
    let x_cam = y_cam.cross(&z_cam);
    let r0 = Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[
        x_cam.transpose(),
        y_cam.transpose(),
        z_cam.transpose(),
    ]));
    Rotation3::from_axis_angle(&Vector3::z_axis(), inplane_rad) * r0
}

/// `R = Q * centred`, `t = Q * (0, 0, distance_m)` with `Q` the minimal rotation taking the
/// optical axis to the unit ray through `centre_px`: the object origin then projects exactly
/// onto `centre_px`, `distance_m` away from the camera centre.
pub fn pose_through_pixel(
    intrinsics: &Intrinsics,
    centred: &Rotation3<f64>,
    distance_m: f64,
    centre_px: Point2<f64>,
) -> Pose {
    let ray = intrinsics.ray(centre_px.x, centre_px.y);
    // The ray has z > 0, so it is never opposite the optical axis and the rotation exists.
    let q = Rotation3::rotation_between(&Vector3::z(), &ray).unwrap_or_else(Rotation3::identity);
    Pose::new(q * centred, ray * distance_m)
}

/// Draws the light (7 draws): ambient, intensity, azimuth relative to the view's azimuth,
/// elevation above the object's ground plane, colour jitter per channel.
fn sample_light(
    spec: &LightingSpec,
    rng: &mut (impl Rng + ?Sized),
    view_azimuth_rad: f64,
    camera_from_object: &Rotation3<f64>,
) -> Light {
    let ambient = spec.ambient.sample(rng);
    let intensity = spec.intensity.sample(rng);
    let azimuth_rad = view_azimuth_rad + spec.azimuth_deg.sample(rng).to_radians();
    let elevation_rad = spec.elevation_deg.sample(rng).to_radians();
    let towards_light_in_object = view_direction(azimuth_rad, elevation_rad);
    let jittered: [f64; 3] =
        std::array::from_fn(|_| 1.0 + spec.color_jitter * (2.0 * unit(rng) - 1.0));
    let mean = jittered.iter().sum::<f64>() / 3.0;
    Light {
        direction_in_camera: camera_from_object * towards_light_in_object,
        color: jittered.map(|c| (c / mean) as f32),
        intensity: intensity as f32,
        ambient: ambient as f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ANGLE_TOLERANCE: f64 = 1e-12;

    #[test]
    fn front_view_is_the_documented_rotation() {
        // From +z, object up is image up: camera x = object x, camera y = -object y.
        let r = centred_rotation(0.0, 0.0, 0.0);
        let expected = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        assert!((r.matrix() - expected).norm() < ANGLE_TOLERANCE, "{r}");
    }

    #[test]
    fn closed_form_up_matches_the_projection_of_minus_y() {
        for az_deg in [-170.0_f64, -30.0, 0.0, 45.0, 200.0] {
            for el_deg in [-60.0_f64, -5.0, 0.0, 30.0, 85.0] {
                let (az, el) = (az_deg.to_radians(), el_deg.to_radians());
                let z_cam = -view_direction(az, el);
                let minus_y = -Vector3::y();
                let projected = (minus_y - z_cam * minus_y.dot(&z_cam)).normalize();
                let r = centred_rotation(az, el, 0.0);
                let y_row = r.matrix().row(1).transpose();
                assert!(
                    (y_row - projected).norm() < 1e-12,
                    "az {az_deg} el {el_deg}"
                );
                assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
                assert!((r.matrix() * r.matrix().transpose() - Matrix3::identity()).norm() < 1e-12);
            }
        }
    }

    #[test]
    fn positive_elevation_looks_down_on_the_top() {
        // From above, the top of the object (+y) is nearer the camera than its bottom.
        let r = centred_rotation(0.3, 40_f64.to_radians(), 0.0);
        let top_z = (r * Vector3::y()).z;
        assert!(top_z < 0.0, "top at camera z {top_z}");
    }

    #[test]
    fn positive_inplane_turns_content_clockwise() {
        // The object's +x axis, pointing right in the front view, turns towards +v (down).
        let r = centred_rotation(0.0, 0.0, 10_f64.to_radians());
        let x_in_camera = r * Vector3::x();
        assert!(x_in_camera.y > 0.0 && x_in_camera.x > 0.0);
    }

    #[test]
    fn pose_through_pixel_projects_the_centre() {
        let k = Intrinsics::centred(600.0, 640, 480);
        let r = centred_rotation(1.0, 0.2, -0.1);
        let target = Point2::new(500.25, 60.75);
        let pose = pose_through_pixel(&k, &r, 3.5, target);
        let p = k.project(&pose.translation).expect("in front");
        assert!((p - target).norm() < 1e-9);
        assert!((pose.translation.norm() - 3.5).abs() < 1e-12);
    }
}
