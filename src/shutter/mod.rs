//! Shutters: firing a DSLR through a USB-serial cable.
//!
//! In: an open serial line ([`LinePort`]: a real port, [`serial::SerialLinePort`],
//! or the simulator's [`sim::SimLinePort`]), a [`Wiring`] and a
//! [`ShutterTiming`]. Out: shutter presses — a half-press (focus), a press held
//! for a given time (bulb, or a short press for a body-timed shot) and a
//! release — or a typed [`CameraError`] naming the port
//! ([`CameraError::Disconnected`] when the port goes away).
//!
//! # Opening a serial port fires a directly wired shutter
//!
//! **Linux raises both DTR and RTS on every `open()` of a tty, before any user
//! code runs** (the tty layer's `tty_port_raise_dtr_rts`, and `HUPCL` drops
//! them again on the last close). Nothing in user space can prevent it: even
//! `serialport`'s `dtr_on_open(false)` only lowers DTR *after* the open. So:
//!
//! - **Default wiring, [`Wiring::Protocol`]**: a microcontroller (Arduino
//!   class) sits between the port and the camera's remote socket and speaks a
//!   line protocol: `FOCUS`, `FIRE <ms>`, `RELEASE`, each answered `OK` or
//!   `ERR <text>`. DTR rising on open resets an Arduino (its auto-reset
//!   capacitor), which is harmless: the firmware boots with its outputs off,
//!   and [`SerialShutter::new`] waits for its `READY` banner (or a fixed boot
//!   delay, [`BootWait`]) and then discards whatever the boot printed.
//! - **Direct wiring, [`Wiring::Direct`]**: an opto-isolated cable whose
//!   optocouplers are driven by RTS and DTR (one line = focus, the other =
//!   shutter, configurable). The open glitch presses the shutter for the few
//!   milliseconds until [`SerialShutter::new`] lowers the lines, so **the port
//!   must be opened exactly once, at daemon start-up, before the camera is
//!   armed, and held open for the daemon's lifetime**. The DSLR backend
//!   ([`crate::camera::dslr::DslrCamera`]) takes an already open shutter and
//!   snapshots its watch folder only afterwards, so a frame fired by the
//!   glitch is never taken as a bracket frame. Never reopen the port per shot
//!   or per job (the daemon holds it in a [`held::HeldShutter`] and lends it
//!   to each job's camera; it reopens only a port that was lost), and never
//!   let another program (a serial monitor, ModemManager) open it: each open
//!   is a shot. udev rules give the port a stable name and
//!   permissions only; they never open it.
//!
//! # Timing
//!
//! Every shot ([`Shutter::shoot`]) is: focus (half-press), wait
//! [`ShutterTiming::focus_lead`] so the body wakes and meters, press for
//! `hold`, release. In bulb mode `hold` is the exposure; in body mode it is a
//! short press and the body times the exposure. Direct wiring times the hold
//! on the host (scheduler and USB latency add jitter, a few ms); the protocol
//! wiring times it on the microcontroller and answers `OK` once the shutter
//! is released again.
//!
//! Sources: Linux `drivers/tty/tty_port.c` (DTR/RTS raised in
//! `tty_port_block_til_ready`/open); Arduino auto-reset (DTR through 100 nF to
//! `RESET`); Canon/Nikon remote sockets (focus and shutter contacts to
//! ground).

use std::time::Duration;

use tracing::{debug, info, warn};

use crate::error::CameraError;

pub mod held;
pub mod serial;
pub mod sim;

/// A line-oriented serial port with modem-line control.
///
/// Implemented by [`serial::SerialLinePort`] (hardware) and
/// [`sim::SimLinePort`] (in-memory, virtual time). A port that goes away
/// reports [`CameraError::Disconnected`] naming the port.
pub trait LinePort: Send {
    /// The port's name (its path or udev symlink), used in errors.
    fn name(&self) -> &str;
    /// Writes `line` followed by `\n`.
    fn write_line(&mut self, line: &str) -> Result<(), CameraError>;
    /// Reads one line (without `\r\n`), waiting at most `timeout`.
    /// [`CameraError::Timeout`] when none arrives in time.
    fn read_line(&mut self, timeout: Duration) -> Result<String, CameraError>;
    /// Discards received input not read yet (boot chatter).
    fn clear_input(&mut self) -> Result<(), CameraError>;
    /// Asserts (`true`) or de-asserts RTS.
    fn set_rts(&mut self, level: bool) -> Result<(), CameraError>;
    /// Asserts (`true`) or de-asserts DTR.
    fn set_dtr(&mut self, level: bool) -> Result<(), CameraError>;
    /// Waits `d`. Real ports sleep; the simulator advances its virtual clock,
    /// so that timed presses are exact and tests take no wall time.
    fn sleep(&mut self, d: Duration) {
        std::thread::sleep(d);
    }
}

