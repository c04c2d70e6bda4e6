//! `lightprobe sim-uvc`: the simulated camera as a USB webcam on a real USB
//! stack. A USB/IP device server ([`usbip`]) serves a UVC 1.1 camera
//! ([`descriptors`], [`controls`], [`probe`]) backed by [`SimCamera`]
//! ([`sensor`]); attached to the kernel's `vhci-hcd` ([`attach`]), it is
//! bound by the real `uvcvideo` driver and appears as `/dev/videoN` with
//! real UVC controls and streaming, the simulator's truth behind it
//! ([`record`]).
//!
//! In: a [`SimParams`] scene and sensor, an [`Environment`]. Out: a device
//! on the bus, and the record of what every frame really was.
//!
//! Threads: one per connection ([`server`]: control requests, URB queue,
//! unlinks) and one video thread ([`sensor`]). [`SimUvc::attach`] makes a
//! Unix socket pair, hands one end to the kernel and serves the other;
//! [`SimUvc::connect`] serves any connected socket (the tests play the
//! host over one).
//!
//! Faults for tests: a detach after N frames ([`Event::DetachNow`], acted
//! on by whoever drives the server), and a hang (no frames) after N frames
//! until the host resets the USB port.
//!
//! [`SimCamera`]: crate::camera::sim::SimCamera

use std::os::fd::AsRawFd;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender};
use tracing::{debug, info, warn};

use crate::camera::sim::SimParams;
use crate::envmap::Environment;
use crate::error::CameraError;

pub mod attach;
pub mod controls;
pub mod descriptors;
pub mod probe;
pub mod record;
mod sensor;
mod server;
#[cfg(test)]
mod tests;
pub mod usbip;

pub use sensor::mode_params;

/// What the server asks of whoever drives it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    /// `detach_after_frames` frames have been sent: unplug now.
    DetachNow,
}

/// How to run the simulated UVC camera.
#[derive(Clone)]
pub struct SimUvcOptions {
    /// The scene and sensor; `width`, `height` and the lens describe the
    /// full sensor, which each streaming mode scales ([`mode_params`]).
    pub sim: SimParams,
    /// The environment the ball reflects.
    pub env: Environment,
    /// The printed marker's texture, when `sim.marker` puts one in the
    /// scene (drawn by OpenCV: `capture::sim_uvc_options`).
    pub marker_texture: Option<Arc<dyn crate::image::Target>>,
    /// The USB serial number (`sim-<seed>` by default).
    pub serial: String,
    /// Where to write the record (JSON lines).
    pub record: Option<PathBuf>,
    /// Stop sending frames after this many, until a USB reset.
    pub hang_after_frames: Option<u64>,
    /// Ask for a detach after this many frames ([`Event::DetachNow`]).
    pub detach_after_frames: Option<u64>,
}

/// A running simulated UVC camera.
pub struct SimUvc {
    shared: Arc<server::Shared>,
    camera: sensor::CameraSlot,
    video: Option<JoinHandle<()>>,
    events: Receiver<Event>,
}

/// The device attached to a vhci port.
pub struct Attachment {
    /// The vhci port.
    pub port: u32,
    /// The connection thread; it ends when the kernel closes the socket.
    pub connection: JoinHandle<std::io::Result<()>>,
}

impl SimUvc {
    /// Starts the video thread; the device is on no bus yet.
    pub fn start(opts: SimUvcOptions) -> Result<SimUvc, crate::Error> {
        opts.sim.validate()?;
        let record = record::Record::create(opts.record.as_deref()).map_err(|e| crate::Error::Io {
            context: "create the sim-uvc record",
            path: opts.record.clone().unwrap_or_default(),
            source: e,
        })?;
        let units = |s: f64| (s * 1e4).round() as i32;
        let controls = controls::ControlState::new(
            opts.sim.gain_max,
            units(opts.sim.exposure_min_s).max(1),
            units(opts.sim.exposure_max_s),
        );
        let shared = Arc::new(server::Shared::new(controls, record, opts.serial.clone()));
        // The first mode's scene is traced now, before the device is on the
        // bus: a webcam sends its first frame within a frame or two of
        // STREAMON, not after a trace (seconds in an emulated VM).
        let first = probe::Probe::default();
        let t = std::time::Instant::now();
        let cam = crate::camera::sim::SimCamera::with_marker(
            mode_params(&opts.sim, &first),
            &opts.env,
            opts.marker_texture.clone(),
        )?;
        debug!("traced the {:?} mode in {:.2?}", first.size(), t.elapsed());
        let camera: sensor::CameraSlot = Arc::new(Mutex::new(Some((first, cam))));
        let (tx, rx): (Sender<Event>, Receiver<Event>) = crossbeam_channel::unbounded();
        let video = sensor::Sensor {
            shared: shared.clone(),
            camera: camera.clone(),
            base: opts.sim,
            env: opts.env,
            marker_texture: opts.marker_texture,
            hang_after_frames: opts.hang_after_frames,
            detach_after_frames: opts.detach_after_frames,
            events: tx,
        };
        let video = std::thread::Builder::new()
            .name("sim-uvc video".into())
            .spawn(move || video.run())
            .map_err(|e| crate::Error::Io {
                context: "start the sim-uvc video thread",
                path: PathBuf::new(),
                source: e,
            })?;
        Ok(SimUvc {
            shared,
            camera,
            video: Some(video),
            events: rx,
        })
    }

