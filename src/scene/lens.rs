//! The per-image camera beyond the focal length (`[camera]`'s aspect, principal offset, skew,
//! distortion and crop): its draws and the scene-level check that no drawn camera folds over.
//!
//! # Draw order
//!
//! The camera draws come from their own stream (`seed::Stream::Camera`), so an ideal scene's
//! samples keep every draw they had: the frame scale (1) before the view; after it the aspect
//! (1), the principal offset x, y (2), the skew (1), the eight coefficients `k1, k2, p1, p2,
//! k3, k4, k5, k6` (8) and the crop window x, y (2): [`CAMERA_DRAWS`] values whatever the
//! scene.

use nalgebra::{Point2, Vector3};
use rand::Rng;

use crate::camera::{CameraModel, CameraParams, Distortion, Intrinsics, f_mm_to_px};
use crate::scene::distribution::{Interval, unit};
use crate::scene::error::SceneError;
use crate::scene::spec::{CameraSpec, DistortionModelName, DistortionSpec};

/// How many `next_u64` draws the camera stream of one sample consumes, whatever the scene.
pub const CAMERA_DRAWS: usize = 15;

impl CameraSpec {
    /// The virtual frame's size over the image's (1 without `[camera.crop]`); the first draw
    /// of the camera stream.
    pub fn sample_frame_scale(&self, rng: &mut impl Rng) -> f64 {
        self.crop.frame_scale.sample(rng)
    }

    /// The virtual frame a sample's view is drawn in: `width` x `height` scaled by
    /// `frame_scale`, rounded to whole pixels.
    pub fn frame_size(width: u32, height: u32, frame_scale: f64) -> (u32, u32) {
        let scale = |side: u32| ((f64::from(side) * frame_scale).round() as u32).max(side);
        (scale(width), scale(height))
    }

    /// The camera of a `width` x `height` image cut from the virtual frame `frame` (the ideal
    /// camera the view was drawn with) with the drawn aspect, principal offset, skew and
    /// distortion; the crop window is drawn so that `centre_in_camera` (the objects' centre)
    /// projects inside the image when the frame allows it. Draws the 14 values after the frame
    /// scale, in the module's order.
    pub fn sample_camera(
        &self,
        rng: &mut impl Rng,
        frame: &Intrinsics,
        centre_in_camera: &Vector3<f64>,
        width: u32,
        height: u32,
    ) -> Result<CameraModel, crate::camera::CameraError> {
        let aspect = self.aspect.sample(rng);
        let offset_x = self.principal_offset.sample(rng);
        let offset_y = self.principal_offset.sample(rng);
        let skew = self.skew.sample(rng);
        let coefficients = self
            .distortion
            .coefficients()
            .map(|(_, range)| range.sample(rng));
        let window = [unit(rng), unit(rng)];
        let (frame_w, frame_h) = (f64::from(frame.width), f64::from(frame.height));
        let fx = frame.f_px;
        let full = CameraParams {
            fx,
            fy: fx * aspect,
            cx: frame.cx + offset_x * frame_w,
            cy: frame.cy + offset_y * frame_h,
            skew: skew * fx,
            width: frame.width,
            height: frame.height,
            distortion: distortion_of(self.distortion.model, coefficients),
        };
        if frame.width == width && frame.height == height {
            return CameraModel::new(full);
        }
        let centre = CameraModel::new(full)?
            .project(centre_in_camera)
            .unwrap_or(Point2::new(frame_w / 2.0, frame_h / 2.0));
        let corner = |centre: f64, side: u32, frame_side: f64, u: f64| {
            let side = f64::from(side);
            let (mut lo, mut hi) = ((centre - side).max(0.0), centre.min(frame_side - side));
            if lo > hi {
                (lo, hi) = (0.0, frame_side - side);
            }
            lo + (hi - lo) * u
        };
        let x0 = corner(centre.x, width, frame_w, window[0]);
        let y0 = corner(centre.y, height, frame_h, window[1]);
        CameraModel::new(CameraParams {
            cx: full.cx - x0,
            cy: full.cy - y0,
            width,
            height,
            ..full
        })
    }
}

/// The distortion of a model with coefficients in [`DistortionSpec::coefficients`] order.
fn distortion_of(model: DistortionModelName, c: [f64; 8]) -> Distortion {
    let [k1, k2, p1, p2, k3, k4, k5, k6] = c;
    match model {
        DistortionModelName::None => Distortion::None,
        DistortionModelName::Standard => Distortion::standard(k1, k2, p1, p2, k3),
        DistortionModelName::Rational => Distortion::rational([k1, k2, p1, p2, k3, k4, k5, k6]),
        DistortionModelName::Fisheye => Distortion::fisheye(k1, k2, k3, k4),
    }
}

