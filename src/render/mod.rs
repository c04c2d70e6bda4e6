//! The AR renderer: virtual objects lit by a probe, composited into camera
//! video, mono or stereo for a video see-through HMD.
//!
//! In: a camera frame (or a capture folder's), the camera model and pose,
//! the probe's diffuse and glossy maps and lights (from `illum`), meshes.
//! Out: the composited frame as a PNG (headless) or in a window, encoded
//! through the camera's response. The passes follow the paper's multi-pass
//! framework: video background, soft shadows on a catcher, skin texture,
//! diffuse and glossy environment illumination, jittered accumulation.
//!
//! Without the `gpu` feature:
//! - [`mesh`]: OBJ and glTF 2.0 loading, normals where missing, clear errors;
//! - [`video`]: the camera video in the renderer's radiance space (the CPU
//!   reference of the linearisation and undistortion);
//! - [`colour`]: radiance units shared between the probe and HMD cameras;
//! - [`hmd`]: the HMD profile (per-eye cameras, IPD, display lens);
//! - [`live`]: new probes swapped in between frames (a crossbeam mailbox);
//! - [`place`]: posing objects in the probe's (marker) frame;
//! - [`probes`]: several probes over the workspace, nearest or blended.
//!
//! With `gpu` (wgpu; lavapipe in CI):
//! - [`gpu`]: the headless device and its helpers;
//! - [`shade`]: the renderer and its passes (`pipes`: the shading
//!   pipelines; `accum`: accumulation antialiasing; `cache`: GPU meshes and
//!   textures kept across frames);
//! - [`video_gpu`]: the live loop's video on the GPU — each eye's codes
//!   linearised (response lookup table) and undistorted (remap) in one pass
//!   into the renderer's background;
//! - [`shadow`]: soft shadows from the dominant lights by differential
//!   rendering;
//! - [`warp`]: stereo output through the lens pre-distortion;
//! - [`present`]: a window (`lightprobe view`);
//! - [`capture_scene`]: a capture folder as a scene to render into;
//! - [`session`]: a render session built from the command line's choices;
//! - [`simhmd`]: the simulated stereo HMD traced and exposed on the GPU, a
//!   live `VideoSource` (the simulator's GPU half: the one part of `render`
//!   that imports `camera::sim`).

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
pub mod seethrough;
#[cfg(feature = "gpu")]
pub mod session;
#[cfg(feature = "gpu")]
pub mod shade;
#[cfg(feature = "gpu")]
pub mod shadow;
#[cfg(feature = "gpu")]
pub mod simhmd;
pub mod video;
#[cfg(feature = "gpu")]
pub mod video_gpu;
#[cfg(feature = "gpu")]
pub mod warp;
