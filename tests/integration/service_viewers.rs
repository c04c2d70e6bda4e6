//! Many viewers of one capture: 20 plain event-stream clients, the page in
//! a browser, and one client that stops reading. Every reader gets the same
//! events in the same order; the capture's frames are those of the same
//! capture with nobody watching; the stalled client is dropped (once its
//! socket buffers and 256-event queue are full, and its connection
//! closed) without holding anything back; the daemon's memory grows by less than 50 MB. No timing is
//! asserted.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::os::fd::AsRawFd;
use std::sync::mpsc::Receiver;
use std::time::Duration;

use serde_json::{json, Value};

use super::service::Daemon;
use super::service_http::{daemon_with, event_stream, Api};
use super::service_page::log_in;
use super::webdriver::Browser;

const STOPS: [&str; 3] = ["1/200", "1/30", "1/2"];

/// A stream's events from now until `job` is done, in order (its own and
/// every other event in between).
fn until_done(rx: &Receiver<Value>, job: &str) -> Vec<Value> {
    let mut seen = Vec::new();
    loop {
        let e = rx.recv_timeout(Duration::from_secs(180)).expect("the job's events");
        let last = e["event"] == "job" && e["id"] == job && e["status"] == "done";
        assert!(
            !(e["event"] == "job" && e["id"] == job && e["status"] == "failed"),
            "{e}"
        );
        seen.push(e);
        if last {
            return seen;
        }
    }
}

/// Queues the three-stop capture and returns (job, capture) once done.
fn capture(api: &Api, rx: &Receiver<Value>) -> (String, String) {
    let (_, reply) = api.call(json!({"cmd": "capture", "stops": STOPS}));
    let job = reply["job"].as_str().expect("queued").to_string();
    let done = until_done(rx, &job);
    let capture = done.last().unwrap()["capture"].as_str().unwrap().to_string();
    (job, capture)
}

/// An event-stream client that never reads, its receive buffer as small as
/// the kernel allows.
fn stalled(api: &Api) -> TcpStream {
    let mut s = TcpStream::connect(("127.0.0.1", api.port)).unwrap();
    nix::sys::socket::setsockopt(s.as_raw_fd(), nix::sys::socket::sockopt::RcvBuf, &1024).unwrap();
    write!(
        s,
        "GET /api/events HTTP/1.1\r\nHost: 127.0.0.1:{}\r\nAuthorization: {}\r\n\r\n",
        api.port,
        api.bearer()
    )
    .unwrap();
    s
}

fn subscribers(api: &Api) -> u64 {
    api.status()["subscribers"].as_u64().unwrap()
}

