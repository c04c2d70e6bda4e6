//! The live preview for aiming: a mode of the capture thread, which owns
//! the camera. While someone looks (an `aim` request, or the page's JPEG,
//! in the last [`KEEP_ALIVE`]) and no job has the camera, the thread keeps
//! the camera open and:
//!
//! - shows a frame every [`FRAME_GAP`] at the *view* exposure (between the
//!   plan's shortest and longest, [`crate::capture::aim::view_exposure`]),
//!   with the ball's circle and the focus measured on it;
//! - every [`ENDS_EVERY`] frames, shoots one settled frame at the plan's
//!   shortest and one at its longest stop and measures the ball's clip on
//!   each (the sun clipped at the shortest: the aim warns to fit an ND).
//!
//! A queued job takes the camera between frames (at most one settled
//! frame later: about 1.5 s at a 0.2 s exposure); the aim is then
//! `paused`, and the preview resumes when the job lets go. A DSLR fires
//! its shutter for every frame, so it is not streamed: its aim is the
//! newest capture's, measured on that capture's own frames (`last shot`).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};

use super::jobs::Job;
use super::notify;
use super::server::{lock, Service};
use crate::api::{Aim, AimSource};
use crate::camera::{Camera, CameraInfo};
use crate::capture::aim::{self, clip_at, find_ball, focus, plan_ends, view_exposure};
use crate::capture::rig::Rig;
use crate::error::{CameraError, Error};
use crate::image::Frame;

/// How long a look keeps the preview running.
pub const KEEP_ALIVE: Duration = Duration::from_secs(5);
/// Between preview frames (a few frames a second).
pub const FRAME_GAP: Duration = Duration::from_millis(250);
/// View frames between two measurements of the plan's ends.
pub const ENDS_EVERY: u64 = 8;
/// Width of the preview's JPEG (px, at most).
const JPEG_WIDTH: u32 = 640;
/// Width of a stop's thumbnail (px, at most).
const THUMB_WIDTH: u32 = 160;
/// The ND to suggest when the sun clips: OD 3.0 is what the sun needs at
/// the paper's shortest stop (DESIGN.md's camera facts).
const SUN_ND: f64 = 3.0;

/// A JPEG, shared with the clients it is sent to.
type Jpeg = Arc<Vec<u8>>;

#[derive(Default)]
struct Inner {
    wanted_until: Option<Instant>,
    aim: Option<(Aim, Instant)>,
    jpeg: Option<Jpeg>,
    seq: u64,
    controls: Option<serde_json::Value>,
    /// The latest capture job's stop thumbnails.
    thumbs: Option<(String, Vec<Option<Jpeg>>)>,
    /// The capture a DSLR's aim was measured on.
    last_shot: Option<String>,
}

/// What the preview shows, shared between the capture thread and the
/// clients that ask.
#[derive(Default)]
pub struct Preview(Mutex<Inner>);

impl Preview {
    /// Someone looks: keep the preview running for [`KEEP_ALIVE`].
    pub fn want(&self) {
        lock(&self.0).wanted_until = Some(Instant::now() + KEEP_ALIVE);
    }

    fn wanted(&self) -> bool {
        lock(&self.0).wanted_until.is_some_and(|t| Instant::now() < t)
    }

    /// The latest aim, its age filled in.
    pub fn aim(&self) -> Aim {
        match &lock(&self.0).aim {
            Some((a, at)) => Aim {
                age_s: at.elapsed().as_secs_f64(),
                ..a.clone()
            },
            None => Aim::starting(),
        }
    }

    /// The latest preview picture.
    pub fn jpeg(&self) -> Option<Arc<Vec<u8>>> {
        lock(&self.0).jpeg.clone()
    }

    /// A job has the camera: the aim shown is the last before it.
    fn pause(&self) {
        if let Some((a, _)) = &mut lock(&self.0).aim {
            a.source = AimSource::Paused;
        }
    }

    /// Shows `aim`; with a picture, as the next `seq` (`seq` counts
    /// pictures: from 1 on, `aim.jpg` has one).
    fn show(&self, mut aim: Aim, jpeg: Option<Vec<u8>>) {
        let mut p = lock(&self.0);
        if let Some(j) = jpeg {
            p.seq += 1;
            p.jpeg = Some(Arc::new(j));
        }
        aim.seq = p.seq;
        p.aim = Some((aim, Instant::now()));
    }

    /// The camera as last opened, for `status`.
    pub fn set_controls(&self, info: &CameraInfo) {
        lock(&self.0).controls = serde_json::to_value(info).ok();
    }

    /// The camera as last opened.
    pub fn controls(&self) -> Option<serde_json::Value> {
        lock(&self.0).controls.clone()
    }

