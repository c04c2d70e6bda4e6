//! `manifest.json`: what a capture did, frame by frame.
//!
//! Written atomically, last, into the capture folder; `status` is
//! `complete` only when every frame was written. The HDR merge reads the
//! `frames` list (file, applied exposure, gain, ND transmission).

use std::path::Path;
use std::time::SystemTime;

use serde::{Deserialize, Serialize};

use crate::error::Error;

/// Serialises a [`Duration`] as seconds (f64).
pub mod secs {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::time::Duration;

    /// Serialise.
    pub fn serialize<S: Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(d.as_secs_f64())
    }
    /// Deserialise.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
        let v = f64::deserialize(d)?;
        Duration::try_from_secs_f64(v).map_err(serde::de::Error::custom)
    }
}

/// Capture status.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Every frame and the manifest were written.
    Complete,
    /// The capture stopped with an error; frames present are kept for forensics.
    Failed,
}

/// One saved frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    /// File name inside the capture folder.
    pub file: String,
    /// Index of its stop in `plan.stops`.
    pub stop: usize,
    /// Stop label (`2 s (10×1/5 s)`).
    pub stop_label: String,
    /// Index within a stack (0 if not stacked).
    pub stack_index: u32,
    /// Exposure asked for this frame, seconds.
    pub requested_exposure_s: f64,
    /// Exposure the camera applied, seconds (EXIF for a DSLR).
    pub exposure_s: f64,
    /// Exposure recorded in the frame's EXIF, if any.
    pub reported_exposure_s: Option<f64>,
    /// Gain asked for.
    pub requested_gain: f64,
    /// Gain applied.
    pub gain: f64,
    /// ND optical density in the light path.
    pub nd_od: f64,
    /// ND transmission (10^−OD); the merge uses exposure × gain × transmission.
    pub nd_transmission: f64,
    /// Device sequence number.
    pub seq: u64,
    /// Device timestamp, seconds since the stream started.
    pub timestamp_s: f64,
    /// Frames between the exposure change and the stop's first frame:
    /// drained and skipped, or (a change written ahead by the pipelined
    /// bracket) the queue and latency, spent on the previous stop's frames.
    pub settle_frames_skipped: u32,
    /// Settle attempts (1, or 2 after a retry).
    pub settle_attempts: u32,
    /// Fraction of ball samples clipped.
    pub clipped_fraction: f64,
    /// Fraction of ball samples dark.
    pub dark_fraction: f64,
    /// Bits per sample in the file.
    pub bit_depth: u8,
}

impl FrameRecord {
    /// Effective exposure, seconds: time × gain × ND transmission.
    pub fn effective_exposure_s(&self) -> f64 {
        self.exposure_s * self.gain * self.nd_transmission
    }
}

/// The frame a probe's pose is given in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProbeFrame {
    /// The world frame (the rig's pose from the config).
    #[default]
    World,
    /// The frame of the ArUco marker found in the capture's frames.
    Marker,
}

/// Where the probe was.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProbePose {
    /// `world` or `marker`.
    pub frame: ProbeFrame,
    /// Ball centre, metres.
    pub position_m: [f64; 3],
    /// Yaw, pitch, roll, degrees.
    pub orientation_deg: [f64; 3],
    /// Ball diameter, metres.
    pub ball_diameter_m: f64,
    /// Ball circle in the image (cx, cy, r), pixels.
    pub ball_circle: Option<[f64; 3]>,
    /// Where the ball circle came from: `config` (`probe.ball_circle`) or
    /// `detected` (in the merged radiance).
    pub source: String,
    /// Mirror reflectance the unwrap divided by, per channel.
    #[serde(default)]
    pub reflectance: Option<[f64; 3]>,
    /// `config` or `measured`.
    #[serde(default)]
    pub reflectance_source: Option<String>,
    /// Where the position and orientation came from: `config` or
    /// `marker <id>`.
    #[serde(default)]
    pub pose_source: Option<String>,
    /// `operator` when the capture was given its position (`capture
    /// --position`, the daemon's `position_m`): that position is kept as
    /// given, whatever the placement estimates.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_source: Option<String>,
    /// Where the camera intrinsics the unwrap used came from: the
    /// `camera.yml` path, or `none` (orthographic unwrap).
    #[serde(default)]
    pub intrinsics_source: Option<String>,
    /// The ball's centre in the camera frame (metres), from its circle and
    /// the intrinsics, when the camera is calibrated.
    #[serde(default)]
    pub ball_cam_m: Option<[f64; 3]>,
    /// Camera → probe frame rotation (Rodrigues vector, radians).
    #[serde(default)]
    pub world_from_cam_rvec: Option<[f64; 3]>,
}

/// The folder name of a capture started at `stamp` on camera `camera_id`:
/// `capture-<stamp>-<id>`, with every character of the id other than ASCII
/// letters, digits, `.`, `_` and `-` made `-` (a V4L2 id is a device path,
/// `/dev/video0`, whose slashes would nest folders), runs of them one `-`,
/// and none at the ends.
pub fn capture_folder_name(stamp: &str, camera_id: &str) -> String {
    let mut id = String::new();
    for c in camera_id.chars() {
        let c = if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') {
            c
        } else {
            '-'
        };
        if !(c == '-' && (id.is_empty() || id.ends_with('-'))) {
            id.push(c);
        }
    }
    let id = id.trim_end_matches('-');
    let id = if id.is_empty() || id.chars().all(|c| c == '.') {
        "camera"
    } else {
        id
    };
    format!("capture-{stamp}-{id}")
}

