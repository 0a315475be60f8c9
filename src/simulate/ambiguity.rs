//! The focal ambiguity made visible: one object rendered at several focal lengths, each time at
//! the distance that keeps its apparent size (a dolly zoom), with how much the images differ and
//! how far apart the poses are.
//!
//! The distance follows the scene sampler's rule, `D = f_px |dims| / (s * image diagonal)` for
//! apparent size `s`, so `f / D` is constant: the silhouettes nearly agree while the
//! translations differ by the focal ratio. For each frame the table gives the image difference to
//! the reference frame (mask IoU, mean colour difference over the union of the masks), the pose
//! difference (`e_t`, `e_Rt`, `e_P` with the reference as ground truth), and what Stage 2 makes
//! of the frame's own exact location field: the reprojection error left when the focal length is
//! held at the reference's (small: the wrong focal length explains the image almost as well),
//! and the focal error when it is refined from the reference's (exact correspondences do
//! recover it; the network's noisy ones, as the ablation shows, mostly do not).

use image::{Rgb, RgbImage};
use nalgebra::{Point2, Vector3};
use serde::Serialize;

use super::SimulateError;
use super::font::{draw_text, text_height};
use crate::camera::{Intrinsics, f_mm_to_px};
use crate::category::Category;
use crate::geometry::Box2;
use crate::metrics::{self, ProjectionParams};
use crate::predictions::{LOCATION_FIELD_GRID, LocationFieldView, sample_location_field};
use crate::procedural::{model_id, pool_model};
use crate::render::{FrameSpec, Lighting, ObjectInstance, RenderedFrame, Renderer};
use crate::scene::{centred_rotation, pose_through_pixel};
use crate::solver::{RefineParams, Stage2Params};

/// Default focal lengths in millimetres on the 32 mm sensor (wide angle to telephoto).
pub const DEFAULT_FOCALS_MM: [f64; 6] = [18.0, 24.0, 35.0, 50.0, 85.0, 135.0];
/// Default reference focal length (the frame the others are compared with).
pub const DEFAULT_REFERENCE_MM: f64 = 50.0;
/// Default image size.
pub const DEFAULT_SIZE_PX: (u32, u32) = (256, 256);
/// Default view: azimuth, elevation in degrees.
pub const DEFAULT_VIEW_DEG: (f64, f64) = (35.0, 20.0);
/// Default apparent size: the box diagonal over the image diagonal.
pub const DEFAULT_APPARENT_SIZE: f64 = 0.6;

/// Background grey of the renders on the sheet.
const BACKGROUND: [u8; 3] = [128, 128, 128];
/// Differences are drawn this many times brighter.
const DIFFERENCE_GAIN: f64 = 4.0;
/// Gap between tiles, and height of the caption strip under each, in pixels.
const GAP_PX: u32 = 6;
/// Caption text size in pixels (line height).
const CAPTION_PX: f32 = 13.0;
/// Caption lines under each tile.
const CAPTION_LINES: u32 = 2;
/// The light: from the upper left, behind the camera.
const LIGHT_DIRECTION: [f32; 3] = [-0.4, -0.6, -0.7];
const LIGHT_RADIANCE: [f32; 3] = [0.9, 0.9, 0.9];
const LIGHT_AMBIENT: [f32; 3] = [0.3, 0.3, 0.3];

/// What to render.
#[derive(Clone, Debug, PartialEq)]
pub struct AmbiguityOptions {
    /// The category.
    pub category: Category,
    /// The run seed of the procedural model pool.
    pub seed: u64,
    /// The model's index in the pool.
    pub model_index: u64,
    /// Image width and height.
    pub size_px: (u32, u32),
    /// The focal lengths, millimetres.
    pub focals_mm: Vec<f64>,
    /// The reference focal length (added to the series if missing).
    pub reference_mm: f64,
    /// Azimuth and elevation of the view in degrees.
    pub view_deg: (f64, f64),
    /// Box diagonal over image diagonal.
    pub apparent_size: f64,
}

impl Default for AmbiguityOptions {
    fn default() -> Self {
        Self {
            category: Category::Chair,
            seed: 0,
            model_index: 0,
            size_px: DEFAULT_SIZE_PX,
            focals_mm: DEFAULT_FOCALS_MM.to_vec(),
            reference_mm: DEFAULT_REFERENCE_MM,
            view_deg: DEFAULT_VIEW_DEG,
            apparent_size: DEFAULT_APPARENT_SIZE,
        }
    }
}

