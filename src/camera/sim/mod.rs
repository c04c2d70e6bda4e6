//! The simulated camera (`SimCamera`): the ground truth of every test.
//!
//! In: [`SimParams`] and an [`Environment`]. Out: [`Frame`]s, plus
//! [`SimTruth`] — per-pixel radiance, the response curve, the ball's circle
//! and the exposure each frame really had.
//!
//! Models (see [`sensor`] for the photon-to-code chain and [`scene`] for the
//! optics):
//! - **Latency.** When a control is written, `queued_buffers` frames are
//!   already captured and the sensor is exposing the next one; the new value
//!   takes effect `latency_frames` frames after the queue. Draining discards
//!   the queue, so after a drain exactly `latency_frames` stale frames remain.
//!   Before the stream's first frame nothing is queued or exposing: a value
//!   written then is the first frame's, and a drain discards nothing (as
//!   `uvcvideo` behaves with `lightprobe sim-uvc`, [`uvc`]).
//! - **Exposure** is quantised to 100 µs and limited to
//!   `exposure_min_s..=exposure_max_s`; without dynamic frame rate also to the
//!   frame interval. With it, a long exposure stretches the frame interval.
//! - **Flicker.** Light ∝ 1 + m·cos(4πf t); a frame exposed over [t₀, t₀+T]
//!   integrates to 1 + m·(sin 4πf(t₀+T) − sin 4πf t₀)/(4πfT).
//! - **Faults**: dropped frames (sequence gaps), a disconnect, a stuck
//!   exposure control.
//! - **Determinism.** Frame k's noise comes from `Rng::stream(seed, k, row)`,
//!   drawn by the sensor model `[sim.sensor] model` selects (`fast`, the
//!   default, or `exact`, the reference: [`sensor`]).
//! - **Trace cache.** The scene is traced once per distinct scene per
//!   process, not once per camera open ([`cache`]).
//! - **Cards.** A printed ArUco marker can stand in the scene
//!   (`[sim.marker]`, its texture drawn by OpenCV through the caller:
//!   [`SimCamera::with_marker`]), and a simulated operator can hold a card —
//!   a calibration board — in front of the camera ([`SimCamera::hold`]);
//!   both are lit by the environment ([`card`]).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::camera::{Camera, CameraInfo, CameraLimits};
use crate::envmap::{Environment, ProceduralSky};
use crate::error::{CameraError, ConfigError};
use crate::image::Frame;
use crate::units::{nd_transmission, quantize_100us};

pub mod cache;
pub mod card;
pub mod hmd;
mod imager;
pub mod params;
pub mod scene;
pub mod sensor;
mod truth;
pub mod usb;
pub mod uvc;
pub mod views;

pub use truth::{FrameTruth, MarkerTruth, SimTruth};

use card::{Card, Irradiance};
pub use imager::SimImager;
pub use params::{SimMarker, SimParams, SimPixelFormat, SimProfile};
use scene::Scene;
use views::RayMap;

/// Builds the environment named by `params.environment`.
pub fn load_environment(params: &SimParams) -> Result<Environment, crate::Error> {
    if params.environment == "builtin" {
        return Ok(Environment::Procedural(ProceduralSky::default()));
    }
    let path = std::path::Path::new(&params.environment);
    Ok(Environment::LatLong(crate::io::exr::read_latlong(path)?))
}

#[derive(Clone, Copy, Debug)]
struct Controls {
    exposure: Duration,
    gain: f64,
    transmission: f64,
}

/// UVC gain is an integer control; the simulator quantises to 1/16.
fn quantize_gain(gain: f64) -> f64 {
    (gain * 16.0).round() / 16.0
}

/// The simulated streaming camera (webcam profile).
pub struct SimCamera {
    params: SimParams,
    info: CameraInfo,
    imager: SimImager,
    truth: SimTruth,
    /// (first seq with these controls, controls), in order.
    timeline: Vec<(u64, Controls)>,
    /// Next seq the app would dequeue.
    head: u64,
    /// Start time of frame `head` on the virtual clock.
    clock: Duration,
    delivered: u64,
    exposure_sets: u64,
    disconnected: bool,
    od: f64,
    /// Wall-clock start of the stream (for `realtime`).
    started: std::time::Instant,
    /// The card a simulated operator holds up, and the rays it is traced with.
    held: Option<(Card, Arc<RayMap>)>,
}

