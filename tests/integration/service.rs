//! The daemon end to end: `lightprobe serve` as a process, spoken to over
//! its socket — captures queued and completed, bad requests answered while
//! it keeps serving, a bad config refused at start, cancel, `kill -9` in
//! mid-capture and the journal's recovery, and 50 concurrent clients.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use lightprobe::api::{Answer, CaptureState, Event, JobEvent, JobStatus, Progress, Reply, Req};
use lightprobe::service::proto;
use serde_json::{json, Value};

/// Where the daemon runs.
pub(super) enum Under {
    Host,
    Tmpfs(u32),
    Mock(&'static str),
}

pub(super) struct Daemon {
    pub(super) child: Child,
    socket: PathBuf,
    pub(super) caps: PathBuf,
}

impl Daemon {
    /// Its API socket.
    pub(super) fn socket(&self) -> &Path {
        &self.socket
    }

    pub(super) fn start(dir: &Path, extra: &str) -> Daemon {
        Self::start_with(dir, extra, Under::Host)
    }

    /// `Under::Tmpfs(kib)`: the captures folder is a tmpfs of that size, in
    /// the daemon's own mount namespace (`unshare -m`). `Under::Mock(file)`:
    /// the daemon runs under umockdev with `tests/data/udev/<file>`
    /// (`tools/mock-run`).
    pub(super) fn start_with(dir: &Path, extra: &str, under: Under) -> Daemon {
        let cfg = dir.join("lightprobe.toml");
        let text = crate::common::small_config_text(&format!(
            "[output]\ndir = \"caps\"\n[service]\nsocket = \"api.sock\"\nmax_request_bytes = 4096\n{extra}"
        ));
        std::fs::write(&cfg, text).unwrap();
        let bin = env!("CARGO_BIN_EXE_lightprobe");
        let mut cmd = match under {
            Under::Host => {
                let mut c = Command::new(bin);
                c.args(["serve", "--config"]).arg(&cfg);
                c
            }
            Under::Mock(file) => {
                let root = env!("CARGO_MANIFEST_DIR");
                let mut c = Command::new(format!("{root}/tools/mock-run"));
                c.arg(format!("{root}/tests/data/udev/{file}"));
                c.args(["--", bin, "serve", "--config"]).arg(&cfg);
                c
            }
            Under::Tmpfs(kib) => {
                let caps = dir.join("caps");
                std::fs::create_dir_all(&caps).unwrap();
                let mut c = Command::new("unshare");
                c.args(["-m", "sh", "-c"]).arg(format!(
                    "mount -t tmpfs -o size={kib}k tmpfs '{}' && exec '{bin}' serve --config '{}'",
                    caps.display(),
                    cfg.display()
                ));
                c
            }
        };
        // Its own process group, so that dropping it also ends a daemon
        // started under a wrapper (mock-run, unshare).
        std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
        let child = cmd.stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
        let d = Daemon {
            child,
            socket: dir.join("api.sock"),
            caps: dir.join("caps"),
        };
        let t = Instant::now();
        while UnixStream::connect(&d.socket).is_err() {
            assert!(
                t.elapsed() < Duration::from_secs(20),
                "the daemon did not start listening"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        d
    }

    pub(super) fn client(&self) -> Client {
        let s = UnixStream::connect(&self.socket).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
        Client {
            reader: BufReader::new(s.try_clone().unwrap()),
            writer: s,
        }
    }

    pub(super) fn rss_kib(&self) -> u64 {
        let s = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).unwrap_or_default();
        s.lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.split_whitespace().next()?.parse().ok())
            .unwrap_or(0)
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-KILL", "--", &format!("-{}", self.child.id())])
            .status();
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

pub(super) struct Client {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
}

impl Client {
    fn send_raw(&mut self, line: &[u8]) -> Value {
        self.writer.write_all(line).unwrap();
        self.writer.write_all(b"\n").unwrap();
        self.next()
    }
    pub(super) fn send(&mut self, v: Value) -> Value {
        self.send_raw(v.to_string().as_bytes())
    }
    /// The next line the daemon writes, which must be a [`Reply`] or an
    /// [`Event`] that the api's types write back whole ([`same_json`]).
    pub(super) fn next(&mut self) -> Value {
        let line = self.next_line();
        let v: Value = serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line:?}"));
        if v.get("ok").is_some() {
            same_json::<Reply>(&line);
        } else {
            same_json::<Event>(&line);
        }
        v
    }
    /// The next line as written.
    fn next_line(&mut self) -> String {
        let mut line = String::new();
        self.reader.read_line(&mut line).unwrap();
        line
    }
    /// Events until the job's final one.
    pub(super) fn until_done(&mut self, job: &str) -> Vec<Value> {
        let mut seen = Vec::new();
        loop {
            let e = self.next();
            let last = e["event"] == "job"
                && e["id"] == job
                && ["done", "failed", "cancelled"].contains(&e["status"].as_str().unwrap_or(""));
            seen.push(e);
            if last {
                return seen;
            }
        }
    }
}

/// A subscribed connection and a client connection.
pub(super) fn subscribed(d: &Daemon) -> (Client, Client) {
    let mut events = d.client();
    events.send(json!({"cmd": "subscribe"}));
    (events, d.client())
}

/// A subscriber and a client, with a six-stop capture queued and past its
/// `stop`-th stop.
fn long_capture_under_way(d: &Daemon, stop: u64) -> (Client, Client, String) {
    let (mut events, mut c) = subscribed(d);
    let a = c.send(json!({"cmd": "capture", "stops": ["1/200", "1/100", "1/30", "1/2", "1", "2"]}));
    let job = a["job"].as_str().unwrap().to_string();
    loop {
        let e = events.next();
        if e["id"] == job.as_str() && e["event"] == "progress" && e["stop"].as_u64() >= Some(stop) {
            return (events, c, job);
        }
    }
}

/// How many captures `list` reports complete.
pub(super) fn listed_complete(c: &mut Client) -> usize {
    let list = c.send(json!({"cmd": "list"}));
    let caps = list["captures"].as_array().unwrap_or_else(|| panic!("{list}"));
    caps.iter().filter(|c| c["status"] == "complete").count()
}

/// The names in the captures folder.
pub(super) fn names(d: &Daemon) -> Vec<String> {
    std::fs::read_dir(&d.caps)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect()
}

const STOPS: &str = r#"["1/200","1/30","1/2"]"#;

#[test]
fn captures_queue_complete_and_are_listed_while_bad_requests_get_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), "");
    let mode = std::fs::metadata(&d.socket).map(|m| std::os::unix::fs::PermissionsExt::mode(&m.permissions()));
    assert_eq!(mode.unwrap() & 0o777, 0o660);
    let mut events = d.client();
    assert_eq!(events.send(json!({"cmd": "subscribe"}))["ok"], true);
    let mut c = d.client();
    assert_eq!(c.send(json!({"cmd": "status"}))["state"], "idle");
    // Bad requests: each an error reply, the connection still serving.
    let bad: Vec<(&[u8], &str)> = vec![
        (b"{not json", "malformed JSON"),
        (br#"{"cmd":"fly"}"#, "unknown command"),
        (br#"[1,2]"#, "JSON object"),
        (br#"{"cmd":"capture","stops":["fast"]}"#, "stops[0]"),
        (br#"{"cmd":"capture","stops":["-1/30"]}"#, "stops[0]"),
        (br#"{"cmd":"capture","stops":[]}"#, "1 to 64"),
        (br#"{"cmd":"capture","iso":100}"#, "unknown field"),
        (br#"{"cmd":"get","id":"../etc"}"#, "not a capture name"),
        (br#"{"cmd":"get","id":"capture-none"}"#, "no such capture"),
        (br#"{"cmd":"cancel"}"#, "no such job"),
    ];
    for (req, why) in bad {
        let r = c.send_raw(req);
        assert_eq!(r["ok"], false, "{r}");
        assert!(r["error"].as_str().unwrap().contains(why), "{r}");
    }
    let huge = format!(r#"{{"cmd":"status","pad":"{}"}}"#, "x".repeat(10_000));
    let r = c.send_raw(huge.as_bytes());
    assert!(r["error"].as_str().unwrap().contains("4096-byte limit"), "{r}");
    assert_eq!(c.send(json!({"cmd": "status"}))["ok"], true, "still serving");
    // Two captures: the second queues behind the first.
    let stops: Value = serde_json::from_str(STOPS).unwrap();
    let a = c.send(json!({"cmd": "capture", "stops": stops}));
    let b = c.send(json!({"cmd": "capture", "stops": stops}));
    assert_eq!(a["ok"], true, "{a}");
    assert_eq!(b["ahead"], 1, "{b}");
    let mut seen = events.until_done(a["job"].as_str().unwrap());
    seen.extend(events.until_done(b["job"].as_str().unwrap()));
    let kinds: Vec<String> = seen.iter().map(|e| format!("{} {}", e["event"], e["status"])).collect();
    assert!(seen.iter().any(|e| e["event"] == "progress"), "{kinds:?}");
    assert_eq!(
        seen.iter().filter(|e| e["event"] == "illumination").count(),
        2,
        "{kinds:?}"
    );
    let first_started = seen
        .iter()
        .position(|e| e["id"] == a["job"] && e["status"] == "started");
    let second_started = seen
        .iter()
        .position(|e| e["id"] == b["job"] && e["status"] == "started");
    // One bracket at a time on the camera: the second starts once the
    // first's last stop is shot (its processing may still run).
    let first_last_stop = seen
        .iter()
        .rposition(|e| e["id"] == a["job"] && e["event"] == "progress");
    assert!(
        first_started < first_last_stop && first_last_stop < second_started,
        "one at a time: {kinds:?}"
    );
    let list = c.send(json!({"cmd": "list"}));
    let caps = list["captures"].as_array().unwrap();
    assert_eq!(caps.len(), 2, "{list}");
    assert!(caps
        .iter()
        .all(|c| c["status"] == "complete" && c["frames"].as_u64() > Some(0)));
    let got = c.send(json!({"cmd": "get", "id": caps[0]["id"]}));
    assert_eq!(got["manifest"]["status"], "complete", "{got}");
    // The illumination event points at the maps the renderer loads.
    let ill = seen.iter().find(|e| e["event"] == "illumination").unwrap();
    assert!(Path::new(ill["diffuse"].as_str().unwrap()).exists(), "{ill}");
}

#[test]
fn a_bad_config_stops_the_daemon_at_start_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, crate::common::small_config_text("[service]\nqueue = 0\n")).unwrap_or(());
    // small_config_text validates nothing; the daemon must.
    let o = Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args(["serve", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("service.queue"), "{err}");
    std::fs::write(&cfg, "[service]\nsokcet = \"x\"\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args(["serve", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("sokcet"), "{err}");
}

#[test]
fn cancel_and_a_disconnect_fail_jobs_and_nothing_is_listed_complete() {
    let dir = tempfile::tempdir().unwrap();
    // The camera disconnects after 25 frames: the second job fails.
    let d = Daemon::start(dir.path(), "[sim.faults]\ndisconnect_after_frames = 25\n");
    let (mut events, mut c) = subscribed(&d);
    let long: Value = json!(["1/200", "1/100", "1/30", "1/2", "1", "2"]);
    let a = c.send(json!({"cmd": "capture", "stops": long}));
    let job = a["job"].as_str().unwrap().to_string();
    // Cancel once it has started.
    loop {
        let e = events.next();
        if e["id"] == job.as_str() && e["event"] == "progress" {
            break;
        }
    }
    let r = c.send(json!({"cmd": "cancel", "id": job}));
    assert_eq!(r["ok"], true, "{r}");
    let last = events.until_done(&job).pop().unwrap();
    assert_eq!(last["status"], "cancelled", "{last}");
    assert_eq!(listed_complete(&mut c), 0);
    // The same daemon (a fresh camera each job) with the disconnect.
    let b = c.send(json!({"cmd": "capture", "stops": long}));
    let last = events.until_done(b["job"].as_str().unwrap()).pop().unwrap();
    assert_eq!(last["status"], "failed", "{last}");
    assert!(last["error"].as_str().unwrap().contains("disconnect"), "{last}");
    assert_eq!(c.send(json!({"cmd": "status"}))["state"], "idle");
}

#[test]
fn kill_9_in_mid_capture_then_restart_recovers_and_lists_nothing_half_written() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = Daemon::start(dir.path(), "");
    let _under_way = long_capture_under_way(&d, 2);
    let staging = names(&d);
    assert!(staging.iter().any(|n| n.starts_with(".staging-")), "{staging:?}");
    d.child.kill().unwrap(); // SIGKILL
    d.child.wait().unwrap();
    drop(d);
    // Restart: the half-written capture is marked failed, never complete.
    let d = Daemon::start(dir.path(), "");
    let mut c = d.client();
    let list = c.send(json!({"cmd": "list"}));
    let caps = list["captures"].as_array().unwrap();
    assert_eq!(caps.len(), 1, "{list}");
    assert_eq!(caps[0]["status"], "failed");
    assert!(caps[0]["id"].as_str().unwrap().ends_with(".failed"));
    assert!(caps[0]["error"].as_str().unwrap().contains("interrupted"), "{list}");
    let left = names(&d);
    assert!(!left.iter().any(|n| n.starts_with(".staging-")), "{left:?}");
}

#[test]
fn fifty_concurrent_clients_during_a_capture() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), "");
    let (mut events, mut c) = subscribed(&d);
    let rss0 = d.rss_kib();
    let a = c.send(json!({"cmd": "capture", "stops": ["1/200", "1/30", "1/2"]}));
    let job = a["job"].as_str().unwrap().to_string();
    let t = Instant::now();
    let worst = std::thread::scope(|s| {
        let handles: Vec<_> = (0..50)
            .map(|k| {
                let d = &d;
                s.spawn(move || {
                    let mut cl = d.client();
                    let mut worst = Duration::ZERO;
                    if k % 5 == 0 {
                        assert_eq!(cl.send(json!({"cmd": "subscribe"}))["ok"], true);
                        return worst;
                    }
                    for i in 0..20 {
                        let q = Instant::now();
                        let cmd = if i % 2 == 0 { "status" } else { "list" };
                        assert_eq!(cl.send(json!({ "cmd": cmd }))["ok"], true);
                        worst = worst.max(q.elapsed());
                    }
                    worst
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).max().unwrap()
    });
    let requests_s = t.elapsed().as_secs_f64();
    let last = events.until_done(&job).pop().unwrap();
    assert_eq!(last["status"], "done", "{last}");
    let rss1 = d.rss_kib();
    println!(
        "load: 40 clients × 20 requests + 10 subscribers during a capture: worst reply {:.1} ms, \
         all answered in {requests_s:.2} s; RSS {rss0} → {rss1} KiB",
        worst.as_secs_f64() * 1e3
    );
    assert_eq!(c.send(json!({"cmd": "list"}))["captures"].as_array().unwrap().len(), 1);
    // Bounded: a capture and 800 requests do not grow the daemon past 512 MiB.
    assert!(rss1 < 512 * 1024, "{rss1} KiB");
}

#[test]
fn a_full_disk_fails_the_job_cleanly_and_the_daemon_serves_on() {
    let dir = tempfile::tempdir().unwrap();
    // 256 KiB: room for a frame or two of the bracket, not all of it.
    let d = Daemon::start_with(dir.path(), "", Under::Tmpfs(256));
    let (mut events, mut c) = subscribed(&d);
    let a = c.send(json!({"cmd": "capture", "stops": ["1/200", "1/100", "1/30", "1/2", "1", "2"]}));
    let last = events.until_done(a["job"].as_str().unwrap()).pop().unwrap();
    assert_eq!(last["status"], "failed", "{last}");
    let why = last["error"].as_str().unwrap().to_lowercase();
    assert!(
        why.contains("space") || why.contains("no room") || why.contains("os error 28"),
        "{last}"
    );
    assert_eq!(listed_complete(&mut c), 0);
    assert_eq!(c.send(json!({"cmd": "status"}))["state"], "idle");
}

#[test]
fn frame_drops_are_survived_and_a_stuck_exposure_fails_the_job() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), "[sim.faults]\ndrop_every = 4\n");
    let (mut events, mut c) = subscribed(&d);
    let a = c.send(json!({"cmd": "capture", "stops": ["1/200", "1/30", "1/2"]}));
    let last = events.until_done(a["job"].as_str().unwrap()).pop().unwrap();
    assert_eq!(last["status"], "done", "dropped frames are skipped: {last}");
    drop((events, c, d));
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), "[sim.faults]\nstuck_exposure_after_sets = 2\n");
    let (mut events, mut c) = subscribed(&d);
    let a = c.send(json!({"cmd": "capture", "stops": ["1/200", "1/30", "1/2"]}));
    let last = events.until_done(a["job"].as_str().unwrap()).pop().unwrap();
    assert_eq!(last["status"], "failed", "{last}");
    assert!(last["error"].as_str().unwrap().contains("stuck"), "{last}");
    assert_eq!(listed_complete(&mut c), 0);
}

#[test]
fn a_live_calibration_runs_as_a_job_on_the_capture_thread() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), "");
    let (mut events, mut c) = subscribed(&d);
    let bad = c.send(json!({"cmd": "calibrate", "board": "hexagon"}));
    assert!(bad["error"].as_str().unwrap().contains("unknown board"), "{bad}");
    let bad = c.send(json!({"cmd": "calibrate", "board": "chessboard:9x6:0.025", "views": 1}));
    assert!(bad["error"].as_str().unwrap().contains("4 to 200"), "{bad}");
    let a = c.send(json!({"cmd": "calibrate", "board": "chessboard:9x6:0.025", "views": 8}));
    let seen = events.until_done(a["job"].as_str().unwrap());
    let last = seen.last().unwrap();
    assert_eq!(last["status"], "done", "{last}");
    let result = &seen
        .iter()
        .find(|e| e["event"] == "calibration")
        .expect("a calibration event")["result"];
    // The simulator's lens: fx = fy = 275 px at 320 × 240.
    println!("live calibration through the daemon: {result}");
    let fx = result["fx"].as_f64().unwrap();
    assert!((fx / 275.0 - 1.0).abs() < 0.02, "{result}");
    assert!(Path::new(result["dir"].as_str().unwrap()).join("camera.yml").exists());
}

