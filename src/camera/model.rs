//! The full camera of an image: `fx`, `fy`, principal point, skew and lens distortion.
//!
//! A camera point `X` maps to the pixel `(u, v)` by
//! `x = X/Z, y = Y/Z` (normalised), `(x_d, y_d) = distort(x, y)`,
//! `u = fx * x_d + skew * y_d + cx`, `v = fy * y_d + cy`, i.e. `(u, v, 1) = K (x_d, y_d, 1)` with
//! `K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]` (OpenCV's `K`; `cv2.fisheye`'s `alpha` is
//! `skew / fx`). The focal length of an image with `fx != fy` is `f_px = fx` and its aspect
//! ratio `fy / fx` (docs/conventions.md). A camera is built by [`CameraModel::new`], which
//! refuses what has no inverse over the image; the ideal camera (square pixels, no skew, no
//! distortion) keeps [`Intrinsics`]'s arithmetic exactly.

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Point2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::{CameraError, Distortion, Intrinsics, ValidRange, f_px_to_mm};

/// How far beyond the image border the principal point may lie, as a fraction of the image
/// size on that axis: `cx` in `[-0.5 W, 1.5 W]`, `cy` in `[-0.5 H, 1.5 H]` (crops of a larger
/// frame move it out of the image, but not arbitrarily far).
pub const PRINCIPAL_POINT_MARGIN_FRACTION: f64 = 0.5;

/// Points sampled along each image edge when the inverse is checked over the image border.
const BORDER_SAMPLES_PER_EDGE: usize = 64;

/// The numbers that define a camera, as files store them; [`CameraModel::new`] validates them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraParams {
    /// Focal length along x, pixels (`f_px`).
    pub fx: f64,
    /// Focal length along y, pixels (`fx * aspect`).
    pub fy: f64,
    /// Principal point, x, pixels.
    pub cx: f64,
    /// Principal point, y, pixels.
    pub cy: f64,
    /// `K[0][1]`, pixels: the x shift per unit of distorted normalised y.
    #[serde(default)]
    pub skew: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// The lens distortion.
    #[serde(default)]
    pub distortion: Distortion,
}

impl CameraParams {
    /// The parameters of an ideal camera with these intrinsics.
    pub fn from_intrinsics(intrinsics: &Intrinsics) -> Self {
        Self {
            fx: intrinsics.f_px,
            fy: intrinsics.f_px,
            cx: intrinsics.cx,
            cy: intrinsics.cy,
            skew: 0.0,
            width: intrinsics.width,
            height: intrinsics.height,
            distortion: Distortion::None,
        }
    }
}

/// A validated camera: [`CameraParams`] with its distortion's valid range.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "CameraParams", into = "CameraParams")]
pub struct CameraModel {
    params: CameraParams,
    range: ValidRange,
}

impl TryFrom<CameraParams> for CameraModel {
    type Error = CameraError;
    fn try_from(params: CameraParams) -> Result<Self, CameraError> {
        Self::new(params)
    }
}

impl From<CameraModel> for CameraParams {
    fn from(camera: CameraModel) -> Self {
        camera.params
    }
}

impl From<&Intrinsics> for CameraModel {
    fn from(intrinsics: &Intrinsics) -> Self {
        Self::ideal(intrinsics)
    }
}

