//! The daemon's HTTP API (`service.http`, off by default), for the
//! operator's browser and for scripts: the same protocol types as the
//! socket (`api`), no second protocol.
//!
//! - `POST /api`: one [`crate::api::Call`] as the body, one
//!   [`crate::api::Reply`] back (what a socket line gets).
//! - `GET /api/status`, `GET /api/list`: the same answers, for a quick look.
//! - `GET /api/events`: the `subscribe` events as server-sent events, one
//!   `data:` line each (a subscriber 256 events behind is dropped, as on the
//!   socket: a stalled client never holds a capture back).
//! - `GET /captures/ID/FILE`: a file of a capture, only inside the captures
//!   folder ([`guard::capture_file`]).
//! - `GET /login`, `POST /login`: a form that sets the token cookie.
//! - `GET /`, `/style.css` and the page's scripts (`/common.js`, …): the
//!   operator's page (static files embedded in the binary, `http/page/`;
//!   they hold no data, so they need no token: the page's API calls do,
//!   with the cookie).
//! - `GET /api/aim`: the live preview's [`crate::api::Aim`] (as the `aim`
//!   request); `GET /api/aim.jpg`: its picture. Either keeps the preview
//!   running ([`super::preview`]).
//! - `GET /api/jobs/JOB/stops/N.jpg`: a running (or the last) capture's
//!   stop thumbnail, once the stop has landed.
//!
//! **Security** ([`guard`]): loopback unless configured (beyond loopback
//! `service.http_token` is required; on loopback without one the daemon
//! makes one and writes it to `http-token` beside the socket, mode 0600).
//! Every request but the login form needs the token; a request that changes
//! state from a browser must come from this server's own origin; the `Host`
//! header must name this server; bodies are limited to
//! `service.max_request_bytes`; each client gets 50 requests a second
//! (bursts of 100); at most 64 requests are served at once.
//!
//! The wire ([`wire`]): `httparse` reads each request; a thread per
//! connection, one request each (`Connection: close`), as the socket's
//! connections are threads (the daemon has no async runtime). `tiny_http`
//! served this first and was dropped: its connection pool can leave an
//! accepted connection unread until another closes (two connections
//! accepted before a waiting worker wakes share one wake-up), which a
//! browser loading the page's ten files over six connections met every
//! few loads, for minutes; and an event stream's socket could not be
//! closed from the daemon's side.

mod guard;
mod wire;

use std::io::Read;
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use self::wire::{read_request, ReadError, Request as HttpRequest, Response};

pub use self::guard::{capture_file, Guard, Rate, Refusal, COOKIE};
use super::proto::{self, reply_line};
use super::server::Service;
use crate::api::{Answer, Reply, Request};
use crate::error::Error;

/// Requests served at once.
const MAX_ACTIVE: usize = 64;

/// The send buffer of every connection (the kernel doubles it): what a
/// client that stops reading can hold of its event stream before the
/// daemon's writes to it block and its 256-event queue fills, which drops
/// it. Without it Linux grows a loopback socket's buffer to megabytes.
const SEND_BUFFER: usize = 32 * 1024;

/// How long a connection may take to send its request, or block a write
/// (its peer takes nothing), before it is closed: a client that stops
/// reading its event stream is dropped after this long even before its
/// queue fills.
const STALL: Duration = Duration::from_secs(30);

/// TCP keepalive on every connection (inherited from the listener): a
/// client that has gone (a tablet out of Wi-Fi range) is found after
/// 60 s idle + 3 probes 10 s apart, and its connection and thread freed.
const KEEPALIVE: (u32, u32, u32) = (60, 10, 3);