/// Whether `dir` is a finished, complete capture folder: named
/// `capture-*` (not a `.staging-` one, not `.failed`) with a manifest that
/// says `complete`.
pub fn is_complete_capture(dir: &std::path::Path) -> bool {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    name.starts_with("capture-")
        && !name.ends_with(".failed")
        && Manifest::read(&dir.join("manifest.json")).is_ok_and(|m| m.status == Status::Complete)
}

/// Timing of the bracket.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Wall-clock seconds the bracket took here.
    pub wall_s: f64,
    /// Sum of kept exposure times plus settle frames × frame interval: the
    /// physical minimum for this plan on this camera.
    pub physical_min_s: f64,
    /// Frames read from the camera in all (kept, settle, drained, checks).
    pub frames_read: u64,
}

/// The manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format tag.
    pub format: String,
    /// Complete or failed.
    pub status: Status,
    /// The error, for a failed capture.
    pub error: Option<String>,
    /// UTC time the capture started, ISO 8601.
    pub created_utc: String,
    /// lightprobe version.
    pub lightprobe_version: String,
    /// Camera identity, limits and backend.
    pub camera: serde_json::Value,
    /// Camera profile used (settle frames, response).
    pub profile: serde_json::Value,
    /// Lens f-number.
    pub f_number: f64,
    /// The plan, with its decisions and warnings.
    pub plan: serde_json::Value,
    /// Saved frames.
    pub frames: Vec<FrameRecord>,
    /// Everything the operator should know.
    pub warnings: Vec<String>,
    /// The probe's placement.
    pub probe: ProbePose,
    /// Timing.
    pub timing: Timing,
    /// The operator's name for the capture (`capture --label`, the
    /// daemon's `capture` request).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// How the radiance map was made: the response model and the noise
    /// model, with their sources.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hdr: Option<HdrRecord>,
}

/// How a capture's radiance map was made.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HdrRecord {
    /// The response model (`free-form`, `spline/4`, `linear`).
    pub response_model: String,
    /// Why the data chose it.
    pub response_choice: Option<String>,
    /// `measured` (from the capture's repeated stops), `profile` (the
    /// camera profile's), or `assumed` (the simulator's default sensor).
    pub noise_source: String,
    /// Electrons at full scale the merge used.
    pub full_well_e: Option<f64>,
    /// Its standard error, when measured.
    pub full_well_se: Option<f64>,
    /// Read noise, electrons, the merge used.
    pub read_noise_e: Option<f64>,
    /// Its standard error, when measured.
    pub read_noise_se: Option<f64>,
    /// The noise model, in a line.
    pub noise: String,
    /// Observations left out as outliers, per frame, in a line (empty:
    /// none).
    pub outliers: String,
}

impl Manifest {
    /// The best-exposed frame: the fewest ball samples clipped plus dark
    /// (the preview's exposure, where a marker is looked for).
    pub fn best_exposed_frame(&self) -> Option<&FrameRecord> {
        self.frames
            .iter()
            .min_by(|a, b| (a.clipped_fraction + a.dark_fraction).total_cmp(&(b.clipped_fraction + b.dark_fraction)))
    }

    /// Writes `manifest.json` atomically.
    pub fn write(&self, dir: &Path) -> Result<(), Error> {
        let json = serde_json::to_vec_pretty(self).map_err(|e| Error::bad_input(dir, format!("manifest: {e}")))?;
        crate::io::atomic::write_atomic(&dir.join("manifest.json"), &json)
    }

    /// Reads a manifest.
    pub fn read(path: &Path) -> Result<Manifest, Error> {
        let bytes = std::fs::read(path).map_err(|e| Error::io("cannot read", path, e))?;
        serde_json::from_slice(&bytes).map_err(|e| Error::bad_input(path, format!("not a lightprobe manifest: {e}")))
    }
}

/// Formats a system time as ISO 8601 UTC (`2026-12-13T07:52:24Z`).
pub fn iso8601(t: SystemTime) -> String {
    let (y, m, d, h, mi, s) = crate::units::utc_fields(t);
    format!("{y:04}-{m:02}-{d:02}T{h:02}:{mi:02}:{s:02}Z")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capture_folder_names_are_one_folder_whatever_the_camera_id() {
        assert_eq!(capture_folder_name("20261221T1", "sim-1"), "capture-20261221T1-sim-1");
        assert_eq!(
            capture_folder_name("20261221T1", "/dev/video0"),
            "capture-20261221T1-dev-video0"
        );
        assert_eq!(
            capture_folder_name("T", "/dev/v4l/by-id/usb-046d_C920 #1"),
            "capture-T-dev-v4l-by-id-usb-046d_C920-1"
        );
        for id in ["", "/", "..", "a/../b"] {
            let n = capture_folder_name("T", id);
            assert!(
                !n.contains('/') && !n.ends_with('-') && n != "capture-T-..",
                "{id:?} → {n}"
            );
        }
    }
    use std::time::{Duration, UNIX_EPOCH};

    #[test]
    fn iso8601_known_dates() {
        assert_eq!(iso8601(UNIX_EPOCH), "1970-01-01T00:00:00Z");
        assert_eq!(
            iso8601(UNIX_EPOCH + Duration::from_secs(951_782_400)),
            "2000-02-29T00:00:00Z"
        );
        assert_eq!(
            iso8601(UNIX_EPOCH + Duration::from_secs(1_796_975_544)),
            "2026-12-11T07:52:24Z"
        );
    }
}