#[test]
fn sigterm_cancels_the_capture_cleanly_and_exits() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = Daemon::start(dir.path(), "");
    let _under_way = long_capture_under_way(&d, 0);
    let t = Instant::now();
    let pid = d.child.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    let status = d.child.wait().unwrap();
    println!(
        "SIGTERM mid-capture: exited {status} after {:.2} s",
        t.elapsed().as_secs_f64()
    );
    assert!(status.success(), "{status}");
    assert!(!d.socket.exists(), "the socket is removed");
    // The capture failed cleanly: renamed .failed, no staging left behind.
    let left = names(&d);
    assert!(left.iter().all(|n| !n.starts_with(".staging-")), "{left:?}");
    assert!(left.iter().any(|n| n.ends_with(".failed")), "{left:?}");
}

#[test]
fn a_lost_shutter_port_fails_the_job_and_the_next_one_reopens_it() {
    let dir = tempfile::tempdir().unwrap();
    // A simulated DSLR on a serial shutter whose port drops out once.
    let d = Daemon::start(
        dir.path(),
        "[sim]\nprofile = \"dslr\"\n[sim.faults]\nshutter_port_lost_after_writes = 3\n\
         [dslr]\nmode = \"bulb\"\n[bracket]\nstops = [\"1/2\", \"1\", \"2\"]\n",
    );
    let (mut events, mut c) = subscribed(&d);
    let a = c.send(json!({"cmd": "capture"}));
    let last = events.until_done(a["job"].as_str().unwrap()).pop().unwrap();
    assert_eq!(last["status"], "failed", "{last}");
    let why = last["error"].as_str().unwrap();
    assert!(
        why.contains("sim-shutter") && why.to_lowercase().contains("disconnect"),
        "{last}"
    );
    // The daemon recovers: the next job opens the port again and completes.
    let b = c.send(json!({"cmd": "capture"}));
    let last = events.until_done(b["job"].as_str().unwrap()).pop().unwrap();
    assert_eq!(last["status"], "done", "{last}");
    let list = c.send(json!({"cmd": "list"}));
    let statuses: Vec<&str> = list["captures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["status"].as_str().unwrap())
        .collect();
    assert_eq!(statuses.iter().filter(|s| **s == "complete").count(), 1, "{list}");
}

#[test]
fn the_renderer_feed_subscribes_to_the_daemons_new_illumination() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), "");
    let feed = lightprobe::render::live::subscribe(d.socket.clone(), None).unwrap();
    let mut c = d.client();
    let a = c.send(json!({"cmd": "capture", "stops": ["1/200", "1/30", "1/2"]}));
    assert_eq!(a["ok"], true);
    let ill = feed
        .recv_timeout(Duration::from_secs(60))
        .expect("the new capture's illumination");
    let list = c.send(json!({"cmd": "list"}));
    assert_eq!(list["captures"][0]["id"], ill.name.as_str(), "{list}");
    assert!(ill.diffuse.width > 0 && ill.diffuse.pixels.iter().flatten().all(|v| v.is_finite()));
    // No daemon: a clear error.
    let err = lightprobe::render::live::subscribe(dir.path().join("none.sock"), None).unwrap_err();
    assert!(err.to_string().contains("lightprobe serve"), "{err}");
}

