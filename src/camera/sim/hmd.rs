//! The simulated stereo HMD camera: two cameras on a head that moves along a
//! scripted path through the capture's scene — the chrome ball, the printed
//! ArUco marker and the environment that lights both — for the live
//! see-through loop, with no hardware.
//!
//! This module is the simulator's description of the head and its CPU
//! reference: the eyes' true lenses and extrinsics ([`SimHmdParams`], the
//! `[sim]` section of an HMD profile), the head's pose at any time
//! ([`HeadPath`]), each frame's truth ([`HmdTruth`]: every eye's pose and
//! the marker's pose in it), and each eye's frame traced on the CPU by the
//! same [`Scene`] as the capture camera's ([`SimHmd::radiance`],
//! [`SimHmd::codes`]). The live source renders the same frames on the GPU
//! (`render`, tested against this reference); the loop never reads the
//! truth, only the scoring does.
//!
//! Frames: frame k's exposure starts at k / fps and lasts T, so its
//! mid-exposure time — its timestamp — is t_k = k / fps + T/2. The head is
//! drawn at its pose at t_k (motion blur within T is not modelled: at the
//! 8 ms default and 20°/s it is 0.16°, 0.7 px at f = 260).
//!
//! Frames of the head (`head`): OpenCV's camera axes at the midpoint of the
//! eyes, x right, y down, z forward. The left eye sits at x = −b/2 with the
//! head's axes; the right eye at x = +b/2, turned by `right_turn_deg` (a
//! real rig is never exactly parallel).

use std::sync::Arc;

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use super::card::{Card, Irradiance};
use super::params::{LensParams, SimParams};
use super::scene::{rig_pose, BallParams, RadianceImage, Scene};
use super::sensor::fast::FastSensor;
use super::sensor::SensorParams;
use super::SimImager;
use crate::envmap::Environment;
use crate::error::ConfigError;
use crate::geom::{CameraModel, Distortion, Rigid};
use crate::image::ImageTarget;

mod faults;
pub use faults::SimFaults;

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

/// world ← head for a head at `position` looking at `target` (world): OpenCV
/// axes with world Y up, x = z × Y, y = z × x (down).
pub fn looking_at(position: DVec3, target: DVec3) -> Rigid {
    let z = (target - position).normalize();
    let x = z.cross(DVec3::Y).normalize();
    let y = z.cross(x);
    Rigid {
        rotation: DMat3::from_cols(x, y, z),
        translation: position,
    }
}

/// What one frame of the simulated HMD really was (scoring only).
#[derive(Clone, Debug, PartialEq)]
pub struct HmdTruth {
    /// The frame.
    pub seq: u64,
    /// Its mid-exposure time, seconds.
    pub t: f64,
    /// world ← eye, left and right.
    pub world_from_eye: [Rigid; 2],
    /// eye ← marker, left and right (none without a marker).
    pub eye_from_marker: Option<[Rigid; 2]>,
}

/// The simulated HMD: its truth and the scene it looks at, with the CPU
/// reference of its frames.
#[derive(Clone)]
pub struct SimHmd {
    /// Its parameters.
    pub params: SimHmdParams,
    /// The eyes' true lenses.
    pub cameras: [CameraModel; 2],
    /// The ball (its radius, reflectance and the camera body it reflects).
    pub ball: BallParams,
    /// The ball's centre, world.
    pub ball_centre_world: DVec3,
    /// The environment.
    pub environment: Arc<Environment>,
    /// The printed marker: world ← marker, its texture, its light (E/π of
    /// its face).
    pub marker: Option<(Rigid, Arc<ImageTarget>, [f32; 3])>,
    irradiance: Arc<Irradiance>,
    fast: Arc<FastSensor>,
}

/// How one frame is exposed ([`SimHmd::expose`]).
#[derive(Clone)]
pub struct Shot {
    /// Exposure time.
    pub exposure: std::time::Duration,
    /// Analogue gain.
    pub gain: f64,
    /// With the sensor's noise, or each sample at its mean.
    pub noise: bool,
    /// A card held in front of the eyes (a calibration board): its target
    /// and its pose in the left eye's frame.
    pub held: Option<(Arc<dyn crate::image::Target>, Rigid)>,
    /// The head somewhere else than its path says (world ← head).
    pub head: Option<Rigid>,
}

impl SimHmd {
    /// The HMD `params` in the scene of the capture camera `scene` (its
    /// ball, its marker drawn as `marker_texture`, its environment `env`).
    pub fn new(
        params: SimHmdParams,
        scene: &SimParams,
        env: Arc<Environment>,
        marker_texture: Option<Arc<ImageTarget>>,
    ) -> Result<SimHmd, ConfigError> {
        params.validate()?;
        let world_from_cam = rig_pose(
            scene.ball.distance_m,
            scene.yaw_deg.to_radians(),
            scene.pitch_deg.to_radians(),
        );
        let irradiance = Arc::new(Irradiance::of(&env));
        let b = &scene.ball;
        let ball_centre_world = world_from_cam.apply(DVec3::new(b.offset_m[0], b.offset_m[1], b.distance_m));
        let marker = match (&scene.marker, marker_texture) {
            (None, _) => None,
            (Some(m), Some(tex)) => {
                let world_from_marker = m.world_from_marker();
                // Lit on its printed face (+z of the marker frame).
                let n = world_from_marker.rotate(DVec3::Z);
                let light = irradiance.card_light(n);
                Some((world_from_marker, tex, light))
            }
            (Some(_), None) => {
                return Err(ConfigError::invalid(
                    "sim.marker",
                    "the simulated marker is drawn by OpenCV: run a build with the opencv feature, or remove \
                     [sim.marker] from the scene",
                ))
            }
        };
        Ok(SimHmd {
            cameras: [params.camera_model(0), params.camera_model(1)],
            fast: Arc::new(FastSensor::new(&params.sensor)),
            params,
            ball: scene.ball.clone(),
            ball_centre_world,
            environment: env,
            marker,
            irradiance,
        })
    }

