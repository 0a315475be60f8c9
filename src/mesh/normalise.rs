//! Turning an imported mesh into a canonical one: clean-up (degenerate triangles, unused
//! vertices, missing normals), the source's axis convention, real-world scale and centring.
//!
//! Imported meshes arrive in their file's axes and units. [`AxisConvention`] names which
//! source axis is up and which one the front faces; [`AxisConvention::canonical_from_source`]
//! is the proper rotation that takes them to synth's +y up, front towards +z. The scale comes
//! from a known size (a catalog or sidecar entry, [`KnownSize`]), a size prior
//! ([`SizePrior`]) or the file's own unit ([`ScaleTarget::File`]); [`normalise`] applies the
//! rotation, then the scale, then centres the mesh on its 3D box. A scale that would make the
//! model's largest extent smaller than 1 mm or any extent larger than 1 km
//! ([`MIN_EXTENT_M`], [`MAX_EXTENT_M`]) is refused before the mesh is touched by it.

use std::fmt;
use std::str::FromStr;

use nalgebra::{Matrix3, Vector3};

use super::Mesh;

/// Normals of faces meeting at a vertex are averaged only when they are closer than this
/// angle; sharper edges keep one normal per side (hard edges on CAD models stay hard).
pub const CREASE_ANGLE_RAD: f64 = std::f64::consts::FRAC_PI_3;

/// A triangle whose area is below this fraction of the squared box diagonal is degenerate.
pub const DEGENERATE_AREA_RATIO: f64 = 1e-14;

/// Catalog sizes whose per-axis scale factors differ by more than this ratio are reported:
/// the model is stretched to them, which changes its proportions.
pub const ANISOTROPY_WARNING_RATIO: f64 = 1.05;

/// The smallest largest-extent a normalised model may have, metres (1 mm): anything smaller
/// is a unit mistake (`--scale-from file` on a file in the wrong unit), not an object.
pub const MIN_EXTENT_M: f64 = 1e-3;

/// The largest extent a normalised model may have along any axis, metres (1 km).
pub const MAX_EXTENT_M: f64 = 1e3;

/// One signed coordinate axis of a model file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Axis {
    /// +x.
    PosX,
    /// -x.
    NegX,
    /// +y.
    PosY,
    /// -y.
    NegY,
    /// +z.
    PosZ,
    /// -z.
    NegZ,
}

impl Axis {
    /// The unit vector.
    pub fn vector(self) -> Vector3<f64> {
        match self {
            Axis::PosX => Vector3::x(),
            Axis::NegX => -Vector3::x(),
            Axis::PosY => Vector3::y(),
            Axis::NegY => -Vector3::y(),
            Axis::PosZ => Vector3::z(),
            Axis::NegZ => -Vector3::z(),
        }
    }

    /// 0, 1 or 2 for x, y or z, whatever the sign.
    pub fn index(self) -> usize {
        match self {
            Axis::PosX | Axis::NegX => 0,
            Axis::PosY | Axis::NegY => 1,
            Axis::PosZ | Axis::NegZ => 2,
        }
    }

    /// The written form: `+x`, `-z`, ...
    pub fn as_str(self) -> &'static str {
        match self {
            Axis::PosX => "+x",
            Axis::NegX => "-x",
            Axis::PosY => "+y",
            Axis::NegY => "-y",
            Axis::PosZ => "+z",
            Axis::NegZ => "-z",
        }
    }
}

impl fmt::Display for Axis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Axis {
    type Err = NormaliseError;

    /// `+x`, `-x`, `x` (= `+x`), ... in either case.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "+x" | "x" => Ok(Axis::PosX),
            "-x" => Ok(Axis::NegX),
            "+y" | "y" => Ok(Axis::PosY),
            "-y" => Ok(Axis::NegY),
            "+z" | "z" => Ok(Axis::PosZ),
            "-z" => Ok(Axis::NegZ),
            _ => Err(NormaliseError::UnknownAxis { text: s.to_owned() }),
        }
    }
}

impl serde::Serialize for Axis {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.as_str())
    }
}

impl<'de> serde::Deserialize<'de> for Axis {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let text = String::deserialize(deserializer)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

/// Which axes of a model file point up and towards the model's front.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AxisConvention {
    /// The file's up axis.
    pub up: Axis,
    /// The file's front axis: the direction the front of the object faces.
    pub front: Axis,
}

impl Default for AxisConvention {
    /// synth's and glTF's own convention: +y up, front towards +z.
    fn default() -> Self {
        Self::CANONICAL
    }
}