impl SimCamera {
    /// Builds the camera and traces its scene (the expensive part), or takes
    /// the trace from the process-wide [`cache::TraceCache`] when the same
    /// scene was traced before. A scene with a marker (`params.marker`)
    /// needs its texture: use [`SimCamera::with_marker`].
    pub fn new(params: SimParams, env: &Environment) -> Result<Self, ConfigError> {
        Self::with_marker(params, env, None)
    }

    /// [`SimCamera::new`] with the printed marker `params.marker` asks for,
    /// drawn as `texture` (in the marker frame of [`SimMarker`]; OpenCV draws
    /// it, `track::marker_texture`, which this stage cannot call).
    pub fn with_marker(
        params: SimParams,
        env: &Environment,
        texture: Option<Arc<dyn crate::image::Target>>,
    ) -> Result<Self, ConfigError> {
        params.validate()?;
        let camera = params.camera_model();
        let ball = params.ball.clone();
        let world_from_cam = scene::rig_pose(
            ball.distance_m,
            params.yaw_deg.to_radians(),
            params.pitch_deg.to_radians(),
        );
        // The marker's card (its light is an integral over the environment)
        // is built only when the scene is traced, not on a cache hit.
        let (card, marker) = match (&params.marker, texture) {
            (None, _) => (None, None),
            (Some(m), Some(texture)) => {
                let world_from_marker = m.world_from_marker();
                let cam_from_marker = world_from_cam.inverse().compose(&world_from_marker);
                let truth = MarkerTruth {
                    marker: m.clone(),
                    world_from_marker,
                };
                (Some((texture, cam_from_marker)), Some(truth))
            }
            (Some(_), None) => {
                return Err(ConfigError::invalid(
                    "sim.marker",
                    "the simulated marker is drawn by OpenCV: open the camera through lightprobe's capture \
                     (a build with the opencv feature), or remove [sim.marker]",
                ))
            }
        };
        let scene = Scene {
            camera: &camera,
            world_from_cam,
            ball: &ball,
            env,
            flat: params.flat_radiance,
            cards: &[],
        };
        let key = cache::TraceKey::new(&params, env);
        let radiance = cache::TraceCache::global().get_or_trace(key, || {
            let cards: Vec<Card> = card
                .map(|(texture, pose)| Card::facing(texture, pose, &world_from_cam, &Irradiance::of(env)))
                .into_iter()
                .collect();
            Scene { cards: &cards, ..scene }.render(params.antialias)
        });
        let circle = scene.ball_circle();
        let ball_centre_world = world_from_cam.apply(scene.ball_center_cam());
        let imager = SimImager::new(radiance.clone(), &camera, &params.sensor, params.seed);
        let truth = SimTruth {
            radiance,
            sensor: params.sensor.clone(),
            ball: circle,
            camera,
            world_from_cam,
            ball_centre_world,
            marker,
            frames: Arc::new(Mutex::new(Vec::new())),
        };
        let interval = Duration::from_secs_f64(params.frame_interval_s);
        let max = if params.dynamic_framerate {
            Duration::from_secs_f64(params.exposure_max_s)
        } else {
            Duration::from_secs_f64(params.exposure_max_s.min(params.frame_interval_s))
        };
        let info = CameraInfo {
            id: format!("sim-{}", params.seed),
            backend: "sim".into(),
            model: format!("lightprobe SimCamera ({:?})", params.profile).to_lowercase(),
            width: params.width,
            height: params.height,
            bit_depth: params.sensor.output_bits,
            limits: CameraLimits {
                exposure_min: quantize_100us(Duration::from_secs_f64(params.exposure_min_s))
                    .max(Duration::from_micros(100)),
                exposure_max: quantize_100us(max),
                exposure_step: Duration::from_micros(100),
                gain_min: 1.0,
                gain_max: params.gain_max,
                frame_interval: interval,
                nd_available: true,
            },
            on_demand: false,
        };
        let initial = Controls {
            exposure: quantize_100us(Duration::from_secs_f64(1.0 / 60.0)),
            gain: 1.0,
            transmission: 1.0,
        };
        Ok(SimCamera {
            params,
            info,
            imager,
            truth,
            timeline: vec![(0, initial)],
            head: 0,
            clock: Duration::ZERO,
            delivered: 0,
            exposure_sets: 0,
            disconnected: false,
            od: 0.0,
            started: std::time::Instant::now(),
            held: None,
        })
    }

