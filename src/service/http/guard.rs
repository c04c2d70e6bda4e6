//! The HTTP API's checks, each a pure function of the request's parts:
//! the `Host` header (against DNS rebinding), the `Origin` of a request that
//! changes state (against cross-site requests), the token (a bearer header
//! or the login cookie, compared in constant time), a per-client rate, and
//! the file a `/captures/ID/FILE` path may name (inside the captures folder,
//! nothing else).
//!
//! Sources: RFC 9110 (`Host`, status codes), RFC 6454 (`Origin`), the
//! OWASP notes on DNS rebinding and CSRF.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

/// Why a request is refused: its HTTP status and a sentence for the body.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Refusal {
    /// The HTTP status.
    pub status: u16,
    /// The cause and the fix.
    pub why: String,
}

fn refuse(status: u16, why: impl Into<String>) -> Refusal {
    Refusal {
        status,
        why: why.into(),
    }
}

/// The name of the login cookie.
pub const COOKIE: &str = "lightprobe_token";

/// The checks of one listening address.
#[derive(Clone, Debug)]
pub struct Guard {
    token: String,
    /// `host:port` values a request may name.
    hosts: Vec<String>,
}

/// Constant-time equality (the time does not say how much of a guess was
/// right).
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Guard {
    /// For a server bound to `addr` with `token`. On loopback the page may
    /// be reached as `localhost`, `127.0.0.1` or `[::1]` too.
    pub fn new(addr: SocketAddr, token: String) -> Guard {
        let port = addr.port();
        let mut hosts = vec![addr.to_string()];
        if addr.ip().is_loopback() {
            hosts.extend([
                format!("localhost:{port}"),
                format!("127.0.0.1:{port}"),
                format!("[::1]:{port}"),
            ]);
        }
        Guard { token, hosts }
    }

    /// The `Host` header names this server (a rebinding attacker's page
    /// names its own domain).
    pub fn host(&self, host: Option<&str>) -> Result<(), Refusal> {
        match host {
            Some(h) if self.hosts.iter().any(|k| k.eq_ignore_ascii_case(h.trim())) => Ok(()),
            Some(h) => Err(refuse(
                403,
                format!("Host {h:?} is not this daemon's address ({})", self.hosts[0]),
            )),
            None => Err(refuse(400, "no Host header")),
        }
    }

    /// A request that changes state from a browser carries its page's
    /// `Origin`, which must be this server. Programs (curl, scripts) send
    /// none, and pass.
    pub fn origin(&self, origin: Option<&str>) -> Result<(), Refusal> {
        let Some(o) = origin else { return Ok(()) };
        let ok = o
            .strip_prefix("http://")
            .is_some_and(|h| self.hosts.iter().any(|k| k.eq_ignore_ascii_case(h)));
        if ok {
            Ok(())
        } else {
            Err(refuse(
                403,
                format!("a cross-site request (Origin {o:?}) is refused: use the page this daemon serves"),
            ))
        }
    }

    /// The token: `Authorization: Bearer TOKEN`, or the login cookie.
    pub fn token(&self, authorization: Option<&str>, cookie: Option<&str>) -> Result<(), Refusal> {
        let bearer = authorization
            .and_then(|a| a.trim().strip_prefix("Bearer "))
            .map(str::trim);
        let from_cookie = cookie.and_then(|c| {
            c.split(';')
                .filter_map(|kv| kv.trim().split_once('='))
                .find(|(k, _)| *k == COOKIE)
                .map(|(_, v)| v.trim())
        });
        match bearer.or(from_cookie) {
            Some(t) if same(t.as_bytes(), self.token.as_bytes()) => Ok(()),
            Some(_) => Err(refuse(401, "wrong token")),
            None => Err(refuse(
                401,
                "no token: log in at /login, or send `Authorization: Bearer <service.http_token>`",
            )),
        }
    }
}

/// A name a capture folder or its files may have: letters, digits, `.`,
/// `-`, `_`; not starting with a dot; at most 255 bytes.
fn safe_name(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 255
        && !s.starts_with('.')
        && s.bytes().all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b))
}

/// The file `/captures/ID/FILE` names, inside `captures`: both parts are
/// plain names (no `/`, no `..`, no percent-encoding), and the resolved path
/// stays inside the folder (a symbolic link out of it is refused).
pub fn capture_file(captures: &Path, id: &str, file: &str) -> Result<PathBuf, Refusal> {
    if !safe_name(id) || !safe_name(file) {
        return Err(refuse(400, format!("not a capture file: {id:?}/{file:?}")));
    }
    let root = std::fs::canonicalize(captures).map_err(|e| refuse(500, format!("the captures folder: {e}")))?;
    let path = std::fs::canonicalize(root.join(id).join(file))
        .map_err(|_| refuse(404, format!("no file {file} in capture {id}")))?;
    if !path.starts_with(&root) || !path.is_file() {
        return Err(refuse(404, format!("no file {file} in capture {id}")));
    }
    Ok(path)
}

