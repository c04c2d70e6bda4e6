//! GPU copies of meshes and skin textures, uploaded once and kept across
//! frames. Entries are keyed by the caller's value's address (and, for
//! meshes, index count): the same mesh drawn frame after frame is uploaded
//! once. A caller that frees a mesh and loads another at the same address
//! with the same index count would reuse the old upload, so long-lived
//! renderers are given long-lived meshes (as `render` and `view` do).

use wgpu::util::DeviceExt;

use super::gpu::{texture_desc, upload, Gpu};
use super::mesh::{Mesh, Texture};
use crate::error::Error;

/// A mesh's vertex (position, normal, uv: 32 bytes) and index buffers.
pub(crate) struct GpuMesh {
    key: (usize, usize),
    pub vertices: wgpu::Buffer,
    pub indices: wgpu::Buffer,
    pub count: u32,
}

/// Meshes and skins on the GPU.
#[derive(Default)]
pub(crate) struct Cache {
    meshes: Vec<GpuMesh>,
    skins: Vec<(usize, wgpu::Texture)>,
}

/// The vertex layout of [`GpuMesh::vertices`].
pub(crate) const VERTEX_LAYOUT: wgpu::VertexBufferLayout<'static> = wgpu::VertexBufferLayout {
    array_stride: 32,
    step_mode: wgpu::VertexStepMode::Vertex,
    attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2],
};

fn mesh_key(mesh: &Mesh) -> (usize, usize) {
    (mesh as *const Mesh as usize, mesh.indices.len())
}

impl Cache {
    /// The slot of `mesh`, uploading it the first time.
    pub fn mesh(&mut self, gpu: &Gpu, mesh: &Mesh) -> usize {
        let key = mesh_key(mesh);
        if let Some(k) = self.meshes.iter().position(|m| m.key == key) {
            return k;
        }
        let verts: Vec<u8> = mesh
            .positions
            .iter()
            .zip(&mesh.normals)
            .enumerate()
            .flat_map(|(k, (p, n))| {
                let t = mesh.uvs.get(k).copied().unwrap_or([0.0; 2]);
                [p[0], p[1], p[2], n[0], n[1], n[2], t[0], t[1]]
            })
            .flat_map(f32::to_le_bytes)
            .collect();
        let buffer = |label, contents: &[u8], usage| {
            gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
        };
        let indices: Vec<u8> = mesh.indices.iter().flat_map(|i| i.to_le_bytes()).collect();
        self.meshes.push(GpuMesh {
            key,
            vertices: buffer("vertices", &verts, wgpu::BufferUsages::VERTEX),
            indices: buffer("indices", &indices, wgpu::BufferUsages::INDEX),
            count: mesh.indices.len() as u32,
        });
        self.meshes.len() - 1
    }

    /// The uploaded mesh in `slot`.
    pub fn get(&self, slot: usize) -> &GpuMesh {
        &self.meshes[slot]
    }

    /// Uploads `skin` the first time it is seen.
    pub fn add_skin(&mut self, gpu: &Gpu, skin: &Texture) -> Result<(), Error> {
        let key = skin as *const Texture as usize;
        if self.skins.iter().any(|e| e.0 == key) {
            return Ok(());
        }
        if skin.pixels.len() != (skin.width * skin.height) as usize || skin.pixels.is_empty() {
            return Err(Error::invalid("the skin texture", "its size and data disagree"));
        }
        let tex = gpu.device.create_texture(&texture_desc(
            "skin",
            skin.width,
            skin.height,
            wgpu::TextureFormat::Rgba32Float,
            wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        ));
        upload(gpu, &tex, &skin.pixels);
        self.skins.push((key, tex));
        Ok(())
    }

    /// The uploaded texture of `skin` ([`Cache::add_skin`] first).
    pub fn skin(&self, skin: &Texture) -> Option<&wgpu::Texture> {
        let key = skin as *const Texture as usize;
        self.skins.iter().find(|e| e.0 == key).map(|e| &e.1)
    }
}
