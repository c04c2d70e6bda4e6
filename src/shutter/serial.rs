//! [`LinePort`] on a real serial port, through crate `serialport` 4.
//!
//! In: a device path — a udev symlink such as `/dev/lightprobe-shutter` is
//! preferred to `/dev/ttyUSB0`, whose number changes with plug order — and a
//! baud rate. Out: line reads and writes and RTS/DTR control, with errors
//! mapped to [`CameraError`]s that name the port:
//! - the port going away (USB unplugged: `EIO`, `ENODEV`, `ENXIO`, a hang-up
//!   or broken pipe, or a read of zero bytes) → [`CameraError::Disconnected`];
//! - a port that rejects modem-line control (a PTY: `ENOTTY`/`EINVAL`) →
//!   [`CameraError::Unsupported`];
//! - anything else → [`CameraError::Device`] with the OS error.
//!
//! **Opening the port raises DTR and RTS** (Linux, before any user code): see
//! [`crate::shutter`]. Open it once at start-up and keep the
//! [`SerialLinePort`] for the daemon's lifetime.
//!
//! Sources: `serialport` 4.10 (`posix/tty.rs`, `posix/poll.rs`: a hang-up is
//! reported as `BrokenPipe`, other errno values as their `nix` descriptions).

use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use tracing::info;

use super::LinePort;
use crate::error::CameraError;

/// A [`LinePort`] on a serial device.
pub struct SerialLinePort {
    port: Box<dyn serialport::SerialPort>,
    name: String,
    pending: Vec<u8>,
}

impl SerialLinePort {
    /// Opens `path` at `baud` (8N1, no flow control). The open itself raises
    /// DTR and RTS (module docs).
    pub fn open(path: &str, baud: u32) -> Result<Self, CameraError> {
        let target = crate::io::links::resolve(std::path::Path::new(path))
            .map(|p| p.display().to_string())
            .unwrap_or_else(|_| path.to_string());
        let port = serialport::new(path, baud)
            .timeout(Duration::from_millis(100))
            .open()
            .map_err(|e| map_serial(path, "open the serial port", e))?;
        info!(port = path, %target, baud, "serial port opened (DTR/RTS were raised by the open)");
        Ok(Self::from_port(port, path))
    }

    /// Wraps an already open port (e.g. one end of `serialport::TTYPort::pair`).
    pub fn from_port(port: Box<dyn serialport::SerialPort>, name: &str) -> Self {
        SerialLinePort {
            port,
            name: name.to_string(),
            pending: Vec::new(),
        }
    }

    fn take_line(&mut self) -> Option<String> {
        let end = self.pending.iter().position(|&b| b == b'\n')?;
        let rest = self.pending.split_off(end + 1);
        let line = std::mem::replace(&mut self.pending, rest);
        let text = String::from_utf8_lossy(&line);
        Some(text.trim_end_matches(['\r', '\n']).to_string())
    }
}

/// Whether an I/O error means the device has gone away.
fn is_gone(e: &io::Error) -> bool {
    use io::ErrorKind as K;
    if matches!(
        e.kind(),
        K::BrokenPipe | K::NotConnected | K::ConnectionReset | K::ConnectionAborted | K::UnexpectedEof
    ) {
        return true;
    }
    // errno values 5 (EIO), 6 (ENXIO), 19 (ENODEV); serialport passes them
    // on as text.
    if matches!(e.raw_os_error(), Some(5 | 6 | 19)) {
        return true;
    }
    let msg = e.to_string();
    ["I/O error", "Input/output error", "No such device", "Broken pipe"]
        .iter()
        .any(|m| msg.contains(m))
}

fn is_rejected_ioctl(msg: &str) -> bool {
    msg.contains("Inappropriate ioctl") || msg.contains("Invalid argument")
}

/// Maps an I/O error on `port` while doing `what`.
pub(crate) fn map_io(port: &str, what: &str, e: io::Error) -> CameraError {
    if is_gone(&e) {
        CameraError::Disconnected {
            camera: port.to_string(),
            detail: format!("serial port went away while trying to {what} ({e})"),
        }
    } else if e.kind() == io::ErrorKind::NotFound {
        CameraError::Disconnected {
            camera: port.to_string(),
            detail: format!("serial port not present ({e}); is the cable plugged in?"),
        }
    } else {
        CameraError::Device {
            camera: port.to_string(),
            context: what.to_string(),
            source: e,
        }
    }
}

