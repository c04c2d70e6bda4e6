//! The job runner: the capture thread, which owns the camera while a job
//! runs (a capture's bracket, or a live calibration), and the processing
//! thread, which turns each shot bracket into a capture (HDR →
//! illumination → preview). Each job's [`Event`]s are published from here.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crossbeam_channel::{bounded, Receiver};

use super::devices::{run_recovering, Recovery};
use super::notify::{self, capture_window, idle_while, PROCESSING_WINDOW};
use super::server::{lock, Service};
use crate::api::{CalibrationResult, Event, JobEvent, JobStatus, Landed, Progress};
use crate::capture::rig::Rig;
use crate::capture::{process_shot, shoot_bracket, CaptureOptions, Shot};
use crate::config::Backend;
use crate::error::Error;

/// A queued job.
pub(super) struct Job {
    pub(super) id: String,
    pub(super) kind: Kind,
    pub(super) cancel: Arc<AtomicBool>,
}

/// What a job does.
pub(super) enum Kind {
    Capture {
        auto: Option<bool>,
        stops: Option<Vec<String>>,
        label: Option<String>,
        position_m: Option<[f64; 3]>,
    },
    Calibrate {
        board: String,
        views: usize,
    },
}

impl Service {
    /// Runs a job's attempt with the USB recovery ([`run_recovering`]).
    fn recovering<T>(&self, job: &Job, attempt: impl FnMut() -> Result<T, Error>) -> Result<T, Error> {
        let node = (self.cfg.camera.backend == Backend::V4l2).then(|| self.cfg.v4l2_device());
        let publish = |v| self.publish_json(v);
        let r = Recovery {
            watch: self.watch.as_deref(),
            wait: self.cfg.service.reconnect_wait(),
            node: node.as_deref(),
            cancel: &job.cancel,
            job: &job.id,
            publish: &publish,
        };
        run_recovering(&r, attempt)
    }

    /// The capture thread: owns the camera while a job runs, and the rig
    /// (a DSLR's shutter port, opened here once, at start-up, and kept: see
    /// [`crate::capture::rig`]). A capture's bracket is then handed to the
    /// processing thread through a rendezvous channel: the next job's
    /// bracket is shot while the last is processed, and a processing stage
    /// that falls behind holds the camera back.
    pub(super) fn work(&self, rx: Receiver<Job>) {
        self.notify.liveness.register("capture", capture_window(&self.cfg));
        let mut rig = Rig::new(self.shutter.clone());
        if let Err(e) = rig.open_shutter(&self.cfg) {
            tracing::warn!("cannot open the shutter port at start-up ({e}); each job tries again");
        }
        let (to_process, shots) = bounded::<(Job, Shot)>(0);
        let me = self.clone();
        let processing = std::thread::Builder::new()
            .name("process".into())
            .spawn(move || me.process(shots));
        if let Err(e) = processing {
            tracing::error!("cannot start the processing thread: {e}");
            return;
        }
        while let Some(job) = self.next_job(&mut rig, &rx) {
            lock(&self.state).queued.retain(|(id, _)| *id != job.id);
            if job.cancel.load(Ordering::SeqCst) {
                self.publish(Event::Job(JobEvent::new(&job.id, JobStatus::Cancelled)));
                continue;
            }
            lock(&self.state).running = Some((job.id.clone(), job.cancel.clone(), None));
            self.publish(Event::Job(JobEvent::new(&job.id, JobStatus::Started)));
            match &job.kind {
                Kind::Capture { .. } => match self.recovering(&job, || self.shoot(&job, &mut rig)) {
                    Ok(shot) => {
                        let mut st = lock(&self.state);
                        st.running = None;
                        st.processing.push((job.id.clone(), job.cancel.clone()));
                        drop(st);
                        // Blocked on the processing thread, whose own
                        // heartbeat covers the wait.
                        notify::idle();
                        let sent = to_process.send((job, shot));
                        notify::beat();
                        if let Err(e) = sent {
                            let (job, shot) = e.into_inner();
                            let gone = Error::bad_input(self.captures(), "the processing thread is gone");
                            self.finish(&job, Err(shot.fail(gone)));
                        }
                    }
                    Err(e) => self.finish(&job, Err(e)),
                },
                Kind::Calibrate { board, views } => {
                    let r = self
                        .recovering(&job, || self.calibrate(&job, board, *views, &mut rig))
                        .map(|result| {
                            self.publish(Event::Calibration {
                                id: job.id.clone(),
                                result,
                            });
                            None
                        });
                    self.finish(&job, r);
                }
            }
        }
    }

