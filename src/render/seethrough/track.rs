//! The ArUco tracker the tracking thread runs ([`crate::track`]): the
//! configured marker in the left eye's frame, through that eye's measured
//! calibration.

use super::options::MarkerSpec;
use super::tracker::PoseTracker;
use crate::camera::video::EyeImage;
use crate::error::Error;
use crate::geom::{CameraModel, Rigid};
use crate::track::MarkerTracker;

/// One marker id through [`MarkerTracker`].
pub struct ArucoTracker {
    tracker: MarkerTracker,
    id: i32,
}

impl ArucoTracker {
    /// A tracker of `marker` seen by the calibrated `camera`.
    pub fn new(camera: CameraModel, marker: &MarkerSpec) -> Result<ArucoTracker, Error> {
        Ok(ArucoTracker {
            tracker: MarkerTracker::new(camera, &marker.dictionary, marker.side_m)?,
            id: marker.id,
        })
    }
}

impl PoseTracker for ArucoTracker {
    fn track(&mut self, image: &EyeImage) -> Result<Option<Rigid>, Error> {
        Ok(self
            .tracker
            .detect(&image.grey8())?
            .into_iter()
            .find(|m| m.id == self.id)
            .map(|m| m.cam_from_marker))
    }
}
