//! The live video see-through loop: the HMD cameras' video in, virtual
//! objects tracked on the marker, lit by the newest probe, shadowed,
//! antialiased, pre-distorted for the lens, out — every frame, with its
//! latency and (against the simulator's truth, for scoring only) its
//! registration measured.
//!
//! ```text
//! VideoSource ──► frame k (both eyes, stamped at mid-exposure)
//!    │                 ├─► tracker thread (left eye, ArUco) ─► newest pose ─┐
//!    │                 └─► each eye's video: linearise + undistort          │
//! illumination feed ─► new probe between frames                             │
//!                      render (budgeted samples, shadow lights) ◄───────────┘
//!                      lens pre-distortion ─► read back (headless) / present
//! ```
//!
//! - [`options`]: the `[live]` choices of an HMD profile;
//! - [`pose`]: hold, hide and predict the marker pose;
//! - [`budget`]: samples and shadow lights from measured pass times;
//! - [`report`]: per-frame records and the summary;
//! - [`encode`]: frames back to 8-bit codes through each eye's measured
//!   response, for PNGs and the window;
//! - `track` (features `opencv`): the ArUco tracker the thread runs;
//! - `run` (feature `gpu`): the loop itself, [`run::LiveLoop`].
//!
//! The loop reads the measured cameras of the profile (`[cameras]`), never
//! the simulator's truth; a scorer given by the caller (the simulated
//! source's truth) only fills the report's registration figures.

pub mod budget;
pub mod encode;
pub mod options;
pub mod pose;
pub mod report;
#[cfg(feature = "gpu")]
pub mod run;
#[cfg(feature = "opencv")]
pub mod track;
mod tracker;

pub use tracker::{PoseTracker, TrackThread};
