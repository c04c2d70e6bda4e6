//! A small W3C WebDriver client for the page's tests: Debian's headless
//! Chromium driven through `chromedriver` (installed by `tools/setup`),
//! spoken to over plain HTTP/1.1 with JSON bodies (the protocol:
//! <https://www.w3.org/TR/webdriver2/>). Only what the tests use: open a
//! URL, find and click elements, type, run a script, wait for a condition,
//! take a screenshot, read the browser's console log.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

/// The W3C name of an element reference in a JSON answer.
const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

pub struct Browser {
    driver: Child,
    port: u16,
    session: String,
    _profile: tempfile::TempDir,
}

/// One HTTP exchange with the driver: (status, JSON body).
fn exchange(port: u16, method: &str, path: &str, body: Option<&Value>) -> (u16, Value) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).expect("chromedriver listens");
    s.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
    let body = body.map(|b| b.to_string()).unwrap_or_default();
    let head = format!(
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n\
         Content-Type: application/json; charset=utf-8\r\nContent-Length: {}\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes()).unwrap();
    s.write_all(body.as_bytes()).unwrap();
    // chromedriver keeps the connection open whatever the request says:
    // read the head, then exactly its Content-Length.
    let mut raw = Vec::new();
    let mut buf = [0u8; 8192];
    let split = loop {
        if let Some(p) = raw.windows(4).position(|w| w == b"\r\n\r\n") {
            break p;
        }
        let n = s.read(&mut buf).expect("an answer from chromedriver");
        assert!(n > 0, "chromedriver closed the connection without an answer");
        raw.extend_from_slice(&buf[..n]);
    };
    let head = String::from_utf8_lossy(&raw[..split]).into_owned();
    let status = head.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let length: usize = head
        .lines()
        .find_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.trim()
                .eq_ignore_ascii_case("content-length")
                .then(|| v.trim().parse().ok())?
        })
        .expect("chromedriver's answers carry a Content-Length");
    let mut body = raw[split + 4..].to_vec();
    while body.len() < length {
        let n = s.read(&mut buf).expect("the rest of chromedriver's answer");
        assert!(n > 0, "chromedriver's answer ended early");
        body.extend_from_slice(&buf[..n]);
    }
    let body = &body[..length];
    (status, serde_json::from_slice(body).unwrap_or(Value::Null))
}

