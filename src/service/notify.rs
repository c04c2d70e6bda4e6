//! The daemon and systemd (`Type=notify`, sd_notify(3)): `READY=1` once the
//! socket listens, `STATUS=` lines that say what it is doing, `STOPPING=1`,
//! and `WATCHDOG=1` pings that come from the worker threads' own liveness.
//!
//! - **Status** ([`Activity`]): built from the events the daemon publishes
//!   (its own record, so it never takes the daemon's state lock, which a
//!   publisher may hold): `idle`; `capturing job-3 stop 2/6`; `capturing
//!   job-3 waiting for the camera`; `processing job-3`; joined by `; ` when
//!   a bracket is shot while the last is processed, then `; 2 queued`. A
//!   line is sent only when it changes.
//! - **Liveness** ([`Liveness`]): each worker thread (capture, process)
//!   registers a heartbeat with a window, the longest it may legitimately
//!   go without a sign of life. It beats on every event it publishes and
//!   every frame it keeps, and is *idle* (no deadline) while it blocks on
//!   its channel. The pinger, every `WATCHDOG_USEC`/2, pings only if no
//!   busy thread is past its deadline. A thread that hangs (a deadlock, a
//!   read that never returns, a panic mid-job) stops the pings within its
//!   window, and systemd restarts the daemon `WatchdogSec` later. A timer
//!   alone would ping on through all of these.
//!
//! Nothing is sent when `NOTIFY_SOCKET` is unset (not under systemd).

use std::cell::RefCell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use sd_notify::NotifyState;

use super::server::{lock, Service};
use crate::api::{Event, JobEvent, JobStatus, Progress};
use crate::config::Config;

/// A heartbeat's deadline while its thread is blocked on its channel.
const IDLE: u64 = u64::MAX;

/// How long the processing thread may take over one capture (HDR,
/// illumination, preview) without a sign of life: it has no progress
/// callback, and a DSLR-sized capture on a small board takes minutes.
pub const PROCESSING_WINDOW: Duration = Duration::from_secs(30 * 60);

/// One worker thread's heartbeat.
struct Beat {
    name: &'static str,
    epoch: Instant,
    window_ms: u64,
    /// Milliseconds since `epoch` by which the next beat must come, or [`IDLE`].
    deadline_ms: AtomicU64,
}

impl Beat {
    fn now_ms(&self) -> u64 {
        self.epoch.elapsed().as_millis() as u64
    }
    fn beat(&self) {
        self.deadline_ms
            .store(self.now_ms().saturating_add(self.window_ms), Ordering::SeqCst);
    }
}

thread_local! {
    /// The calling thread's heartbeat, if it is a registered worker.
    static CURRENT: RefCell<Option<Arc<Beat>>> = const { RefCell::new(None) };
}

/// A sign of life from the calling thread (nothing for a thread that is
/// not a registered worker, e.g. a client's connection).
pub(super) fn beat() {
    CURRENT.with(|c| {
        if let Some(b) = &*c.borrow() {
            b.beat();
        }
    });
}

/// Marks the calling thread idle (blocked on another thread or its
/// channel) until its next beat.
pub(super) fn idle() {
    CURRENT.with(|c| {
        if let Some(b) = &*c.borrow() {
            b.deadline_ms.store(IDLE, Ordering::SeqCst);
        }
    });
}

/// Runs `wait` (a blocking receive) with the calling thread idle, then
/// beats.
pub(super) fn idle_while<T>(wait: impl FnOnce() -> T) -> T {
    idle();
    let r = wait();
    beat();
    r
}

/// The worker threads' heartbeats.
#[derive(Default)]
pub struct Liveness {
    beats: Mutex<Vec<Arc<Beat>>>,
}

impl Liveness {
    /// Registers the calling thread as `name`, busy from now, allowed
    /// `window` between beats.
    pub fn register(&self, name: &'static str, window: Duration) {
        let b = Arc::new(Beat {
            name,
            epoch: Instant::now(),
            window_ms: window.as_millis() as u64,
            deadline_ms: AtomicU64::new(0),
        });
        b.beat();
        lock(&self.beats).push(b.clone());
        CURRENT.with(|c| *c.borrow_mut() = Some(b));
    }

