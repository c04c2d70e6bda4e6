//! `[sim]` configuration: every parameter of the simulated camera, with the
//! defaults documented in the README ("The simulated camera").

use serde::{Deserialize, Serialize};

use super::scene::BallParams;
use super::sensor::SensorParams;
use crate::error::ConfigError;
use crate::geom::{CameraModel, Distortion};

/// Which real camera the simulator imitates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SimProfile {
    /// A UVC webcam: streaming, exposure latency, ≤ 0.2047 s.
    Webcam,
    /// A DSLR fired through a shutter cable: 1/8000–30 s, frames on demand with EXIF.
    Dslr,
}

/// How the simulated webcam's frames travel (`[sim] pixel_format`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SimPixelFormat {
    /// The sensor's RGB codes as they are.
    #[default]
    Rgb,
    /// Through YUYV 4:2:2 (BT.601 limited range) and back, as a UVC
    /// webcam's frames reach the host (`lightprobe sim-uvc` streams them
    /// so): chroma shared by pixel pairs, 219 luma levels. 8-bit output only.
    Yuyv,
}

/// Lens intrinsics and distortion (OpenCV pinhole5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LensParams {
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x; default (width − 1)/2.
    pub cx: Option<f64>,
    /// Principal point y; default (height − 1)/2.
    pub cy: Option<f64>,
    /// k1, k2, p1, p2, k3.
    pub distortion: [f64; 5],
}

impl Default for LensParams {
    fn default() -> Self {
        LensParams {
            fx: 1100.0,
            fy: 1100.0,
            cx: None,
            cy: None,
            distortion: [-0.08, 0.02, 0.0, 0.0, 0.0],
        }
    }
}

/// Mains flicker of artificial light.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FlickerParams {
    /// Mains frequency, Hz: 0 (off), 50 or 60. Light flickers at twice this.
    pub mains_hz: f64,
    /// Modulation depth m: light ∝ 1 + m·cos(4π f t).
    pub depth: f64,
}

impl Default for FlickerParams {
    fn default() -> Self {
        FlickerParams {
            mains_hz: 0.0,
            depth: 0.3,
        }
    }
}

/// Fault injection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultParams {
    /// Drop every n-th frame (0 = never).
    pub drop_every: u64,
    /// Disconnect after this many delivered frames.
    pub disconnect_after_frames: Option<u64>,
    /// Exposure writes after this many are acknowledged but ignored.
    pub stuck_exposure_after_sets: Option<u64>,
    /// Simulated DSLR: the shutter's serial port goes away after this many
    /// writes — once per process, as a knocked-out cable that is plugged
    /// back in: the next opening of the port works.
    pub shutter_port_lost_after_writes: Option<usize>,
    /// With `disconnect_after_frames`: the disconnect is an unplug of the
    /// USB device (once per process), which is back on the bus this many ms
    /// later ([`super::usb`]).
    pub replug_after_ms: Option<u64>,
    /// The camera hangs (no frames) after this many delivered frames, once
    /// per process, until its USB port is reset ([`super::usb`]).
    pub hang_after_frames: Option<u64>,
    /// How long each wait for a frame lasts while hung, ms.
    pub hang_timeout_ms: u64,
}

impl Default for FaultParams {
    fn default() -> Self {
        FaultParams {
            drop_every: 0,
            disconnect_after_frames: None,
            stuck_exposure_after_sets: None,
            shutter_port_lost_after_writes: None,
            replug_after_ms: None,
            hang_after_frames: None,
            hang_timeout_ms: 300,
        }
    }
}

/// A printed ArUco marker standing in the simulated scene (`[sim.marker]`).
/// The marker frame is OpenCV's (`track`): origin at the marker's centre,
/// x right and y up as printed, z out of the marker towards its viewer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimMarker {
    /// Dictionary, e.g. `DICT_4X4_50`.
    pub dictionary: String,
    /// Marker id.
    pub id: i32,
    /// Printed side of the black square, metres (a white border of a
    /// quarter side surrounds it).
    pub side_m: f64,
    /// The marker's centre in the world (the ball's centre is the origin
    /// when `ball.offset_m` is zero), metres.
    pub position_m: [f64; 3],
    /// Yaw about world Y, then tilt back about the marker's x, degrees.
    /// [0, 0]: upright, facing +Z (towards the unturned camera).
    pub turn_deg: [f64; 2],
}

