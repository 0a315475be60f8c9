//! Building synth's mesh from a checked and validated glTF document: the default scene's
//! nodes with their transforms, the triangle primitives, and the metallic-roughness materials
//! with their textures (base colour, metallic-roughness, normal, occlusion).

use std::collections::{BTreeSet, HashMap};
use std::path::Path;

use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};
use serde_json::Value;

use super::image_source;
use crate::mesh::import::LoadError;
use crate::mesh::texture::decode_texture;
use crate::mesh::{Material, Mesh, Texture};

/// Most node visits one scene walk makes (a node graph shared many ways can explode).
pub const MAX_NODE_VISITS: usize = 1_000_000;
/// The colour of primitives without a material: glTF's default material.
pub const DEFAULT_BASE_COLOR: [f32; 3] = [1.0, 1.0, 1.0];
/// Name of the material given to primitives without one.
pub const DEFAULT_MATERIAL_NAME: &str = "gltf-default";

/// Builds the mesh from a checked, validated document.
pub(super) struct Builder<'a> {
    pub(super) path: &'a Path,
    pub(super) root: &'a Value,
    pub(super) buffers: &'a [Vec<u8>],
    pub(super) base_dir: &'a Path,
    pub(super) mesh: Mesh,
    pub(super) uvs: Vec<Option<[f32; 2]>>,
    pub(super) materials: HashMap<Option<usize>, u32>,
    pub(super) images: HashMap<usize, Option<Texture>>,
    pub(super) textures_found: BTreeSet<String>,
    pub(super) textures_missing: BTreeSet<String>,
    pub(super) warnings: Vec<String>,
}

/// `value` clamped to [0, 1], or `fallback` where it is not finite.
fn unit_factor(value: f32, fallback: f32) -> f32 {
    if value.is_finite() {
        value.clamp(0.0, 1.0)
    } else {
        fallback
    }
}

/// `value`, or `fallback` where it is not finite.
fn finite_or(value: f32, fallback: f32) -> f32 {
    if value.is_finite() { value } else { fallback }
}

