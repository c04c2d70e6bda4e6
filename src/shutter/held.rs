//! A shutter kept open between cameras: the daemon opens the port once and
//! lends the open shutter to each job's camera.
//!
//! In: an open [`Shutter`] ([`HeldShutter::hold`], once per opening of its
//! port). Out: [`LentShutter`]s, one at a time ([`HeldShutter::lend`]),
//! each a [`Shutter`] that a camera owns for one job and that goes back to
//! the holder when the camera is dropped — unless its port was **lost** (an
//! I/O error on it: [`CameraError::Disconnected`] or [`CameraError::Device`]),
//! in which case the shutter is closed and the holder stays empty until the
//! port is opened again. A [`ShutterMonitor`] counts the openings and the
//! shots for `status`.
//!
//! Why: opening a serial port raises DTR and RTS (see [`super`]), which
//! fires a directly wired shutter and resets a DTR-reset microcontroller.
//! One opening per daemon life is one spurious shot (or reset) per daemon
//! life, at start-up, before any camera is armed; one per job would be one
//! per job.

use std::sync::{Arc, Mutex, MutexGuard, Weak};
use std::time::Duration;

use tracing::{info, warn};

use super::sim::SimProbe;
use super::Shutter;
use crate::api::ShutterStatus;
use crate::error::CameraError;

/// Where an open shutter waits between jobs.
#[derive(Default)]
struct Slot {
    /// The shutter, while it is not lent.
    shutter: Option<Box<dyn Shutter>>,
    /// Whether it is open: held, or lent and not lost.
    open: bool,
}

type Home = Mutex<Slot>;

/// Whether `e` means the port itself is gone or failing (reopen it), as
/// opposed to a device that answered badly on a working port.
pub fn is_port_lost(e: &CameraError) -> bool {
    matches!(e, CameraError::Disconnected { .. } | CameraError::Device { .. })
}

/// An open shutter between jobs, and who has it.
pub struct HeldShutter {
    home: Arc<Home>,
    monitor: ShutterMonitor,
}

impl HeldShutter {
    /// An empty holder reporting to `monitor`.
    pub fn new(monitor: ShutterMonitor) -> HeldShutter {
        HeldShutter {
            home: Arc::new(Mutex::new(Slot::default())),
            monitor,
        }
    }

    /// Whether a shutter is open: held here, or lent out and not lost.
    pub fn is_open(&self) -> bool {
        lock(&self.home).open
    }

    /// Keeps a newly opened shutter (its port was just opened: one opening
    /// counted). `probe`: the simulated port's log, when simulated.
    pub fn hold(&self, shutter: Box<dyn Shutter>, probe: Option<SimProbe>) {
        let mut m = self.monitor.state();
        m.port = shutter.id().to_string();
        m.open = true;
        m.opens += 1;
        m.error = None;
        m.probes.extend(probe);
        info!(port = %m.port, opens = m.opens, "shutter port opened; it stays open between jobs");
        drop(m);
        *lock(&self.home) = Slot {
            shutter: Some(shutter),
            open: true,
        };
    }

    /// Records why the port could not be opened.
    pub fn open_failed(&self, port: &str, why: &str) {
        let mut m = self.monitor.state();
        m.port = port.to_string();
        m.error = Some(why.to_string());
    }

    /// The open shutter, lent until the returned [`LentShutter`] is dropped;
    /// none when no shutter is open or it is lent already.
    pub fn lend(&self) -> Option<LentShutter> {
        let shutter = lock(&self.home).shutter.take()?;
        Some(LentShutter {
            shutter: Some(shutter),
            home: Arc::downgrade(&self.home),
            lost: false,
            monitor: self.monitor.clone(),
        })
    }
}

impl Drop for HeldShutter {
    fn drop(&mut self) {
        // A shutter at home closes with its holder; a lent one when its
        // camera is done with it.
        if lock(&self.home).shutter.take().is_some() {
            self.monitor.state().open = false;
        }
    }
}

/// The shutter a camera owns for one job; back to its [`HeldShutter`] on
/// drop, unless its port was lost.
pub struct LentShutter {
    shutter: Option<Box<dyn Shutter>>,
    home: Weak<Home>,
    lost: bool,
    monitor: ShutterMonitor,
}

impl LentShutter {
    fn inner(&mut self) -> Result<&mut Box<dyn Shutter>, CameraError> {
        match self.shutter.as_mut() {
            Some(s) => Ok(s),
            None => Err(CameraError::Disconnected {
                camera: self.monitor.state().port.clone(),
                detail: "the shutter port was lost earlier in this job".into(),
            }),
        }
    }

