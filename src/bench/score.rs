//! A capture's written outputs scored against the simulator's truth, the way
//! a user would check them with a brute force:
//!
//! - **diffuse**: `diffuse.exr` (E(n)/π on a lat-long grid of normals)
//!   against the brute-force irradiance of the true environment
//!   ([`crate::illum::reference::diffuse_map`] of the simulator's
//!   environment, rendered at 512 × 256 with 4 × 4 samples per texel, in the
//!   world frame the capture's map is in). Each channel of both is
//!   normalised by its solid-angle-weighted mean (the capture's units are
//!   camera DN per second with the sensor's per-channel sensitivity, the
//!   truth's scene units), then they are compared by
//!   [`crate::illum::reference::nrmse`] (√(Σ Δω (a − r)²) / √(Σ Δω r²)).
//! - **light**: the dominant light of `env.exr` (the strongest of
//!   [`crate::illum::lights::extract_dominant`] at 50 × the mean
//!   luminance, the capture's own threshold) against the true sun's
//!   direction, in degrees; `None` without a sun or without a light.
//! - **circle**: the manifest's ball circle against the true one, the
//!   larger of the centre distance and the radius difference, in pixels.
//! - **position**: the manifest's ball centre in the camera frame
//!   (`ball_cam_m`) against the true one, in millimetres.

use std::path::Path;

use glam::DVec3;

use crate::camera::sim::{SimParams, SimTruth};
use crate::envmap::{downsample, Environment, LatLongMap};
use crate::error::Error;
use crate::manifest::Manifest;

/// How far a capture's outputs are from the truth (see the module docs).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Score {
    /// Mean-normalised, solid-angle-weighted NRMSE of `diffuse.exr`.
    pub diffuse_nrmse: f64,
    /// Angle between the dominant light and the true sun (degrees).
    pub light_deg: Option<f64>,
    /// Ball circle error (pixels).
    pub circle_px: Option<f64>,
    /// Ball centre error in the camera frame (millimetres).
    pub position_mm: Option<f64>,
}

/// Scores the capture in `dir` against `truth`, the simulator's `params`
/// (where its ball is) and the environment `env` it reflected.
pub fn score_capture(dir: &Path, truth: &SimTruth, params: &SimParams, env: &Environment) -> Result<Score, Error> {
    let m = Manifest::read(&dir.join("manifest.json"))?;
    let diffuse = crate::io::exr::read_latlong(&dir.join("diffuse.exr"))?;
    let env_map = crate::io::exr::read_latlong(&dir.join("env.exr"))?;
    let circle_px = m.probe.ball_circle.map(|[cx, cy, r]| {
        let t = &truth.ball;
        (cx - t.cx).hypot(cy - t.cy).max((r - t.radius).abs())
    });
    let b = &params.ball;
    let true_cam = DVec3::new(b.offset_m[0], b.offset_m[1], b.distance_m);
    let position_mm = m
        .probe
        .ball_cam_m
        .map(|p| (DVec3::from_array(p) - true_cam).length() * 1e3);
    Ok(Score {
        diffuse_nrmse: diffuse_error(&diffuse, env),
        light_deg: light_error_deg(&env_map, env),
        circle_px,
        position_mm,
    })
}

/// The diffuse score of `diffuse` (see the module docs).
pub fn diffuse_error(diffuse: &LatLongMap, env: &Environment) -> f64 {
    let truth = downsample(&env.to_latlong(512, 256, 4), 4);
    let reference = crate::illum::reference::diffuse_map(&truth, diffuse.width, diffuse.height);
    crate::illum::reference::nrmse(&mean_normalised(diffuse), &mean_normalised(&reference))
}

/// `map` with each channel divided by its solid-angle-weighted mean (the
/// capture's channels carry the sensor's per-channel sensitivity, the
/// truth's none, so each is compared up to its own scale).
fn mean_normalised(map: &LatLongMap) -> LatLongMap {
    let (mut sum, mut area) = ([0.0f64; 3], 0.0);
    map.texels().for_each(|t| {
        for (s, v) in sum.iter_mut().zip(t.value) {
            *s += v as f64 * t.solid_angle;
        }
        area += t.solid_angle;
    });
    let mean = sum.map(|s| (s / area).max(1e-300));
    let mut out = map.clone();
    for p in out.pixels.iter_mut() {
        *p = std::array::from_fn(|c| (p[c] as f64 / mean[c]) as f32);
    }
    out
}

/// The dominant light's angle to the true sun (see the module docs).
pub fn light_error_deg(env_map: &LatLongMap, env: &Environment) -> Option<f64> {
    let Environment::Procedural(sky) = env else {
        return None;
    };
    let lights = crate::illum::lights::extract_dominant(env_map, 1, 50.0).lights;
    let d = DVec3::from_array(lights.first()?.direction);
    let sun = DVec3::from_array(sky.sun_direction);
    Some(d.dot(sun).clamp(-1.0, 1.0).acos().to_degrees())
}
