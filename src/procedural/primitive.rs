//! Primitive clutter: boxes, cylinders and spheres of one colour, the shapes `[distractors]`
//! places around the targets. Like the families, a primitive is a pure function of its shape,
//! its seed and the size range it is drawn from, in the canonical object frame (centred on its
//! 3D box, +y up), metres. [`DistractorModel`] names any distractor's model: procedural,
//! primitive, or one of the run's distractor model files.

use super::palette;
use super::params::Sampler;
use super::parts::{ModelBuilder, cuboid, ellipsoid, lathe};
use crate::category::Category;
use crate::mesh::Mesh;
use crate::seed::{Stream, derive_seed};

/// The `source` recorded for primitive distractors in annotations.
pub const SOURCE: &str = "primitive";

/// Segments around the axis of cylinders and spheres.
const SEGMENTS: usize = 32;

/// The shortest side of a box or a cylinder, as a fraction of its longest.
const MIN_ASPECT: f64 = 0.3;

/// A primitive's shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PrimitiveShape {
    /// A box with flat faces.
    Box,
    /// An upright cylinder (axis +y) with flat caps.
    Cylinder,
    /// A sphere.
    Sphere,
}

impl PrimitiveShape {
    /// Every shape, in the order distractors draw them.
    pub const ALL: [PrimitiveShape; 3] = [Self::Box, Self::Cylinder, Self::Sphere];

    /// The shape's name, the prefix of its model ids (`box-0003`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Box => "box",
            Self::Cylinder => "cylinder",
            Self::Sphere => "sphere",
        }
    }

    /// The shape named `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    fn key(self) -> u64 {
        match self {
            Self::Box => 1,
            Self::Cylinder => 2,
            Self::Sphere => 3,
        }
    }
}

/// The id of primitive `index` of `shape`'s pool, e.g. `box-0003`.
pub fn primitive_id(shape: PrimitiveShape, index: u64) -> String {
    format!("{}-{index:04}", shape.name())
}

/// Primitive `index` of `shape`'s pool for a run with seed `run_seed`, its longest side drawn
/// uniformly from `size_m` (`[min, max]`, metres): boxes and cylinders draw their other sides
/// as fractions in `[MIN_ASPECT, 1]` of it; the colour is one of the families' swatches.
pub fn primitive_model(shape: PrimitiveShape, run_seed: u64, index: u64, size_m: [f64; 2]) -> Mesh {
    let seed = derive_seed(
        run_seed,
        Stream::ModelPool,
        &[0x5052_494d, shape.key(), index],
    );
    let mut s = Sampler::new(seed);
    let longest_m = s.between(size_m[0], size_m[1]);
    let mut aspect = || s.between(MIN_ASPECT, 1.0);
    let (a, b) = (aspect(), aspect());
    let colour = match s.count("palette", 0, 2) {
        0 => palette::draw(&mut s, &palette::WOODS),
        1 => palette::draw(&mut s, &palette::METALS),
        _ => palette::draw(&mut s, &palette::FABRICS),
    };
    let half = longest_m / 2.0;
    let shape_mesh = match shape {
        PrimitiveShape::Box => {
            // The longest side is one of the three at random.
            let mut halves = [half, half * a, half * b];
            halves.rotate_left(s.count("axis", 0, 2));
            cuboid(nalgebra::Vector3::from(halves))
        }
        PrimitiveShape::Cylinder => {
            let (radius_m, height_m) = if s.chance(0.5) {
                (half, longest_m * a)
            } else {
                (half * a, longest_m)
            };
            lathe(
                &[
                    [0.0, -height_m / 2.0],
                    [radius_m, -height_m / 2.0],
                    [radius_m, height_m / 2.0],
                    [0.0, height_m / 2.0],
                ],
                SEGMENTS,
                false,
            )
        }
        PrimitiveShape::Sphere => ellipsoid(nalgebra::Vector3::repeat(half), SEGMENTS),
    };
    let mut builder = ModelBuilder::new();
    builder.add_part(shape.name(), &shape_mesh, colour);
    builder.finish().0
}

/// The `source` recorded for distractors from model files in annotations.
pub const FILE_SOURCE: &str = "file";

/// Which model a distractor shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DistractorModel {
    /// Model `index` of `category`'s procedural pool.
    Procedural(Category, u64),
    /// Primitive `index` of a shape's pool.
    Primitive(PrimitiveShape, u64),
    /// File `index` of the run's distractor model files (`distractors.files_dir`), in the
    /// order of their relative paths.
    File(u32),
}