/// A modem-control line of a serial port.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Line {
    /// Request To Send.
    Rts,
    /// Data Terminal Ready.
    Dtr,
}

/// How [`SerialShutter::new`] waits out the microcontroller's reset on open.
#[derive(Clone, Debug, PartialEq)]
pub enum BootWait {
    /// Wait for a line equal to `text` (e.g. `READY`), at most `timeout`.
    Banner {
        /// The banner line the firmware prints when booted.
        text: String,
        /// Longest wait.
        timeout: Duration,
    },
    /// Firmware without a banner: sleep this long (an Uno's bootloader takes
    /// ~1.6 s; 2 s is safe), then discard any input.
    Delay(Duration),
}

impl Default for BootWait {
    fn default() -> Self {
        BootWait::Banner {
            text: "READY".into(),
            timeout: Duration::from_secs(5),
        }
    }
}

/// How the port drives the camera's remote-release contacts.
#[derive(Clone, Debug, PartialEq)]
pub enum Wiring {
    /// The default: a microcontroller speaking `FOCUS` / `FIRE <ms>` /
    /// `RELEASE`, each answered `OK` or `ERR <text>`.
    Protocol {
        /// How to wait out the reset caused by opening the port.
        boot: BootWait,
        /// Longest wait for an `OK` (beyond the hold, for `FIRE`).
        reply_timeout: Duration,
    },
    /// Optocouplers on the modem lines, active when asserted. See the module
    /// docs: the open glitch fires the shutter.
    Direct {
        /// The line wired to focus (half-press), if any.
        focus: Option<Line>,
        /// The line wired to the shutter (full press).
        shutter: Line,
    },
}

impl Default for Wiring {
    fn default() -> Self {
        Wiring::Protocol {
            boot: BootWait::default(),
            reply_timeout: Duration::from_secs(2),
        }
    }
}

/// Timing of a shot.
#[derive(Clone, Debug, PartialEq)]
pub struct ShutterTiming {
    /// Half-press before the full press, so the body wakes up (default 300 ms).
    pub focus_lead: Duration,
}

impl Default for ShutterTiming {
    fn default() -> Self {
        ShutterTiming {
            focus_lead: Duration::from_millis(300),
        }
    }
}

/// Something that presses a camera's shutter button.
pub trait Shutter: Send {
    /// The port's name, for errors and logs.
    fn id(&self) -> &str;
    /// Half-presses (focus and metering) and keeps it pressed.
    fn focus(&mut self) -> Result<(), CameraError>;
    /// Fully presses the shutter for `hold`, then lets the shutter contact go
    /// (focus stays as it was). Returns once the press has ended.
    fn fire(&mut self, hold: Duration) -> Result<(), CameraError>;
    /// Releases everything.
    fn release(&mut self) -> Result<(), CameraError>;
    /// One whole shot: focus, wait the focus lead, fire for `hold`, release.
    /// The release is attempted even when firing failed; the first error wins.
    fn shoot(&mut self, hold: Duration) -> Result<(), CameraError>;
}

/// A shutter on a serial port, with either [`Wiring`].
pub struct SerialShutter {
    port: Box<dyn LinePort>,
    wiring: Wiring,
    timing: ShutterTiming,
    id: String,
}

impl SerialShutter {
    /// Takes an **already open** port and makes the shutter safe and ready:
    /// with direct wiring it lowers both lines at once (ending the open
    /// glitch); with the protocol it waits out the microcontroller's reset.
    ///
    /// Call it once at start-up, before the camera is armed (module docs).
    pub fn new(port: Box<dyn LinePort>, wiring: Wiring, timing: ShutterTiming) -> Result<Self, CameraError> {
        let id = port.name().to_string();
        let mut s = SerialShutter {
            port,
            wiring,
            timing,
            id,
        };
        match s.wiring.clone() {
            Wiring::Direct { focus, shutter } => {
                if focus == Some(shutter) {
                    return Err(CameraError::Unsupported {
                        camera: s.id.clone(),
                        what: "use one line for both focus and shutter (wire them to different lines)".into(),
                    });
                }
                // Shutter line first: it is the one that takes pictures.
                s.set_line(shutter, false)?;
                let other = match shutter {
                    Line::Rts => Line::Dtr,
                    Line::Dtr => Line::Rts,
                };
                s.set_line(other, false)?;
                warn!(
                    port = %s.id,
                    "direct RTS/DTR shutter wiring: opening the port raised both lines and may have \
                     fired one spurious shot; keep this port open for the daemon's lifetime"
                );
            }
            Wiring::Protocol { boot, .. } => s.wait_boot(&boot)?,
        }
        info!(port = %s.id, wiring = ?s.wiring, "shutter ready");
        Ok(s)
    }