    /// Requests from the server ([`Event`]).
    pub fn events(&self) -> &Receiver<Event> {
        &self.events
    }

    /// The USB serial number.
    pub fn serial(&self) -> &str {
        &self.shared.serial
    }

    /// Serves the host on the other end of `sock` in a new thread, until
    /// it closes. One connection at a time: a new one replaces the last.
    pub fn connect(&self, sock: UnixStream) -> Result<JoinHandle<std::io::Result<()>>, CameraError> {
        let io = |e: std::io::Error| CameraError::Usb {
            device: "sim-uvc".into(),
            context: "serve the USB/IP socket".into(),
            detail: e.to_string(),
        };
        let writer = sock.try_clone().map_err(io)?;
        {
            let mut st = self.shared.lock();
            server::Shared::stop_stream(&mut st, "new connection");
            st.configuration = 0;
            st.urbs.clear();
            *self.shared.out.lock().unwrap_or_else(|p| p.into_inner()) = Some(writer);
        }
        let shared = self.shared.clone();
        let camera = self.camera.clone();
        std::thread::Builder::new()
            .name("sim-uvc usb".into())
            .spawn(move || {
                let apply = |st: &server::State, name: &str| sensor::apply(&camera, st, name);
                let result = shared.serve(sock, &apply);
                let mut st = shared.lock();
                server::Shared::stop_stream(&mut st, "connection closed");
                st.urbs.clear();
                shared.wake.notify_all();
                match &result {
                    Ok(()) => debug!("the host closed the USB/IP connection"),
                    Err(e) => debug!("USB/IP connection ended: {e}"),
                }
                result
            })
            .map_err(io)
    }

    /// Plugs the camera into the local `vhci-hcd` (under `sys`, normally
    /// `/sys`) over a Unix socket pair.
    pub fn attach(&self, sys: &Path) -> Result<Attachment, CameraError> {
        let vhci = attach::Vhci::find(sys)?;
        let port = vhci.free_port()?;
        let (ours, theirs) = UnixStream::pair().map_err(|e| CameraError::Usb {
            device: "sim-uvc".into(),
            context: "make a socket pair".into(),
            detail: e.to_string(),
        })?;
        let connection = self.connect(ours)?;
        // Bus 0, device 1 in the devid (USB/IP's busnum << 16 | devnum):
        // only the server sees it.
        vhci.attach(port, theirs.as_raw_fd(), 1)?;
        // The kernel holds its own reference to the socket now.
        drop(theirs);
        self.shared.record.event("attach", serde_json::json!({ "port": port }));
        info!("attached to vhci_hcd port {port}");
        Ok(Attachment { port, connection })
    }

    /// Unplugs the camera; waits for the connection to end.
    pub fn detach(&self, sys: &Path, att: Attachment) -> Result<(), CameraError> {
        attach::Vhci::find(sys)?.detach(att.port)?;
        if att.connection.join().is_err() {
            warn!("the USB/IP connection thread panicked");
        }
        self.shared
            .record
            .event("detach", serde_json::json!({ "port": att.port }));
        info!("detached from vhci_hcd port {}", att.port);
        Ok(())
    }
}

impl Drop for SimUvc {
    fn drop(&mut self) {
        self.shared.lock().quit = true;
        self.shared.wake.notify_all();
        if let Some(v) = self.video.take() {
            let _ = v.join();
        }
    }
}
