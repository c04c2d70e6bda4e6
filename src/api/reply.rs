//! What the daemon answers: one [`Reply`] per request, `"ok"` and the
//! echoed `"req"` beside the [`Answer`]'s own fields.

use serde::de::{Deserializer, Error as _};
use serde::{Deserialize, Serialize, Serializer};
use serde_json::Value;

use super::aim::Aim;
use super::event::Event;
use super::request::Req;

/// The reply to one request: `{"ok":true,"req":…,<the answer's fields>}`.
/// `"ok"` is `false` exactly for [`Answer::Error`]; `"req"` is there when
/// the request carried one.
#[derive(Clone, Debug, PartialEq)]
pub struct Reply {
    /// The request's `"req"`, echoed.
    pub req: Option<Req>,
    /// What the daemon says.
    pub answer: Answer,
}

impl Reply {
    /// A reply to a request that carried `req`.
    pub fn to(req: Option<Req>, answer: Answer) -> Reply {
        Reply { req, answer }
    }

    /// Whether the request was done (`"ok"` on the wire).
    pub fn ok(&self) -> bool {
        !matches!(self.answer, Answer::Error { .. })
    }
}

/// The body of a [`Reply`], one variant per kind of answer. On the wire the
/// variant is known by its fields (replies have no tag).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Answer {
    /// To `status` (boxed: it is by far the largest answer).
    Status(Box<DaemonStatus>),
    /// To `capture` and `calibrate`: the job is queued.
    Queued {
        /// The job's id (`job-N`).
        job: String,
        /// Jobs before it: queued, running or being processed.
        ahead: usize,
    },
    /// To `list`: every finished capture, oldest first.
    List {
        /// The captures.
        captures: Vec<CaptureEntry>,
    },
    /// To `get`: one capture's manifest.
    Get {
        /// The capture's folder name, as asked.
        capture: String,
        /// Its `manifest.json`, as written.
        manifest: Value,
        /// Its files (`GET /captures/ID/FILE` over HTTP), sorted; folders
        /// as `frames/`.
        #[serde(default)]
        files: Vec<String>,
    },
    /// To `aim`: the live preview's latest measurement.
    Aim {
        /// It.
        aim: Box<Aim>,
    },
    /// To `cancel`: the job whose cancel flag is now set.
    Cancelled {
        /// Its id.
        cancelled: String,
    },
    /// To `confirm`: the waiting job goes on.
    Confirmed {
        /// Its id.
        confirmed: String,
    },
    /// To `delete`: the capture is gone.
    Deleted {
        /// Its folder name.
        deleted: String,
    },
    /// To `subscribe`: events follow on this connection.
    Subscribed {
        /// Always `true`.
        subscribed: bool,
    },
    /// Any refused request (`"ok":false`): the cause and the fix.
    Error {
        /// What went wrong, and what to do.
        error: String,
    },
}

impl Answer {
    /// An error answer.
    pub fn error(message: impl Into<String>) -> Answer {
        Answer::Error { error: message.into() }
    }
}

/// The `status` answer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DaemonStatus {
    /// What the daemon is doing.
    pub state: DaemonState,
    /// The job on the camera, if any (`null` when none).
    pub running: Option<Running>,
    /// Jobs whose bracket is shot and being (or waiting to be) processed.
    pub processing: Vec<String>,
    /// Jobs waiting for the camera, in order.
    pub queued: Vec<String>,
    /// Jobs finished since start.
    pub done: u64,
    /// Jobs failed (or cancelled while running) since start.
    pub failed: u64,
    /// The camera's USB device, when it is watched (`null` when not).
    pub camera: Option<CameraStatus>,
    /// The serial shutter, for a DSLR (absent for a camera without one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shutter: Option<ShutterStatus>,
    /// The captures folder's disk (absent when it cannot be read).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disk: Option<DiskStatus>,
    /// The camera as last opened (by a job or the preview): its identity,
    /// size and control ranges (absent before the first opening).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controls: Option<Value>,
    /// Clients following the events (socket and HTTP).
    #[serde(default)]
    pub subscribers: usize,
    /// Seconds since the daemon started.
    pub uptime_s: f64,
    /// The daemon's version.
    pub version: String,
}

