//! The predictions and solutions schema: JSON Lines, one [`ImagePrediction`] per line, that
//! `synth solve` reads and writes back with poses filled in and `synth eval` scores. Described
//! for users in `docs/predictions.md`. Types and validation only: the location-field sampling is
//! in `grid.rs`, the files are read in `read.rs`.
//!
//! Per image: `image_id`, `width`, `height`, the predicted focal length (`f_px`, or `f_mm` on the
//! 32 mm sensor), optionally the principal point (`cx`, `cy`, default the image centre) and the
//! rest of a full camera (`fy` or `aspect`, `skew`, `distortion`; default square pixels, no
//! skew, no distortion). Per
//! object: `instance_id`, a 2D `bbox`, and one source of correspondences (`vector19`, `points`
//! or `location_field`) and/or a final `pose`. Solutions add `pose`, `f_px` and `solver` to each
//! object.

use nalgebra::{Matrix3, Point2, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{
    CameraError, CameraModel, CameraParams, Distortion, Intrinsics, Pose, f_mm_to_px,
};
use crate::category::Category;
use crate::geometry::{Box2, box_corners};

/// How far `R^T R` may be from the identity (Frobenius norm) for a predicted `R` to count as a
/// rotation; it is then projected onto the nearest one.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// Relative disagreement allowed between `f_px` and `f_mm` when both are given.
const FOCAL_AGREEMENT_TOLERANCE: f64 = 1e-6;

/// One image of a predictions or solutions file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImagePrediction {
    /// The image, as `image_id` in the dataset's `annotations.jsonl`.
    pub image_id: u64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Predicted focal length in pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f_px: Option<f64>,
    /// Predicted focal length in millimetres on the 32 mm sensor (`f_px = f_mm * width / 32`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f_mm: Option<f64>,
    /// Principal point x in pixels; default `width / 2`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cx: Option<f64>,
    /// Principal point y in pixels; default `height / 2`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cy: Option<f64>,
    /// Focal length along y in pixels (the focal length `f_px` is `fx`); default `f_px`, or
    /// `aspect * f_px`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fy: Option<f64>,
    /// Aspect ratio `fy / fx`; default 1. Give `fy` or `aspect`, not both.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aspect: Option<f64>,
    /// `K[0][1]` in pixels; default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub skew: Option<f64>,
    /// Lens distortion `{"model": "none" | "standard" | "fisheye", "coefficients": [...]}` in
    /// OpenCV's order; default none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<Distortion>,
    /// The detected objects.
    #[serde(default)]
    pub objects: Vec<ObjectPrediction>,
}

/// One detected object.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectPrediction {
    /// The ground-truth instance this detection is matched to (1-based, per image).
    pub instance_id: u32,
    /// The predicted category (informational; eval groups by the ground truth's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub category: Option<Category>,
    /// Detection confidence (informational).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
    /// The predicted 2D box `[x_min, y_min, x_max, y_max]` in pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bbox: Option<Box2>,
    /// BB: the 8 projected box corners `u0, v0, ..., u7, v7` (pixels) then `dx, dy, dz` (metres).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vector19: Option<Vec<f64>>,
    /// LF: 2D-3D correspondences `[u, v, X, Y, Z]` (pixels, object-frame metres).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub points: Option<Vec<[f64; 5]>>,
    /// LF: a location field image and mask, sampled on the 28 x 28 grid inside `bbox`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub location_field: Option<LocationFieldRef>,
    /// The final pose (given, or filled by `synth solve`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<PosePrediction>,
    /// The object's focal length in pixels when it differs from the image's (filled by
    /// `synth solve`: the refined focal length).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f_px: Option<f64>,
    /// The object's principal point `[cx, cy]` in pixels when `synth solve` refined it
    /// (`--refine-principal-point`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub principal_point: Option<[f64; 2]>,
    /// The object's lens distortion when `synth solve` refined `k1` (`--refine-k1`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<Distortion>,
    /// What `synth solve` did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver: Option<SolverReport>,
}

/// A location field on disk: an OpenEXR file with float32 channels R, G, B = X, Y, Z (object
/// frame, metres) and an instance mask PNG.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocationFieldRef {
    /// The EXR, relative to the predictions file's folder (or absolute).
    pub exr: String,
    /// The mask PNG (8 or 16 bit), relative to the predictions file's folder (or absolute).
    pub mask: String,
    /// The mask value of this object; default its `instance_id`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask_value: Option<u16>,
}

