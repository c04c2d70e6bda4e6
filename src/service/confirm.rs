//! The operator's part of a job: an ND filter fitted by hand (`[filter]
//! kind = "prompt"`), which a daemon cannot ask for on a terminal.
//!
//! A job's [`Operator`] ([`Service::operator`], called on the capture
//! thread when the bracket needs another filter) records the wait in the
//! state, publishes the job `waiting` with `nd_od` and what to do (`fit ND
//! 3.0 (transmission 1e-3)`), and blocks until a `confirm` request for the
//! job ([`Service::confirm`]) or the job's cancel. A confirmed job is
//! `started` again and its bracket goes on; a cancelled one fails its
//! capture cleanly (`.failed`) and ends `cancelled`.

use std::sync::atomic::Ordering;
use std::time::Duration;

use crossbeam_channel::{bounded, RecvTimeoutError, Sender};

use super::jobs::Job;
use super::server::{lock, Service};
use crate::api::{Answer, Event, JobEvent, JobStatus};
use crate::capture::rig::{nd_request, Operator};
use crate::error::CameraError;

/// How often a waiting job looks at its cancel flag.
const CANCEL_POLL: Duration = Duration::from_millis(50);

/// A job waiting for the operator.
pub(super) struct Waiting {
    /// The job.
    pub(super) job: String,
    /// The ND filter to fit (0: take it off).
    pub(super) nd_od: f64,
    /// What the operator is asked to do.
    pub(super) prompt: String,
    /// A `confirm` sends here.
    go: Sender<()>,
}

impl Service {
    /// The operator of `job`'s ND filter: each change is a wait for
    /// `confirm` (module docs).
    pub(super) fn operator(&self, job: &Job) -> Operator {
        let (me, id, cancel) = (self.clone(), job.id.clone(), job.cancel.clone());
        Box::new(move |od| {
            let prompt = nd_request(od);
            let (go, wait) = bounded(1);
            // In the state before the event: a client that sees the event
            // can confirm at once.
            lock(&me.state).waiting = Some(Waiting {
                job: id.clone(),
                nd_od: od,
                prompt: prompt.clone(),
                go,
            });
            tracing::info!(job = %id, "{prompt}, then `lightprobe ctl confirm {id}`");
            me.publish(Event::Job(JobEvent {
                reason: Some(prompt.clone()),
                nd_od: Some(od),
                ..JobEvent::new(&id, JobStatus::Waiting)
            }));
            let confirmed = loop {
                match wait.recv_timeout(CANCEL_POLL) {
                    Ok(()) => break true,
                    Err(RecvTimeoutError::Timeout) if !cancel.load(Ordering::SeqCst) => {}
                    Err(_) => break false,
                }
            };
            let mut st = lock(&me.state);
            if st.waiting.as_ref().is_some_and(|w| w.job == id) {
                st.waiting = None;
            }
            drop(st);
            if !confirmed {
                return Err(CameraError::Device {
                    camera: "operator".into(),
                    context: format!("waiting for the operator to {prompt}"),
                    source: std::io::Error::new(std::io::ErrorKind::Interrupted, "the job was cancelled"),
                });
            }
            me.publish(Event::Job(JobEvent {
                reason: Some(format!("confirmed: {prompt}")),
                ..JobEvent::new(&id, JobStatus::Started)
            }));
            Ok(())
        })
    }

    /// `confirm`: ends job `id`'s wait for the operator; an error when it
    /// is not waiting for one.
    pub(super) fn confirm(&self, id: &str) -> Answer {
        let mut st = lock(&self.state);
        if let Some(w) = st.waiting.take_if(|w| w.job == id) {
            // The job takes it within CANCEL_POLL; the wait is over either way.
            let _ = w.go.try_send(());
            return Answer::Confirmed { confirmed: w.job };
        }
        let what = if st.running.as_ref().is_some_and(|r| r.0 == id) {
            "is running and not waiting for the operator"
        } else if st.queued.iter().any(|q| q.0 == id) {
            "is queued: it has not asked for anything yet"
        } else if st.processing.iter().any(|p| p.0 == id) {
            "is past its bracket (being processed): nothing to confirm"
        } else {
            return Answer::error(format!("no such job {id:?} running or queued (status lists them)"));
        };
        Answer::error(format!(
            "job {id} {what}; confirm answers a job that is `waiting` with an nd_od"
        ))
    }
}