    /// Keeps stop `stop` of `stops`'s thumbnail for `job` (the previous
    /// job's are dropped).
    pub fn set_thumb(&self, job: &str, stop: usize, stops: usize, frame: &Frame) {
        let Ok(bytes) = aim::jpeg(frame, THUMB_WIDTH, 75) else {
            return;
        };
        let mut p = lock(&self.0);
        if p.thumbs.as_ref().is_none_or(|(j, _)| j != job) {
            p.thumbs = Some((job.to_string(), vec![None; stops]));
        }
        if let Some(slot) = p.thumbs.as_mut().and_then(|(_, t)| t.get_mut(stop)) {
            *slot = Some(Arc::new(bytes));
        }
    }

    /// Stop `stop`'s thumbnail of `job`, once it has landed.
    pub fn thumb(&self, job: &str, stop: usize) -> Option<Arc<Vec<u8>>> {
        let p = lock(&self.0);
        let (j, t) = p.thumbs.as_ref()?;
        (j == job).then(|| t.get(stop).cloned().flatten()).flatten()
    }
}

/// A camera frame shot at `exposure`, after the profile's settle frames.
fn settled(cam: &mut dyn Camera, exposure: Duration, settle: u32) -> Result<Frame, CameraError> {
    cam.set_exposure(exposure)?;
    cam.drain()?;
    cam.skip_frames(settle as usize)?;
    cam.next_frame()
}

impl Service {
    /// `aim`: the preview's latest, and someone looks.
    pub(super) fn aim(&self) -> Aim {
        self.preview.want();
        self.preview.aim()
    }

    /// The capture thread's wait for its next job: the preview runs while
    /// someone looks. None when the job channel has closed.
    pub(super) fn next_job(&self, rig: &mut Rig, rx: &Receiver<Job>) -> Option<Job> {
        // A DSLR (real or simulated) fires its shutter for every frame.
        let dslr = crate::capture::rig::has_shutter(&self.cfg);
        loop {
            if self.preview.wanted() {
                if dslr {
                    self.last_shot();
                } else {
                    match self.live(rig, rx) {
                        Ok(Some(job)) => return self.took(job),
                        Ok(None) => {}
                        Err(e) => {
                            tracing::warn!("the preview stopped: {e}");
                            let aim = Aim {
                                circle_error: Some(format!("the camera: {e}")),
                                warnings: vec![format!("no preview: {e}")],
                                ..self.preview.aim()
                            };
                            self.preview.show(aim, None);
                        }
                    }
                }
            }
            match notify::idle_while(|| rx.recv_timeout(FRAME_GAP * 2)) {
                Ok(job) => return self.took(job),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return None,
            }
        }
    }

    fn took(&self, job: Job) -> Option<Job> {
        self.preview.pause();
        Some(job)
    }

    /// Streams the preview until a job comes (returned) or nobody looks.
    fn live(&self, rig: &mut Rig, rx: &Receiver<Job>) -> Result<Option<Job>, Error> {
        let no_operator: crate::capture::rig::Operator = Box::new(|od| {
            Err(CameraError::Unsupported {
                camera: "preview".into(),
                what: format!("fit filters (it was asked for ND {od})"),
            })
        });
        // The simulator's truth, if any, is dropped unread.
        let mut cam = rig.open_camera(&self.cfg, no_operator)?.camera;
        let info = cam.info().clone();
        self.preview.set_controls(&info);
        let (short, long) = plan_ends(&self.cfg, &info)
            .ok_or_else(|| Error::invalid("bracket.stops", "no stop of the plan can be shot on this camera"))?;
        let view = view_exposure(&short, &long);
        let settle = self.cfg.camera_profile()?.settle_frames;
        let clip = self.cfg.bracket.auto_limits.clip_level;
        cam.set_gain(self.cfg.bracket.gain)?;
        let mut circle = self.cfg.probe.ball_circle;
        let (mut shortest, mut longest) = (None, None);
        let mut view_applied = cam.set_exposure(view)?;
        cam.drain()?;
        cam.skip_frames(settle as usize)?;
        let mut n = 0u64;
        loop {
            match rx.recv_timeout(FRAME_GAP) {
                Ok(job) => return Ok(Some(job)),
                Err(RecvTimeoutError::Disconnected) => return Ok(None),
                Err(RecvTimeoutError::Timeout) if !self.preview.wanted() => return Ok(None),
                Err(RecvTimeoutError::Timeout) => {}
            }
            notify::beat();
            cam.drain()?;
            let frame = cam.next_frame()?;
            let found = find_ball(&frame, circle);
            circle = found.as_ref().ok().copied().or(circle);
            let mut aim = Aim {
                source: AimSource::Live,
                width: frame.width,
                height: frame.height,
                exposure_s: view_applied.as_secs_f64(),
                circle: found.as_ref().ok().copied(),
                circle_error: found.err(),
                focus: focus(&frame, circle),
                shortest: shortest.clone(),
                longest: longest.clone(),
                ..Aim::starting()
            };
            aim.warnings = aim::warnings(&aim, SUN_ND);
            self.preview.show(aim.clone(), aim::jpeg(&frame, JPEG_WIDTH, 80).ok());
            // The plan's ends, over the circle just found; then back to
            // the view exposure.
            if n.is_multiple_of(ENDS_EVERY) {
                let f = settled(cam.as_mut(), short.exposure, settle)?;
                shortest = Some(clip_at(&short, &f, circle, clip));
                if let Ok(job) = rx.try_recv() {
                    return Ok(Some(job));
                }
                let f = settled(cam.as_mut(), long.exposure, settle)?;
                longest = Some(clip_at(&long, &f, circle, clip));
                view_applied = cam.set_exposure(view)?;
                cam.skip_frames(settle as usize)?;
                aim.shortest = shortest.clone();
                aim.longest = longest.clone();
                aim.warnings = aim::warnings(&aim, SUN_ND);
                self.preview.show(aim, None);
            }
            n += 1;
        }
    }

