//! `lightprobe serve`: the API socket, the connections, and the capture
//! worker that owns the camera.
//!
//! - **Pipeline.** Capture jobs go down a bounded crossbeam channel
//!   (`service.queue` deep: a full queue is an error reply, the
//!   backpressure the client sees) to one worker thread, which opens the
//!   camera, runs the capture (bracket → HDR → illumination → preview, in
//!   `capture::run_capture`, itself staged and atomic) and publishes events.
//!   One job runs at a time; the rest queue; any can be cancelled.
//! - **Connections.** A thread each; a request line longer than
//!   `service.max_request_bytes` is refused and skipped to its newline, and
//!   every bad request gets an error reply on a connection that stays open.
//! - **Events** (`subscribe`): `progress`, `job` (queued, started, done,
//!   failed, cancelled) and `illumination` (a new capture's maps, for the
//!   renderer). A subscriber that falls 256 events behind is dropped.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};
use serde_json::{json, Value};

use super::devices::{run_recovering, DeviceWatch, Recovery};
use super::proto::{self, Request};
use crate::capture::{open_camera, process_shot, shoot_bracket, CaptureOptions, Shot};
use crate::config::{Backend, Config};
use crate::error::Error;

struct Job {
    id: String,
    kind: Kind,
    cancel: Arc<AtomicBool>,
}

enum Kind {
    Capture {
        auto: Option<bool>,
        stops: Option<Vec<String>>,
    },
    Calibrate {
        board: String,
        views: usize,
    },
}

#[derive(Default)]
struct State {
    running: Option<(String, Arc<AtomicBool>, Value)>,
    /// Jobs whose bracket is shot: the one being processed, then the one
    /// the capture thread holds until the processing thread takes it.
    processing: Vec<(String, Arc<AtomicBool>)>,
    queued: Vec<(String, Arc<AtomicBool>)>,
    next_id: u64,
    done: u64,
    failed: u64,
}

/// The running daemon's shared parts.
#[derive(Clone)]
pub struct Service {
    cfg: Arc<Config>,
    out: PathBuf,
    state: Arc<Mutex<State>>,
    jobs: Sender<Job>,
    subscribers: Arc<Mutex<Vec<Sender<String>>>>,
    watch: Option<Arc<DeviceWatch>>,
    started: Instant,
}

type Subscribers = Mutex<Vec<Sender<String>>>;

