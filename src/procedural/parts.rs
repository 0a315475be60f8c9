//! Closed, outward-facing primitives (boxes, rounded boxes, hexahedra, solids of revolution,
//! extruded profiles) and the builder that assembles them into one [`Mesh`], one part at a time.
//!
//! Every primitive is a closed surface: after welding vertices by position, each edge is shared
//! by exactly two of its triangles. Primitives give each vertex an outward normal and the builder
//! winds every triangle counter-clockwise seen from the side its normals point to, so winding and
//! normals always agree, also after mirroring. Geometry is computed in f64 and rounded to f32
//! once, when a part is added; vertices that share a position and a normal are shared.

use std::collections::HashMap;
use std::f64::consts::{FRAC_PI_4, PI, TAU};
use std::ops::Range;

use nalgebra::{Rotation3, Vector3};

use crate::mesh::{Material, Mesh};

/// A point or direction in the object frame, metres.
pub type Vec3 = Vector3<f64>;

/// Largest corner radius of a rounded box, as a fraction of its smallest half extent; keeps a
/// flat strip between opposite roundings so that no triangle degenerates.
const MAX_ROUNDING_FRACTION: f64 = 0.9;

/// Lengths below this (metres) count as zero.
const EPS_M: f64 = 1e-12;

/// A vertex of a primitive: position and outward unit normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vertex {
    /// Position in metres.
    pub position: Vec3,
    /// Outward normal (any length; normalised when the part is added).
    pub normal: Vec3,
}

/// A triangle of a primitive, with a material slot (0 = the part's main material).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShapeTriangle {
    /// The corners, in any order: the builder orients them by their normals.
    pub vertices: [Vertex; 3],
    /// Which of the part's materials the triangle uses.
    pub slot: usize,
}

/// A closed triangle surface, before it becomes a part of a mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Shape {
    /// The triangles.
    pub triangles: Vec<ShapeTriangle>,
}

impl Shape {
    /// The number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    fn push(&mut self, vertices: [Vertex; 3], slot: usize) {
        self.triangles.push(ShapeTriangle { vertices, slot });
    }

    /// Pushes the quad `a b c d` (corners in cyclic order) as two triangles.
    fn push_quad(&mut self, [a, b, c, d]: [Vertex; 4], slot: usize) {
        self.push([a, b, c], slot);
        self.push([a, c, d], slot);
    }

    fn map_vertices(mut self, f: impl Fn(Vertex) -> Vertex) -> Self {
        for t in &mut self.triangles {
            for v in &mut t.vertices {
                *v = f(*v);
            }
        }
        self
    }

    /// The shape moved by `offset_m`.
    pub fn translated(self, offset_m: Vec3) -> Self {
        self.map_vertices(|v| Vertex {
            position: v.position + offset_m,
            normal: v.normal,
        })
    }

    /// The shape rotated about the origin.
    pub fn rotated(self, rotation: &Rotation3<f64>) -> Self {
        self.map_vertices(|v| Vertex {
            position: rotation * v.position,
            normal: rotation * v.normal,
        })
    }

    /// The shape rotated about `pivot_m`.
    pub fn rotated_about(self, rotation: &Rotation3<f64>, pivot_m: Vec3) -> Self {
        self.translated(-pivot_m)
            .rotated(rotation)
            .translated(pivot_m)
    }

    /// The shape scaled per axis about the origin (normals follow the inverse transpose). A
    /// negative factor mirrors the shape; a zero factor is replaced by a tiny one.
    pub fn scaled(self, scale: Vec3) -> Self {
        let scale = scale.map(|s| if s.abs() < EPS_M { EPS_M } else { s });
        self.map_vertices(|v| Vertex {
            position: v.position.component_mul(&scale),
            normal: v.normal.component_div(&scale),
        })
    }

    /// The shape mirrored through the plane x = 0.
    pub fn mirrored_x(self) -> Self {
        self.scaled(Vec3::new(-1.0, 1.0, 1.0))
    }
}