impl Browser {
    /// Starts chromedriver and a headless Chromium session (a fresh profile,
    /// no network beyond loopback, the console logged).
    pub fn start() -> Browser {
        for bin in ["/usr/bin/chromedriver", "/usr/bin/chromium"] {
            assert!(
                Path::new(bin).exists(),
                "{bin} is missing: run tools/setup (it installs Debian's chromium and chromium-driver)"
            );
        }
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let driver = Command::new("/usr/bin/chromedriver")
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts");
        let t = Instant::now();
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(t.elapsed() < Duration::from_secs(20), "chromedriver did not listen");
            std::thread::sleep(Duration::from_millis(50));
        }
        let profile = tempfile::tempdir().unwrap();
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": "/usr/bin/chromium",
                "args": [
                    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                    "--disable-background-networking", "--disable-component-update", "--disable-sync",
                    "--disable-dev-shm-usage", "--window-size=1280,900",
                    format!("--user-data-dir={}", profile.path().display()),
                ],
            },
            "goog:loggingPrefs": {"browser": "ALL"},
        }}});
        let (status, v) = exchange(port, "POST", "/session", Some(&caps));
        assert_eq!(status, 200, "no browser session: {v}");
        let session = v["value"]["sessionId"].as_str().expect("a session id").to_string();
        let mut b = Browser {
            driver,
            port,
            session,
            _profile: profile,
        };
        b.cmd(
            "POST",
            "/timeouts",
            json!({"script": 30_000, "pageLoad": 60_000, "implicit": 0}),
        );
        b
    }

    /// A session command; panics with the driver's error.
    fn cmd(&mut self, method: &str, path: &str, body: Value) -> Value {
        let url = format!("/session/{}{path}", self.session);
        let body = (method == "POST").then_some(body);
        let t = Instant::now();
        let (status, v) = exchange(self.port, method, &url, body.as_ref());
        if t.elapsed() > Duration::from_secs(5) {
            println!("webdriver: {method} {path} took {:.1} s", t.elapsed().as_secs_f64());
        }
        assert_eq!(status, 200, "{method} {path}: {v}");
        v["value"].clone()
    }

    pub fn goto(&mut self, url: &str) {
        let t = Instant::now();
        self.cmd("POST", "/url", json!({ "url": url }));
        if t.elapsed() > Duration::from_secs(2) {
            println!("webdriver: loading {url} took {:.1} s", t.elapsed().as_secs_f64());
        }
    }

    /// The first element matching `css`.
    pub fn find(&mut self, css: &str) -> String {
        let v = self.cmd("POST", "/element", json!({"using": "css selector", "value": css}));
        v[ELEMENT].as_str().expect("an element reference").to_string()
    }

    pub fn click(&mut self, css: &str) {
        let e = self.find(css);
        self.cmd("POST", &format!("/element/{e}/click"), json!({}));
    }

    /// Clears a field and types `text` into it.
    pub fn type_into(&mut self, css: &str, text: &str) {
        let e = self.find(css);
        self.cmd("POST", &format!("/element/{e}/clear"), json!({}));
        self.cmd("POST", &format!("/element/{e}/value"), json!({ "text": text }));
    }

    /// Runs `script` (a function body; `arguments` are `args`) and returns
    /// its value.
    pub fn eval(&mut self, script: &str, args: Value) -> Value {
        self.cmd("POST", "/execute/sync", json!({"script": script, "args": args}))
    }

    /// Waits until `script` returns a truthy value; returns it. Panics
    /// after `timeout` with `what` and the last value.
    pub fn wait_for(&mut self, what: &str, script: &str, timeout: Duration) -> Value {
        let t = Instant::now();
        loop {
            let v = self.eval(script, json!([]));
            let truthy =
                !matches!(&v, Value::Null | Value::Bool(false)) && v != json!(0) && v != json!("") && v != json!([]);
            if truthy {
                return v;
            }
            assert!(t.elapsed() < timeout, "timed out waiting for {what} (last: {v})");
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// Saves a PNG screenshot of the window.
    pub fn screenshot(&mut self, path: &Path) {
        let b64 = self.cmd("GET", "/screenshot", Value::Null);
        let bytes = base64_decode(b64.as_str().expect("base64 PNG"));
        assert!(bytes.starts_with(b"\x89PNG"), "a screenshot is a PNG");
        std::fs::write(path, bytes).unwrap();
    }

    /// The browser's console entries since the last call (chromedriver's
    /// log endpoint): each `{"level": …, "message": …}`.
    pub fn console(&mut self) -> Vec<Value> {
        let url = format!("/session/{}/se/log", self.session);
        let (status, v) = exchange(self.port, "POST", &url, Some(&json!({"type": "browser"})));
        assert_eq!(status, 200, "the browser's log: {v}");
        v["value"].as_array().cloned().unwrap_or_default()
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        // Ends the session (closing Chromium) without panicking in a drop.
        if let Ok(mut s) = TcpStream::connect(("127.0.0.1", self.port)) {
            let _ = s.set_read_timeout(Some(Duration::from_secs(10)));
            let req = format!(
                "DELETE /session/{} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\nContent-Length: 0\r\n\r\n",
                self.session
            );
            let _ = s.write_all(req.as_bytes());
            let _ = s.read(&mut [0u8; 1024]);
        }
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

/// Standard base64 (RFC 4648) to bytes; what the screenshot is sent as.
fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => Some(c - b'A'),
        b'a'..=b'z' => Some(c - b'a' + 26),
        b'0'..=b'9' => Some(c - b'0' + 52),
        b'+' => Some(62),
        b'/' => Some(63),
        _ => None,
    };
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0);
    for v in s.bytes().filter_map(val) {
        acc = (acc << 6) | v as u32;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    out
}