    /// The first busy thread past its deadline, if any.
    pub fn stale(&self) -> Option<&'static str> {
        lock(&self.beats)
            .iter()
            .find(|b| b.deadline_ms.load(Ordering::SeqCst) < b.now_ms())
            .map(|b| b.name)
    }
}

/// The job on the camera.
#[derive(Debug)]
struct OnCamera {
    id: String,
    /// Its stop (from 1) or view, of how many, and which of the two.
    at: Option<(usize, usize, &'static str)>,
    /// Whether it waits for an unplugged camera.
    waiting: bool,
}

/// What the daemon is doing, as the events it published tell it.
#[derive(Debug, Default)]
pub struct Activity {
    capturing: Option<OnCamera>,
    processing: Vec<String>,
    queued: Vec<String>,
    stopping: bool,
}

impl Activity {
    /// Takes in one published event.
    pub fn saw(&mut self, event: &Event) {
        match event {
            Event::Job(JobEvent { id, status, .. }) => {
                self.queued.retain(|q| q != id);
                let on_camera = self.capturing.as_ref().is_some_and(|c| c.id == *id);
                match status {
                    JobStatus::Queued => self.queued.push(id.clone()),
                    JobStatus::Started => {
                        self.capturing = Some(OnCamera {
                            id: id.clone(),
                            at: None,
                            waiting: false,
                        })
                    }
                    JobStatus::Waiting | JobStatus::Retrying if on_camera => {
                        if let Some(c) = self.capturing.as_mut() {
                            c.waiting = *status == JobStatus::Waiting;
                        }
                    }
                    JobStatus::Processing => {
                        if on_camera {
                            self.capturing = None;
                        }
                        self.processing.push(id.clone());
                    }
                    s if s.is_final() => {
                        if on_camera {
                            self.capturing = None;
                        }
                        self.processing.retain(|p| p != id);
                    }
                    _ => {}
                }
            }
            Event::Progress { id, progress } => {
                if let Some(c) = self.capturing.as_mut().filter(|c| c.id == *id) {
                    c.waiting = false;
                    c.at = Some(match progress {
                        Progress::Stop { stop, stops, .. } => (stop + 1, *stops, "stop"),
                        Progress::Landed(l) => (l.stop + 1, l.stops, "stop"),
                        Progress::Views { views, of, .. } => (*views, *of, "view"),
                    });
                }
            }
            Event::Stopping => self.stopping = true,
            Event::Illumination { .. } | Event::Calibration { .. } | Event::Device { .. } => {}
        }
    }