fn map_serial(port: &str, what: &str, e: serialport::Error) -> CameraError {
    if e.kind() == serialport::ErrorKind::NoDevice && what.starts_with("open") {
        return CameraError::Device {
            camera: port.to_string(),
            context: format!("{what} (busy: another program holds it)"),
            source: io::Error::from(e),
        };
    }
    if e.kind() == serialport::ErrorKind::Io(io::ErrorKind::PermissionDenied) {
        return CameraError::Device {
            camera: port.to_string(),
            context: format!("{what} (add the user to group dialout, or install the udev rule)"),
            source: io::Error::from(e),
        };
    }
    let line_control = what == "set RTS" || what == "set DTR";
    if line_control && is_rejected_ioctl(&e.description) {
        return CameraError::Unsupported {
            camera: port.to_string(),
            what: format!("{what}: the port rejects modem-line control (a PTY?); use the simulator"),
        };
    }
    map_io(port, what, io::Error::from(e))
}

impl LinePort for SerialLinePort {
    fn name(&self) -> &str {
        &self.name
    }

    fn write_line(&mut self, line: &str) -> Result<(), CameraError> {
        let mut bytes = line.as_bytes().to_vec();
        bytes.push(b'\n');
        self.port
            .write_all(&bytes)
            .and_then(|()| self.port.flush())
            .map_err(|e| map_io(&self.name, &format!("write {line:?}"), e))
    }

    fn read_line(&mut self, timeout: Duration) -> Result<String, CameraError> {
        let deadline = Instant::now() + timeout;
        let mut buf = [0u8; 256];
        loop {
            if let Some(line) = self.take_line() {
                return Ok(line);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(CameraError::Timeout {
                    camera: self.name.clone(),
                    waited: timeout,
                });
            }
            self.port
                .set_timeout(left.min(Duration::from_millis(200)))
                .map_err(|e| map_serial(&self.name, "set the read timeout", e))?;
            match self.port.read(&mut buf) {
                Ok(0) => {
                    return Err(CameraError::Disconnected {
                        camera: self.name.clone(),
                        detail: "serial port hung up (read returned end of file)".into(),
                    })
                }
                Ok(n) => self.pending.extend_from_slice(&buf[..n]),
                Err(e) if matches!(e.kind(), io::ErrorKind::TimedOut | io::ErrorKind::Interrupted) => {}
                Err(e) => return Err(map_io(&self.name, "read", e)),
            }
        }
    }

    fn clear_input(&mut self) -> Result<(), CameraError> {
        self.pending.clear();
        self.port
            .clear(serialport::ClearBuffer::Input)
            .map_err(|e| map_serial(&self.name, "discard input", e))
    }

    fn set_rts(&mut self, level: bool) -> Result<(), CameraError> {
        self.port
            .write_request_to_send(level)
            .map_err(|e| map_serial(&self.name, "set RTS", e))
    }

    fn set_dtr(&mut self, level: bool) -> Result<(), CameraError> {
        self.port
            .write_data_terminal_ready(level)
            .map_err(|e| map_serial(&self.name, "set DTR", e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_port_is_disconnected_naming_it() {
        let e = SerialLinePort::open("/dev/lightprobe-no-such-port", 115_200)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("/dev/lightprobe-no-such-port"), "{e}");
        assert!(e.contains("disconnected") || e.contains("not present"), "{e}");
    }

    #[test]
    fn io_errors_that_mean_gone_are_classified() {
        for e in [
            io::Error::new(io::ErrorKind::BrokenPipe, "Broken pipe"),
            io::Error::other("I/O error"),
            io::Error::other("No such device"),
            io::Error::from_raw_os_error(5),
        ] {
            assert!(
                matches!(map_io("p", "read", e), CameraError::Disconnected { .. }),
                "gone"
            );
        }
        let denied = io::Error::new(io::ErrorKind::PermissionDenied, "Permission denied");
        assert!(matches!(map_io("p", "open", denied), CameraError::Device { .. }));
    }

    /// Over a PTY pair: lines both ways, modem lines rejected, hang-up →
    /// Disconnected. Skipped where no PTY can be allocated.
    #[test]
    fn pty_lines_and_hangup() {
        let Ok((master, slave)) = serialport::TTYPort::pair() else {
            eprintln!("no PTY available; skipped");
            return;
        };
        let mut dev = SerialLinePort::from_port(Box::new(master), "pty-master");
        let mut host = SerialLinePort::from_port(Box::new(slave), "pty-slave");
        dev.write_line("READY\r").expect("write");
        assert_eq!(host.read_line(Duration::from_secs(2)).expect("read"), "READY");
        host.write_line("FIRE 5").expect("write");
        assert_eq!(dev.read_line(Duration::from_secs(2)).expect("read"), "FIRE 5");
        assert!(matches!(
            host.read_line(Duration::from_millis(50)),
            Err(CameraError::Timeout { .. })
        ));
        // A PTY rejects modem-line control: an error, never a panic.
        if let Err(e) = host.set_rts(true) {
            assert!(e.to_string().contains("pty-slave"), "{e}");
        }
        drop(dev);
        let e = host.read_line(Duration::from_secs(1));
        assert!(matches!(e, Err(CameraError::Disconnected { .. })), "{e:?}");
    }
}
