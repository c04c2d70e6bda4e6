//! The simulated HMD's parameters (`[sim]` of an HMD profile): the eyes'
//! lenses and extrinsics, the head's path, the sensor; and the geometry
//! they give (each eye's pose at any time).

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use super::{looking_at, SimFaults};
use crate::camera::sim::params::LensParams;
use crate::camera::sim::sensor::SensorParams;
use crate::error::ConfigError;
use crate::geom::{CameraModel, Distortion, Rigid};

/// How the head moves (`[sim.head] motion`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Motion {
    /// Held still (the registration-at-rest tests).
    Still,
    /// A constant yaw rate about the world's up axis through the head,
    /// starting `start_deg` off the look-at direction: yaw(t) = start +
    /// ω·t.
    Pan {
        /// ω, degrees per second.
        deg_per_s: f64,
        /// Yaw at t = 0, degrees.
        start_deg: f64,
    },
    /// A smooth sway: yaw(t) = A_y sin(2πt/P), pitch(t) = A_p sin(4πt/P),
    /// and the head shifted by s·sin(2πt/P).
    Sway {
        /// Yaw amplitude A_y, degrees.
        yaw_deg: f64,
        /// Pitch amplitude A_p, degrees.
        pitch_deg: f64,
        /// Period P, seconds.
        period_s: f64,
        /// Shift amplitude s (world), metres.
        shift_m: [f64; 3],
    },
}

/// Where the head is and how it moves (`[sim.head]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HeadPath {
    /// The head's centre at rest (world), metres.
    pub position_m: [f64; 3],
    /// What it looks at, at rest (world), metres.
    pub look_at_m: [f64; 3],
    /// How it moves.
    pub motion: Motion,
}

impl Default for HeadPath {
    fn default() -> Self {
        // The default scene's marker (configs/sim.toml) seen at 0.33 m from
        // 40° off its normal, on the side away from the ball.
        HeadPath {
            position_m: [-0.12, 0.1, -0.36],
            look_at_m: [0.18, 0.065, -0.27],
            motion: Motion::Still,
        }
    }
}

/// The simulated HMD's truth: lenses, extrinsics, head path, sensor
/// (`[sim]` of an HMD profile).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimHmdParams {
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Each eye's width, pixels.
    pub width: u32,
    /// Each eye's height, pixels.
    pub height: u32,
    /// Frames per second.
    pub fps: f64,
    /// Exposure, milliseconds (locked, as the loop's linearisation needs).
    pub exposure_ms: f64,
    /// Analogue gain (linear).
    pub gain: f64,
    /// Samples per pixel per axis.
    pub antialias: u32,
    /// The stereo baseline, metres.
    pub baseline_m: f64,
    /// The right eye's turn against the left: yaw, pitch, roll, degrees.
    pub right_turn_deg: [f64; 3],
    /// The left eye's lens.
    pub left: LensParams,
    /// The right eye's lens.
    pub right: LensParams,
    /// The head's path.
    pub head: HeadPath,
    /// Both eyes' sensor.
    pub sensor: SensorParams,
    /// Injected video faults (a test hook; none by default).
    pub faults: SimFaults,
}

impl Default for SimHmdParams {
    fn default() -> Self {
        let lens = |fx: f64, cx: f64, cy: f64, k: [f64; 5]| LensParams {
            fx,
            fy: fx,
            cx: Some(cx),
            cy: Some(cy),
            distortion: k,
        };
        SimHmdParams {
            seed: 7,
            width: 320,
            height: 240,
            fps: 60.0,
            // The marker's white at about mid-scale (code ~140 of 255) in
            // the default scene.
            exposure_ms: 8.0,
            gain: 8.0,
            antialias: 2,
            baseline_m: 0.064,
            right_turn_deg: [0.6, -0.3, 0.2],
            left: lens(262.0, 161.2, 118.4, [-0.12, 0.03, 0.0, 0.0, 0.0]),
            right: lens(258.5, 158.1, 121.3, [-0.11, 0.025, 0.0, 0.0, 0.0]),
            head: HeadPath::default(),
            sensor: SensorParams::default(),
            faults: SimFaults::default(),
        }
    }
}

/// Left (0) or right (1).
pub const EYES: [usize; 2] = [0, 1];

