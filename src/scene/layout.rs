//! Placement of several objects on a common ground plane without interpenetration, and the
//! group frame the view sampler sees as one object.
//!
//! # Layout
//!
//! Every object stands on the ground plane `y = 0` (its box's base there), turned by a yaw
//! `U(0, 2π)` about +y, its box centre at `(x, z)` drawn uniformly in a square. Footprints are
//! the oriented rectangles `dx × dz` in the ground plane; two footprints are disjoint when,
//! along one of their four edge normals, their projections are at least [`FOOTPRINT_GAP_M`]
//! apart (so the rectangles are at least that far apart, and the objects' 3D boxes are
//! disjoint). The square's side starts at `sqrt(Σ (dx + gap)(dz + gap) / LAYOUT_FILL)`. Objects
//! are placed in order by rejection sampling: up to [`TRIES_PER_AREA`] draws of (yaw, x, z) per
//! object; when none fits, the square widens by [`AREA_GROWTH`] and the object tries again, at
//! most [`MAX_AREA_GROWTHS`] times. After that the object is put beside the others on +x (one
//! gap past the farthest footprint, drawn yaw, z = 0), which always fits. So every object asked
//! for is placed: the count of an image is always the drawn count.
//!
//! # Group frame
//!
//! The group's 3D box is the axis-aligned box of all footprints in the ground plane, from the
//! ground to the tallest object. The group frame is centred on it (+y up, like every object
//! frame), so [`crate::scene::SceneSpec::sample_view`] can view the group as if its box were one
//! object, and `camera_from_object = camera_from_group * group_from_object` ([`compose`]).
//!
//! # Distractors
//!
//! [`place_distractors`] stands unannotated clutter on the same ground plane, each footprint at
//! least [`FOOTPRINT_GAP_M`] from the targets' and from each other's (so no two 3D boxes
//! intersect), every box corner at least [`MIN_DISTRACTOR_DEPTH_M`] in front of the camera
//! (so the camera never stands inside one). A distractor drawn *in front* stands on the
//! ground between the targets' centre and the point below the camera, at a fraction
//! [`IN_FRONT_FRACTION`] of the way towards the camera, offset sideways by up to half the
//! group's larger side, where it may occlude the targets; the others stand anywhere in the
//! square reaching `spread` beyond the group's box. Each tries [`DISTRACTOR_TRIES`] draws of
//! (yaw, position, fraction); one that never fits is left out, so an image may hold fewer
//! distractors than drawn.

use std::f64::consts::TAU;

use nalgebra::{Rotation3, Vector2, Vector3};
use rand::Rng;

use crate::camera::Pose;
use crate::scene::distribution::unit;

/// The smallest gap between two footprints, metres.
pub const FOOTPRINT_GAP_M: f64 = 0.05;
/// The fraction of the initial square the (gap-widened) footprints cover together.
pub const LAYOUT_FILL: f64 = 0.35;
/// Draws of one object's yaw and position per square size before the square widens.
pub const TRIES_PER_AREA: u32 = 32;
/// The factor by which the square's side widens when an object does not fit.
pub const AREA_GROWTH: f64 = 1.25;
/// How many times the square may widen for one object before it is put beside the others.
pub const MAX_AREA_GROWTHS: u32 = 8;

/// Tries of one distractor's yaw and position before it is left out.
pub const DISTRACTOR_TRIES: u32 = 64;
/// Every box corner of a distractor lies at least this far in front of the camera, metres.
pub const MIN_DISTRACTOR_DEPTH_M: f64 = 0.1;
/// Where an in-front distractor stands between the targets' centre (0) and the camera (1).
pub const IN_FRONT_FRACTION: [f64; 2] = [0.25, 0.7];

/// A distractor to place: its box and where it is to stand.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DistractorRequest {
    /// Its 3D box dimensions, metres.
    pub dims: Vector3<f64>,
    /// Whether it is to stand between the camera and the targets.
    pub in_front: bool,
    /// How far beyond the group's box it may stand (ignored in front), metres.
    pub spread_m: f64,
}

