//! Built-in parametric model families, one file per category (chair, table, sofa, bed, car),
//! built from the closed primitives of [`parts`] with parameters drawn by a seeded sampler.
//!
//! Every model is a set of closed, outward-wound parts with vertex normals and one material per
//! part, at real-world size in metres, in the canonical object frame (docs/conventions.md):
//! origin at the centre of the 3D box, +y up, front towards +z, +x to the viewer's right seen
//! from the front. A model is a pure function of its category and seed. The families, their
//! variants and parameter ranges are documented in docs/models.md; `materials` gives their
//! parts material classes for PBR shading (docs/realism.md).

pub mod bed;
pub mod car;
pub mod chair;
pub mod materials;
pub mod palette;
pub mod params;
pub mod parts;
pub mod primitive;
pub mod sofa;
pub mod table;

use std::collections::BTreeMap;

pub use params::{DimsRange, ParamRange};
pub use parts::Part;

use crate::category::Category;
use crate::mesh::Mesh;
use crate::seed::{Stream, derive_seed};

/// The `source` recorded for built-in models in annotations and manifests.
pub const SOURCE: &str = "procedural";

/// A generated model and what it is.
#[derive(Clone, Debug, PartialEq)]
pub struct ProceduralModel {
    /// The category it belongs to.
    pub category: Category,
    /// The seed it was generated from.
    pub seed: u64,
    /// The mesh, centred on its 3D box.
    pub mesh: Mesh,
    /// The variant, as `/`-separated choices, e.g. `chair/sled/slatted/arms`.
    pub variant: String,
    /// The closed parts the mesh is made of, in triangle order.
    pub parts: Vec<Part>,
    /// Every named parameter drawn for the model (names carry their units), sorted by name.
    pub parameters: BTreeMap<&'static str, f64>,
}

/// What a family generator hands back before the model is assembled.
pub(crate) struct FamilyOutput {
    pub mesh: Mesh,
    pub parts: Vec<Part>,
    pub variant: String,
    pub parameters: BTreeMap<&'static str, f64>,
}

/// Builds the model of `category` for `seed`; the same inputs always give the same model.
pub fn build_model(category: Category, seed: u64) -> ProceduralModel {
    let FamilyOutput {
        mut mesh,
        parts,
        variant,
        parameters,
    } = match category {
        Category::Chair => chair::generate(seed),
        Category::Table => table::generate(seed),
        Category::Sofa => sofa::generate(seed),
        Category::Bed => bed::generate(seed),
        Category::Car => car::generate(seed),
    };
    materials::assign(&mut mesh, seed);
    ProceduralModel {
        category,
        seed,
        mesh,
        variant,
        parts,
        parameters,
    }
}

/// The variant `build_model(category, seed)` has (e.g. `chair/sled/slatted/arms`), found without
/// building the mesh: the variant choices are the first draws of every family.
pub fn variant(category: Category, seed: u64) -> String {
    match category {
        Category::Chair => chair::variant(seed),
        Category::Table => table::variant(seed),
        Category::Sofa => sofa::variant(seed),
        Category::Bed => bed::variant(seed),
        Category::Car => car::variant(seed),
    }
}

/// The seed of model `index` of the model pool of a run with seed `run_seed`.
pub fn pool_seed(category: Category, run_seed: u64, index: u64) -> u64 {
    derive_seed(
        run_seed,
        Stream::ModelPool,
        &[u64::from(category.id()), index],
    )
}

/// Model `index` of the pool of `category` for a run with seed `run_seed`: the model that
/// `synth generate --seed run_seed` renders under [`model_id`] and that
/// `synth models export --seed run_seed` writes.
pub fn pool_model(category: Category, run_seed: u64, index: u64) -> ProceduralModel {
    build_model(category, pool_seed(category, run_seed, index))
}

/// The id of model `index` of a category's pool, e.g. `chair-0007`.
pub fn model_id(category: Category, index: u64) -> String {
    format!("{}-{index:04}", category.name())
}

/// The documented limits of the 3D box `(dx, dy, dz)` of every model of `category`.
pub fn dims_range(category: Category) -> DimsRange {
    match category {
        Category::Chair => chair::DIMS_RANGE,
        Category::Table => table::DIMS_RANGE,
        Category::Sofa => sofa::DIMS_RANGE,
        Category::Bed => bed::DIMS_RANGE,
        Category::Car => car::DIMS_RANGE,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_ids_are_zero_padded() {
        assert_eq!(model_id(Category::Chair, 7), "chair-0007");
        assert_eq!(model_id(Category::Car, 12345), "car-12345");
    }

    #[test]
    fn pool_seeds_differ_by_category_index_and_run() {
        let a = pool_seed(Category::Chair, 1, 0);
        assert_ne!(a, pool_seed(Category::Table, 1, 0));
        assert_ne!(a, pool_seed(Category::Chair, 1, 1));
        assert_ne!(a, pool_seed(Category::Chair, 2, 0));
        assert_eq!(pool_model(Category::Chair, 1, 0).seed, a);
    }
}
