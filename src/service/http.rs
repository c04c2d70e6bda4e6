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
//! Crate: `tiny_http` (synchronous, a thread per request, as the socket's
//! connections are; the daemon has no async runtime). It buffers a streamed
//! body and never flushes it, so the event stream is written on the raw
//! connection (`into_writer`), flushed after each event.

mod guard;

use std::io::Read;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tiny_http::{Header, Method, Request as HttpRequest, Response, ResponseBox};

pub use self::guard::{capture_file, Guard, Rate, Refusal, COOKIE};
use super::proto::{self, reply_line};
use super::server::Service;
use crate::api::{Answer, Reply, Request};
use crate::error::Error;

/// Requests served at once.
const MAX_ACTIVE: usize = 64;

fn header(name: &str, value: &str) -> Header {
    // Names and values here are ours and ASCII.
    Header::from_bytes(name.as_bytes(), value.as_bytes())
        .unwrap_or_else(|()| Header::from_bytes(&b"X-Invalid-Header"[..], &b"1"[..]).expect("a constant header"))
}

fn text(status: u16, body: &str) -> ResponseBox {
    Response::from_string(body.to_string())
        .with_status_code(status)
        .with_header(header("Content-Type", "text/plain; charset=utf-8"))
        .boxed()
}

fn json(status: u16, body: String) -> ResponseBox {
    Response::from_string(body)
        .with_status_code(status)
        .with_header(header("Content-Type", "application/json"))
        .boxed()
}

fn refused(r: &Refusal) -> ResponseBox {
    json(r.status, reply_line(&Reply::to(None, Answer::error(r.why.clone()))))
}

/// A header's value.
fn get<'a>(req: &'a HttpRequest, name: &str) -> Option<&'a str> {
    req.headers()
        .iter()
        .find(|h| h.field.as_str().as_str().eq_ignore_ascii_case(name))
        .map(|h| h.value.as_str())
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
    Response(ResponseBox),
    Events,
}

/// Streams `rx` as server-sent events on `w` until the subscriber is
/// dropped (too far behind), the daemon stops, or the client goes; a
/// comment every 15 s finds a client that has gone.
fn stream_events(mut w: Box<dyn std::io::Write + Send>, rx: crossbeam_channel::Receiver<String>) {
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

const LOGIN_FORM: &str = "<!doctype html><html><head><meta charset=utf-8><title>lightprobe: log in</title></head>\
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
        let server = tiny_http::Server::http(addr).map_err(|e| Error::Invalid {
            what: "service.http".into(),
            detail: format!("cannot listen on {addr}: {e} (is the port taken?)"),
        })?;
        let local = server.server_addr().to_ip().unwrap_or(addr);
        let guard = Arc::new(Guard::new(local, token));
        let rate = Arc::new(Rate::new(50.0, 100.0));
        let active = Arc::new(AtomicUsize::new(0));
        let s = self.clone();
        std::thread::Builder::new()
            .name("http".into())
            .spawn(move || {
                for req in server.incoming_requests() {
                    if active.fetch_add(1, Ordering::SeqCst) >= MAX_ACTIVE {
                        active.fetch_sub(1, Ordering::SeqCst);
                        let _ = req.respond(text(503, "busy: too many requests at once"));
                        continue;
                    }
                    let (s, guard, rate, active) = (s.clone(), guard.clone(), rate.clone(), active.clone());
                    let spawned = std::thread::Builder::new().name("http client".into()).spawn(move || {
                        s.http_request(&guard, &rate, req);
                        active.fetch_sub(1, Ordering::SeqCst);
                    });
                    if spawned.is_err() {
                        tracing::warn!("cannot start a thread for an HTTP request");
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

    fn http_request(&self, guard: &Guard, rate: &Rate, mut req: HttpRequest) {
        let response = match self.route(guard, rate, &mut req) {
            Ok(Answered::Response(r)) => r,
            Ok(Answered::Events) => {
                let rx = self.subscribe();
                return stream_events(req.into_writer(), rx);
            }
            Err(r) => refused(&r),
        };
        if let Err(e) = req.respond(response) {
            tracing::debug!("HTTP client gone: {e}");
        }
    }

    fn route(&self, guard: &Guard, rate: &Rate, req: &mut HttpRequest) -> Result<Answered, Refusal> {
        if let Some(ip) = req.remote_addr().map(|a| a.ip()) {
            rate.allow(ip, Instant::now())?;
        }
        guard.host(get(req, "Host"))?;
        let path = req.url().split('?').next().unwrap_or("").to_string();
        let method = req.method().clone();
        if path == "/login" {
            return self.login(guard, req, method).map(Answered::Response);
        }
        guard.token(get(req, "Authorization"), get(req, "Cookie"))?;
        let call = match (&method, path.as_str()) {
            (Method::Get, "/api/status") => Request::Status,
            (Method::Get, "/api/list") => Request::List,
            (Method::Get, "/api/events") => return Ok(Answered::Events),
            (Method::Post, "/api") => {
                guard.origin(get(req, "Origin"))?;
                let body = body(req, self.cfg.service.max_request_bytes)?;
                match proto::parse_call(&body, self.cfg.service.max_request_bytes) {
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
            (Method::Get, p) if p.starts_with("/captures/") => {
                let mut parts = p["/captures/".len()..].splitn(2, '/');
                let (id, file) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
                let path = capture_file(&self.out, id, file)?;
                let f = std::fs::File::open(&path).map_err(|e| Refusal {
                    status: 404,
                    why: format!("{file}: {e}"),
                })?;
                return Ok(Answered::Response(
                    Response::from_file(f)
                        .with_header(header("Content-Type", content_type(file)))
                        .boxed(),
                ));
            }
            (_, "/api" | "/api/status" | "/api/list" | "/api/events") => {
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
    fn login(&self, guard: &Guard, req: &mut HttpRequest, method: Method) -> Result<ResponseBox, Refusal> {
        let form = || Response::from_string(LOGIN_FORM).with_header(header("Content-Type", "text/html; charset=utf-8"));
        match method {
            Method::Get => Ok(form().boxed()),
            Method::Post => {
                guard.origin(get(req, "Origin"))?;
                let body = body(req, 4096)?;
                let text = String::from_utf8_lossy(&body);
                let token = text
                    .split('&')
                    .filter_map(|kv| kv.split_once('='))
                    .find(|(k, _)| *k == "token")
                    .map(|(_, v)| v.to_string())
                    .unwrap_or_default();
                guard.token(Some(&format!("Bearer {token}")), None)?;
                let cookie = format!("{COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/");
                Ok(Response::from_string("")
                    .with_status_code(303)
                    .with_header(header("Location", "/"))
                    .with_header(header("Set-Cookie", &cookie))
                    .boxed())
            }
            _ => Err(Refusal {
                status: 405,
                why: "use GET or POST at /login".into(),
            }),
        }
    }
}

/// The request body, at most `limit` bytes (413 beyond).
fn body(req: &mut HttpRequest, limit: usize) -> Result<Vec<u8>, Refusal> {
    let too_big = || Refusal {
        status: 413,
        why: format!("request body over the {limit}-byte limit (service.max_request_bytes)"),
    };
    if req.body_length().is_some_and(|n| n > limit) {
        return Err(too_big());
    }
    let mut body = Vec::new();
    req.as_reader()
        .take(limit as u64 + 1)
        .read_to_end(&mut body)
        .map_err(|e| Refusal {
            status: 400,
            why: format!("reading the body: {e}"),
        })?;
    if body.len() > limit {
        return Err(too_big());
    }
    Ok(body)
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