impl DistractorModel {
    /// The annotations' `kind` of the model: `procedural`, `primitive` or `file`.
    pub fn kind(self) -> &'static str {
        match self {
            Self::Procedural(..) => "procedural",
            Self::Primitive(..) => "primitive",
            Self::File(_) => "file",
        }
    }

    /// The model's id and source as annotations record them (`model.id`, `model.source`);
    /// `file_ids` holds the relative path of each distractor model file, in index order (a
    /// file's id is its path).
    pub fn id_and_source(self, file_ids: &[String]) -> (String, String) {
        match self {
            Self::Procedural(category, index) => (
                crate::procedural::model_id(category, index),
                crate::procedural::SOURCE.to_owned(),
            ),
            Self::Primitive(shape, index) => (primitive_id(shape, index), SOURCE.to_owned()),
            Self::File(index) => (
                file_ids
                    .get(index as usize)
                    .cloned()
                    .unwrap_or_else(|| format!("file-{index}")),
                FILE_SOURCE.to_owned(),
            ),
        }
    }

    /// The model behind an annotation's `kind`, `model.id`: the inverse of
    /// [`DistractorModel::id_and_source`] with the same `file_ids`.
    pub fn from_record(kind: &str, id: &str, file_ids: &[String]) -> Option<Self> {
        if kind == "file" {
            let index = file_ids.iter().position(|f| f == id)?;
            return Some(Self::File(u32::try_from(index).ok()?));
        }
        let (prefix, index) = id.rsplit_once('-')?;
        let index: u64 = index.parse().ok()?;
        match kind {
            "procedural" => Some(Self::Procedural(prefix.parse().ok()?, index)),
            "primitive" => Some(Self::Primitive(PrimitiveShape::from_name(prefix)?, index)),
            _ => None,
        }
    }

    /// Builds the model's mesh for a run with seed `run_seed` whose primitives' longest sides
    /// are drawn from `primitive_size_m` (`distractors.primitive_size_m`); `None` for a
    /// [`DistractorModel::File`], whose mesh the run loaded from its file.
    pub fn build(self, run_seed: u64, primitive_size_m: [f64; 2]) -> Option<Mesh> {
        match self {
            Self::Procedural(category, index) => {
                Some(crate::procedural::pool_model(category, run_seed, index).mesh)
            }
            Self::Primitive(shape, index) => {
                Some(primitive_model(shape, run_seed, index, primitive_size_m))
            }
            Self::File(_) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rounding of f32 vertex positions, metres.
    const SIZE_TOLERANCE_M: f64 = 1e-5;

    #[test]
    fn primitives_are_valid_and_their_longest_side_is_in_range() {
        let range = [0.2, 0.5];
        for shape in PrimitiveShape::ALL {
            for index in 0..20 {
                let mesh = primitive_model(shape, 3, index, range);
                mesh.validate().expect("valid mesh");
                let dims = mesh.dims();
                let longest = dims.max();
                assert!(
                    longest >= range[0] - SIZE_TOLERANCE_M
                        && longest <= range[1] + SIZE_TOLERANCE_M,
                    "{shape:?} {index}: {dims}"
                );
                assert!(dims.min() >= MIN_ASPECT * range[0] - SIZE_TOLERANCE_M);
                let (lo, hi) = mesh.aabb();
                assert!((lo + hi).norm() < SIZE_TOLERANCE_M, "centred: {lo} {hi}");
            }
        }
    }

    #[test]
    fn a_primitive_is_a_function_of_its_shape_seed_and_index() {
        let a = primitive_model(PrimitiveShape::Box, 1, 4, [0.1, 0.6]);
        assert_eq!(a, primitive_model(PrimitiveShape::Box, 1, 4, [0.1, 0.6]));
        assert_ne!(a, primitive_model(PrimitiveShape::Box, 1, 5, [0.1, 0.6]));
        assert_ne!(a, primitive_model(PrimitiveShape::Box, 2, 4, [0.1, 0.6]));
        assert_eq!(primitive_id(PrimitiveShape::Cylinder, 7), "cylinder-0007");
        assert_eq!(
            PrimitiveShape::from_name("sphere"),
            Some(PrimitiveShape::Sphere)
        );
    }

    #[test]
    fn model_records_round_trip() {
        let files = ["a/lamp.obj".to_owned(), "vase-0001.glb".to_owned()];
        for model in [
            DistractorModel::Procedural(Category::Car, 12),
            DistractorModel::Primitive(PrimitiveShape::Cylinder, 3),
            DistractorModel::File(0),
            DistractorModel::File(1),
        ] {
            let (id, _) = model.id_and_source(&files);
            assert_eq!(
                DistractorModel::from_record(model.kind(), &id, &files),
                Some(model)
            );
        }
        assert_eq!(
            DistractorModel::File(1).id_and_source(&files),
            ("vase-0001.glb".to_owned(), FILE_SOURCE.to_owned())
        );
        assert_eq!(
            DistractorModel::from_record("primitive", "cone-0001", &files),
            None
        );
        assert_eq!(
            DistractorModel::from_record("file", "box-0001", &files),
            None
        );
        assert_eq!(
            DistractorModel::from_record("primitive", "vase-0001.glb", &files),
            None
        );
    }
}
