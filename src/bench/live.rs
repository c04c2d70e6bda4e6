//! `lightprobe bench live` (feature `gpu`): the live see-through loop
//! ([`LiveLoop`]) headless on the GPU-simulated stereo HMD, on the real
//! clock ([`Clock::Monotonic`]), for accumulation samples {1, 4, 16} ×
//! shadow lights {0, 1, 4}. A benchmark, not a test: nothing asserts a time.
//!
//! ## What runs
//! - The profile `configs/hmd-sim.toml` (its `[cameras]`: what was measured
//!   of the simulated eyes) at the bench's eye size ([`setup`]: built in
//!   memory, every pixel quantity scaled).
//! - The simulated HMD ([`GpuSimHmd`]) streamed by [`SimHmdSource`] at its
//!   `[sim]` frame rate (60 fps): the loop's frame rate is capped there, so
//!   the table also gives the loop's own work per frame (upload + render +
//!   present), whose inverse is what the loop could do with a faster camera.
//! - Every configuration is forced: `target_hz = 0` (no budget) draws
//!   `max_samples` samples and every light up to `max_shadow_lights`, from
//!   a probe with four lights ([`setup::bench_illumination`], or a
//!   capture's).
//! - Each configuration runs `warmup` frames, then `frames` measured ones,
//!   with the head on the profile's path (a sway), then again at rest.
//!   Registration is the loop's own figure ([`FrameRecord::registration_px`]:
//!   the object's reference points drawn through the tracked pose and the
//!   measured lens, against the truth of the video frame shown), per eye.
//! - With tracking off (a build without OpenCV, which also cannot draw the
//!   marker) the scene is streamed without its marker and the object is
//!   drawn at the simulator's marker pose at rest: the pose is the
//!   simulator's and registration is not measured (so there is no rest
//!   run).
//!
//! ## The simulator's own time
//! [`SimHmdSource`] renders each frame on the loop's thread, inside
//! `next_frame`, on the same GPU: its time is in series with the loop's and
//! inside the latency (capture → read-back). [`LiveBench::sim_render_ms`]
//! is [`GpuSimHmd::render`] timed alone, before the configurations.
//!
//! [`soak`] is the long run (`--soak N`): the process's RSS and the frame
//! time along it.

pub mod setup;
pub mod soak;
pub mod table;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::camera::sim::hmd::Motion;
use crate::camera::video::{Clock, VideoFrame, VideoSource};
use crate::error::{CameraError, Error};
use crate::geom::Rigid;
use crate::render::gpu::Gpu;
use crate::render::hmd::HmdProfile;
use crate::render::live::Illumination;
use crate::render::seethrough::report::{FrameRecord, Spread};
use crate::render::seethrough::run::{LiveInputs, LiveLoop};
use crate::render::seethrough::PoseTracker;
use crate::render::session::Model;
use crate::render::simhmd::{GpuSimHmd, SimHmdSource};

/// Accumulation samples measured.
pub const SAMPLES: [u32; 3] = [1, 4, 16];
/// Shadow lights measured.
pub const LIGHTS: [usize; 3] = [0, 1, 4];
/// The default eye size of the configurations.
pub const DEFAULT_SIZE: (u32, u32) = (1280, 720);
/// The soak's default eye size.
pub const SOAK_SIZE: (u32, u32) = (320, 240);

/// What to run.
#[derive(Clone, Debug)]
pub struct Options {
    /// The HMD profile (`configs/hmd-sim.toml`).
    pub profile: PathBuf,
    /// Each eye's width × height.
    pub size: (u32, u32),
    /// Measured frames per run.
    pub frames: u64,
    /// Frames run before the measured ones.
    pub warmup: u64,
    /// Track the marker (needs OpenCV) or draw at the simulator's rest pose.
    pub tracking: bool,
    /// Light with this capture's probe and lights instead of the bench's.
    pub capture: Option<PathBuf>,
    /// `GpuSimHmd::render` calls timed alone.
    pub sim_frames: usize,
}

