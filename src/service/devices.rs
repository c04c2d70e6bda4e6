//! The camera's USB watch: hot-plug events, waiting for an unplugged camera
//! to come back, and resetting a hung one.
//!
//! - **Watch.** A thread lists the bus ([`UsbBus::list`]: `rusb` on real
//!   hardware, [`crate::camera::sim::usb`] for the simulator) every
//!   `service.usb_poll_ms` and compares the camera's `VID:PID` with what it
//!   saw last. A change is a `device` event to subscribers (`removed`,
//!   `arrived`); a changed address between two polls is both (it
//!   re-enumerated). Polling, rather than libusb's hot-plug callbacks, works
//!   the same on every libusb build and on the simulated bus, and a listing
//!   every 500 ms costs ~50 µs.
//! - **Recovery** ([`run_recovering`]), around each job:
//!   - a camera off the bus when a job starts is waited for, up to
//!     `service.reconnect_wait_s`, then the job fails naming the device;
//!   - a job that fails with the camera disconnected or any device error
//!     (a driver may answer EINVAL before ENODEV), after the watch saw it
//!     leave the bus, waits for it to come back and is retried once;
//!   - a job that fails because no frame came (`service.hung_camera_s`) has
//!     the camera's port reset (`rusb`'s `reset()`), waits for it to
//!     re-enumerate (and for the V4L2 node to reappear), and is retried once.
//!
//!   A capture is staged and renamed ([`crate::capture`]), so a failed
//!   attempt leaves a `.failed` folder and never a half capture; the retry
//!   is a fresh capture.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::camera::sim::usb::{SimUsb, SimUsbBus, SIM_USB_ID};
use crate::camera::sim::SimProfile;
use crate::camera::usb::{usb_of_v4l2_node, RusbBus, UsbBus, UsbDevice, UsbId};
use crate::config::{Backend, CameraUsb, Config};
use crate::error::{CameraError, Error};

/// Where events go.
pub type Publish = Arc<dyn Fn(Value) + Send + Sync>;

#[derive(Clone, Debug, Default)]
struct Seen {
    present: Option<UsbDevice>,
    arrivals: u64,
    removals: u64,
    resets: u64,
    error: Option<String>,
}

/// One camera's presence on its bus, kept current by a polling thread.
pub struct DeviceWatch {
    bus: Arc<dyn UsbBus>,
    id: UsbId,
    poll: Duration,
    seen: Mutex<Seen>,
    changed: Condvar,
    publish: Publish,
}

