//! `lightprobe bench [STAGE]`: speed-against-accuracy measurements, printed
//! as tables. Benchmarks, not tests: nothing here asserts a time.

pub mod bracket;
#[cfg(feature = "opencv")]
pub mod calib;
pub mod hdr;
pub mod illum;
