//! The simulated webcam's USB presence: an unplug that is plugged back in,
//! and a hang that a port reset clears.
//!
//! One [`SimUsb`] per process ([`SimUsb::global`]) stands for the bus the
//! simulated camera sits on, as `1209:0001` (pid.codes' test id); the daemon
//! watches it through [`SimUsbBus`] exactly as it watches the real bus. The
//! faults (`sim.faults.replug_after_ms`, `sim.faults.hang_after_frames`)
//! fire once per process, as a knocked cable or a firmware hang would, so
//! the job the daemon retries afterwards runs clean.
//!
//! - **Unplug**: after `disconnect_after_frames` frames the device leaves the
//!   bus; opening the camera fails until it is back `replug_after_ms` later.
//! - **Hang**: after `hang_after_frames` frames no frame arrives; each wait
//!   ends in [`CameraError::Timeout`] after `hang_timeout_ms`. A reset clears
//!   it; the device re-enumerates (off the bus for `REENUMERATE`) with a new
//!   address, as a real one does.

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU8, Ordering};
use std::sync::{Arc, LazyLock};
use std::time::Duration;

use super::params::FaultParams;
use crate::camera::usb::{UsbBus, UsbDevice, UsbId};
use crate::error::CameraError;

/// The simulated camera's USB id.
pub const SIM_USB_ID: UsbId = UsbId {
    vendor: 0x1209,
    product: 0x0001,
};

/// How long a reset device stays off the bus.
const REENUMERATE: Duration = Duration::from_millis(150);

/// The simulated device's state on its bus.
#[derive(Debug)]
pub struct SimUsb {
    present: AtomicBool,
    hung: AtomicBool,
    address: AtomicU8,
    resets: AtomicU32,
    unplug_used: AtomicBool,
    hang_used: AtomicBool,
}

impl Default for SimUsb {
    fn default() -> Self {
        SimUsb {
            present: AtomicBool::new(true),
            hung: AtomicBool::new(false),
            address: AtomicU8::new(2),
            resets: AtomicU32::new(0),
            unplug_used: AtomicBool::new(false),
            hang_used: AtomicBool::new(false),
        }
    }
}

static GLOBAL: LazyLock<Arc<SimUsb>> = LazyLock::new(Arc::default);

impl SimUsb {
    /// The process's simulated bus, which [`super::SimCamera`] sits on
    /// (borrowed: the camera consults it before every frame).
    pub fn global() -> &'static Arc<SimUsb> {
        &GLOBAL
    }

    /// Whether the device is on the bus.
    pub fn present(&self) -> bool {
        self.present.load(Ordering::SeqCst)
    }

    /// Resets done so far.
    pub fn resets(&self) -> u32 {
        self.resets.load(Ordering::SeqCst)
    }

    /// Takes the device off the bus; it comes back after `after`, if given.
    pub fn unplug(self: &Arc<Self>, after: Option<Duration>) {
        self.present.store(false, Ordering::SeqCst);
        if let Some(after) = after {
            let me = self.clone();
            std::thread::spawn(move || {
                std::thread::sleep(after);
                me.address.fetch_add(1, Ordering::SeqCst);
                me.present.store(true, Ordering::SeqCst);
            });
        }
    }

    /// Opening the camera: fails while it is off the bus.
    pub fn check_open(&self, camera: &str) -> Result<(), CameraError> {
        if self.present() {
            return Ok(());
        }
        Err(CameraError::Disconnected {
            camera: camera.into(),
            detail: "simulated USB device is not on the bus (is it plugged in?)".into(),
        })
    }

    /// Called before each frame with the frames delivered so far: fires the
    /// faults, and fails while the device is away or hung.
    pub fn before_frame(
        self: &Arc<Self>,
        faults: &FaultParams,
        delivered: u64,
        camera: &str,
    ) -> Result<(), CameraError> {
        if let (Some(n), Some(ms)) = (faults.disconnect_after_frames, faults.replug_after_ms) {
            if delivered >= n && !self.unplug_used.swap(true, Ordering::SeqCst) {
                self.unplug(Some(Duration::from_millis(ms)));
            }
        }
        if faults.hang_after_frames.is_some_and(|n| delivered >= n) && !self.hang_used.swap(true, Ordering::SeqCst) {
            self.hung.store(true, Ordering::SeqCst);
        }
        if !self.present() {
            return Err(CameraError::Disconnected {
                camera: camera.into(),
                detail: "simulated unplug (the USB device left the bus)".into(),
            });
        }
        if self.hung.load(Ordering::SeqCst) {
            let waited = Duration::from_millis(faults.hang_timeout_ms);
            std::thread::sleep(waited);
            return Err(CameraError::Timeout {
                camera: camera.into(),
                waited,
            });
        }
        Ok(())
    }
}