/// One frame of the series.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AmbiguityFrame {
    /// Focal length, millimetres.
    pub f_mm: f64,
    /// Focal length, pixels.
    pub f_px: f64,
    /// Camera-to-object distance, metres.
    pub distance_m: f64,
    /// Object pixels.
    pub silhouette_px: u64,
    /// IoU of the mask with the reference's.
    pub mask_iou: f64,
    /// Mean absolute colour difference to the reference over the union of the masks, in `[0, 1]`.
    pub colour_difference: f64,
    /// `e_t` against the reference pose.
    pub translation_error: f64,
    /// `e_Rt` against the reference pose.
    pub pose_error: f64,
    /// `e_P` against the reference pose and focal length.
    pub projection_error: f64,
    /// Location-field correspondences (28 x 28 grid in the mask's box).
    pub correspondences: usize,
    /// Reprojection RMSE in pixels of Stage 2 with the focal length held at the reference's.
    pub fixed_reference_f_rmse_px: f64,
    /// `e_f` of Stage 2 refining the focal length from the reference's.
    pub refined_focal_error: f64,
}

/// The series and what it was made from.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AmbiguitySeries {
    /// Category.
    pub category: Category,
    /// Model id in the pool of `seed`.
    pub model: String,
    /// Its 3D box.
    pub dims: [f64; 3],
    /// Image size.
    pub width: u32,
    /// Image size.
    pub height: u32,
    /// Index of the reference frame.
    pub reference: usize,
    /// The frames, by focal length.
    pub frames: Vec<AmbiguityFrame>,
}

fn invalid(name: &'static str, reason: impl Into<String>) -> SimulateError {
    SimulateError::InvalidOption {
        name,
        reason: reason.into(),
    }
}