impl AxisConvention {
    /// synth's canonical frame, also glTF's and Sweet Home 3D's: +y up, front towards +z.
    pub const CANONICAL: Self = Self {
        up: Axis::PosY,
        front: Axis::PosZ,
    };
    /// ShapeNet (core v2): +y up, front towards -z.
    pub const SHAPENET: Self = Self {
        up: Axis::PosY,
        front: Axis::NegZ,
    };
    /// Z-up tools (Blender, 3ds Max exports without axis conversion): +z up, front towards -y.
    pub const Z_UP: Self = Self {
        up: Axis::PosZ,
        front: Axis::NegY,
    };

    /// The proper rotation `canonical_from_source`: it maps `up` to +y and `front` to +z.
    /// Its rows are `up x front`, `up` and `front` in source coordinates.
    pub fn canonical_from_source(&self) -> Result<Matrix3<f64>, NormaliseError> {
        if self.up.index() == self.front.index() {
            return Err(NormaliseError::ParallelAxes {
                up: self.up,
                front: self.front,
            });
        }
        let up = self.up.vector();
        let front = self.front.vector();
        let right = up.cross(&front);
        Ok(Matrix3::from_rows(&[
            right.transpose(),
            up.transpose(),
            front.transpose(),
        ]))
    }
}

impl fmt::Display for AxisConvention {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "up {}, front {}", self.up, self.front)
    }
}

/// Real-world dimensions known for a model, along the canonical axes: width (x), height (y)
/// and depth (z), in metres. Any of them may be unknown.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct KnownSize {
    /// `(dx, dy, dz)` in metres; `None` where not known.
    pub dims_m: [Option<f64>; 3],
}

/// A range of plausible real-world sizes for a category, in metres.
///
/// The model keeps its proportions: one uniform scale factor is chosen, the one closest to
/// the file's own units (times `unit_m`) that brings every dimension into its range. Where no
/// factor fits all three, the height (y) range alone decides.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SizePrior {
    /// Smallest `(dx, dy, dz)`, metres.
    pub min_m: [f64; 3],
    /// Largest `(dx, dy, dz)`, metres.
    pub max_m: [f64; 3],
}

impl SizePrior {
    /// The uniform scale factor for a model whose dimensions in metres (after the file's unit)
    /// are `dims_m`; 1 where they already fit.
    pub fn scale_for(&self, dims_m: [f64; 3]) -> f64 {
        let interval = |a: usize| (self.min_m[a] / dims_m[a], self.max_m[a] / dims_m[a]);
        let mut low = f64::NEG_INFINITY;
        let mut high = f64::INFINITY;
        for a in 0..3 {
            let (l, h) = interval(a);
            low = low.max(l);
            high = high.min(h);
        }
        if low > high {
            (low, high) = interval(1);
        }
        1.0_f64.clamp(low, high)
    }
}

/// Where a model's real-world scale comes from.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum ScaleTarget {
    /// Stretch to known dimensions: each known axis independently when all three are known,
    /// else one uniform factor, the mean of the known axes' factors.
    Known(KnownSize),
    /// Uniform scale into a size prior, starting from the file's units times `unit_m`.
    Prior {
        /// The prior.
        prior: SizePrior,
        /// Metres per file unit.
        unit_m: f64,
    },
    /// The file's own units: metres per file unit.
    File {
        /// Metres per file unit.
        unit_m: f64,
    },
}

/// What [`normalise`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct Normalised {
    /// Scale factors applied along the canonical x, y and z axes (metres per file unit).
    pub scale: [f64; 3],
    /// Box dimensions after normalisation, metres.
    pub extents_m: [f64; 3],
    /// Things worth telling the user (stretched proportions).
    pub warnings: Vec<String>,
}

/// Why a mesh cannot be normalised.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum NormaliseError {
    /// An axis name is not one of `+x -x +y -y +z -z`.
    #[error("unknown axis {text:?} (expected one of +x -x +y -y +z -z)")]
    UnknownAxis {
        /// The text given.
        text: String,
    },
    /// Up and front lie on the same axis.
    #[error("up ({up}) and front ({front}) must be different axes")]
    ParallelAxes {
        /// The up axis.
        up: Axis,
        /// The front axis.
        front: Axis,
    },
    /// The mesh has no extent along some axis, so it has no 3D box to scale.
    #[error("the mesh has no extent along {axis} (extents {dims:?} in file units)")]
    ZeroExtent {
        /// "x", "y" or "z" (canonical axes).
        axis: &'static str,
        /// The box dimensions.
        dims: [f64; 3],
    },
    /// A size, unit or prior bound is zero, negative or not finite.
    #[error("{what} must be positive and finite (got {value})")]
    NonPositive {
        /// Which value.
        what: &'static str,
        /// The value.
        value: f64,
    },
    /// A known size names no dimension at all.
    #[error("the known size gives no dimension")]
    NoDimension,
    /// The scale makes the model implausibly large or small (see [`MIN_EXTENT_M`] and
    /// [`MAX_EXTENT_M`]).
    #[error(
        "scaled to {} x {} x {} m, outside the accepted sizes (largest extent at least {MIN_EXTENT_M} m, none above {MAX_EXTENT_M} m); check the unit or the catalog size",
        extents_m[0], extents_m[1], extents_m[2]
    )]
    ImplausibleSize {
        /// The extents the scale would give, metres.
        extents_m: [f64; 3],
    },
}