    /// The truth of frame `seq`.
    pub fn truth(&self, seq: u64) -> HmdTruth {
        let t = self.params.frame_time(seq);
        let world_from_eye = EYES.map(|e| self.params.world_from_eye(e, t));
        HmdTruth {
            seq,
            t,
            eye_from_marker: self
                .marker
                .as_ref()
                .map(|(w, _, _)| world_from_eye.map(|we| we.inverse().compose(w))),
            world_from_eye,
        }
    }

    /// The scene eye `eye` sees at `world_from_eye`, with its cards.
    fn scene_at(&self, world_from_eye: Rigid) -> (Rigid, BallParams, Vec<Card>) {
        let eye_from_world = world_from_eye.inverse();
        let c = eye_from_world.apply(self.ball_centre_world);
        let ball = BallParams {
            offset_m: [c.x, c.y],
            distance_m: c.z,
            ..self.ball.clone()
        };
        let cards = self
            .marker
            .iter()
            .map(|(w, tex, light)| Card::new(tex.clone(), eye_from_world.compose(w), *light))
            .collect();
        (world_from_eye, ball, cards)
    }

    /// Eye `eye`'s radiance at time `t` (the CPU reference), with a
    /// card held in front of the eyes (its pose in the left eye's frame).
    pub fn radiance(&self, eye: usize, t: f64, held: Option<&(Arc<dyn crate::image::Target>, Rigid)>) -> RadianceImage {
        self.radiance_from(eye, self.params.world_from_eye(eye, t), held)
    }

    /// Eye `eye`'s radiance from `world_from_eye`, with a held card.
    fn radiance_from(
        &self,
        eye: usize,
        world_from_eye: Rigid,
        held: Option<&(Arc<dyn crate::image::Target>, Rigid)>,
    ) -> RadianceImage {
        let (world_from_cam, ball, mut cards) = self.scene_at(world_from_eye);
        if let Some((target, left_from_card)) = held {
            let eye_from_left = self
                .params
                .head_from_eye(eye)
                .inverse()
                .compose(&self.params.head_from_eye(0));
            let pose = eye_from_left.compose(left_from_card);
            cards.push(Card::facing(target.clone(), pose, &world_from_cam, &self.irradiance));
        }
        Scene {
            camera: &self.cameras[eye],
            world_from_cam,
            ball: &ball,
            env: &self.environment,
            flat: None,
            cards: &cards,
        }
        .render(self.params.antialias)
    }

    /// The streaming shot: the configured exposure and gain.
    pub fn streaming(&self, noise: bool) -> Shot {
        Shot {
            exposure: std::time::Duration::from_secs_f64(self.params.exposure_ms * 1e-3),
            gain: self.params.gain,
            noise,
            held: None,
            head: None,
        }
    }

    /// Eye `eye`'s codes of frame `seq` as streamed (the CPU reference):
    /// with the sensor's noise or without ([`SimHmd::expose`]).
    pub fn codes(&self, eye: usize, seq: u64, noise: bool) -> Vec<u16> {
        self.expose(eye, seq, &self.streaming(noise))
    }

    /// Eye `eye`'s codes of frame `seq` (the head at that frame's time)
    /// exposed as `shot` says: with the sensor's noise (drawn as the
    /// capture camera draws it), or without (each sample at its mean
    /// electrons, [`FastSensor::mean_code`]).
    pub fn expose(&self, eye: usize, seq: u64, shot: &Shot) -> Vec<u16> {
        let p = &self.params;
        let world_from_eye = match shot.head {
            Some(h) => h.compose(&p.head_from_eye(eye)),
            None => p.world_from_eye(eye, p.frame_time(seq)),
        };
        let radiance = self.radiance_from(eye, world_from_eye, shot.held.as_ref());
        if shot.noise {
            let seed = p.seed.wrapping_mul(2).wrapping_add(eye as u64);
            return SimImager::new(Arc::new(radiance), &self.cameras[eye], &p.sensor, seed).expose(
                seq,
                shot.exposure,
                shot.gain,
                1.0,
                1.0,
            );
        }
        let k: [f64; 3] = std::array::from_fn(|c| p.sensor.mean_electrons(1.0, c, shot.exposure.as_secs_f64(), 1.0));
        let vignette = |x: usize, y: usize| -> f64 {
            let s = p.sensor.vignetting;
            if s == 0.0 {
                return 1.0;
            }
            let ray = self.cameras[eye].unproject(glam::DVec2::new(x as f64, y as f64));
            1.0 - s * (1.0 - ray.z.powi(4))
        };
        let w = p.width as usize;
        radiance
            .pixels
            .iter()
            .enumerate()
            .flat_map(|(i, l)| {
                let v = vignette(i % w, i / w);
                (0..3).map(move |c| l[c] as f64 * k[c] * v)
            })
            .map(|lambda| self.fast.mean_code(lambda, shot.gain))
            .collect()
    }

    /// The sensor's fast sampler (its code table).
    pub fn fast_sensor(&self) -> &FastSensor {
        &self.fast
    }
}

#[cfg(test)]
mod tests;