/// Renders the series; returns it with the rendered frames (same order).
pub fn render_series(
    renderer: &mut Renderer,
    options: &AmbiguityOptions,
) -> Result<(AmbiguitySeries, Vec<RenderedFrame>), SimulateError> {
    let (width, height) = options.size_px;
    if width == 0 || height == 0 {
        return Err(invalid("size", "width and height must be positive"));
    }
    if !(options.apparent_size > 0.0 && options.apparent_size.is_finite()) {
        return Err(invalid("apparent size", "must be a positive number"));
    }
    let mut focals: Vec<f64> = options.focals_mm.clone();
    if let Some(bad) = focals
        .iter()
        .chain([&options.reference_mm])
        .find(|f| !(f.is_finite() && **f > 0.0))
    {
        return Err(invalid(
            "focal lengths",
            format!("{bad} mm is not a positive focal length"),
        ));
    }
    if !focals.contains(&options.reference_mm) {
        focals.push(options.reference_mm);
    }
    focals.sort_by(f64::total_cmp);
    focals.dedup();
    let reference = focals
        .iter()
        .position(|f| *f == options.reference_mm)
        .unwrap_or(0);
    let model = pool_model(options.category, options.seed, options.model_index);
    let dims = model.mesh.dims();
    let handle = renderer.upload(&model.mesh)?;
    let rotation = centred_rotation(
        options.view_deg.0.to_radians(),
        options.view_deg.1.to_radians(),
        0.0,
    );
    let model_points: Vec<Vector3<f64>> = model
        .mesh
        .positions
        .iter()
        .map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .collect();
    let mut cameras = Vec::new();
    let mut frames = Vec::new();
    for &f_mm in &focals {
        let intrinsics = Intrinsics::centred(f_mm_to_px(f_mm, width), width, height);
        let distance_m =
            intrinsics.f_px * dims.norm() / (options.apparent_size * intrinsics.diagonal_px());
        let centre = Point2::new(intrinsics.cx, intrinsics.cy);
        let pose = pose_through_pixel(&intrinsics, &rotation, distance_m, centre);
        let frame = renderer.render(&FrameSpec {
            intrinsics,
            lighting: Lighting {
                direction_in_camera: LIGHT_DIRECTION,
                radiance: LIGHT_RADIANCE,
                ambient: LIGHT_AMBIENT,
            },
            objects: &[ObjectInstance {
                model: handle,
                camera_from_object: pose,
                instance_id: 1,
                albedo_scale: ObjectInstance::UNIT_ALBEDO,
            }],
        })?;
        cameras.push((intrinsics, pose, distance_m));
        frames.push(frame);
    }
    let (ref_k, ref_pose, _) = cameras[reference];
    let ref_frame = &frames[reference];
    let ref_box = crate::geometry::visible_box(&ref_frame.instance_ids, width, 1)
        .unwrap_or(Box2::from([0.0, 0.0, f64::from(width), f64::from(height)]));
    let mut rows = Vec::new();
    for (frame, &(intrinsics, pose, distance_m)) in frames.iter().zip(&cameras) {
        let (mut inter, mut union, mut diff_sum) = (0u64, 0u64, 0.0);
        for (i, (&a, &b)) in frame
            .instance_ids
            .iter()
            .zip(&ref_frame.instance_ids)
            .enumerate()
        {
            if a == 0 && b == 0 {
                continue;
            }
            union += 1;
            inter += u64::from(a != 0 && b != 0);
            let d: f64 = (0..3)
                .map(|c| {
                    (f64::from(composite(frame, i)[c]) - f64::from(composite(ref_frame, i)[c]))
                        .abs()
                })
                .sum();
            diff_sum += d / (3.0 * 255.0);
        }
        let gt = ProjectionParams {
            pose: ref_pose,
            intrinsics: ref_k,
        };
        let pred = ProjectionParams { pose, intrinsics };
        let errors = metrics::object_errors(&model_points, &gt, &ref_box, &pred, None).ok();
        let (count, rmse, focal_error) = stage2_on_frame(frame, &intrinsics, ref_k.f_px);
        rows.push(AmbiguityFrame {
            f_mm: intrinsics.f_mm(),
            f_px: intrinsics.f_px,
            distance_m,
            silhouette_px: frame.instance_ids.iter().filter(|&&id| id != 0).count() as u64,
            mask_iou: if union > 0 {
                inter as f64 / union as f64
            } else {
                0.0
            },
            colour_difference: if union > 0 {
                diff_sum / union as f64
            } else {
                0.0
            },
            translation_error: errors.map_or(f64::NAN, |e| e.translation),
            pose_error: errors.map_or(f64::NAN, |e| e.pose),
            projection_error: errors.map_or(f64::NAN, |e| e.projection),
            correspondences: count,
            fixed_reference_f_rmse_px: rmse,
            refined_focal_error: focal_error,
        });
    }
    Ok((
        AmbiguitySeries {
            category: options.category,
            model: model_id(options.category, options.model_index),
            dims: [dims.x, dims.y, dims.z],
            width,
            height,
            reference,
            frames: rows,
        },
        frames,
    ))
}

/// The render over the grey background, pixel `i`.
fn composite(frame: &RenderedFrame, i: usize) -> [u8; 3] {
    if frame.instance_ids[i] == 0 {
        BACKGROUND
    } else {
        [
            frame.color_srgb[4 * i],
            frame.color_srgb[4 * i + 1],
            frame.color_srgb[4 * i + 2],
        ]
    }
}

/// Stage 2 on a frame's exact location field: the number of correspondences, the RMSE with the
/// focal length held at `reference_f_px`, and the focal error when it is refined from there.
fn stage2_on_frame(
    frame: &RenderedFrame,
    intrinsics: &Intrinsics,
    reference_f_px: f64,
) -> (usize, f64, f64) {
    let mask: Vec<u16> = frame
        .instance_ids
        .iter()
        .map(|&id| u16::try_from(id).unwrap_or(u16::MAX))
        .collect();
    let view = LocationFieldView {
        width: frame.width as usize,
        height: frame.height as usize,
        xyz: &frame.points_in_object,
        mask: &mask,
    };
    let Some(bbox) = crate::geometry::visible_box(&frame.instance_ids, frame.width, 1) else {
        return (0, f64::NAN, f64::NAN);
    };
    let c = sample_location_field(&view, &bbox, 1, LOCATION_FIELD_GRID);
    let start = Intrinsics {
        f_px: reference_f_px,
        ..*intrinsics
    };
    let fixed = Stage2Params {
        refine: RefineParams {
            refine_focal: false,
            ..RefineParams::default()
        },
        ..Stage2Params::default()
    };
    let rmse = crate::solver::solve(&c.points_3d, &c.points_2d, &start, &fixed)
        .map_or(f64::NAN, |s| s.reproj_rmse_px);
    let focal_error =
        crate::solver::solve(&c.points_3d, &c.points_2d, &start, &Stage2Params::default())
            .map_or(f64::NAN, |s| {
                (s.f_px - intrinsics.f_px).abs() / intrinsics.f_px
            });
    (c.points_2d.len(), rmse, focal_error)
}

