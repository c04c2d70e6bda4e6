//! One image from a camera, with what the device says it was.
//!
//! Pixels are RGB interleaved, row-major, with `bit_depth` significant bits
//! per sample: the form every camera backend produces and the PNG writer
//! stores.

use std::time::Duration;

/// Exposure metadata recorded by the device itself (a DSLR's EXIF).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ReportedExposure {
    /// `ExposureTime`.
    pub exposure: Duration,
    /// `FNumber`, if recorded.
    pub f_number: Option<f64>,
    /// `ISOSpeedRatings` (PhotographicSensitivity), if recorded.
    pub iso: Option<u32>,
}

/// One image from a camera. Pixels are RGB interleaved, row-major, with
/// `bit_depth` significant bits per sample.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Device sequence number (monotonic; gaps mean dropped frames).
    pub seq: u64,
    /// Capture time since the stream started.
    pub timestamp: Duration,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Significant bits per sample.
    pub bit_depth: u8,
    /// RGB samples, `3 * width * height`.
    pub pixels: Vec<u16>,
    /// Exposure as recorded by the device (EXIF), when it records one. UVC
    /// frames carry none, which is why the bracket executor checks settling.
    pub reported: Option<ReportedExposure>,
}

impl Frame {
    /// Largest code value.
    pub fn max_code(&self) -> u16 {
        ((1u32 << self.bit_depth) - 1) as u16
    }

    /// Sample (x, y, channel).
    pub fn at(&self, x: u32, y: u32, c: usize) -> u16 {
        self.pixels[(y as usize * self.width as usize + x as usize) * 3 + c]
    }
}
