//! `lightprobe serve` with `sim-uvc` as its camera, on the real USB stack:
//! a camera unplugged in mid-bracket (a clear failed job, nothing that looks
//! complete; plugged back in, the next job succeeds) and a camera that stops
//! sending frames (the daemon resets its USB port through libusb, the kernel
//! re-enumerates it, uvcvideo makes a new node, the job completes).

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use super::server::{bin, record_lines, Server, CONFIG};

/// A running daemon.
struct Daemon {
    child: Child,
    socket: PathBuf,
    caps: PathBuf,
}

impl Daemon {
    /// `serve` on `configs/sim-uvc.toml` plus `service`, in `dir`.
    fn start(dir: &Path, service: &str) -> Daemon {
        let cfg = dir.join("serve.toml");
        let text = format!(
            "{CONFIG}\n[output]\ndir = \"caps\"\n[service]\nsocket = \"api.sock\"\nusb_poll_ms = 50\n{service}"
        );
        std::fs::write(&cfg, text).unwrap();
        let child = Command::new(bin())
            .args(["serve", "--config"])
            .arg(&cfg)
            .stdout(Stdio::null())
            .spawn()
            .expect("start lightprobe serve");
        let d = Daemon {
            child,
            socket: dir.join("api.sock"),
            caps: dir.join("caps"),
        };
        let t = Instant::now();
        while UnixStream::connect(&d.socket).is_err() {
            assert!(
                t.elapsed() < Duration::from_secs(60),
                "the daemon did not start listening"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        d
    }

    fn client(&self) -> Client {
        let s = UnixStream::connect(&self.socket).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(240))).unwrap();
        Client {
            reader: BufReader::new(s.try_clone().unwrap()),
            writer: s,
        }
    }

    /// The captures folder's entries.
    fn names(&self) -> Vec<String> {
        let mut n: Vec<String> = std::fs::read_dir(&self.caps)
            .map(|d| {
                d.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        n.sort();
        n
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

struct Client {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
}

impl Client {
    fn send(&mut self, v: Value) -> Value {
        writeln!(self.writer, "{v}").unwrap();
        self.next()
    }
    fn next(&mut self) -> Value {
        let mut line = String::new();
        self.reader.read_line(&mut line).expect("a line from the daemon");
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line:?}"))
    }
    /// The events until the job's final one.
    fn until_done(&mut self, job: &str) -> Vec<Value> {
        let mut seen = Vec::new();
        loop {
            let e = self.next();
            println!("event: {e}");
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

/// A short bracket: one stop per decade, the last one stacked.
const STOPS: [&str; 3] = ["1/200", "1/30", "1/2"];

fn capture(c: &mut Client, events: &mut Client) -> Vec<Value> {
    let a = c.send(json!({"cmd": "capture", "stops": STOPS}));
    let job = a["job"].as_str().unwrap_or_else(|| panic!("{a}")).to_string();
    events.until_done(&job)
}

fn subscribed(d: &Daemon) -> (Client, Client) {
    let mut events = d.client();
    events.send(json!({"cmd": "subscribe"}));
    (events, d.client())
}

/// The kinds of `device` and `job` events, as `event:state`.
fn trail(events: &[Value]) -> Vec<String> {
    events
        .iter()
        .filter(|e| e["event"] == "device" || e["event"] == "job")
        .map(|e| {
            let kind = e["state"].as_str().or(e["status"].as_str()).unwrap_or_default();
            format!("{}:{kind}", e["event"].as_str().unwrap_or_default())
        })
        .collect()
}

/// The server's device events (not frames or control writes), in order.
fn device_events(s: &Server) -> Vec<String> {
    record_lines(&s.record)
        .iter()
        .filter_map(|e| e["event"].as_str().map(str::to_string))
        .filter(|k| k != "frame" && k != "control")
        .collect()
}

/// One daemon, two faults (one job's processing: it is the slow part in an
/// emulated VM): the camera is unplugged after 4 frames (the job fails
/// cleanly), plugged back in, and hangs after 4 more frames in the next job
/// (the daemon resets its USB port and the job completes).
pub fn unplugged_then_hung() {
    let s = Server::start("faults", &["--detach-after-frames", "4", "--hang-after-frames", "8"]);
    let d = Daemon::start(&s.dir, "reconnect_wait_s = 1.0\nhung_camera_s = 1.5\n");
    let (mut events, mut c) = subscribed(&d);

    // Unplugged in mid-bracket.
    let first = capture(&mut c, &mut events);
    let t = trail(&first);
    println!("first job: {t:?}");
    assert_eq!(s.line(Duration::from_secs(30)).as_deref(), Some("unplugged"));
    let last = first.last().unwrap();
    assert_eq!(last["status"], "failed", "{t:?} {last}");
    let why = last["error"].as_str().unwrap_or_default();
    assert!(
        why.contains("reconnect_wait_s") && why.contains("plug it back in"),
        "{why}"
    );
    assert!(
        t.contains(&"device:removed".to_string()),
        "the USB watch saw it go: {t:?}"
    );
    // Nothing looks complete: the attempt is a `.failed` folder.
    let names = d.names();
    assert!(
        !names.is_empty() && names.iter().all(|n| n.ends_with(".failed")),
        "{names:?}"
    );

    // Plugged back in (SIGUSR1): the next job runs on the new node, the
    // camera hangs in it, the daemon resets the port and the job completes.
    s.signal("USR1");
    println!("plugged back in as {}", s.next_node().display());
    let second = capture(&mut c, &mut events);
    let t = trail(&second);
    println!("second job: {t:?}");
    let retry = second
        .iter()
        .find(|e| e["status"] == "retrying")
        .unwrap_or_else(|| panic!("no retry: {t:?}"));
    let reason = retry["reason"].as_str().unwrap_or_default();
    assert!(
        reason.contains("sent no frame") && reason.contains("resetting"),
        "{reason}"
    );
    assert!(t.contains(&"device:reset".to_string()), "{t:?}");
    assert_eq!(second.last().unwrap()["status"], "done", "{t:?}");
    let names = d.names();
    assert_eq!(names.iter().filter(|n| !n.ends_with(".failed")).count(), 1, "{names:?}");
    let st = c.send(json!({"cmd": "status"}));
    assert_eq!(st["camera"]["resets"].as_u64(), Some(1), "{st}");

    // The server saw it all on the wire: the detach, the attach, the hang
    // and the host enumerating the device anew after the reset.
    let kinds = device_events(&s);
    println!("server events: {kinds:?}");
    let at = |k: &str, from: usize| kinds[from..].iter().position(|x| x == k).map(|i| i + from);
    let detach = at("detach", 0).expect("detach");
    let attach = at("attach", detach).expect("attach after the detach");
    let hang = at("hang", attach).expect("the hang after the re-plug");
    assert!(at("usb_reset", hang).is_some(), "{kinds:?}");
}
