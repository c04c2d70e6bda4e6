//! The AR renderer (issue 6, in progress): meshes now; the wgpu passes next.
//!
//! - [`mesh`]: OBJ and glTF 2.0 loading, normals where missing, the albedo
//!   texture's path, and clear errors on broken files.

pub mod mesh;
