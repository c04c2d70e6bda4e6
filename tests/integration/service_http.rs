//! The daemon's HTTP API end to end: `lightprobe serve` with
//! `service.http`, spoken to over plain TCP as a browser or a script would —
//! every bad request refused with nothing queued, and a capture started,
//! followed through the event stream and its files fetched.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::time::Duration;

use serde_json::{json, Value};

use super::service::Daemon;

/// A free loopback port (bound, read, released).
pub(super) fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// One refused request: what it is, the status it must get, and (method,
/// path, headers, body).
type Case<'a> = (&'a str, u16, (&'a str, &'a str, Vec<(&'a str, &'a str)>, &'a [u8]));

pub(super) struct Api {
    pub(super) port: u16,
    pub(super) token: String,
}

/// (status, head, body) of one request; `headers` may override `Host`.
pub(super) fn request(
    port: u16,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &[u8],
) -> (u16, String, Vec<u8>) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let mut head = format!(
        "{method} {path} HTTP/1.1\r\nConnection: close\r\nContent-Length: {}\r\n",
        body.len()
    );
    if !headers.iter().any(|(k, _)| k.eq_ignore_ascii_case("host")) {
        head += &format!("Host: 127.0.0.1:{port}\r\n");
    }
    for (k, v) in headers {
        head += &format!("{k}: {v}\r\n");
    }
    head += "\r\n";
    s.write_all(head.as_bytes()).unwrap();
    s.write_all(body).unwrap();
    let mut raw = Vec::new();
    let _ = s.read_to_end(&mut raw);
    let split = raw.windows(4).position(|w| w == b"\r\n\r\n").expect("an HTTP response");
    let head = String::from_utf8_lossy(&raw[..split]).into_owned();
    let status = head.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = &raw[split + 4..];
    let chunked = head.to_ascii_lowercase().contains("transfer-encoding: chunked");
    (status, head, if chunked { dechunk(body) } else { body.to_vec() })
}

/// The data of a chunked body (tiny_http chunks a body over 32 KiB).
fn dechunk(mut rest: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    while let Some(eol) = rest.windows(2).position(|w| w == b"\r\n") {
        let size = String::from_utf8_lossy(&rest[..eol]);
        let n = usize::from_str_radix(size.split(';').next().unwrap_or("").trim(), 16).expect("a chunk size");
        if n == 0 {
            break;
        }
        out.extend_from_slice(&rest[eol + 2..eol + 2 + n]);
        rest = &rest[eol + 4 + n..];
    }
    out
}

