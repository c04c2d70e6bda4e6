//! The simulated shutter port: an in-memory [`LinePort`] with a virtual
//! clock, modelling the modem lines itself (a PTY rejects DTR/RTS).
//!
//! In: a [`SimPortConfig`] — the device side ([`SimDevice`]: a microcontroller
//! that parses the `FOCUS` / `FIRE <ms>` / `RELEASE` protocol, or direct
//! wiring where the lines drive the camera's contacts), the open-glitch length
//! and fault injection — and a [`ShotSink`] that receives every shot. Out:
//! [`ShotEvent`]s (how long the shutter contact was closed) delivered to the
//! sink, and a [`SimProbe`] log of every line/contact [`Transition`] with its
//! virtual timestamp, every line received and every shot, for tests.
//!
//! What it models (see [`crate::shutter`] for the hardware):
//! - **the open glitch**: at open (t = 0) RTS and DTR both go high, and stay
//!   high for [`SimPortConfig::open_glitch`] of virtual time until user code
//!   can lower them. With direct wiring this closes the shutter contact: one
//!   spurious [`ShotEvent`] when the line drops. With the microcontroller,
//!   DTR rising resets it: it boots for `boot_time`, drops anything written
//!   meanwhile, then prints `READY` (if it has a banner);
//! - **time**: [`LinePort::sleep`] and `FIRE <ms>` advance the virtual clock
//!   exactly, so held times are exact and tests take no wall time. Jitter is
//!   the camera body's business (the simulated DSLR body adds it);
//! - **faults**: the microcontroller refuses every command
//!   ([`SimPortConfig::refuse`]); the port goes away after N writes (`write_line`, `set_rts`
//!   and `set_dtr` each count one); from then on every call returns
//!   [`CameraError::Disconnected`] naming the port.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use tracing::debug;

use super::{BootWait, Line, LinePort, SerialShutter, ShutterTiming, Wiring};
use crate::error::CameraError;

/// A signal whose transitions the simulator records.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Signal {
    /// The port's RTS line.
    Rts,
    /// The port's DTR line.
    Dtr,
    /// The camera's focus (half-press) contact.
    Focus,
    /// The camera's shutter (full-press) contact.
    Shutter,
}

/// One level change, at a virtual time since the port was opened.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    /// Virtual time since open.
    pub at: Duration,
    /// Which signal.
    pub signal: Signal,
    /// The new level (`true` = asserted / contact closed).
    pub level: bool,
}

/// One shot: the shutter contact closed for `held`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShotEvent {
    /// Shots since open, from 0 (the open glitch's shot included).
    pub index: u64,
    /// Virtual time the contact closed.
    pub at: Duration,
    /// How long it stayed closed.
    pub held: Duration,
}

/// Receives each shot (the simulated camera body).
pub type ShotSink = Box<dyn FnMut(ShotEvent) -> Result<(), CameraError> + Send>;

/// The device side of the simulated port.
#[derive(Clone, Debug, PartialEq)]
pub enum SimDevice {
    /// A microcontroller speaking the line protocol.
    Microcontroller {
        /// Whether it prints `READY` once booted.
        banner: bool,
        /// Time from reset (DTR rising) to ready.
        boot_time: Duration,
    },
    /// Optocouplers on the lines: asserted = contact closed.
    Direct {
        /// The line wired to focus.
        focus: Option<Line>,
        /// The line wired to the shutter.
        shutter: Line,
    },
}

impl SimDevice {
    /// The device a [`Wiring`] expects (a 1.6 s boot, like an Uno's bootloader).
    pub fn for_wiring(wiring: &Wiring) -> Self {
        match wiring {
            Wiring::Protocol { boot, .. } => SimDevice::Microcontroller {
                banner: matches!(boot, BootWait::Banner { .. }),
                boot_time: Duration::from_millis(1600),
            },
            Wiring::Direct { focus, shutter } => SimDevice::Direct {
                focus: *focus,
                shutter: *shutter,
            },
        }
    }
}

/// Configuration of a [`SimLinePort`].
#[derive(Clone, Debug, PartialEq)]
pub struct SimPortConfig {
    /// Port name used in errors.
    pub name: String,
    /// The device side.
    pub device: SimDevice,
    /// How long both lines stay high after open before user code runs.
    pub open_glitch: Duration,
    /// Fault: the port goes away after this many writes.
    pub disconnect_after_writes: Option<usize>,
    /// Fault: the microcontroller answers `ERR <text>` to every command (its
    /// camera cable is unplugged, say).
    pub refuse: Option<String>,
}

