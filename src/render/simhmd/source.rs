//! The GPU-rendered simulated HMD as a [`VideoSource`]: frames paced by the
//! loop's clock, stamped at mid-exposure, with injected faults for tests.
//!
//! Frame k's exposure runs from k/fps to k/fps + T; it is stamped with its
//! middle, `captured` = k/fps + T/2 ([`SimHmdSource::frame_time`]), and is
//! ready at its end.
//! - With a virtual clock ([`Clock::Virtual`]) `next_frame` returns the next
//!   frame at once and moves the clock to that frame's end of exposure, so
//!   a test sees the same frames and times on every run.
//! - With [`Clock::Monotonic`] the source paces in real time from its first
//!   `next_frame` (time origin t₀): it sleeps until frame k's end of
//!   exposure, stamps it t₀ + k/fps + T/2, and when rendering (or the loop)
//!   falls behind it skips to the newest frame whose exposure has ended,
//!   counting the skipped ones as dropped ([`SimHmdSource::dropped`]).

use std::ops::Range;
use std::time::Duration;

use super::GpuSimHmd;
use crate::camera::sim::hmd::{HmdTruth, SimHmd};
use crate::camera::video::{Clock, VideoFrame, VideoSource};
use crate::error::CameraError;

/// The simulated stereo HMD's video: [`GpuSimHmd`] frames behind
/// [`VideoSource`].
pub struct SimHmdSource {
    hmd: GpuSimHmd,
    clock: Clock,
    noise: bool,
    /// The next frame to deliver.
    next: u64,
    /// t₀ on the clock (zero on a virtual clock; set at the first frame on
    /// the monotonic one).
    origin: Option<Duration>,
    /// The same origin, for the scorer ([`SimHmdSource::scorer`]).
    shared_origin: std::sync::Arc<std::sync::OnceLock<Duration>>,
    dropped: u64,
    stall: Option<Range<u64>>,
    disconnect: Option<Range<u64>>,
}

/// The camera id in errors.
const ID: &str = "simulated HMD";

impl SimHmdSource {
    /// The source of `hmd`'s frames on `clock`, with the sensor's noise.
    pub fn new(hmd: GpuSimHmd, clock: Clock) -> SimHmdSource {
        let origin = clock.is_virtual().then_some(Duration::ZERO);
        SimHmdSource {
            hmd,
            clock,
            noise: true,
            next: 0,
            origin,
            shared_origin: Default::default(),
            dropped: 0,
            stall: None,
            disconnect: None,
        }
    }

    /// The truth at a time on the loop's clock — each eye ← marker and the
    /// true lenses — for **scoring only**: the simulator's path is on its
    /// own time from the source's origin (zero on a virtual clock, the first
    /// frame's on the monotonic one), so the scorer takes that origin off.
    pub fn scorer(&self) -> crate::render::seethrough::run::Scorer {
        let sim = self.hmd.sim().clone();
        let origin = self.shared_origin.clone();
        let virtual_clock = self.clock.is_virtual();
        Box::new(move |t: f64| {
            let t0 = if virtual_clock {
                0.0
            } else {
                origin.get()?.as_secs_f64()
            };
            let (world_from_marker, _, _) = sim.marker.as_ref()?;
            Some(crate::render::seethrough::run::Truth {
                eye_from_marker: [0, 1].map(|e| {
                    sim.params
                        .world_from_eye(e, t - t0)
                        .inverse()
                        .compose(world_from_marker)
                }),
                cameras: sim.cameras.clone(),
            })
        })
    }

    /// With the sensor's noise (the default) or without (every code at its
    /// mean electrons).
    pub fn with_noise(mut self, on: bool) -> SimHmdSource {
        self.noise = on;
        self
    }

    /// Fault injection: the frames `seqs` never come (a hung camera).
    /// While the next frame would be one of them `next_frame` waits its
    /// timeout and returns `Ok(None)`; the stream resumes with frame
    /// `seqs.end` at its own time (a gap in `seq`, not counted as dropped).
    pub fn with_stall(mut self, seqs: Range<u64>) -> SimHmdSource {
        self.stall = Some(seqs);
        self
    }

    /// Fault injection: in the slots of frames `seqs` the device is gone:
    /// each slot, at its frame's time, gives
    /// [`CameraError::Disconnected`]; then frames come again.
    pub fn with_disconnect(mut self, seqs: Range<u64>) -> SimHmdSource {
        self.disconnect = Some(seqs);
        self
    }