/// A pose as written in files: `R` rows (object to camera) and `t` in metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PosePrediction {
    /// Rotation, object to camera, as three rows.
    #[serde(rename = "R")]
    pub rotation: [[f64; 3]; 3],
    /// Translation in metres.
    pub t: [f64; 3],
}

/// The outcome of `synth solve` for one object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum SolveStatus {
    /// A pose was computed and the refinement (if any) converged.
    Solved,
    /// A pose was computed but the refinement hit its iteration cap.
    NotConverged,
    /// The pose was given in the input; nothing was solved.
    Given,
    /// No pose: see `message`.
    Failed,
}

/// What `synth solve` did for one object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverReport {
    /// The outcome.
    pub status: SolveStatus,
    /// Why it failed, or a warning.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
    /// The steps: `epnp`, `ransac`, plus `+refine` or `+joint`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub method: Option<String>,
    /// The loss of the refinement.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loss: Option<String>,
    /// Correspondences given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub correspondences: Option<usize>,
    /// Correspondences used by the refinement (RANSAC inliers in front of the camera).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub used: Option<usize>,
    /// The focal length the solver started from, pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f_px_initial: Option<f64>,
    /// Refinement steps tried.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iterations: Option<usize>,
    /// Why the refinement stopped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop: Option<String>,
    /// The cost `(1/N) sum rho` at the start of the refinement.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_cost: Option<f64>,
    /// The cost at the end.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_cost: Option<f64>,
    /// Root-mean-square reprojection error of the used correspondences, pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reproj_rmse_px: Option<f64>,
    /// With RANSAC, which solution was kept: `consensus` (RANSAC's inliers, refined),
    /// `all_inliers` (the all-points solution, every point an inlier of it) or `fallback` (the
    /// all-points solution, no consensus with a lower MSAC score).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ransac: Option<String>,
    /// With RANSAC, its inlier threshold in pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ransac_threshold_px: Option<f64>,
}

impl SolverReport {
    /// A report with only a status.
    pub fn new(status: SolveStatus) -> Self {
        Self {
            status,
            message: None,
            method: None,
            loss: None,
            correspondences: None,
            used: None,
            f_px_initial: None,
            iterations: None,
            stop: None,
            initial_cost: None,
            final_cost: None,
            reproj_rmse_px: None,
            ransac: None,
            ransac_threshold_px: None,
        }
    }

    /// A report of a failure.
    pub fn failed(message: impl Into<String>) -> Self {
        Self {
            message: Some(message.into()),
            ..Self::new(SolveStatus::Failed)
        }
    }
}

/// Why a prediction cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PredictionError {
    /// Both `fy` and `aspect` are given.
    #[error("give fy or aspect, not both")]
    FyAndAspect,
    /// The camera is invalid (its distortion folds over inside the image, ...).
    #[error("camera: {0}")]
    Camera(CameraError),
    /// Neither `f_px` nor `f_mm` is given.
    #[error("no focal length: give f_px or f_mm")]
    NoFocalLength,
    /// `f_px` and `f_mm` disagree.
    #[error("f_px = {f_px} disagrees with f_mm, which gives {f_mm_px} px")]
    ConflictingFocalLengths {
        /// `f_px` as given.
        f_px: f64,
        /// `f_mm` in pixels.
        f_mm_px: f64,
    },
    /// A focal length is zero, negative or not finite.
    #[error("{field} = {value} is not a positive finite focal length")]
    InvalidFocalLength {
        /// `f_px` or `f_mm`.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// The image has no pixels.
    #[error("image size {width} x {height} is empty")]
    EmptyImage {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// A number is NaN or infinite.
    #[error("{field} is not finite")]
    NonFinite {
        /// Which field (and index).
        field: String,
    },
    /// More than one kind of correspondences is given.
    #[error("give only one of vector19, points and location_field (got {kinds})")]
    SeveralSources {
        /// The kinds given.
        kinds: String,
    },
    /// No correspondences and no pose.
    #[error("no vector19, points, location_field or pose")]
    NothingToSolve,
    /// `vector19` does not have 19 numbers.
    #[error("vector19 has {len} numbers, expected 19")]
    Vector19Length {
        /// Its length.
        len: usize,
    },
    /// Box dimensions are not positive.
    #[error("box dimensions {dims:?} are not all positive")]
    InvalidDims {
        /// The dimensions.
        dims: [f64; 3],
    },
    /// `R` is not a rotation.
    #[error("pose R is not a rotation (|R^T R - I| = {deviation:.3e}, det = {determinant:.6})")]
    NotARotation {
        /// `|R^T R - I|_F`.
        deviation: f64,
        /// `det R`.
        determinant: f64,
    },
    /// A location field needs the object's 2D box.
    #[error("location_field needs the object's bbox")]
    MissingBox,
    /// The 2D box is inverted or not finite.
    #[error("bbox {bbox:?} is not a valid box")]
    InvalidBox {
        /// The box.
        bbox: [f64; 4],
    },
}

/// Which source of correspondences an object has.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum CorrespondenceSource {
    /// `vector19`: the 8 box corners.
    BoxCorners,
    /// `points`.
    Points,
    /// `location_field`.
    LocationField,
}

