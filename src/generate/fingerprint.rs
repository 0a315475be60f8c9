//! Stable content fingerprints: a 64-bit FNV-1a hasher over 8-byte words, and the fingerprint
//! of a mesh (positions, normals, UVs, triangles, materials and texels). A library run records
//! each model's fingerprint so that a resumed run or a shard can tell that the models did not
//! change; background photos fingerprint their file list with the same hasher.

use crate::mesh::Mesh;

/// 64-bit FNV-1a over 8-byte words: a stable (machine-, run- and Rust-version-independent)
/// fingerprint for telling whether model contents changed. Not for adversarial input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Fingerprint(u64);

impl Fingerprint {
    const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;

    pub(super) fn new() -> Self {
        Self(Self::OFFSET)
    }

    pub(super) fn word(&mut self, w: u64) {
        self.0 = (self.0 ^ w).wrapping_mul(Self::PRIME);
    }

    pub(super) fn bytes(&mut self, bytes: &[u8]) {
        self.word(bytes.len() as u64);
        let mut chunks = bytes.chunks_exact(8);
        for chunk in &mut chunks {
            let mut w = [0u8; 8];
            w.copy_from_slice(chunk);
            self.word(u64::from_le_bytes(w));
        }
        let mut last = [0u8; 8];
        last[..chunks.remainder().len()].copy_from_slice(chunks.remainder());
        self.word(u64::from_le_bytes(last));
    }

    fn floats(&mut self, values: impl Iterator<Item = f32>) {
        for v in values {
            self.word(u64::from(v.to_bits()));
        }
    }

    pub(super) fn hex(self) -> String {
        format!("{:016x}", self.0)
    }
}

/// The fingerprint of a mesh: positions, normals, UVs, triangles, materials and texels.
pub(super) fn mesh_fingerprint(mesh: &Mesh) -> Fingerprint {
    let mut h = Fingerprint::new();
    h.word(mesh.positions.len() as u64);
    h.floats(mesh.positions.iter().flatten().copied());
    h.floats(mesh.normals.iter().flatten().copied());
    h.word(mesh.uvs.len() as u64);
    h.floats(mesh.uvs.iter().flatten().copied());
    h.word(mesh.triangles.len() as u64);
    for t in &mesh.triangles {
        h.word(u64::from(t[0]) | u64::from(t[1]) << 32);
        h.word(u64::from(t[2]));
    }
    for &m in &mesh.triangle_materials {
        h.word(u64::from(m));
    }
    h.word(mesh.materials.len() as u64);
    for m in &mesh.materials {
        h.bytes(m.name.as_bytes());
        h.floats(m.base_color.iter().copied());
        match &m.base_color_texture {
            None => h.word(0),
            Some(t) => {
                h.word(1);
                h.bytes(t.name.as_bytes());
                h.word(u64::from(t.image.width()) | u64::from(t.image.height()) << 32);
                h.bytes(t.image.as_raw());
            }
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprints_see_any_change() {
        let mesh = crate::procedural::build_model(crate::Category::Chair, 4).mesh;
        let base = mesh_fingerprint(&mesh);
        assert_eq!(base, mesh_fingerprint(&mesh.clone()));
        let mut moved = mesh.clone();
        moved.positions[0][1] = f32::from_bits(moved.positions[0][1].to_bits() ^ 1);
        assert_ne!(base, mesh_fingerprint(&moved));
        let mut recoloured = mesh.clone();
        recoloured.materials[0].base_color[2] += 0.01;
        assert_ne!(base, mesh_fingerprint(&recoloured));
    }
}
