//! Wavefront OBJ with an MTL material library: reading real models ([`read_obj`], in `read`)
//! and writing meshes ([`write_obj`], in `write`), one direction per file; `pbr` maps MTL's
//! statements onto the metallic-roughness material.

pub mod pbr;
mod read;
mod write;

pub use read::{
    BadFaceIndex, FALLBACK_BASE_COLOR, FALLBACK_MATERIAL_NAME, FaceRepairs, TextEncoding,
    check_face_indices, decode_text, read_obj, read_obj_vertices, repair_face_indices,
};
pub use write::{
    ObjError, ObjFiles, distinct_textures, obj_material_name, obj_text, obj_text_with_textures,
    texture_file_name, write_obj,
};
