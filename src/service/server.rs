//! `lightprobe serve`: the daemon's shared state, its start and its stop,
//! and the event feed. The rest of the daemon is split by what it does:
//! `connection` (the socket and one thread per client), `replies` (the
//! answer to each request) and `jobs` (the capture and processing
//! threads).
//!
//! - **Pipeline.** Capture jobs go down a bounded crossbeam channel
//!   (`service.queue` deep: a full queue is an error reply, the
//!   backpressure the client sees) to one worker thread, which opens the
//!   camera, runs the capture (bracket → HDR → illumination → preview, in
//!   `capture::run_capture`, itself staged and atomic) and publishes events.
//!   One job runs at a time; the rest queue; any can be cancelled. A DSLR's
//!   shutter port is opened once, when the worker starts, and kept for the
//!   daemon's life (reopened only after it is lost): each opening can fire
//!   a directly wired shutter or reset the trigger.
//! - **The operator.** An ND filter fitted by hand (`[filter] kind =
//!   "prompt"`) makes the running job `waiting` (with `nd_od`) until a
//!   `confirm` request for it, or its cancel (`confirm`).
//! - **Connections.** A thread each; a request line longer than
//!   `service.max_request_bytes` is refused and skipped to its newline, and
//!   every bad request gets an error reply on a connection that stays open.
//! - **Events** (`subscribe`, [`Event`]): `progress`, `job` (queued,
//!   started, processing, done, failed, cancelled, the USB watch's waiting
//!   and retrying, and waiting for the operator's `confirm`),
//!   `illumination` (a new capture's maps, for the renderer),
//!   `calibration`, `device` and `stopping`. A subscriber that falls 256
//!   events behind is dropped.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use crossbeam_channel::{bounded, Sender, TrySendError};
use serde_json::Value;

use super::devices::DeviceWatch;
use super::jobs::Job;
use crate::api::Event;
use crate::config::Config;
use crate::error::Error;
use crate::shutter::held::ShutterMonitor;

/// A job the daemon knows: its id and its cancel flag.
pub(super) type Flagged = (String, Arc<AtomicBool>);

/// The running job: its id, its cancel flag and its latest progress event.
pub(super) type RunningJob = (String, Arc<AtomicBool>, Option<Event>);

#[derive(Default)]
pub(super) struct State {
    pub(super) running: Option<RunningJob>,
    /// Jobs whose bracket is shot: the one being processed, then the one
    /// the capture thread holds until the processing thread takes it.
    pub(super) processing: Vec<Flagged>,
    pub(super) queued: Vec<Flagged>,
    /// The running job's wait for the operator (an ND filter), if it waits.
    pub(super) waiting: Option<super::confirm::Waiting>,
    pub(super) next_id: u64,
    pub(super) done: u64,
    pub(super) failed: u64,
}

/// The running daemon's shared parts.
#[derive(Clone)]
pub struct Service {
    pub(super) cfg: Arc<Config>,
    pub(super) out: PathBuf,
    pub(super) state: Arc<Mutex<State>>,
    pub(super) jobs: Sender<Job>,
    pub(super) subscribers: Arc<Subscribers>,
    pub(super) watch: Option<Arc<DeviceWatch>>,
    /// The capture thread's shutter port: its openings and shots.
    pub(super) shutter: ShutterMonitor,
    pub(super) started: Instant,
    pub(super) notify: Arc<super::notify::Notifier>,
    /// The live preview and the running capture's stop thumbnails.
    pub(super) preview: Arc<super::preview::Preview>,
}

/// Each subscribed connection's queue of event lines.
pub(super) type Subscribers = Mutex<Vec<Sender<String>>>;

fn publish_to(subscribers: &Subscribers, event: &Event) {
    let line = match super::proto::line(event) {
        Ok(line) => line,
        Err(e) => {
            tracing::error!("cannot serialise an event ({event:?}): {e}");
            return;
        }
    };
    lock(subscribers).retain(|tx| match tx.try_send(line.clone()) {
        Ok(()) => true,
        Err(TrySendError::Full(_)) => {
            tracing::warn!("dropping a subscriber 256 events behind");
            false
        }
        Err(TrySendError::Disconnected(_)) => false,
    });
}

/// An event the USB watch ([`super::devices`]) built as JSON, published as
/// the [`Event`] it is.
fn publish_json_to(subscribers: &Subscribers, event: Value) {
    match serde_json::from_value::<Event>(event.clone()) {
        Ok(e) => publish_to(subscribers, &e),
        Err(e) => tracing::error!("dropping an event that is not in the protocol ({event}): {e}"),
    }
}

pub(super) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Service {
    /// Recovers the captures folder ([`super::journal::recover`]) and
    /// starts the worker.
    pub fn start(cfg: Config) -> Result<Service, Error> {
        let out = cfg.daemon_output_dir();
        std::fs::create_dir_all(&out).map_err(|e| Error::io("cannot create the captures folder", &out, e))?;
        for r in super::journal::recover(&out)? {
            tracing::warn!("an interrupted capture was marked failed: {}", r.dir.display());
        }
        let (tx, rx) = bounded::<Job>(cfg.service.queue);
        let subscribers = Arc::new(Mutex::new(Vec::new()));
        let sink = subscribers.clone();
        let watch = super::devices::watch_camera(&cfg, Arc::new(move |v| publish_json_to(&sink, v)))?;
        let s = Service {
            cfg: Arc::new(cfg),
            out,
            state: Arc::new(Mutex::new(State::default())),
            jobs: tx,
            subscribers,
            watch,
            shutter: ShutterMonitor::default(),
            started: Instant::now(),
            notify: Default::default(),
            preview: Default::default(),
        };
        let worker = s.clone();
        std::thread::Builder::new()
            .name("capture".into())
            .spawn(move || worker.work(rx))
            .map_err(|e| Error::io("cannot start the capture thread for", &s.out, e))?;
        Ok(s)
    }

    /// The captures folder.
    pub fn captures(&self) -> &Path {
        &self.out
    }

    /// Sends `event` to every subscriber (and to systemd's status line);
    /// a worker thread's sign of life.
    pub(super) fn publish(&self, event: Event) {
        super::notify::beat();
        self.notify.saw(&event);
        publish_to(&self.subscribers, &event);
    }

    /// Sends an event the USB recovery built as JSON.
    pub(super) fn publish_json(&self, event: Value) {
        match serde_json::from_value::<Event>(event.clone()) {
            Ok(e) => self.publish(e),
            Err(e) => tracing::error!("dropping an event that is not in the protocol ({event}): {e}"),
        }
    }

    /// A new subscriber's queue of event lines.
    pub(super) fn subscribe(&self) -> crossbeam_channel::Receiver<String> {
        let (tx, rx) = bounded(256);
        lock(&self.subscribers).push(tx);
        rx
    }

    /// A graceful stop: every queued job and the running one are
    /// cancelled (the running capture fails cleanly, renamed `.failed`),
    /// and this waits up to `grace` for the capture thread to let go.
    /// Returns whether it did.
    pub fn stop(&self, grace: std::time::Duration) -> bool {
        {
            let st = lock(&self.state);
            for (_, flag) in &st.queued {
                flag.store(true, Ordering::SeqCst);
            }
            if let Some(r) = &st.running {
                r.1.store(true, Ordering::SeqCst);
            }
            for (_, flag) in &st.processing {
                flag.store(true, Ordering::SeqCst);
            }
        }
        self.publish(Event::Stopping);
        let t = Instant::now();
        while t.elapsed() < grace {
            let st = lock(&self.state);
            if st.running.is_none() && st.processing.is_empty() {
                return true;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        false
    }
}