fn lock(m: &Mutex<Seen>) -> std::sync::MutexGuard<'_, Seen> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl DeviceWatch {
    /// Lists the bus once, then keeps polling every `poll` on a thread that
    /// ends when the watch is dropped.
    pub fn start(bus: Arc<dyn UsbBus>, id: UsbId, poll: Duration, publish: Publish) -> Arc<DeviceWatch> {
        let w = Arc::new(DeviceWatch {
            bus,
            id,
            poll,
            seen: Mutex::new(Seen::default()),
            changed: Condvar::new(),
            publish,
        });
        w.poll_once(false);
        let weak = Arc::downgrade(&w);
        let spawned = std::thread::Builder::new()
            .name("usb-watch".into())
            .spawn(move || loop {
                std::thread::sleep(poll);
                match weak.upgrade() {
                    Some(w) => w.poll_once(true),
                    None => break,
                }
            });
        if let Err(e) = spawned {
            lock(&w.seen).error = Some(format!("cannot start the USB watch thread: {e}"));
        }
        w
    }

    fn event(&self, state: &str, device: &UsbDevice) {
        tracing::info!(usb = %device, "camera {state}");
        (self.publish)(json!({"event": "device", "device": "camera", "state": state, "usb": device.to_string()}));
    }

    fn poll_once(&self, announce: bool) {
        let found = match self.bus.list() {
            Ok(list) => list.into_iter().find(|d| d.id() == self.id),
            Err(e) => {
                let mut seen = lock(&self.seen);
                if seen.error.is_none() {
                    tracing::warn!("USB watch: {e}");
                }
                seen.error = Some(e.to_string());
                return;
            }
        };
        let mut seen = lock(&self.seen);
        seen.error = None;
        if seen.present == found {
            return;
        }
        if let Some(old) = seen.present.take() {
            seen.removals += 1;
            if announce {
                self.event("removed", &old);
            }
        }
        if let Some(new) = &found {
            seen.arrivals += 1;
            if announce {
                self.event("arrived", new);
            }
        }
        seen.present = found;
        self.changed.notify_all();
    }

    /// The camera's device, while it is on the bus.
    pub fn present(&self) -> Option<UsbDevice> {
        lock(&self.seen).present.clone()
    }

    /// For `status`.
    pub fn status(&self) -> Value {
        let s = lock(&self.seen);
        json!({
            "usb": self.id.to_string(), "present": s.present.is_some(),
            "device": s.present.as_ref().map(|d| d.to_string()),
            "arrivals": s.arrivals, "removals": s.removals, "resets": s.resets, "error": s.error,
        })
    }

    /// Waits until `done` holds of what the watch has seen, up to `timeout`
    /// or a cancel; returns whether it held.
    fn wait_for(&self, timeout: Duration, cancel: &AtomicBool, done: impl Fn(&Seen) -> bool) -> bool {
        let end = Instant::now() + timeout;
        let mut seen = lock(&self.seen);
        loop {
            if done(&seen) {
                return true;
            }
            let now = Instant::now();
            if now >= end || cancel.load(Ordering::SeqCst) {
                return false;
            }
            let step = (end - now).min(Duration::from_millis(50));
            seen = self
                .changed
                .wait_timeout(seen, step)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    /// Resets the camera's port, counting it.
    fn reset(&self) -> Result<UsbDevice, CameraError> {
        let device = self.present().ok_or_else(|| CameraError::Usb {
            device: self.id.to_string(),
            context: "reset".into(),
            detail: "the camera is not on the bus (check the cable)".into(),
        })?;
        self.bus.reset(&device)?;
        lock(&self.seen).resets += 1;
        self.event("reset", &device);
        Ok(device)
    }
}

/// The watch `service.camera_usb` asks for: the simulator's bus for the
/// simulated webcam, libusb for a V4L2 camera (its `VID:PID` read from
/// sysfs at start with `auto`), none for a DSLR unless an id is given.
pub fn watch_camera(cfg: &Config, publish: Publish) -> Result<Option<Arc<DeviceWatch>>, Error> {
    let sim = cfg.camera.backend == Backend::Sim && cfg.sim.profile != SimProfile::Dslr;
    let id = match cfg.service.camera_usb()? {
        CameraUsb::Off => return Ok(None),
        CameraUsb::Id(id) => id,
        CameraUsb::Auto if sim => SIM_USB_ID,
        CameraUsb::Auto if cfg.camera.backend == Backend::V4l2 => {
            let node = cfg.v4l2_device();
            let spec = crate::camera::usb::UsbNodeSpec::parse(&node);
            match spec.map_or_else(
                || usb_of_v4l2_node(&node, Path::new("/sys")).map(|d| d.id()),
                |s| Ok(s.id),
            ) {
                Ok(id) => id,
                Err(e) => {
                    tracing::warn!(
                        "no USB watch: {e}; set service.camera_usb = \"VID:PID\" to watch a camera that is unplugged at start"
                    );
                    return Ok(None);
                }
            }
        }
        CameraUsb::Auto => return Ok(None),
    };
    let bus: Arc<dyn UsbBus> = if sim {
        Arc::new(SimUsbBus(SimUsb::global().clone()))
    } else {
        Arc::new(RusbBus)
    };
    let poll = Duration::from_millis(cfg.service.usb_poll_ms);
    let w = DeviceWatch::start(bus, id, poll, publish);
    tracing::info!(usb = %id, present = w.present().is_some(), "watching the camera's USB device");
    Ok(Some(w))
}

/// What [`run_recovering`] needs besides the job.
pub struct Recovery<'a> {
    /// The watch, if the camera has one (`service.camera_usb`).
    pub watch: Option<&'a DeviceWatch>,
    /// `service.reconnect_wait_s`.
    pub wait: Duration,
    /// The V4L2 node to wait for after a reset, if the camera has one.
    pub node: Option<&'a Path>,
    /// The job's cancel flag.
    pub cancel: &'a AtomicBool,
    /// The job's id, for events.
    pub job: &'a str,
    /// Where events go.
    pub publish: &'a dyn Fn(Value),
}

