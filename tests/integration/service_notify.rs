//! The daemon as systemd sees it: a config error exits 78 (`EX_CONFIG`, the
//! unit's `RestartPreventExitStatus=`), the sd_notify datagrams (READY,
//! STATUS lines, WATCHDOG pings, STOPPING) on a notify socket the test
//! binds, as a capture runs on the simulated camera, and a journal with no
//! colour codes.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixDatagram, UnixStream};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_lightprobe");

/// `lightprobe serve --config cfg`: its exit status and stderr.
fn serve_once(cfg: &Path) -> (std::process::ExitStatus, String) {
    let o = Command::new(BIN).args(["serve", "--config"]).arg(cfg).output().unwrap();
    (o.status, String::from_utf8_lossy(&o.stderr).into_owned())
}

#[test]
fn a_config_error_exits_78_naming_the_key_and_other_failures_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    for (text, key) in [
        ("[service]\nsokcet = \"x\"\n".to_string(), "sokcet"),
        (
            crate::common::small_config_text("[service]\nqueue = 0\n"),
            "service.queue",
        ),
        (
            crate::common::small_config_text("[service]\ncamera_usb = \"webcam\"\n"),
            "service.camera_usb",
        ),
    ] {
        std::fs::write(&cfg, &text).unwrap();
        let (status, err) = serve_once(&cfg);
        assert_eq!(status.code(), Some(78), "{key}: {status} {err}");
        assert!(err.contains(key), "{err}");
    }
    let (status, err) = serve_once(&dir.path().join("no-such.toml"));
    assert_eq!(status.code(), Some(78), "a missing config: {err}");
    // Not a config error: a socket that cannot be bound exits 1 (systemd
    // may restart it: the folder can appear).
    let ok =
        crate::common::small_config_text("[service]\nsocket = \"/proc/no/such/api.sock\"\n[output]\ndir = \"caps\"\n");
    std::fs::write(&cfg, ok).unwrap();
    let (status, err) = serve_once(&cfg);
    assert_eq!(status.code(), Some(1), "{err}");
}

/// One datagram the daemon sent, and when it came.
type Heard = Arc<Mutex<Vec<(Instant, String)>>>;

fn listen(sock: &Path) -> Heard {
    let rx = UnixDatagram::bind(sock).unwrap();
    let heard: Heard = Arc::default();
    let h = heard.clone();
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 4096];
        while let Ok(n) = rx.recv(&mut buf) {
            let msg = String::from_utf8_lossy(&buf[..n]).into_owned();
            h.lock().unwrap().push((Instant::now(), msg));
        }
    });
    heard
}

fn line(reader: &mut BufReader<UnixStream>) -> serde_json::Value {
    let mut l = String::new();
    reader.read_line(&mut l).unwrap();
    serde_json::from_str(&l).unwrap_or_else(|e| panic!("{e}: {l:?}"))
}

