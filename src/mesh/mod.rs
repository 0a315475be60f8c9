//! Triangle meshes in the canonical object frame: the type every model source produces
//! (procedural generators, OBJ and glTF loaders) and the renderer consumes.
//!
//! The canonical object frame (docs/conventions.md): origin at the centre of the axis-aligned
//! 3D box, +y up, front towards +z, +x = y cross z; metres at real-world scale.

pub mod catalog;
pub mod color;
pub mod files;
pub mod glb;
pub mod gltf;
pub mod image_decode;
pub mod import;
pub mod library;
pub mod normalise;
pub mod obj;
pub mod texture;

use std::sync::Arc;

use nalgebra::Vector3;

/// A decoded colour texture, shared between the materials that use it.
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    /// Where it came from: the file name, or the glTF image's name or index.
    pub name: String,
    /// The texels, sRGB 8-bit with straight alpha; row 0 is the top of the image.
    pub image: Arc<image::RgbaImage>,
}

/// A surface material: glTF 2.0's metallic-roughness model.
///
/// The surface colour is `base_color` times the texel (decoded from sRGB to linear) where a
/// texture is attached, glTF's `baseColorFactor` times `baseColorTexture` rule; `metallic` and
/// `roughness` are likewise multiplied by the blue and green channels of
/// `metallic_roughness_texture`. The three non-colour textures hold linear data in their 8-bit
/// channels (no sRGB decoding), as glTF stores them. `[render] shading = "lambert"` uses only
/// the base colour and its texture; `"pbr"` uses everything (docs/realism.md).
///
/// [`Material::default`] is a white, fully rough dielectric with no textures, so constructors
/// name what they set and end with `..Default::default()`.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// Material name (the part it colours, for procedural models).
    pub name: String,
    /// Diffuse base colour, linear RGB in [0, 1].
    pub base_color: [f32; 3],
    /// Colour texture, sampled by the mesh's `uvs` (u to the right, v down the image).
    pub base_color_texture: Option<Texture>,
    /// Metalness in [0, 1]: 0 a dielectric (specular F0 = 0.04), 1 a metal (F0 = base colour).
    pub metallic: f32,
    /// Perceptual roughness in [0, 1]; the GGX alpha is its square.
    pub roughness: f32,
    /// glTF's `metallicRoughnessTexture`: green scales `roughness`, blue scales `metallic`.
    pub metallic_roughness_texture: Option<Texture>,
    /// Tangent-space normal map (glTF's `normalTexture`: RGB = (x, y, z) * 0.5 + 0.5, +y up the
    /// texture, i.e. towards decreasing v). Tangents are derived per triangle from the UVs.
    pub normal_texture: Option<Texture>,
    /// glTF's `normalTexture.scale`: multiplies the map's x and y before renormalising.
    pub normal_scale: f32,
    /// Ambient occlusion map (glTF's `occlusionTexture`, red channel).
    pub occlusion_texture: Option<Texture>,
    /// glTF's `occlusionTexture.strength`: `1 + strength * (texel - 1)` scales indirect light.
    pub occlusion_strength: f32,
    /// The procedural surface of a built-in model's part (wood grain, fabric weave, ...), or
    /// `None` for materials read from files and plain colours.
    pub procedural: Option<ProceduralSurface>,
}

impl Default for Material {
    fn default() -> Self {
        Self {
            name: String::new(),
            base_color: [1.0; 3],
            base_color_texture: None,
            metallic: 0.0,
            roughness: 1.0,
            metallic_roughness_texture: None,
            normal_texture: None,
            normal_scale: 1.0,
            occlusion_texture: None,
            occlusion_strength: 1.0,
            procedural: None,
        }
    }
}

/// The material classes of the procedural model families.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum MaterialClass {
    /// Wood: growth rings and grain along the part's longest axis, dielectric, mid roughness.
    Wood,
    /// Woven fabric: a fine two-thread weave, dielectric, very rough.
    Fabric,
    /// Leather: a cellular pebbling, dielectric, fairly rough.
    Leather,
    /// Brushed metal: streaks along one axis, metallic, low to mid roughness.
    Metal,
    /// Moulded plastic: a faint speckle, dielectric, low to mid roughness.
    Plastic,
}

impl MaterialClass {
    /// Every class, in the order of their shader codes.
    pub const ALL: [MaterialClass; 5] = [
        MaterialClass::Wood,
        MaterialClass::Fabric,
        MaterialClass::Leather,
        MaterialClass::Metal,
        MaterialClass::Plastic,
    ];

