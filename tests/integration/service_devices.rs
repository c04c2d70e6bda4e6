//! The daemon's USB watch end to end, with the simulated camera's USB
//! faults: an unplug that is plugged back in (the job is retried), a hang
//! that a port reset clears, and a camera that stays away.

use serde_json::{json, Value};

use super::service::{listed_complete, names, subscribed, Client, Daemon, Under};

const LONG: [&str; 4] = ["1/200", "1/100", "1/30", "1/2"];

/// Runs a capture and returns its events up to the final one.
fn capture(c: &mut Client, events: &mut Client) -> Vec<Value> {
    let a = c.send(json!({"cmd": "capture", "stops": LONG}));
    events.until_done(a["job"].as_str().unwrap())
}

/// `event:state` (or `event:status`) of each event, in order.
fn trail(events: &[Value]) -> Vec<String> {
    let kind = |e: &Value| {
        ["state", "status"]
            .iter()
            .find_map(|k| e[*k].as_str())
            .map(str::to_string)
    };
    let hits = events.iter().filter(|e| e["event"] == "device" || e["event"] == "job");
    hits.map(|e| format!("{}:{}", e["event"].as_str().unwrap(), kind(e).unwrap_or_default()))
        .collect()
}

fn complete(d: &Daemon, c: &mut Client) -> usize {
    let n = listed_complete(c);
    // Every folder that is not complete is a failed attempt, never a half capture.
    let failed = names(d).iter().filter(|n| n.ends_with(".failed")).count();
    assert_eq!(n + failed, names(d).len(), "{:?}", names(d));
    n
}

#[test]
fn an_unplug_in_mid_bracket_is_seen_and_the_job_is_retried_once_the_camera_is_back() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(
        dir.path(),
        "usb_poll_ms = 20\n[sim.faults]\ndisconnect_after_frames = 25\nreplug_after_ms = 700\n",
    );
    let (mut events, mut c) = subscribed(&d);
    let seen = capture(&mut c, &mut events);
    let t = trail(&seen);
    let at = |s: &str| {
        t.iter()
            .position(|x| x == s)
            .unwrap_or_else(|| panic!("no {s} in {t:?}"))
    };
    assert!(at("job:started") < at("device:removed"), "{t:?}");
    assert!(
        at("device:removed") < at("job:retrying") && at("job:retrying") < at("device:arrived"),
        "{t:?}"
    );
    let last = seen.last().unwrap();
    assert_eq!(last["status"], "done", "{t:?} {last}");
    assert_eq!(complete(&d, &mut c), 1);
    let st = c.send(json!({"cmd": "status"}));
    let cam = &st["camera"];
    assert_eq!(
        (cam["usb"].as_str(), cam["present"].as_bool()),
        (Some("1209:0001"), Some(true)),
        "{st}"
    );
    assert_eq!(
        (cam["removals"].as_u64(), cam["arrivals"].as_u64()),
        (Some(1), Some(2)),
        "{st}"
    );
}

#[test]
fn a_hung_camera_is_reset_through_its_usb_port_and_the_job_completes() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(
        dir.path(),
        "usb_poll_ms = 20\n[sim.faults]\nhang_after_frames = 25\nhang_timeout_ms = 200\n",
    );
    let (mut events, mut c) = subscribed(&d);
    let seen = capture(&mut c, &mut events);
    let t = trail(&seen);
    let retry = seen.iter().find(|e| e["status"] == "retrying").expect("a retry");
    let reason = retry["reason"].as_str().unwrap();
    assert!(
        reason.contains("sent no frame") && reason.contains("resetting"),
        "{reason}"
    );
    let at = |s: &str| {
        t.iter()
            .position(|x| x == s)
            .unwrap_or_else(|| panic!("no {s} in {t:?}"))
    };
    assert!(
        at("job:retrying") < at("device:reset") && at("device:reset") < at("device:arrived"),
        "{t:?}"
    );
    assert_eq!(seen.last().unwrap()["status"], "done", "{t:?}");
    assert_eq!(complete(&d, &mut c), 1);
    let cam = c.send(json!({"cmd": "status"}))["camera"].clone();
    assert_eq!(
        (cam["resets"].as_u64(), cam["present"].as_bool()),
        (Some(1), Some(true)),
        "{cam}"
    );
}