impl Options {
    /// The defaults for `profile`: 2×1280×720, 120 frames after 10, tracked.
    pub fn new(profile: impl Into<PathBuf>) -> Options {
        Options {
            profile: profile.into(),
            size: DEFAULT_SIZE,
            frames: 120,
            warmup: 10,
            tracking: true,
            capture: None,
            sim_frames: 10,
        }
    }
}

/// One run's figures (over its measured frames).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Figures {
    /// Frames measured.
    pub frames: u64,
    /// Frames per second (wall).
    pub fps: f64,
    /// Capture (mid-exposure) → read-back, ms.
    pub latency_ms: Spread,
    /// p50 of the stages, ms: upload, tracking (the pose's frame, on the
    /// tracker's thread), render, present (pre-distortion and read-back).
    pub stages_ms: [f64; 4],
    /// p50 of upload + render + present, ms: the loop's own work a frame.
    pub work_ms: f64,
    /// p50 of the source's `next_frame` in the loop, ms: waiting for the
    /// exposure to end and the simulator's render.
    pub source_ms: f64,
    /// Registration against the video shown, px, left and right (none:
    /// not measured).
    pub registration_px: Option<[Spread; 2]>,
    /// Frames with a tracked pose.
    pub tracked: u64,
    /// Video frames skipped (the loop fell behind the camera).
    pub dropped: u64,
    /// Frames shown again (no new video in time).
    pub stale: u64,
    /// The most shadow lights drawn.
    pub lights_drawn: usize,
}

impl Figures {
    /// Of `records` over `wall_s` seconds, the source taking `source_ms`.
    pub fn of(records: &[FrameRecord], wall_s: f64, source_ms: f64) -> Figures {
        let spread = |f: &dyn Fn(&FrameRecord) -> f64| Spread::of(records.iter().map(f));
        let reg: Vec<[f64; 2]> = records.iter().filter_map(|r| r.registration_px).collect();
        Figures {
            frames: records.len() as u64,
            fps: records.len() as f64 / wall_s.max(1e-9),
            latency_ms: spread(&|r| r.latency_ms),
            stages_ms: [
                spread(&|r| r.upload_ms).p50,
                spread(&|r| r.tracking_ms).p50,
                spread(&|r| r.render_ms).p50,
                spread(&|r| r.present_ms).p50,
            ],
            work_ms: spread(&|r| r.upload_ms + r.render_ms + r.present_ms).p50,
            source_ms,
            registration_px: (!reg.is_empty()).then(|| [0, 1].map(|e| Spread::of(reg.iter().map(|r| r[e])))),
            tracked: records
                .iter()
                .filter(|r| r.pose == crate::render::seethrough::pose::PoseState::Tracked)
                .count() as u64,
            dropped: records.windows(2).map(|w| w[1].seq.saturating_sub(w[0].seq + 1)).sum(),
            stale: records.iter().filter(|r| r.stale).count() as u64,
            lights_drawn: records.iter().map(|r| r.lights).max().unwrap_or(0),
        }
    }
}

/// One configuration.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    /// Accumulation samples.
    pub samples: u32,
    /// Shadow lights asked for.
    pub lights: usize,
    /// With the head on the profile's path.
    pub moving: Figures,
    /// At rest (tracked runs only).
    pub rest: Option<Figures>,
}

/// The measurements.
#[derive(Clone, Debug, serde::Serialize)]
pub struct LiveBench {
    /// The adapter.
    pub adapter: String,
    /// The video source.
    pub source: String,
    /// Each eye's size.
    pub size: (u32, u32),
    /// The simulator's samples per pixel per axis.
    pub sim_antialias: u32,
    /// Measured frames per run, after `warmup`.
    pub frames: u64,
    /// Warm-up frames per run.
    pub warmup: u64,
    /// Tracked (ArUco) or at the simulator's rest pose.
    pub tracking: bool,
    /// The head's path in the moving runs.
    pub motion: String,
    /// The probe's name and its lights.
    pub illumination: (String, usize),
    /// `GpuSimHmd::render` alone, ms a frame (both eyes, read back).
    pub sim_render_ms: Spread,
    /// The configurations, samples-major.
    pub rows: Vec<Row>,
}