    /// A simulated operator holds `card` in front of the camera (nearer than
    /// anything in the scene) from the next frame on; `None` puts it down.
    /// Build it with [`Card::facing`], its pose in the camera frame.
    pub fn hold(&mut self, card: Option<Card>) {
        self.held = card.map(|c| {
            let rays = match self.held.take() {
                Some((_, rays)) => rays,
                None => Arc::new(RayMap::new(&self.truth.camera, self.params.antialias)),
            };
            (c, rays)
        });
    }

    /// Sets the exposure and gain the stream starts with, effective from
    /// the next frame: for a camera that is not exposing yet (the simulated
    /// UVC camera before its first frame). Clamped to the limits.
    pub fn preset(&mut self, exposure: Duration, gain: f64) {
        let lim = &self.info.limits;
        let mut c = self.current();
        c.exposure = quantize_100us(exposure).clamp(lim.exposure_min, lim.exposure_max);
        c.gain = quantize_gain(gain.clamp(lim.gain_min, lim.gain_max));
        self.timeline.retain(|(s, _)| *s < self.head);
        self.timeline.push((self.head, c));
    }

    /// Ground truth (radiance, response, ball circle, per-frame log).
    pub fn truth(&self) -> SimTruth {
        self.truth.clone()
    }

    /// The imager, for building a simulated DSLR body on the same scene.
    pub fn imager(&self) -> SimImager {
        self.imager.clone()
    }

    fn controls_at(&self, seq: u64) -> Controls {
        self.timeline
            .iter()
            .rev()
            .find(|(s, _)| *s <= seq)
            .map(|(_, c)| *c)
            .unwrap_or(self.timeline[0].1)
    }

    fn current(&self) -> Controls {
        self.timeline.last().map(|(_, c)| *c).unwrap_or(self.timeline[0].1)
    }

    fn change(&mut self, delay: u64, f: impl FnOnce(&mut Controls)) {
        // Before the stream starts nothing is exposing or queued: the first
        // frame has the value (what `uvcvideo` shows with sim-uvc).
        let eff = if self.head == 0 {
            0
        } else {
            self.head + self.params.queued_buffers + delay
        };
        let mut c = self.current();
        f(&mut c);
        self.timeline.retain(|(s, _)| *s < eff);
        self.timeline.push((eff, c));
    }

    fn flicker(&self, start: Duration, exposure: Duration) -> f64 {
        let f = self.params.flicker.mains_hz;
        if f == 0.0 {
            return 1.0;
        }
        let w = 4.0 * std::f64::consts::PI * f;
        let (t0, t) = (start.as_secs_f64(), exposure.as_secs_f64());
        1.0 + self.params.flicker.depth * ((w * (t0 + t)).sin() - (w * t0).sin()) / (w * t)
    }

    fn check_connected(&self) -> Result<(), CameraError> {
        if self.disconnected {
            return Err(CameraError::Disconnected {
                camera: self.info.id.clone(),
                detail: "simulated disconnect".into(),
            });
        }
        Ok(())
    }