/// A line the daemon wrote, parsed as `T`, which must write it back whole:
/// the same keys and values, and the same bytes but for the last digit of
/// a float (serde_json's default float parsing may be one ULP off).
fn same_json<T: serde::de::DeserializeOwned + serde::Serialize>(line: &str) -> T {
    let typed: T = serde_json::from_str(line).unwrap_or_else(|e| panic!("not in the protocol ({e}): {line:?}"));
    let raw: Value = serde_json::from_str(line).unwrap();
    assert_eq!(
        serde_json::to_value(&typed).unwrap(),
        raw,
        "the api's types write it back otherwise"
    );
    let again = proto::line(&typed).unwrap();
    let skeleton = |s: &str| s.split(|c: char| c.is_ascii_digit()).collect::<String>();
    assert_eq!(skeleton(&again), skeleton(line.trim_end()), "{again}\n{line}");
    typed
}

impl Client {
    /// Sends `request` and reads the reply through the api's type.
    fn typed(&mut self, request: Value) -> Reply {
        self.writer.write_all(format!("{request}\n").as_bytes()).unwrap();
        same_json(&self.next_line())
    }
    /// The next event, through the api's type.
    fn next_event(&mut self) -> Event {
        same_json(&self.next_line())
    }
    /// Typed events until the job's final one.
    fn typed_until_done(&mut self, job: &str) -> Vec<Event> {
        let mut seen = Vec::new();
        loop {
            let e = self.next_event();
            let last = matches!(&e, Event::Job(j) if j.id == job && j.status.is_final());
            seen.push(e);
            if last {
                return seen;
            }
        }
    }
}

