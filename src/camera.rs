//! The pinhole camera: intrinsics, the object-to-camera pose, and projection.
//!
//! Conventions (docs/conventions.md, binding): OpenCV axes (x right, y down, z forward);
//! `X_cam = R * X_obj + t`; `u = f * x / z + cx`, `v = f * y / z + cy`; pixel (col i, row j)
//! covers `[i, i+1) x [j, j+1)` so its centre is `(i + 0.5, j + 0.5)`; square pixels, no skew.

use nalgebra::{Matrix3, Point2, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// Width of the virtual sensor in millimetres that `f_mm` refers to (Pix3D's and Blender's).
pub const SENSOR_WIDTH_MM: f64 = 32.0;

/// Pinhole intrinsics of an image: focal length and principal point in pixels, image size.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length in pixels (the same on both axes).
    pub f_px: f64,
    /// Principal point, x, in pixels.
    pub cx: f64,
    /// Principal point, y, in pixels.
    pub cy: f64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

impl Intrinsics {
    /// Intrinsics with the principal point at the image centre `(W/2, H/2)`.
    pub fn centred(f_px: f64, width: u32, height: u32) -> Self {
        Self {
            f_px,
            cx: f64::from(width) / 2.0,
            cy: f64::from(height) / 2.0,
            width,
            height,
        }
    }

    /// Centred intrinsics from a focal length in millimetres on the 32 mm sensor.
    pub fn from_f_mm(f_mm: f64, width: u32, height: u32) -> Self {
        Self::centred(f_mm_to_px(f_mm, width), width, height)
    }

    /// The focal length in millimetres on the 32 mm sensor: `f_px * 32 / W`.
    pub fn f_mm(&self) -> f64 {
        f_px_to_mm(self.f_px, self.width)
    }

    /// The calibration matrix `K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]`.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.f_px, 0.0, self.cx, //
            0.0, self.f_px, self.cy, //
            0.0, 0.0, 1.0,
        )
    }

    /// `K` as three rows, the form annotations store.
    pub fn k_rows(&self) -> [[f64; 3]; 3] {
        [
            [self.f_px, 0.0, self.cx],
            [0.0, self.f_px, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Projects a point given in camera coordinates; `None` when it is not in front of the camera.
    pub fn project(&self, point_in_camera: &Vector3<f64>) -> Option<Point2<f64>> {
        (point_in_camera.z > 0.0).then(|| {
            Point2::new(
                self.f_px * point_in_camera.x / point_in_camera.z + self.cx,
                self.f_px * point_in_camera.y / point_in_camera.z + self.cy,
            )
        })
    }

    /// The unit ray, in camera coordinates, through a pixel position `(u, v)`.
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.f_px, (v - self.cy) / self.f_px, 1.0).normalize()
    }

    /// The image diagonal in pixels.
    pub fn diagonal_px(&self) -> f64 {
        f64::from(self.width).hypot(f64::from(self.height))
    }
}

/// `f_px = f_mm * W / 32`.
pub fn f_mm_to_px(f_mm: f64, width: u32) -> f64 {
    f_mm * f64::from(width) / SENSOR_WIDTH_MM
}

/// `f_mm = f_px * 32 / W`.
pub fn f_px_to_mm(f_px: f64, width: u32) -> f64 {
    f_px * SENSOR_WIDTH_MM / f64::from(width)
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