impl Default for SimMarker {
    fn default() -> Self {
        SimMarker {
            dictionary: "DICT_4X4_50".into(),
            id: 0,
            side_m: 0.1,
            position_m: [0.2, 0.07, -0.3],
            turn_deg: [0.0, 0.0],
        }
    }
}

impl SimMarker {
    /// The marker's pose: world_from_marker = (R_y(yaw) · R_x(−tilt), position).
    pub fn world_from_marker(&self) -> crate::geom::Rigid {
        let [yaw, tilt] = self.turn_deg.map(f64::to_radians);
        crate::geom::Rigid {
            rotation: glam::DMat3::from_rotation_y(yaw) * glam::DMat3::from_rotation_x(-tilt),
            translation: glam::DVec3::from_array(self.position_m),
        }
    }
}

/// Everything about the simulated camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimParams {
    /// Seed for every random draw.
    pub seed: u64,
    /// Webcam or DSLR.
    pub profile: SimProfile,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Lens.
    pub lens: LensParams,
    /// Ball and rig.
    pub ball: BallParams,
    /// `builtin` (procedural sky) or a path to a lat-long EXR.
    pub environment: String,
    /// Replace the ball by a uniform radiance filling the frame (a grey card).
    pub flat_radiance: Option<[f32; 3]>,
    /// A printed ArUco marker in the scene (none by default).
    pub marker: Option<SimMarker>,
    /// Samples per pixel per axis.
    pub antialias: u32,
    /// Rig yaw about world Y, degrees.
    pub yaw_deg: f64,
    /// Rig pitch, degrees.
    pub pitch_deg: f64,
    /// Sensor.
    pub sensor: SensorParams,
    /// Nominal frame interval, seconds (webcam).
    pub frame_interval_s: f64,
    /// Frames between an exposure write and the first frame that has it.
    pub latency_frames: u64,
    /// Buffers already captured and queued when a control is written.
    pub queued_buffers: u64,
    /// Longest exposure the webcam accepts, seconds (C920: 2047 × 100 µs).
    pub exposure_max_s: f64,
    /// Shortest exposure, seconds.
    pub exposure_min_s: f64,
    /// Let long exposures lower the frame rate (UVC auto priority). When off,
    /// exposures are clipped to the frame interval.
    pub dynamic_framerate: bool,
    /// Highest linear gain.
    pub gain_max: f64,
    /// Mains flicker.
    pub flicker: FlickerParams,
    /// Faults.
    pub faults: FaultParams,
    /// Pace frames in real time (sleep until the virtual clock), as a real
    /// camera would; off by default so tests run at compute speed.
    pub realtime: bool,
    /// RGB as the sensor made it, or through YUYV as a webcam sends it.
    pub pixel_format: SimPixelFormat,
}

impl Default for SimParams {
    fn default() -> Self {
        SimParams {
            seed: 1,
            profile: SimProfile::Webcam,
            width: 1280,
            height: 960,
            lens: LensParams::default(),
            ball: BallParams::default(),
            environment: "builtin".into(),
            flat_radiance: None,
            marker: None,
            antialias: 2,
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            sensor: SensorParams::default(),
            frame_interval_s: 1.0 / 30.0,
            latency_frames: 3,
            queued_buffers: 2,
            exposure_max_s: 0.2047,
            exposure_min_s: 0.0001,
            dynamic_framerate: true,
            gain_max: 8.0,
            flicker: FlickerParams::default(),
            faults: FaultParams::default(),
            realtime: false,
            pixel_format: SimPixelFormat::Rgb,
        }
    }
}