impl SimPortConfig {
    /// `sim-shutter` with `device`, a 5 ms open glitch and no faults.
    pub fn new(device: SimDevice) -> Self {
        SimPortConfig {
            name: "sim-shutter".into(),
            device,
            open_glitch: Duration::from_millis(5),
            disconnect_after_writes: None,
            refuse: None,
        }
    }
}

/// What the simulated port saw; read by tests through a [`SimProbe`].
#[derive(Clone, Debug, Default)]
pub struct SimLog {
    /// Every line and contact transition.
    pub transitions: Vec<Transition>,
    /// Every shot delivered to the sink.
    pub shots: Vec<ShotEvent>,
    /// Lines the device received (and acted on).
    pub received: Vec<String>,
    /// Lines written while the microcontroller was still booting (lost).
    pub lost_in_boot: Vec<String>,
}

/// Shared handle on a [`SimLog`] (a test probe, not the port being shared).
#[derive(Clone, Debug, Default)]
pub struct SimProbe(Arc<Mutex<SimLog>>);

impl SimProbe {
    /// Locks the log (a poisoned lock still yields the data).
    pub fn log(&self) -> MutexGuard<'_, SimLog> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// An in-memory serial port with simulated lines and device.
pub struct SimLinePort {
    cfg: SimPortConfig,
    now: Duration,
    rts: bool,
    dtr: bool,
    focus: bool,
    shutter: bool,
    pressed_at: Duration,
    shots: u64,
    ready_at: Duration,
    outbox: VecDeque<(Duration, String)>,
    writes: usize,
    gone: bool,
    sink: ShotSink,
    probe: SimProbe,
}

impl SimLinePort {
    /// Opens the port: both lines go high at t = 0 (the glitch), and the
    /// virtual clock advances by `open_glitch` before this returns.
    pub fn open(cfg: SimPortConfig, sink: ShotSink) -> (Self, SimProbe) {
        let probe = SimProbe::default();
        let mut p = SimLinePort {
            cfg,
            now: Duration::ZERO,
            rts: false,
            dtr: false,
            focus: false,
            shutter: false,
            pressed_at: Duration::ZERO,
            shots: 0,
            ready_at: Duration::ZERO,
            outbox: VecDeque::new(),
            writes: 0,
            gone: false,
            sink,
            probe: probe.clone(),
        };
        // Raising lines on open cannot fail: no shot ends here.
        let _ = p.line_changed(Line::Rts, true);
        let _ = p.line_changed(Line::Dtr, true);
        p.now += p.cfg.open_glitch;
        (p, probe)
    }

    /// The virtual clock.
    pub fn now(&self) -> Duration {
        self.now
    }

    fn record(&self, signal: Signal, level: bool) {
        let at = self.now;
        self.probe.log().transitions.push(Transition { at, signal, level });
    }

    fn gone_error(&self) -> CameraError {
        CameraError::Disconnected {
            camera: self.cfg.name.clone(),
            detail: format!(
                "simulated fault: the serial port went away (EIO) after {} writes",
                self.cfg.disconnect_after_writes.unwrap_or(0)
            ),
        }
    }

    fn count_write(&mut self) -> Result<(), CameraError> {
        if self.gone {
            return Err(self.gone_error());
        }
        self.writes += 1;
        if self.cfg.disconnect_after_writes.is_some_and(|n| self.writes > n) {
            self.gone = true;
            return Err(self.gone_error());
        }
        Ok(())
    }

    /// Sets the camera's contacts, delivering a shot when the shutter opens.
    fn set_contacts(&mut self, focus: bool, shutter: bool) -> Result<(), CameraError> {
        if focus != self.focus {
            self.focus = focus;
            self.record(Signal::Focus, focus);
        }
        if shutter == self.shutter {
            return Ok(());
        }
        self.shutter = shutter;
        self.record(Signal::Shutter, shutter);
        if shutter {
            self.pressed_at = self.now;
            return Ok(());
        }
        let ev = ShotEvent {
            index: self.shots,
            at: self.pressed_at,
            held: self.now - self.pressed_at,
        };
        self.shots += 1;
        debug!(port = %self.cfg.name, ?ev, "simulated shot");
        self.probe.log().shots.push(ev);
        (self.sink)(ev)
    }