    /// Passes `r` on, marking the port lost on an I/O error.
    fn watch<T>(&mut self, r: Result<T, CameraError>) -> Result<T, CameraError> {
        if let Err(e) = &r {
            if is_port_lost(e) && !self.lost {
                self.lost = true;
                if let Some(home) = self.home.upgrade() {
                    lock(&home).open = false;
                }
                let mut m = self.monitor.state();
                m.open = false;
                m.losses += 1;
                m.error = Some(e.to_string());
                warn!(port = %m.port, error = %e, "shutter port lost: it is reopened for the next job");
            }
        }
        r
    }
}

impl Shutter for LentShutter {
    fn id(&self) -> &str {
        self.shutter.as_ref().map_or("shutter", |s| s.id())
    }

    fn focus(&mut self) -> Result<(), CameraError> {
        let r = self.inner().and_then(|s| s.focus());
        self.watch(r)
    }

    fn fire(&mut self, hold: Duration) -> Result<(), CameraError> {
        let r = self.inner().and_then(|s| s.fire(hold));
        self.watch(r)
    }

    fn release(&mut self) -> Result<(), CameraError> {
        let r = self.inner().and_then(|s| s.release());
        self.watch(r)
    }

    fn shoot(&mut self, hold: Duration) -> Result<(), CameraError> {
        let r = self.inner().and_then(|s| s.shoot(hold));
        if r.is_ok() {
            self.monitor.state().shots += 1;
        }
        self.watch(r)
    }
}

impl Drop for LentShutter {
    fn drop(&mut self) {
        let Some(shutter) = self.shutter.take() else {
            return;
        };
        if self.lost {
            // Closed here (the port is gone anyway); reopened next job.
            drop(shutter);
            return;
        }
        match self.home.upgrade() {
            Some(home) => lock(&home).shutter = Some(shutter),
            // The holder is gone (a one-shot `lightprobe capture`): close.
            None => {
                self.monitor.state().open = false;
                drop(shutter);
            }
        }
    }
}

/// What `status` says about the shutter: shared between the holder, its
/// lent shutters and whoever reports.
#[derive(Clone, Default)]
pub struct ShutterMonitor(Arc<Mutex<MonitorState>>);

#[derive(Default)]
struct MonitorState {
    port: String,
    open: bool,
    opens: u64,
    shots: u64,
    losses: u64,
    error: Option<String>,
    probes: Vec<SimProbe>,
}

impl ShutterMonitor {
    fn state(&self) -> MutexGuard<'_, MonitorState> {
        lock(&self.0)
    }

    /// What it knows now, as the daemon's `status` reports it.
    pub fn report(&self) -> ShutterStatus {
        let m = self.state();
        let device_shots = (!m.probes.is_empty()).then(|| m.probes.iter().map(|p| p.log().shots.len() as u64).sum());
        ShutterStatus {
            port: m.port.clone(),
            open: m.open,
            opens: m.opens,
            shots: m.shots,
            losses: m.losses,
            error: m.error.clone(),
            device_shots,
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shutter::sim::{sim_shutter, SimDevice, SimPortConfig};
    use crate::shutter::{Line, ShutterTiming, Wiring};

    fn direct() -> (HeldShutter, ShutterMonitor, SimProbe) {
        let wiring = Wiring::Direct {
            focus: Some(Line::Dtr),
            shutter: Line::Rts,
        };
        let mut port = SimPortConfig::new(SimDevice::for_wiring(&wiring));
        port.disconnect_after_writes = Some(40);
        let (s, probe) = sim_shutter(wiring, ShutterTiming::default(), port, Box::new(|_| Ok(()))).unwrap();
        let monitor = ShutterMonitor::default();
        let held = HeldShutter::new(monitor.clone());
        held.hold(Box::new(s), Some(probe.clone()));
        (held, monitor, probe)
    }

    #[test]
    fn a_lent_shutter_comes_back_and_the_port_is_opened_once() {
        let (held, monitor, probe) = direct();
        for _ in 0..3 {
            let mut lent = held.lend().expect("held");
            assert!(held.lend().is_none(), "lent to one camera at a time");
            lent.shoot(Duration::from_millis(10)).unwrap();
        }
        let r = monitor.report();
        assert_eq!((r.opens, r.shots, r.open), (1, 3, true), "{r:?}");
        // The open glitch once, then the three shots asked for.
        assert_eq!(probe.log().shots.len(), 4);
        assert_eq!(r.device_shots, Some(4));
    }

    #[test]
    fn a_lost_port_is_not_given_back() {
        let (held, monitor, _) = direct();
        let mut lent = held.lend().unwrap();
        let err = (0..20)
            .find_map(|_| lent.shoot(Duration::from_millis(1)).err())
            .expect("lost");
        assert!(is_port_lost(&err), "{err}");
        drop(lent);
        assert!(held.lend().is_none(), "closed, to be reopened");
        let r = monitor.report();
        assert!(!r.open && r.losses == 1 && r.error.is_some(), "{r:?}");
    }
}