/// What every run is built from: the GPU, the scaled profile, the
/// simulated HMD (uploaded once; each run streams a clone), the probe.
pub struct Rig {
    gpu: Gpu,
    profile: HmdProfile,
    hmd: GpuSimHmd,
    fixed_pose: Option<Rigid>,
    illumination: Illumination,
    model: Model,
    tracking: bool,
}

impl Rig {
    /// The rig for `profile` at `size` per eye, tracked or not, lit by
    /// `capture`'s probe or the bench's.
    pub fn new(profile: &Path, size: (u32, u32), tracking: bool, capture: Option<&Path>) -> Result<Rig, Error> {
        if tracking && !cfg!(feature = "opencv") {
            return Err(Error::NotSupported {
                what: "marker tracking in this build".into(),
                fix: "build with the opencv feature, or pass --no-tracking".into(),
            });
        }
        let profile = setup::scale_profile(&HmdProfile::load(profile)?, size)?;
        let (sim, fixed_pose) = setup::sim_hmd(&profile, tracking)?;
        let gpu = Gpu::headless()?;
        let hmd = GpuSimHmd::new(&gpu, sim)?;
        let illumination = match capture {
            Some(dir) => Illumination::load(dir, None)?,
            None => setup::bench_illumination(),
        };
        Ok(Rig {
            model: Model::load(None)?,
            gpu,
            profile,
            hmd,
            fixed_pose,
            illumination,
            tracking,
        })
    }

    /// The adapter.
    pub fn adapter(&self) -> &str {
        &self.gpu.name
    }

    /// The scaled profile.
    pub fn profile(&self) -> &HmdProfile {
        &self.profile
    }

    /// Runs the loop with `samples` and `lights` forced, the head on
    /// `motion`: `warmup` frames, then `frames` handed to `each` (with the
    /// step's wall time). Returns the measured frames' wall seconds and the
    /// p50 of their source calls (ms).
    pub fn run(
        &self,
        samples: u32,
        lights: usize,
        motion: Motion,
        (warmup, frames): (u64, u64),
        mut each: impl FnMut(&FrameRecord, Duration),
    ) -> Result<(f64, f64), Error> {
        let mut profile = self.profile.clone();
        profile.live.target_hz = 0.0;
        profile.live.max_samples = samples;
        profile.live.max_shadow_lights = lights;
        profile.live.validate()?;
        let mut hmd = self.hmd.clone();
        hmd.set_motion(motion);
        let took = Arc::new(Mutex::new(Vec::new()));
        let inner = SimHmdSource::new(hmd, Clock::Monotonic);
        // Scoring only: the simulator's truth on the source's own time.
        let truth = self.tracking.then(|| inner.scorer());
        let source = Timed {
            inner,
            took: took.clone(),
        };
        let inputs = LiveInputs {
            source: Box::new(source),
            clock: Clock::Monotonic,
            tracker: if self.tracking { Some(tracker(&profile)?) } else { None },
            fixed_pose: self.fixed_pose,
            illumination: self.illumination.clone(),
            feed: None,
            scorer: truth,
            out_dir: None,
            slow_sample_ms: 0.0,
        };
        let mut lp = LiveLoop::new(&self.gpu, &profile, &self.model, inputs)?;
        for _ in 0..warmup {
            lp.step()?;
        }
        let calls = took.lock().map_or(0, |t| t.len());
        let start = Instant::now();
        let mut last = start;
        let mut done = 0;
        while done < frames {
            // `None`: no video in the frame timeout; the loop asks again.
            if let Some(step) = lp.step()? {
                let now = Instant::now();
                each(&step.record, now - last);
                last = now;
                done += 1;
            }
        }
        let wall = start.elapsed().as_secs_f64();
        let source_ms = took
            .lock()
            .map_or(f64::NAN, |t| Spread::of(t[calls.min(t.len())..].iter().copied()).p50);
        Ok((wall, source_ms))
    }

