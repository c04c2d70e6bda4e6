//! The AR renderer (issue 6, in progress).
//!
//! - [`mesh`]: OBJ and glTF 2.0 loading, normals where missing, the albedo
//!   texture's path, and clear errors on broken files;
//! - [`gpu`] (feature `gpu`): the headless wgpu device (lavapipe in CI);
//! - [`shade`] (feature `gpu`): the passes — video, soft shadows on a
//!   catcher ([`shadow`]), skin, diffuse and glossy environment
//!   illumination ([`pipes`]) — and accumulation antialiasing ([`accum`]).

#[cfg(feature = "gpu")]
mod accum;
#[cfg(feature = "gpu")]
mod cache;
#[cfg(feature = "gpu")]
pub mod capture_scene;
pub mod colour;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod hmd;
pub mod live;
pub mod mesh;
#[cfg(feature = "gpu")]
mod pipes;
pub mod place;
#[cfg(feature = "gpu")]
pub mod present;
pub mod probes;
#[cfg(feature = "gpu")]
pub mod shade;
#[cfg(feature = "gpu")]
pub mod shadow;
pub mod video;
#[cfg(feature = "gpu")]
pub mod warp;
