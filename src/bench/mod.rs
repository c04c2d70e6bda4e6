//! `lightprobe bench [STAGE]`: speed-against-accuracy measurements, printed
//! as tables and written as `report.md` (stamped with the commit, see
//! [`report`]) beside their PNG plots. Benchmarks, not tests: nothing here
//! asserts a time.
//!
//! This is its own layer, above the stages and `capture`: no stage uses it.

pub mod bracket;
#[cfg(feature = "opencv")]
pub mod calib;
pub mod calibset;
pub mod hdr;
pub mod hmdset;
pub mod illum;
#[cfg(feature = "gpu")]
pub mod live;
pub mod pipeline;
pub mod report;
pub mod score;
pub mod sim;