impl SimParams {
    /// The lens as a camera model.
    pub fn camera_model(&self) -> CameraModel {
        CameraModel {
            fx: self.lens.fx,
            fy: self.lens.fy,
            cx: self.lens.cx.unwrap_or((self.width as f64 - 1.0) / 2.0),
            cy: self.lens.cy.unwrap_or((self.height as f64 - 1.0) / 2.0),
            distortion: Distortion::Pinhole5 {
                k: self.lens.distortion,
            },
            width: self.width,
            height: self.height,
        }
    }

    /// Checks every value; errors name the key under `sim.`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |k: &str, m: String| Err(ConfigError::invalid(format!("sim.{k}"), m));
        if !(16..=8192).contains(&self.width) || !(16..=8192).contains(&self.height) {
            return bad(
                "width",
                format!("{}x{} must be within 16..=8192 on each side", self.width, self.height),
            );
        }
        if !(self.lens.fx > 0.0 && self.lens.fy > 0.0 && self.lens.fx.is_finite() && self.lens.fy.is_finite()) {
            return bad("lens.fx", "focal lengths must be positive pixels".into());
        }
        let b = &self.ball;
        if !(b.radius_m > 0.0 && b.distance_m > b.radius_m * 1.01) {
            return bad(
                "ball.distance_m",
                format!("{} must exceed the ball radius {}", b.distance_m, b.radius_m),
            );
        }
        if b.reflectance.iter().any(|r| !(*r > 0.0 && *r <= 1.0)) {
            return bad(
                "ball.reflectance",
                "each channel must be in (0, 1] (chrome ≈ 0.6–0.7)".into(),
            );
        }
        if !(1..=8).contains(&self.antialias) {
            return bad("antialias", format!("{} must be 1..=8", self.antialias));
        }
        if !(self.frame_interval_s > 0.0 && self.frame_interval_s <= 1.0) {
            return bad(
                "frame_interval_s",
                format!("{} must be in (0, 1] seconds", self.frame_interval_s),
            );
        }
        if !(self.exposure_min_s > 0.0 && self.exposure_min_s < self.exposure_max_s && self.exposure_max_s <= 3600.0) {
            return bad(
                "exposure_max_s",
                "need 0 < exposure_min_s < exposure_max_s ≤ 3600".into(),
            );
        }
        if !(self.gain_max >= 1.0 && self.gain_max.is_finite()) {
            return bad("gain_max", format!("{} must be ≥ 1", self.gain_max));
        }
        if ![0.0, 50.0, 60.0].contains(&self.flicker.mains_hz) {
            return bad(
                "flicker.mains_hz",
                format!("{} must be 0, 50 or 60", self.flicker.mains_hz),
            );
        }
        if !(0.0..=1.0).contains(&self.flicker.depth) {
            return bad("flicker.depth", format!("{} must be in [0, 1]", self.flicker.depth));
        }
        if self.latency_frames > 30 || self.queued_buffers > 32 {
            return bad("latency_frames", "latency ≤ 30 frames and queued_buffers ≤ 32".into());
        }
        if let Some([r, g, bb]) = self.flat_radiance {
            if [r, g, bb].iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
                return bad("flat_radiance", "must be finite and non-negative".into());
            }
        }
        if let Some(m) = &self.marker {
            if !(m.side_m > 0.0 && m.side_m < 10.0) {
                return bad("marker.side_m", format!("{} must be in (0, 10) metres", m.side_m));
            }
            if m.position_m.iter().chain(&m.turn_deg).any(|v| !v.is_finite()) {
                return bad("marker.position_m", "position and turn must be finite".into());
            }
            if !(0..1000).contains(&m.id) {
                return bad("marker.id", format!("{} must be in 0..1000", m.id));
            }
        }
        if self.pixel_format == SimPixelFormat::Yuyv && self.sensor.output_bits != 8 {
            return bad(
                "pixel_format",
                format!(
                    "yuyv carries 8-bit samples, but sensor.output_bits is {}",
                    self.sensor.output_bits
                ),
            );
        }
        self.sensor
            .validate()
            .map_err(|(k, m)| ConfigError::invalid(format!("sim.sensor.{k}"), m))
    }
}
