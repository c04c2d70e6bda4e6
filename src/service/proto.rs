//! The wire: newline-delimited JSON over a Unix socket, in the types of
//! [`crate::api`]. One request per line, one reply per line; `subscribe`
//! turns the connection into an event stream. Every reply has `"ok"`; a
//! failure has `"error"` (the cause and the fix) and the connection stays
//! open. A request may carry `"req"` (a string or a number), which its
//! reply echoes — error replies included, once the line is a JSON object
//! with a readable `"req"`.
//!
//! What the daemon writes, verbatim (keys sorted):
//!
//! ```text
//! → {"cmd":"status"}
//! ← {"camera":null,"done":0,"failed":0,"ok":true,"processing":[],"queued":[],"running":null,"state":"idle","uptime_s":0.5,"version":"0.1.0"}
//! → {"cmd":"capture","auto":false,"stops":["1/200","1/30","1/2"],"req":"a1"}
//! ← {"ahead":0,"job":"job-1","ok":true,"req":"a1"}
//! → {"cmd":"cancel","id":"job-9","req":2}
//! ← {"error":"no such job running or queued (status lists them)","ok":false,"req":2}
//! → {"cmd":"confirm","id":"job-3"}
//! ← {"confirmed":"job-3","ok":true}
//! → {"cmd":"nope"}
//! ← {"error":"unknown command \"nope\": use status, capture, calibrate, list, get, delete, cancel, confirm, aim or subscribe","ok":false}
//! ```

use serde::Serialize;
use serde_json::Value;

use crate::api::{Answer, Call, Reply, Req, Request};

/// The commands, for messages.
pub const COMMANDS: &str = "status, capture, calibrate, list, get, delete, cancel, confirm, aim or subscribe";

/// A refused request line: why, and the `req` to echo when the line got far
/// enough to have one.
#[derive(Clone, Debug, PartialEq)]
pub struct Refusal {
    /// The request's `"req"`, if it could be read.
    pub req: Option<Req>,
    /// The cause and the fix.
    pub message: String,
}

impl Refusal {
    /// The error reply.
    pub fn reply(self) -> Reply {
        Reply::to(self.req, Answer::Error { error: self.message })
    }
}

/// Parses one request line (without its newline) into the request and its
/// `req`. Errors name the cause and the fix; nothing here panics on any
/// input.
pub fn parse_call(line: &[u8], limit: usize) -> Result<Call, Refusal> {
    let refuse = |req: &Option<Req>, message: String| Refusal {
        req: req.clone(),
        message,
    };
    if line.len() > limit {
        return Err(refuse(
            &None,
            format!(
                "request of {} bytes is over the {limit}-byte limit (service.max_request_bytes)",
                line.len()
            ),
        ));
    }
    let text = std::str::from_utf8(line).map_err(|_| refuse(&None, "the request is not UTF-8 text".into()))?;
    let value: Value = serde_json::from_str(text.trim()).map_err(|e| {
        refuse(
            &None,
            format!("malformed JSON ({e}): send one object per line, e.g. {{\"cmd\":\"status\"}}"),
        )
    })?;
    let Value::Object(mut object) = value else {
        return Err(refuse(
            &None,
            "a request is a JSON object, e.g. {\"cmd\":\"status\"}".into(),
        ));
    };
    let req =
        Req::take(&mut object).map_err(|e| refuse(&None, format!("\"req\" must be a string or a number ({e})")))?;
    let cmd = match object.get("cmd") {
        Some(Value::String(c)) => c.clone(),
        Some(_) => return Err(refuse(&req, "\"cmd\" must be a string".into())),
        None => return Err(refuse(&req, format!("no \"cmd\": use {COMMANDS}"))),
    };
    let known = [
        "status",
        "capture",
        "calibrate",
        "list",
        "get",
        "delete",
        "cancel",
        "confirm",
        "aim",
        "subscribe",
    ];
    if !known.contains(&cmd.as_str()) {
        return Err(refuse(&req, format!("unknown command {cmd:?}: use {COMMANDS}")));
    }
    let request: Request =
        serde_json::from_value(Value::Object(object)).map_err(|e| refuse(&req, format!("bad {cmd:?} request: {e}")))?;
    check(&request).map_err(|m| refuse(&req, m))?;
    Ok(Call { req, request })
}

/// [`parse_call`] for the request alone.
pub fn parse(line: &[u8], limit: usize) -> Result<Request, String> {
    parse_call(line, limit).map(|c| c.request).map_err(|r| r.message)
}

/// What serde cannot check: the stops parse, the label, the position, the
/// view count, the board.
fn check(request: &Request) -> Result<(), String> {
    if let Request::Capture { label, position_m, .. } = request {
        if let Some(l) = label {
            if l.chars().count() > 200 || l.chars().any(char::is_control) {
                return Err("capture: label must be at most 200 characters, none of them control characters".into());
            }
        }
        if position_m.is_some_and(|p| p.iter().any(|v| !v.is_finite() || v.abs() > 1e6)) {
            return Err("capture: position_m must be three finite numbers (metres)".into());
        }
    }
    if let Request::Capture { stops: Some(stops), .. } = request {
        if stops.is_empty() || stops.len() > 64 {
            return Err("capture: stops must list 1 to 64 exposures".into());
        }
        for (i, s) in stops.iter().enumerate() {
            crate::units::parse_exposure(s).map_err(|m| format!("capture: stops[{i}] {s:?}: {m}"))?;
        }
    }
    if let Request::Calibrate { board, views } = request {
        if views.is_some_and(|v| !(4..=200).contains(&v)) {
            return Err("calibrate: views must be 4 to 200".into());
        }
        #[cfg(feature = "opencv")]
        crate::calib::Board::parse(board).map_err(|e| format!("calibrate: {e}"))?;
        #[cfg(not(feature = "opencv"))]
        let _ = board;
    }
    Ok(())
}

/// A reply or an event as one line (without its newline), as the daemon
/// has always written them: through [`serde_json::Value`], whose map keeps
/// keys sorted.
pub fn line(message: &impl Serialize) -> Result<String, serde_json::Error> {
    serde_json::to_value(message).map(|v| v.to_string())
}

/// A reply's line; a reply that cannot be serialised (it cannot happen
/// with the api's types) becomes an error reply, so the client is answered.
pub fn reply_line(reply: &Reply) -> String {
    line(reply).unwrap_or_else(|e| {
        tracing::error!("cannot serialise a reply: {e}");
        let error = Reply::to(
            reply.req.clone(),
            Answer::error(format!("the reply could not be written: {e}")),
        );
        line(&error).unwrap_or_else(|_| r#"{"error":"the reply could not be written","ok":false}"#.into())
    })
}