impl CorrespondenceSource {
    /// The field name.
    pub fn name(self) -> &'static str {
        match self {
            Self::BoxCorners => "vector19",
            Self::Points => "points",
            Self::LocationField => "location_field",
        }
    }
}

/// 2D-3D correspondences.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Correspondences {
    /// Object-frame points, metres.
    pub points_3d: Vec<Vector3<f64>>,
    /// Their image positions, pixels.
    pub points_2d: Vec<Point2<f64>>,
}

impl ImagePrediction {
    /// The predicted intrinsics: `f_px` (or `f_mm` converted), principal point default centre.
    pub fn intrinsics(&self) -> Result<Intrinsics, PredictionError> {
        if self.width == 0 || self.height == 0 {
            return Err(PredictionError::EmptyImage {
                width: self.width,
                height: self.height,
            });
        }
        let check = |field: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(value)
            } else {
                Err(PredictionError::InvalidFocalLength { field, value })
            }
        };
        let from_mm = self
            .f_mm
            .map(|v| check("f_mm", v).map(|mm| f_mm_to_px(mm, self.width)))
            .transpose()?;
        let f_px = match (self.f_px.map(|v| check("f_px", v)).transpose()?, from_mm) {
            (Some(px), Some(mm_px)) => {
                if (px - mm_px).abs() > FOCAL_AGREEMENT_TOLERANCE * px {
                    return Err(PredictionError::ConflictingFocalLengths {
                        f_px: px,
                        f_mm_px: mm_px,
                    });
                }
                px
            }
            (Some(px), None) => px,
            (None, Some(mm_px)) => mm_px,
            (None, None) => return Err(PredictionError::NoFocalLength),
        };
        let mut k = Intrinsics::centred(f_px, self.width, self.height);
        for (field, value, target) in [("cx", self.cx, &mut k.cx), ("cy", self.cy, &mut k.cy)] {
            if let Some(v) = value {
                if !v.is_finite() {
                    return Err(PredictionError::NonFinite {
                        field: field.to_owned(),
                    });
                }
                *target = v;
            }
        }
        Ok(k)
    }

    /// The predicted camera: [`Self::intrinsics`] with `fy` (or `aspect`), `skew` and
    /// `distortion`; the ideal camera when none of them is given.
    pub fn camera(&self) -> Result<CameraModel, PredictionError> {
        let k = self.intrinsics()?;
        if self.fy.is_none()
            && self.aspect.is_none()
            && self.skew.is_none()
            && self.distortion.is_none_or(|d| d.is_none())
        {
            return Ok(CameraModel::ideal(&k));
        }
        let fy = match (self.fy, self.aspect) {
            (Some(_), Some(_)) => return Err(PredictionError::FyAndAspect),
            (Some(fy), None) => fy,
            (None, Some(aspect)) => {
                if !(aspect.is_finite() && aspect > 0.0) {
                    return Err(PredictionError::InvalidFocalLength {
                        field: "aspect",
                        value: aspect,
                    });
                }
                aspect * k.f_px
            }
            (None, None) => k.f_px,
        };
        CameraModel::new(CameraParams {
            fx: k.f_px,
            fy,
            cx: k.cx,
            cy: k.cy,
            skew: self.skew.unwrap_or(0.0),
            width: k.width,
            height: k.height,
            distortion: self.distortion.unwrap_or_default(),
        })
        .map_err(PredictionError::Camera)
    }
}