    /// The class's lower-case name, as docs and exports write it.
    pub fn name(self) -> &'static str {
        match self {
            MaterialClass::Wood => "wood",
            MaterialClass::Fabric => "fabric",
            MaterialClass::Leather => "leather",
            MaterialClass::Metal => "metal",
            MaterialClass::Plastic => "plastic",
        }
    }
}

/// A procedural surface: the class and the parameters its pattern was drawn with.
///
/// The pattern is evaluated in the shader from the object-frame position, so it needs no UVs
/// and never touches geometry: location fields, masks and depth do not see it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProceduralSurface {
    /// Which pattern.
    pub class: MaterialClass,
    /// The pattern's feature size in metres (ring spacing, weave period, pebble size, ...).
    pub scale_m: f32,
    /// Pattern strength in [0, 1]: how far the texture moves colour and roughness.
    pub strength: f32,
    /// The pattern's direction in the object frame (wood grain, metal brushing), unit.
    pub axis: [f32; 3],
    /// Seed of the pattern's noise (drawn from the model's seed), so two chairs differ.
    pub seed: u32,
}

/// An indexed triangle mesh with per-vertex normals and per-triangle materials.
///
/// Triangles wind counter-clockwise seen from outside (outward normals by the right-hand rule).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions in metres.
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals, one per position.
    pub normals: Vec<[f32; 3]>,
    /// Texture coordinates, one per position, or empty when the mesh has none. glTF's
    /// convention: (0, 0) is the top-left corner of the image, v points down.
    pub uvs: Vec<[f32; 2]>,
    /// Vertex indices, three per triangle.
    pub triangles: Vec<[u32; 3]>,
    /// Index into `materials` for each triangle.
    pub triangle_materials: Vec<u32>,
    /// The materials triangles refer to.
    pub materials: Vec<Material>,
}

/// Why a mesh cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MeshError {
    /// The mesh has no triangles.
    #[error("the mesh has no triangles")]
    Empty,
    /// Per-vertex or per-triangle arrays disagree in length.
    #[error("{what} has {actual} entries, expected {expected}")]
    LengthMismatch {
        /// Which array.
        what: &'static str,
        /// Its length.
        actual: usize,
        /// The length it should have.
        expected: usize,
    },
    /// A triangle refers to a vertex that does not exist.
    #[error("triangle {triangle} refers to vertex {index}, but there are {vertex_count} vertices")]
    IndexOutOfRange {
        /// The triangle.
        triangle: usize,
        /// The bad index.
        index: u32,
        /// How many vertices there are.
        vertex_count: usize,
    },
    /// A triangle refers to a material that does not exist.
    #[error("triangle {triangle} refers to material {index}, but there are {material_count}")]
    MaterialOutOfRange {
        /// The triangle.
        triangle: usize,
        /// The bad index.
        index: u32,
        /// How many materials there are.
        material_count: usize,
    },
    /// A vertex position or normal is NaN or infinite.
    #[error("vertex {vertex} has a non-finite {what}")]
    NonFinite {
        /// The vertex.
        vertex: usize,
        /// "position", "normal" or "uv".
        what: &'static str,
    },
    /// The mesh has no extent along some axis.
    #[error("the mesh has no extent along {axis} (extents {dims:?} m)")]
    ZeroExtent {
        /// "x", "y" or "z".
        axis: &'static str,
        /// The box dimensions.
        dims: [f64; 3],
    },
}

impl Mesh {
    /// The number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// Checks lengths, indices and finiteness, and that the box has extent on every axis.
    pub fn validate(&self) -> Result<(), MeshError> {
        self.validate_surface()?;
        let dims = self.dims();
        for (axis, d) in ["x", "y", "z"].into_iter().zip(dims.iter()) {
            if *d <= 0.0 {
                return Err(MeshError::ZeroExtent {
                    axis,
                    dims: [dims.x, dims.y, dims.z],
                });
            }
        }
        Ok(())
    }

