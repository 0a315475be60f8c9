//! What every model reader produces and how it fails: the imported mesh ([`ImportedMesh`]),
//! the model file formats ([`ModelFormat`]) and the read errors ([`LoadError`]).
//!
//! A leaf of `mesh`: the OBJ and glTF readers and the library on top of them depend on it,
//! it depends on none of them.

use std::collections::BTreeSet;
use std::fmt;
use std::path::{Path, PathBuf};

use super::files::FileError;
use super::normalise::NormaliseError;
use super::{Mesh, MeshError};
use crate::category::Category;

/// A model file format synth reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum ModelFormat {
    /// Wavefront OBJ (+ MTL).
    Obj,
    /// glTF 2.0, JSON with external or embedded buffers.
    Gltf,
    /// glTF 2.0 binary.
    Glb,
}

impl ModelFormat {
    /// The format of a file, by extension (any case); `None` for other files.
    pub fn from_path(path: &Path) -> Option<Self> {
        let extension = path.extension()?.to_string_lossy().to_ascii_lowercase();
        match extension.as_str() {
            "obj" => Some(ModelFormat::Obj),
            "gltf" => Some(ModelFormat::Gltf),
            "glb" => Some(ModelFormat::Glb),
            _ => None,
        }
    }
}

impl fmt::Display for ModelFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ModelFormat::Obj => "OBJ",
            ModelFormat::Gltf => "glTF",
            ModelFormat::Glb => "GLB",
        })
    }
}

/// Why a model (or a library) could not be loaded. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LoadError {
    /// A file could not be read.
    #[error("{path}: cannot read: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// A file was not read: not a regular file, outside the directory reads are confined to,
    /// or too large.
    #[error("{path}: cannot read: {problem}")]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        problem: FileError,
    },
    /// The extension is not one synth reads.
    #[error("{path}: not a model file synth reads (expected .obj, .gltf or .glb)")]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
    },
    /// The OBJ parser rejected the file.
    #[error("{path}: invalid OBJ: {reason}")]
    Obj {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The glTF file is malformed (JSON, schema, references, buffers, accessors).
    #[error("{path}: invalid glTF: {reason}")]
    Gltf {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A glTF version other than 2.x.
    #[error(
        "{path}: glTF {version} is not supported (only glTF 2.0; convert the file, e.g. with gltf-pipeline or Blender)"
    )]
    GltfVersion {
        /// The file.
        path: PathBuf,
        /// The version the file declares.
        version: String,
    },
    /// The glTF file requires an extension synth does not implement.
    #[error("{path}: requires the glTF extension {extension}, which synth does not support{hint}")]
    UnsupportedExtension {
        /// The file.
        path: PathBuf,
        /// The extension.
        extension: String,
        /// How to get a file synth reads, or empty.
        hint: &'static str,
    },
    /// A glTF image has neither a `uri` nor a `bufferView`.
    #[error("{path}: glTF image {image} has neither a uri nor a bufferView")]
    ImageWithoutSource {
        /// The file.
        path: PathBuf,
        /// The image index.
        image: usize,
    },
    /// The glTF node graph has a cycle.
    #[error("{path}: glTF node {node} is its own ancestor (node cycle: {cycle:?})")]
    NodeCycle {
        /// The file.
        path: PathBuf,
        /// The node met twice on one path.
        node: usize,
        /// The path from the root to the repeated node.
        cycle: Vec<usize>,
    },
    /// A face or primitive refers to a vertex that does not exist.
    #[error("{path}: {location} refers to {what} {index}, but there are {count}")]
    IndexOutOfRange {
        /// The file.
        path: PathBuf,
        /// Where (`line 12`, `mesh 0 primitive 1`).
        location: String,
        /// `vertex`, `texture coordinate` or `normal`.
        what: &'static str,
        /// The bad index (as written: 1-based or negative for OBJ, 0-based for glTF).
        index: i64,
        /// How many there are.
        count: usize,
    },
    /// A vertex that a triangle uses is NaN or infinite.
    #[error("{path}: {location} has a non-finite vertex position")]
    NonFiniteVertex {
        /// The file.
        path: PathBuf,
        /// Where (`line 7`, `mesh 0 primitive 0 vertex 3`).
        location: String,
    },
    /// Nothing left to render: no triangles, or only degenerate ones.
    #[error("{path}: no usable triangles ({degenerate} degenerate triangles dropped)")]
    NoTriangles {
        /// The file.
        path: PathBuf,
        /// How many zero-area triangles were dropped.
        degenerate: usize,
    },
    /// Axes, scale or extents are unusable.
    #[error("{path}: {problem}")]
    Normalise {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: NormaliseError,
    },
    /// The finished mesh fails validation (a bug in a reader if it ever happens).
    #[error("{path}: {problem}")]
    Mesh {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: MeshError,
    },
    /// A catalog or sidecar file is malformed.
    #[error("{path}: invalid size file: {reason}")]
    Catalog {
        /// The catalog or sidecar.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The scale was to come from a catalog or sidecar, and neither lists the model.
    #[error("{path}: no size for this model (no sidecar {sidecar} and no catalog entry)")]
    NoKnownSize {
        /// The model.
        path: PathBuf,
        /// The sidecar looked for.
        sidecar: PathBuf,
    },
    /// The scale was to come from a size prior, and none was given.
    #[error("{path}: scaling from a size prior, but no prior was given")]
    NoSizePrior {
        /// The model.
        path: PathBuf,
    },
    /// A reader panicked; caught and reported instead of aborting.
    #[error("{path}: the {format} reader failed on this file: {message}")]
    ReaderPanic {
        /// The file.
        path: PathBuf,
        /// The format.
        format: ModelFormat,
        /// The panic message.
        message: String,
    },
    /// A library directory does not exist or is not a directory.
    #[error("{path}: not a directory")]
    NotADirectory {
        /// The path given.
        path: PathBuf,
    },
    /// A library directory holds no model synth could load.
    #[error("{dir}: no usable {} model ({found} model files found, {skipped} skipped as bad)", .category.map_or("", Category::name))]
    NoUsableModel {
        /// The directory.
        dir: PathBuf,
        /// The category asked for.
        category: Option<Category>,
        /// Model files found (of the category).
        found: usize,
        /// Of those, how many failed to load.
        skipped: usize,
    },
}

