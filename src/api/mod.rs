//! The daemon's protocol types (ground level: every layer may use them).
//!
//! `lightprobe serve` speaks newline-delimited JSON over a Unix socket. A
//! client writes one [`Call`] per line — a [`Request`] (tagged by `"cmd"`)
//! and, optionally, a correlation value [`Req`] under `"req"` — and reads one
//! [`Reply`] per line: `"ok"`, the `"req"` echoed, and the [`Answer`]'s
//! fields. After `subscribe` the connection streams [`Event`]s (tagged by
//! `"event"`), one per line, until it closes.
//!
//! These types are the protocol: the daemon (`service`) builds them and
//! serialises them, `lightprobe ctl` sends [`Request`]s and parses
//! [`Reply`]s and [`Event`]s, and the renderer's feed
//! (`render::live::subscribe`) parses [`Event::Illumination`].
//!
//! ```text
//! → {"cmd":"capture","stops":["1/200","1/30","1/2"],"req":7}
//! ← {"ahead":0,"job":"job-1","ok":true,"req":7}
//! → {"cmd":"subscribe"}
//! ← {"ok":true,"subscribed":true}
//! ← {"event":"job","id":"job-1","status":"started"}
//! ```
//!
//! A job can wait for the operator: with an ND filter fitted by hand
//! (`[filter] kind = "prompt"`) it is `waiting` with [`JobEvent::nd_od`]
//! (and [`Running::nd_od`] in `status`) until a [`Request::Confirm`] for it:
//!
//! ```text
//! ← {"event":"job","id":"job-1","nd_od":3.0,"reason":"fit ND 3.0 (transmission 1e-3)","status":"waiting"}
//! → {"cmd":"confirm","id":"job-1"}
//! ← {"confirmed":"job-1","ok":true}
//! ← {"event":"job","id":"job-1","reason":"confirmed: fit ND 3.0 (transmission 1e-3)","status":"started"}
//! ```
//!
//! Key order carries no meaning (the daemon writes keys sorted); a client
//! must accept keys it does not know, so fields may be added to a reply or
//! an event without breaking it.

mod aim;
mod event;
mod reply;
mod request;
mod summary;

#[cfg(test)]
pub(crate) mod tests;

pub use aim::{Aim, AimSource, ClipAt, Coverage, Landed};
pub use event::{CalibrationResult, DeviceState, Event, JobEvent, JobStatus, Progress};
pub use reply::{
    Answer, CameraStatus, CaptureEntry, CaptureState, DaemonState, DaemonStatus, DiskStatus, Reply, Running,
    ShutterStatus,
};
pub use request::{Call, Req, Request};
