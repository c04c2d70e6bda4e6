//! The loop itself (see the module above): [`LiveLoop::new`] builds the
//! stereo renderer for a measured HMD profile, [`LiveLoop::run`] presents
//! frames and returns the [`LiveReport`].
//!
//! Timing. On [`Clock::Monotonic`] every time is measured: a frame's
//! latency is its read-back time minus its mid-exposure stamp. On a
//! [`Clock::Virtual`] the source sets the clock to each frame's end of
//! exposure, the tracker's result for frame k is used from frame
//! k + `tracking_lag_frames` on, and the present is the capture time plus
//! `virtual_latency_ms`: deterministic, never timed. The stage times in the
//! report are wall times in both.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crossbeam_channel::Receiver;
use glam::DVec3;

use super::budget::Budget;
use super::pose::{PoseFilter, PoseState};
use super::report::{FrameRecord, LiveReport, Spread};
use super::tracker::{PoseTracker, TrackThread};
use crate::camera::video::{Clock, EyeImage, VideoFrame, VideoSource};
use crate::error::{CameraError, Error};
use crate::geom::{CameraModel, Rigid};
use crate::illum::lights::Light;
use crate::render::gpu::Gpu;
use crate::render::hmd::{Eye, HmdProfile, Measured};
use crate::render::live::{newest, Illumination};
use crate::render::session::Model;
use crate::render::shade::Object;
use crate::render::shadow::Catcher;
use crate::render::video_gpu::VideoPath;
use crate::render::warp::Stereo;

/// The truth of one instant, for scoring only: each eye's camera ← marker
/// and its true lens.
#[derive(Clone, Debug)]
pub struct Truth {
    /// camera ← marker, left and right.
    pub eye_from_marker: [Rigid; 2],
    /// The true lenses, left and right.
    pub cameras: [CameraModel; 2],
}

/// The truth at a time (seconds on the loop's clock), for scoring only.
pub type Scorer = Box<dyn Fn(f64) -> Option<Truth>>;

/// One presented frame: the side-by-side image (after the lens
/// pre-distortion, linear radiance) and its record.
pub struct Step {
    /// 2·width × height RGBA radiance.
    pub image: Vec<[f32; 4]>,
    /// What was measured.
    pub record: FrameRecord,
    /// The effective exposure (time × gain, seconds) of the video frame
    /// shown: what [`super::encode::DisplayEncoder`] encodes it back at.
    pub exposure_s: f64,
}

/// Frame records kept for the report (and its statistics): the last
/// 20 000, about 4 MB, so a loop that runs for hours does not grow; the
/// counts of frames, stale and late frames cover the whole run.
pub const KEEP_RECORDS: usize = 20_000;

/// What the loop keeps from frame to frame.
#[derive(Default)]
struct State {
    started: Option<Instant>,
    frame: u64,
    /// The last [`KEEP_RECORDS`] frames' records.
    records: std::collections::VecDeque<FrameRecord>,
    /// Frames stale and late over the whole run.
    stale: u64,
    late: u64,
    messages: Vec<String>,
    /// The newest video frame, shared (a stale frame shows it again
    /// without copying both eyes' codes).
    last: Option<std::sync::Arc<VideoFrame>>,
    dropped: u64,
    swaps: Vec<u64>,
    missing_since: Option<u64>,
    latency_estimate: Duration,
    last_reconnect: Option<Instant>,
}

/// What the loop is built from.
pub struct LiveInputs {
    /// The video.
    pub source: Box<dyn VideoSource>,
    /// The clock its stamps are on.
    pub clock: Clock,
    /// The marker tracker (none: the objects stay at `fixed_pose`).
    pub tracker: Option<Box<dyn PoseTracker>>,
    /// left eye ← marker when there is no tracker.
    pub fixed_pose: Option<Rigid>,
    /// The probe to start with.
    pub illumination: Illumination,
    /// New probes while it runs.
    pub feed: Option<Receiver<Illumination>>,
    /// Scoring only: the simulator's truth.
    pub scorer: Option<Scorer>,
    /// Write each presented frame here (`left/` and `right/` PNGs).
    pub out_dir: Option<PathBuf>,
    /// A test hook: added to every sample's measured render time, ms (a
    /// pass artificially slowed).
    pub slow_sample_ms: f64,
}