/// The drawable values of one `[min, max]` range at the corners of the scene's camera box:
/// both ends, or one when they coincide.
fn ends(range: Interval) -> Vec<f64> {
    if range.min == range.max {
        vec![range.min]
    } else {
        vec![range.min, range.max]
    }
}

/// Checks that every camera the scene can draw has an inverse over the image: the camera at
/// every corner of the box of drawn values (aspect, principal offset, skew, coefficients;
/// the shortest focal length, where the image reaches farthest from the axis). The radial
/// models' derivative is linear in the coefficients, so for them the corners decide exactly;
/// a crop's window lies inside its virtual frame, whose normalised extent is the full
/// image's. Errors name the first failing corner and, where one exists, the range of its
/// first varying coefficient that would be valid with the others at that corner.
pub(super) fn check_cameras(
    spec: &CameraSpec,
    width: u32,
    height: u32,
    f_min_mm: f64,
    origin: &str,
) -> Result<(), SceneError> {
    let distortion = &spec.distortion;
    let keys = distortion.coefficients();
    let fx = f_mm_to_px(f_min_mm, width);
    let (w, h) = (f64::from(width), f64::from(height));
    let camera = |aspect: f64, ox: f64, oy: f64, skew: f64, c: [f64; 8]| {
        CameraModel::new(CameraParams {
            fx,
            fy: fx * aspect,
            cx: w * (0.5 + ox),
            cy: h * (0.5 + oy),
            skew: skew * fx,
            width,
            height,
            distortion: distortion_of(distortion.model, c),
        })
    };
    let mut corners: Vec<[f64; 8]> = vec![[0.0; 8]];
    for (k, (_, range)) in keys.iter().enumerate() {
        corners = corners
            .into_iter()
            .flat_map(|c| {
                ends(*range).into_iter().map(move |value| {
                    let mut c = c;
                    c[k] = value;
                    c
                })
            })
            .collect();
    }
    for &aspect in &ends(spec.aspect) {
        for &ox in &ends(spec.principal_offset) {
            for &oy in &ends(spec.principal_offset) {
                for &skew in &ends(spec.skew) {
                    for c in &corners {
                        let Err(error) = camera(aspect, ox, oy, skew, *c) else {
                            continue;
                        };
                        let at: Vec<String> = keys
                            .iter()
                            .zip(c)
                            .filter(|((key, _), _)| distortion.used_keys().contains(key))
                            .map(|((key, _), value)| format!("{key} = {value}"))
                            .collect();
                        let valid = keys
                            .iter()
                            .enumerate()
                            .find(|(_, (_, range))| range.min != range.max || c.iter().any(|&v| v != 0.0))
                            .and_then(|(k, (key, _))| {
                                valid_range(|value| {
                                    let mut c = *c;
                                    c[k] = value;
                                    camera(aspect, ox, oy, skew, c).is_ok()
                                }, c[k])
                                .map(|(lo, hi)| {
                                    format!(
                                        "; with the others there, camera.distortion.{key} is valid in [{lo:.4}, {hi:.4}]"
                                    )
                                })
                            })
                            .unwrap_or_default();
                        return Err(SceneError::CameraFoldsOver {
                            origin: origin.to_owned(),
                            at: format!(
                                "focal_mm = {f_min_mm}, aspect = {aspect}, principal_offset = ({ox}, {oy}), skew = {skew}, {}",
                                at.join(", ")
                            ),
                            problem: format!("{error}{valid}"),
                        });
                    }
                }
            }
        }
    }
    Ok(())
}

/// The interval around 0 of values `v` for which `ok(v)` holds, searched out from 0 towards
/// `-|at| - 1` and `|at| + 1` by bisection; `None` when 0 itself fails.
fn valid_range(ok: impl Fn(f64) -> bool, at: f64) -> Option<(f64, f64)> {
    if !ok(0.0) {
        return None;
    }
    let reach = at.abs().max(1.0) * 2.0;
    let edge = |towards: f64| {
        if ok(towards) {
            return towards;
        }
        let (mut good, mut bad) = (0.0, towards);
        for _ in 0..50 {
            let mid = 0.5 * (good + bad);
            if ok(mid) {
                good = mid;
            } else {
                bad = mid;
            }
        }
        good
    };
    Some((edge(-reach), edge(reach)))
}

impl DistortionSpec {
    /// The scene-file key of a coefficient of the model that the model does not use but the
    /// scene sets, if any.
    pub(super) fn unused_key_set(&self) -> Option<(&'static str, Interval)> {
        let used = self.used_keys();
        self.coefficients()
            .into_iter()
            .find(|(key, range)| !used.contains(key) && (range.min != 0.0 || range.max != 0.0))
    }
}