impl LoadError {
    /// The file (or directory) the error is about.
    pub fn path(&self) -> &Path {
        match self {
            LoadError::Io { path, .. }
            | LoadError::File { path, .. }
            | LoadError::UnsupportedFormat { path }
            | LoadError::Obj { path, .. }
            | LoadError::Gltf { path, .. }
            | LoadError::GltfVersion { path, .. }
            | LoadError::UnsupportedExtension { path, .. }
            | LoadError::ImageWithoutSource { path, .. }
            | LoadError::NodeCycle { path, .. }
            | LoadError::IndexOutOfRange { path, .. }
            | LoadError::NonFiniteVertex { path, .. }
            | LoadError::NoTriangles { path, .. }
            | LoadError::Normalise { path, .. }
            | LoadError::Mesh { path, .. }
            | LoadError::Catalog { path, .. }
            | LoadError::NoKnownSize { path, .. }
            | LoadError::NoSizePrior { path }
            | LoadError::ReaderPanic { path, .. }
            | LoadError::NotADirectory { path } => path,
            LoadError::NoUsableModel { dir, .. } => dir,
        }
    }
}

/// A mesh as a reader produces it: the file's axes and units, materials and textures
/// attached, normals possibly missing (empty), plus what the reader noticed.
#[derive(Clone, Debug, Default)]
pub struct ImportedMesh {
    /// The mesh in file axes and units. `normals` is empty where the file has none.
    pub mesh: Mesh,
    /// Texture files (or glTF image names) found and attached.
    pub textures_found: Vec<String>,
    /// Texture references that could not be used; their materials keep their colour.
    pub textures_missing: Vec<String>,
    /// Problems tolerated on the way.
    pub warnings: Vec<String>,
    /// Faces repaired by dropping an attribute whose index is out of range (OBJ).
    pub repaired_faces: usize,
}

impl ImportedMesh {
    /// What a reader of `path` returns: `mesh` with what the reader noticed, or
    /// [`LoadError::NoTriangles`] where the mesh has no triangle.
    pub(crate) fn from_reader(
        path: &Path,
        mesh: Mesh,
        textures_found: BTreeSet<String>,
        textures_missing: BTreeSet<String>,
        warnings: Vec<String>,
        repaired_faces: usize,
    ) -> Result<Self, LoadError> {
        if mesh.triangles.is_empty() {
            return Err(LoadError::NoTriangles {
                path: path.to_owned(),
                degenerate: 0,
            });
        }
        Ok(Self {
            mesh,
            textures_found: textures_found.into_iter().collect(),
            textures_missing: textures_missing.into_iter().collect(),
            warnings,
            repaired_faces,
        })
    }
}

/// The message of a caught panic.
pub(crate) fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".to_owned())
}
