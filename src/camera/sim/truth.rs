//! The simulator's ground truth: what each frame really had, the scene's
//! radiance, the sensor, the ball, the lens and the poses. For scoring only:
//! the pipeline never reads it.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::scene::RadianceImage;
use super::sensor::SensorParams;
use super::SimMarker;
use crate::geom::{CameraModel, Circle};

/// What one frame really had (the simulator's record).
#[derive(Clone, Debug, PartialEq)]
pub struct FrameTruth {
    /// Sequence number.
    pub seq: u64,
    /// Exposure the sensor applied.
    pub exposure: Duration,
    /// Gain applied.
    pub gain: f64,
    /// ND transmission in the light path.
    pub transmission: f64,
    /// Mean flicker factor over the exposure.
    pub flicker: f64,
    /// Dropped by the "driver" (never delivered).
    pub dropped: bool,
    /// When its exposure started on the camera's clock (since the stream
    /// started).
    pub start: Duration,
}

/// Ground truth for tests. Cloning shares the per-frame log.
#[derive(Clone)]
pub struct SimTruth {
    /// Per-pixel scene radiance and ball coverage.
    pub radiance: Arc<RadianceImage>,
    /// Sensor parameters, including the response curve.
    pub sensor: SensorParams,
    /// The ball's circle in the image.
    pub ball: Circle,
    /// The lens.
    pub camera: CameraModel,
    /// The camera's pose in the world (the rig's yaw and pitch).
    pub world_from_cam: crate::geom::Rigid,
    /// The ball's centre in the world, metres.
    pub ball_centre_world: glam::DVec3,
    /// The marker in the scene, if any, with its pose.
    pub marker: Option<MarkerTruth>,
    /// Every frame the sensor produced, delivered or not.
    pub frames: Arc<Mutex<Vec<FrameTruth>>>,
}

/// The marker the scene holds, and where.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerTruth {
    /// Dictionary, id and side, as configured.
    pub marker: SimMarker,
    /// Its pose in the world.
    pub world_from_marker: crate::geom::Rigid,
}

impl SimTruth {
    /// Truth for sequence number `seq`.
    pub fn frame(&self, seq: u64) -> Option<FrameTruth> {
        self.frames.lock().ok()?.iter().find(|f| f.seq == seq).cloned()
    }
}