#[test]
fn every_reply_echoes_the_requests_req_and_has_none_without_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), "");
    let mut events = d.client();
    let r = events.send(json!({"cmd": "subscribe", "req": "sub"}));
    assert_eq!(
        (r["subscribed"].as_bool(), &r["req"]),
        (Some(true), &json!("sub")),
        "{r}"
    );
    let mut c = d.client();
    // Capture and cancel: a short capture, then a long one cancelled while
    // it waits behind it (or runs).
    let a = c.send(json!({"cmd": "capture", "stops": ["1/200", "1/30", "1/2"], "req": "cap-1"}));
    assert_eq!((a["ok"].as_bool(), &a["req"]), (Some(true), &json!("cap-1")), "{a}");
    let b = c.send(json!({"cmd": "capture", "stops": ["1/200", "1/100", "1/30", "1/2", "1", "2"]}));
    assert!(b["job"].is_string() && b.get("req").is_none(), "{b}");
    let x = c.send(json!({"cmd": "cancel", "id": b["job"], "req": 7}));
    assert_eq!(
        (x["cancelled"].as_str(), &x["req"]),
        (b["job"].as_str(), &json!(7)),
        "{x}"
    );
    let x = c.send(json!({"cmd": "calibrate", "board": "chessboard:9x6:0.025", "views": 4, "req": [1]}));
    assert!(x["ok"] == false && x.get("req").is_none(), "an array is no req: {x}");
    let mut seen = events.until_done(a["job"].as_str().unwrap());
    assert_eq!(seen.last().unwrap()["status"], "done");
    // The capture thread takes the cancelled job while the first is processed.
    let b_cancelled = |seen: &[Value]| seen.iter().any(|e| e["id"] == b["job"] && e["status"] == "cancelled");
    if !b_cancelled(&seen) {
        seen.extend(events.until_done(b["job"].as_str().unwrap()));
    }
    assert!(b_cancelled(&seen), "{seen:?}");
    let name = c.send(json!({"cmd": "list"}))["captures"][0]["id"].clone();
    assert!(name.is_string(), "{name}");
    let reqs = [
        None,
        Some(json!("r-1")),
        Some(json!("")),
        Some(json!("ü \" \n")),
        Some(json!(0)),
        Some(json!(-3)),
        Some(json!(2.5)),
        Some(json!(u64::MAX)),
    ];
    for req in &reqs {
        let kinds = [
            (json!({"cmd": "status"}), true),
            (json!({"cmd": "list"}), true),
            (json!({"cmd": "get", "id": name}), true),
            (json!({"cmd": "get", "id": "capture-none"}), false),
            // Nothing runs.
            (json!({"cmd": "cancel"}), false),
            // A known command with a bad field, or a bad value.
            (json!({"cmd": "capture", "iso": 100}), false),
            (json!({"cmd": "capture", "stops": ["fast"]}), false),
            (json!({"cmd": "get"}), false),
            // An unknown command, and none.
            (json!({"cmd": "fly"}), false),
            (json!({}), false),
        ];
        for (mut request, ok) in kinds {
            if let Some(r) = req {
                request["req"] = r.clone();
            }
            let reply = c.send(request.clone());
            assert_eq!(reply["ok"], ok, "{request} → {reply}");
            assert_eq!(reply.get("req"), req.as_ref(), "{request} → {reply}");
        }
    }
    // Nothing to echo from a line that is no JSON object, or whose req is
    // neither a string nor a number.
    for raw in [&b"{not json"[..], br#"[{"req":1}]"#, br#"{"cmd":"status","req":true}"#] {
        let reply = c.send_raw(raw);
        assert!(reply["ok"] == false && reply.get("req").is_none(), "{reply}");
    }
    let typed = c.typed(json!({"cmd": "status", "req": 12}));
    assert_eq!(typed.req, Some(Req::from(12u64)));
    assert!(matches!(typed.answer, Answer::Status(_)), "{typed:?}");
}