/// An axis-aligned box centred on the origin with flat faces.
pub fn cuboid(half_extents_m: Vec3) -> Shape {
    let mut shape = Shape::default();
    for axis in 0..3 {
        let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
        for sign in [-1.0, 1.0] {
            let mut normal = Vec3::zeros();
            normal[axis] = sign;
            let corner = |u: f64, v: f64| {
                let mut p = Vec3::zeros();
                p[axis] = sign * half_extents_m[axis];
                p[b] = u * half_extents_m[b];
                p[c] = v * half_extents_m[c];
                Vertex {
                    position: p,
                    normal,
                }
            };
            shape.push_quad(
                [
                    corner(-1.0, -1.0),
                    corner(1.0, -1.0),
                    corner(1.0, 1.0),
                    corner(-1.0, 1.0),
                ],
                0,
            );
        }
    }
    shape
}

/// An axis-aligned box centred on the origin between `min_m` and `max_m`, flat faces.
pub fn cuboid_between(min_m: Vec3, max_m: Vec3) -> Shape {
    cuboid((max_m - min_m).abs() / 2.0).translated((min_m + max_m) / 2.0)
}

/// Grid coordinates along one axis of a rounded box: the rounding at each end sampled at equal
/// angles (`segments` steps per quarter circle), a flat stretch between, exact end points.
fn rounded_axis_coords(half_m: f64, radius_m: f64, segments: usize) -> Vec<f64> {
    let inner = half_m - radius_m;
    let along = |i: usize| {
        if i == segments {
            half_m
        } else {
            inner + radius_m * (FRAC_PI_4 * i as f64 / segments as f64).tan()
        }
    };
    let mut coords: Vec<f64> = (0..=segments).rev().map(|i| -along(i)).collect();
    coords.extend((0..=segments).map(along));
    coords
}

/// A box centred on the origin whose edges and corners are rounded with `radius_m`
/// (`segments` steps per quarter circle) and smooth normals; `radius_m` is capped below the
/// smallest half extent. With a zero radius it is a [`cuboid`].
pub fn rounded_box(half_extents_m: Vec3, radius_m: f64, segments: usize) -> Shape {
    let radius = radius_m.min(MAX_ROUNDING_FRACTION * half_extents_m.min());
    if radius <= EPS_M || segments == 0 {
        return cuboid(half_extents_m);
    }
    let inner = half_extents_m.map(|h| h - radius);
    let coords: [Vec<f64>; 3] =
        std::array::from_fn(|a| rounded_axis_coords(half_extents_m[a], radius, segments));
    // A point q of the box surface maps to the rounded surface through the nearest point c of
    // the inner box: p = c + r * (q - c) / |q - c|.
    let vertex = |q: Vec3| {
        let c = Vec3::new(
            q.x.clamp(-inner.x, inner.x),
            q.y.clamp(-inner.y, inner.y),
            q.z.clamp(-inner.z, inner.z),
        );
        let normal = (q - c).normalize();
        Vertex {
            position: c + normal * radius,
            normal,
        }
    };
    let mut shape = Shape::default();
    for axis in 0..3 {
        let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
        for sign in [-1.0, 1.0] {
            let point = |i: usize, j: usize| {
                let mut q = Vec3::zeros();
                q[axis] = sign * half_extents_m[axis];
                q[b] = coords[b][i];
                q[c] = coords[c][j];
                vertex(q)
            };
            for i in 0..coords[b].len() - 1 {
                for j in 0..coords[c].len() - 1 {
                    shape.push_quad(
                        [
                            point(i, j),
                            point(i + 1, j),
                            point(i + 1, j + 1),
                            point(i, j + 1),
                        ],
                        0,
                    );
                }
            }
        }
    }
    shape
}

/// A hexahedron with flat faces from 8 corners in the box-corner order (corner k has
/// `+x` if `k & 1`, `+y` if `k & 2`, `+z` if `k & 4`): tapered legs, wedges, slanted panels.
/// Each face is split into two triangles; the corners must describe a convex solid.
pub fn hexahedron(corners_m: [Vec3; 8]) -> Shape {
    const FACES: [[usize; 4]; 6] = [
        [0, 2, 6, 4],
        [1, 3, 7, 5],
        [0, 1, 5, 4],
        [2, 3, 7, 6],
        [0, 1, 3, 2],
        [4, 5, 7, 6],
    ];
    let centroid = corners_m.iter().sum::<Vec3>() / 8.0;
    let mut shape = Shape::default();
    for face in FACES {
        for tri in [[face[0], face[1], face[2]], [face[0], face[2], face[3]]] {
            let [a, b, c] = tri.map(|k| corners_m[k]);
            let mut normal = (b - a).cross(&(c - a));
            if normal.norm() <= EPS_M {
                continue;
            }
            if normal.dot(&((a + b + c) / 3.0 - centroid)) < 0.0 {
                normal = -normal;
            }
            let v = |position| Vertex { position, normal };
            shape.push([v(a), v(b), v(c)], 0);
        }
    }
    shape
}