/// The operator's page: (path, media type, body). The scripts share one
/// global scope and load in `index.html`'s order.
const PAGE: [(&str, &str, &str); 10] = {
    const JS: &str = "text/javascript; charset=utf-8";
    [
        ("/", "text/html; charset=utf-8", include_str!("http/page/index.html")),
        (
            "/style.css",
            "text/css; charset=utf-8",
            include_str!("http/page/style.css"),
        ),
        ("/common.js", JS, include_str!("http/page/common.js")),
        ("/events.js", JS, include_str!("http/page/events.js")),
        ("/status.js", JS, include_str!("http/page/status.js")),
        ("/aim.js", JS, include_str!("http/page/aim.js")),
        ("/capture.js", JS, include_str!("http/page/capture.js")),
        ("/check.js", JS, include_str!("http/page/check.js")),
        ("/calibrate.js", JS, include_str!("http/page/calibrate.js")),
        ("/main.js", JS, include_str!("http/page/main.js")),
    ]
};

fn text(status: u16, body: &str) -> Response {
    Response::bytes(status, "text/plain; charset=utf-8", body.as_bytes().to_vec())
}

fn json(status: u16, body: String) -> Response {
    Response::bytes(status, "application/json", body.into_bytes())
}

fn refused(r: &Refusal) -> Response {
    json(r.status, reply_line(&Reply::to(None, Answer::error(r.why.clone()))))
}

/// The token the daemon's HTTP API checks: the configured one, or (on
/// loopback) a new one written to `http-token` beside the socket.
fn token_of(service: &Service) -> Result<String, Error> {
    let configured = &service.cfg.service.http_token;
    if !configured.is_empty() {
        return Ok(configured.clone());
    }
    let mut bytes = [0u8; 16];
    let path = Path::new("/dev/urandom");
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut bytes))
        .map_err(|e| Error::io("cannot read random bytes for the HTTP token from", path, e))?;
    let token: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    let file = token_file(service);
    if let Some(dir) = file.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create the folder of the HTTP token", dir, e))?;
    }
    let tmp = file.with_extension("tmp");
    {
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .open(&tmp)
            .map_err(|e| Error::io("cannot write the HTTP token to", &tmp, e))?;
        writeln!(f, "{token}").map_err(|e| Error::io("cannot write the HTTP token to", &tmp, e))?;
    }
    std::fs::rename(&tmp, &file).map_err(|e| Error::io("cannot write the HTTP token to", &file, e))?;
    Ok(token)
}

/// `http-token` beside the API socket.
pub fn token_file(service: &Service) -> std::path::PathBuf {
    service
        .cfg
        .resolve(&service.cfg.service.socket)
        .with_file_name("http-token")
}

/// What a request gets: a response, or the event stream (written on the
/// raw connection: tiny_http buffers a streamed body and never flushes it).
enum Answered {
    Response(Response),
    Events,
}

/// Streams `rx` as server-sent events on `w` until the subscriber is
/// dropped (too far behind), the daemon stops, or the client goes; a
/// comment every 15 s finds a client that has gone.
fn stream_events(mut w: impl std::io::Write, rx: crossbeam_channel::Receiver<String>) {
    let head = "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-cache\r\n\
                Connection: close\r\n\r\n: subscribed\n\n";
    if w.write_all(head.as_bytes()).and_then(|()| w.flush()).is_err() {
        return;
    }
    loop {
        let chunk = match rx.recv_timeout(Duration::from_secs(15)) {
            Ok(line) => format!("data: {line}\n\n"),
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => ": keepalive\n\n".into(),
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => return,
        };
        if w.write_all(chunk.as_bytes()).and_then(|()| w.flush()).is_err() {
            return;
        }
    }
}

const LOGIN_FORM: &str = "<!doctype html><html><head><meta charset=utf-8><title>lightprobe: log in</title>\
<link rel=icon href=\"data:,\"></head>\
<body><form method=post action=/login><label>Token (<code>service.http_token</code>, or the daemon's \
<code>http-token</code> file) <input name=token type=password autofocus></label> <button>Log in</button></form></body></html>";