    /// The `STATUS=` line.
    pub fn line(&self) -> String {
        if self.stopping {
            return "stopping".into();
        }
        let mut parts = Vec::new();
        if let Some(c) = &self.capturing {
            let mut s = format!("capturing {}", c.id);
            if c.waiting {
                s.push_str(" waiting for the camera");
            } else if let Some((i, n, what)) = c.at {
                s.push_str(&format!(" {what} {i}/{n}"));
            }
            parts.push(s);
        }
        parts.extend(self.processing.iter().map(|p| format!("processing {p}")));
        if !self.queued.is_empty() {
            parts.push(format!("{} queued", self.queued.len()));
        }
        if parts.is_empty() {
            "idle".into()
        } else {
            parts.join("; ")
        }
    }
}

/// The daemon's side of sd_notify: its activity, the last line sent, and
/// the worker threads' liveness.
#[derive(Default)]
pub struct Notifier {
    activity: Mutex<(Activity, String)>,
    /// The worker threads' heartbeats.
    pub liveness: Liveness,
}

fn send(states: &[NotifyState]) {
    if let Err(e) = sd_notify::notify(false, states) {
        tracing::debug!("sd_notify failed: {e}");
    }
}

impl Notifier {
    /// Takes in a published event; sends `STATUS=` if the line changed,
    /// and `STOPPING=1` with the stop.
    pub(super) fn saw(&self, event: &Event) {
        let mut a = lock(&self.activity);
        a.0.saw(event);
        let line = a.0.line();
        if line != a.1 {
            let status = NotifyState::Status(&line);
            if matches!(event, Event::Stopping) {
                send(&[NotifyState::Stopping, status]);
            } else {
                send(&[status]);
            }
            a.1 = line;
        }
    }
}

/// The capture thread's window: a frame comes within the longest planned
/// exposure plus the frame timeout (`service.hung_camera_s`, which the
/// V4L2 backend raises to 3× the longest exposure plus a frame), a job
/// that waits for an unplugged camera waits `service.reconnect_wait_s`,
/// and a minute covers the rest (an exposure the auto plan lengthens, a
/// DSLR's file landing).
pub fn capture_window(cfg: &Config) -> Duration {
    let longest = cfg
        .bracket
        .stops
        .iter()
        .chain(cfg.bracket.nd_stops.iter().map(|s| &s.exposure))
        .filter_map(|s| crate::units::parse_exposure(s).ok())
        .map(|d| d.as_secs_f64())
        .fold(0.0, f64::max);
    let frame = cfg.service.hung_camera_s.max(3.0 * longest + 1.0);
    Duration::from_secs_f64(cfg.service.reconnect_wait_s + longest + frame + 60.0)
}

/// The watchdog's interval, as `sd_watchdog_enabled(3)` reads it:
/// `WATCHDOG_USEC` when `WATCHDOG_PID` is unset or this process.
pub fn watchdog_interval(usec: Option<&str>, pid: Option<&str>, me: u32) -> Option<Duration> {
    let usec: u64 = usec?.trim().parse().ok().filter(|u| *u > 0)?;
    match pid.map(|p| p.trim().parse::<u32>()) {
        None => Some(Duration::from_micros(usec)),
        Some(Ok(p)) if p == me => Some(Duration::from_micros(usec)),
        Some(_) => None,
    }
}

impl Service {
    /// Tells systemd the daemon is ready (`READY=1`, `STATUS=idle`) and,
    /// when the unit has `WatchdogSec=`, starts the pinger: every half
    /// interval, `WATCHDOG=1` if every worker is alive ([`Liveness`]).
    pub fn notify_ready(&self) {
        send(&[NotifyState::Ready, NotifyState::Status("idle")]);
        let env = |k| std::env::var(k).ok();
        let Some(every) = watchdog_interval(
            env("WATCHDOG_USEC").as_deref(),
            env("WATCHDOG_PID").as_deref(),
            std::process::id(),
        ) else {
            return;
        };
        let notify = self.notify.clone();
        let spawned = std::thread::Builder::new().name("watchdog".into()).spawn(move || {
            let mut stale_before = None;
            loop {
                match notify.liveness.stale() {
                    None => send(&[NotifyState::Watchdog]),
                    Some(name) if stale_before != Some(name) => tracing::error!(
                        thread = name,
                        "the {name} thread gave no sign of life within its window: \
                         not pinging the watchdog, so systemd restarts the daemon"
                    ),
                    Some(_) => {}
                }
                stale_before = notify.liveness.stale();
                std::thread::sleep(every / 2);
            }
        });
        if let Err(e) = spawned {
            tracing::error!("cannot start the watchdog's pinger: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(id: &str, status: JobStatus) -> Event {
        Event::Job(JobEvent::new(id, status))
    }

    fn stop(id: &str, stop: usize, stops: usize) -> Event {
        Event::Progress {
            id: id.into(),
            progress: Progress::Stop {
                stop,
                stops,
                label: "1/30".into(),
            },
        }
    }

    #[test]
    fn status_lines_follow_a_pipelined_pair_of_jobs() {
        let mut a = Activity::default();
        let mut lines = vec![a.line()];
        for e in [
            job("job-3", JobStatus::Queued),
            job("job-4", JobStatus::Queued),
            job("job-3", JobStatus::Started),
            stop("job-3", 1, 6),
            job("job-3", JobStatus::Waiting),
            job("job-3", JobStatus::Retrying),
            stop("job-3", 5, 6),
            job("job-4", JobStatus::Started),
            job("job-3", JobStatus::Processing),
            job("job-4", JobStatus::Failed),
            job("job-3", JobStatus::Done),
            Event::Stopping,
        ] {
            a.saw(&e);
            lines.push(a.line());
        }
        assert_eq!(
            lines,
            [
                "idle",
                "1 queued",
                "2 queued",
                "capturing job-3; 1 queued",
                "capturing job-3 stop 2/6; 1 queued",
                "capturing job-3 waiting for the camera; 1 queued",
                "capturing job-3 stop 2/6; 1 queued",
                "capturing job-3 stop 6/6; 1 queued",
                // The next bracket starts before the last is taken for processing.
                "capturing job-4",
                "capturing job-4; processing job-3",
                "processing job-3",
                "idle",
                "stopping",
            ]
        );
    }

    #[test]
    fn a_busy_thread_past_its_window_is_stale_and_an_idle_one_never() {
        // Windows of 400 ms, checked at ~0 and at 700 ms: far enough from
        // the edge for a loaded 2-core machine.
        let window = Duration::from_millis(400);
        let l = Arc::new(Liveness::default());
        let (l1, l2) = (l.clone(), l.clone());
        let (registered, both) = crossbeam_channel::bounded::<()>(2);
        // Busy and silent: stale once its window passes.
        let (go, wait) = crossbeam_channel::bounded::<()>(0);
        let r1 = registered.clone();
        let busy = std::thread::spawn(move || {
            l1.register("busy", window);
            r1.send(()).unwrap();
            let _ = wait.recv();
        });
        // Idle on its channel for as long as it likes.
        let (tx, rx) = crossbeam_channel::bounded::<()>(0);
        let idle = std::thread::spawn(move || {
            l2.register("idle", window);
            registered.send(()).unwrap();
            idle_while(|| rx.recv().ok());
        });
        both.recv().unwrap();
        both.recv().unwrap();
        assert_eq!(l.stale(), None, "within its window");
        std::thread::sleep(Duration::from_millis(700));
        assert_eq!(l.stale(), Some("busy"));
        drop(go);
        busy.join().unwrap();
        drop(tx);
        idle.join().unwrap();
        // The idle thread beat on waking.
        let beats = lock(&l.beats);
        let woke = beats.iter().find(|b| b.name == "idle").unwrap();
        assert_ne!(woke.deadline_ms.load(Ordering::SeqCst), IDLE);
    }

    #[test]
    fn a_beat_renews_the_window() {
        let l = Liveness::default();
        l.register("me", Duration::from_millis(400));
        // Five beats 150 ms apart: 750 ms in all, never past a 400 ms window.
        for _ in 0..5 {
            std::thread::sleep(Duration::from_millis(150));
            assert_eq!(l.stale(), None);
            beat();
        }
        std::thread::sleep(Duration::from_millis(700));
        assert_eq!(l.stale(), Some("me"));
        CURRENT.with(|c| *c.borrow_mut() = None);
    }

    #[test]
    fn the_watchdog_interval_is_read_as_libsystemd_reads_it() {
        let us = Duration::from_micros;
        assert_eq!(
            watchdog_interval(Some("30000000"), Some("42"), 42),
            Some(us(30_000_000))
        );
        assert_eq!(watchdog_interval(Some("30000000"), None, 42), Some(us(30_000_000)));
        assert_eq!(
            watchdog_interval(Some("30000000"), Some("41"), 42),
            None,
            "another process's"
        );
        assert_eq!(watchdog_interval(Some("0"), None, 42), None);
        assert_eq!(watchdog_interval(Some("soon"), None, 42), None);
        assert_eq!(watchdog_interval(None, Some("42"), 42), None);
    }

    #[test]
    fn the_capture_window_covers_the_longest_stop_its_timeout_and_a_reconnect() {
        let mut cfg = Config::default();
        cfg.bracket.stops = vec!["1/30".into(), "8".into()];
        cfg.service.reconnect_wait_s = 30.0;
        cfg.service.hung_camera_s = 10.0;
        // 30 s reconnect + 8 s exposure + max(10, 3·8 + 1) s frame + 60 s.
        assert_eq!(capture_window(&cfg), Duration::from_secs(30 + 8 + 25 + 60));
    }
}