/// A solid of revolution about +y: `profile_m` holds `[radius, y]` points from one end of the
/// axis to the other along the outside; ends off the axis are closed with flat caps. Normals are
/// smooth around the axis, and along the profile too when `smooth` (for spheres and bulges),
/// otherwise each profile segment is flat (for cylinders, discs, chamfers).
pub fn lathe(profile_m: &[[f64; 2]], segments: usize, smooth: bool) -> Shape {
    // Radii at (or within rounding of) the axis become exactly zero, so that a pole is one point.
    let mut profile: Vec<[f64; 2]> = profile_m
        .iter()
        .map(|&[r, y]| [if r <= EPS_M { 0.0 } else { r }, y])
        .collect();
    let (Some(&first), Some(&last)) = (profile.first(), profile.last()) else {
        return Shape::default();
    };
    if first[0] > EPS_M {
        profile.insert(0, [0.0, first[1]]);
    }
    if last[0] > EPS_M {
        profile.push([0.0, last[1]]);
    }
    // Orient the profile so that it runs counter-clockwise in the (radius, y) half plane
    // (outward normal = tangent turned clockwise).
    let area: f64 = profile
        .windows(2)
        .map(|w| w[0][0] * w[1][1] - w[1][0] * w[0][1])
        .sum();
    if area < 0.0 {
        profile.reverse();
    }
    let segments = segments.max(3);
    let segment_normals: Vec<[f64; 2]> = profile
        .windows(2)
        .map(|w| {
            let (dr, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
            let len = dr.hypot(dy).max(EPS_M);
            [dy / len, -dr / len]
        })
        .collect();
    let angle = |j: usize| TAU * (j % segments) as f64 / segments as f64;
    let vertex = |point: [f64; 2], normal: [f64; 2], j: usize| {
        let (s, c) = angle(j).sin_cos();
        Vertex {
            position: Vec3::new(point[0] * c, point[1], point[0] * s),
            normal: Vec3::new(normal[0] * c, normal[1], normal[0] * s),
        }
    };
    let mut shape = Shape::default();
    for (k, n) in segment_normals.iter().enumerate() {
        let (p0, p1) = (profile[k], profile[k + 1]);
        let end_normal = |i: usize| -> [f64; 2] {
            if !smooth {
                return *n;
            }
            let neighbour = if i == k {
                k.checked_sub(1)
            } else {
                Some(k + 1)
            };
            match neighbour.and_then(|m| segment_normals.get(m)) {
                Some(m) if profile[i][0] > EPS_M => {
                    let avg = [n[0] + m[0], n[1] + m[1]];
                    let len = avg[0].hypot(avg[1]);
                    if len > EPS_M {
                        [avg[0] / len, avg[1] / len]
                    } else {
                        *n
                    }
                }
                _ => *n,
            }
        };
        let (n0, n1) = (end_normal(k), end_normal(k + 1));
        let on_axis_0 = p0[0] <= EPS_M;
        let on_axis_1 = p1[0] <= EPS_M;
        for j in 0..segments {
            let a = vertex(p0, n0, j);
            let b = vertex(p0, n0, j + 1);
            let c = vertex(p1, n1, j + 1);
            let d = vertex(p1, n1, j);
            match (on_axis_0, on_axis_1) {
                (true, true) => {}
                (true, false) => shape.push([a, c, d], 0),
                (false, true) => shape.push([a, b, c], 0),
                (false, false) => shape.push_quad([a, b, c, d], 0),
            }
        }
    }
    shape
}

/// The rotation taking +y to the direction `dir`.
fn rotation_from_y(dir: &Vec3) -> Rotation3<f64> {
    Rotation3::rotation_between(&Vec3::y(), dir)
        .unwrap_or_else(|| Rotation3::from_axis_angle(&Vec3::x_axis(), PI))
}

/// A (possibly tapered) cylinder from `from_m` to `to_m` with radii `radius_from_m` and
/// `radius_to_m`, flat caps and `segments` sides.
pub fn frustum_between(
    from_m: Vec3,
    to_m: Vec3,
    radius_from_m: f64,
    radius_to_m: f64,
    segments: usize,
) -> Shape {
    let axis = to_m - from_m;
    let length = axis.norm();
    if length <= EPS_M {
        return Shape::default();
    }
    lathe(
        &[
            [0.0, 0.0],
            [radius_from_m, 0.0],
            [radius_to_m, length],
            [0.0, length],
        ],
        segments,
        false,
    )
    .rotated(&rotation_from_y(&(axis / length)))
    .translated(from_m)
}

/// A round tube of `radius_m` from `from_m` to `to_m`, lengthened by its radius at both ends so
/// that tubes meeting at a joint close the corner.
pub fn tube(from_m: Vec3, to_m: Vec3, radius_m: f64, segments: usize) -> Shape {
    let axis = to_m - from_m;
    let length = axis.norm();
    if length <= EPS_M {
        return Shape::default();
    }
    let dir = axis / length;
    frustum_between(
        from_m - dir * radius_m,
        to_m + dir * radius_m,
        radius_m,
        radius_m,
        segments,
    )
}

/// An ellipsoid centred on the origin with semi-axes `radii_m`, smooth normals.
pub fn ellipsoid(radii_m: Vec3, segments: usize) -> Shape {
    let rings = (segments / 2).max(2);
    let profile: Vec<[f64; 2]> = (0..=rings)
        .map(|i| {
            let theta = PI * i as f64 / rings as f64;
            [theta.sin(), -theta.cos()]
        })
        .collect();
    lathe(&profile, segments, true).scaled(radii_m)
}

/// Twice the signed area of a polygon in the plane.
fn signed_area_2(points: &[[f64; 2]]) -> f64 {
    let n = points.len();
    (0..n)
        .map(|i| {
            let (a, b) = (points[i], points[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum()
}

/// Triangulates a simple counter-clockwise polygon by ear clipping; returns index triples.
/// A polygon without a clean ear left (self-touching input) is finished as a fan.
fn triangulate(points: &[[f64; 2]]) -> Vec<[usize; 3]> {
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut remaining: Vec<usize> = (0..points.len()).collect();
    let mut out = Vec::with_capacity(points.len().saturating_sub(2));
    while remaining.len() > 3 {
        let n = remaining.len();
        let ear = (0..n).find(|&i| {
            let (ia, ib, ic) = (
                remaining[(i + n - 1) % n],
                remaining[i],
                remaining[(i + 1) % n],
            );
            let (a, b, c) = (points[ia], points[ib], points[ic]);
            if cross(a, b, c) <= EPS_M {
                return false;
            }
            remaining.iter().all(|&k| {
                if k == ia || k == ib || k == ic {
                    return true;
                }
                let p = points[k];
                cross(a, b, p) < 0.0 || cross(b, c, p) < 0.0 || cross(c, a, p) < 0.0
            })
        });
        match ear {
            Some(i) => {
                out.push([
                    remaining[(i + n - 1) % n],
                    remaining[i],
                    remaining[(i + 1) % n],
                ]);
                remaining.remove(i);
            }
            None => break,
        }
    }
    for i in 1..remaining.len().saturating_sub(1) {
        out.push([remaining[0], remaining[i], remaining[i + 1]]);
    }
    out
}

/// Material slots of an [`extrusion`]: one per profile edge (edge i runs from point i to
/// point i + 1) and one for the two side caps.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExtrusionSlots {
    /// Slot of each profile edge; missing entries use slot 0.
    pub edges: Vec<usize>,
    /// Slot of the two caps at -x and +x.
    pub caps: usize,
}

/// A prism: the simple polygon `profile_zy_m` (points `[z, y]`) in the side view, extruded
/// across x. Its half width goes linearly from `half_width_low_m` at the profile's lowest y to
/// `half_width_high_m` at its highest (a car's tumblehome); equal values give a straight prism.
pub fn extrusion(
    profile_zy_m: &[[f64; 2]],
    half_width_low_m: f64,
    half_width_high_m: f64,
    slots: &ExtrusionSlots,
) -> Shape {
    let mut profile = profile_zy_m.to_vec();
    let mut edge_slots: Vec<usize> = (0..profile.len())
        .map(|i| slots.edges.get(i).copied().unwrap_or(0))
        .collect();
    if profile.len() < 3 {
        return Shape::default();
    }
    if signed_area_2(&profile) < 0.0 {
        // Reverse the points; edge i (i -> i+1) becomes edge n-2-i of the reversed polygon,
        // and the closing edge stays the closing edge.
        profile.reverse();
        let n = edge_slots.len();
        let closing = edge_slots[n - 1];
        let mut reversed: Vec<usize> = edge_slots[..n - 1].iter().rev().copied().collect();
        reversed.push(closing);
        edge_slots = reversed;
    }
    let (y_low, y_high) = profile
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p[1]), hi.max(p[1]))
        });
    let half_width = |y: f64| {
        if y_high - y_low <= EPS_M {
            half_width_low_m
        } else {
            half_width_low_m
                + (half_width_high_m - half_width_low_m) * (y - y_low) / (y_high - y_low)
        }
    };
    let point = |p: [f64; 2], side: f64| Vec3::new(side * half_width(p[1]), p[1], p[0]);
    let mut shape = Shape::default();
    let n = profile.len();
    for i in 0..n {
        let (p, q) = (profile[i], profile[(i + 1) % n]);
        let (dz, dy) = (q[0] - p[0], q[1] - p[1]);
        let normal = Vec3::new(0.0, -dz, dy);
        let v = |position| Vertex { position, normal };
        shape.push_quad(
            [
                v(point(p, -1.0)),
                v(point(p, 1.0)),
                v(point(q, 1.0)),
                v(point(q, -1.0)),
            ],
            edge_slots[i],
        );
    }
    for tri in triangulate(&profile) {
        for side in [-1.0, 1.0] {
            let [a, b, c] = tri.map(|k| point(profile[k], side));
            let mut normal = (b - a).cross(&(c - a));
            if normal.x * side < 0.0 {
                normal = -normal;
            }
            let v = |position| Vertex { position, normal };
            shape.push([v(a), v(b), v(c)], slots.caps);
        }
    }
    shape
}