#[test]
fn what_the_daemon_writes_parses_as_the_apis_replies_and_events() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), "");
    let mut events = d.client();
    let mut c = d.client();
    let r = events.typed(json!({"cmd": "subscribe"}));
    assert_eq!(r.answer, Answer::Subscribed { subscribed: true });
    match c.typed(json!({"cmd": "status"})).answer {
        Answer::Status(s) => {
            assert_eq!((s.running, s.queued.len(), s.done), (None, 0, 0));
            assert_eq!(s.version, env!("CARGO_PKG_VERSION"));
        }
        other => panic!("{other:?}"),
    }
    let job = match c
        .typed(json!({"cmd": "capture", "stops": ["1/200", "1/30", "1/2"]}))
        .answer
    {
        Answer::Queued { job, ahead: 0 } => job,
        other => panic!("{other:?}"),
    };
    let seen = events.typed_until_done(&job);
    let status = |s| {
        seen.iter()
            .any(|e| matches!(e, Event::Job(j) if j.id == job && j.status == s))
    };
    assert!(status(JobStatus::Queued) && status(JobStatus::Started), "{seen:?}");
    assert!(
        seen.iter().any(|e| matches!(
            e,
            Event::Job(JobEvent {
                status: JobStatus::Processing,
                capture: Some(_),
                ..
            })
        )),
        "{seen:?}"
    );
    let stops: Vec<usize> = seen
        .iter()
        .filter_map(|e| match e {
            Event::Progress {
                progress: Progress::Stop { stop, stops: 3, .. },
                ..
            } => Some(*stop),
            _ => None,
        })
        .collect();
    assert_eq!(stops, [0, 1, 2], "{seen:?}");
    let Some(Event::Illumination { capture, diffuse, .. }) =
        seen.iter().find(|e| matches!(e, Event::Illumination { .. }))
    else {
        panic!("no illumination: {seen:?}")
    };
    assert!(diffuse.exists(), "{diffuse:?}");
    match seen.last() {
        Some(Event::Job(JobEvent {
            status: JobStatus::Done,
            capture: Some(done),
            ..
        })) => assert_eq!(done, capture),
        other => panic!("{other:?}"),
    }
    match c.typed(json!({"cmd": "list"})).answer {
        Answer::List { captures } => {
            assert_eq!(captures.len(), 1, "{captures:?}");
            let e = &captures[0];
            assert_eq!(
                (&e.id, e.status, e.error.as_deref()),
                (capture, CaptureState::Complete, None)
            );
            assert!(e.frames > Some(0) && e.created_utc.is_some(), "{e:?}");
        }
        other => panic!("{other:?}"),
    }
    match c.typed(json!({"cmd": "get", "id": capture})).answer {
        Answer::Get {
            capture: got, manifest, ..
        } => {
            assert_eq!(&got, capture);
            assert_eq!(manifest["status"], "complete");
        }
        other => panic!("{other:?}"),
    }
    // A long capture: the status shows its progress, then it is cancelled.
    let long = json!({"cmd": "capture", "stops": ["1/200", "1/100", "1/30", "1/2", "1", "2"]});
    let Answer::Queued { job, .. } = c.typed(long).answer else {
        panic!("not queued")
    };
    while !matches!(events.next_event(), Event::Progress { id, .. } if id == job) {}
    match c.typed(json!({"cmd": "status"})).answer {
        Answer::Status(s) => {
            let running = s.running.expect("a running job");
            assert_eq!(running.id, job);
            assert!(matches!(running.progress, Some(Event::Progress { .. })), "{running:?}");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(
        c.typed(json!({"cmd": "cancel", "id": job, "req": "x"})),
        Reply::to(Some(Req::from("x")), Answer::Cancelled { cancelled: job.clone() })
    );
    match events.typed_until_done(&job).pop() {
        Some(Event::Job(JobEvent {
            status: JobStatus::Cancelled,
            error: Some(_),
            ..
        })) => {}
        other => panic!("{other:?}"),
    }
    let refused = c.typed(json!({"cmd": "cancel"}));
    assert!(
        !refused.ok() && matches!(refused.answer, Answer::Error { .. }),
        "{refused:?}"
    );
}

#[test]
fn ctl_sends_typed_requests_and_reads_typed_replies() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), "");
    let ctl = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_lightprobe"))
            .args(["ctl", "--socket"])
            .arg(&d.socket)
            .args(args)
            .output()
            .unwrap();
        let lines: Vec<String> = String::from_utf8_lossy(&o.stdout).lines().map(str::to_string).collect();
        (
            o.status.success(),
            lines,
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let reply = |line: &str| serde_json::from_str::<Reply>(line).unwrap_or_else(|e| panic!("{e}: {line}"));
    let (ok, out, err) = ctl(&["status", "--json"]);
    assert!(
        ok && matches!(reply(&out[0]).answer, Answer::Status(_)),
        "{out:?} {err}"
    );
    // For people: a few lines, the state first.
    let (ok, out, err) = ctl(&["status"]);
    assert!(
        ok && out[0].starts_with("lightprobe ") && out[0].ends_with(": idle"),
        "{out:?} {err}"
    );
    assert!(out.iter().any(|l| l == "queued   none"), "{out:?}");
    assert!(out.iter().any(|l| l.starts_with("since start: 0 done")), "{out:?}");
    let (ok, out, err) = ctl(&["capture", "--stops", "1/200,1/30,1/2", "--wait"]);
    assert!(ok, "{out:?} {err}");
    let Answer::Queued { job, .. } = reply(&out[0]).answer else {
        panic!("{out:?}")
    };
    let printed: Vec<Event> = out[1..].iter().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert!(
        printed.iter().any(|e| matches!(e, Event::Illumination { .. })),
        "{out:?}"
    );
    assert!(
        printed.iter().all(|e| e.job_id().is_none_or(|id| id == job)),
        "only its own job's events: {out:?}"
    );
    assert!(
        matches!(printed.last(), Some(Event::Job(j)) if j.status == JobStatus::Done),
        "{out:?}"
    );
    let (ok, out, _) = ctl(&["raw", r#"{"cmd": "list", "req": "from-ctl"}"#]);
    let listed = reply(&out[0]);
    assert!(ok && listed.req == Some(Req::from("from-ctl")), "{out:?}");
    assert!(
        matches!(&listed.answer, Answer::List { captures } if captures.len() == 1),
        "{out:?}"
    );
    let (ok, out, _) = ctl(&["subscribe", "--count", "0"]);
    assert!(
        ok && reply(&out[0]).answer == Answer::Subscribed { subscribed: true },
        "{out:?}"
    );
    // Delete: asked first (no terminal here: refused, nothing deleted),
    // refused for a name list does not show, then done with --yes.
    let Answer::List { captures } = listed.answer else {
        unreachable!()
    };
    let id = captures[0].id.clone();
    // The captures folder's room, against a brute-force count of its bytes.
    let (_, out, _) = ctl(&["status", "--json"]);
    let Answer::Status(st) = reply(&out[0]).answer else {
        panic!("{out:?}")
    };
    let disk = st.disk.clone().unwrap_or_else(|| panic!("no disk in {st:?}"));
    let on_disk: u64 = crate::common::files_under(&d.caps.join(&id))
        .iter()
        .map(|f| std::fs::metadata(f).unwrap().len())
        .sum();
    assert_eq!((disk.captures, disk.capture_bytes), (1, Some(on_disk)), "{disk:?}");
    assert!(
        disk.free_bytes > 0 && disk.fit == Some(disk.free_bytes / on_disk),
        "{disk:?}"
    );
    let (_, out, _) = ctl(&["status"]);
    assert!(
        out.iter()
            .any(|l| l.starts_with("disk ") && l.contains("1 capture so far")),
        "{out:?}"
    );
    let (ok, _, err) = ctl(&["delete", &id]);
    assert!(!ok && err.contains("--yes"), "{err}");
    assert!(d.caps.join(&id).is_dir(), "not deleted without a yes");
    for bad in ["../caps", "capture-none", ".journal"] {
        let (ok, out, _) = ctl(&["delete", bad, "--yes"]);
        assert!(!ok && !reply(&out[0]).ok(), "{bad}: {out:?}");
    }
    let (ok, out, err) = ctl(&["delete", &id, "--yes"]);
    assert!(
        ok && reply(&out[0]).answer == Answer::Deleted { deleted: id.clone() },
        "{out:?} {err}"
    );
    assert!(!d.caps.join(&id).exists() && names(&d).is_empty(), "{:?}", names(&d));
    // Refusals: a reply with "ok": false, and a non-zero exit.
    for args in [
        &["get", "capture-none"][..],
        &["cancel"],
        &["cancel", "job-99"],
        &["raw", "{not json"],
    ] {
        let (ok, out, err) = ctl(args);
        assert!(!ok && !reply(&out[0]).ok(), "{args:?}: {out:?} {err}");
    }
}