impl Service {
    /// Starts the HTTP API when `service.http` is set; returns the address
    /// it listens on.
    pub fn serve_http(&self) -> Result<Option<SocketAddr>, Error> {
        let Some(addr) = self.cfg.service.http_addr()? else {
            return Ok(None);
        };
        let token = token_of(self)?;
        let cannot = |e: &dyn std::fmt::Display| Error::Invalid {
            what: "service.http".into(),
            detail: format!("cannot listen on {addr}: {e} (is the port taken?)"),
        };
        let listener = std::net::TcpListener::bind(addr).map_err(|e| cannot(&e))?;
        // Accepted connections inherit the listener's send buffer and
        // keepalive.
        {
            use nix::sys::socket::{setsockopt, sockopt};
            let fd = std::os::fd::AsRawFd::as_raw_fd(&listener);
            let (idle, interval, count) = KEEPALIVE;
            setsockopt(fd, sockopt::SndBuf, &SEND_BUFFER)
                .and_then(|()| setsockopt(fd, sockopt::KeepAlive, &true))
                .and_then(|()| setsockopt(fd, sockopt::TcpKeepIdle, &idle))
                .and_then(|()| setsockopt(fd, sockopt::TcpKeepInterval, &interval))
                .and_then(|()| setsockopt(fd, sockopt::TcpKeepCount, &count))
                .map_err(|e| cannot(&e))?;
        }
        let local = listener.local_addr().unwrap_or(addr);
        let guard = Arc::new(Guard::new(local, token));
        let rate = Arc::new(Rate::new(50.0, 100.0));
        let active = Arc::new(AtomicUsize::new(0));
        let s = self.clone();
        std::thread::Builder::new()
            .name("http".into())
            .spawn(move || {
                for conn in listener.incoming() {
                    let mut conn = match conn {
                        Ok(c) => c,
                        Err(e) => {
                            // Out of file descriptors, say: wait, go on.
                            tracing::warn!("cannot accept an HTTP connection: {e}");
                            std::thread::sleep(Duration::from_millis(100));
                            continue;
                        }
                    };
                    if active.fetch_add(1, Ordering::SeqCst) >= MAX_ACTIVE {
                        active.fetch_sub(1, Ordering::SeqCst);
                        let _ = conn.set_write_timeout(Some(Duration::from_secs(1)));
                        let _ = text(503, "busy: too many requests at once").write_to(&mut conn);
                        continue;
                    }
                    let (s, guard, rate, active) = (s.clone(), guard.clone(), rate.clone(), active.clone());
                    let spawned = std::thread::Builder::new().name("http client".into()).spawn(move || {
                        s.http_connection(&guard, &rate, conn);
                        active.fetch_sub(1, Ordering::SeqCst);
                    });
                    if spawned.is_err() {
                        tracing::warn!("cannot start a thread for an HTTP connection");
                    }
                }
            })
            .map_err(|e| Error::io("cannot start the HTTP thread for", &self.out, e))?;
        tracing::info!(
            "HTTP API on http://{local}/ (token: service.http_token or {})",
            token_file(self).display()
        );
        Ok(Some(local))
    }

