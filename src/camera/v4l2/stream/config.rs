//! What to stream from V4L2 for the live loop: [`V4l2VideoConfig`], the
//! `[video]` settings of [`super::V4l2Video`], and their checks.
//!
//! In: the config file's `[video]` table (or a struct built in code). Out: a
//! validated description of the devices, format, size, frame rate and the
//! locked exposure, or a [`ConfigError`] naming the key and the fix. No I/O.

use std::path::PathBuf;
use std::time::Duration;

use serde::Deserialize;

use super::super::PixelFormat;
use crate::error::ConfigError;

/// The key prefix in messages: the config file's `[video]` table.
const KEY: &str = "video";

/// The live V4L2 video: one device per eye, or one side-by-side device.
///
/// ```toml
/// [video]
/// devices = ["/dev/lightprobe/hmd-left", "/dev/lightprobe/hmd-right"]
/// format = "yuyv"     # or "mjpeg"
/// width = 640         # per device
/// height = 480
/// fps = 30
/// exposure_ms = 8.0   # locked (manual) while streaming
/// gain = 1.0          # optional: linear, 1 = the gain control's default
/// ```
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct V4l2VideoConfig {
    /// Device nodes or udev symlinks: left eye first. One (a mono source, or
    /// with [`Self::side_by_side`] a stereo one) or two.
    pub devices: Vec<PathBuf>,
    /// The one device's frame holds both eyes side by side, left half = left
    /// eye. Each eye is then `width / 2 × height`.
    #[serde(default)]
    pub side_by_side: bool,
    /// Pixel format (default YUYV).
    #[serde(default = "default_format")]
    pub format: PixelFormat,
    /// Frame width of each device, pixels (default 640).
    #[serde(default = "default_width")]
    pub width: u32,
    /// Frame height of each device, pixels (default 480).
    #[serde(default = "default_height")]
    pub height: u32,
    /// Frames per second (default 30).
    #[serde(default = "default_fps")]
    pub fps: u32,
    /// Exposure time, ms, locked for the whole stream. At most one frame
    /// interval.
    pub exposure_ms: f64,
    /// Linear gain (1 = the `gain` control's default value); `None` keeps the
    /// device's gain, with auto gain off.
    #[serde(default)]
    pub gain: Option<f64>,
}

fn default_format() -> PixelFormat {
    PixelFormat::Yuyv
}
fn default_width() -> u32 {
    640
}
fn default_height() -> u32 {
    480
}
fn default_fps() -> u32 {
    30
}

/// The largest frame side accepted (8K).
const MAX_SIDE: u32 = 8192;
/// The highest frame rate accepted.
const MAX_FPS: u32 = 240;

impl V4l2VideoConfig {
    /// A mono source on `device` at the defaults (YUYV 640×480, 30 fps).
    pub fn mono(device: impl Into<PathBuf>, exposure_ms: f64) -> Self {
        V4l2VideoConfig {
            devices: vec![device.into()],
            side_by_side: false,
            format: default_format(),
            width: default_width(),
            height: default_height(),
            fps: default_fps(),
            exposure_ms,
            gain: None,
        }
    }

    /// Eyes per frame: 2 for two devices or a side-by-side one, else 1.
    pub fn eyes(&self) -> usize {
        if self.side_by_side || self.devices.len() == 2 {
            2
        } else {
            1
        }
    }

    /// Each eye's image size.
    pub fn eye_size(&self) -> (u32, u32) {
        if self.side_by_side {
            (self.width / 2, self.height)
        } else {
            (self.width, self.height)
        }
    }

    /// The exposure as a [`Duration`] (valid after [`Self::validate`]).
    pub fn exposure(&self) -> Duration {
        Duration::try_from_secs_f64(self.exposure_ms / 1e3).unwrap_or(Duration::ZERO)
    }

    /// The nominal frame interval, 1/fps.
    pub fn frame_interval(&self) -> Duration {
        Duration::from_secs(1) / self.fps.max(1)
    }

    /// Checks values that parse but make no sense; the message names the key
    /// (`video.fps`) and what to use instead.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let key = |k: &str| format!("{KEY}.{k}");
        match self.devices.len() {
            0 => {
                return Err(ConfigError::invalid(
                    key("devices"),
                    "no device: list one per eye, e.g. devices = [\"/dev/video0\"]",
                ))
            }
            1 | 2 => {}
            n => {
                return Err(ConfigError::invalid(
                    key("devices"),
                    format!("{n} devices: list one per eye (1 or 2)"),
                ))
            }
        }
        if let Some(i) = self.devices.iter().position(|p| p.as_os_str().is_empty()) {
            return Err(ConfigError::invalid(
                format!("{KEY}.devices[{i}]"),
                "is empty: name a device node or udev symlink",
            ));
        }
        if self.devices.len() == 2 && self.devices[0] == self.devices[1] {
            return Err(ConfigError::invalid(
                key("devices"),
                format!(
                    "both eyes name {}: use two devices, or one with side_by_side = true",
                    self.devices[0].display()
                ),
            ));
        }
        if self.side_by_side && self.devices.len() != 1 {
            return Err(ConfigError::invalid(
                key("side_by_side"),
                "a side-by-side frame comes from one device: list one device, or set side_by_side = false",
            ));
        }
        for (k, v) in [("width", self.width), ("height", self.height)] {
            if !(1..=MAX_SIDE).contains(&v) {
                return Err(ConfigError::invalid(
                    key(k),
                    format!("{v} must be 1 to {MAX_SIDE} pixels"),
                ));
            }
        }
        if self.format == PixelFormat::Yuyv && !self.width.is_multiple_of(2) {
            return Err(ConfigError::invalid(
                key("width"),
                format!("{} is odd: YUYV packs pixels in pairs; use an even width", self.width),
            ));
        }
        if self.side_by_side && !self.width.is_multiple_of(2) {
            return Err(ConfigError::invalid(
                key("width"),
                format!("{} is odd: a side-by-side frame splits into equal halves", self.width),
            ));
        }
        if !(1..=MAX_FPS).contains(&self.fps) {
            return Err(ConfigError::invalid(
                key("fps"),
                format!("{} must be 1 to {MAX_FPS} frames per second", self.fps),
            ));
        }
        let frame_ms = 1e3 / f64::from(self.fps);
        if !(self.exposure_ms.is_finite() && self.exposure_ms >= 0.1) {
            return Err(ConfigError::invalid(
                key("exposure_ms"),
                format!("{} must be at least 0.1 ms (one V4L2 exposure unit)", self.exposure_ms),
            ));
        }
        if self.exposure_ms > frame_ms + 1e-9 {
            return Err(ConfigError::invalid(
                key("exposure_ms"),
                format!(
                    "{} ms is longer than a frame at {} fps ({frame_ms:.1} ms): lower exposure_ms or fps",
                    self.exposure_ms, self.fps
                ),
            ));
        }
        if let Some(g) = self.gain {
            if !(g.is_finite() && g > 0.0) {
                return Err(ConfigError::invalid(
                    key("gain"),
                    format!("{g} must be a positive linear gain (1 = the device's default), or left out"),
                ));
            }
        }
        Ok(())
    }
}