#[test]
fn systemd_hears_ready_status_lines_and_watchdog_pings_through_a_capture() {
    let dir = tempfile::tempdir().unwrap();
    let heard = listen(&dir.path().join("notify.sock"));
    let cfg = dir.path().join("lightprobe.toml");
    let text = crate::common::small_config_text("[output]\ndir = \"caps\"\n[service]\nsocket = \"api.sock\"\n");
    std::fs::write(&cfg, text).unwrap();
    // As systemd starts it: NOTIFY_SOCKET, and WATCHDOG_USEC with
    // WATCHDOG_PID = the daemon's own pid (the shell execs into it).
    // 200 ms: a ping every 100 ms.
    let mut child = Command::new("sh")
        .args(["-c", "WATCHDOG_PID=$$ exec \"$@\"", "sh", BIN, "serve", "--config"])
        .arg(&cfg)
        .env("NOTIFY_SOCKET", dir.path().join("notify.sock"))
        .env("WATCHDOG_USEC", "200000")
        .env_remove("RUST_LOG")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let socket = dir.path().join("api.sock");
    let t = Instant::now();
    let events = loop {
        if let Ok(s) = UnixStream::connect(&socket) {
            break s;
        }
        assert!(t.elapsed() < Duration::from_secs(20), "the daemon did not listen");
        std::thread::sleep(Duration::from_millis(20));
    };
    events.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let mut ev = BufReader::new(events.try_clone().unwrap());
    writeln!(&events, r#"{{"cmd":"subscribe"}}"#).unwrap();
    assert_eq!(line(&mut ev)["ok"], true);
    let client = UnixStream::connect(&socket).unwrap();
    writeln!(&client, r#"{{"cmd":"capture","stops":["1/200","1/30","1/2"]}}"#).unwrap();
    let reply = line(&mut BufReader::new(client.try_clone().unwrap()));
    assert_eq!(reply["job"], "job-1", "{reply}");
    let capture_start = Instant::now();
    loop {
        let e = line(&mut ev);
        if e["event"] == "job" && e["id"] == "job-1" && e["status"] == "done" {
            break;
        }
        assert!(e["status"] != "failed", "{e}");
    }
    let capture_end = Instant::now();
    std::thread::sleep(Duration::from_millis(400));
    let pid = child.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    let mut stderr = Vec::new();
    child.stderr.take().unwrap().read_to_end(&mut stderr).unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "{status}");
    std::thread::sleep(Duration::from_millis(100));
    let heard = heard.lock().unwrap().clone();

    // READY first, with the idle status.
    let first = &heard.first().expect("no datagram at all").1;
    assert!(
        first.contains("READY=1\n") && first.contains("STATUS=idle\n"),
        "{first:?}"
    );
    // The status lines, in order, each sent once when it changes.
    let statuses: Vec<&str> = heard
        .iter()
        .flat_map(|(_, m)| m.lines())
        .filter_map(|l| l.strip_prefix("STATUS="))
        .collect();
    println!("STATUS lines: {statuses:?}");
    let want = [
        "idle",
        "capturing job-1 stop 1/3",
        "capturing job-1 stop 2/3",
        "capturing job-1 stop 3/3",
        "processing job-1",
        "idle",
        "stopping",
    ];
    let mut at = statuses.iter();
    for w in want {
        assert!(at.any(|s| *s == w), "{w:?} missing or out of order in {statuses:?}");
    }
    assert!(statuses.windows(2).all(|p| p[0] != p[1]), "repeated: {statuses:?}");
    let stopping: Vec<&String> = heard
        .iter()
        .map(|(_, m)| m)
        .filter(|m| m.contains("STOPPING=1"))
        .collect();
    assert!(
        stopping.len() == 1 && stopping[0].contains("STATUS=stopping"),
        "{stopping:?}"
    );
    // WATCHDOG=1 about every 100 ms, through the capture too.
    let pings: Vec<Instant> = heard
        .iter()
        .filter(|(_, m)| m.contains("WATCHDOG=1"))
        .map(|(t, _)| *t)
        .collect();
    let during = pings
        .iter()
        .filter(|t| **t >= capture_start && **t <= capture_end)
        .count();
    let gap = pings.windows(2).map(|p| p[1] - p[0]).max().unwrap_or_default();
    let span = capture_end - capture_start;
    println!(
        "{} pings; {during} during the {:.2} s capture; longest gap {:.0} ms",
        pings.len(),
        span.as_secs_f64(),
        gap.as_secs_f64() * 1e3
    );
    assert!(
        during as f64 >= span.as_secs_f64() / 0.1 * 0.5,
        "{during} pings in {span:?}"
    );
    assert!(gap < Duration::from_millis(500), "{gap:?}");
    // The journal (stderr, a pipe here) has the log, and no colour codes.
    let log = String::from_utf8_lossy(&stderr);
    assert!(log.contains("serving"), "{log}");
    assert!(!stderr.contains(&0x1b), "ESC in the log: {log:?}");
}
