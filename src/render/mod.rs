//! The AR renderer (issue 6, in progress).
//!
//! - [`mesh`]: OBJ and glTF 2.0 loading, normals where missing, the albedo
//!   texture's path, and clear errors on broken files;
//! - [`gpu`] (feature `gpu`): the headless wgpu device (lavapipe in CI);
//! - [`shade`] (feature `gpu`): the diffuse environment-illumination pass
//!   through the irradiance map, over the linear camera frame.

#[cfg(feature = "gpu")]
pub mod capture_scene;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod mesh;
#[cfg(feature = "gpu")]
pub mod shade;
