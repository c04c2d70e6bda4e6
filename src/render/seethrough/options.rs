//! The live loop's choices (`[live]` of an HMD profile): the marker that
//! was printed, the object and where it stands on the marker, what to do
//! when the marker is lost, prediction, the frame budget, and the virtual
//! clock's injected timings for tests.

use serde::Deserialize;

use crate::error::ConfigError;

/// The printed marker the loop tracks (`[live.marker]`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct MarkerSpec {
    /// ArUco dictionary, e.g. `DICT_4X4_50`.
    pub dictionary: String,
    /// Marker id.
    pub id: i32,
    /// Printed side of the black square, metres.
    pub side_m: f64,
}

impl Default for MarkerSpec {
    fn default() -> Self {
        MarkerSpec {
            dictionary: "DICT_4X4_50".into(),
            id: 0,
            side_m: 0.1,
        }
    }
}

/// The virtual object (`[live.object]`), posed in the marker's frame
/// (OpenCV's: x right, y up as printed, z out of the marker).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ObjectSpec {
    /// An OBJ or glTF mesh; empty: a sphere.
    pub mesh: String,
    /// The centre of its bounding box, marker frame, metres.
    pub at_m: [f64; 3],
    /// The longest side of its bounding box, metres.
    pub size_m: f64,
    /// Diffuse albedo (grey).
    pub albedo: f32,
    /// Glossy weight (0: diffuse only).
    pub specular: f32,
}

impl Default for ObjectSpec {
    fn default() -> Self {
        ObjectSpec {
            mesh: String::new(),
            at_m: [0.0, 0.0, 0.04],
            size_m: 0.05,
            albedo: 0.7,
            specular: 0.0,
        }
    }
}

/// The live loop's choices (`[live]`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LiveParams {
    /// The printed marker.
    pub marker: MarkerSpec,
    /// The object.
    pub object: ObjectSpec,
    /// After the marker is lost, keep drawing at the last pose this long
    /// (ms, on the loop's clock from the last frame it was found in), then
    /// hide the objects until it is found again.
    pub hold_ms: f64,
    /// Predict the pose forward to the present (constant velocity from the
    /// last two tracked frames).
    pub predict: bool,
    /// The frame budget, Hz (0: no budget, draw `max_samples` and every
    /// shadow light).
    pub target_hz: f64,
    /// The most accumulation samples the budget may choose.
    pub max_samples: u32,
    /// The most shadow lights the budget may choose (the scene's dominant
    /// lights bound it too).
    pub max_shadow_lights: usize,
    /// Virtual clock only: the tracker's result for frame k is ready for
    /// frame k + lag (a real tracker on its own thread lags by its time).
    pub tracking_lag_frames: u64,
    /// Virtual clock only: from a frame's capture to its present, ms.
    pub virtual_latency_ms: f64,
    /// How long a frame may take to come before it counts as missing (ms):
    /// the loop then shows the last frame, marked stale.
    pub frame_timeout_ms: f64,
}

impl Default for LiveParams {
    fn default() -> Self {
        LiveParams {
            marker: MarkerSpec::default(),
            object: ObjectSpec::default(),
            hold_ms: 100.0,
            predict: false,
            target_hz: 0.0,
            max_samples: 4,
            max_shadow_lights: 4,
            tracking_lag_frames: 1,
            virtual_latency_ms: 12.0,
            frame_timeout_ms: 200.0,
        }
    }
}

impl LiveParams {
    /// Checks every value; errors name the key under `live.`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |k: &str, m: String| Err(ConfigError::invalid(format!("live.{k}"), m));
        if !(self.marker.side_m > 0.0 && self.marker.side_m < 10.0) {
            return bad("marker.side_m", format!("{} must be in (0, 10) m", self.marker.side_m));
        }
        if !(self.object.size_m > 0.0 && self.object.size_m < 100.0) {
            return bad("object.size_m", format!("{} must be in (0, 100) m", self.object.size_m));
        }
        if self.object.at_m.iter().any(|v| !v.is_finite()) {
            return bad("object.at_m", "must be finite".into());
        }
        if !(0.0..=1.0).contains(&self.object.albedo) || !(0.0..=1.0).contains(&self.object.specular) {
            return bad("object.albedo", "albedo and specular must be in [0, 1]".into());
        }
        if !(self.hold_ms >= 0.0 && self.hold_ms < 60_000.0) {
            return bad("hold_ms", format!("{} must be in [0, 60000)", self.hold_ms));
        }
        if !(self.target_hz >= 0.0 && self.target_hz <= 1000.0) {
            return bad(
                "target_hz",
                format!("{} must be in [0, 1000] (0: no budget)", self.target_hz),
            );
        }
        if !(1..=64).contains(&self.max_samples) {
            return bad("max_samples", format!("{} must be 1..=64", self.max_samples));
        }
        if self.max_shadow_lights > 8 {
            return bad("max_shadow_lights", format!("{} must be 0..=8", self.max_shadow_lights));
        }
        if self.tracking_lag_frames > 100 {
            return bad("tracking_lag_frames", "must be at most 100".into());
        }
        if !(self.virtual_latency_ms >= 0.0 && self.virtual_latency_ms < 10_000.0) {
            return bad("virtual_latency_ms", "must be in [0, 10000)".into());
        }
        if !(self.frame_timeout_ms > 0.0 && self.frame_timeout_ms < 60_000.0) {
            return bad("frame_timeout_ms", "must be in (0, 60000)".into());
        }
        Ok(())
    }
}