impl Recovery<'_> {
    fn gone(&self, w: &DeviceWatch) -> Error {
        Error::Camera(CameraError::Disconnected {
            camera: w.id.to_string(),
            detail: format!(
                "the camera's USB device is not on the bus (waited {:.0} s, service.reconnect_wait_s); plug it back in",
                self.wait.as_secs_f64()
            ),
        })
    }

    fn retrying(&self, why: &str) {
        tracing::warn!(job = self.job, "retrying: {why}");
        (self.publish)(json!({"event": "job", "id": self.job, "status": "retrying", "reason": why}));
    }

    /// Waits for the camera (and its node) to be back.
    fn await_back(&self, w: &DeviceWatch, since_removals: Option<u64>) -> Result<(), Error> {
        let ok = w.wait_for(self.wait, self.cancel, |s| {
            s.present.is_some() && since_removals.is_none_or(|n| s.removals > n)
        });
        let node_back = || match self.node {
            None => true,
            Some(node) => {
                // A `usb:VID:PID` name is looked up anew: the node that comes
                // back after a re-enumeration may have another number.
                let here = || crate::camera::usb::resolve_v4l2_device(node).is_ok_and(|n| n.exists());
                let end = Instant::now() + self.wait;
                while !here() && Instant::now() < end && !self.cancel.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(50));
                }
                here()
            }
        };
        if self.cancel.load(Ordering::SeqCst) {
            return Err(Error::Cancelled);
        }
        if ok && node_back() {
            Ok(())
        } else {
            Err(self.gone(w))
        }
    }
}

/// Runs `attempt` (a job) with the recovery described in the module docs:
/// at most one retry, after a reconnect or a reset.
pub fn run_recovering<T>(r: &Recovery, mut attempt: impl FnMut() -> Result<T, Error>) -> Result<T, Error> {
    let Some(w) = r.watch else { return attempt() };
    if w.present().is_none() {
        (r.publish)(json!({"event": "job", "id": r.job, "status": "waiting", "reason": "camera not on the USB bus"}));
        r.await_back(w, None)?;
    }
    let removals = lock(&w.seen).removals;
    match attempt() {
        // An unplug mid-stream surfaces as whatever the driver's next call
        // returns: ENODEV mostly, but uvcvideo can answer EINVAL first (seen
        // on a capture call racing the disconnect). The watch, not the
        // errno, says whether the camera left the bus.
        Err(Error::Camera(CameraError::Disconnected { .. } | CameraError::Device { .. }))
            if left_bus(w, removals, r.cancel) =>
        {
            r.retrying("the camera left the USB bus; waiting for it to come back");
            r.await_back(w, None)?;
            attempt()
        }
        Err(Error::Camera(e @ CameraError::Timeout { .. })) => {
            r.retrying(&format!("{e}; resetting its USB port"));
            let before = lock(&w.seen).removals;
            w.reset()?;
            // A reset drops the device off the bus; wait for it to return.
            // Re-enumeration may be faster than a poll: then none is seen.
            let off = w.wait_for(w.poll * 3, r.cancel, |s| s.removals > before);
            r.await_back(w, off.then_some(before))?;
            attempt()
        }
        other => other,
    }
}

/// Whether the watch sees the camera leave the bus (since `removals`),
/// allowing a few polls for it to notice.
fn left_bus(w: &DeviceWatch, removals: u64, cancel: &AtomicBool) -> bool {
    w.wait_for(w.poll * 3, cancel, |s| s.removals > removals)
}

#[cfg(test)]
mod tests;
