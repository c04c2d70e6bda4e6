//! The video thread: exposes frames with the simulator ([`SimCamera`]) at
//! the committed frame size and interval, paced in real time, and sends
//! each as UVC bulk payloads into the URBs the host has queued.
//!
//! Payloads (UVC 1.1 §2.4.3.3, *Uncompressed Payload* §2.2): a 2-byte
//! header (`bHeaderLength` = 2; `bmHeaderInfo` = end of header, the frame
//! id bit FID that toggles every frame, end of frame EOF on the last
//! payload) then YUYV bytes, one payload per URB of at most
//! [`super::probe::MAX_PAYLOAD`] bytes. No PTS or SCR: `uvcvideo` then
//! stamps a buffer when its first payload arrives, which here is when the
//! exposure has ended (a frame is sent once it is exposed).
//!
//! Timing: frame k is sent when the virtual clock of the simulator says its
//! exposure has ended, measured from the first URB of the stream, and no
//! sooner than its interval after frame k − 1 (a simulator slower than real
//! time makes the camera slower, never faster); an exposure longer than the
//! frame interval stretches it (auto-exposure priority on) or is clipped to
//! it (off), as on a C920.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crossbeam_channel::Sender;
use tracing::{debug, info, warn};

use super::probe::Probe;
use super::record::Record;
use super::server::{Shared, State};
use super::usbip;
use super::Event;
use crate::camera::convert::rgb_to_yuyv;
use crate::camera::sim::{SimCamera, SimParams};
use crate::camera::Camera;
use crate::envmap::Environment;
use crate::units::floor_100us;

/// The simulator's parameters for one streaming mode: the frame size and
/// interval of `probe`, the lens of `base` scaled to the new width (the
/// sensor is binned or cropped as a webcam's modes are; a change of aspect
/// crops the height), no buffers queued inside the camera (the host's are
/// real), the latency counted from the frame after the one being sent,
/// frames never paced by the simulator itself.
pub fn mode_params(base: &SimParams, probe: &Probe) -> SimParams {
    let (w, h) = probe.size();
    let (w, h) = (u32::from(w), u32::from(h));
    let s = f64::from(w) / f64::from(base.width);
    let cam = base.camera_model();
    let mut p = base.clone();
    p.width = w;
    p.height = h;
    p.lens.fx = cam.fx * s;
    p.lens.fy = cam.fy * s;
    // Pixel centres: x_new + ½ = s (x + ½); the scaled height is cropped
    // to `h` about its centre.
    p.lens.cx = Some((cam.cx + 0.5) * s - 0.5);
    p.lens.cy = Some((cam.cy + 0.5) * s - 0.5 - (f64::from(base.height) * s - f64::from(h)) / 2.0);
    p.frame_interval_s = f64::from(probe.interval) / 1e7;
    // `latency_frames` counts the frames between a write and the first frame
    // that has it, the one under exposure at the write among them. The video
    // thread renders a frame as its exposure starts and sends it as it ends,
    // so the simulator's next frame is already the one after it: one less.
    p.latency_frames = base.latency_frames.saturating_sub(1);
    p.queued_buffers = 0;
    p.dynamic_framerate = true;
    p.realtime = false;
    p.faults = Default::default();
    p
}

/// The camera for the current mode.
pub(super) type CameraSlot = Arc<Mutex<Option<(Probe, SimCamera)>>>;

/// Everything the video thread needs.
pub(super) struct Sensor {
    pub shared: Arc<Shared>,
    pub camera: CameraSlot,
    pub base: SimParams,
    pub env: Environment,
    pub marker_texture: Option<Arc<dyn crate::image::Target>>,
    pub hang_after_frames: Option<u64>,
    pub detach_after_frames: Option<u64>,
    pub events: Sender<Event>,
}

fn lock_camera(slot: &CameraSlot) -> MutexGuard<'_, Option<(Probe, SimCamera)>> {
    slot.lock().unwrap_or_else(|p| p.into_inner())
}

/// The exposure the sensor applies for control value `units` (100 µs):
/// clipped to the frame interval when auto-exposure priority is off.
pub(super) fn applied_exposure(st: &State, units: i32, interval: Duration) -> Duration {
    let asked = Duration::from_micros(100 * units.max(1) as u64);
    if st.controls.get("exposure_dynamic_framerate") == Some(1) {
        asked
    } else {
        asked.min(floor_100us(interval))
    }
}