impl SimHmdParams {
    /// Checks every value; errors name the key under `sim.`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |k: &str, m: String| Err(ConfigError::invalid(format!("sim.{k}"), m));
        if !(16..=8192).contains(&self.width) || !(16..=8192).contains(&self.height) {
            return bad(
                "width",
                format!("{}×{} must be 16..=8192 on each side", self.width, self.height),
            );
        }
        if !(self.fps > 0.0 && self.fps <= 1000.0) {
            return bad("fps", format!("{} must be in (0, 1000]", self.fps));
        }
        if !(self.exposure_ms > 0.0 && self.exposure_ms <= 1000.0 / self.fps) {
            return bad(
                "exposure_ms",
                format!(
                    "{} must be positive and fit the frame interval ({:.2} ms)",
                    self.exposure_ms,
                    1000.0 / self.fps
                ),
            );
        }
        if !(self.gain >= 1.0 && self.gain <= 64.0) {
            return bad("gain", format!("{} must be in [1, 64]", self.gain));
        }
        if !(1..=4).contains(&self.antialias) {
            return bad("antialias", format!("{} must be 1..=4", self.antialias));
        }
        if !(self.baseline_m > 0.0 && self.baseline_m < 0.5) {
            return bad("baseline_m", format!("{} must be in (0, 0.5) m", self.baseline_m));
        }
        if self.right_turn_deg.iter().any(|a| !(a.abs() < 20.0)) {
            return bad("right_turn_deg", "each angle must be under 20°".into());
        }
        for (k, l) in [("left", &self.left), ("right", &self.right)] {
            if !(l.fx > 0.0 && l.fy > 0.0 && l.fx.is_finite() && l.fy.is_finite()) {
                return bad(&format!("{k}.fx"), "fx and fy must be positive".into());
            }
            if l.distortion.iter().any(|d| !d.is_finite()) {
                return bad(&format!("{k}.distortion"), "coefficients must be finite".into());
            }
        }
        let h = &self.head;
        let dir = DVec3::from_array(h.look_at_m) - DVec3::from_array(h.position_m);
        if !(dir.length() > 1e-6) || dir.normalize().y.abs() > 0.99 {
            return bad(
                "head.look_at_m",
                "must differ from head.position_m and not look straight up or down".into(),
            );
        }
        match &h.motion {
            Motion::Still => {}
            Motion::Pan { deg_per_s, start_deg } => {
                if !(deg_per_s.abs() <= 720.0 && start_deg.abs() <= 180.0) {
                    return bad("head.motion", "pan: |deg_per_s| ≤ 720 and |start_deg| ≤ 180".into());
                }
            }
            Motion::Sway {
                yaw_deg,
                pitch_deg,
                period_s,
                shift_m,
            } => {
                if !(yaw_deg.abs() <= 90.0 && pitch_deg.abs() <= 45.0 && *period_s > 0.05) {
                    return bad(
                        "head.motion",
                        "sway: |yaw| ≤ 90°, |pitch| ≤ 45°, period > 0.05 s".into(),
                    );
                }
                if shift_m.iter().any(|s| !(s.abs() <= 1.0)) {
                    return bad("head.motion", "sway: each shift_m within ±1 m".into());
                }
            }
        }
        self.faults.validate()?;
        self.sensor
            .validate()
            .map_err(|(k, m)| ConfigError::invalid(format!("sim.sensor.{k}"), m))
    }

    /// Eye `eye`'s true lens.
    pub fn camera_model(&self, eye: usize) -> CameraModel {
        let l = if eye == 0 { &self.left } else { &self.right };
        CameraModel {
            fx: l.fx,
            fy: l.fy,
            cx: l.cx.unwrap_or((self.width as f64 - 1.0) / 2.0),
            cy: l.cy.unwrap_or((self.height as f64 - 1.0) / 2.0),
            distortion: Distortion::Pinhole5 { k: l.distortion },
            width: self.width,
            height: self.height,
        }
    }

    /// head ← eye (see the module).
    pub fn head_from_eye(&self, eye: usize) -> Rigid {
        let half = self.baseline_m / 2.0;
        if eye == 0 {
            Rigid {
                rotation: DMat3::IDENTITY,
                translation: DVec3::new(-half, 0.0, 0.0),
            }
        } else {
            let [y, p, r] = self.right_turn_deg.map(f64::to_radians);
            Rigid {
                rotation: DMat3::from_rotation_y(y) * DMat3::from_rotation_x(p) * DMat3::from_rotation_z(r),
                translation: DVec3::new(half, 0.0, 0.0),
            }
        }
    }

    /// The true stereo extrinsics, right ← left.
    pub fn right_from_left(&self) -> Rigid {
        self.head_from_eye(1).inverse().compose(&self.head_from_eye(0))
    }

    /// world ← head at time `t` seconds.
    pub fn world_from_head(&self, t: f64) -> Rigid {
        let h = &self.head;
        let mut position = DVec3::from_array(h.position_m);
        let forward = (DVec3::from_array(h.look_at_m) - position).normalize();
        let (yaw, pitch) = match &h.motion {
            Motion::Still => (0.0, 0.0),
            Motion::Pan { deg_per_s, start_deg } => ((start_deg + deg_per_s * t).to_radians(), 0.0),
            Motion::Sway {
                yaw_deg,
                pitch_deg,
                period_s,
                shift_m,
            } => {
                let w = std::f64::consts::TAU * t / period_s;
                position += DVec3::from_array(*shift_m) * w.sin();
                (yaw_deg.to_radians() * w.sin(), pitch_deg.to_radians() * (2.0 * w).sin())
            }
        };
        // Then yaw about world Y and pitch about the head's own x.
        let base = looking_at(position, position + forward).rotation;
        Rigid {
            rotation: DMat3::from_rotation_y(yaw) * base * DMat3::from_rotation_x(-pitch),
            translation: position,
        }
    }

    /// world ← eye at time `t`.
    pub fn world_from_eye(&self, eye: usize, t: f64) -> Rigid {
        self.world_from_head(t).compose(&self.head_from_eye(eye))
    }

    /// Frame `seq`'s mid-exposure time, seconds: seq / fps + T/2.
    pub fn frame_time(&self, seq: u64) -> f64 {
        seq as f64 / self.fps + self.exposure_ms * 1e-3 / 2.0
    }
}