/// [`UsbBus`] over a [`SimUsb`].
#[derive(Clone, Debug)]
pub struct SimUsbBus(pub Arc<SimUsb>);

impl SimUsbBus {
    fn device(&self) -> UsbDevice {
        UsbDevice {
            bus: 1,
            address: self.0.address.load(Ordering::SeqCst),
            vendor: SIM_USB_ID.vendor,
            product: SIM_USB_ID.product,
        }
    }
}

impl UsbBus for SimUsbBus {
    fn list(&self) -> Result<Vec<UsbDevice>, CameraError> {
        Ok(if self.0.present() { vec![self.device()] } else { vec![] })
    }

    fn reset(&self, device: &UsbDevice) -> Result<(), CameraError> {
        if !self.0.present() || *device != self.device() {
            return Err(CameraError::Usb {
                device: device.to_string(),
                context: "reset".into(),
                detail: "no such device on the simulated bus (the device is no longer on the bus: check the cable)"
                    .into(),
            });
        }
        self.0.resets.fetch_add(1, Ordering::SeqCst);
        self.0.hung.store(false, Ordering::SeqCst);
        self.0.unplug(Some(REENUMERATE));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hang_lasts_until_a_reset_which_re_enumerates() {
        let usb = Arc::new(SimUsb::default());
        let bus = SimUsbBus(usb.clone());
        let faults = FaultParams {
            hang_after_frames: Some(3),
            hang_timeout_ms: 5,
            ..Default::default()
        };
        assert!(usb.before_frame(&faults, 2, "sim").is_ok());
        for _ in 0..2 {
            let e = usb.before_frame(&faults, 3, "sim").unwrap_err();
            assert!(matches!(e, CameraError::Timeout { .. }), "{e}");
        }
        let before = bus.list().unwrap()[0].clone();
        bus.reset(&before).unwrap();
        assert_eq!(usb.resets(), 1);
        assert!(bus.list().unwrap().is_empty(), "off the bus while re-enumerating");
        std::thread::sleep(REENUMERATE * 3);
        let after = bus.list().unwrap()[0].clone();
        assert_ne!(after.address, before.address);
        // Once per process: the same frame count no longer hangs.
        assert!(usb.before_frame(&faults, 3, "sim").is_ok());
        // A stale address (the device re-enumerated) is refused, naming it.
        let e = bus.reset(&before).unwrap_err().to_string();
        assert!(e.contains("1209:0001"), "{e}");
    }

    #[test]
    fn an_unplug_comes_back_after_the_delay() {
        let usb = Arc::new(SimUsb::default());
        let faults = FaultParams {
            disconnect_after_frames: Some(1),
            replug_after_ms: Some(60),
            ..Default::default()
        };
        assert!(usb.before_frame(&faults, 0, "sim").is_ok());
        let e = usb.before_frame(&faults, 1, "sim").unwrap_err();
        assert!(matches!(e, CameraError::Disconnected { .. }), "{e}");
        assert!(usb.check_open("sim").is_err());
        std::thread::sleep(Duration::from_millis(200));
        assert!(usb.check_open("sim").is_ok());
        assert!(usb.before_frame(&faults, 5, "sim").is_ok(), "once per process");
    }
}