/// Lays out distractors around targets; see the module documentation. `targets` holds each
/// target's `group_from_object` (a yaw about +y and a translation, as [`GroupLayout`] and the
/// one-object identity give) and box dimensions, `group_dims` the targets' group box and
/// `camera_from_group` the view. Returns per request its `group_from_object`, or `None` when
/// it did not fit.
pub fn place_distractors(
    rng: &mut impl Rng,
    targets: &[(Pose, Vector3<f64>)],
    group_dims: &Vector3<f64>,
    camera_from_group: &Pose,
    requests: &[DistractorRequest],
) -> Vec<Option<Pose>> {
    let mut placed: Vec<Footprint> = targets
        .iter()
        .map(|(g, d)| {
            let m = g.rotation.matrix();
            let yaw_rad = m[(0, 2)].atan2(m[(0, 0)]);
            Footprint::new(Vector2::new(g.translation.x, g.translation.z), yaw_rad, d)
        })
        .collect();
    let camera = -(camera_from_group.rotation.inverse() * camera_from_group.translation);
    let towards_camera = Vector2::new(camera.x, camera.z);
    let sideways = Vector2::new(-towards_camera.y, towards_camera.x)
        .try_normalize(1e-12)
        .unwrap_or_else(|| Vector2::new(1.0, 0.0));
    let half_group_m = group_dims.x.max(group_dims.z) / 2.0;
    let floor_y = -group_dims.y / 2.0;
    let mut out = Vec::with_capacity(requests.len());
    for request in requests {
        let mut found = None;
        for _ in 0..DISTRACTOR_TRIES {
            let yaw_rad = TAU * unit(rng);
            let (a, b) = (unit(rng), unit(rng));
            let centre = if request.in_front {
                let fraction =
                    IN_FRONT_FRACTION[0] + (IN_FRONT_FRACTION[1] - IN_FRONT_FRACTION[0]) * a;
                towards_camera * fraction + sideways * (half_group_m * (2.0 * b - 1.0))
            } else {
                let half_m = half_group_m + request.spread_m;
                Vector2::new(half_m * (2.0 * a - 1.0), half_m * (2.0 * b - 1.0))
            };
            let candidate = Footprint::new(centre, yaw_rad, &request.dims);
            if placed
                .iter()
                .any(|p| p.gap_to(&candidate) < FOOTPRINT_GAP_M)
            {
                continue;
            }
            let group_from_object = Pose::new(
                Rotation3::from_axis_angle(&Vector3::y_axis(), yaw_rad),
                Vector3::new(centre.x, floor_y + request.dims.y / 2.0, centre.y),
            );
            let camera_from_object = compose(camera_from_group, &group_from_object);
            let in_view = crate::geometry::box_corners(&request.dims)
                .iter()
                .all(|c| camera_from_object.transform(c).z >= MIN_DISTRACTOR_DEPTH_M);
            if in_view {
                found = Some((candidate, group_from_object));
                break;
            }
        }
        out.push(found.map(|(footprint, pose)| {
            placed.push(footprint);
            pose
        }));
    }
    out
}

/// Objects laid out on the ground, and the group's box.
#[derive(Clone, Debug, PartialEq)]
pub struct GroupLayout {
    /// Dimensions of the group's 3D box (metres), centred on the group frame's origin.
    pub dims: Vector3<f64>,
    /// Per object, in input order: object to group frame (a yaw about +y and a translation).
    pub group_from_object: Vec<Pose>,
    /// Per object: its yaw about +y, radians.
    pub yaw_rad: Vec<f64>,
    /// How many objects the fallback put beside the others because no draw fitted.
    pub placed_beside: usize,
}

/// An object's footprint: an oriented rectangle in the ground plane (x, z).
#[derive(Clone, Copy, Debug)]
struct Footprint {
    centre: Vector2<f64>,
    /// Unit vectors of the object's x and z axes in the ground plane.
    axes: [Vector2<f64>; 2],
    half: [f64; 2],
}

impl Footprint {
    fn new(centre: Vector2<f64>, yaw_rad: f64, dims: &Vector3<f64>) -> Self {
        let (sin, cos) = yaw_rad.sin_cos();
        // Rotation about +y by yaw: object x -> (cos, -sin), object z -> (sin, cos) in (x, z).
        Self {
            centre,
            axes: [Vector2::new(cos, -sin), Vector2::new(sin, cos)],
            half: [dims.x / 2.0, dims.z / 2.0],
        }
    }

    /// Half the extent of the footprint's projection on the unit `axis`.
    fn radius_along(&self, axis: &Vector2<f64>) -> f64 {
        self.half[0] * self.axes[0].dot(axis).abs() + self.half[1] * self.axes[1].dot(axis).abs()
    }

