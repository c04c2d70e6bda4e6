//! The answer to each request ([`Service::handle`]): `status` from the
//! shared state, `capture` and `calibrate` queued for the job runner,
//! `cancel`, `confirm` (the operator's answer to a waiting job, in
//! `confirm`), and `list`, `get` and `delete` on the captures folder.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use super::jobs::{Job, Kind};
use super::server::{lock, Service};
use crate::api::{Answer, CameraStatus, DaemonState, DaemonStatus, Event, JobEvent, JobStatus, Request, Running};

impl Service {
    /// The answer to one request; for `subscribe` only the acknowledgement
    /// (the connection streams the events).
    pub fn handle(&self, request: &Request) -> Answer {
        match request {
            Request::Status => Answer::Status(Box::new(self.status())),
            Request::Capture {
                auto,
                stops,
                label,
                position_m,
            } => self.queue(Kind::Capture {
                auto: *auto,
                stops: stops.clone(),
                label: label.clone(),
                position_m: *position_m,
            }),
            Request::Aim => Answer::Aim {
                aim: Box::new(self.aim()),
            },
            Request::Calibrate { board, views } => self.queue(Kind::Calibrate {
                board: board.clone(),
                views: views.unwrap_or(20),
            }),
            Request::Cancel { id } => self.cancel(id.as_deref()),
            Request::List => match super::captures::list(&self.out) {
                Ok(list) => match list.into_iter().map(serde_json::from_value).collect() {
                    Ok(captures) => Answer::List { captures },
                    Err(e) => Answer::error(format!("a capture's entry is not in the protocol: {e}")),
                },
                Err(e) => Answer::error(e.to_string()),
            },
            Request::Get { id } => match super::captures::get(&self.out, id) {
                Ok((manifest, files)) => Answer::Get {
                    capture: id.clone(),
                    manifest,
                    files,
                },
                Err(e) => Answer::error(e.to_string()),
            },
            Request::Subscribe => Answer::Subscribed { subscribed: true },
            Request::Confirm { id } => self.confirm(id),
            Request::Delete { id } => match super::captures::delete(&self.out, id) {
                Ok(()) => {
                    tracing::info!(capture = %id, "deleted");
                    Answer::Deleted { deleted: id.clone() }
                }
                Err(e) => Answer::error(e.to_string()),
            },
        }
    }

    fn status(&self) -> DaemonStatus {
        // The watch's status is read before the state is locked: the two
        // locks are never held together.
        let camera = self.watch.as_ref().and_then(|w| {
            serde_json::from_value::<CameraStatus>(w.status())
                .inspect_err(|e| tracing::error!("the USB watch's status is not in the protocol: {e}"))
                .ok()
        });
        let shutter = crate::capture::rig::has_shutter(&self.cfg).then(|| self.shutter.report());
        // The folder is read before the state is locked: no I/O under it.
        let disk = super::captures::disk(&self.out);
        let st = lock(&self.state);
        let waiting = st.waiting.as_ref();
        DaemonStatus {
            state: match (&st.running, st.processing.is_empty()) {
                (Some(_), _) => DaemonState::Capturing,
                (None, false) => DaemonState::Processing,
                (None, true) => DaemonState::Idle,
            },
            running: st.running.as_ref().map(|r| {
                let w = waiting.filter(|w| w.job == r.0);
                Running {
                    id: r.0.clone(),
                    progress: r.2.clone(),
                    nd_od: w.map(|w| w.nd_od),
                    waiting: w.map(|w| w.prompt.clone()),
                }
            }),
            processing: st.processing.iter().map(|p| p.0.clone()).collect(),
            queued: st.queued.iter().map(|q| q.0.clone()).collect(),
            done: st.done,
            failed: st.failed,
            camera,
            shutter,
            disk,
            controls: self.preview.controls(),
            subscribers: lock(&self.subscribers).len(),
            uptime_s: self.started.elapsed().as_secs_f64(),
            version: env!("CARGO_PKG_VERSION").to_string(),
        }
    }

    /// Queues a job for the capture thread; a full queue is an error.
    fn queue(&self, kind: Kind) -> Answer {
        let mut st = lock(&self.state);
        st.next_id += 1;
        let id = format!("job-{}", st.next_id);
        let cancel = Arc::new(AtomicBool::new(false));
        let job = Job {
            id: id.clone(),
            kind,
            cancel: cancel.clone(),
        };
        st.queued.push((id.clone(), cancel));
        // Still holding the state: the worker cannot announce the job
        // started before it is announced queued.
        match self.jobs.try_send(job) {
            Ok(()) => {
                let ahead = st.queued.len() - 1 + st.running.is_some() as usize + st.processing.len();
                self.publish(Event::Job(JobEvent::new(&id, JobStatus::Queued)));
                Answer::Queued { job: id, ahead }
            }
            Err(_) => {
                st.queued.retain(|q| q.0 != id);
                Answer::error(format!(
                    "the queue is full ({} jobs wait): try again when one finishes (service.queue)",
                    self.cfg.service.queue
                ))
            }
        }
    }

    /// Sets a job's cancel flag: the running one, or one by id (running,
    /// queued or being processed).
    fn cancel(&self, id: Option<&str>) -> Answer {
        let st = lock(&self.state);
        let running = st.running.as_ref().map(|r| (r.0.clone(), r.1.clone()));
        let hit = match id {
            None => running,
            Some(id) => running
                .filter(|r| r.0 == id)
                .or_else(|| st.queued.iter().find(|q| q.0 == id).cloned())
                .or_else(|| st.processing.iter().find(|q| q.0 == id).cloned()),
        };
        match hit {
            Some((id, flag)) => {
                flag.store(true, Ordering::SeqCst);
                Answer::Cancelled { cancelled: id }
            }
            None => Answer::error("no such job running or queued (status lists them)"),
        }
    }
}