const AXIS_NAMES: [&str; 3] = ["x", "y", "z"];

fn positive(what: &'static str, value: f64) -> Result<f64, NormaliseError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(NormaliseError::NonPositive { what, value })
    }
}

/// The per-axis scale factors that `target` asks for, given the box dimensions in file units
/// along the canonical axes.
pub fn scale_factors(
    target: &ScaleTarget,
    dims_file: [f64; 3],
) -> Result<([f64; 3], Vec<String>), NormaliseError> {
    for (a, &d) in dims_file.iter().enumerate() {
        if !(d.is_finite() && d > 0.0) {
            return Err(NormaliseError::ZeroExtent {
                axis: AXIS_NAMES[a],
                dims: dims_file,
            });
        }
    }
    let mut warnings = Vec::new();
    let scale = match *target {
        ScaleTarget::File { unit_m } => [positive("unit_m", unit_m)?; 3],
        ScaleTarget::Prior { prior, unit_m } => {
            let unit_m = positive("unit_m", unit_m)?;
            for a in 0..3 {
                positive("size prior minimum", prior.min_m[a])?;
                positive("size prior maximum", prior.max_m[a])?;
            }
            let dims_m = dims_file.map(|d| d * unit_m);
            [unit_m * prior.scale_for(dims_m); 3]
        }
        ScaleTarget::Known(size) => {
            let mut factors = [None; 3];
            for a in 0..3 {
                if let Some(d) = size.dims_m[a] {
                    factors[a] = Some(positive("known size", d)? / dims_file[a]);
                }
            }
            let known: Vec<f64> = factors.iter().flatten().copied().collect();
            if known.is_empty() {
                return Err(NormaliseError::NoDimension);
            }
            if known.len() == 3 {
                let low = known.iter().copied().fold(f64::INFINITY, f64::min);
                let high = known.iter().copied().fold(0.0, f64::max);
                if high / low > ANISOTROPY_WARNING_RATIO {
                    warnings.push(format!(
                        "the known size stretches the model unevenly: scale x {:.4}, y {:.4}, z {:.4}",
                        known[0], known[1], known[2]
                    ));
                }
                [known[0], known[1], known[2]]
            } else {
                [known.iter().sum::<f64>() / known.len() as f64; 3]
            }
        }
    };
    Ok((scale, warnings))
}

/// Rotates `mesh` from the source axes into the canonical frame, scales it as `target` says
/// and centres it on its 3D box. Normals follow (inverse-transpose for uneven scales).
pub fn normalise(
    mesh: &mut Mesh,
    axes: AxisConvention,
    target: &ScaleTarget,
) -> Result<Normalised, NormaliseError> {
    let rotation = axes.canonical_from_source()?;
    transform(mesh, &rotation);
    let dims = mesh.dims();
    let (scale, warnings) = scale_factors(target, [dims.x, dims.y, dims.z])?;
    let extents_m = [dims.x * scale[0], dims.y * scale[1], dims.z * scale[2]];
    let largest = extents_m.iter().copied().fold(0.0, f64::max);
    if !(MIN_EXTENT_M..=MAX_EXTENT_M).contains(&largest) {
        return Err(NormaliseError::ImplausibleSize { extents_m });
    }
    let linear = Matrix3::from_diagonal(&Vector3::from(scale));
    transform(mesh, &linear);
    mesh.centre_on_box();
    let extents = mesh.dims();
    Ok(Normalised {
        scale,
        extents_m: [extents.x, extents.y, extents.z],
        warnings,
    })
}

/// Applies a linear map to positions (and, by its inverse transpose, to normals), flipping
/// the winding where it mirrors.
pub fn transform(mesh: &mut Mesh, linear: &Matrix3<f64>) {
    let normal_map = linear
        .try_inverse()
        .map(|m| m.transpose())
        .unwrap_or(*linear);
    for p in &mut mesh.positions {
        let q = linear * to_f64(*p);
        *p = to_f32(q);
    }
    for n in &mut mesh.normals {
        let m = normal_map * to_f64(*n);
        let length = m.norm();
        if length > 0.0 {
            *n = to_f32(m / length);
        }
    }
    if linear.determinant() < 0.0 {
        for t in &mut mesh.triangles {
            t.swap(1, 2);
        }
    }
}