    /// One connection: its request read (within [`STALL`]), answered,
    /// and the connection closed; or the event stream, until it ends.
    fn http_connection(&self, guard: &Guard, rate: &Rate, mut conn: TcpStream) {
        let _ = conn.set_read_timeout(Some(STALL));
        let _ = conn.set_write_timeout(Some(STALL));
        // Each answer, and each event, is written whole: Nagle's wait for
        // an ACK (up to the peer's 40 ms delayed ACK) would only delay it.
        let _ = conn.set_nodelay(true);
        let limit = self.cfg.service.max_request_bytes.max(LOGIN_LIMIT);
        let req = match read_request(&conn, limit) {
            Ok(req) => req,
            Err(ReadError::Gone) => return,
            Err(ReadError::Bad(why)) => {
                let _ = refused(&Refusal { status: 400, why }).write_to(&mut conn);
                return;
            }
            Err(ReadError::TooLarge(limit)) => {
                let _ = refused(&too_big(limit)).write_to(&mut conn);
                // Read what the client still sends, so that closing does
                // not reset the connection before it reads the answer.
                let _ = conn.shutdown(std::net::Shutdown::Write);
                let _ = conn.set_read_timeout(Some(Duration::from_secs(1)));
                let _ = std::io::copy(&mut (&conn).take(1 << 20), &mut std::io::sink());
                return;
            }
        };
        let t = Instant::now();
        tracing::debug!(method = %req.method, url = %req.url, peer = ?req.peer, "HTTP request");
        let response = match self.route(guard, rate, &req) {
            Ok(Answered::Response(r)) => r,
            Ok(Answered::Events) => {
                let rx = self.subscribe();
                return stream_events(conn, rx);
            }
            Err(r) => refused(&r),
        };
        let status = response.status;
        if let Err(e) = response.write_to(&mut conn) {
            tracing::debug!("HTTP client gone: {e}");
        }
        tracing::debug!(method = %req.method, url = %req.url, status, ms = t.elapsed().as_millis() as u64, "HTTP answered");
    }

    fn route(&self, guard: &Guard, rate: &Rate, req: &HttpRequest) -> Result<Answered, Refusal> {
        if let Some(ip) = req.peer.map(|a| a.ip()) {
            rate.allow(ip, Instant::now())?;
        }
        guard.host(req.header("Host"))?;
        let (method, path) = (req.method.as_str(), req.path());
        if path == "/login" {
            return self.login(guard, req).map(Answered::Response);
        }
        if path == "/favicon.ico" {
            // The page's icon is inline; a browser asks anyway.
            return Ok(Answered::Response(Response::empty(204)));
        }
        if let Some((_, kind, body)) = PAGE
            .iter()
            .find(|(p, _, _)| *p == path || (*p == "/" && path == "/index.html"))
        {
            return Ok(Answered::Response(
                Response::bytes(200, kind, body.as_bytes().to_vec()).with_header("Cache-Control", "no-cache"),
            ));
        }
        guard.token(req.header("Authorization"), req.header("Cookie"))?;
        let call = match (method, path) {
            ("GET", "/api/status") => Request::Status,
            ("GET", "/api/list") => Request::List,
            ("GET", "/api/events") => return Ok(Answered::Events),
            ("GET", "/api/aim") => Request::Aim,
            ("GET", "/api/aim.jpg") => {
                self.preview.want();
                let jpeg = self.preview.jpeg().ok_or_else(|| Refusal {
                    status: 404,
                    why: "no preview picture yet: the preview starts when asked (GET /api/aim)".into(),
                })?;
                return Ok(Answered::Response(jpeg_response(&jpeg)));
            }
            ("GET", p) if p.starts_with("/api/jobs/") => {
                let thumb = thumbnail_path(p).and_then(|(job, stop)| self.preview.thumb(job, stop));
                let jpeg = thumb.ok_or_else(|| Refusal {
                    status: 404,
                    why: format!("no thumbnail at {p} (GET /api/jobs/JOB/stops/N.jpg, once stop N has landed)"),
                })?;
                return Ok(Answered::Response(jpeg_response(&jpeg)));
            }
            ("POST", "/api") => {
                guard.origin(req.header("Origin"))?;
                let body = body(req, self.cfg.service.max_request_bytes)?;
                match proto::parse_call(body, self.cfg.service.max_request_bytes) {
                    Ok(call) if call.request == Request::Subscribe => {
                        return Err(Refusal {
                            status: 400,
                            why: "subscribe over HTTP is GET /api/events".into(),
                        })
                    }
                    Ok(call) => {
                        let reply = Reply::to(call.req, self.handle(&call.request));
                        let status = if reply.ok() { 200 } else { 400 };
                        return Ok(Answered::Response(json(status, reply_line(&reply))));
                    }
                    Err(refusal) => return Ok(Answered::Response(json(400, reply_line(&refusal.reply())))),
                }
            }
            ("GET", p) if p.starts_with("/captures/") => {
                let mut parts = p["/captures/".len()..].splitn(2, '/');
                let (id, file) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
                let path = capture_file(&self.out, id, file)?;
                let f = std::fs::File::open(&path).map_err(|e| Refusal {
                    status: 404,
                    why: format!("{file}: {e}"),
                })?;
                let response = Response::file(f, content_type(file)).map_err(|e| Refusal {
                    status: 404,
                    why: format!("{file}: {e}"),
                })?;
                // A finished capture's files never change.
                return Ok(Answered::Response(
                    response.with_header("Cache-Control", "private, max-age=86400"),
                ));
            }
            (_, "/api" | "/api/status" | "/api/list" | "/api/events" | "/api/aim" | "/api/aim.jpg") => {
                return Err(Refusal {
                    status: 405,
                    why: format!("{method} is not served at {path}"),
                })
            }
            _ => {
                return Err(Refusal {
                    status: 404,
                    why: format!("nothing at {path}"),
                })
            }
        };
        let reply = Reply::to(None, self.handle(&call));
        Ok(Answered::Response(json(200, reply_line(&reply))))
    }

