//! The API: newline-delimited JSON over a Unix socket. One request per
//! line, one reply per line; `subscribe` turns the connection into an event
//! stream. Every reply has `"ok"`; a failure has `"error"` (the cause and the
//! fix) and the connection stays open.
//!
//! ```text
//! → {"cmd":"status"}
//! ← {"ok":true,"state":"idle","queued":0,"running":null,"captures":3,...}
//! → {"cmd":"capture","auto":false,"stops":["1/200","1/30","1/2"]}
//! ← {"ok":true,"job":"job-4","queued":0}
//! → {"cmd":"nope"}
//! ← {"ok":false,"error":"unknown command \"nope\": use status, capture, calibrate, list, get, cancel or subscribe"}
//! ```

use serde::Deserialize;

/// A request.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "cmd", rename_all = "lowercase", deny_unknown_fields)]
pub enum Request {
    /// The daemon's state: idle or capturing, the queue, counts.
    Status,
    /// Queue a capture; `stops` (exposures as in the config, e.g. "1/200")
    /// and `auto` override the config's plan for this job.
    Capture {
        /// Derive the stops by metering.
        #[serde(default)]
        auto: Option<bool>,
        /// The stops, in the config's syntax.
        #[serde(default)]
        stops: Option<Vec<String>>,
    },
    /// Calibrate the camera live (queued like a capture; the camera is
    /// the capture thread's): `board` as `lightprobe calibrate --board`,
    /// `views` distinct views (default 20). Writes `calibration-<job>/
    /// camera.yml` in the captures folder.
    Calibrate {
        /// `chessboard:COLSxROWS:SQUARE_M` or `charuco:…`.
        board: String,
        /// Views to collect.
        #[serde(default)]
        views: Option<usize>,
    },
    /// The captures on disk: complete and failed.
    List,
    /// One capture's manifest.
    Get {
        /// Its folder name, as `list` gives it.
        id: String,
    },
    /// Cancel a job: the running one, or a queued one by id.
    Cancel {
        /// The job; none: the running one.
        #[serde(default)]
        id: Option<String>,
    },
    /// Stream events (progress, captures, new illumination) on this
    /// connection from now on.
    Subscribe,
}

/// The commands, for messages.
pub const COMMANDS: &str = "status, capture, calibrate, list, get, cancel or subscribe";

/// Parses one request line (without its newline). Errors name the cause
/// and the fix; nothing here panics on any input.
pub fn parse(line: &[u8], limit: usize) -> Result<Request, String> {
    if line.len() > limit {
        return Err(format!(
            "request of {} bytes is over the {limit}-byte limit (service.max_request_bytes)",
            line.len()
        ));
    }
    let text = std::str::from_utf8(line).map_err(|_| "the request is not UTF-8 text".to_string())?;
    let value: serde_json::Value = serde_json::from_str(text.trim())
        .map_err(|e| format!("malformed JSON ({e}): send one object per line, e.g. {{\"cmd\":\"status\"}}"))?;
    let cmd = match value.get("cmd") {
        Some(serde_json::Value::String(c)) => c.clone(),
        Some(_) => return Err("\"cmd\" must be a string".into()),
        None if value.is_object() => return Err(format!("no \"cmd\": use {COMMANDS}")),
        None => return Err("a request is a JSON object, e.g. {\"cmd\":\"status\"}".into()),
    };
    let known = ["status", "capture", "calibrate", "list", "get", "cancel", "subscribe"];
    if !known.contains(&cmd.as_str()) {
        return Err(format!("unknown command {cmd:?}: use {COMMANDS}"));
    }
    let req: Request = serde_json::from_value(value).map_err(|e| format!("bad {cmd:?} request: {e}"))?;
    if let Request::Capture { stops: Some(stops), .. } = &req {
        if stops.is_empty() || stops.len() > 64 {
            return Err("capture: stops must list 1 to 64 exposures".into());
        }
        for (i, s) in stops.iter().enumerate() {
            crate::units::parse_exposure(s).map_err(|m| format!("capture: stops[{i}] {s:?}: {m}"))?;
        }
    }
    if let Request::Calibrate { board, views } = &req {
        if views.is_some_and(|v| !(4..=200).contains(&v)) {
            return Err("calibrate: views must be 4 to 200".into());
        }
        #[cfg(feature = "opencv")]
        crate::calib::Board::parse(board).map_err(|e| format!("calibrate: {e}"))?;
        #[cfg(not(feature = "opencv"))]
        let _ = board;
    }
    Ok(req)
}

/// `{"ok":false,"error":...}`.
pub fn error(message: &str) -> serde_json::Value {
    serde_json::json!({ "ok": false, "error": message })
}
