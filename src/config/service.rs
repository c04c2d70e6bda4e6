//! `[service]`: `lightprobe serve`'s socket, queue and device watch.

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::camera::usb::UsbId;
use crate::error::ConfigError;

/// `lightprobe serve`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceSection {
    /// The Unix socket of the API (mode 0660).
    pub socket: PathBuf,
    /// The socket's group (a name from /etc/group or a number); empty:
    /// the daemon's own.
    pub socket_group: String,
    /// Longest request line, bytes.
    pub max_request_bytes: usize,
    /// Capture jobs that may wait behind the running one.
    pub queue: usize,
    /// The camera's USB device to watch for hot-plug and to reset when it
    /// hangs: `auto` (the V4L2 node's, read from sysfs at start; the
    /// simulator's for `sim`), `off`, or `VID:PID` (`046d:082d`).
    pub camera_usb: String,
    /// How often the USB bus is listed, ms.
    pub usb_poll_ms: u64,
    /// How long a job waits for an unplugged camera to come back, seconds.
    pub reconnect_wait_s: f64,
    /// A V4L2 camera that sends no frame for this long is hung: its USB
    /// port is reset and the job retried, seconds. (Raised to 3× the
    /// longest exposure plus a frame.)
    pub hung_camera_s: f64,
}

impl Default for ServiceSection {
    fn default() -> Self {
        ServiceSection {
            socket: "/run/lightprobe/api.sock".into(),
            socket_group: String::new(),
            max_request_bytes: 65_536,
            queue: 8,
            camera_usb: "auto".into(),
            usb_poll_ms: 500,
            reconnect_wait_s: 30.0,
            hung_camera_s: 10.0,
        }
    }
}

/// What `service.camera_usb` asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraUsb {
    /// Found from the camera at start.
    Auto,
    /// No watch, no reset.
    Off,
    /// This device.
    Id(UsbId),
}

impl ServiceSection {
    /// `camera_usb`, parsed.
    pub fn camera_usb(&self) -> Result<CameraUsb, ConfigError> {
        match self.camera_usb.trim() {
            "auto" => Ok(CameraUsb::Auto),
            "off" => Ok(CameraUsb::Off),
            s => UsbId::parse(s).map(CameraUsb::Id).ok_or_else(|| {
                ConfigError::invalid(
                    "service.camera_usb",
                    format!("{s:?} is not `auto`, `off` or VID:PID in hexadecimal (046d:082d)"),
                )
            }),
        }
    }

    /// The reconnect wait.
    pub fn reconnect_wait(&self) -> Duration {
        Duration::from_secs_f64(self.reconnect_wait_s)
    }

    /// Checks values that parse but make no sense.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(64..=16 << 20).contains(&self.max_request_bytes) {
            return Err(ConfigError::invalid(
                "service.max_request_bytes",
                format!("{} must be 64 bytes to 16 MiB", self.max_request_bytes),
            ));
        }
        if !(1..=1000).contains(&self.queue) {
            return Err(ConfigError::invalid(
                "service.queue",
                format!("{} must be 1 to 1000", self.queue),
            ));
        }
        if self.socket.as_os_str().is_empty() {
            return Err(ConfigError::invalid("service.socket", "must name a socket path"));
        }
        self.camera_usb()?;
        if !(10..=60_000).contains(&self.usb_poll_ms) {
            return Err(ConfigError::invalid(
                "service.usb_poll_ms",
                format!("{} must be 10 to 60000 ms", self.usb_poll_ms),
            ));
        }
        for (key, v, max) in [
            ("service.reconnect_wait_s", self.reconnect_wait_s, 86_400.0),
            ("service.hung_camera_s", self.hung_camera_s, 3_600.0),
        ] {
            if !(v > 0.0 && v <= max) {
                return Err(ConfigError::invalid(
                    key,
                    format!("{v} must be above 0 and at most {max} s"),
                ));
            }
        }
        Ok(())
    }
}