/// The contact sheet: renders in the top row, differences to the reference (times 4) below,
/// each captioned with its focal length, distance, mask IoU and `e_t`.
pub fn contact_sheet(series: &AmbiguitySeries, frames: &[RenderedFrame]) -> RgbImage {
    let (w, h) = (series.width, series.height);
    let caption_h = CAPTION_LINES * (text_height(CAPTION_PX) + 3) + 4;
    let n = frames.len() as u32;
    let sheet_w = n * w + (n + 1) * GAP_PX;
    let sheet_h = 2 * (h + caption_h) + 3 * GAP_PX;
    let mut sheet = RgbImage::from_pixel(sheet_w, sheet_h, Rgb([24, 24, 24]));
    let reference = &frames[series.reference];
    for (k, (frame, row)) in frames.iter().zip(&series.frames).enumerate() {
        let x0 = GAP_PX + k as u32 * (w + GAP_PX);
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let a = composite(frame, i);
                let b = composite(reference, i);
                sheet.put_pixel(x0 + x, GAP_PX + y, Rgb(a));
                let d: [u8; 3] = std::array::from_fn(|c| {
                    ((f64::from(a[c]) - f64::from(b[c])).abs() * DIFFERENCE_GAIN).min(255.0) as u8
                });
                sheet.put_pixel(x0 + x, 2 * GAP_PX + h + caption_h + y, Rgb(d));
            }
        }
        let captions = [
            (
                GAP_PX + h + 3,
                format!("{:.0} mm, {:.2} m", row.f_mm, row.distance_m),
            ),
            (
                GAP_PX + h + 3 + text_height(CAPTION_PX) + 3,
                if k == series.reference {
                    "reference".to_owned()
                } else {
                    format!("e_t {:.2}", row.translation_error)
                },
            ),
            (
                2 * GAP_PX + 2 * h + caption_h + 3,
                format!("IoU {:.3}", row.mask_iou),
            ),
            (
                2 * GAP_PX + 2 * h + caption_h + 3 + text_height(CAPTION_PX) + 3,
                format!("diff {:.3}", row.colour_difference),
            ),
        ];
        let (sw, sh) = sheet.dimensions();
        for (y, text) in captions {
            draw_text(
                sheet.as_mut(),
                sw,
                sh,
                (i64::from(x0), i64::from(y)),
                &text,
                [230, 230, 230],
                CAPTION_PX,
            );
        }
    }
    sheet
}

/// The series as a Markdown table.
pub fn markdown_table(series: &AmbiguitySeries) -> String {
    use std::fmt::Write as _;
    let mut out = format!(
        "Dolly zoom of {} ({}, box {:.3} x {:.3} x {:.3} m), {}x{} px; reference frame {:.0} mm.\n\n",
        series.model,
        series.category,
        series.dims[0],
        series.dims[1],
        series.dims[2],
        series.width,
        series.height,
        series.frames[series.reference].f_mm
    );
    out.push_str(
        "| f [mm] | f [px] | distance [m] | pixels | mask IoU | colour diff | e_t | e_Rt | e_P | LF points | RMSE at ref f [px] | e_f refined from ref f |\n",
    );
    out.push_str("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in &series.frames {
        let _ = writeln!(
            out,
            "| {:.1} | {:.1} | {:.3} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {} | {:.3} | {:.2e} |",
            r.f_mm,
            r.f_px,
            r.distance_m,
            r.silhouette_px,
            r.mask_iou,
            r.colour_difference,
            r.translation_error,
            r.pose_error,
            r.projection_error,
            r.correspondences,
            r.fixed_reference_f_rmse_px,
            r.refined_focal_error
        );
    }
    out
}
