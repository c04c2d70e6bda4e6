//! The probe's placement for a capture: the camera model the unwrap uses,
//! the rotation into the probe's frame and the ball's position in it.
//!
//! - `probe.frame = "world"`: the config's rig orientation
//!   (`probe.orientation_deg`, yaw and pitch) and position
//!   (`probe.position_m`), as a rig's operator measures them.
//! - `probe.frame = "marker"`: the marker `probe.marker` is found (ArUco,
//!   [`crate::track`]) in the best-exposed bracket frame, and the map and the
//!   position are put in its frame ([`crate::probe::placement`]). Needs a
//!   calibrated camera and the `opencv` feature.
//!
//! The camera model is the calibration `probe.camera` names, or the
//! config's `probe.intrinsics` (for the simulator, those of the `camera.yml`
//! that `lightprobe calibrate --live` made on it): never the simulator's
//! truth.

use std::path::Path;

use crate::camera::sim::scene::rig_pose;
use crate::config::{Config, ProbeFrame};
use crate::error::Error;
use crate::geom::{CameraModel, Circle, Rigid};
use crate::manifest::Manifest;
use crate::probe::placement::{ball_centre_cam, in_marker_frame};

/// The camera model and pose the unwrap uses, and the ball's position.
pub struct Resolved {
    /// The calibrated camera, if any.
    pub camera: Option<CameraModel>,
    /// Camera frame → probe frame.
    pub world_from_cam: Rigid,
    /// Ball centre in the probe frame, metres.
    pub position_m: [f64; 3],
    /// `config` or `marker <id>`.
    pub source: String,
    /// The ball's centre in the camera frame, when the camera is calibrated.
    pub ball_cam_m: Option<[f64; 3]>,
}

/// Resolves the placement for the capture in `dir` (see the module docs).
pub fn resolve(dir: &Path, manifest: &Manifest, cfg: &Config, circle: &Circle) -> Result<Resolved, Error> {
    let camera = match &cfg.probe.camera {
        Some(p) => Some(crate::calib::output::read_camera_yml(&cfg.resolve(p))?),
        None => cfg.probe.intrinsics.clone(),
    };
    let radius = cfg.probe.ball_diameter_m / 2.0;
    let centre = |cam: &CameraModel| ball_centre_cam(circle, cam, radius);
    if cfg.probe.frame == ProbeFrame::Marker {
        let cam = camera.clone().ok_or_else(|| {
            Error::invalid(
                "probe.frame",
                "\"marker\" needs a calibrated camera: set probe.camera to a camera.yml from `lightprobe calibrate`",
            )
        })?;
        let cam_from_marker = find_marker(dir, manifest, cfg, &cam)?;
        let ball_cam = centre(&cam)?;
        let p = in_marker_frame(&cam_from_marker, ball_cam);
        return Ok(Resolved {
            camera: Some(cam),
            world_from_cam: p.world_from_cam,
            position_m: p.position_m.to_array(),
            source: format!("marker {}", cfg.probe.marker.id),
            ball_cam_m: Some(ball_cam.to_array()),
        });
    }
    let [yaw, pitch, _roll] = cfg.probe.orientation_deg;
    // The config's position is in the rig's world frame; the circle only
    // gives the ball relative to the camera.
    let ball_cam_m = match &camera {
        Some(cam) => Some(centre(cam)?.to_array()),
        None => None,
    };
    Ok(Resolved {
        camera,
        world_from_cam: rig_pose(0.0, yaw.to_radians(), pitch.to_radians()),
        position_m: cfg.probe.position_m,
        source: "config".into(),
        ball_cam_m,
    })
}

/// `cam_from_marker` from the best-exposed frame (fewest clipped plus dark).
#[cfg(feature = "opencv")]
fn find_marker(dir: &Path, manifest: &Manifest, cfg: &Config, cam: &CameraModel) -> Result<Rigid, Error> {
    let m = &cfg.probe.marker;
    let frame = manifest
        .best_exposed_frame()
        .ok_or_else(|| Error::bad_input(dir, "the capture has no frames to find the marker in"))?;
    let path = dir.join(&frame.file);
    let rgb = crate::io::png::read_png(&path)?;
    let gray = crate::image::grey_of(rgb.width, rgb.height, rgb.bit_depth, &rgb.pixels);
    let tracker = crate::track::MarkerTracker::new(cam.clone(), &m.dictionary, m.side_m)?;
    let found = tracker.detect(&gray)?;
    let pose = found.iter().find(|p| p.id == m.id).ok_or_else(|| {
        Error::bad_input(
            &path,
            format!(
                "probe.frame = \"marker\" but marker {} ({}) is not in view (found {:?}): \
                 put it in frame, flat and well lit, or use probe.frame = \"world\"",
                m.id,
                m.dictionary,
                found.iter().map(|p| p.id).collect::<Vec<_>>()
            ),
        )
    })?;
    tracing::info!(id = pose.id, rms_px = pose.rms_px, frame = %frame.file, "marker found");
    Ok(pose.cam_from_marker)
}

#[cfg(not(feature = "opencv"))]
fn find_marker(_: &Path, _: &Manifest, _: &Config, _: &CameraModel) -> Result<Rigid, Error> {
    Err(Error::NotSupported {
        what: "probe.frame = \"marker\" in this build".into(),
        fix: "build lightprobe with the opencv feature (marker detection)".into(),
    })
}
