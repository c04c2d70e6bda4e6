//! Hardware sections of the config: `[v4l2]`, `[dslr]`, `[shutter]`, `[filter]`.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use crate::camera::dslr::DslrMode;
use crate::shutter::Line;

/// V4L2 options.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct V4l2Section {
    /// Device path or udev symlink.
    pub device: PathBuf,
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// `exposure_dynamic_framerate` (auto priority).
    pub dynamic_framerate: Option<bool>,
    /// `power_line_frequency`: 0, 50 or 60.
    pub power_line_hz: Option<u32>,
    /// Raw gain value meaning 1×.
    pub gain_raw_per_unity: f64,
    /// mmap buffers.
    pub buffers: u32,
}

impl Default for V4l2Section {
    fn default() -> Self {
        V4l2Section {
            device: "/dev/video0".into(),
            width: 1280,
            height: 720,
            dynamic_framerate: Some(true),
            power_line_hz: Some(50),
            gain_raw_per_unity: 1.0,
            buffers: 4,
        }
    }
}

/// DSLR options.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DslrSection {
    /// Folder the tether software writes frames into.
    pub watch_dir: PathBuf,
    /// `bulb` (the daemon times the exposure) or `body` (the body does).
    pub mode: DslrMode,
    /// Seconds to wait for a frame to arrive after firing.
    pub timeout_s: f64,
    /// Bulb timing jitter of the body (simulator; also bounds bulb accuracy), ms.
    pub bulb_jitter_ms: f64,
}

impl Default for DslrSection {
    fn default() -> Self {
        DslrSection {
            watch_dir: "incoming".into(),
            mode: DslrMode::Bulb,
            timeout_s: 30.0,
            bulb_jitter_ms: 2.0,
        }
    }
}

/// Serial shutter.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShutterSection {
    /// Port path or udev symlink; `sim` for the simulated port.
    pub port: String,
    /// Baud rate (protocol wiring).
    pub baud: u32,
    /// `protocol` (microcontroller: FOCUS / FIRE ms / RELEASE) or `rts-dtr`.
    pub wiring: ShutterWiring,
    /// Half-press before firing, ms.
    pub focus_lead_ms: u64,
    /// Press length for a body-timed shot, ms.
    pub press_ms: u64,
    /// Direct wiring: the line that fires the shutter (`rts` or `dtr`).
    pub shutter_line: Line,
    /// Direct wiring: the line that half-presses (focus), if wired.
    pub focus_line: Option<Line>,
    /// Protocol wiring: the banner the trigger prints after its reset (empty:
    /// wait a fixed `boot_ms` instead).
    pub boot_banner: String,
    /// Protocol wiring: how long to wait for the banner, or the fixed boot delay, ms.
    pub boot_ms: u64,
}

impl Default for ShutterSection {
    fn default() -> Self {
        ShutterSection {
            port: "sim".into(),
            baud: 115_200,
            wiring: ShutterWiring::Protocol,
            focus_lead_ms: 300,
            press_ms: 100,
            shutter_line: Line::Rts,
            focus_line: Some(Line::Dtr),
            boot_banner: "READY".into(),
            boot_ms: 5000,
        }
    }
}

/// How the shutter cable is wired.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShutterWiring {
    /// A microcontroller trigger speaking FOCUS / FIRE ms / RELEASE.
    #[default]
    Protocol,
    /// Optocouplers straight on the RTS/DTR lines (the open glitch fires).
    RtsDtr,
}

/// Who changes the ND filter.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FilterKind {
    /// No filter changer on a V4L2 or DSLR rig (the simulated camera fits
    /// its own).
    #[default]
    None,
    /// The operator fits it when asked on the terminal.
    Prompt,
    /// The simulated camera's own filter (as `none` on a rig).
    Sim,
}

/// ND filter changer.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FilterSection {
    /// `none`, `prompt` (ask the operator) or `sim`.
    pub kind: FilterKind,
}