/// A material of a [`ModelBuilder`], by index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MaterialId(u32);

/// One part of a model: a closed surface made of consecutive triangles of the mesh.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Part {
    /// What the part is (`leg`, `seat`, `tire`, ...).
    pub name: String,
    /// Its triangles: indices into `Mesh::triangles`.
    pub triangles: Range<usize>,
}

/// Assembles parts into one [`Mesh`].
#[derive(Debug, Default)]
pub struct ModelBuilder {
    mesh: Mesh,
    parts: Vec<Part>,
}

impl ModelBuilder {
    /// An empty model.
    pub fn new() -> Self {
        Self::default()
    }

    /// The material named `name` (created with `base_color`, linear RGB, on first use).
    pub fn material(&mut self, name: &str, base_color: [f32; 3]) -> MaterialId {
        if let Some(i) = self.mesh.materials.iter().position(|m| m.name == name) {
            return MaterialId(i as u32);
        }
        self.mesh.materials.push(Material {
            name: name.to_owned(),
            base_color: base_color.map(|c| c.clamp(0.0, 1.0)),
            ..Default::default()
        });
        MaterialId(self.mesh.materials.len() as u32 - 1)
    }

    /// Adds `shape` as the part `name`, in the material of the same name (created with
    /// `base_color`, linear RGB, if the model has none of that name yet).
    pub fn add_part(&mut self, name: &str, shape: &Shape, base_color: [f32; 3]) {
        let material = self.material(name, base_color);
        self.add(name, shape, material);
    }