    /// The largest gap between the projections of the two footprints over the four edge
    /// normals (negative when they overlap along each): a lower bound on their distance.
    fn gap_to(&self, other: &Self) -> f64 {
        let offset = other.centre - self.centre;
        self.axes
            .iter()
            .chain(&other.axes)
            .map(|axis| offset.dot(axis).abs() - self.radius_along(axis) - other.radius_along(axis))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// `(min, max)` of the footprint along the ground-plane axis `k` (0 = x, 1 = z).
    fn extent(&self, k: usize) -> (f64, f64) {
        let r = self.half[0] * self.axes[0][k].abs() + self.half[1] * self.axes[1][k].abs();
        (self.centre[k] - r, self.centre[k] + r)
    }
}

/// Lays out objects with box dimensions `object_dims` (metres, positive) on the ground plane;
/// see the module documentation for the procedure and its guarantees. Draws 3 values per try.
pub fn layout_on_ground(rng: &mut impl Rng, object_dims: &[Vector3<f64>]) -> GroupLayout {
    layout_with(rng, object_dims, TRIES_PER_AREA, MAX_AREA_GROWTHS)
}

/// [`layout_on_ground`] with its rejection-sampling budget as parameters.
fn layout_with(
    rng: &mut impl Rng,
    object_dims: &[Vector3<f64>],
    tries_per_area: u32,
    max_area_growths: u32,
) -> GroupLayout {
    let area: f64 = object_dims
        .iter()
        .map(|d| (d.x + FOOTPRINT_GAP_M) * (d.z + FOOTPRINT_GAP_M))
        .sum();
    let mut side_m = (area / LAYOUT_FILL).sqrt();
    let mut placed: Vec<Footprint> = Vec::with_capacity(object_dims.len());
    let mut yaws = Vec::with_capacity(object_dims.len());
    let mut placed_beside = 0;
    for dims in object_dims {
        let mut found = None;
        'grow: for growth in 0..=max_area_growths {
            if growth > 0 {
                side_m *= AREA_GROWTH;
            }
            for _ in 0..tries_per_area {
                let yaw_rad = TAU * unit(rng);
                let centre = Vector2::new(side_m * (unit(rng) - 0.5), side_m * (unit(rng) - 0.5));
                let candidate = Footprint::new(centre, yaw_rad, dims);
                if placed
                    .iter()
                    .all(|p| p.gap_to(&candidate) >= FOOTPRINT_GAP_M)
                {
                    found = Some((candidate, yaw_rad));
                    break 'grow;
                }
            }
        }
        let (footprint, yaw_rad) = found.unwrap_or_else(|| {
            placed_beside += 1;
            let yaw_rad = TAU * unit(rng);
            let mut footprint = Footprint::new(Vector2::zeros(), yaw_rad, dims);
            if let Some(far_x) = placed.iter().map(|p| p.extent(0).1).reduce(f64::max) {
                footprint.centre.x = far_x + FOOTPRINT_GAP_M + footprint.extent(0).1;
            }
            (footprint, yaw_rad)
        });
        placed.push(footprint);
        yaws.push(yaw_rad);
    }
    group_of(&placed, &yaws, object_dims, placed_beside)
}

/// The group's box and frame around placed footprints.
fn group_of(
    placed: &[Footprint],
    yaws: &[f64],
    object_dims: &[Vector3<f64>],
    placed_beside: usize,
) -> GroupLayout {
    let bounds = |k: usize| {
        placed
            .iter()
            .map(|p| p.extent(k))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (a, b)| {
                (lo.min(a), hi.max(b))
            })
    };
    let ((x0, x1), (z0, z1)) = (bounds(0), bounds(1));
    let height_m = object_dims.iter().map(|d| d.y).fold(0.0, f64::max);
    let centre = Vector2::new((x0 + x1) / 2.0, (z0 + z1) / 2.0);
    let group_from_object = placed
        .iter()
        .zip(yaws)
        .zip(object_dims)
        .map(|((p, &yaw_rad), d)| {
            Pose::new(
                Rotation3::from_axis_angle(&Vector3::y_axis(), yaw_rad),
                Vector3::new(
                    p.centre.x - centre.x,
                    (d.y - height_m) / 2.0,
                    p.centre.y - centre.y,
                ),
            )
        })
        .collect();
    GroupLayout {
        dims: Vector3::new(x1 - x0, height_m, z1 - z0),
        group_from_object,
        yaw_rad: yaws.to_vec(),
        placed_beside,
    }
}