/// Carries the write of control `name` (its new value is in
/// `st.controls`) into the simulated sensor; called under the state lock by
/// the connection thread.
pub(super) fn apply(slot: &CameraSlot, st: &State, name: &str) {
    let mut guard = lock_camera(slot);
    let Some((probe, cam)) = guard.as_mut() else {
        return; // not streaming yet: the stream starts with the stored values
    };
    let interval = Duration::from_nanos(u64::from(probe.interval) * 100);
    let result = match name {
        "exposure_time_absolute" | "exposure_dynamic_framerate" => {
            let units = st.controls.get("exposure_time_absolute").unwrap_or(166);
            cam.set_exposure(applied_exposure(st, units, interval)).map(|_| ())
        }
        "gain" => {
            let raw = st.controls.get("gain").unwrap_or(16);
            cam.set_gain(f64::from(raw) / f64::from(super::controls::GAIN_RAW_PER_UNITY))
                .map(|_| ())
        }
        _ => Ok(()),
    };
    if let Err(e) = result {
        warn!("the simulated sensor refused {name}: {e}");
    }
}

impl Sensor {
    /// Runs until the server shuts down.
    pub fn run(self) {
        let mut sent_total = 0u64;
        let mut hung_once = false;
        loop {
            let Some((generation, probe, stream)) = self.wait_for_stream() else {
                return;
            };
            if let Err(e) = self.ready_camera(probe) {
                warn!("cannot simulate {probe:?}: {e}");
                std::thread::sleep(Duration::from_millis(200));
                continue;
            }
            let start = Instant::now();
            let clock0 = lock_camera(&self.camera)
                .as_ref()
                .map_or(Duration::ZERO, |(_, c)| c.clock());
            let (mut prev_ends, mut last_sent) = (Duration::ZERO, None);
            for k in 0u64.. {
                let t = Instant::now();
                let made = {
                    let mut guard = lock_camera(&self.camera);
                    let Some((_, cam)) = guard.as_mut() else { break };
                    match cam.next_frame() {
                        Ok(f) => {
                            let truth = cam.truth().frame(f.seq);
                            Some((f, truth, cam.clock() - clock0))
                        }
                        Err(e) => {
                            warn!("the simulator failed a frame: {e}");
                            None
                        }
                    }
                };
                let Some((frame, truth, ends)) = made else { break };
                let rendered = t.elapsed();
                // Due when its exposure has ended on the virtual clock, and
                // never sooner after the last frame than its own interval:
                // where the simulator has fallen behind real time (an
                // emulated CPU), frames come late, never bunched.
                let period = ends - prev_ends;
                prev_ends = ends;
                let due = last_sent.map_or(start + ends, |t: Instant| (start + ends).max(t + period));
                if !self.sleep_until(due, generation) {
                    break;
                }
                last_sent = Some(Instant::now());
                let withhold = {
                    let mut st = self.shared.lock();
                    if !hung_once && self.hang_after_frames.is_some_and(|n| sent_total >= n) {
                        hung_once = true;
                        st.hung = true;
                        info!("simulated fault: the camera stops sending frames until a USB reset");
                        self.shared.record.event("hang", serde_json::json!({}));
                    }
                    st.hung
                };
                let fields = |sent: u64, done: u64, complete: bool| {
                    let t = truth.as_ref();
                    serde_json::json!({
                        "stream": stream, "seq": k, "sim_seq": frame.seq,
                        "exposure_us": t.map(|t| t.exposure.as_micros() as u64),
                        "gain": t.map(|t| t.gain), "flicker": t.map(|t| t.flicker),
                        "sent_us": sent, "done_us": done, "complete": complete,
                    })
                };
                if withhold {
                    let now = Record::now_us();
                    let mut f = fields(now, now, false);
                    f["withheld"] = true.into();
                    self.shared.record.event("frame", f);
                    continue;
                }
                let brightness = self.shared.lock().controls.get("brightness").unwrap_or(0);
                let t = Instant::now();
                let yuyv = rgb_to_yuyv(&frame.pixels, brightness);
                let encoded = t.elapsed();
                let (sent, done, complete) = self.send_frame(&yuyv, k, generation);
                debug!(seq = k, rendered = ?rendered, ?encoded, sent = ?t.elapsed() - encoded, "frame");
                let mut f = fields(sent, done, complete);
                f["brightness"] = brightness.into();
                self.shared.record.event("frame", f);
                if !complete {
                    break;
                }
                sent_total += 1;
                if self.detach_after_frames == Some(sent_total) {
                    let _ = self.events.send(Event::DetachNow);
                }
            }
        }
    }