impl ObjectPrediction {
    /// Which correspondences the object has: `None` when it has none (a pose-only prediction);
    /// an error when it has several.
    pub fn source(&self) -> Result<Option<CorrespondenceSource>, PredictionError> {
        let given: Vec<CorrespondenceSource> = [
            (self.vector19.is_some(), CorrespondenceSource::BoxCorners),
            (self.points.is_some(), CorrespondenceSource::Points),
            (
                self.location_field.is_some(),
                CorrespondenceSource::LocationField,
            ),
        ]
        .into_iter()
        .filter_map(|(present, s)| present.then_some(s))
        .collect();
        match given.as_slice() {
            [] => Ok(None),
            [one] => Ok(Some(*one)),
            several => Err(PredictionError::SeveralSources {
                kinds: several
                    .iter()
                    .map(|s| s.name())
                    .collect::<Vec<_>>()
                    .join(", "),
            }),
        }
    }

    /// The correspondences of `vector19` or `points`; `None` for a location field (which needs
    /// the files) or when there are none.
    pub fn inline_correspondences(&self) -> Result<Option<Correspondences>, PredictionError> {
        match self.source()? {
            Some(CorrespondenceSource::BoxCorners) => {
                let v = self.vector19.as_deref().unwrap_or_default();
                box_correspondences(v).map(Some)
            }
            Some(CorrespondenceSource::Points) => {
                let rows = self.points.as_deref().unwrap_or_default();
                point_correspondences(rows).map(Some)
            }
            Some(CorrespondenceSource::LocationField) | None => Ok(None),
        }
    }

    /// The predicted 2D box, checked.
    pub fn checked_bbox(&self) -> Result<Option<Box2>, PredictionError> {
        self.bbox
            .map(|b| {
                let valid = [b.x_min, b.y_min, b.x_max, b.y_max]
                    .iter()
                    .all(|v| v.is_finite())
                    && b.x_max >= b.x_min
                    && b.y_max >= b.y_min;
                if valid {
                    Ok(b)
                } else {
                    Err(PredictionError::InvalidBox { bbox: b.into() })
                }
            })
            .transpose()
    }
}

/// The 8 box corners from `dims` and their predicted projections from a 19-vector.
pub fn box_correspondences(vector19: &[f64]) -> Result<Correspondences, PredictionError> {
    if vector19.len() != 19 {
        return Err(PredictionError::Vector19Length {
            len: vector19.len(),
        });
    }
    if let Some(i) = vector19.iter().position(|v| !v.is_finite()) {
        return Err(PredictionError::NonFinite {
            field: format!("vector19[{i}]"),
        });
    }
    let dims = Vector3::new(vector19[16], vector19[17], vector19[18]);
    if !dims.iter().all(|d| *d > 0.0) {
        return Err(PredictionError::InvalidDims {
            dims: [dims.x, dims.y, dims.z],
        });
    }
    Ok(Correspondences {
        points_3d: box_corners(&dims).to_vec(),
        points_2d: (0..8)
            .map(|k| Point2::new(vector19[2 * k], vector19[2 * k + 1]))
            .collect(),
    })
}

/// Correspondences from `[u, v, X, Y, Z]` rows.
pub fn point_correspondences(rows: &[[f64; 5]]) -> Result<Correspondences, PredictionError> {
    if let Some(i) = rows.iter().position(|r| !r.iter().all(|v| v.is_finite())) {
        return Err(PredictionError::NonFinite {
            field: format!("points[{i}]"),
        });
    }
    Ok(Correspondences {
        points_3d: rows
            .iter()
            .map(|r| Vector3::new(r[2], r[3], r[4]))
            .collect(),
        points_2d: rows.iter().map(|r| Point2::new(r[0], r[1])).collect(),
    })
}

impl PosePrediction {
    /// The pose as written.
    pub fn from_pose(pose: &Pose) -> Self {
        Self {
            rotation: pose.rotation_rows(),
            t: [pose.translation.x, pose.translation.y, pose.translation.z],
        }
    }