    /// Adds `shape` as the part `name` in one material.
    pub fn add(&mut self, name: &str, shape: &Shape, material: MaterialId) {
        self.add_with_slots(name, shape, material, &[]);
    }

    /// Adds `shape` as the part `name`: slot 0 uses `main`, slot k uses `others[k - 1]` (or
    /// `main` where missing). Triangles whose corners coincide are dropped.
    pub fn add_with_slots(
        &mut self,
        name: &str,
        shape: &Shape,
        main: MaterialId,
        others: &[MaterialId],
    ) {
        let start = self.mesh.triangles.len();
        let mut welded: HashMap<([u32; 3], [u32; 3]), u32> = HashMap::new();
        for tri in &shape.triangles {
            let [a, b, c] = tri.vertices;
            let geometric = (b.position - a.position).cross(&(c.position - a.position));
            let supplied = a.normal + b.normal + c.normal;
            let ordered = if geometric.dot(&supplied) < 0.0 {
                [a, c, b]
            } else {
                [a, b, c]
            };
            let positions = ordered.map(|v| to_f32(&v.position));
            if positions[0] == positions[1]
                || positions[1] == positions[2]
                || positions[0] == positions[2]
            {
                continue;
            }
            let fallback = geometric.try_normalize(EPS_M).unwrap_or_else(Vec3::y);
            let mut indices = [0u32; 3];
            for (index, (v, position)) in indices.iter_mut().zip(ordered.iter().zip(positions)) {
                let normal = to_f32(&v.normal.try_normalize(EPS_M).unwrap_or(fallback));
                let key = (position.map(f32::to_bits), normal.map(f32::to_bits));
                *index = *welded.entry(key).or_insert_with(|| {
                    self.mesh.positions.push(position);
                    self.mesh.normals.push(normal);
                    self.mesh.positions.len() as u32 - 1
                });
            }
            self.mesh.triangles.push(indices);
            let material = match tri.slot {
                0 => main,
                k => others.get(k - 1).copied().unwrap_or(main),
            };
            self.mesh.triangle_materials.push(material.0);
        }
        let end = self.mesh.triangles.len();
        if end > start {
            self.parts.push(Part {
                name: name.to_owned(),
                triangles: start..end,
            });
        }
    }