    /// The wiring in use.
    pub fn wiring(&self) -> &Wiring {
        &self.wiring
    }

    fn set_line(&mut self, line: Line, level: bool) -> Result<(), CameraError> {
        match line {
            Line::Rts => self.port.set_rts(level),
            Line::Dtr => self.port.set_dtr(level),
        }
    }

    fn wait_boot(&mut self, boot: &BootWait) -> Result<(), CameraError> {
        match boot {
            BootWait::Delay(d) => {
                debug!(port = %self.id, delay = ?d, "waiting for the trigger to boot");
                self.port.sleep(*d);
            }
            BootWait::Banner { text, timeout } => {
                let mut left = *timeout;
                loop {
                    let t0 = std::time::Instant::now();
                    match self.port.read_line(left) {
                        Ok(line) if line.trim() == text => break,
                        Ok(line) => debug!(port = %self.id, %line, "boot output ignored"),
                        Err(CameraError::Timeout { .. }) => {
                            return Err(CameraError::BadData {
                                camera: self.id.clone(),
                                detail: format!(
                                    "shutter trigger printed no {text:?} banner within {timeout:?}; \
                                     check that its firmware is flashed and the baud rate matches, \
                                     or configure a boot delay for firmware without a banner"
                                ),
                            })
                        }
                        Err(e) => return Err(e),
                    }
                    left = left.saturating_sub(t0.elapsed().max(Duration::from_millis(1)));
                }
            }
        }
        self.port.clear_input()
    }

    /// Sends one protocol command and waits for its `OK`.
    fn command(&mut self, cmd: &str, timeout: Duration) -> Result<(), CameraError> {
        self.port.write_line(cmd)?;
        loop {
            let line = self.port.read_line(timeout).map_err(|e| match e {
                CameraError::Timeout { waited, .. } => CameraError::Timeout {
                    camera: format!("{} (no answer to {cmd:?})", self.id),
                    waited,
                },
                e => e,
            })?;
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            if line == "OK" {
                return Ok(());
            }
            let detail = if let Some(text) = line.strip_prefix("ERR") {
                format!("shutter trigger refused {cmd:?}: {}", text.trim())
            } else if line == "READY" {
                format!(
                    "shutter trigger reset while handling {cmd:?} (power brown-out, or another \
                     program opened the port)"
                )
            } else {
                format!("unexpected answer {line:?} to {cmd:?}; check the baud rate and firmware")
            };
            return Err(CameraError::BadData {
                camera: self.id.clone(),
                detail,
            });
        }
    }

    fn reply_timeout(&self) -> Duration {
        match &self.wiring {
            Wiring::Protocol { reply_timeout, .. } => *reply_timeout,
            Wiring::Direct { .. } => Duration::ZERO,
        }
    }
}

impl Shutter for SerialShutter {
    fn id(&self) -> &str {
        &self.id
    }

    fn focus(&mut self) -> Result<(), CameraError> {
        match self.wiring {
            Wiring::Protocol { .. } => self.command("FOCUS", self.reply_timeout()),
            Wiring::Direct { focus, .. } => match focus {
                Some(line) => self.set_line(line, true),
                None => Ok(()),
            },
        }
    }

    fn fire(&mut self, hold: Duration) -> Result<(), CameraError> {
        match self.wiring {
            Wiring::Protocol { .. } => {
                let ms = hold.as_millis().max(1);
                let timeout = hold + self.reply_timeout();
                self.command(&format!("FIRE {ms}"), timeout)
            }
            Wiring::Direct { shutter, .. } => {
                self.set_line(shutter, true)?;
                self.port.sleep(hold);
                self.set_line(shutter, false)
            }
        }
    }

    fn release(&mut self) -> Result<(), CameraError> {
        match self.wiring {
            Wiring::Protocol { .. } => self.command("RELEASE", self.reply_timeout()),
            Wiring::Direct { focus, shutter } => {
                self.set_line(shutter, false)?;
                match focus {
                    Some(line) => self.set_line(line, false),
                    None => Ok(()),
                }
            }
        }
    }

    fn shoot(&mut self, hold: Duration) -> Result<(), CameraError> {
        debug!(port = %self.id, ?hold, "shot");
        let fired = self.focus().and_then(|()| {
            self.port.sleep(self.timing.focus_lead);
            self.fire(hold)
        });
        let released = self.release();
        fired.and(released)
    }
}

impl Drop for SerialShutter {
    fn drop(&mut self) {
        if let Err(e) = self.release() {
            debug!(port = %self.id, error = %e, "release on drop failed");
        }
    }
}

#[cfg(test)]
mod tests;