/// The running loop.
pub struct LiveLoop<'g> {
    gpu: &'g Gpu,
    profile: HmdProfile,
    measured: Measured,
    stereo: Stereo<'g>,
    /// Each eye's GPU linearise + undistort.
    video: [VideoPath; 2],
    model: &'g Model,
    marker_from_object: Rigid,
    object_rotation: glam::DMat3,
    reference_points: Vec<DVec3>,
    lights: Vec<Light>,
    budget: Budget,
    filter: PoseFilter,
    tracker: Option<TrackThread>,
    inputs: LiveInputs,
    state: State,
}

impl<'g> LiveLoop<'g> {
    /// The loop for `profile` (it must have `[cameras]`: the loop reads what
    /// was measured) drawing `model`.
    pub fn new(
        gpu: &'g Gpu,
        profile: &HmdProfile,
        model: &'g Model,
        mut inputs: LiveInputs,
    ) -> Result<LiveLoop<'g>, Error> {
        let measured = profile.measured.clone().ok_or_else(|| {
            Error::invalid(
                "the HMD profile",
                "the live loop needs the cameras' calibration: add [cameras] (camera.yml, stereo.yml and \
                 response.csv of each eye; `tools/hmd-sim-calibrate` makes them for the simulated HMD)",
            )
        })?;
        if inputs.source.size() != (profile.eye.width, profile.eye.height) || inputs.source.eyes() != 2 {
            return Err(Error::invalid(
                "the video source",
                format!(
                    "{} gives {} eye(s) of {:?}; the profile wants 2 of {}×{}",
                    inputs.source.describe(),
                    inputs.source.eyes(),
                    inputs.source.size(),
                    profile.eye.width,
                    profile.eye.height
                ),
            ));
        }
        let live = &profile.live;
        let ill = &inputs.illumination;
        let mut stereo = Stereo::new(gpu, profile, &ill.diffuse)?;
        for eye in [Eye::Left, Eye::Right] {
            stereo.eye(eye).set_probe(0, &ill.diffuse, ill.glossy.as_ref())?;
        }
        // The object: its bounding box's longest side `size_m`, centred at
        // `at_m` in the marker frame, upright with the marker's +y (meshes
        // are +Y up).
        let (lo, hi) = model.mesh.bounds();
        let longest = (hi - lo).max_element().max(1e-12) as f64;
        let scale = live.object.size_m / longest;
        let mid = ((lo + hi) * 0.5).as_dvec3();
        let object_rotation = glam::DMat3::IDENTITY;
        let marker_from_object = Rigid {
            rotation: object_rotation * scale,
            translation: DVec3::from_array(live.object.at_m) - object_rotation * mid * scale,
        };
        let reference_points = model
            .mesh
            .corners()
            .iter()
            .map(|c| marker_from_object.apply(c.as_dvec3()))
            .collect();
        let lights: Vec<Light> = {
            let mut l = ill.lights.clone();
            l.truncate(live.max_shadow_lights);
            l
        };
        let video = [
            VideoPath::new(gpu, &measured.cameras[0], &measured.responses[0])?,
            VideoPath::new(gpu, &measured.cameras[1], &measured.responses[1])?,
        ];
        let tracker = inputs.tracker.take().map(TrackThread::spawn);
        if tracker.is_none() && inputs.fixed_pose.is_none() {
            return Err(Error::invalid(
                "the live loop",
                "no marker tracker (a build without opencv) and no fixed pose: give one of them",
            ));
        }
        Ok(LiveLoop {
            gpu,
            budget: Budget::new(live.target_hz, live.max_samples, lights.len()),
            filter: PoseFilter::new(Duration::from_secs_f64(live.hold_ms * 1e-3), live.predict),
            // The loop keeps the profile without the simulator's truth
            // (`[sim]`): it reads only what was measured.
            profile: HmdProfile {
                sim: None,
                ..profile.clone()
            },
            measured,
            stereo,
            video,
            model,
            marker_from_object,
            object_rotation,
            reference_points,
            lights,
            tracker,
            inputs,
            state: State::default(),
        })
    }

    /// Presents `frames` frames and reports on them.
    pub fn run(&mut self, frames: u64) -> Result<LiveReport, Error> {
        for _ in 0..frames {
            self.step()?;
        }
        Ok(self.report())
    }

    /// Presents the next frame: the new video (or the last, stale), the
    /// newest probe and pose, the render; `None` while a source that has
    /// sent frames sends none (the caller presents the last image again).
    pub fn step(&mut self) -> Result<Option<Step>, Error> {
        let clock = self.inputs.clock.clone();
        let live = self.profile.live.clone();
        let timeout = Duration::from_secs_f64(live.frame_timeout_ms * 1e-3);
        let mut st = std::mem::take(&mut self.state);
        st.started.get_or_insert_with(Instant::now);
        if st.records.is_empty() && st.last.is_none() {
            st.latency_estimate = Duration::from_secs_f64(live.virtual_latency_ms * 1e-3);
        }
        let k = st.frame;
        st.frame += 1;
        let out = self.frame(&mut st, k, &clock, &live, timeout);
        self.state = st;
        out
    }

    fn frame(
        &mut self,
        st: &mut State,
        k: u64,
        clock: &Clock,
        live: &super::options::LiveParams,
        timeout: Duration,
    ) -> Result<Option<Step>, Error> {
        // 1. Video: a new frame, or the last one again, marked stale.
        let fresh = match self.inputs.source.next_frame(timeout) {
            Ok(Some(f)) => {
                if let Some(l) = &st.last {
                    st.dropped += f.seq.saturating_sub(l.seq + 1);
                }
                if let Some(from) = st.missing_since.take() {
                    st.messages
                        .push(format!("frame {k}: video back (missing since frame {from})"));
                }
                st.last = Some(std::sync::Arc::new(f));
                true
            }
            Ok(None) => {
                if st.missing_since.is_none() {
                    st.missing_since = Some(k);
                    st.messages.push(format!(
                        "frame {k}: no video for {} ms from {}: showing the last frame, marked stale",
                        live.frame_timeout_ms,
                        self.inputs.source.describe()
                    ));
                }
                false
            }
            Err(e @ CameraError::Disconnected { .. }) => {
                if st.missing_since.is_none() {
                    st.missing_since = Some(k);
                    st.messages
                        .push(format!("frame {k}: {e}; showing the last frame, marked stale"));
                }
                if !clock.is_virtual() {
                    std::thread::sleep(timeout.min(Duration::from_millis(50)));
                    // A real device: open it again, at most twice a second.
                    if st
                        .last_reconnect
                        .is_none_or(|t| t.elapsed() >= Duration::from_millis(500))
                    {
                        st.last_reconnect = Some(Instant::now());
                        if self.inputs.source.reconnect()? {
                            st.messages
                                .push(format!("frame {k}: {} reopened", self.inputs.source.describe()));
                        }
                    }
                }
                false
            }
            Err(e) => return Err(e.into()),
        };
        let Some(frame) = st.last.clone() else {
            if k > 0 && !fresh {
                return Ok(None);
            }
            return Err(Error::invalid(
                "the video source",
                format!("{} sent no first frame", self.inputs.source.describe()),
            ));
        };
        // 2. A new probe, between frames.
        let mut swapped = false;
        let next = match self.inputs.feed.as_ref().map(newest) {
            Some(Ok(ill)) => ill,
            Some(Err(e)) => {
                // The feed closed: keep the probe we have.
                st.messages.push(format!("frame {k}: {e}; keeping the current probe"));
                self.inputs.feed = None;
                None
            }
            None => None,
        };
        if let Some(ill) = next {
            for eye in [Eye::Left, Eye::Right] {
                self.stereo.eye(eye).set_probe(0, &ill.diffuse, ill.glossy.as_ref())?;
            }
            self.lights = ill.lights.iter().take(live.max_shadow_lights).cloned().collect();
            self.budget = Budget::new(live.target_hz, live.max_samples, self.lights.len());
            self.inputs.illumination = ill;
            st.swaps.push(k);
            swapped = true;
        }
        // 3. Tracking (its own thread) and the video upload.
        let upload_start = Instant::now();
        if fresh {
            if let Some(t) = &self.tracker {
                t.submit(frame.seq, frame.captured, frame.eyes[0].clone());
            }
            self.upload(&frame)?;
        }
        let upload_wall = upload_start.elapsed();
        let mut tracking_ms = 0.0;
        let mut pose_seq = None;
        if let Some(t) = &self.tracker {
            let r = if clock.is_virtual() {
                // Deterministic: this frame's result is waited for,
                // and the one `lag` frames back is used.
                if fresh {
                    t.wait_for(frame.seq, Duration::from_secs(30));
                }
                t.result_of(frame.seq.saturating_sub(live.tracking_lag_frames))
            } else {
                t.newest()
            };
            if let Some(r) = r {
                self.filter.update(r.tracked);
                tracking_ms = r.took.as_secs_f64() * 1e3;
                pose_seq = Some(r.tracked.seq);
            }
            if let Some(e) = t.take_error() {
                st.messages.push(format!("frame {k}: tracking failed: {e}"));
            }
        }
        let present_target = frame.captured + st.latency_estimate;
        let (state, pose) = match (&self.tracker, self.inputs.fixed_pose) {
            (None, Some(p)) => (PoseState::Tracked, Some(p)),
            _ => self.filter.pose(frame.captured, present_target),
        };
        // 4. Render, budgeted.
        let (samples, nl) = self.budget.next();
        let objects: Vec<Object> = pose
            .iter()
            .map(|p| Object {
                mesh: &self.model.mesh,
                cam_from_object: p.compose(&self.marker_from_object),
                world_from_object: self.object_rotation,
                albedo: [live.object.albedo; 3],
                specular: live.object.specular,
                texture: self.model.texture.as_ref(),
                probe: 0,
            })
            .collect();
        match pose {
            Some(p) if nl > 0 => {
                // The marker's plane catches the shadows; the probe's
                // frame is the marker's.
                let catcher = Catcher::plane(p.translation, p.rotate(DVec3::Z));
                self.stereo
                    .set_shadows(&self.lights[..nl], p.rotation.transpose(), Some(catcher))?;
            }
            _ => self.stereo.set_shadows(&[], glam::DMat3::IDENTITY, None)?,
        }
        let render_start = Instant::now();
        let image = self.stereo.render(&objects, samples)?;
        let render_ms = render_start.elapsed().as_secs_f64() * 1e3 + self.inputs.slow_sample_ms * samples as f64;
        self.budget.record(samples, nl, render_ms);
        // 5. Present: the read-back is done; write the frame.
        let present_start = Instant::now();
        if let Some(dir) = &self.inputs.out_dir {
            self.write(dir, k, &image, &frame)?;
        }
        let present_ms = present_start.elapsed().as_secs_f64() * 1e3;
        let presented = match &clock {
            Clock::Virtual(v) => {
                let t = frame.captured + Duration::from_secs_f64(live.virtual_latency_ms * 1e-3);
                v.set(t);
                t
            }
            Clock::Monotonic => clock.now(),
        };
        let latency = presented.saturating_sub(frame.captured);
        if !clock.is_virtual() && fresh {
            // The prediction's target: the latency so far, smoothed.
            st.latency_estimate = st.latency_estimate.mul_f64(0.8) + latency.mul_f64(0.2);
        }
        let wall_ms = upload_wall.as_secs_f64() * 1e3 + render_ms + present_ms;
        let (registration_px, world_px, head_deg_per_s) = self.score(pose, &frame, presented);
        let record = FrameRecord {
            frame: k,
            seq: frame.seq,
            stale: !fresh,
            captured_ms: frame.captured.as_secs_f64() * 1e3,
            upload_ms: if clock.is_virtual() {
                upload_wall.as_secs_f64() * 1e3
            } else {
                (frame.captured + upload_wall).as_secs_f64() * 1e3 - frame.captured.as_secs_f64() * 1e3
            },
            tracking_ms,
            pose_seq,
            render_ms,
            present_ms,
            latency_ms: latency.as_secs_f64() * 1e3,
            late: self.budget.is_late(wall_ms),
            pose: state,
            samples,
            lights: nl,
            registration_px,
            world_px,
            head_deg_per_s,
            swapped,
        };
        st.stale += record.stale as u64;
        st.late += record.late as u64;
        st.records.push_back(record.clone());
        if st.records.len() > KEEP_RECORDS {
            st.records.pop_front();
        }
        Ok(Some(Step {
            image,
            record,
            exposure_s: frame.exposure.as_secs_f64() * frame.gain,
        }))
    }

    /// The messages for the operator so far (the report's `messages`),
    /// oldest first.
    pub fn messages(&self) -> &[String] {
        &self.state.messages
    }

    /// The measured cameras the loop reads (`[cameras]` of its profile).
    pub fn measured(&self) -> &Measured {
        &self.measured
    }

    /// The report on the frames so far.
    pub fn report(&self) -> LiveReport {
        let st = &self.state;
        let clock = &self.inputs.clock;
        let wall = st.started.map_or(0.0, |s| s.elapsed().as_secs_f64());
        let spread = |f: &dyn Fn(&FrameRecord) -> f64| Spread::of(st.records.iter().map(f));
        let per_eye = |f: &dyn Fn(&FrameRecord) -> Option<[f64; 2]>| {
            [0, 1].map(|e| Spread::of(st.records.iter().filter_map(|r| f(r).map(|v| v[e]))))
        };
        let count = |s: PoseState| st.records.iter().filter(|r| r.pose == s).count() as u64;
        LiveReport {
            source: self.inputs.source.describe(),
            adapter: self.gpu.name.clone(),
            virtual_clock: clock.is_virtual(),
            frames: st.frame,
            fps: st.frame as f64 / wall.max(1e-9),
            dropped: st.dropped,
            stale: st.stale,
            late: st.late,
            latency_ms: spread(&|r| r.latency_ms),
            upload_ms: spread(&|r| r.upload_ms),
            tracking_ms: spread(&|r| r.tracking_ms),
            render_ms: spread(&|r| r.render_ms),
            present_ms: spread(&|r| r.present_ms),
            registration_px: per_eye(&|r| r.registration_px),
            world_px: per_eye(&|r| r.world_px),
            choice: self.budget.choice(),
            budget_ms: self.budget.budget_ms(),
            tracked: count(PoseState::Tracked),
            held: count(PoseState::Held),
            hidden: count(PoseState::Hidden),
            swaps: st.swaps.clone(),
            messages: st.messages.clone(),
            per_frame: st.records.iter().cloned().collect(),
        }
    }

    /// Each eye's video into its renderer on the GPU ([`VideoPath`]):
    /// linearised with its measured response at the frame's effective
    /// exposure, undistorted with its measured lens.
    fn upload(&mut self, frame: &VideoFrame) -> Result<(), Error> {
        let exposure = frame.exposure.mul_f64(frame.gain);
        for (e, eye) in [Eye::Left, Eye::Right].into_iter().enumerate() {
            let img: &EyeImage = &frame.eyes[e];
            self.stereo
                .eye(eye)
                .set_background_video(&self.video[e], img, exposure)?;
        }
        Ok(())
    }
}

mod measure;