    /// A DSLR's aim: the newest complete capture's, measured on its own
    /// frames (the best exposed for the picture and the focus; its
    /// shortest and longest stops' first frames for the clip), with the
    /// circle the capture found (else one found on the picture).
    fn last_shot(&self) {
        let newest = super::captures::list(&self.out).ok().and_then(|l| {
            l.iter()
                .rev()
                .find(|c| c["status"] == "complete")
                .and_then(|c| c["id"].as_str().map(String::from))
        });
        let Some(id) = newest else {
            let aim = Aim {
                warnings: vec!["a DSLR's preview is its last shot: take a capture".into()],
                ..Aim::starting()
            };
            lock(&self.preview.0).aim = Some((aim, Instant::now()));
            return;
        };
        if lock(&self.preview.0).last_shot.as_deref() == Some(id.as_str()) {
            return;
        }
        match self.measure_shot(&id) {
            Ok((aim, jpeg)) => {
                self.preview.show(aim, Some(jpeg));
                lock(&self.preview.0).last_shot = Some(id);
            }
            Err(e) => tracing::warn!("cannot preview {id}: {e}"),
        }
    }

    fn measure_shot(&self, id: &str) -> Result<(Aim, Vec<u8>), Error> {
        let dir = self.out.join(id);
        let m = crate::manifest::Manifest::read(&dir.join("manifest.json"))?;
        let read = |file: &str| -> Result<Frame, Error> {
            let img = crate::io::png::read_png(&dir.join(file))?;
            Ok(Frame {
                seq: 0,
                timestamp: Duration::ZERO,
                width: img.width,
                height: img.height,
                bit_depth: img.bit_depth,
                pixels: img.pixels,
                reported: None,
            })
        };
        let best = m
            .best_exposed_frame()
            .ok_or_else(|| Error::bad_input(&dir, "a capture without frames"))?;
        let frame = read(&best.file)?;
        // The circle the capture found on its merged radiance, which no
        // single clipped or dark frame of it can better.
        let found = m.probe.ball_circle.ok_or(()).or_else(|()| find_ball(&frame, None));
        let circle = found.as_ref().ok().copied();
        let clip = self.cfg.bracket.auto_limits.clip_level;
        let at = |first: Option<&crate::manifest::FrameRecord>| -> Option<crate::api::ClipAt> {
            let r = first?;
            let f = read(&r.file).ok()?;
            Some(crate::api::ClipAt {
                label: r.stop_label.clone(),
                exposure_s: r.exposure_s,
                clipped: aim::clipped(&f, circle, clip),
            })
        };
        let by = |r: &&crate::manifest::FrameRecord| r.exposure_s * r.nd_transmission;
        let mut aim = Aim {
            source: AimSource::LastShot,
            width: frame.width,
            height: frame.height,
            exposure_s: best.exposure_s,
            circle,
            circle_error: found.err(),
            focus: focus(&frame, circle),
            shortest: at(m.frames.iter().min_by(|a, b| by(a).total_cmp(&by(b)))),
            longest: at(m.frames.iter().max_by(|a, b| by(a).total_cmp(&by(b)))),
            ..Aim::starting()
        };
        aim.warnings = aim::warnings(&aim, SUN_ND);
        Ok((aim, aim::jpeg(&frame, JPEG_WIDTH, 80)?))
    }
}