fn to_f64(p: [f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

fn to_f32(p: Vector3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// The (unnormalised) face normal of a triangle: twice its area, outwards by the winding.
fn face_normal(mesh: &Mesh, t: &[u32; 3]) -> Vector3<f64> {
    let [a, b, c] = t.map(|i| to_f64(mesh.positions[i as usize]));
    (b - a).cross(&(c - a))
}

/// Removes triangles of (near) zero area and returns how many it removed. A triangle is
/// degenerate when twice its area is at most [`DEGENERATE_AREA_RATIO`] times the squared box
/// diagonal, or when two of its corners are the same vertex. Indices must be in range.
pub fn drop_degenerate_triangles(mesh: &mut Mesh) -> usize {
    let diagonal_sq = mesh.dims().norm_squared();
    let threshold = DEGENERATE_AREA_RATIO * diagonal_sq;
    let before = mesh.triangles.len();
    let keep: Vec<bool> = mesh
        .triangles
        .iter()
        .map(|t| {
            t[0] != t[1] && t[1] != t[2] && t[0] != t[2] && face_normal(mesh, t).norm() > threshold
        })
        .collect();
    let mut k = keep.iter();
    mesh.triangles.retain(|_| *k.next().unwrap_or(&false));
    let mut k = keep.iter();
    mesh.triangle_materials
        .retain(|_| *k.next().unwrap_or(&false));
    before - mesh.triangles.len()
}

/// Removes vertices no triangle uses, renumbering the triangles.
pub fn drop_unused_vertices(mesh: &mut Mesh) {
    let mut new_index = vec![u32::MAX; mesh.positions.len()];
    let mut order = Vec::new();
    for t in &mut mesh.triangles {
        for i in t.iter_mut() {
            let slot = &mut new_index[*i as usize];
            if *slot == u32::MAX {
                *slot = order.len() as u32;
                order.push(*i as usize);
            }
            *i = *slot;
        }
    }
    if order.len() == mesh.positions.len() && order.iter().enumerate().all(|(k, &i)| k == i) {
        return;
    }
    mesh.positions = order.iter().map(|&i| mesh.positions[i]).collect();
    if mesh.normals.len() == new_index.len() {
        mesh.normals = order.iter().map(|&i| mesh.normals[i]).collect();
    }
    if mesh.uvs.len() == new_index.len() {
        mesh.uvs = order.iter().map(|&i| mesh.uvs[i]).collect();
    }
}

/// Whether every vertex has a finite normal of unit length (to 1e-3).
pub fn has_usable_normals(mesh: &Mesh) -> bool {
    mesh.normals.len() == mesh.positions.len()
        && mesh.normals.iter().all(|n| {
            let length = to_f64(*n).norm();
            length.is_finite() && (length - 1.0).abs() < 1e-3
        })
}

/// Vertices with at most this many incident triangles get the exact crease rule of
/// [`compute_normals`] (quadratic in the count); busier ones (a cone's apex, the hub of a
/// fan-triangulated polygon) a linear-time one.
pub const EXACT_NORMALS_MAX_TRIANGLES: usize = 64;

/// Slack of the single-group test of [`compute_normals`], radians: far above f64 rounding of
/// the dot products, far below any crease that matters.
const SINGLE_GROUP_MARGIN_RAD: f64 = 1e-6;

/// Replaces the normals by area-weighted averages of the face normals around each vertex,
/// averaging only faces within [`CREASE_ANGLE_RAD`] of each other: a vertex on a hard edge is
/// split, one copy per side. Triangles must be non-degenerate.
///
/// At a vertex with more than [`EXACT_NORMALS_MAX_TRIANGLES`] triangles the faces are
/// grouped instead of compared pairwise, so the time is linear in the triangles: when every
/// face lies within half the crease angle of their mean direction (all pairs within the
/// crease, as on the flat hub of a polygon fan), the result is the exact rule's, summed in
/// the same order; otherwise each face joins the first group whose first face lies within
/// half the crease angle (the groups' first faces are that far apart, so there are a bounded
/// number), and gets its group's sum.
pub fn compute_normals(mesh: &mut Mesh) {
    let faces: Vec<Vector3<f64>> = mesh
        .triangles
        .iter()
        .map(|t| face_normal(mesh, t))
        .collect();
    let mut incident: Vec<Vec<usize>> = vec![Vec::new(); mesh.positions.len()];
    for (f, t) in mesh.triangles.iter().enumerate() {
        for &i in t {
            incident[i as usize].push(f);
        }
    }
    let cos_crease = CREASE_ANGLE_RAD.cos();
    let unit: Vec<Vector3<f64>> = faces
        .iter()
        .map(|n| n.try_normalize(0.0).unwrap_or_else(Vector3::y))
        .collect();
    // The sum of face normals each corner at a busy vertex gets, by `3 * face + corner`.
    let grouped = grouped_corner_sums(mesh, &incident, &faces, &unit);

    let old_positions = std::mem::take(&mut mesh.positions);
    let old_uvs = std::mem::take(&mut mesh.uvs);
    mesh.normals.clear();
    // For each old vertex, the new vertices made from it with their normals.
    let mut split: Vec<Vec<(u32, Vector3<f64>)>> = vec![Vec::new(); old_positions.len()];
    for f in 0..mesh.triangles.len() {
        for corner in 0..3 {
            let v = mesh.triangles[f][corner] as usize;
            let sum = match grouped.get(&(3 * f + corner)) {
                Some(sum) => *sum,
                None => {
                    let mut sum = Vector3::zeros();
                    for &g in &incident[v] {
                        if unit[f].dot(&unit[g]) >= cos_crease {
                            sum += faces[g];
                        }
                    }
                    sum
                }
            };
            let normal = sum.try_normalize(0.0).unwrap_or(unit[f]);
            let existing = split[v]
                .iter()
                .find(|(_, n)| (n - normal).norm() < 1e-6)
                .map(|(i, _)| *i);
            let index = match existing {
                Some(i) => i,
                None => {
                    let i = mesh.positions.len() as u32;
                    mesh.positions.push(old_positions[v]);
                    mesh.normals.push(to_f32(normal));
                    if !old_uvs.is_empty() {
                        mesh.uvs.push(old_uvs[v]);
                    }
                    split[v].push((i, normal));
                    i
                }
            };
            mesh.triangles[f][corner] = index;
        }
    }
}

/// The face-normal sums of the corners at vertices with more than
/// [`EXACT_NORMALS_MAX_TRIANGLES`] triangles (see [`compute_normals`]), keyed by
/// `3 * face + corner`.
fn grouped_corner_sums(
    mesh: &Mesh,
    incident: &[Vec<usize>],
    faces: &[Vector3<f64>],
    unit: &[Vector3<f64>],
) -> std::collections::HashMap<usize, Vector3<f64>> {
    let cos_half = (CREASE_ANGLE_RAD / 2.0 - SINGLE_GROUP_MARGIN_RAD).cos();
    let mut out = std::collections::HashMap::new();
    for (v, around) in incident.iter().enumerate() {
        if around.len() <= EXACT_NORMALS_MAX_TRIANGLES {
            continue;
        }
        let corner_of = |g: usize| {
            let t = mesh.triangles[g];
            3 * g + t.iter().position(|&i| i as usize == v).unwrap_or(0)
        };
        let mean = around
            .iter()
            .fold(Vector3::zeros(), |acc, &g| acc + unit[g])
            .try_normalize(0.0);
        if let Some(mean) = mean
            && around.iter().all(|&g| unit[g].dot(&mean) >= cos_half)
        {
            let mut sum = Vector3::zeros();
            for &g in around {
                sum += faces[g];
            }
            out.extend(around.iter().map(|&g| (corner_of(g), sum)));
            continue;
        }
        // (first face's unit normal, sum of the group's face normals)
        let mut groups: Vec<(Vector3<f64>, Vector3<f64>)> = Vec::new();
        let mut group_of = Vec::with_capacity(around.len());
        for &g in around {
            let k = match groups
                .iter()
                .position(|(first, _)| first.dot(&unit[g]) >= cos_half)
            {
                Some(k) => k,
                None => {
                    groups.push((unit[g], Vector3::zeros()));
                    groups.len() - 1
                }
            };
            groups[k].1 += faces[g];
            group_of.push(k);
        }
        out.extend(
            around
                .iter()
                .zip(&group_of)
                .map(|(&g, &k)| (corner_of(g), groups[k].1)),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Material;

    /// Largest allowed position or size error, metres.
    const TOLERANCE_M: f64 = 1e-6;

    /// An axis-aligned box `[0, d]` with shared corners (8 vertices), no normals.
    fn shared_box(d: [f32; 3]) -> Mesh {
        let positions = (0..8)
            .map(|k| {
                [
                    if k & 1 != 0 { d[0] } else { 0.0 },
                    if k & 2 != 0 { d[1] } else { 0.0 },
                    if k & 4 != 0 { d[2] } else { 0.0 },
                ]
            })
            .collect();
        let quads = [
            [0, 2, 3, 1], // -z
            [4, 5, 7, 6], // +z
            [0, 1, 5, 4], // -y
            [2, 6, 7, 3], // +y
            [0, 4, 6, 2], // -x
            [1, 3, 7, 5], // +x
        ];
        let triangles: Vec<[u32; 3]> = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        Mesh {
            positions,
            normals: Vec::new(),
            uvs: Vec::new(),
            triangle_materials: vec![0; triangles.len()],
            triangles,
            materials: vec![Material {
                name: "m".into(),
                base_color: [0.5; 3],
                ..Default::default()
            }],
        }
    }

    /// The rule of [`compute_normals`] applied pairwise at every vertex, whatever its triangle
    /// count: the reference the fast paths must equal, byte for byte, on ordinary meshes.
    fn reference_normals(mesh: &mut Mesh) {
        let faces: Vec<Vector3<f64>> = mesh
            .triangles
            .iter()
            .map(|t| face_normal(mesh, t))
            .collect();
        let mut incident: Vec<Vec<usize>> = vec![Vec::new(); mesh.positions.len()];
        for (f, t) in mesh.triangles.iter().enumerate() {
            for &i in t {
                incident[i as usize].push(f);
            }
        }
        let cos_crease = CREASE_ANGLE_RAD.cos();
        let unit: Vec<Vector3<f64>> = faces
            .iter()
            .map(|n| n.try_normalize(0.0).unwrap_or_else(Vector3::y))
            .collect();
        let old_positions = std::mem::take(&mut mesh.positions);
        let old_uvs = std::mem::take(&mut mesh.uvs);
        mesh.normals.clear();
        let mut split: Vec<Vec<(u32, Vector3<f64>)>> = vec![Vec::new(); old_positions.len()];
        for f in 0..mesh.triangles.len() {
            for corner in 0..3 {
                let v = mesh.triangles[f][corner] as usize;
                let mut sum = Vector3::zeros();
                for &g in &incident[v] {
                    if unit[f].dot(&unit[g]) >= cos_crease {
                        sum += faces[g];
                    }
                }
                let normal = sum.try_normalize(0.0).unwrap_or(unit[f]);
                let existing = split[v]
                    .iter()
                    .find(|(_, n)| (n - normal).norm() < 1e-6)
                    .map(|(i, _)| *i);
                let index = match existing {
                    Some(i) => i,
                    None => {
                        let i = mesh.positions.len() as u32;
                        mesh.positions.push(old_positions[v]);
                        mesh.normals.push(to_f32(normal));
                        if !old_uvs.is_empty() {
                            mesh.uvs.push(old_uvs[v]);
                        }
                        split[v].push((i, normal));
                        i
                    }
                };
                mesh.triangles[f][corner] = index;
            }
        }
    }

    /// A cone: `segments` triangles around the apex (one vertex), a fan base around its centre,
    /// radius 1 and height `height`, the rim jittered so that no two faces are alike.
    fn cone(segments: usize, height: f32) -> Mesh {
        let mut positions = vec![[0.0, height, 0.0], [0.0, 0.0, 0.0]];
        for k in 0..segments {
            let a = k as f32 / segments as f32 * std::f32::consts::TAU;
            let r = 1.0 + 0.01 * ((k * 7919) % 13) as f32 / 13.0;
            positions.push([r * a.cos(), 0.0, -r * a.sin()]);
        }
        let mut triangles = Vec::new();
        for k in 0..segments {
            let (a, b) = (2 + k as u32, 2 + ((k + 1) % segments) as u32);
            triangles.push([0, a, b]);
            triangles.push([1, b, a]);
        }
        let mut mesh = shared_box([1.0; 3]);
        mesh.triangle_materials = vec![0; triangles.len()];
        mesh.positions = positions;
        mesh.triangles = triangles;
        mesh
    }

    /// A UV sphere of `rings x segments` with jittered radii (but round rings next to the
    /// poles); its poles touch `segments` triangles each.
    fn sphere(rings: usize, segments: usize) -> Mesh {
        let mut positions = vec![[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]];
        for r in 1..rings {
            let polar = r as f32 / rings as f32 * std::f32::consts::PI;
            for k in 0..segments {
                let a = k as f32 / segments as f32 * std::f32::consts::TAU;
                // The rings next to the poles stay round, so that each pole's faces lie
                // within a few degrees of one another.
                let jitter = if r == 1 || r == rings - 1 { 0.0 } else { 0.02 };
                let radius = 1.0 + jitter * (((r * 31 + k * 17) % 11) as f32 / 11.0);
                positions.push([
                    radius * polar.sin() * a.cos(),
                    radius * polar.cos(),
                    -radius * polar.sin() * a.sin(),
                ]);
            }
        }
        let at = |r: usize, k: usize| (2 + (r - 1) * segments + k % segments) as u32;
        let mut triangles = Vec::new();
        for k in 0..segments {
            triangles.push([0, at(1, k), at(1, k + 1)]);
            triangles.push([1, at(rings - 1, k + 1), at(rings - 1, k)]);
            for r in 1..rings - 1 {
                triangles.push([at(r, k), at(r + 1, k), at(r + 1, k + 1)]);
                triangles.push([at(r, k), at(r + 1, k + 1), at(r, k + 1)]);
            }
        }
        let mut mesh = shared_box([1.0; 3]);
        mesh.triangle_materials = vec![0; triangles.len()];
        mesh.positions = positions;
        mesh.triangles = triangles;
        mesh
    }

    #[test]
    fn normals_are_the_pairwise_rules_bytes_on_ordinary_and_flat_hubbed_meshes() {
        // Boxes (hard edges), a sphere whose poles take the single-group path (200 triangles
        // each, all within a degree of the pole), cones with few and with many triangles at a
        // flat apex, and a cone whose apex has a crease all round (under the exact limit).
        let meshes = [
            shared_box([1.0, 2.0, 3.0]),
            sphere(40, 200),
            cone(40, 0.3),
            cone(500, 0.01),
            cone(EXACT_NORMALS_MAX_TRIANGLES, 3.0),
        ];
        for (k, mesh) in meshes.into_iter().enumerate() {
            let mut fast = mesh.clone();
            let mut reference = mesh;
            compute_normals(&mut fast);
            reference_normals(&mut reference);
            let first = fast
                .triangles
                .iter()
                .zip(&reference.triangles)
                .position(|(a, b)| a != b);
            assert_eq!(first, None, "mesh {k}: first differing triangle");
            let bits = |m: &Mesh| -> Vec<[u32; 3]> {
                m.normals.iter().map(|n| n.map(f32::to_bits)).collect()
            };
            assert_eq!(bits(&fast), bits(&reference), "mesh {k}");
            assert_eq!(fast.positions, reference.positions, "mesh {k}");
        }
    }

    #[test]
    fn a_busy_apex_with_creases_all_round_gets_normals_within_the_crease_of_its_faces() {
        let mut mesh = cone(5_000, 3.0);
        let faces: Vec<Vector3<f64>> = mesh
            .triangles
            .iter()
            .map(|t| face_normal(&mesh, t).normalize())
            .collect();
        compute_normals(&mut mesh);
        for (f, t) in mesh.triangles.iter().enumerate() {
            for &i in t {
                let n = to_f64(mesh.normals[i as usize]);
                assert!((n.norm() - 1.0).abs() < 1e-6);
                assert!(
                    n.dot(&faces[f]) >= CREASE_ANGLE_RAD.cos() - 1e-9,
                    "face {f}: normal {n:?} is more than the crease angle from {:?}",
                    faces[f]
                );
            }
        }
    }

    #[test]
    fn every_axis_convention_gives_a_proper_rotation_taking_up_and_front_home() {
        let axes = [
            Axis::PosX,
            Axis::NegX,
            Axis::PosY,
            Axis::NegY,
            Axis::PosZ,
            Axis::NegZ,
        ];
        for up in axes {
            for front in axes {
                let convention = AxisConvention { up, front };
                let Ok(r) = convention.canonical_from_source() else {
                    assert_eq!(up.index(), front.index());
                    continue;
                };
                assert!((r.determinant() - 1.0).abs() < 1e-12);
                assert!((r * up.vector() - Vector3::y()).norm() < 1e-12);
                assert!((r * front.vector() - Vector3::z()).norm() < 1e-12);
            }
        }
        assert!(
            AxisConvention::CANONICAL
                .canonical_from_source()
                .expect("valid")
                .is_identity(0.0)
        );
    }

    #[test]
    fn axes_parse_and_print_back() {
        for text in ["+x", "-x", "+y", "-y", "+z", "-z"] {
            let axis: Axis = text.parse().expect("valid axis");
            assert_eq!(axis.to_string(), text);
        }
        assert_eq!("Y".parse::<Axis>().expect("valid"), Axis::PosY);
        assert!("up".parse::<Axis>().is_err());
    }

    #[test]
    fn known_size_stretches_each_axis_and_centres() {
        let mut mesh = shared_box([2.0, 4.0, 8.0]);
        let target = ScaleTarget::Known(KnownSize {
            dims_m: [Some(0.5), Some(1.0), Some(1.0)],
        });
        let result = normalise(&mut mesh, AxisConvention::CANONICAL, &target).expect("valid");
        for (got, want) in result.extents_m.iter().zip([0.5, 1.0, 1.0]) {
            assert!((got - want).abs() < TOLERANCE_M);
        }
        let (min, max) = mesh.aabb();
        assert!((min + max).norm() < TOLERANCE_M);
        assert_eq!(result.warnings.len(), 1, "uneven stretch is reported");
    }

    #[test]
    fn a_single_known_height_scales_uniformly() {
        let mut mesh = shared_box([2.0, 4.0, 8.0]);
        let target = ScaleTarget::Known(KnownSize {
            dims_m: [None, Some(1.0), None],
        });
        let result = normalise(&mut mesh, AxisConvention::CANONICAL, &target).expect("valid");
        assert_eq!(result.scale, [0.25; 3]);
        assert!((result.extents_m[2] - 2.0).abs() < TOLERANCE_M);
    }

    #[test]
    fn z_up_files_come_out_y_up() {
        // 1 wide (x), 2 deep (y, front at -y), 3 tall (z).
        let mut mesh = shared_box([1.0, 2.0, 3.0]);
        let result = normalise(
            &mut mesh,
            AxisConvention::Z_UP,
            &ScaleTarget::File { unit_m: 1.0 },
        )
        .expect("valid");
        let want = [1.0, 3.0, 2.0];
        for (got, want) in result.extents_m.iter().zip(want) {
            assert!((got - want).abs() < TOLERANCE_M);
        }
    }

    #[test]
    fn priors_keep_fitting_units_and_rescale_others() {
        let prior = SizePrior {
            min_m: [0.4, 0.7, 0.4],
            max_m: [0.8, 1.1, 0.9],
        };
        assert_eq!(prior.scale_for([0.5, 0.9, 0.5]), 1.0);
        // Centimetres: 50 x 90 x 50 gets the factor closest to 1 that fits every axis, the
        // one that puts the height at the top of its range.
        let s = prior.scale_for([50.0, 90.0, 50.0]);
        assert!((s - 1.1 / 90.0).abs() < 1e-12, "{s}");
        // No factor fits all three axes: the height decides.
        let s = prior.scale_for([10.0, 1.0, 1.0]);
        assert!((s - 1.0).abs() < 1e-12);
    }

    #[test]
    fn mirrored_sources_keep_outward_winding() {
        let mut mesh = shared_box([1.0, 1.0, 1.0]);
        compute_normals(&mut mesh);
        transform(
            &mut mesh,
            &Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0)),
        );
        for t in &mesh.triangles {
            let face = face_normal(&mesh, t);
            let vertex = to_f64(mesh.normals[t[0] as usize]);
            assert!(face.dot(&vertex) > 0.0, "winding agrees with the normals");
        }
    }

    #[test]
    fn computed_normals_keep_box_edges_hard() {
        let mut mesh = shared_box([1.0, 2.0, 3.0]);
        compute_normals(&mut mesh);
        assert_eq!(mesh.positions.len(), 24, "each corner split three ways");
        assert!(has_usable_normals(&mesh));
        for t in &mesh.triangles {
            let face = face_normal(&mesh, t).normalize();
            for &i in t {
                assert!((to_f64(mesh.normals[i as usize]) - face).norm() < 1e-6);
            }
        }
        mesh.validate().expect("valid mesh");
    }

    #[test]
    fn degenerate_triangles_and_unused_vertices_go() {
        let mut mesh = shared_box([1.0, 1.0, 1.0]);
        mesh.positions.push([0.5, 0.5, 0.5]);
        mesh.triangles.push([0, 0, 1]);
        mesh.triangles.push([0, 1, 1]);
        mesh.triangle_materials.extend([0, 0]);
        assert_eq!(drop_degenerate_triangles(&mut mesh), 2);
        drop_unused_vertices(&mut mesh);
        assert_eq!(mesh.positions.len(), 8);
        assert_eq!(mesh.triangles.len(), 12);
    }

    #[test]
    fn zero_extent_is_an_error() {
        let mut mesh = shared_box([1.0, 0.0, 1.0]);
        let err = normalise(
            &mut mesh,
            AxisConvention::CANONICAL,
            &ScaleTarget::File { unit_m: 1.0 },
        )
        .expect_err("flat");
        assert!(matches!(err, NormaliseError::ZeroExtent { axis: "y", .. }));
    }
}