/// `camera_from_object = camera_from_group * group_from_object`.
pub fn compose(camera_from_group: &Pose, group_from_object: &Pose) -> Pose {
    Pose::new(
        camera_from_group.rotation * group_from_object.rotation,
        camera_from_group.transform(&group_from_object.translation),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::box_corners;
    use crate::seed::rng_from_seed;

    /// Rounding allowed on coordinates of the layout, metres.
    const LAYOUT_TOLERANCE_M: f64 = 1e-9;

    fn chair() -> Vector3<f64> {
        Vector3::new(0.5, 0.9, 0.55)
    }

    /// Asserts the documented guarantees of a layout: gaps, bases on the ground, a box that
    /// holds every object.
    fn assert_valid(layout: &GroupLayout, dims: &[Vector3<f64>], what: &str) {
        assert_eq!(layout.group_from_object.len(), dims.len());
        let footprints: Vec<Footprint> = layout
            .group_from_object
            .iter()
            .zip(&layout.yaw_rad)
            .zip(dims)
            .map(|((g, &yaw), d)| {
                Footprint::new(Vector2::new(g.translation.x, g.translation.z), yaw, d)
            })
            .collect();
        for a in 0..dims.len() {
            for b in a + 1..dims.len() {
                let gap = footprints[a].gap_to(&footprints[b]);
                assert!(
                    gap >= FOOTPRINT_GAP_M - LAYOUT_TOLERANCE_M,
                    "{what}: gap {gap}"
                );
            }
        }
        let half = layout.dims / 2.0;
        for (g, d) in layout.group_from_object.iter().zip(dims) {
            let corners = box_corners(d).map(|c| g.transform(&c));
            let lowest = corners.iter().map(|c| c.y).fold(f64::INFINITY, f64::min);
            assert!(
                (lowest + half.y).abs() < LAYOUT_TOLERANCE_M,
                "{what}: base at {lowest}"
            );
            for c in corners {
                for k in 0..3 {
                    assert!(
                        c[k].abs() <= half[k] + LAYOUT_TOLERANCE_M,
                        "{what}: {c} outside {half}"
                    );
                }
            }
        }
    }

    #[test]
    fn footprints_keep_their_gap_and_bases_touch_the_ground() {
        let dims = [chair(), Vector3::new(1.6, 0.75, 0.9), chair(), chair()];
        for seed in 0..200 {
            let layout = layout_on_ground(&mut rng_from_seed(seed), &dims);
            assert_valid(&layout, &dims, &format!("seed {seed}"));
        }
        // Sixteen objects of mixed sizes, the most an image may hold.
        let many: Vec<Vector3<f64>> = (0..16)
            .map(|k| {
                Vector3::new(
                    0.3 + 0.1 * f64::from(k % 5),
                    0.8,
                    0.4 + 0.2 * f64::from(k % 3),
                )
            })
            .collect();
        for seed in 0..20 {
            let layout = layout_on_ground(&mut rng_from_seed(seed), &many);
            assert_valid(&layout, &many, &format!("16 objects, seed {seed}"));
        }
    }

    #[test]
    fn the_group_box_is_tight() {
        let dims = [chair(), chair(), chair()];
        let layout = layout_on_ground(&mut rng_from_seed(5), &dims);
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for (g, d) in layout.group_from_object.iter().zip(&dims) {
            for c in box_corners(d) {
                let p = g.transform(&c);
                lo = lo.inf(&p);
                hi = hi.sup(&p);
            }
        }
        assert!((hi - lo - layout.dims).norm() < LAYOUT_TOLERANCE_M);
        assert!((hi + lo).norm() < LAYOUT_TOLERANCE_M, "centred: {lo} {hi}");
    }

    #[test]
    fn the_fallback_puts_each_object_beside_the_others() {
        // No draw at all: every object goes to the fallback, which must still keep the gaps.
        let dims = [chair(), Vector3::new(1.6, 0.75, 0.9), chair()];
        let layout = layout_with(&mut rng_from_seed(3), &dims, 0, 0);
        assert_eq!(layout.placed_beside, dims.len());
        assert_valid(&layout, &dims, "fallback");
        let normal = layout_on_ground(&mut rng_from_seed(3), &dims);
        assert_eq!(
            normal.placed_beside, 0,
            "three objects fit without the fallback"
        );
    }

    #[test]
    fn the_same_draws_give_the_same_layout() {
        let dims = [chair(), chair()];
        let a = layout_on_ground(&mut rng_from_seed(9), &dims);
        let b = layout_on_ground(&mut rng_from_seed(9), &dims);
        assert_eq!(a, b);
        assert_ne!(a, layout_on_ground(&mut rng_from_seed(10), &dims));
    }

    #[test]
    fn compose_chains_the_transforms() {
        let camera_from_group = Pose::new(
            Rotation3::from_euler_angles(0.3, -0.2, 1.1),
            Vector3::new(0.1, 0.2, 4.0),
        );
        let group_from_object = Pose::new(
            Rotation3::from_axis_angle(&Vector3::y_axis(), 0.8),
            Vector3::new(-0.5, -0.1, 0.3),
        );
        let both = compose(&camera_from_group, &group_from_object);
        let x = Vector3::new(0.25, -0.3, 0.1);
        let expected = camera_from_group.transform(&group_from_object.transform(&x));
        assert!((both.transform(&x) - expected).norm() < 1e-12);
    }
}