fn publish_to(subscribers: &Subscribers, event: Value) {
    let line = event.to_string();
    lock(subscribers).retain(|tx| match tx.try_send(line.clone()) {
        Ok(()) => true,
        Err(TrySendError::Full(_)) => {
            tracing::warn!("dropping a subscriber 256 events behind");
            false
        }
        Err(TrySendError::Disconnected(_)) => false,
    });
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Service {
    /// Recovers the captures folder ([`super::journal::recover`]) and
    /// starts the worker.
    pub fn start(cfg: Config) -> Result<Service, Error> {
        let out = cfg.resolve(&cfg.output.dir);
        std::fs::create_dir_all(&out).map_err(|e| Error::io("cannot create the captures folder", &out, e))?;
        for r in super::journal::recover(&out)? {
            tracing::warn!("an interrupted capture was marked failed: {}", r.dir.display());
        }
        let (tx, rx) = bounded::<Job>(cfg.service.queue);
        let subscribers = Arc::new(Mutex::new(Vec::new()));
        let sink = subscribers.clone();
        let watch = super::devices::watch_camera(&cfg, Arc::new(move |v| publish_to(&sink, v)))?;
        let s = Service {
            cfg: Arc::new(cfg),
            out,
            state: Arc::new(Mutex::new(State::default())),
            jobs: tx,
            subscribers,
            watch,
            started: Instant::now(),
        };
        let worker = s.clone();
        std::thread::Builder::new()
            .name("capture".into())
            .spawn(move || worker.work(rx))
            .map_err(|e| Error::io("cannot start the capture thread", "<serve>", e))?;
        Ok(s)
    }

    /// The captures folder.
    pub fn captures(&self) -> &Path {
        &self.out
    }

    fn publish(&self, event: Value) {
        publish_to(&self.subscribers, event);
    }

    /// Runs a job's attempt with the USB recovery ([`run_recovering`]).
    fn recovering<T>(&self, job: &Job, attempt: impl FnMut() -> Result<T, Error>) -> Result<T, Error> {
        let node = (self.cfg.camera.backend == Backend::V4l2).then(|| self.cfg.resolve(&self.cfg.v4l2.device));
        let publish = |v| self.publish(v);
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

    /// The capture thread: owns the camera while a job runs. A capture's
    /// bracket is then handed to the processing thread through a rendezvous
    /// channel: the next job's bracket is shot while the last is processed,
    /// and a processing stage that falls behind holds the camera back.
    fn work(&self, rx: Receiver<Job>) {
        let (to_process, shots) = bounded::<(Job, Shot)>(0);
        let me = self.clone();
        let processing = std::thread::Builder::new()
            .name("process".into())
            .spawn(move || me.process(shots));
        if let Err(e) = processing {
            tracing::error!("cannot start the processing thread: {e}");
            return;
        }
        for job in rx {
            lock(&self.state).queued.retain(|(id, _)| *id != job.id);
            if job.cancel.load(Ordering::SeqCst) {
                self.publish(json!({"event": "job", "id": job.id, "status": "cancelled"}));
                continue;
            }
            lock(&self.state).running = Some((job.id.clone(), job.cancel.clone(), Value::Null));
            self.publish(json!({"event": "job", "id": job.id, "status": "started"}));
            match &job.kind {
                Kind::Capture { .. } => match self.recovering(&job, || self.shoot(&job)) {
                    Ok(shot) => {
                        let mut st = lock(&self.state);
                        st.running = None;
                        st.processing.push((job.id.clone(), job.cancel.clone()));
                        drop(st);
                        if let Err(e) = to_process.send((job, shot)) {
                            let (job, shot) = e.into_inner();
                            let gone = Error::bad_input(self.captures(), "the processing thread is gone");
                            self.finish(&job, Err(shot.fail(gone)));
                        }
                    }
                    Err(e) => self.finish(&job, Err(e)),
                },
                Kind::Calibrate { board, views } => {
                    let r = self.recovering(&job, || self.calibrate(&job, board, *views)).map(|v| {
                        self.publish(json!({"event": "calibration", "id": job.id, "result": v}));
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
        for (job, shot) in shots {
            self.publish(json!({"event": "job", "id": job.id, "status": "processing", "capture": shot.name()}));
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
                self.publish(json!({"event": "job", "id": job.id, "status": "done"}));
            }
            Ok(Some((dir, position))) => {
                st.done += 1;
                drop(st);
                let name = dir
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                self.publish(json!({
                    "event": "illumination", "capture": name, "dir": dir,
                    "position_m": position, "diffuse": dir.join("diffuse.exr"),
                }));
                self.publish(json!({"event": "job", "id": job.id, "status": "done", "capture": name}));
            }
            Err(e) => {
                st.failed += 1;
                drop(st);
                let cancelled = job.cancel.load(Ordering::SeqCst);
                let status = if cancelled { "cancelled" } else { "failed" };
                self.publish(json!({"event": "job", "id": job.id, "status": status, "error": e.to_string()}));
            }
        }
    }

    /// A live calibration on the capture thread: camera.yml and the
    /// intrinsics, in `calibration-<job>/`.
    #[cfg(feature = "opencv")]
    fn calibrate(&self, job: &Job, board: &str, views: usize) -> Result<Value, Error> {
        use crate::calib::job::{collect_live, live_source, run};
        let board = crate::calib::Board::parse(board)?;
        let mut next = live_source(&self.cfg, &board)?;
        let cancel = job.cancel.clone();
        let mut frames = move || {
            if cancel.load(Ordering::SeqCst) {
                return Err(Error::bad_input("<calibrate>", "cancelled"));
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
            &mut |n, _| self.publish(json!({"event": "progress", "id": id, "views": n, "of": views})),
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
        Ok(json!({
            "dir": dir, "fx": c.model.fx, "fy": c.model.fy, "cx": c.model.cx, "cy": c.model.cy,
            "rms_px": c.rms, "views": r.images.1,
        }))
    }

    #[cfg(not(feature = "opencv"))]
    fn calibrate(&self, _: &Job, _: &str, _: usize) -> Result<Value, Error> {
        Err(Error::bad_input(
            "<calibrate>",
            "this build has no OpenCV (feature `opencv`)",
        ))
    }

    /// The camera stage of a capture job.
    fn shoot(&self, job: &Job) -> Result<Shot, Error> {
        let mut cfg = (*self.cfg).clone();
        let Kind::Capture { auto, stops } = &job.kind else {
            return Err(Error::bad_input("<serve>", "not a capture job"));
        };
        if let Some(stops) = stops {
            cfg.bracket.stops = stops.clone();
            cfg.bracket.nd_stops.clear();
        }
        let auto = auto.unwrap_or(cfg.bracket.auto);
        let opened = open_camera(&cfg)?;
        let id = job.id.clone();
        let mut on_progress = |p: crate::bracket::execute::Progress| {
            if let crate::bracket::execute::Progress::Stop { index, total, label } = p {
                let v = json!({"event": "progress", "id": id, "stop": index, "stops": total, "label": label});
                if let Some(r) = lock(&self.state).running.as_mut() {
                    r.2 = v.clone();
                }
                self.publish(v);
            }
        };
        shoot_bracket(
            &cfg,
            opened,
            &self.out,
            CaptureOptions {
                auto,
                cancel: Some(&job.cancel),
                progress: &mut on_progress,
            },
        )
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
        self.publish(json!({"event": "stopping"}));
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

    /// The reply to one request; `subscribe` is answered by the caller.
    pub fn handle(&self, req: &Request) -> Value {
        match req {
            Request::Status => {
                let st = lock(&self.state);
                json!({
                    "ok": true,
                    "state": match (&st.running, st.processing.is_empty()) {
                        (Some(_), _) => "capturing",
                        (None, false) => "processing",
                        (None, true) => "idle",
                    },
                    "running": st.running.as_ref().map(|r| json!({"id": r.0, "progress": r.2})),
                    "processing": st.processing.iter().map(|p| p.0.clone()).collect::<Vec<_>>(),
                    "queued": st.queued.iter().map(|q| q.0.clone()).collect::<Vec<_>>(),
                    "done": st.done,
                    "failed": st.failed,
                    "camera": self.watch.as_ref().map(|w| w.status()),
                    "uptime_s": self.started.elapsed().as_secs_f64(),
                    "version": env!("CARGO_PKG_VERSION"),
                })
            }
            Request::Capture { .. } | Request::Calibrate { .. } => {
                let kind = match req {
                    Request::Capture { auto, stops } => Kind::Capture {
                        auto: *auto,
                        stops: stops.clone(),
                    },
                    Request::Calibrate { board, views } => Kind::Calibrate {
                        board: board.clone(),
                        views: views.unwrap_or(20),
                    },
                    _ => unreachable!("matched above"),
                };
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
                // Still holding the state: the worker cannot announce the
                // job started before it is announced queued.
                match self.jobs.try_send(job) {
                    Ok(()) => {
                        let queued = st.queued.len() - 1 + st.running.is_some() as usize + st.processing.len();
                        self.publish(json!({"event": "job", "id": id, "status": "queued"}));
                        json!({"ok": true, "job": id, "ahead": queued})
                    }
                    Err(_) => {
                        st.queued.retain(|q| q.0 != id);
                        proto::error(&format!(
                            "the queue is full ({} jobs wait): try again when one finishes (service.queue)",
                            self.cfg.service.queue
                        ))
                    }
                }
            }
            Request::Cancel { id } => {
                let st = lock(&self.state);
                let hit = match id {
                    None => st.running.as_ref().map(|r| (r.0.clone(), r.1.clone())),
                    Some(id) => st
                        .running
                        .as_ref()
                        .map(|r| (r.0.clone(), r.1.clone()))
                        .filter(|r| r.0 == *id)
                        .or_else(|| st.queued.iter().find(|q| q.0 == *id).cloned())
                        .or_else(|| st.processing.iter().find(|q| q.0 == *id).cloned()),
                };
                match hit {
                    Some((id, flag)) => {
                        flag.store(true, Ordering::SeqCst);
                        json!({"ok": true, "cancelled": id})
                    }
                    None => proto::error("no such job running or queued (status lists them)"),
                }
            }
            Request::List => match super::captures::list(&self.out) {
                Ok(v) => json!({"ok": true, "captures": v}),
                Err(e) => proto::error(&e.to_string()),
            },
            Request::Get { id } => match super::captures::get(&self.out, id) {
                Ok(v) => json!({"ok": true, "capture": id, "manifest": v}),
                Err(e) => proto::error(&e.to_string()),
            },
            Request::Subscribe => json!({"ok": true, "subscribed": true}),
        }
    }

    /// Binds the socket (mode 0660, `service.socket_group`), replacing a
    /// stale one, and serves connections until the process ends; `ready`
    /// runs once it listens.
    pub fn serve(&self, ready: impl FnOnce()) -> Result<(), Error> {
        let path = self.cfg.resolve(&self.cfg.service.socket);
        let listener = bind(&path, &self.cfg.service.socket_group)?;
        ready();
        for conn in listener.incoming() {
            match conn {
                Ok(stream) => {
                    let s = self.clone();
                    let _ = std::thread::Builder::new()
                        .name("client".into())
                        .spawn(move || s.connection(stream));
                }
                Err(e) => tracing::warn!("accept failed: {e}"),
            }
        }
        Ok(())
    }

    fn connection(&self, stream: UnixStream) {
        let Ok(mut writer) = stream.try_clone() else {
            return;
        };
        let limit = self.cfg.service.max_request_bytes;
        let mut reader = BufReader::new(stream);
        loop {
            let mut line = Vec::new();
            match (&mut reader).take(limit as u64 + 1).read_until(b'\n', &mut line) {
                Ok(0) | Err(_) => return,
                Ok(_) => {}
            }
            let complete = line.last() == Some(&b'\n');
            if !complete && line.len() > limit {
                // Over the limit: refuse, and skip the rest of that line.
                let mut rest = Vec::new();
                let _ = reader.read_until(b'\n', &mut rest);
                let reply = proto::error(&format!(
                    "request over the {limit}-byte limit (service.max_request_bytes)"
                ));
                if writeln!(writer, "{reply}").is_err() {
                    return;
                }
                continue;
            }
            let body = line.strip_suffix(b"\n").unwrap_or(&line);
            if body.iter().all(u8::is_ascii_whitespace) {
                continue;
            }
            let reply = match proto::parse(body, limit) {
                Ok(Request::Subscribe) => {
                    let (tx, rx) = bounded(256);
                    lock(&self.subscribers).push(tx);
                    if writeln!(writer, "{}", self.handle(&Request::Subscribe)).is_err() {
                        return;
                    }
                    for event in rx {
                        if writeln!(writer, "{event}").is_err() {
                            return;
                        }
                    }
                    return;
                }
                Ok(req) => self.handle(&req),
                Err(msg) => proto::error(&msg),
            };
            if writeln!(writer, "{reply}").is_err() {
                return;
            }
        }
    }
}

/// Binds `path`: a socket file nobody answers on is stale and replaced; a
/// live one is an error (another daemon).
fn bind(path: &Path, group: &str) -> Result<UnixListener, Error> {
    if path.exists() {
        if UnixStream::connect(path).is_ok() {
            return Err(Error::bad_input(
                path,
                "another lightprobe daemon is listening here: stop it, or set service.socket",
            ));
        }
        let _ = std::fs::remove_file(path);
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create the socket's folder", dir, e))?;
    }
    let listener = UnixListener::bind(path).map_err(|e| Error::io("cannot bind the API socket", path, e))?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660))
        .map_err(|e| Error::io("cannot set the socket's mode", path, e))?;
    if !group.is_empty() {
        let gid = group_id(group)
            .ok_or_else(|| Error::bad_input("service.socket_group", format!("no group {group:?} in /etc/group")))?;
        std::os::unix::fs::chown(path, None, Some(gid))
            .map_err(|e| Error::io("cannot give the socket to its group", path, e))?;
    }
    Ok(listener)
}

/// A group's id from its number or its name in /etc/group.
fn group_id(group: &str) -> Option<u32> {
    if let Ok(n) = group.parse() {
        return Some(n);
    }
    let text = std::fs::read_to_string("/etc/group").ok()?;
    text.lines().find_map(|l| {
        let mut f = l.split(':');
        (f.next() == Some(group)).then(|| f.nth(1)?.parse().ok()).flatten()
    })
}
