//! # lightprobe
//!
//! Light-probe capture, HDR and camera calibration for image-based lighting in
//! augmented reality, after Agusanto et al., *Photorealistic rendering for
//! augmented reality using environment illumination* (ISMAR 2003).
//!
//! Data flows `camera → bracket → hdr → probe → illum → render`, with `calib`
//! and `track` feeding `probe` and `render`.
//!
//! ## The stage order
//! A module uses only the modules before it in this list; nothing uses a
//! module after it. `tests/integration/layering.rs` enforces the order (it
//! fails on an import against it) and that no stage but `camera` itself
//! imports the simulator (`camera::sim`) outside its tests: the pipeline
//! never reads the simulator's truth. Two exceptions, both in `render`:
//! `render::simhmd`, the simulated HMD traced on the GPU, is the
//! simulator's GPU half and gives the live loop only a `VideoSource`; and
//! `render::hmd` reads an HMD profile's `[sim]` keys (as `config` reads a
//! capture config's), which the live loop (`render::seethrough`) is handed
//! without.
//!
//! 1. **The ground:** [`error`], [`units`], [`rng`], [`linalg`], [`stats`],
//!    [`geom`], [`image`], [`envmap`], and [`api`] (the daemon's protocol
//!    types, shared by the server, its client and the renderer).
//! 2. **Files and records:** [`io`], [`plot`], [`manifest`].
//! 3. **The stages:** [`shutter`], [`camera`], [`bracket`], [`hdr`],
//!    [`calib`], `track` (feature `opencv`), [`probe`], [`illum`], [`render`].
//! 4. [`config`]: the configuration file, which describes every stage.
//! 5. [`capture`]: one capture job, from opening the camera to the capture
//!    folder (orchestration).
//! 6. [`bench`]: the speed-against-accuracy benchmarks, built on the stages
//!    and on `capture` (the tests use them too).
//! 7. [`service`]: the daemon. The binary (`src/bin/lightprobe/`) parses
//!    arguments and prints; it builds nothing.
//!
//! ## Conventions (followed everywhere in this crate)
//! - **Radiance** is linear, scene-referred `f32`. Unless an absolute
//!   calibration is given its unit is "camera digital number per second at
//!   gain 1"; colour is the camera's RGB. The simulator's ground-truth
//!   radiance is in its own *scene units* (see [`camera::sim`]); tests fit one
//!   global scale per channel before comparing.
//! - **Time** is [`std::time::Duration`]. V4L2's `exposure_time_absolute` is in
//!   units of 100 µs and is converted only at the V4L2 boundary
//!   ([`units::v4l2_units_from_duration`]).
//! - **Frames.** The world is right-handed and Y-up. Cameras follow OpenCV: x
//!   right, y down, z forward. Transforms are named `world_from_cam`: they map
//!   camera coordinates into world coordinates.
//! - **Pixels.** Camera pixel coordinates follow OpenCV: the centre of pixel
//!   (0,0) is at (0,0). Normalised texture coordinates u, v ∈ [0, 1] have texel
//!   centres at ((i + 0.5)/W, (j + 0.5)/H). The conversion lives in
//!   [`envmap::texel_center_uv`] and nowhere else.
//! - **Lat-long maps.** Direction (x, y, z) ↦ u = atan2(x, −z)/(2π) + 0.5,
//!   v = acos(y)/π ([`envmap::dir_to_latlong_uv`]).
//! - **Gain** is a linear factor (1 = unity); ND filters are given by optical
//!   density, transmission T = 10^−OD. A frame's *effective exposure* is
//!   time × gain × T.
#![forbid(unsafe_code)]
#![warn(missing_docs)]
// Validation writes `!(x > lo)` on purpose: NaN must fail it.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Index loops mirror the maths they implement (Σ over z, c, j).
#![allow(clippy::needless_range_loop)]

pub mod api;
pub mod bench;
pub mod bracket;
pub mod calib;
pub mod camera;
pub mod capture;
pub mod config;
pub mod envmap;
pub mod error;
pub mod geom;
pub mod hdr;
pub mod illum;
pub mod image;
pub mod io;
pub mod linalg;
pub mod manifest;
pub mod plot;
pub mod probe;
pub mod render;
pub mod rng;
pub mod service;
pub mod shutter;
pub mod stats;
#[cfg(feature = "opencv")]
pub mod track;
pub mod units;

pub use error::{CameraError, ConfigError, Error};
