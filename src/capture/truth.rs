//! The simulator's ground truth beside a capture, for benchmarks and tests
//! that compare with it outside the process (`tools/bench-hdr`):
//! - `truth.exr`: the per-pixel scene radiance (f32 RGB, the sensor's units:
//!   photo-electrons = radiance × exposure × transmission × sensitivity at f/2.4);
//! - `truth.json`: the sensor profile (full well, read noise, ADC and output
//!   bits, per-channel sensitivity, response curve) and, for each saved frame,
//!   what the sensor really applied (exposure, gain, ND transmission, mains
//!   flicker factor), enough to compute the photon-noise floor of any merge
//!   ([`crate::camera::sim::sensor::SensorParams::photon_noise_floor`]);
//!   and each object's pose in the world (the camera, the ball, the marker
//!   when the scene holds one), for scoring placement.

use std::path::Path;

use serde::Serialize;

use crate::camera::sim::sensor::SensorParams;
use crate::camera::sim::SimTruth;
use crate::error::Error;
use crate::manifest::Manifest;

/// `truth.json`.
#[derive(Serialize)]
struct TruthFile<'a> {
    format: &'static str,
    sensor: &'a SensorParams,
    objects: Objects,
    frames: Vec<FrameTruthRecord>,
}

/// Where the scene's objects are (world frame: Y up, metres).
#[derive(Serialize)]
struct Objects {
    world_from_cam: Pose,
    ball_centre_world_m: [f64; 3],
    ball_circle_px: [f64; 3],
    marker: Option<MarkerRecord>,
}

/// A rigid pose: x ↦ R x + t.
#[derive(Serialize)]
struct Pose {
    rotation_rows: [[f64; 3]; 3],
    translation_m: [f64; 3],
}

impl From<&crate::geom::Rigid> for Pose {
    fn from(r: &crate::geom::Rigid) -> Pose {
        let t = r.rotation.transpose();
        Pose {
            rotation_rows: [t.x_axis.to_array(), t.y_axis.to_array(), t.z_axis.to_array()],
            translation_m: r.translation.to_array(),
        }
    }
}

#[derive(Serialize)]
struct MarkerRecord {
    dictionary: String,
    id: i32,
    side_m: f64,
    world_from_marker: Pose,
}

/// One saved frame as the simulator made it.
#[derive(Serialize)]
struct FrameTruthRecord {
    file: String,
    seq: u64,
    /// Whether the values below are the simulator's record of this frame
    /// (false: the manifest's applied values).
    recorded: bool,
    exposure_s: f64,
    gain: f64,
    transmission: f64,
    flicker: f64,
}

/// Writes `truth.exr` and `truth.json` into `dir` (atomically).
pub fn write_truth(dir: &Path, manifest: &Manifest, truth: &SimTruth) -> Result<(), Error> {
    let mut tm = crate::image::RadianceMap::zeros(truth.radiance.width, truth.radiance.height);
    tm.pixels = truth.radiance.pixels.clone();
    tm.meta.units = "simulator scene radiance (ground truth)".into();
    tm.meta.camera_id = manifest
        .camera
        .get("id")
        .and_then(|v| v.as_str())
        .unwrap_or_default()
        .into();
    crate::io::exr::write_radiance_exr(&dir.join("truth.exr"), &tm, crate::io::exr::Precision::F32)?;
    let frames = manifest
        .frames
        .iter()
        .map(|f| match truth.frame(f.seq) {
            Some(t) => FrameTruthRecord {
                file: f.file.clone(),
                seq: f.seq,
                recorded: true,
                exposure_s: t.exposure.as_secs_f64(),
                gain: t.gain,
                transmission: t.transmission,
                flicker: t.flicker,
            },
            // A frame the simulator has no record of under that sequence
            // number (its log and the camera's numbering agree for the
            // webcam and the simulated DSLR today) carries what the manifest
            // says was applied, flagged as such.
            None => FrameTruthRecord {
                file: f.file.clone(),
                seq: f.seq,
                recorded: false,
                exposure_s: f.exposure_s,
                gain: f.gain,
                transmission: f.nd_transmission,
                flicker: 1.0,
            },
        })
        .collect();
    let file = TruthFile {
        format: "lightprobe-sim-truth/1",
        sensor: &truth.sensor,
        objects: Objects {
            world_from_cam: (&truth.world_from_cam).into(),
            ball_centre_world_m: truth.ball_centre_world.to_array(),
            ball_circle_px: [truth.ball.cx, truth.ball.cy, truth.ball.radius],
            marker: truth.marker.as_ref().map(|m| MarkerRecord {
                dictionary: m.marker.dictionary.clone(),
                id: m.marker.id,
                side_m: m.marker.side_m,
                world_from_marker: (&m.world_from_marker).into(),
            }),
        },
        frames,
    };
    let json = serde_json::to_vec_pretty(&file).map_err(|e| Error::bad_input(dir.join("truth.json"), e.to_string()))?;
    crate::io::atomic::write_atomic(&dir.join("truth.json"), &json)
}
