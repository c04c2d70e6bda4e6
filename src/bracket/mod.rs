//! Bracketing: plan the stops, shoot them on one camera, check each settled.
//!
//! In: a camera, requested stops (or `--auto` metering) and the camera
//! profile. Out: kept frames with their applied exposure, handed to a sink
//! (the capture writes them as PNG and into `manifest.json`).
//!
//! **One bracket comes from one camera**: the executor takes a single
//! `&mut dyn Camera`; stops beyond a webcam's limit are stacked frames from the
//! same camera, never frames from another.

pub mod auto;
pub mod execute;
pub mod latency;
mod pipeline;
pub mod plan;
pub mod settle;

pub use execute::{execute_bracket, BracketReport, ExecOptions, KeptFrame, Progress};
pub use plan::{plan_bracket, Plan, RequestedStop, Stop};
pub use settle::{Linearizer, Roi, SettleCheck};