    /// The finished mesh, centred on its 3D box, and its parts.
    pub fn finish(self) -> (Mesh, Vec<Part>) {
        let Self { mut mesh, parts } = self;
        mesh.centre_on_box();
        (mesh, parts)
    }
}

/// A vector rounded to f32 components, with -0 made +0 so that equal points have equal bits.
fn to_f32(v: &Vec3) -> [f32; 3] {
    [v.x as f32 + 0.0, v.y as f32 + 0.0, v.z as f32 + 0.0]
}

/// Converts an sRGB-encoded colour component to linear light.
pub fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// A linear RGB colour from sRGB components in [0, 1].
pub fn linear_from_srgb(srgb: [f64; 3]) -> [f32; 3] {
    srgb.map(|c| srgb_to_linear(c.clamp(0.0, 1.0)) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Signed volume and the count of directed edges not matched by exactly one opposite edge,
    /// after welding by position.
    fn volume_and_open_edges(shape: &Shape) -> (f64, usize) {
        let mut b = ModelBuilder::new();
        let m = b.material("m", [0.5; 3]);
        b.add("p", shape, m);
        let mesh = b.mesh;
        let mut ids: HashMap<[u32; 3], usize> = HashMap::new();
        let id: Vec<usize> = mesh
            .positions
            .iter()
            .map(|p| {
                let n = ids.len();
                *ids.entry(p.map(f32::to_bits)).or_insert(n)
            })
            .collect();
        let mut edges: HashMap<(usize, usize), i64> = HashMap::new();
        let mut volume = 0.0;
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| id[i as usize]);
            for (u, v) in [(a, b), (b, c), (c, a)] {
                *edges.entry((u, v)).or_default() += 1;
            }
            let p = t.map(|i| mesh.positions[i as usize].map(f64::from));
            let [p0, p1, p2] = p.map(Vec3::from);
            volume += p0.dot(&p1.cross(&p2)) / 6.0;
        }
        let open = edges
            .iter()
            .filter(|&(&(u, v), &n)| n != 1 || edges.get(&(v, u)) != Some(&1))
            .count();
        (volume, open)
    }

    #[test]
    fn primitives_are_closed_outward_and_have_the_right_volume() {
        let h = Vec3::new(0.3, 0.2, 0.1);
        let box_volume = 8.0 * h.x * h.y * h.z;
        let (v, open) = volume_and_open_edges(&cuboid(h));
        assert_eq!(open, 0);
        assert!((v - box_volume).abs() < 1e-6, "cuboid volume {v}");

        let (v, open) = volume_and_open_edges(&rounded_box(h, 0.05, 3));
        assert_eq!(open, 0);
        assert!(
            v > 0.9 * box_volume && v < box_volume,
            "rounded box volume {v}"
        );

        let (v, open) = volume_and_open_edges(&frustum_between(
            Vec3::new(0.1, 0.0, 0.2),
            Vec3::new(-0.2, 0.5, 0.1),
            0.05,
            0.03,
            32,
        ));
        assert_eq!(open, 0);
        let length = Vec3::new(-0.3, 0.5, -0.1).norm();
        let cone = PI * length / 3.0 * (0.05f64.powi(2) + 0.05 * 0.03 + 0.03f64.powi(2));
        assert!(
            (v - cone).abs() < 0.02 * cone,
            "frustum volume {v} vs {cone}"
        );

        let (v, open) = volume_and_open_edges(&ellipsoid(Vec3::new(0.1, 0.2, 0.3), 32));
        assert_eq!(open, 0);
        let exact = 4.0 / 3.0 * PI * 0.1 * 0.2 * 0.3;
        assert!(
            (v - exact).abs() < 0.03 * exact,
            "ellipsoid volume {v} vs {exact}"
        );

        // A non-convex L profile with tumblehome, mirrored: still closed and outward.
        let profile = [
            [0.0, 0.0],
            [1.0, 0.0],
            [1.0, 0.3],
            [0.4, 0.3],
            [0.4, 1.0],
            [0.0, 1.0],
        ];
        let slots = ExtrusionSlots {
            edges: vec![0, 1, 0, 1, 0, 0],
            caps: 1,
        };
        let (v, open) = volume_and_open_edges(&extrusion(&profile, 0.5, 0.5, &slots).mirrored_x());
        assert_eq!(open, 0);
        assert!((v - 0.58).abs() < 1e-6, "L prism volume {v}");
        let (v, open) = volume_and_open_edges(&extrusion(&profile, 0.5, 0.3, &slots));
        assert_eq!(open, 0);
        assert!(v > 0.3 && v < 0.58, "tapered prism volume {v}");
    }

    #[test]
    fn hexahedron_of_a_tapered_leg_is_closed() {
        let corners: [Vec3; 8] = std::array::from_fn(|k| {
            let s = |bit: usize| if k & bit != 0 { 1.0 } else { -1.0 };
            let half = if k & 2 != 0 { 0.02 } else { 0.012 };
            Vec3::new(s(1) * half + 0.01 * s(2), s(2) * 0.2, s(4) * half)
        });
        let (v, open) = volume_and_open_edges(&hexahedron(corners));
        assert_eq!(open, 0);
        assert!(v > 0.0);
    }

    #[test]
    fn winding_agrees_with_normals_after_mirroring() {
        let mut b = ModelBuilder::new();
        let m = b.material("m", [0.5; 3]);
        b.add(
            "p",
            &rounded_box(Vec3::new(0.2, 0.1, 0.3), 0.04, 2).mirrored_x(),
            m,
        );
        for t in &b.mesh.triangles {
            let p = t.map(|i| Vec3::from(b.mesh.positions[i as usize].map(f64::from)));
            let n: Vec3 = t
                .iter()
                .map(|&i| Vec3::from(b.mesh.normals[i as usize].map(f64::from)))
                .sum();
            assert!((p[1] - p[0]).cross(&(p[2] - p[0])).dot(&n) > 0.0);
        }
    }

    #[test]
    fn ear_clipping_covers_a_concave_polygon() {
        let polygon = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [1.0, 0.5], [0.0, 2.0]];
        let tris = triangulate(&polygon);
        assert_eq!(tris.len(), 3);
        let area: f64 = tris
            .iter()
            .map(|t| signed_area_2(&t.map(|k| polygon[k])) / 2.0)
            .sum();
        assert!((area - signed_area_2(&polygon) / 2.0).abs() < 1e-12);
        assert!(
            tris.iter()
                .all(|t| signed_area_2(&t.map(|k| polygon[k])) > 0.0)
        );
    }
}