impl Builder<'_> {
    fn material(&mut self, material: ::gltf::Material<'_>) -> u32 {
        let key = material.index();
        if let Some(&index) = self.materials.get(&key) {
            return index;
        }
        let pbr = material.pbr_metallic_roughness();
        let [r, g, b, _alpha] = pbr.base_color_factor();
        let name = match key {
            None => DEFAULT_MATERIAL_NAME.to_owned(),
            Some(k) => material
                .name()
                .map(str::to_owned)
                .unwrap_or_else(|| format!("material {k}")),
        };
        let base_color = if key.is_none() {
            DEFAULT_BASE_COLOR
        } else {
            [r, g, b].map(|c| {
                if c.is_finite() {
                    c.clamp(0.0, 1.0)
                } else {
                    1.0
                }
            })
        };
        let texture = pbr
            .base_color_texture()
            .and_then(|info| self.texture(info.texture().source().index()));
        let mut out = Material {
            name,
            base_color,
            base_color_texture: texture,
            ..Default::default()
        };
        // glTF's default material (no `material` on the primitive) would be a white metal;
        // synth draws such primitives as a plain rough dielectric (docs/realism.md).
        if key.is_some() {
            out.metallic = unit_factor(pbr.metallic_factor(), 1.0);
            out.roughness = unit_factor(pbr.roughness_factor(), 1.0);
            out.metallic_roughness_texture = pbr
                .metallic_roughness_texture()
                .and_then(|info| self.texture(info.texture().source().index()));
            if let Some(normal) = material.normal_texture() {
                out.normal_texture = self.texture(normal.texture().source().index());
                out.normal_scale = finite_or(normal.scale(), 1.0);
            }
            if let Some(occlusion) = material.occlusion_texture() {
                out.occlusion_texture = self.texture(occlusion.texture().source().index());
                out.occlusion_strength = unit_factor(occlusion.strength(), 1.0);
            }
        }
        self.mesh.materials.push(out);
        let index = self.mesh.materials.len() as u32 - 1;
        self.materials.insert(key, index);
        index
    }

    fn texture(&mut self, image: usize) -> Option<Texture> {
        if let Some(t) = self.images.get(&image) {
            return t.clone();
        }
        let source = image_source(self.root, self.buffers, self.base_dir, image);
        let texture = source
            .bytes
            .and_then(|bytes| decode_texture(&source.name, &bytes).map_err(|e| e.to_string()));
        let texture = match texture {
            Ok(t) => {
                self.textures_found.insert(source.name);
                Some(t)
            }
            Err(reason) => {
                self.warnings.push(format!(
                    "image {image} ({}): {reason}; its materials keep their base colour",
                    source.name
                ));
                self.textures_missing.insert(source.name);
                None
            }
        };
        self.images.insert(image, texture.clone());
        texture
    }

    fn primitive(
        &mut self,
        location: &str,
        primitive: &::gltf::Primitive<'_>,
        world: &Matrix4<f64>,
    ) -> Result<(), LoadError> {
        if primitive.mode() != ::gltf::mesh::Mode::Triangles {
            self.warnings.push(format!(
                "{location}: mode {:?} skipped (only triangles are read)",
                primitive.mode()
            ));
            return Ok(());
        }
        let buffers = self.buffers;
        let reader = primitive.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
        let Some(positions) = reader.read_positions() else {
            self.warnings
                .push(format!("{location}: no POSITION attribute; skipped"));
            return Ok(());
        };
        let positions: Vec<[f32; 3]> = positions.collect();
        let count = positions.len();
        let indices: Vec<u32> = match reader.read_indices() {
            Some(i) => i.into_u32().collect(),
            None => (0..u32::try_from(count).unwrap_or(u32::MAX)).collect(),
        };
        if !indices.len().is_multiple_of(3) {
            self.warnings.push(format!(
                "{location}: {} indices, not a multiple of 3; the last {} ignored",
                indices.len(),
                indices.len() % 3
            ));
        }
        if let Some(&bad) = indices.iter().find(|&&i| i as usize >= count) {
            return Err(LoadError::IndexOutOfRange {
                path: self.path.to_owned(),
                location: location.to_owned(),
                what: "vertex",
                index: i64::from(bad),
                count,
            });
        }
        let normals: Option<Vec<[f32; 3]>> = reader
            .read_normals()
            .map(Iterator::collect)
            .filter(|n: &Vec<[f32; 3]>| n.len() == count);
        let material = self.material(primitive.material());
        let tex_coord = primitive
            .material()
            .pbr_metallic_roughness()
            .base_color_texture()
            .map(|info| info.tex_coord())
            .unwrap_or(0);
        let uvs: Option<Vec<[f32; 2]>> = reader
            .read_tex_coords(tex_coord)
            .map(|t| t.into_f32().collect())
            .filter(|t: &Vec<[f32; 2]>| t.len() == count);

        let linear: Matrix3<f64> = world.fixed_view::<3, 3>(0, 0).into_owned();
        let normal_map = linear
            .try_inverse()
            .map(|m| m.transpose())
            .unwrap_or(linear);
        let mirrored = linear.determinant() < 0.0;
        let offset = self.mesh.positions.len();
        let offset_u32 = u32::try_from(offset + count).map_err(|_| LoadError::Gltf {
            path: self.path.to_owned(),
            reason: "more than 2^32 vertices".to_owned(),
        })? - count as u32;
        for (k, p) in positions.iter().enumerate() {
            let q = world * Vector4::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]), 1.0);
            let q = [q.x as f32, q.y as f32, q.z as f32];
            if !q.iter().all(|v| v.is_finite()) && indices.contains(&(k as u32)) {
                return Err(LoadError::NonFiniteVertex {
                    path: self.path.to_owned(),
                    location: format!("{location} vertex {k}"),
                });
            }
            self.mesh.positions.push(q);
        }
        match normals {
            Some(normals) => {
                for n in normals {
                    let m = normal_map
                        * Vector3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]));
                    let m = m.try_normalize(0.0).unwrap_or(m);
                    self.mesh.normals.push([m.x as f32, m.y as f32, m.z as f32]);
                }
            }
            // An impossible normal: the mesh's normals are recomputed.
            None => self
                .mesh
                .normals
                .extend(std::iter::repeat_n([0.0; 3], count)),
        }
        match uvs {
            Some(uvs) => self.uvs.extend(uvs.into_iter().map(Some)),
            None => self.uvs.extend(std::iter::repeat_n(None, count)),
        }
        for t in indices.chunks_exact(3) {
            let mut t = [t[0] + offset_u32, t[1] + offset_u32, t[2] + offset_u32];
            if mirrored {
                t.swap(1, 2);
            }
            self.mesh.triangles.push(t);
            self.mesh.triangle_materials.push(material);
        }
        Ok(())
    }

    pub(super) fn scene(&mut self, document: &::gltf::Document) -> Result<(), LoadError> {
        let scenes: Vec<::gltf::Scene<'_>> = document.scenes().collect();
        let roots: Vec<::gltf::Node<'_>> =
            match document.default_scene().or(scenes.first().cloned()) {
                Some(scene) => {
                    if scenes.len() > 1 {
                        self.warnings.push(format!(
                            "{} scenes; reading scene {}",
                            scenes.len(),
                            scene.index()
                        ));
                    }
                    scene.nodes().collect()
                }
                None => {
                    let children: BTreeSet<usize> = document
                        .nodes()
                        .flat_map(|n| n.children().map(|c| c.index()).collect::<Vec<_>>())
                        .collect();
                    document
                        .nodes()
                        .filter(|n| !children.contains(&n.index()))
                        .collect()
                }
            };
        let mut stack: Vec<(::gltf::Node<'_>, Matrix4<f64>)> = roots
            .into_iter()
            .rev()
            .map(|n| (n, Matrix4::identity()))
            .collect();
        let mut visits = 0;
        while let Some((node, parent)) = stack.pop() {
            visits += 1;
            if visits > MAX_NODE_VISITS {
                return Err(LoadError::Gltf {
                    path: self.path.to_owned(),
                    reason: format!("the scene has more than {MAX_NODE_VISITS} node instances"),
                });
            }
            let local = node.transform().matrix();
            let local = Matrix4::from_fn(|r, c| f64::from(local[c][r]));
            let world = parent * local;
            if let Some(mesh) = node.mesh() {
                for primitive in mesh.primitives() {
                    let location = format!(
                        "node {} mesh {} primitive {}",
                        node.index(),
                        mesh.index(),
                        primitive.index()
                    );
                    self.primitive(&location, &primitive, &world)?;
                }
            }
            let children: Vec<::gltf::Node<'_>> = node.children().collect();
            stack.extend(children.into_iter().rev().map(|c| (c, world)));
        }
        Ok(())
    }
}