    /// [`GpuSimHmd::render`] alone, `n` frames after one, ms.
    pub fn time_sim(&self, n: usize) -> Result<Spread, Error> {
        self.hmd.render(0, true)?;
        let mut t = Vec::with_capacity(n);
        for seq in 1..=n as u64 {
            let s = Instant::now();
            self.hmd.render(seq, true)?;
            t.push(s.elapsed().as_secs_f64() * 1e3);
        }
        Ok(Spread::of(t))
    }
}

/// Runs every configuration; writes the plots into `out`.
pub fn run(opts: &Options, out: &Path) -> Result<LiveBench, Error> {
    let rig = Rig::new(&opts.profile, opts.size, opts.tracking, opts.capture.as_deref())?;
    let sim = rig.profile.sim.as_ref().expect("the rig has [sim]");
    let motion = sim.head.motion.clone();
    let mut b = LiveBench {
        adapter: rig.adapter().to_string(),
        source: SimHmdSource::new(rig.hmd.clone(), Clock::Monotonic).describe(),
        size: opts.size,
        sim_antialias: sim.antialias,
        frames: opts.frames,
        warmup: opts.warmup,
        tracking: opts.tracking,
        motion: format!("{motion:?}"),
        illumination: (rig.illumination.name.clone(), rig.illumination.lights.len()),
        sim_render_ms: rig.time_sim(opts.sim_frames)?,
        rows: Vec::new(),
    };
    for &samples in &SAMPLES {
        for &lights in &LIGHTS {
            let measure = |m: Motion| -> Result<Figures, Error> {
                let mut records = Vec::with_capacity(opts.frames as usize);
                let (wall, source_ms) = rig.run(samples, lights, m, (opts.warmup, opts.frames), |r, _| {
                    records.push(r.clone())
                })?;
                Ok(Figures::of(&records, wall, source_ms))
            };
            let moving = measure(motion.clone())?;
            let rest = if opts.tracking {
                Some(measure(Motion::Still)?)
            } else {
                None
            };
            tracing::info!(
                samples,
                lights,
                fps = moving.fps,
                latency_p99_ms = moving.latency_ms.p99,
                "bench live"
            );
            b.rows.push(Row {
                samples,
                lights,
                moving,
                rest,
            });
        }
    }
    table::plot(&b, out)?;
    Ok(b)
}

/// The simulated source, timing each `next_frame` (ms): the simulator
/// renders in it, on the loop's thread.
struct Timed {
    inner: SimHmdSource,
    took: Arc<Mutex<Vec<f64>>>,
}

impl VideoSource for Timed {
    fn describe(&self) -> String {
        self.inner.describe()
    }
    fn eyes(&self) -> usize {
        self.inner.eyes()
    }
    fn size(&self) -> (u32, u32) {
        self.inner.size()
    }
    fn next_frame(&mut self, timeout: Duration) -> Result<Option<VideoFrame>, CameraError> {
        let start = Instant::now();
        let f = self.inner.next_frame(timeout);
        if let Ok(mut t) = self.took.lock() {
            t.push(start.elapsed().as_secs_f64() * 1e3);
        }
        f
    }
}

/// The ArUco tracker on the left eye's measured lens.
#[cfg(feature = "opencv")]
fn tracker(profile: &HmdProfile) -> Result<Box<dyn PoseTracker>, Error> {
    let m = profile
        .measured
        .as_ref()
        .ok_or_else(|| Error::invalid("the HMD profile", "no [cameras]: the tracker needs the measured lens"))?;
    Ok(Box::new(crate::render::seethrough::track::ArucoTracker::new(
        m.cameras[0].clone(),
        &profile.live.marker,
    )?))
}

/// Without OpenCV there is no tracker ([`Rig::new`] says so first).
#[cfg(not(feature = "opencv"))]
fn tracker(_: &HmdProfile) -> Result<Box<dyn PoseTracker>, Error> {
    Err(Error::NotSupported {
        what: "marker tracking in this build".into(),
        fix: "build with the opencv feature, or pass --no-tracking".into(),
    })
}
