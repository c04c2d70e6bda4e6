//! The image types every stage shares (ground level: no stage below it).
//!
//! - [`Frame`]: one image from a camera, RGB-interleaved codes with the
//!   sequence number, timestamp and what the device reported.
//! - [`RgbImage`]: camera codes read back from a file (8 or 16 bits).
//! - [`RadianceMap`]: the merged radiance with its variance, frame counts and
//!   bound flags (the HDR stage's output, the probe stage's input).

mod frame;
pub mod radiance;
mod rgb;

pub use frame::{Frame, ReportedExposure};
pub use radiance::{RadianceMap, RadianceMeta, FLAG_CLIPPED, FLAG_DARK};
pub use rgb::RgbImage;
