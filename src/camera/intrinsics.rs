//! The ideal pinhole camera: one focal length, a principal point, no skew, no distortion.
//!
//! Every preset renders through it and its arithmetic (`f * x / z + cx`) fixes the bytes of every
//! existing output; [`super::CameraModel`] is the full model and falls back to it when ideal.

use nalgebra::{Matrix3, Point2, Vector3};
use serde::{Deserialize, Serialize};

use super::{f_mm_to_px, f_px_to_mm};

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