    /// Waits for a committed stream with an URB queued. `None` at shutdown.
    fn wait_for_stream(&self) -> Option<(u64, Probe, u64)> {
        let mut st = self.shared.lock();
        loop {
            if st.quit {
                return None;
            }
            if let (Some(p), false) = (st.streaming, st.urbs.is_empty()) {
                return Some((st.generation, p, st.streams));
            }
            st = self
                .shared
                .wake
                .wait_timeout(st, Duration::from_millis(200))
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    /// Builds the simulator for `probe` unless it is the current mode; a new
    /// one starts with the controls' values.
    fn ready_camera(&self, probe: Probe) -> Result<(), crate::error::ConfigError> {
        // The state before the camera: the connection thread locks them in
        // that order.
        let interval = Duration::from_nanos(u64::from(probe.interval) * 100);
        let (exposure, gain_raw) = {
            let st = self.shared.lock();
            let units = st.controls.get("exposure_time_absolute").unwrap_or(166);
            (
                applied_exposure(&st, units, interval),
                st.controls.get("gain").unwrap_or(16),
            )
        };
        let mut guard = lock_camera(&self.camera);
        if let Some((p, cam)) = guard.as_mut() {
            if *p == probe {
                // Traced at start, or streamed before: start from the
                // controls' current values.
                cam.preset(
                    exposure,
                    f64::from(gain_raw) / f64::from(super::controls::GAIN_RAW_PER_UNITY),
                );
                return Ok(());
            }
        }
        let mut cam = SimCamera::with_marker(mode_params(&self.base, &probe), &self.env, self.marker_texture.clone())?;
        cam.preset(
            exposure,
            f64::from(gain_raw) / f64::from(super::controls::GAIN_RAW_PER_UNITY),
        );
        *guard = Some((probe, cam));
        Ok(())
    }

    /// Sleeps until `due`; false if the stream ended meanwhile.
    fn sleep_until(&self, due: Instant, generation: u64) -> bool {
        loop {
            if self.shared.lock().generation != generation {
                return false;
            }
            let now = Instant::now();
            if now >= due {
                return true;
            }
            std::thread::sleep((due - now).min(Duration::from_millis(20)));
        }
    }

    /// Sends one frame; returns (first payload µs, last payload µs, whether
    /// every payload went out).
    fn send_frame(&self, yuyv: &[u8], k: u64, generation: u64) -> (u64, u64, bool) {
        let fid = (k & 1) as u8;
        let mut at = 0;
        let (mut sent, mut done) = (0, 0);
        while at < yuyv.len() || at == 0 {
            let mut st = self.shared.lock();
            let urb = loop {
                if st.generation != generation || st.quit {
                    return (sent, done, false);
                }
                if let Some(u) = st.urbs.pop_front() {
                    break u;
                }
                st = self
                    .shared
                    .wake
                    .wait_timeout(st, Duration::from_millis(100))
                    .unwrap_or_else(|p| p.into_inner())
                    .0;
            };
            let room = (urb.length as usize).saturating_sub(2);
            let end = (at + room).min(yuyv.len());
            let eof = if end == yuyv.len() { 0x02 } else { 0 };
            let mut payload = Vec::with_capacity(2 + end - at);
            payload.extend([2, 0x80 | eof | fid]);
            payload.extend_from_slice(&yuyv[at..end]);
            if at == 0 {
                sent = Record::now_us();
            }
            if let Err(e) = self.shared.send(&st, &usbip::ret_submit(urb.seqnum, 0, &payload)) {
                warn!("sending video: {e}");
                return (sent, done, false);
            }
            done = Record::now_us();
            at = end;
            if room == 0 {
                return (sent, done, false);
            }
        }
        (sent, done, true)
    }
}