    /// The processing thread: HDR → illumination → preview for each shot
    /// bracket, then the capture's final events.
    fn process(&self, shots: Receiver<(Job, Shot)>) {
        self.notify.liveness.register("process", PROCESSING_WINDOW);
        while let Some((job, shot)) = idle_while(|| shots.recv().ok()) {
            self.publish(Event::Job(JobEvent {
                capture: Some(shot.name().to_string()),
                ..JobEvent::new(&job.id, JobStatus::Processing)
            }));
            let r = if job.cancel.load(Ordering::SeqCst) {
                Err(shot.fail(Error::Cancelled))
            } else {
                process_shot(&self.cfg, shot).map(|s| Some((s.dir, s.manifest.probe.position_m)))
            };
            self.finish(&job, r);
        }
    }

    /// Counts a finished job and publishes its final events.
    fn finish(&self, job: &Job, result: Result<Option<(PathBuf, [f64; 3])>, Error>) {
        let mut st = lock(&self.state);
        if st.running.as_ref().is_some_and(|r| r.0 == job.id) {
            st.running = None;
        }
        st.processing.retain(|p| p.0 != job.id);
        match result {
            Ok(None) => {
                st.done += 1;
                drop(st);
                self.publish(Event::Job(JobEvent::new(&job.id, JobStatus::Done)));
            }
            Ok(Some((dir, position))) => {
                st.done += 1;
                drop(st);
                let name = dir
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                self.publish(Event::Illumination {
                    capture: name.clone(),
                    diffuse: dir.join("diffuse.exr"),
                    dir,
                    position_m: position,
                });
                self.publish(Event::Job(JobEvent {
                    capture: Some(name),
                    ..JobEvent::new(&job.id, JobStatus::Done)
                }));
            }
            Err(e) => {
                st.failed += 1;
                drop(st);
                let cancelled = job.cancel.load(Ordering::SeqCst);
                let status = if cancelled {
                    JobStatus::Cancelled
                } else {
                    JobStatus::Failed
                };
                self.publish(Event::Job(JobEvent {
                    error: Some(e.to_string()),
                    ..JobEvent::new(&job.id, status)
                }));
            }
        }
    }

    /// A live calibration on the capture thread: camera.yml and the
    /// intrinsics, in `calibration-<job>/`.
    #[cfg(feature = "opencv")]
    fn calibrate(&self, job: &Job, board: &str, views: usize, rig: &mut Rig) -> Result<CalibrationResult, Error> {
        use crate::calib::job::{collect_live, run};
        use crate::capture::calibrate::live_board_source as live_source;
        let board = crate::calib::Board::parse(board)?;
        let mut next = if self.cfg.camera.backend == Backend::Dslr {
            // On the held shutter port: a port opened per job fires a
            // directly wired shutter ([`crate::capture::rig`]).
            let mut opened = rig.open_camera(&self.cfg, self.operator(job))?;
            Box::new(move || {
                let f = opened.camera.next_frame()?;
                Ok(crate::image::grey_of(f.width, f.height, f.bit_depth, &f.pixels))
            })
        } else {
            live_source(&self.cfg, &board)?
        };
        let cancel = job.cancel.clone();
        let mut frames = move || {
            if cancel.load(Ordering::SeqCst) {
                return Err(Error::Cancelled);
            }
            next()
        };
        let id = job.id.clone();
        let (inputs, size) = collect_live(
            &mut frames,
            &board,
            crate::calib::detect::Detector::parse("auto")?,
            views,
            views * 30,
            &mut |n, _, coverage| {
                self.publish(Event::Progress {
                    id: id.clone(),
                    progress: Progress::Views {
                        views: n,
                        of: views,
                        coverage: Some(coverage.clone()),
                    },
                })
            },
        )?;
        let dir = self.out.join(format!("calibration-{}", job.id));
        std::fs::create_dir_all(&dir).map_err(|e| Error::io("cannot create", &dir, e))?;
        let r = run(
            &inputs,
            size,
            &board,
            &Default::default(),
            &dir.join("camera.yml"),
            "live",
        )?;
        let c = &r.calibration;
        Ok(CalibrationResult {
            dir,
            fx: c.model.fx,
            fy: c.model.fy,
            cx: c.model.cx,
            cy: c.model.cy,
            rms_px: c.rms,
            views: r.images.1,
        })
    }