    fn line_changed(&mut self, line: Line, level: bool) -> Result<(), CameraError> {
        let (old, signal) = match line {
            Line::Rts => (std::mem::replace(&mut self.rts, level), Signal::Rts),
            Line::Dtr => (std::mem::replace(&mut self.dtr, level), Signal::Dtr),
        };
        if old == level {
            return Ok(());
        }
        self.record(signal, level);
        match self.cfg.device.clone() {
            SimDevice::Direct { focus, shutter } => {
                let level_of = |l: Line| if l == Line::Rts { self.rts } else { self.dtr };
                let f = focus.is_some_and(level_of);
                let s = level_of(shutter);
                self.set_contacts(f, s)
            }
            SimDevice::Microcontroller { banner, boot_time } => {
                if line == Line::Dtr && level {
                    // Auto-reset: outputs off, boot, banner.
                    self.outbox.clear();
                    self.ready_at = self.now + boot_time;
                    if banner {
                        self.outbox.push_back((self.ready_at, "READY".into()));
                    }
                    self.set_contacts(false, false)?;
                }
                Ok(())
            }
        }
    }

    fn microcontroller(&mut self, line: &str) -> Result<(), CameraError> {
        if self.now < self.ready_at {
            self.probe.log().lost_in_boot.push(line.to_string());
            return Ok(());
        }
        self.probe.log().received.push(line.to_string());
        if let Some(text) = &self.cfg.refuse {
            self.outbox.push_back((self.now, format!("ERR {text}")));
            return Ok(());
        }
        let mut words = line.split_whitespace();
        let reply = match (words.next(), words.next(), words.next()) {
            (Some("FOCUS"), None, _) => {
                self.set_contacts(true, self.shutter)?;
                "OK".to_string()
            }
            (Some("FIRE"), Some(ms), None) => match ms.parse::<u64>() {
                Ok(ms) => {
                    self.set_contacts(self.focus, true)?;
                    self.now += Duration::from_millis(ms);
                    self.set_contacts(self.focus, false)?;
                    "OK".to_string()
                }
                Err(_) => format!("ERR bad duration {ms:?}"),
            },
            (Some("RELEASE"), None, _) => {
                self.set_contacts(false, false)?;
                "OK".to_string()
            }
            _ => format!("ERR unknown command {line:?}"),
        };
        self.outbox.push_back((self.now, reply));
        Ok(())
    }
}

impl LinePort for SimLinePort {
    fn name(&self) -> &str {
        &self.cfg.name
    }

    fn write_line(&mut self, line: &str) -> Result<(), CameraError> {
        self.count_write()?;
        match self.cfg.device {
            SimDevice::Microcontroller { .. } => self.microcontroller(line.trim()),
            SimDevice::Direct { .. } => Ok(()), // nothing listens to the data lines
        }
    }

    fn read_line(&mut self, timeout: Duration) -> Result<String, CameraError> {
        if self.gone {
            return Err(self.gone_error());
        }
        match self.outbox.front() {
            Some((at, _)) if *at <= self.now + timeout => {
                self.now = self.now.max(*at);
                Ok(self.outbox.pop_front().map(|(_, l)| l).unwrap_or_default())
            }
            _ => {
                self.now += timeout;
                Err(CameraError::Timeout {
                    camera: self.cfg.name.clone(),
                    waited: timeout,
                })
            }
        }
    }

    fn clear_input(&mut self) -> Result<(), CameraError> {
        if self.gone {
            return Err(self.gone_error());
        }
        let now = self.now;
        self.outbox.retain(|(at, _)| *at > now);
        Ok(())
    }

    fn set_rts(&mut self, level: bool) -> Result<(), CameraError> {
        self.count_write()?;
        self.line_changed(Line::Rts, level)
    }

    fn set_dtr(&mut self, level: bool) -> Result<(), CameraError> {
        self.count_write()?;
        self.line_changed(Line::Dtr, level)
    }

    fn sleep(&mut self, d: Duration) {
        self.now += d;
    }
}

/// The simulated shutter: the real [`SerialShutter`] over a [`SimLinePort`]
/// whose device matches `wiring` unless `port.device` says otherwise. Opening
/// happens here, so with direct wiring the open glitch's shot reaches `sink`
/// before this returns.
pub fn sim_shutter(
    wiring: Wiring,
    timing: ShutterTiming,
    port: SimPortConfig,
    sink: ShotSink,
) -> Result<(SerialShutter, SimProbe), CameraError> {
    let (p, probe) = SimLinePort::open(port, sink);
    let shutter = SerialShutter::new(Box::new(p), wiring, timing)?;
    Ok((shutter, probe))
}

#[cfg(test)]
mod tests;