    /// Advances the virtual clock by one frame; returns its truth.
    fn produce(&mut self) -> FrameTruth {
        let seq = self.head;
        let c = self.controls_at(seq);
        let interval = self.info.limits.frame_interval.max(c.exposure);
        let dropped = self.params.faults.drop_every > 0 && seq > 0 && seq.is_multiple_of(self.params.faults.drop_every);
        let t = FrameTruth {
            seq,
            exposure: c.exposure,
            gain: c.gain,
            transmission: c.transmission,
            flicker: self.flicker(self.clock, c.exposure),
            dropped,
            start: self.clock,
        };
        if let Ok(mut log) = self.truth.frames.lock() {
            log.push(t.clone());
        }
        self.head += 1;
        self.clock += interval;
        if self.params.realtime {
            // A real camera delivers frame k no earlier than its end of exposure.
            if let Some(wait) = self.clock.checked_sub(self.started.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        t
    }

    /// Produces frames until one is delivered (skipping dropped ones).
    fn deliver(&mut self) -> Result<(FrameTruth, Duration), CameraError> {
        self.check_connected()?;
        let faults = &self.params.faults;
        usb::SimUsb::global().before_frame(faults, self.delivered, &self.info.id)?;
        if let (Some(n), None) = (faults.disconnect_after_frames, faults.replug_after_ms) {
            if self.delivered >= n {
                self.disconnected = true;
                self.check_connected()?;
            }
        }
        loop {
            let start = self.clock;
            let t = self.produce();
            if !t.dropped {
                self.delivered += 1;
                return Ok((t, start));
            }
        }
    }
}

impl Camera for SimCamera {
    fn info(&self) -> &CameraInfo {
        &self.info
    }

    fn set_exposure(&mut self, exposure: Duration) -> Result<Duration, CameraError> {
        self.check_connected()?;
        let lim = &self.info.limits;
        let applied = quantize_100us(exposure);
        if applied < lim.exposure_min || applied > lim.exposure_max {
            return Err(CameraError::ControlOutOfRange {
                control: "exposure_time_absolute".into(),
                value: format!("{:?}", exposure),
                min: format!("{:?}", lim.exposure_min),
                max: format!("{:?}", lim.exposure_max),
            });
        }
        self.exposure_sets += 1;
        let stuck = self
            .params
            .faults
            .stuck_exposure_after_sets
            .is_some_and(|n| self.exposure_sets > n);
        if !stuck {
            self.change(self.params.latency_frames, |c| c.exposure = applied);
        }
        Ok(applied)
    }

    fn set_gain(&mut self, gain: f64) -> Result<f64, CameraError> {
        self.check_connected()?;
        let lim = &self.info.limits;
        if !(gain >= lim.gain_min && gain <= lim.gain_max) {
            return Err(CameraError::ControlOutOfRange {
                control: "gain".into(),
                value: gain.to_string(),
                min: lim.gain_min.to_string(),
                max: lim.gain_max.to_string(),
            });
        }
        let applied = quantize_gain(gain);
        self.change(self.params.latency_frames, |c| c.gain = applied);
        Ok(applied)
    }

    fn set_nd(&mut self, od: f64) -> Result<f64, CameraError> {
        self.check_connected()?;
        if !(0.0..=6.0).contains(&od) {
            return Err(CameraError::ControlOutOfRange {
                control: "nd_optical_density".into(),
                value: od.to_string(),
                min: "0".into(),
                max: "6".into(),
            });
        }
        let t = nd_transmission(od);
        if od != self.od {
            // The filter is in the light path from the next exposure on.
            self.change(0, |c| c.transmission = t);
            self.od = od;
        }
        Ok(t)
    }

    fn drain(&mut self) -> Result<usize, CameraError> {
        self.check_connected()?;
        if self.head == 0 {
            return Ok(0); // not streaming yet: no buffer is queued (V4L2 too)
        }
        let n = self.params.queued_buffers;
        for _ in 0..n {
            self.produce();
        }
        Ok(n as usize)
    }

    fn next_frame(&mut self) -> Result<Frame, CameraError> {
        let (t, start) = self.deliver()?;
        let pixels = match &self.held {
            Some((card, rays)) => {
                let radiance = card::composite(&self.truth.radiance, rays, card);
                self.imager
                    .expose_radiance(&radiance, t.seq, t.exposure, t.gain, t.transmission, t.flicker)
            }
            None => self.imager.expose(t.seq, t.exposure, t.gain, t.transmission, t.flicker),
        };
        let pixels = match self.params.pixel_format {
            SimPixelFormat::Rgb => pixels,
            // The webcam's wire format and the host's decoder, both ours.
            SimPixelFormat::Yuyv => crate::camera::convert::yuyv_to_rgb(
                &self.info.id,
                &crate::camera::convert::rgb_to_yuyv(&pixels, 0),
                self.info.width,
                self.info.height,
                self.info.width as usize * 2,
            )?,
        };
        Ok(Frame {
            seq: t.seq,
            timestamp: start,
            width: self.info.width,
            height: self.info.height,
            bit_depth: self.info.bit_depth,
            pixels,
            reported: None,
        })
    }

    fn skip_frames(&mut self, n: usize) -> Result<(), CameraError> {
        for _ in 0..n {
            self.deliver()?;
        }
        Ok(())
    }
}

impl SimCamera {
    /// Virtual time since the stream started (what a real camera would have taken).
    pub fn clock(&self) -> Duration {
        self.clock
    }
}
