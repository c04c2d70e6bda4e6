//! Cameras: `trait Camera` and its backends.
//!
//! In: a device and control values. Out: [`Frame`]s carrying the exposure,
//! gain, sequence number and timestamp actually applied.
//!
//! Backends, one per file:
//! - [`sim::SimCamera`]: the simulated camera, ground truth for every test;
//! - [`v4l2::V4l2Camera`]: a UVC/V4L2 camera through crate `v4l`;
//! - [`dslr::DslrCamera`]: a DSLR fired through a [`crate::shutter::Shutter`],
//!   its frames arriving in a watched folder with EXIF.
//!
//! [`usb`] finds a camera on the USB bus and resets a hung one (`rusb`).
//!
//! The capture thread owns its camera as a `Box<dyn Camera>`; nothing shares
//! it. Setters return what the device applied, not what was asked for.

use std::time::Duration;

use crate::error::CameraError;
use crate::image::Frame;

pub mod convert;
pub mod dslr;
pub mod sim;
pub mod usb;
pub mod v4l2;
pub mod video;

/// A filter changer (a filter wheel, or a prompt to the operator; configured
/// from the `[filter]` config section): fits a neutral-density filter of
/// optical density `od` (0 = remove), returns the transmission now in the
/// light path. Backends without an ND control use it for [`Camera::set_nd`].
pub type NdChanger = Box<dyn FnMut(f64) -> Result<f64, CameraError> + Send>;

/// What a camera can do, read once when it is opened.
///
/// UVC caches its exposure range at probe time (`uvc_ctrl_populate_cache`), so
/// reading it once is what the kernel does too.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CameraLimits {
    /// Shortest exposure.
    pub exposure_min: Duration,
    /// Longest exposure a single frame can have. On a webcam without dynamic
    /// frame rate this is the frame interval.
    pub exposure_max: Duration,
    /// Exposure quantum (100 µs on UVC).
    pub exposure_step: Duration,
    /// Lowest linear gain.
    pub gain_min: f64,
    /// Highest linear gain.
    pub gain_max: f64,
    /// Nominal frame interval while streaming.
    pub frame_interval: Duration,
    /// Whether an ND filter can be fitted (filter wheel, prompt or simulator).
    pub nd_available: bool,
}

/// Identity and format of an opened camera.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CameraInfo {
    /// Stable id (serial number, or `sim-<seed>`).
    pub id: String,
    /// Backend: `sim`, `v4l2`, `dslr`.
    pub backend: String,
    /// Model name as the device reports it.
    pub model: String,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// Bits per sample in [`Frame::pixels`] (8, 10, 12 or 16).
    pub bit_depth: u8,
    /// Control ranges.
    pub limits: CameraLimits,
    /// Whether each [`Camera::next_frame`] fires a new exposure (DSLR), so no
    /// exposure latency or buffer queue applies.
    pub on_demand: bool,
}

/// A camera the bracket executor can drive.
///
/// All setters return the value the device applied (after clamping and
/// quantisation), which can differ from the request.
pub trait Camera: Send {
    /// Identity, format and control ranges.
    fn info(&self) -> &CameraInfo;

    /// Sets a manual exposure. Returns the applied exposure.
    fn set_exposure(&mut self, exposure: Duration) -> Result<Duration, CameraError>;

    /// Sets linear gain. Returns the applied gain.
    fn set_gain(&mut self, gain: f64) -> Result<f64, CameraError>;

    /// Fits a neutral-density filter of optical density `od` (0 = none).
    /// Returns the transmission now in the light path.
    fn set_nd(&mut self, od: f64) -> Result<f64, CameraError>;

    /// Discards frames already captured and queued. Returns how many.
    fn drain(&mut self) -> Result<usize, CameraError>;

    /// The next frame (blocking).
    fn next_frame(&mut self) -> Result<Frame, CameraError>;

    /// Dequeues and discards `n` frames (settle frames). Backends may skip
    /// decoding them.
    fn skip_frames(&mut self, n: usize) -> Result<(), CameraError> {
        for _ in 0..n {
            self.next_frame()?;
        }
        Ok(())
    }
}

impl Camera for Box<dyn Camera> {
    fn info(&self) -> &CameraInfo {
        (**self).info()
    }
    fn set_exposure(&mut self, exposure: Duration) -> Result<Duration, CameraError> {
        (**self).set_exposure(exposure)
    }
    fn set_gain(&mut self, gain: f64) -> Result<f64, CameraError> {
        (**self).set_gain(gain)
    }
    fn set_nd(&mut self, od: f64) -> Result<f64, CameraError> {
        (**self).set_nd(od)
    }
    fn drain(&mut self) -> Result<usize, CameraError> {
        (**self).drain()
    }
    fn next_frame(&mut self) -> Result<Frame, CameraError> {
        (**self).next_frame()
    }
    fn skip_frames(&mut self, n: usize) -> Result<(), CameraError> {
        (**self).skip_frames(n)
    }
}