impl CameraModel {
    /// A camera from its parameters. Errors: a focal length that is not a positive finite
    /// number; a principal point beyond [`PRINCIPAL_POINT_MARGIN_FRACTION`] of the image size
    /// outside the border; a non-finite skew or coefficient; a distortion that folds over (is
    /// not monotonic) inside the image, or leaves part of it without a ray.
    pub fn new(params: CameraParams) -> Result<Self, CameraError> {
        let CameraParams {
            fx,
            fy,
            cx,
            cy,
            skew,
            width,
            height,
            distortion,
        } = params;
        if width == 0 || height == 0 {
            return Err(CameraError::EmptyImage { width, height });
        }
        for (axis, value) in [("fx", fx), ("fy", fy)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(CameraError::NonPositiveFocal { axis, value });
            }
        }
        for (axis, value, size) in [("cx", cx, width), ("cy", cy, height)] {
            let size = f64::from(size);
            let (min, max) = (
                -PRINCIPAL_POINT_MARGIN_FRACTION * size,
                (1.0 + PRINCIPAL_POINT_MARGIN_FRACTION) * size,
            );
            if !(value >= min && value <= max) {
                return Err(CameraError::PrincipalPointOutOfRange {
                    axis,
                    value,
                    min,
                    max,
                });
            }
        }
        if !skew.is_finite() {
            return Err(CameraError::NonFinite {
                name: "skew",
                index: 0,
                value: skew,
            });
        }
        let coefficients = distortion.coefficients();
        if let Some(index) = coefficients.iter().position(|c| !c.is_finite()) {
            return Err(CameraError::NonFinite {
                name: "distortion coefficient",
                index,
                value: coefficients[index],
            });
        }
        let camera = Self {
            params,
            range: distortion.monotonic_radius(),
        };
        camera.check_inverse_over_the_image()?;
        Ok(camera)
    }

    /// The ideal camera of these intrinsics (never fails: no distortion to fold).
    pub fn ideal(intrinsics: &Intrinsics) -> Self {
        Self {
            params: CameraParams::from_intrinsics(intrinsics),
            range: Distortion::None.monotonic_radius(),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &CameraParams {
        &self.params
    }

    /// Focal length along x, pixels.
    pub fn fx(&self) -> f64 {
        self.params.fx
    }

    /// Focal length along y, pixels.
    pub fn fy(&self) -> f64 {
        self.params.fy
    }

    /// Principal point, x, pixels.
    pub fn cx(&self) -> f64 {
        self.params.cx
    }

    /// Principal point, y, pixels.
    pub fn cy(&self) -> f64 {
        self.params.cy
    }

    /// `K[0][1]`, pixels.
    pub fn skew(&self) -> f64 {
        self.params.skew
    }

    /// Image width, pixels.
    pub fn width(&self) -> u32 {
        self.params.width
    }

    /// Image height, pixels.
    pub fn height(&self) -> u32 {
        self.params.height
    }

    /// The lens distortion.
    pub fn distortion(&self) -> &Distortion {
        &self.params.distortion
    }

    /// The radius range in which the distortion has an inverse (normalised coordinates).
    pub fn valid_range(&self) -> &ValidRange {
        &self.range
    }

    /// The focal length in pixels: `fx` (the convention for `fx != fy`).
    pub fn f_px(&self) -> f64 {
        self.params.fx
    }

    /// The aspect ratio `fy / fx` (1 for square pixels).
    pub fn aspect(&self) -> f64 {
        self.params.fy / self.params.fx
    }

    /// The focal length in millimetres on the 32 mm sensor: `fx * 32 / W`.
    pub fn f_mm(&self) -> f64 {
        f_px_to_mm(self.params.fx, self.params.width)
    }

    /// Whether this is the ideal camera: `fx == fy`, no skew, no distortion.
    pub fn is_ideal(&self) -> bool {
        self.params.fx == self.params.fy
            && self.params.skew == 0.0
            && self.params.distortion.is_none()
    }

    /// The camera as [`Intrinsics`] when it is ideal.
    pub fn pinhole(&self) -> Option<Intrinsics> {
        self.is_ideal().then(|| self.undistorted_intrinsics())
    }

    /// The square-pixel pinhole camera with focal length `fx` and this principal point: the
    /// camera [`Self::to_square_undistorted`] maps pixels into.
    pub fn undistorted_intrinsics(&self) -> Intrinsics {
        Intrinsics {
            f_px: self.params.fx,
            cx: self.params.cx,
            cy: self.params.cy,
            width: self.params.width,
            height: self.params.height,
        }
    }

    /// The same camera with another focal length: `fx = f_px`, `fy` and `skew` scaled with it
    /// (aspect ratio and skew angle kept).
    pub fn with_f_px(&self, f_px: f64) -> Self {
        let scale = f_px / self.params.fx;
        Self {
            params: CameraParams {
                fx: f_px,
                fy: if self.params.fy == self.params.fx {
                    f_px
                } else {
                    self.params.fy * scale
                },
                skew: self.params.skew * scale,
                ..self.params
            },
            range: self.range,
        }
    }

    /// This camera with other parameters, not validated: the valid range stays this camera's.
    /// For the intermediate states of a refinement, whose end [`Self::new`] validates.
    pub(crate) fn with_params_unvalidated(&self, params: CameraParams) -> Self {
        Self {
            params,
            range: self.range,
        }
    }

    /// `K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`.
    pub fn k(&self) -> Matrix3<f64> {
        let CameraParams {
            fx,
            fy,
            cx,
            cy,
            skew,
            ..
        } = self.params;
        Matrix3::new(fx, skew, cx, 0.0, fy, cy, 0.0, 0.0, 1.0)
    }

    /// `K` as three rows, the form annotations store.
    pub fn k_rows(&self) -> [[f64; 3]; 3] {
        let CameraParams {
            fx,
            fy,
            cx,
            cy,
            skew,
            ..
        } = self.params;
        [[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    }

    /// Projects a point in camera coordinates to its pixel; `None` when it is not in front of
    /// the camera or lies beyond the distortion's valid radius (where the model has folded
    /// over). The ideal camera computes `f * x / z + cx` as [`Intrinsics::project`] does.
    pub fn project(&self, point_in_camera: &Vector3<f64>) -> Option<Point2<f64>> {
        let p = point_in_camera;
        if p.z.is_nan() || p.z <= 0.0 {
            return None;
        }
        let CameraParams {
            fx,
            fy,
            cx,
            cy,
            skew,
            ..
        } = self.params;
        if self.params.distortion.is_none() {
            let u = if skew == 0.0 {
                fx * p.x / p.z + cx
            } else {
                fx * p.x / p.z + skew * p.y / p.z + cx
            };
            return Some(Point2::new(u, fy * p.y / p.z + cy));
        }
        let normalised = Vector2::new(p.x / p.z, p.y / p.z);
        if normalised.norm().is_nan() || normalised.norm() >= self.range.undistorted_radius {
            return None;
        }
        Some(self.distorted_to_pixel(self.params.distortion.distort(normalised)))
    }

    /// The pixel of a distorted normalised point: `K (x_d, y_d, 1)`.
    pub fn distorted_to_pixel(&self, distorted: Vector2<f64>) -> Point2<f64> {
        let CameraParams {
            fx,
            fy,
            cx,
            cy,
            skew,
            ..
        } = self.params;
        Point2::new(
            fx * distorted.x + skew * distorted.y + cx,
            fy * distorted.y + cy,
        )
    }

    /// The distorted normalised point of a pixel: `K^-1 (u, v, 1)`.
    pub fn pixel_to_distorted(&self, u: f64, v: f64) -> Vector2<f64> {
        let CameraParams {
            fx,
            fy,
            cx,
            cy,
            skew,
            ..
        } = self.params;
        let y = (v - cy) / fy;
        Vector2::new((u - cx - skew * y) / fx, y)
    }

    /// The undistorted normalised point `(X/Z, Y/Z)` seen at pixel `(u, v)`: the exact inverse
    /// of [`Self::project`] (to `1e-12` in normalised coordinates). Errors beyond the valid
    /// range.
    pub fn undistort(&self, u: f64, v: f64) -> Result<Vector2<f64>, CameraError> {
        if self.is_ideal() {
            let f = self.params.fx;
            return Ok(Vector2::new(
                (u - self.params.cx) / f,
                (v - self.params.cy) / f,
            ));
        }
        self.params
            .distortion
            .undistort(self.pixel_to_distorted(u, v), &self.range)
    }

    /// [`Self::undistort`] started from `guess`, the undistorted point of a nearby pixel
    /// ([`Distortion::undistort_near`]): the same answer to `1e-12`, in a few Newton steps.
    pub fn undistort_near(
        &self,
        u: f64,
        v: f64,
        guess: Vector2<f64>,
    ) -> Result<Vector2<f64>, CameraError> {
        self.undistort_near_accepting(u, v, guess, super::distortion::NEAR_TOLERANCE)
    }

    /// [`Self::undistort_near`] stopping at the first Newton step within the tolerance itself
    /// (`1e-12`, [`crate::camera::UNDISTORT_TOLERANCE`]) rather than a hundredth of it: from a
    /// close start (the renderer's approximate rays) one step fewer, for an answer that meets
    /// the same tolerance.
    pub fn undistort_near_to_tolerance(
        &self,
        u: f64,
        v: f64,
        guess: Vector2<f64>,
    ) -> Result<Vector2<f64>, CameraError> {
        self.undistort_near_accepting(u, v, guess, super::UNDISTORT_TOLERANCE)
    }

    /// [`Self::undistort`] by Newton steps from `guess` that stop at a residual within `accept`
    /// ([`Distortion::undistort_near_accepting`]).
    fn undistort_near_accepting(
        &self,
        u: f64,
        v: f64,
        guess: Vector2<f64>,
        accept: f64,
    ) -> Result<Vector2<f64>, CameraError> {
        if self.is_ideal() {
            return self.undistort(u, v);
        }
        self.params
            .distortion
            .undistort_near_accepting(self.pixel_to_distorted(u, v), guess, &self.range, accept)
            .map(|(point, _)| point)
    }

    /// One Newton step from `guess` towards the undistorted normalised point seen at pixel
    /// `(u, v)` ([`Distortion::newton_step`]): the stepped point and the square of how far, in
    /// pixels, `guess` projects from `(u, v)` (its distorted residual through `K`). The ideal
    /// camera returns [`Self::undistort`]'s answer and 0. `None` where the step is undefined.
    pub fn undistort_step(
        &self,
        u: f64,
        v: f64,
        guess: Vector2<f64>,
    ) -> Option<(Vector2<f64>, f64)> {
        if self.is_ideal() {
            return self.undistort(u, v).ok().map(|p| (p, 0.0));
        }
        let (point, residual) = self
            .params
            .distortion
            .newton_step(self.pixel_to_distorted(u, v), guess)?;
        let CameraParams { fx, fy, skew, .. } = self.params;
        let residual_px2 =
            (fx * residual.x + skew * residual.y).powi(2) + (fy * residual.y).powi(2);
        Some((point, residual_px2))
    }

    /// The unit ray, in camera coordinates, through pixel position `(u, v)`. The ideal camera
    /// computes it as [`Intrinsics::ray`] does.
    pub fn ray(&self, u: f64, v: f64) -> Result<Vector3<f64>, CameraError> {
        let n = self.undistort(u, v)?;
        Ok(Vector3::new(n.x, n.y, 1.0).normalize())
    }

    /// The pixel `(u, v)` moved to the square-pixel undistorted camera
    /// [`Self::undistorted_intrinsics`]: `(fx x + cx, fx y + cy)` with `(x, y)` the undistorted
    /// normalised point. The ideal camera returns the pixel unchanged.
    pub fn to_square_undistorted(&self, pixel: &Point2<f64>) -> Result<Point2<f64>, CameraError> {
        if self.is_ideal() {
            return Ok(*pixel);
        }
        let n = self.undistort(pixel.x, pixel.y)?;
        let f = self.params.fx;
        Ok(Point2::new(
            f * n.x + self.params.cx,
            f * n.y + self.params.cy,
        ))
    }

    /// The pixel of a camera point and its Jacobian with respect to the camera point (2 x 3);
    /// `None` where [`Self::project`] is.
    pub fn project_with_jacobian(
        &self,
        point_in_camera: &Vector3<f64>,
    ) -> Option<(Point2<f64>, Matrix2x3<f64>)> {
        let p = point_in_camera;
        if p.z.is_nan() || p.z <= 0.0 {
            return None;
        }
        let normalised = Vector2::new(p.x / p.z, p.y / p.z);
        if normalised.norm().is_nan() || normalised.norm() >= self.range.undistorted_radius {
            return None;
        }
        let (distorted, d_distorted) = self.params.distortion.distort_with_jacobian(normalised);
        let inv_z = 1.0 / p.z;
        let d_normalised = Matrix2x3::new(
            inv_z,
            0.0,
            -normalised.x * inv_z,
            0.0,
            inv_z,
            -normalised.y * inv_z,
        );
        Some((
            self.distorted_to_pixel(distorted),
            self.pixel_matrix() * d_distorted * d_normalised,
        ))
    }

    /// `d pixel / d distorted`: the upper-left 2 x 2 of `K`.
    pub fn pixel_matrix(&self) -> Matrix2<f64> {
        Matrix2::new(self.params.fx, self.params.skew, 0.0, self.params.fy)
    }

    /// Checks that the distortion has an inverse over the whole image: the corners (where the
    /// distorted radius is largest, the image being a parallelogram in normalised coordinates)
    /// lie inside the valid radius, and, for a lens with tangential terms (which can fold a
    /// radially valid point over), every border sample undistorts with a Jacobian of positive
    /// determinant.
    fn check_inverse_over_the_image(&self) -> Result<(), CameraError> {
        if self.params.distortion.is_none() {
            return Ok(());
        }
        let (w, h) = (f64::from(self.params.width), f64::from(self.params.height));
        let corners = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)];
        let fold = |u: f64, v: f64, radius: f64| CameraError::FoldsOver {
            u,
            v,
            radius,
            valid_radius: self.range.distorted_radius,
            valid_px: self.range.distorted_radius * self.params.fx.min(self.params.fy),
            undistorted_radius: self.range.undistorted_radius,
        };
        for (u, v) in corners {
            let radius = self.pixel_to_distorted(u, v).norm();
            if radius.is_nan() || radius >= self.range.distorted_radius {
                return Err(fold(u, v, radius));
            }
        }
        let distortion = &self.params.distortion;
        // A radial lens moves each point along its radius by the increasing map of the valid
        // range: its Jacobian's determinant is `(rho / r) * d rho / d r > 0` at every radius
        // inside it, where the corners put the whole image. Only tangential terms can fold a
        // point over inside the radius.
        if distortion.is_radial() {
            return Ok(());
        }
        let n = BORDER_SAMPLES_PER_EDGE as f64;
        // Each edge's samples after the first start from the previous answers extrapolated
        // ([`Distortion::undistort_near`], the full solve where that does not converge).
        let mut previous: [[Option<Vector2<f64>>; 2]; 4] = [[None; 2]; 4];
        for i in 0..=BORDER_SAMPLES_PER_EDGE {
            let a = i as f64 / n;
            let samples = [(a * w, 0.0), (a * w, h), (0.0, a * h), (w, a * h)];
            for ((u, v), last) in samples.into_iter().zip(&mut previous) {
                let distorted = self.pixel_to_distorted(u, v);
                let guess = match *last {
                    [Some(last), Some(before)] => Some(last * 2.0 - before),
                    [last, _] => last,
                };
                let undistorted = match guess {
                    Some(guess) => {
                        distortion.undistort_near_with_jacobian(distorted, guess, &self.range)
                    }
                    None => distortion
                        .undistort(distorted, &self.range)
                        .map(|n| (n, distortion.distort_with_jacobian(n).1)),
                };
                let ok = undistorted.is_ok_and(|(n, jacobian)| {
                    *last = [Some(n), last[0]];
                    jacobian.determinant() > 0.0
                });
                if !ok {
                    return Err(fold(u, v, distorted.norm()));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(distortion: Distortion, cx: f64, cy: f64, aspect: f64, skew: f64) -> CameraModel {
        CameraModel::new(CameraParams {
            fx: 500.0,
            fy: 500.0 * aspect,
            cx,
            cy,
            skew,
            width: 640,
            height: 480,
            distortion,
        })
        .expect("a valid camera")
    }

    #[test]
    fn the_ideal_camera_keeps_the_pinhole_arithmetic() {
        let k = Intrinsics::centred(537.3, 640, 480);
        let c = CameraModel::ideal(&k);
        for p in [
            Vector3::new(0.1, -0.37, 2.9),
            Vector3::new(-1.3, 0.77, 5.1),
            Vector3::new(1e-3, 3.3, 0.7),
        ] {
            let a = k.project(&p).expect("in front");
            let b = c.project(&p).expect("in front");
            assert_eq!(
                (a.x.to_bits(), a.y.to_bits()),
                (b.x.to_bits(), b.y.to_bits())
            );
            let (ra, rb) = (k.ray(a.x, a.y), c.ray(a.x, a.y).expect("a ray"));
            assert_eq!(ra, rb);
        }
        assert_eq!(c.pinhole(), Some(k));
        assert_eq!(c.k_rows(), k.k_rows());
        assert!(c.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn pixels_round_trip_through_strong_cameras() {
        let cameras = [
            camera(
                Distortion::standard(-0.3, 0.08, 1e-3, -1e-3, 0.0),
                380.0,
                210.0,
                1.2,
                0.0,
            ),
            camera(
                Distortion::standard(0.25, 0.05, 0.0, 0.0, 0.0),
                300.0,
                260.0,
                0.85,
                2.0,
            ),
            camera(
                Distortion::rational([1.8, 0.4, 0.0, 0.0, 0.0, 2.0, 0.6, 0.0]),
                320.0,
                240.0,
                1.0,
                0.0,
            ),
            camera(
                Distortion::fisheye(0.02, -0.01, 0.003, -0.0005),
                330.0,
                250.0,
                1.0,
                0.0,
            ),
        ];
        for c in cameras {
            let mut worst = 0.0_f64;
            for j in 0..=24 {
                for i in 0..=32 {
                    let (u, v) = (f64::from(i) * 20.0, f64::from(j) * 20.0);
                    let ray = c.ray(u, v).expect("a ray inside the image");
                    let back = c.project(&(ray * 3.0)).expect("projects");
                    worst = worst.max((back.x - u).hypot(back.y - v));
                }
            }
            assert!(worst < 1e-9 * 500.0, "{:?}: {worst:e} px", c.distortion());
        }
    }

    #[test]
    fn the_jacobian_matches_finite_differences() {
        let c = camera(
            Distortion::standard(-0.2, 0.05, 1e-3, 2e-3, 0.01),
            350.0,
            230.0,
            1.1,
            1.5,
        );
        let p = Vector3::new(0.4, -0.3, 2.0);
        let (_, j) = c.project_with_jacobian(&p).expect("in front");
        let h = 1e-6;
        for axis in 0..3 {
            let mut e = Vector3::zeros();
            e[axis] = h;
            let plus = c.project(&(p + e)).expect("in front");
            let minus = c.project(&(p - e)).expect("in front");
            let numeric = (plus - minus) / (2.0 * h);
            assert!((numeric - j.column(axis)).norm() < 1e-5, "axis {axis}");
        }
    }

    #[test]
    fn a_radial_lens_accepted_at_its_corners_inverts_everywhere_in_the_image() {
        // Radial lenses skip the border samples: every pixel of an accepted camera must then
        // undistort, with a Jacobian of positive determinant there.
        let lenses = [
            Distortion::standard(-0.3, 0.08, 0.0, 0.0, 0.0),
            Distortion::standard(-0.45, 0.0, 0.0, 0.0, 0.0),
            Distortion::standard(0.4, 0.2, 0.0, 0.0, 0.1),
            Distortion::rational([1.5, 0.5, 0.0, 0.0, 0.02, 1.8, 0.9, 0.1]),
            Distortion::fisheye(0.06, 0.01, 0.0, 0.0),
            Distortion::fisheye(-0.08, 0.004, 0.0, 0.0),
        ];
        let mut accepted = 0;
        for distortion in lenses {
            for f_px in [250.0, 400.0, 700.0] {
                let Ok(camera) = CameraModel::new(CameraParams {
                    fx: f_px,
                    fy: f_px * 1.1,
                    cx: 300.0,
                    cy: 260.0,
                    skew: 0.0,
                    width: 640,
                    height: 480,
                    distortion,
                }) else {
                    continue;
                };
                accepted += 1;
                for j in 0..=48 {
                    for i in 0..=64 {
                        let (u, v) = (f64::from(i) * 10.0, f64::from(j) * 10.0);
                        let n = camera
                            .undistort(u, v)
                            .unwrap_or_else(|e| panic!("{distortion:?} at ({u}, {v}): {e}"));
                        let det = distortion.distort_with_jacobian(n).1.determinant();
                        assert!(det > 0.0, "{distortion:?} at ({u}, {v}): {det}");
                    }
                }
            }
        }
        assert!(accepted >= 12, "only {accepted} cameras accepted");
    }

    #[test]
    fn bad_cameras_are_refused_with_the_valid_range() {
        let base = CameraParams::from_intrinsics(&Intrinsics::centred(500.0, 640, 480));
        let err = CameraModel::new(CameraParams { fy: 0.0, ..base }).expect_err("zero fy");
        assert_eq!(
            err.to_string(),
            "fy = 0 px: must be a positive finite number of pixels"
        );
        let err = CameraModel::new(CameraParams { fx: -3.0, ..base }).expect_err("negative fx");
        assert!(matches!(
            err,
            CameraError::NonPositiveFocal { axis: "fx", .. }
        ));
        let err = CameraModel::new(CameraParams { cx: 961.0, ..base }).expect_err("far cx");
        assert!(err.to_string().contains("[-320, 960]"), "{err}");
        assert!(CameraModel::new(CameraParams { cy: -240.0, ..base }).is_ok());
        // Strong barrel: k1 = -0.6 folds at distorted radius (2/3) / sqrt(1.8) = 0.497, but the
        // corner (0, 0) lies at 0.8 normalised.
        let err = CameraModel::new(CameraParams {
            distortion: Distortion::standard(-0.6, 0.0, 0.0, 0.0, 0.0),
            ..base
        })
        .expect_err("folds over");
        let CameraError::FoldsOver {
            valid_radius,
            radius,
            ..
        } = err
        else {
            panic!("{err}");
        };
        assert!((valid_radius - 2.0 / 3.0 / 1.8_f64.sqrt()).abs() < 1e-12);
        assert!((radius - 0.8).abs() < 1e-12);
        assert!(err.to_string().contains("monotonic"), "{err}");
        // The same lens on a smaller crop around the centre is fine.
        assert!(
            CameraModel::new(CameraParams {
                width: 300,
                height: 200,
                cx: 150.0,
                cy: 100.0,
                distortion: Distortion::standard(-0.6, 0.0, 0.0, 0.0, 0.0),
                ..base
            })
            .is_ok()
        );
        // A fisheye lens whose field of view ends inside the image.
        let err = CameraModel::new(CameraParams {
            fx: 150.0,
            fy: 150.0,
            distortion: Distortion::fisheye(0.0, 0.0, 0.0, 0.0),
            ..base
        })
        .expect_err("corners beyond 90 degrees");
        assert!(matches!(err, CameraError::FoldsOver { .. }), "{err}");
    }

    #[test]
    fn cameras_round_trip_through_json() {
        let c = camera(
            Distortion::fisheye(0.02, -0.01, 0.003, -0.0005),
            330.0,
            250.0,
            1.0,
            0.5,
        );
        let json = serde_json::to_string(&c).expect("serialises");
        assert!(
            json.contains(
                r#""distortion":{"model":"fisheye","coefficients":[0.02,-0.01,0.003,-0.0005]}"#
            ),
            "{json}"
        );
        let back: CameraModel = serde_json::from_str(&json).expect("parses");
        assert_eq!(back, c);
        let bad = json.replace("\"fx\":500.0", "\"fx\":-1.0");
        assert!(serde_json::from_str::<CameraModel>(&bad).is_err());
    }
}
