//! The planar EPnP branch: the pose of a planar (or near-planar) point set from the homography
//! between its plane and the normalised image.
//!
//! With the points written as `X = c + a e1 + b e2` in their principal plane, the normalised
//! image of `X` is `H (a, b, 1)` up to scale with `H ~ [R e1, R e2, R c + t]` (Zhang 2000). `H`
//! comes from the Hartley-normalised DLT; its scale is fixed by the unit length of its first two
//! columns and its sign by the majority of the point depths; the rotation is the nearest proper
//! rotation to `[r1, r2, r1 x r2]`. Out-of-plane offsets of near-planar sets are ignored here;
//! the refinement that follows sees them.

use nalgebra::{Matrix3, SMatrix, SVector, SymmetricEigen, Vector2, Vector3};

use super::{PrincipalAxes, is_positive, nearest_rotation};
use crate::camera::Pose;

/// The pose of `points_3d` from their normalised image coordinates `(u - cx, v - cy) / f`;
/// `None` when the homography is degenerate.
pub(crate) fn homography_pose(
    points_3d: &[Vector3<f64>],
    normalized: &[Vector2<f64>],
    axes: &PrincipalAxes,
) -> Option<Pose> {
    let n = points_3d.len() as f64;
    let [e1, e2, e3] = axes.axes;
    let c0 = axes.centroid;
    let plane: Vec<Vector2<f64>> = points_3d
        .iter()
        .map(|x| {
            let d = x - c0;
            Vector2::new(e1.dot(&d), e2.dot(&d))
        })
        .collect();

    // Hartley normalisation: zero mean (the plane coordinates already have it), RMS radius sqrt 2.
    let plane_scale = (2.0 / (axes.variances[0] + axes.variances[1])).sqrt();
    let image_mean = normalized.iter().sum::<Vector2<f64>>() / n;
    let image_rms = (normalized
        .iter()
        .map(|p| (p - image_mean).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    if !is_positive(image_rms) {
        return None;
    }
    let image_scale = std::f64::consts::SQRT_2 / image_rms;

    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for (q, p) in plane.iter().zip(normalized) {
        let (a, b) = (q.x * plane_scale, q.y * plane_scale);
        let x = (p.x - image_mean.x) * image_scale;
        let y = (p.y - image_mean.y) * image_scale;
        let r1 = SVector::<f64, 9>::from([0.0, 0.0, 0.0, -a, -b, -1.0, y * a, y * b, y]);
        let r2 = SVector::<f64, 9>::from([a, b, 1.0, 0.0, 0.0, 0.0, -x * a, -x * b, -x]);
        ata.ger(1.0, &r1, &r1, 1.0);
        ata.ger(1.0, &r2, &r2, 1.0);
    }
    let eigen = SymmetricEigen::new(ata);
    let smallest = eigen.eigenvalues.imin();
    let h = eigen.eigenvectors.column(smallest);
    let h_normalized = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let image_from_normalized = Matrix3::new(
        1.0 / image_scale,
        0.0,
        image_mean.x,
        0.0,
        1.0 / image_scale,
        image_mean.y,
        0.0,
        0.0,
        1.0,
    );
    let normalized_from_plane =
        Matrix3::new(plane_scale, 0.0, 0.0, 0.0, plane_scale, 0.0, 0.0, 0.0, 1.0);
    let homography = image_from_normalized * h_normalized * normalized_from_plane;

    let h1: Vector3<f64> = homography.column(0).into();
    let h2: Vector3<f64> = homography.column(1).into();
    let h3: Vector3<f64> = homography.column(2).into();
    let norm_sum = h1.norm() + h2.norm();
    if !is_positive(norm_sum) {
        return None;
    }
    let mut scale = 2.0 / norm_sum;
    let behind = plane
        .iter()
        .filter(|q| (h1.z * q.x + h2.z * q.y + h3.z) * scale < 0.0)
        .count();
    if 2 * behind > plane.len() {
        scale = -scale;
    }
    let r1 = h1 * scale;
    let r2 = h2 * scale;
    let q = nearest_rotation(&Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]));
    let plane_axes = Matrix3::from_columns(&[e1, e2, e3]);
    let rotation = nearest_rotation(&(q * plane_axes.transpose()));
    let translation = h3 * scale - rotation * c0;
    rotation
        .iter()
        .chain(translation.iter())
        .all(|v| v.is_finite())
        .then(|| {
            Pose::new(
                nalgebra::Rotation3::from_matrix_unchecked(rotation),
                translation,
            )
        })
}
