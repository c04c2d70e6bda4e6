//! What a subscribed connection streams: [`Event`]s, tagged by `"event"`.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::aim::{Coverage, Landed};

/// One event on a subscribed connection: `{"event":"job","id":"job-1",
/// "status":"started"}`. Events carry no `"req"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "lowercase")]
pub enum Event {
    /// A job changed state.
    Job(JobEvent),
    /// A running job's progress.
    Progress {
        /// The job's id.
        id: String,
        /// How far it is.
        #[serde(flatten)]
        progress: Progress,
    },
    /// A new capture's illumination, for the renderer: written and
    /// complete before the event is sent.
    Illumination {
        /// The capture's folder name.
        capture: String,
        /// The capture's folder.
        dir: PathBuf,
        /// The ball's position (probe frame), metres.
        position_m: [f64; 3],
        /// Its diffuse map (`diffuse.exr`, E/π by normal).
        diffuse: PathBuf,
    },
    /// A live calibration's result (before its job's `done`).
    Calibration {
        /// The job's id.
        id: String,
        /// What it found.
        result: CalibrationResult,
    },
    /// The camera's USB device changed.
    Device {
        /// Which device: `camera`.
        device: String,
        /// What happened.
        state: DeviceState,
        /// The device (`VID:PID (bus B address A)`).
        usb: String,
    },
    /// The daemon is shutting down (SIGTERM, SIGINT).
    Stopping,
}

impl Event {
    /// The job an event is about, if it is about one.
    pub fn job_id(&self) -> Option<&str> {
        match self {
            Event::Job(JobEvent { id, .. }) | Event::Progress { id, .. } | Event::Calibration { id, .. } => Some(id),
            Event::Illumination { .. } | Event::Device { .. } | Event::Stopping => None,
        }
    }
}

/// A job changed state: `{"event":"job","id":"job-1","status":"done",
/// "capture":"capture-…"}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobEvent {
    /// The job's id.
    pub id: String,
    /// Its new state.
    pub status: JobStatus,
    /// The capture's folder name: with `processing`, and with `done` for a
    /// capture (not for a calibration).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capture: Option<String>,
    /// Why, with `failed`, and with `cancelled` once the job had started.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Why, with `waiting` and `retrying`; what to do, when the operator
    /// must fit a filter (`fit ND 3.0 (transmission 1e-3)`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// With `waiting`: the ND filter the operator must fit, as an optical
    /// density (0: take the filter off); the job waits for a `confirm`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nd_od: Option<f64>,
}

impl JobEvent {
    /// A job's new state, with no capture, error or reason.
    pub fn new(id: impl Into<String>, status: JobStatus) -> JobEvent {
        JobEvent {
            id: id.into(),
            status,
            capture: None,
            error: None,
            reason: None,
            nd_od: None,
        }
    }
}

/// A job's state in a [`JobEvent`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    /// Accepted, waiting for the camera.
    Queued,
    /// It has the camera.
    Started,
    /// It waits: for the camera, off the USB bus (`reason`); or, with
    /// `nd_od`, for the operator to fit that ND filter and `confirm` it
    /// (`reason` says what to do). A confirmed job goes back to `started`.
    Waiting,
    /// An attempt failed; it runs once more (`reason`).
    Retrying,
    /// The bracket is shot; HDR, illumination and preview run (`capture`).
    Processing,
    /// Finished (a final state).
    Done,
    /// Failed with `error` (a final state).
    Failed,
    /// Cancelled (a final state).
    Cancelled,
}

impl JobStatus {
    /// Whether no further event follows for the job.
    pub fn is_final(self) -> bool {
        matches!(self, JobStatus::Done | JobStatus::Failed | JobStatus::Cancelled)
    }
}

/// How far a running job is, in an [`Event::Progress`]; on the wire its
/// fields sit beside `"id"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Progress {
    /// A capture's stop has landed (its first frame is kept). First: a
    /// starting stop's fields are a subset of these.
    Landed(Box<Landed>),
    /// A capture starts stop `stop` (from 0) of `stops`.
    Stop {
        /// The stop's index.
        stop: usize,
        /// Stops in the bracket.
        stops: usize,
        /// Its exposure, e.g. `1/200 s`.
        label: String,
    },
    /// A live calibration has `views` distinct views of the `of` it wants.
    Views {
        /// Views so far.
        views: usize,
        /// Views wanted.
        of: usize,
        /// Where the board has been, and where the next view is needed.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        coverage: Option<Coverage>,
    },
}

/// What a live calibration found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationResult {
    /// Its folder (`calibration-<job>`, holding `camera.yml`).
    pub dir: PathBuf,
    /// Focal length x, px.
    pub fx: f64,
    /// Focal length y, px.
    pub fy: f64,
    /// Principal point x, px.
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
    /// RMS reprojection error, px.
    pub rms_px: f64,
    /// Views with the board found.
    pub views: usize,
}

/// What happened to a USB device, in an [`Event::Device`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceState {
    /// It left the bus.
    Removed,
    /// It appeared on the bus.
    Arrived,
    /// The daemon reset its port.
    Reset,
}
