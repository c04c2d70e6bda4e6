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

use super::card::{Card, Irradiance};
use super::params::SimParams;
use super::scene::{rig_pose, BallParams, RadianceImage, Scene};
use super::sensor::fast::FastSensor;
use super::SimImager;
use crate::envmap::Environment;
use crate::error::ConfigError;
use crate::geom::{CameraModel, Rigid};
use crate::image::ImageTarget;

mod faults;
mod params;
pub use faults::SimFaults;

pub use params::{HeadPath, Motion, SimHmdParams, EYES};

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

/// For tests (here and in `render::simhmd`): a printed marker without
/// OpenCV — white, with a black square of half the side at its centre,
/// laid like `track::marker_texture`'s (quiet zone of a quarter side).
#[cfg(test)]
pub(crate) fn test_marker(side_m: f64) -> Arc<ImageTarget> {
    let px = 64u32;
    let full = px + px / 2;
    let pixels = (0..full * full)
        .map(|i| {
            let (x, y) = ((i % full) as i64 - full as i64 / 2, (i / full) as i64 - full as i64 / 2);
            if x.abs() < px as i64 / 4 && y.abs() < px as i64 / 4 {
                0
            } else {
                255
            }
        })
        .collect();
    let s = px as f64 / side_m;
    let off = full as f64 / 2.0;
    Arc::new(ImageTarget {
        image: crate::image::Gray8 {
            width: full,
            height: full,
            pixels,
        },
        px_per_metre: glam::DVec2::new(s, -s),
        offset_px: glam::DVec2::new(off, off),
        black_white: (0.05, 0.85),
    })
}

#[cfg(test)]
mod tests;
