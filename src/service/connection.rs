//! The API socket and its connections: binding the socket (mode 0660, its
//! group, a stale one replaced), one thread per client reading request
//! lines ([`super::proto::parse_call`]) and writing one [`Reply`] each, with
//! the request's `req` echoed, and a subscribed connection's event stream.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;

use super::proto::{self, reply_line};
use super::server::Service;
use crate::api::{Answer, Reply, Request};
use crate::error::Error;

impl Service {
    /// Binds the socket (mode 0660, `service.socket_group`), replacing a
    /// stale one, and serves connections until the process ends; `ready`
    /// runs once it listens.
    pub fn serve(&self, ready: impl FnOnce()) -> Result<(), Error> {
        let path = self.cfg.resolve(&self.cfg.service.socket);
        let listener = bind(&path, &self.cfg.service.socket_group)?;
        ready();
        for conn in listener.incoming() {
            match conn {
                Ok(stream) => {
                    let s = self.clone();
                    let _ = std::thread::Builder::new()
                        .name("client".into())
                        .spawn(move || s.connection(stream));
                }
                Err(e) => tracing::warn!("accept failed: {e}"),
            }
        }
        Ok(())
    }

    /// One client: a reply per request line until it closes, or events
    /// after `subscribe`.
    fn connection(&self, stream: UnixStream) {
        let Ok(mut writer) = stream.try_clone() else {
            return;
        };
        let limit = self.cfg.service.max_request_bytes;
        let mut reader = BufReader::new(stream);
        loop {
            let mut line = Vec::new();
            match (&mut reader).take(limit as u64 + 1).read_until(b'\n', &mut line) {
                Ok(0) | Err(_) => return,
                Ok(_) => {}
            }
            let complete = line.last() == Some(&b'\n');
            if !complete && line.len() > limit {
                // Over the limit: refuse, and skip the rest of that line
                // (unread, so it has no `req` to echo).
                let mut rest = Vec::new();
                let _ = reader.read_until(b'\n', &mut rest);
                let reply = Reply::to(
                    None,
                    Answer::error(format!(
                        "request over the {limit}-byte limit (service.max_request_bytes)"
                    )),
                );
                if writeln!(writer, "{}", reply_line(&reply)).is_err() {
                    return;
                }
                continue;
            }
            let body = line.strip_suffix(b"\n").unwrap_or(&line);
            if body.iter().all(u8::is_ascii_whitespace) {
                continue;
            }
            let reply = match proto::parse_call(body, limit) {
                Ok(call) if call.request == Request::Subscribe => {
                    let events = self.subscribe();
                    let reply = Reply::to(call.req, self.handle(&Request::Subscribe));
                    if writeln!(writer, "{}", reply_line(&reply)).is_err() {
                        return;
                    }
                    for event in events {
                        if writeln!(writer, "{event}").is_err() {
                            return;
                        }
                    }
                    return;
                }
                Ok(call) => Reply::to(call.req, self.handle(&call.request)),
                Err(refused) => refused.reply(),
            };
            if writeln!(writer, "{}", reply_line(&reply)).is_err() {
                return;
            }
        }
    }
}

/// Binds `path`: a socket file nobody answers on is stale and replaced; a
/// live one is an error (another daemon).
fn bind(path: &Path, group: &str) -> Result<UnixListener, Error> {
    if path.exists() {
        if UnixStream::connect(path).is_ok() {
            return Err(Error::bad_input(
                path,
                "another lightprobe daemon is listening here: stop it, or set service.socket",
            ));
        }
        let _ = std::fs::remove_file(path);
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create the socket's folder", dir, e))?;
    }
    let listener = UnixListener::bind(path).map_err(|e| Error::io("cannot bind the API socket", path, e))?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660))
        .map_err(|e| Error::io("cannot set the socket's mode", path, e))?;
    if !group.is_empty() {
        let gid = group_id(group)
            .ok_or_else(|| Error::invalid("service.socket_group", format!("no group {group:?} in /etc/group")))?;
        std::os::unix::fs::chown(path, None, Some(gid))
            .map_err(|e| Error::io("cannot give the socket to its group", path, e))?;
    }
    Ok(listener)
}

/// A group's id from its number or its name in /etc/group.
fn group_id(group: &str) -> Option<u32> {
    if let Ok(n) = group.parse() {
        return Some(n);
    }
    let text = std::fs::read_to_string("/etc/group").ok()?;
    text.lines().find_map(|l| {
        let mut f = l.split(':');
        (f.next() == Some(group)).then(|| f.nth(1)?.parse().ok()).flatten()
    })
}
