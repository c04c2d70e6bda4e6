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
    /// The HTTP API (`service::http`): empty (off, the default), or the
    /// address to listen on, `127.0.0.1:8180`. Beyond loopback it needs
    /// `http_token`.
    pub http: String,
    /// The HTTP API's token (16 characters or more). Empty: on loopback the
    /// daemon makes one at start and writes it beside the socket
    /// (`http-token`, mode 0600).
    pub http_token: String,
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
            http: String::new(),
            http_token: String::new(),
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

    /// `service.http` parsed: `None` when off.
    pub fn http_addr(&self) -> Result<Option<std::net::SocketAddr>, ConfigError> {
        let text = self.http.trim();
        if text.is_empty() {
            return Ok(None);
        }
        let addr: std::net::SocketAddr = text.parse().map_err(|_| {
            ConfigError::invalid(
                "service.http",
                format!("{text:?} is not an address and port: use e.g. \"127.0.0.1:8180\""),
            )
        })?;
        if addr.ip().is_unspecified() {
            return Err(ConfigError::invalid(
                "service.http",
                format!(
                    "{addr} listens on every address, but the Host check must know the one browsers use: \
                     give the rig's own address, e.g. \"192.168.1.5:{}\"",
                    addr.port()
                ),
            ));
        }
        if !addr.ip().is_loopback() && self.http_token.is_empty() {
            return Err(ConfigError::invalid(
                "service.http_token",
                format!("serving HTTP on {addr}, beyond loopback, needs a token: set service.http_token"),
            ));
        }
        Ok(Some(addr))
    }

    /// Checks values that parse but make no sense.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.http_addr()?;
        let t = &self.http_token;
        if !t.is_empty() && (t.len() < 16 || !t.chars().all(|c| c.is_ascii_graphic())) {
            return Err(ConfigError::invalid(
                "service.http_token",
                "must be 16 or more printable ASCII characters (no spaces)",
            ));
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn with(http: &str, token: &str) -> ServiceSection {
        ServiceSection {
            http: http.into(),
            http_token: token.into(),
            ..Default::default()
        }
    }

    #[test]
    fn http_is_off_by_default_and_needs_a_token_beyond_loopback() {
        assert_eq!(ServiceSection::default().http_addr().unwrap(), None);
        assert!(
            with("127.0.0.1:8180", "").validate().is_ok(),
            "loopback: the daemon makes a token"
        );
        assert!(with("[::1]:8180", "").validate().is_ok());
        let e = with("192.168.1.5:8180", "").validate().unwrap_err().to_string();
        assert!(e.contains("service.http_token") && e.contains("beyond loopback"), "{e}");
        let e = with("0.0.0.0:8180", "0123456789abcdef")
            .validate()
            .unwrap_err()
            .to_string();
        assert!(e.contains("every address") && e.contains("192.168.1.5:8180"), "{e}");
        assert!(with("192.168.1.5:8180", "0123456789abcdef").validate().is_ok());
        for (http, token, key) in [
            ("localhost", "", "service.http"),
            ("127.0.0.1:8180", "short", "service.http_token"),
            ("127.0.0.1:8180", "has a space in it!", "service.http_token"),
        ] {
            let e = with(http, token).validate().unwrap_err().to_string();
            assert!(e.contains(key), "{http} {token}: {e}");
        }
    }
}