/// Waits until the daemon counts `n` subscribers.
fn wait_subscribers(api: &Api, n: u64) {
    for _ in 0..300 {
        if subscribers(api) == n {
            return;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("the daemon counts {} subscribers, not {n}", subscribers(api));
}

/// (stop, stack index, exposure, gain, settle attempts, mean code) of each
/// frame of a capture.
fn frames(d: &Daemon, capture: &str) -> Vec<(u64, u64, f64, f64, u64, f64)> {
    let dir = d.caps.join(capture);
    let m: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap();
    m["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let img = lightprobe::io::png::read_png(&dir.join(f["file"].as_str().unwrap())).unwrap();
            let mean = img.pixels.iter().map(|&v| v as f64).sum::<f64>() / img.pixels.len() as f64;
            (
                f["stop"].as_u64().unwrap(),
                f["stack_index"].as_u64().unwrap(),
                f["exposure_s"].as_f64().unwrap(),
                f["gain"].as_f64().unwrap(),
                f["settle_attempts"].as_u64().unwrap(),
                mean,
            )
        })
        .collect()
}

#[test]
fn twenty_streams_and_a_browser_watch_one_capture_and_a_stalled_client_is_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let (d, api) = daemon_with(dir.path(), "queue = 1000\n");
    // The same capture with nobody watching but the test.
    let own = event_stream(&api);
    let (_, reference) = capture(&api, &own);
    let rss_before = d.rss_kib();

    let streams: Vec<Receiver<Value>> = (0..20).map(|_| event_stream(&api)).collect();
    let mut stuck = stalled(&api);
    let mut b = Browser::start();
    log_in(&mut b, &api);
    b.click("#tab-capture");
    // Ours, the twenty, the stalled one and the page's.
    wait_subscribers(&api, 23);
    let _ = b.console(); // the log in's own requests are not this test's

    let (job, watched) = capture(&api, &own);
    let seen: Vec<Vec<Value>> = streams.iter().map(|rx| until_done(rx, &job)).collect();
    for (i, s) in seen.iter().enumerate() {
        assert_eq!(s, &seen[0], "client {i} saw other events");
    }
    let statuses: Vec<&str> = seen[0]
        .iter()
        .filter(|e| e["event"] == "job" && e["id"] == job.as_str())
        .map(|e| e["status"].as_str().unwrap())
        .collect();
    assert_eq!(statuses, ["queued", "started", "processing", "done"]);
    let landed = seen[0].iter().filter(|e| e["landed"] == true).count();
    assert_eq!(landed, STOPS.len());
    b.wait_for(
        "the page's progress at done",
        "return document.querySelectorAll('#progress .stop.landed').length === 3
           && /done/i.test(document.getElementById('job-state').textContent)",
        Duration::from_secs(60),
    );
    let errors: Vec<Value> = b.console().into_iter().filter(|e| e["level"] == "SEVERE").collect();
    assert!(errors.is_empty(), "console errors: {errors:#?}");
    drop(b);

    // The frames are the unwatched capture's: the same stops, exposures,
    // gains and settling, and the same picture (means within 1 %: the
    // sensor's noise differs frame to frame).
    let (a, w) = (frames(&d, &reference), frames(&d, &watched));
    assert_eq!(a.len(), w.len());
    for (x, y) in a.iter().zip(&w) {
        assert_eq!((x.0, x.1, x.2, x.3, x.4), (y.0, y.1, y.2, y.3, y.4));
        assert!((x.5 - y.5).abs() <= 0.01 * x.5.max(1.0), "means {} and {}", x.5, y.5);
    }

    // Events until the stalled client's buffers and queue are full: jobs
    // queued and cancelled (2 events each), in rounds of 1000, each in
    // batches of 100 that the readers take before the next (a reader 256
    // events behind is dropped too: the flood must not outrun them on a
    // loaded machine).
    let mut c = d.client();
    let mut rounds = 0;
    while subscribers(&api) > 21 {
        assert!(rounds < 6, "the stalled client was never dropped");
        for _ in 0..10 {
            let mut last = String::new();
            for _ in 0..100 {
                let r = c.send(json!({"cmd": "capture", "stops": ["1/200"]}));
                last = r["job"].as_str().expect("queued").to_string();
                assert_eq!(c.send(json!({"cmd": "cancel", "id": last}))["ok"], true);
            }
            loop {
                let e = own.recv_timeout(Duration::from_secs(120)).expect("the cancellations");
                if e["id"] == last.as_str() && e["status"] == "cancelled" {
                    break;
                }
            }
        }
        rounds += 1;
    }
    // Dropped: reading now, it gets what was buffered (its socket's and
    // its queue's), and then the daemon closes the connection.
    stuck.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let mut got = Vec::new();
    stuck
        .read_to_end(&mut got)
        .expect("the daemon closes the dropped stream");
    let stalled_events = String::from_utf8_lossy(&got).matches("\ndata: ").count();
    let all = seen[0].len() + rounds * 2000;
    assert!(stalled_events < all, "it missed events: {stalled_events} of {all}");
    // The twenty are still served.
    assert_eq!(subscribers(&api), 21);
    let growth_mb = (d.rss_kib() as f64 - rss_before as f64) / 1024.0;
    println!("daemon RSS growth {growth_mb:.1} MB over {rounds} flood rounds");
    assert!(growth_mb < 50.0, "the daemon grew by {growth_mb:.1} MB");
}