    /// Frame `seq`'s capture timestamp (mid-exposure) from the time origin:
    /// seq/fps + T/2.
    pub fn frame_time(&self, seq: u64) -> Duration {
        Duration::from_secs_f64(self.hmd.sim().params.frame_time(seq))
    }

    /// Frame `seq`'s end of exposure from the time origin: seq/fps + T.
    fn end_of_exposure(&self, seq: u64) -> Duration {
        let p = &self.hmd.sim().params;
        Duration::from_secs_f64(seq as f64 / p.fps + p.exposure_ms * 1e-3)
    }

    /// The newest frame whose exposure has ended `elapsed` after the origin.
    fn newest_done(&self, elapsed: Duration) -> Option<u64> {
        let p = &self.hmd.sim().params;
        let since = elapsed.as_secs_f64() - p.exposure_ms * 1e-3;
        if since < 0.0 {
            return None;
        }
        let mut k = (since * p.fps).floor() as u64;
        // Floating point may put the floor one frame out either way.
        while k > 0 && self.end_of_exposure(k) > elapsed {
            k -= 1;
        }
        while self.end_of_exposure(k + 1) <= elapsed {
            k += 1;
        }
        Some(k)
    }

    /// Frames skipped because the source or its reader fell behind real time.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// The truth of frame `seq` — FOR SCORING ONLY: the loop must never
    /// read it (it tracks the marker in the frames, as on a rig).
    pub fn truth(&self, seq: u64) -> HmdTruth {
        self.hmd.sim().truth(seq)
    }

    /// The simulator (its truth is for scoring only).
    pub fn sim(&self) -> &SimHmd {
        self.hmd.sim()
    }

    /// The renderer.
    pub fn gpu(&self) -> &GpuSimHmd {
        &self.hmd
    }

    /// Waits on the clock until `target` (a virtual clock is moved there).
    fn wait_until(&self, target: Duration) {
        match &self.clock {
            Clock::Virtual(v) => v.set(target),
            Clock::Monotonic => {
                let now = self.clock.now();
                if target > now {
                    std::thread::sleep(target - now);
                }
            }
        }
    }
}

impl VideoSource for SimHmdSource {
    fn describe(&self) -> String {
        let p = &self.hmd.sim().params;
        format!(
            "simulated stereo HMD {}×{} at {} fps on {}",
            p.width,
            p.height,
            p.fps,
            self.hmd.adapter()
        )
    }

    fn eyes(&self) -> usize {
        2
    }

    fn size(&self) -> (u32, u32) {
        let p = &self.hmd.sim().params;
        (p.width, p.height)
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Option<VideoFrame>, CameraError> {
        let now = self.clock.now();
        let origin = *self.origin.get_or_insert(now);
        self.shared_origin.get_or_init(|| origin);
        // In a stall the next frame is the first after it; `next` stays
        // put, so every call until then sees the stall.
        let mut k = self.next;
        let stalled = self.stall.as_ref().is_some_and(|s| s.contains(&k));
        if stalled {
            k = self.stall.as_ref().map_or(k, |s| s.end);
        }
        if !self.clock.is_virtual() {
            if let Some(newest) = self.newest_done(now.saturating_sub(origin)) {
                if newest > k {
                    self.dropped += newest - k;
                    k = newest;
                    self.next = k;
                }
            }
        }
        let ready = origin + self.end_of_exposure(k);
        if (stalled || !self.clock.is_virtual()) && ready > now + timeout {
            self.wait_until(now + timeout);
            return Ok(None);
        }
        self.wait_until(ready);
        self.next = k + 1;
        if self.disconnect.as_ref().is_some_and(|d| d.contains(&k)) {
            return Err(CameraError::Disconnected {
                camera: ID.into(),
                detail: format!("fault injected at frame {k}"),
            });
        }
        let eyes = self.hmd.render(k, self.noise).map_err(|e| CameraError::Device {
            camera: ID.into(),
            context: format!("rendering frame {k}"),
            source: std::io::Error::other(e.to_string()),
        })?;
        let p = &self.hmd.sim().params;
        Ok(Some(VideoFrame {
            seq: k,
            captured: origin + self.frame_time(k),
            exposure: Duration::from_secs_f64(p.exposure_ms * 1e-3),
            gain: p.gain,
            eyes: eyes.into(),
        }))
    }
}
