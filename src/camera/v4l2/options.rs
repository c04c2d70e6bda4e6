//! What to ask of a V4L2 camera: [`V4l2Options`] and the [`PixelFormat`]s
//! lightprobe can convert.
//!
//! In: a device path and the settings from the `[v4l2]` config section.
//! Out: the options [`super::V4l2Camera::open`] applies. No I/O.
//!
//! Sources: the V4L2 UAPI pixel-format codes (`V4L2_PIX_FMT_YUYV`,
//! `V4L2_PIX_FMT_MJPEG`).

use std::path::PathBuf;
use std::time::Duration;

use v4l::FourCC;

/// A pixel format lightprobe can convert. In a config file: `"yuyv"` or
/// `"mjpeg"` (also `"mjpg"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelFormat {
    /// `YUYV`: packed YUV 4:2:2, BT.601 limited range.
    Yuyv,
    /// `MJPG`: a JPEG per frame.
    #[serde(alias = "mjpg")]
    Mjpeg,
}

impl PixelFormat {
    /// The V4L2 four-character code.
    pub fn fourcc(self) -> FourCC {
        FourCC::new(match self {
            PixelFormat::Yuyv => b"YUYV",
            PixelFormat::Mjpeg => b"MJPG",
        })
    }
}

impl std::str::FromStr for PixelFormat {
    type Err = String;
    /// Parses `yuyv` or `mjpg`/`mjpeg` (any case).
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "yuyv" => Ok(PixelFormat::Yuyv),
            "mjpg" | "mjpeg" => Ok(PixelFormat::Mjpeg),
            _ => Err(format!("pixel format {s:?}: use yuyv or mjpg")),
        }
    }
}

/// How to open and set up a V4L2 camera.
#[derive(Clone, Debug, PartialEq)]
pub struct V4l2Options {
    /// Device node or udev symlink. The symlink is resolved to open the node;
    /// the path as given becomes [`CameraInfo::id`].
    ///
    /// [`CameraInfo::id`]: crate::camera::CameraInfo::id
    pub path: PathBuf,
    /// Requested width; 0 keeps the device's current size.
    pub width: u32,
    /// Requested height; 0 keeps the device's current size.
    pub height: u32,
    /// Formats to try, in order of preference.
    pub formats: Vec<PixelFormat>,
    /// Number of mmap buffers (at least 2).
    pub buffer_count: u32,
    /// Mains frequency for `power_line_frequency`: 50, 60 or 0 (off). `None`
    /// leaves the control alone.
    pub power_line_hz: Option<u32>,
    /// `exposure_dynamic_framerate`: `Some(true)` lets long exposures lower the
    /// frame rate; `Some(false)` clips them to the frame interval. `None`
    /// leaves it as it is (and the limits follow its current value).
    pub dynamic_framerate: Option<bool>,
    /// Raw `gain` units at linear gain 1 (raw = gain × this). `None`: the
    /// control's default value, or 1 if that is 0. See [`gain_to_raw`].
    ///
    /// [`gain_to_raw`]: super::controls::gain_to_raw
    pub gain_raw_per_unity: Option<f64>,
    /// How long [`Camera::next_frame`] waits for a frame. It is raised to at
    /// least 3 × the longest exposure plus one frame interval.
    ///
    /// [`Camera::next_frame`]: crate::camera::Camera::next_frame
    pub timeout: Duration,
}

impl V4l2Options {
    /// Defaults: 640×480, YUYV then MJPEG, 4 buffers, controls left alone,
    /// 2 s timeout.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        V4l2Options {
            path: path.into(),
            width: 640,
            height: 480,
            formats: vec![PixelFormat::Yuyv, PixelFormat::Mjpeg],
            buffer_count: 4,
            power_line_hz: None,
            dynamic_framerate: None,
            gain_raw_per_unity: None,
            timeout: Duration::from_secs(2),
        }
    }
}