impl Api {
    /// The API of the daemon running in `dir` on `port`.
    fn start(dir: &std::path::Path, port: u16) -> Api {
        let token = std::fs::read_to_string(dir.join("http-token")).expect("the daemon wrote its token");
        let api = Api {
            port,
            token: token.trim().to_string(),
        };
        for _ in 0..200 {
            if TcpStream::connect(("127.0.0.1", port)).is_ok() {
                return api;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!("the daemon does not listen on HTTP port {port}");
    }
    pub(super) fn bearer(&self) -> String {
        format!("Bearer {}", self.token)
    }
    pub(super) fn call(&self, v: Value) -> (u16, Value) {
        let auth = self.bearer();
        let (status, _, body) = request(
            self.port,
            "POST",
            "/api",
            &[("Authorization", &auth)],
            v.to_string().as_bytes(),
        );
        (status, serde_json::from_slice(&body).unwrap_or(Value::Null))
    }
    pub(super) fn status(&self) -> Value {
        let auth = self.bearer();
        let (code, _, body) = request(self.port, "GET", "/api/status", &[("Authorization", &auth)], b"");
        assert_eq!(code, 200);
        serde_json::from_slice(&body).unwrap()
    }
}

/// A daemon serving HTTP; `extra`: more `[service]` keys.
pub(super) fn daemon_with(dir: &std::path::Path, extra: &str) -> (Daemon, Api) {
    let port = free_port();
    let d = Daemon::start(dir, &format!("http = \"127.0.0.1:{port}\"\n{extra}"));
    let api = Api::start(dir, port);
    (d, api)
}

fn daemon(dir: &std::path::Path) -> (Daemon, Api) {
    daemon_with(dir, "")
}

/// The daemon's event stream (`GET /api/events`), each event's JSON sent on
/// the channel by a reader thread; subscribed when this returns.
pub(super) fn event_stream(api: &Api) -> std::sync::mpsc::Receiver<Value> {
    let mut s = TcpStream::connect(("127.0.0.1", api.port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
    write!(
        s,
        "GET /api/events HTTP/1.1\r\nHost: 127.0.0.1:{}\r\nAuthorization: {}\r\n\r\n",
        api.port,
        api.bearer()
    )
    .unwrap();
    let mut reader = BufReader::new(s);
    let mut first = String::new();
    reader.read_line(&mut first).unwrap();
    assert!(first.contains(" 200 "), "the event stream: {first}");
    let (tx, rx) = std::sync::mpsc::channel::<Value>();
    std::thread::spawn(move || {
        for line in reader.lines().map_while(Result::ok) {
            // Headers and comments are not events.
            if let Some(data) = line.strip_prefix("data: ") {
                if let Ok(v) = serde_json::from_str::<Value>(data) {
                    if tx.send(v).is_err() {
                        return;
                    }
                }
            }
        }
    });
    // The subscription is made once the head is written; a moment more
    // for the daemon to have registered it before the caller acts.
    std::thread::sleep(Duration::from_millis(100));
    rx
}

#[test]
fn bad_tokens_origins_hosts_paths_and_sizes_are_refused_and_nothing_is_queued() {
    let dir = tempfile::tempdir().unwrap();
    let (d, api) = daemon(dir.path());
    let mode = std::os::unix::fs::PermissionsExt::mode(
        &std::fs::metadata(dir.path().join("http-token")).unwrap().permissions(),
    );
    assert_eq!(mode & 0o777, 0o600, "the token file is the daemon's alone");
    let capture = json!({"cmd": "capture", "stops": ["1/200"]}).to_string();
    let auth = api.bearer();
    let p = api.port;
    let evil_host = format!("evil.example:{p}");
    let cases: Vec<Case> = vec![
        ("no token", 401, ("POST", "/api", vec![], capture.as_bytes())),
        ("no token, read", 401, ("GET", "/api/status", vec![], b"")),
        (
            "wrong token",
            401,
            (
                "POST",
                "/api",
                vec![("Authorization", "Bearer 0000000000000000deadbeef")],
                capture.as_bytes(),
            ),
        ),
        (
            "wrong cookie",
            401,
            ("GET", "/api/events", vec![("Cookie", "lightprobe_token=nope")], b""),
        ),
        (
            "cross-site POST",
            403,
            (
                "POST",
                "/api",
                vec![("Authorization", &auth), ("Origin", "http://evil.example")],
                capture.as_bytes(),
            ),
        ),
        (
            "rebinding Host",
            403,
            (
                "POST",
                "/api",
                vec![("Authorization", &auth), ("Host", &evil_host)],
                capture.as_bytes(),
            ),
        ),
        (
            "../ in the id",
            400,
            ("GET", "/captures/../http-token", vec![("Authorization", &auth)], b""),
        ),
        (
            "encoded ..",
            400,
            (
                "GET",
                "/captures/%2e%2e/http-token",
                vec![("Authorization", &auth)],
                b"",
            ),
        ),
        (
            "../ in the file",
            400,
            (
                "GET",
                "/captures/x/..%2F..%2Fhttp-token",
                vec![("Authorization", &auth)],
                b"",
            ),
        ),
        (
            "no such capture",
            404,
            (
                "GET",
                "/captures/capture-1/manifest.json",
                vec![("Authorization", &auth)],
                b"",
            ),
        ),
        (
            "subscribe by POST",
            400,
            (
                "POST",
                "/api",
                vec![("Authorization", &auth)],
                br#"{"cmd":"subscribe"}"#,
            ),
        ),
        (
            "wrong method",
            405,
            ("DELETE", "/api", vec![("Authorization", &auth)], b""),
        ),
    ];
    for (what, want, (method, path, headers, body)) in &cases {
        let (got, _, reply) = request(p, method, path, headers, body);
        let text = String::from_utf8_lossy(&reply);
        println!("{what}: {got} {text}");
        assert_eq!(got, *want, "{what}: {text}");
        assert!(!text.contains(&api.token), "{what}: the token leaked");
    }
    // Over service.max_request_bytes (4096 in these tests).
    let big = json!({"cmd": "capture", "stops": vec!["1/200"; 800]}).to_string();
    assert!(big.len() > 4096);
    let (got, _, _) = request(p, "POST", "/api", &[("Authorization", &auth)], big.as_bytes());
    assert_eq!(got, 413);
    // A bad login sets no cookie.
    let (got, head, _) = request(p, "POST", "/login", &[], b"token=guess");
    assert!(got == 401 && !head.contains("Set-Cookie"), "{got} {head}");

    let st = api.status();
    assert_eq!(
        (
            st["state"].as_str(),
            st["queued"].as_array().map(Vec::len),
            st["done"].as_u64(),
            st["failed"].as_u64()
        ),
        (Some("idle"), Some(0), Some(0), Some(0)),
        "nothing was queued: {st}"
    );
    assert!(super::service::names(&d).is_empty(), "no capture was written");
}

#[test]
fn a_capture_through_http_streams_its_events_and_serves_its_files() {
    let dir = tempfile::tempdir().unwrap();
    let (_d, api) = daemon(dir.path());
    // The event stream first, on its own connection.
    let rx = event_stream(&api);
    let (code, reply) = api.call(json!({"cmd": "capture", "stops": ["1/200", "1/30", "1/2"], "req": "http-1"}));
    assert_eq!(
        (code, reply["ok"].as_bool(), reply["req"].as_str()),
        (200, Some(true), Some("http-1")),
        "{reply}"
    );
    let job = reply["job"].as_str().unwrap().to_string();
    let mut seen = Vec::new();
    let capture = loop {
        let e = rx.recv_timeout(Duration::from_secs(120)).expect("the job's events");
        if e["event"] == "job" && e["id"] == job.as_str() {
            seen.push(e["status"].as_str().unwrap_or_default().to_string());
            if e["status"] == "done" {
                break e["capture"].as_str().unwrap().to_string();
            }
            assert_ne!(e["status"], "failed", "{e}");
        }
    };
    assert_eq!(seen, ["queued", "started", "processing", "done"], "in order");
    // Its files, by its id.
    let auth = api.bearer();
    let (code, head, body) = request(
        api.port,
        "GET",
        &format!("/captures/{capture}/manifest.json"),
        &[("Authorization", &auth)],
        b"",
    );
    assert_eq!(code, 200, "{head}");
    assert!(head.contains("application/json"), "{head}");
    let m: Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(m["status"], "complete", "{m}");
    // The login form sets a cookie that works in place of the header.
    let form = format!("token={}", api.token);
    let origin = format!("http://127.0.0.1:{}", api.port);
    let (code, head, _) = request(api.port, "POST", "/login", &[("Origin", &origin)], form.as_bytes());
    assert_eq!(code, 303, "{head}");
    let cookie = head
        .lines()
        .find_map(|l| l.strip_prefix("Set-Cookie: "))
        .unwrap_or_else(|| panic!("no cookie: {head}"));
    assert!(
        cookie.contains("HttpOnly") && cookie.contains("SameSite=Strict"),
        "{cookie}"
    );
    let pair = cookie.split(';').next().unwrap();
    let (code, _, body) = request(api.port, "GET", "/api/list", &[("Cookie", pair)], b"");
    let list: Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(
        (code, list["captures"].as_array().map(Vec::len)),
        (200, Some(1)),
        "{list}"
    );
}