    /// The login form, and its answer: the token cookie.
    fn login(&self, guard: &Guard, req: &HttpRequest) -> Result<Response, Refusal> {
        match req.method.as_str() {
            "GET" => Ok(Response::bytes(
                200,
                "text/html; charset=utf-8",
                LOGIN_FORM.as_bytes().to_vec(),
            )),
            "POST" => {
                guard.origin(req.header("Origin"))?;
                let text = String::from_utf8_lossy(body(req, LOGIN_LIMIT)?);
                let token = text
                    .split('&')
                    .filter_map(|kv| kv.split_once('='))
                    .find(|(k, _)| *k == "token")
                    .map(|(_, v)| v.to_string())
                    .unwrap_or_default();
                guard.token(Some(&format!("Bearer {token}")), None)?;
                let cookie = format!("{COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/");
                Ok(Response::empty(303)
                    .with_header("Location", "/")
                    .with_header("Set-Cookie", &cookie))
            }
            _ => Err(Refusal {
                status: 405,
                why: "use GET or POST at /login".into(),
            }),
        }
    }
}

/// The login form's body limit (bytes).
const LOGIN_LIMIT: usize = 4096;

fn too_big(limit: usize) -> Refusal {
    Refusal {
        status: 413,
        why: format!("request body over the {limit}-byte limit (service.max_request_bytes)"),
    }
}

/// The request body, at most `limit` bytes (413 beyond).
fn body(req: &HttpRequest, limit: usize) -> Result<&[u8], Refusal> {
    if req.body.len() > limit {
        return Err(too_big(limit));
    }
    Ok(&req.body)
}

fn jpeg_response(jpeg: &[u8]) -> Response {
    Response::bytes(200, "image/jpeg", jpeg.to_vec()).with_header("Cache-Control", "no-store")
}

/// (job, stop) of `/api/jobs/JOB/stops/N.jpg`.
fn thumbnail_path(path: &str) -> Option<(&str, usize)> {
    let rest = path.strip_prefix("/api/jobs/")?;
    let (job, stop) = rest.split_once("/stops/")?;
    let stop = stop.strip_suffix(".jpg")?.parse().ok()?;
    (job.starts_with("job-") && job[4..].bytes().all(|b| b.is_ascii_digit())).then_some((job, stop))
}

/// A capture file's media type by its extension.
fn content_type(file: &str) -> &'static str {
    match file.rsplit('.').next() {
        Some("json") => "application/json",
        Some("png") => "image/png",
        Some("jpg" | "jpeg") => "image/jpeg",
        Some("csv") => "text/csv",
        Some("yml" | "txt" | "md") => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    }
}