    /// The pose, with `R` checked to be a rotation within [`ROTATION_TOLERANCE`] and projected
    /// onto the nearest one.
    pub fn to_pose(&self) -> Result<Pose, PredictionError> {
        let r = Matrix3::from_fn(|i, j| self.rotation[i][j]);
        if !r.iter().chain(self.t.iter()).all(|v| v.is_finite()) {
            return Err(PredictionError::NonFinite {
                field: "pose".to_owned(),
            });
        }
        let deviation = (r.transpose() * r - Matrix3::identity()).norm();
        let determinant = r.determinant();
        if deviation > ROTATION_TOLERANCE || determinant <= 0.0 {
            return Err(PredictionError::NotARotation {
                deviation,
                determinant,
            });
        }
        let rotation = crate::solver::nearest_rotation(&r);
        Ok(Pose::new(
            Rotation3::from_matrix_unchecked(rotation),
            Vector3::from(self.t),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_documented_example() {
        let line = r#"{"image_id": 3, "width": 640, "height": 480, "f_mm": 35.0,
            "objects": [
              {"instance_id": 1, "bbox": [10, 20, 200, 300],
               "vector19": [1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16, 0.5, 0.8, 0.4]},
              {"instance_id": 2, "points": [[100.5, 200.5, 0.1, 0.2, 0.3]]},
              {"instance_id": 3, "location_field": {"exr": "lf/000003.exr", "mask": "mask/000003.png"}},
              {"instance_id": 4, "pose": {"R": [[1,0,0],[0,1,0],[0,0,1]], "t": [0, 0, 3]}}
            ]}"#;
        let image: ImagePrediction = serde_json::from_str(line).expect("valid");
        let k = image.intrinsics().expect("focal");
        assert!((k.f_px - 700.0).abs() < 1e-12);
        assert_eq!((k.cx, k.cy), (320.0, 240.0));
        let c = image.objects[0]
            .inline_correspondences()
            .expect("valid")
            .expect("inline");
        assert_eq!(c.points_3d[7], Vector3::new(0.25, 0.4, 0.2));
        assert_eq!(c.points_2d[1], Point2::new(3.0, 4.0));
        assert_eq!(
            image.objects[2].source(),
            Ok(Some(CorrespondenceSource::LocationField))
        );
        assert!(image.objects[3].pose.expect("pose").to_pose().is_ok());
        // Round trip through the writer.
        let text = serde_json::to_string(&image).expect("serialises");
        let back: ImagePrediction = serde_json::from_str(&text).expect("parses");
        assert_eq!(back, image);
    }

    #[test]
    fn rejects_bad_predictions_with_reasons() {
        assert!(
            serde_json::from_str::<ImagePrediction>(
                r#"{"image_id": 1, "width": 1, "height": 1, "objcts": []}"#
            )
            .is_err()
        );
        let image = ImagePrediction {
            image_id: 0,
            width: 640,
            height: 480,
            f_px: Some(500.0),
            f_mm: Some(40.0),
            cx: None,
            cy: None,
            fy: None,
            aspect: None,
            skew: None,
            distortion: None,
            objects: vec![],
        };
        assert!(matches!(
            image.intrinsics(),
            Err(PredictionError::ConflictingFocalLengths { .. })
        ));
        let none = ImagePrediction {
            f_px: None,
            f_mm: None,
            ..image.clone()
        };
        assert_eq!(none.intrinsics(), Err(PredictionError::NoFocalLength));
        let negative = ImagePrediction {
            f_px: Some(-3.0),
            f_mm: None,
            ..image
        };
        assert!(matches!(
            negative.intrinsics(),
            Err(PredictionError::InvalidFocalLength { field: "f_px", .. })
        ));
        assert_eq!(
            box_correspondences(&[0.0; 18]),
            Err(PredictionError::Vector19Length { len: 18 })
        );
        let mut flat = [1.0; 19];
        flat[17] = 0.0;
        assert!(matches!(
            box_correspondences(&flat),
            Err(PredictionError::InvalidDims { .. })
        ));
        let both = ObjectPrediction {
            vector19: Some(vec![0.0; 19]),
            points: Some(vec![]),
            ..ObjectPrediction::default()
        };
        assert!(matches!(
            both.source(),
            Err(PredictionError::SeveralSources { .. })
        ));
        let scaled = PosePrediction {
            rotation: [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            t: [0.0, 0.0, 1.0],
        };
        assert!(matches!(
            scaled.to_pose(),
            Err(PredictionError::NotARotation { .. })
        ));
        let reflection = PosePrediction {
            rotation: [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            t: [0.0, 0.0, 1.0],
        };
        assert!(reflection.to_pose().is_err());
    }
}
