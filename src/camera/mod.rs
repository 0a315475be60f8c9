//! The camera: intrinsics, lens distortion, the object-to-camera pose, and projection.
//!
//! Conventions (docs/conventions.md, binding): OpenCV axes (x right, y down, z forward);
//! `X_cam = R * X_obj + t`; `u = f * x / z + cx`, `v = f * y / z + cy`; pixel (col i, row j)
//! covers `[i, i+1) x [j, j+1)` so its centre is `(i + 0.5, j + 0.5)`.
//!
//! Split by concept: `intrinsics.rs` is the ideal pinhole camera ([`Intrinsics`]: square
//! pixels, no skew, no distortion), whose arithmetic every existing output depends on;
//! `distortion.rs` is lens distortion in normalised coordinates ([`Distortion`], OpenCV's
//! standard and fisheye models, with their exact inverse and valid range); `model.rs` is the
//! full camera of an image ([`CameraModel`]: `fx`, `fy`, principal point, skew, distortion),
//! which falls back to the pinhole arithmetic when ideal.

mod distortion;
mod intrinsics;
mod model;

pub use distortion::{Distortion, MAX_SEARCHED_RADIUS, UNDISTORT_TOLERANCE, ValidRange};
pub use intrinsics::Intrinsics;
pub use model::{CameraModel, CameraParams, PRINCIPAL_POINT_MARGIN_FRACTION};

use nalgebra::{Point2, Rotation3, Vector3};

/// Width of the virtual sensor in millimetres that `f_mm` refers to (Pix3D's and Blender's).
pub const SENSOR_WIDTH_MM: f64 = 32.0;

/// `f_px = f_mm * W / 32`.
pub fn f_mm_to_px(f_mm: f64, width: u32) -> f64 {
    f_mm * f64::from(width) / SENSOR_WIDTH_MM
}

/// `f_mm = f_px * 32 / W`.
pub fn f_px_to_mm(f_px: f64, width: u32) -> f64 {
    f_px * SENSOR_WIDTH_MM / f64::from(width)
}

/// Why a camera is invalid or a pixel has no ray.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    /// The image has no pixels.
    #[error("image size {width} x {height}: must be at least 1 x 1")]
    EmptyImage {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// `fx` or `fy` is zero, negative or not finite.
    #[error("{axis} = {value} px: must be a positive finite number of pixels")]
    NonPositiveFocal {
        /// `fx` or `fy`.
        axis: &'static str,
        /// The value given.
        value: f64,
    },
    /// The principal point lies too far outside the image.
    #[error(
        "{axis} = {value} px is outside [{min}, {max}] (the image and 50% of its size beyond each border)"
    )]
    PrincipalPointOutOfRange {
        /// `cx` or `cy`.
        axis: &'static str,
        /// The value given.
        value: f64,
        /// The lowest valid value.
        min: f64,
        /// The highest valid value.
        max: f64,
    },
    /// A number is NaN or infinite.
    #[error("{name} {index} = {value}: must be finite")]
    NonFinite {
        /// What it is.
        name: &'static str,
        /// Its index (0 for a single number).
        index: usize,
        /// The value.
        value: f64,
    },
    /// A distortion model name synth does not know.
    #[error("unknown distortion model {model:?}: expected none, standard or fisheye")]
    UnknownModel {
        /// The name given.
        model: String,
    },
    /// The wrong number of coefficients for a model.
    #[error("distortion model {model} takes {expected} coefficients, {actual} given")]
    CoefficientCount {
        /// The model.
        model: String,
        /// What it takes.
        expected: &'static str,
        /// How many were given.
        actual: usize,
    },
    /// The distortion is not monotonic inside the image: it folds over (or, for a fisheye lens,
    /// its 90-degree field ends) before the pixel `(u, v)`.
    #[error(
        "the lens distortion folds over inside the image: it is monotonic up to distorted normalised radius {valid_radius:.6} ({valid_px:.1} px from the principal point; undistorted radius {undistorted_radius:.6}), but pixel ({u}, {v}) lies at radius {radius:.6}"
    )]
    FoldsOver {
        /// The pixel, x.
        u: f64,
        /// The pixel, y.
        v: f64,
        /// Its distorted normalised radius.
        radius: f64,
        /// The largest valid distorted normalised radius.
        valid_radius: f64,
        /// `valid_radius` in pixels along the shorter focal length.
        valid_px: f64,
        /// The undistorted normalised radius where the model folds.
        undistorted_radius: f64,
    },
    /// A distorted point beyond the valid radius has no ray.
    #[error("distorted normalised radius {radius:.6} is beyond the valid radius {valid_radius:.6}")]
    BeyondValidRange {
        /// Its distorted normalised radius.
        radius: f64,
        /// The largest valid one.
        valid_radius: f64,
    },
    /// Newton's method found no inverse (tangential terms fold the model over here).
    #[error("no undistorted point found for distorted point ({x}, {y}) (residual {residual:e})")]
    NotConverged {
        /// Distorted normalised x.
        x: f64,
        /// Distorted normalised y.
        y: f64,
        /// The residual reached.
        residual: f64,
    },
}

/// A rigid transform taking object coordinates to camera coordinates (`camera_from_object`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// `R`, object to camera.
    pub rotation: Rotation3<f64>,
    /// `t` in metres: the object origin in camera coordinates.
    pub translation: Vector3<f64>,
}

impl Pose {
    /// A pose from its rotation and translation.
    pub fn new(rotation: Rotation3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// `R * X + t`: a point in object coordinates expressed in camera coordinates.
    pub fn transform(&self, point_in_object: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * point_in_object + self.translation
    }

    /// `R` as three rows, the form annotations store.
    pub fn rotation_rows(&self) -> [[f64; 3]; 3] {
        let m = self.rotation.matrix();
        std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
    }
}

/// Projects an object point through a pose and intrinsics.
pub fn project_object_point(
    intrinsics: &Intrinsics,
    camera_from_object: &Pose,
    point_in_object: &Vector3<f64>,
) -> Option<Point2<f64>> {
    intrinsics.project(&camera_from_object.transform(point_in_object))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn focal_mm_round_trip() {
        let k = Intrinsics::from_f_mm(50.0, 640, 480);
        assert!((k.f_px - 1000.0).abs() < 1e-12);
        assert!((k.f_mm() - 50.0).abs() < 1e-12);
    }

    #[test]
    fn projection_of_the_optical_axis_is_the_principal_point() {
        let k = Intrinsics::centred(500.0, 640, 480);
        let p = k.project(&Vector3::new(0.0, 0.0, 3.0)).expect("in front");
        assert_eq!((p.x, p.y), (320.0, 240.0));
        assert!(k.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
        let r = k.ray(420.0, 240.0);
        let q = k.project(&(r * 7.0)).expect("in front");
        assert!((q.x - 420.0).abs() < 1e-9 && (q.y - 240.0).abs() < 1e-9);
    }
}