/// What the daemon is doing, for `status`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DaemonState {
    /// A job has the camera.
    Capturing,
    /// No job has the camera; a shot bracket is being processed.
    Processing,
    /// Nothing runs.
    Idle,
}

/// The job that has the camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Running {
    /// Its id.
    pub id: String,
    /// Its latest [`Event::Progress`] (`null` before the first).
    pub progress: Option<Event>,
    /// While it waits for the operator to fit an ND filter: that filter's
    /// optical density (0: take it off), until a `confirm`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nd_od: Option<f64>,
    /// While it waits for the operator: what to do, as its `waiting` event
    /// says.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub waiting: Option<String>,
}

/// The serial shutter of a DSLR rig. Its port is opened once, at the
/// daemon's start, and kept: opening it raises DTR and RTS, which fires a
/// directly wired shutter and resets a DTR-reset trigger, so `opens` above
/// 1 means the port was lost (an I/O error) and opened again.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShutterStatus {
    /// The port (its path, or `sim-shutter`).
    pub port: String,
    /// Whether it is open now.
    pub open: bool,
    /// Times it was opened since the daemon started.
    pub opens: u64,
    /// Shots the daemon fired.
    pub shots: u64,
    /// Times the port was lost (an I/O error) and closed.
    pub losses: u64,
    /// The last failed opening's or loss's error (`null`: none since the
    /// last opening).
    pub error: Option<String>,
    /// The simulated shutter only: the shots its simulated device saw, the
    /// open glitches' included (absent on real hardware, which cannot tell).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device_shots: Option<u64>,
}

/// The captures folder's room, for `status`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DiskStatus {
    /// Bytes free to the daemon on the folder's file system.
    pub free_bytes: u64,
    /// Finished captures in the folder (complete and failed).
    pub captures: usize,
    /// The mean size of the newest complete captures (up to five), bytes;
    /// absent before the first.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capture_bytes: Option<u64>,
    /// How many more captures of that size fit (absent before the first).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit: Option<u64>,
}

/// The camera's USB device as the daemon's watch sees it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraStatus {
    /// The `VID:PID` watched.
    pub usb: String,
    /// Whether it is on the bus.
    pub present: bool,
    /// Where it is (`VID:PID (bus B address A)`), while present.
    pub device: Option<String>,
    /// Times it appeared (the first listing counts).
    pub arrivals: u64,
    /// Times it left the bus.
    pub removals: u64,
    /// Port resets the daemon made.
    pub resets: u64,
    /// Why the bus cannot be listed, if it cannot.
    pub error: Option<String>,
}

/// One finished capture, as `list` gives it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaptureEntry {
    /// Its folder name (what `get` takes).
    pub id: String,
    /// Complete or failed.
    pub status: CaptureState,
    /// When it started, ISO 8601 UTC (absent without a readable manifest).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub created_utc: Option<String>,
    /// Frames in its manifest (absent without a readable manifest).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<usize>,
    /// A failed capture's error (`null` for a complete one).
    pub error: Option<String>,
    /// The operator's label, when the capture was given one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
}

/// A finished capture's status.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CaptureState {
    /// Every frame and the manifest were written.
    Complete,
    /// It failed, or was interrupted (`<name>.failed`).
    Failed,
}

impl Serialize for Reply {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Wire<'a> {
            ok: bool,
            #[serde(skip_serializing_if = "Option::is_none")]
            req: Option<&'a Req>,
            #[serde(flatten)]
            answer: &'a Answer,
        }
        Wire {
            ok: self.ok(),
            req: self.req.as_ref(),
            answer: &self.answer,
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for Reply {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Reply, D::Error> {
        #[derive(Deserialize)]
        struct Wire {
            ok: bool,
            #[serde(default)]
            req: Option<Req>,
            #[serde(flatten)]
            answer: Answer,
        }
        let w = Wire::deserialize(d)?;
        let reply = Reply {
            req: w.req,
            answer: w.answer,
        };
        if reply.ok() != w.ok {
            return Err(D::Error::custom(format!(
                "\"ok\":{} disagrees with the reply's fields",
                w.ok
            )));
        }
        Ok(reply)
    }
}