#[test]
fn a_camera_that_stays_unplugged_fails_jobs_naming_the_wait_and_the_daemon_serves_on() {
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(
        dir.path(),
        "usb_poll_ms = 20\nreconnect_wait_s = 0.5\n[sim.faults]\ndisconnect_after_frames = 25\nreplug_after_ms = 600000\n",
    );
    let (mut events, mut c) = subscribed(&d);
    let seen = capture(&mut c, &mut events);
    let last = seen.last().unwrap();
    assert_eq!(last["status"], "failed", "{last}");
    let why = last["error"].as_str().unwrap();
    assert!(
        why.contains("reconnect_wait_s") && why.contains("plug it back in"),
        "{why}"
    );
    // The next job waits for the camera, then fails the same way.
    let seen = capture(&mut c, &mut events);
    let t = trail(&seen);
    assert_eq!(t, ["job:queued", "job:started", "job:waiting", "job:failed"], "{t:?}");
    assert_eq!(complete(&d, &mut c), 0);
    let st = c.send(json!({"cmd": "status"}));
    assert_eq!(
        (st["state"].as_str(), st["camera"]["present"].as_bool()),
        (Some("idle"), Some(false)),
        "{st}"
    );
}

/// `lightprobe devices --json` under umockdev with a device description.
fn devices_under(file: &str) -> Value {
    let root = env!("CARGO_MANIFEST_DIR");
    let o = std::process::Command::new(format!("{root}/tools/mock-run"))
        .arg(format!("{root}/tests/data/udev/{file}"))
        .args(["--", env!("CARGO_BIN_EXE_lightprobe"), "devices", "--json"])
        .output()
        .expect("tools/mock-run runs (umockdev and unshare: tools/setup)");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{text}{}", String::from_utf8_lossy(&o.stderr));
    let line = text
        .lines()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("{text}"));
    serde_json::from_str(line).unwrap()
}

#[test]
fn libusb_and_sysfs_find_the_mocked_webcam_and_serial_cable() {
    // The C920's description: sysfs maps its V4L2 node to the USB device,
    // and libusb (rusb) lists the same device on the bus.
    let v = devices_under("c920.umockdev");
    assert_eq!(
        v["v4l2"],
        json!([{"node": "/dev/video0", "usb": "046d:082d", "bus": 1, "address": 2}]),
        "{v}"
    );
    assert_eq!(v["usb_bus"], json!(["046d:082d (bus 1 address 2)"]), "{v}");
    // The FTDI cable: on the bus, no V4L2 node.
    let v = devices_under("ftdi-shutter.umockdev");
    assert_eq!(v["v4l2"], json!([]), "{v}");
    let bus = v["usb_bus"].as_array().unwrap();
    assert!(bus.iter().any(|d| d.as_str().unwrap().starts_with("0403:6001")), "{v}");
}

#[test]
fn the_daemon_watches_a_real_v4l2_cameras_usb_device_found_through_sysfs() {
    // Under umockdev the daemon's `camera_usb = auto` reads the webcam's
    // VID:PID from sysfs and watches it through libusb; the mocked node is
    // no V4L2 device, so a capture fails naming the call, and the daemon
    // serves on.
    let dir = tempfile::tempdir().unwrap();
    let extra =
        "usb_poll_ms = 50\nreconnect_wait_s = 0.5\n[camera]\nbackend = \"v4l2\"\n[v4l2]\ndevice = \"/dev/video0\"\n";
    let d = Daemon::start_with(dir.path(), extra, Under::Mock("c920.umockdev"));
    let (mut events, mut c) = subscribed(&d);
    let cam = c.send(json!({"cmd": "status"}))["camera"].clone();
    assert_eq!(cam["usb"], "046d:082d", "{cam}");
    assert_eq!(cam["device"], "046d:082d (bus 1 address 2)", "{cam}");
    let seen = capture(&mut c, &mut events);
    let last = seen.last().unwrap();
    assert_eq!(last["status"], "failed", "{last}");
    assert!(last["error"].as_str().unwrap().contains("/dev/video0"), "{last}");
    assert_eq!(c.send(json!({"cmd": "status"}))["state"], "idle");
}