    #[cfg(not(feature = "opencv"))]
    fn calibrate(&self, _: &Job, _: &str, _: usize, _: &mut Rig) -> Result<CalibrationResult, Error> {
        Err(Error::NotSupported {
            what: "live calibration".into(),
            fix: "build lightprobe with OpenCV (feature `opencv`, the default)".into(),
        })
    }

    /// The camera stage of a capture job, on the rig's held shutter; an ND
    /// filter fitted by hand waits for a `confirm` ([`Service::operator`]).
    fn shoot(&self, job: &Job, rig: &mut Rig) -> Result<Shot, Error> {
        let mut cfg = (*self.cfg).clone();
        let Kind::Capture {
            auto,
            stops,
            label,
            position_m,
        } = &job.kind
        else {
            return Err(Error::invalid(
                "the job",
                "not a capture job (internal: please report this)",
            ));
        };
        if let Some(stops) = stops {
            cfg.bracket.stops = stops.clone();
            cfg.bracket.nd_stops.clear();
        }
        let auto = auto.unwrap_or(cfg.bracket.auto);
        let opened = rig.open_camera(&cfg, self.operator(job))?;
        self.preview.set_controls(opened.camera.info());
        let id = job.id.clone();
        // The stop under way: its label, the count, its warnings.
        let mut current = (String::new(), 0usize, Vec::new());
        let mut on_progress = |p: crate::bracket::execute::Progress| {
            use crate::bracket::execute::Progress as P;
            notify::beat();
            let progress = match p {
                P::Stop {
                    index,
                    total,
                    label,
                    warnings,
                } => {
                    current = (label.clone(), total, warnings);
                    Progress::Stop {
                        stop: index,
                        stops: total,
                        label,
                    }
                }
                // Each stop's first frame: its thumbnail and histogram.
                P::Kept(k) if k.stack_index == 0 => {
                    self.preview.set_thumb(&id, k.stop, current.1, &k.frame);
                    Progress::Landed(Box::new(Landed {
                        stop: k.stop,
                        stops: current.1,
                        label: current.0.clone(),
                        landed: true,
                        exposure_s: k.exposure.as_secs_f64(),
                        histogram: crate::capture::aim::histogram(&k.frame, 64),
                        clipped: k.stats.clipped,
                        dark: k.stats.dark,
                        attempts: k.attempts,
                        warnings: current.2.clone(),
                    }))
                }
                P::Kept(_) => return,
            };
            let event = Event::Progress {
                id: id.clone(),
                progress,
            };
            if let Some(r) = lock(&self.state).running.as_mut() {
                r.2 = Some(event.clone());
            }
            self.publish(event);
        };
        shoot_bracket(
            &cfg,
            opened,
            &self.out,
            CaptureOptions {
                auto,
                cancel: Some(&job.cancel),
                progress: &mut on_progress,
                label: label.clone(),
                position_m: *position_m,
            },
        )
    }
}