/// A token bucket per client address: `burst` requests at once, refilled
/// at `per_s`.
pub struct Rate {
    per_s: f64,
    burst: f64,
    clients: Mutex<HashMap<IpAddr, (Instant, f64)>>,
}

impl Rate {
    /// The limiter.
    pub fn new(per_s: f64, burst: f64) -> Rate {
        Rate {
            per_s,
            burst,
            clients: Mutex::new(HashMap::new()),
        }
    }

    /// Takes one request from `ip`'s bucket, at `now`.
    pub fn allow(&self, ip: IpAddr, now: Instant) -> Result<(), Refusal> {
        let mut c = self.clients.lock().unwrap_or_else(|p| p.into_inner());
        if c.len() > 10_000 {
            c.clear(); // bounded memory under a flood of addresses
        }
        let (t, tokens) = c.entry(ip).or_insert((now, self.burst));
        *tokens = (*tokens + now.duration_since(*t).as_secs_f64() * self.per_s).min(self.burst);
        *t = now;
        if *tokens >= 1.0 {
            *tokens -= 1.0;
            Ok(())
        } else {
            Err(refuse(429, "too many requests: slow down"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn guard() -> Guard {
        Guard::new("127.0.0.1:8180".parse().unwrap(), "0123456789abcdef".into())
    }

    #[test]
    fn hosts_and_origins_must_be_this_server() {
        let g = guard();
        for ok in ["127.0.0.1:8180", "localhost:8180", "[::1]:8180", "LOCALHOST:8180"] {
            assert_eq!(g.host(Some(ok)), Ok(()), "{ok}");
            assert_eq!(g.origin(Some(&format!("http://{ok}"))), Ok(()), "{ok}");
        }
        assert_eq!(g.host(Some("evil.example:8180")).unwrap_err().status, 403);
        assert_eq!(g.host(Some("127.0.0.1:9999")).unwrap_err().status, 403);
        assert_eq!(g.host(None).unwrap_err().status, 400);
        assert_eq!(g.origin(None), Ok(()), "a program sends no Origin");
        for bad in [
            "http://evil.example",
            "null",
            "https://127.0.0.1:8180",
            "http://127.0.0.1:8180.evil",
        ] {
            assert_eq!(g.origin(Some(bad)).unwrap_err().status, 403, "{bad}");
        }
    }

    #[test]
    fn the_token_comes_as_a_bearer_or_the_cookie() {
        let g = guard();
        assert_eq!(g.token(Some("Bearer 0123456789abcdef"), None), Ok(()));
        assert_eq!(g.token(None, Some("a=b; lightprobe_token=0123456789abcdef")), Ok(()));
        assert_eq!(
            g.token(Some("Bearer 0123456789abcdeX"), None).unwrap_err().why,
            "wrong token"
        );
        assert_eq!(g.token(Some("Bearer 0123"), None).unwrap_err().status, 401);
        assert!(g.token(None, Some("other=1")).unwrap_err().why.contains("/login"));
        assert_eq!(g.token(Some("Basic abc"), None).unwrap_err().status, 401);
    }

    #[test]
    fn only_files_inside_the_captures_folder_are_named() {
        let t = tempfile::tempdir().unwrap();
        let caps = t.path().join("caps");
        std::fs::create_dir_all(caps.join("capture-1")).unwrap();
        std::fs::write(caps.join("capture-1/manifest.json"), "{}").unwrap();
        std::fs::write(t.path().join("secret"), "x").unwrap();
        std::os::unix::fs::symlink(t.path().join("secret"), caps.join("capture-1/link")).unwrap();
        assert!(capture_file(&caps, "capture-1", "manifest.json").is_ok());
        for (id, file) in [
            ("..", "secret"),
            ("capture-1", ".."),
            ("capture-1/../..", "secret"),
            ("%2e%2e", "secret"),
            ("capture-1", "../secret"),
            ("", "x"),
        ] {
            assert_eq!(capture_file(&caps, id, file).unwrap_err().status, 400, "{id}/{file}");
        }
        assert_eq!(
            capture_file(&caps, "capture-1", "link").unwrap_err().status,
            404,
            "a link out"
        );
        assert_eq!(
            capture_file(&caps, "capture-2", "manifest.json").unwrap_err().status,
            404
        );
    }

    #[test]
    fn the_rate_refills() {
        let r = Rate::new(10.0, 2.0);
        let (ip, t) = ("127.0.0.1".parse().unwrap(), Instant::now());
        assert!(r.allow(ip, t).is_ok() && r.allow(ip, t).is_ok());
        assert_eq!(r.allow(ip, t).unwrap_err().status, 429);
        assert!(r.allow(ip, t + Duration::from_millis(150)).is_ok(), "refilled at 10/s");
    }
}