    /// [`Mesh::validate`] without the extent check: a surface that may be flat (a street's
    /// ground), never a model.
    pub fn validate_surface(&self) -> Result<(), MeshError> {
        if self.triangles.is_empty() {
            return Err(MeshError::Empty);
        }
        if self.normals.len() != self.positions.len() {
            return Err(MeshError::LengthMismatch {
                what: "normals",
                actual: self.normals.len(),
                expected: self.positions.len(),
            });
        }
        if !self.uvs.is_empty() && self.uvs.len() != self.positions.len() {
            return Err(MeshError::LengthMismatch {
                what: "uvs",
                actual: self.uvs.len(),
                expected: self.positions.len(),
            });
        }
        if self.triangle_materials.len() != self.triangles.len() {
            return Err(MeshError::LengthMismatch {
                what: "triangle_materials",
                actual: self.triangle_materials.len(),
                expected: self.triangles.len(),
            });
        }
        let vertex_count = self.positions.len();
        for (triangle, tri) in self.triangles.iter().enumerate() {
            if let Some(&index) = tri.iter().find(|&&i| i as usize >= vertex_count) {
                return Err(MeshError::IndexOutOfRange {
                    triangle,
                    index,
                    vertex_count,
                });
            }
        }
        for (triangle, &index) in self.triangle_materials.iter().enumerate() {
            if index as usize >= self.materials.len() {
                return Err(MeshError::MaterialOutOfRange {
                    triangle,
                    index,
                    material_count: self.materials.len(),
                });
            }
        }
        for (vertex, (p, n)) in self.positions.iter().zip(&self.normals).enumerate() {
            if !p.iter().all(|v| v.is_finite()) {
                return Err(MeshError::NonFinite {
                    vertex,
                    what: "position",
                });
            }
            if !n.iter().all(|v| v.is_finite()) {
                return Err(MeshError::NonFinite {
                    vertex,
                    what: "normal",
                });
            }
        }
        if let Some(vertex) = self
            .uvs
            .iter()
            .position(|uv| !uv.iter().all(|v| v.is_finite()))
        {
            return Err(MeshError::NonFinite { vertex, what: "uv" });
        }
        Ok(())
    }

    /// The axis-aligned bounding box `(min, max)` of the vertices that triangles use, in metres.
    pub fn aabb(&self) -> (Vector3<f64>, Vector3<f64>) {
        let mut min = Vector3::repeat(f64::INFINITY);
        let mut max = Vector3::repeat(f64::NEG_INFINITY);
        for tri in &self.triangles {
            for &i in tri {
                if let Some(p) = self.positions.get(i as usize) {
                    let p = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                    min = min.inf(&p);
                    max = max.sup(&p);
                }
            }
        }
        (min, max)
    }

    /// The 3D box dimensions `(dx, dy, dz)` in metres; zero for an empty mesh.
    pub fn dims(&self) -> Vector3<f64> {
        let (min, max) = self.aabb();
        if min.x.is_finite() {
            max - min
        } else {
            Vector3::zeros()
        }
    }

    /// Translates the mesh so that its 3D box is centred on the origin.
    ///
    /// The centre is computed and applied in f64 and the result rounded once to f32, so the box
    /// of the result is `[-d/2, +d/2]` to within f32 rounding.
    pub fn centre_on_box(&mut self) {
        let (min, max) = self.aabb();
        if !min.x.is_finite() {
            return;
        }
        let centre = (min + max) / 2.0;
        for p in &mut self.positions {
            for a in 0..3 {
                p[a] = (f64::from(p[a]) - centre[a]) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn triangle() -> Mesh {
        Mesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 3.0]],
            normals: vec![[0.0, 0.0, 1.0]; 3],
            uvs: Vec::new(),
            triangles: vec![[0, 1, 2]],
            triangle_materials: vec![0],
            materials: vec![Material {
                name: "m".into(),
                base_color: [1.0; 3],
                ..Default::default()
            }],
        }
    }

    #[test]
    fn validate_catches_bad_indices_and_nan() {
        let mut m = triangle();
        assert!(m.validate().is_ok());
        m.triangles[0][2] = 7;
        assert!(matches!(
            m.validate(),
            Err(MeshError::IndexOutOfRange { index: 7, .. })
        ));
        let mut m = triangle();
        m.positions[1][0] = f32::NAN;
        assert!(matches!(m.validate(), Err(MeshError::NonFinite { .. })));
    }

    #[test]
    fn centring_puts_the_box_on_the_origin() {
        let mut m = triangle();
        m.centre_on_box();
        let (min, max) = m.aabb();
        assert!((min + max).norm() < 1e-6);
        assert!((m.dims() - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-6);
    }
}
