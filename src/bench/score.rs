//! A capture's written outputs scored against the simulator's truth, the way
//! a user would check them with a brute force:
//!
//! - **diffuse**: `diffuse.exr` (E(n)/π on a lat-long grid of normals)
//!   against the brute-force irradiance of the true environment
//!   ([`crate::illum::reference::diffuse_map`] of the simulator's
//!   environment, rendered at 512 × 256 with 4 × 4 samples per texel, in the
//!   frame the capture's map is in: the world's, or the marker's true frame
//!   when the capture placed the probe from the marker). Each channel of both is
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
//! - **marker position**: when the probe was placed from the marker, the
//!   manifest's ball position in the marker frame (`position_m`) against
//!   the true ball centre in the true marker frame, in millimetres.

use std::path::Path;

use glam::{DMat3, DVec3};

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
    /// Ball position error in the marker frame (millimetres), when the
    /// probe was placed from the marker.
    pub marker_position_mm: Option<f64>,
}

/// The rotation world ← the frame the capture in `m` wrote its maps in: the
/// true marker's when it placed the probe from the marker, else the world's.
pub fn world_from_map(m: &Manifest, truth: &SimTruth) -> DMat3 {
    match (&m.probe.pose_source, &truth.marker) {
        (Some(src), Some(mk)) if src.starts_with("marker") => mk.world_from_marker.rotation,
        _ => DMat3::IDENTITY,
    }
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
    let marker_position_mm = match (&m.probe.pose_source, &truth.marker) {
        (Some(src), Some(mk)) if src.starts_with("marker") => {
            let want = mk.world_from_marker.inverse().apply(truth.ball_centre_world);
            Some((DVec3::from_array(m.probe.position_m) - want).length() * 1e3)
        }
        _ => None,
    };
    let frame = world_from_map(&m, truth);
    Ok(Score {
        diffuse_nrmse: diffuse_error_in(&diffuse, env, frame),
        light_deg: light_error_deg_in(&env_map, env, frame),
        circle_px,
        position_mm,
        marker_position_mm,
    })
}

/// The diffuse score of `diffuse`, a map in the world frame (see the module docs).
pub fn diffuse_error(diffuse: &LatLongMap, env: &Environment) -> f64 {
    diffuse_error_in(diffuse, env, DMat3::IDENTITY)
}

/// The diffuse score of `diffuse`, a map in the frame `world_from_map` turns into the world's.
pub fn diffuse_error_in(diffuse: &LatLongMap, env: &Environment, world_from_map: DMat3) -> f64 {
    let truth = downsample(&env.to_latlong_in(world_from_map, 512, 256, 4), 4);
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

/// The dominant light's angle to the true sun, `env_map` in the world
/// frame (see the module docs).
pub fn light_error_deg(env_map: &LatLongMap, env: &Environment) -> Option<f64> {
    light_error_deg_in(env_map, env, DMat3::IDENTITY)
}

/// [`light_error_deg`] of a map in the frame `world_from_map` turns into the world's.
pub fn light_error_deg_in(env_map: &LatLongMap, env: &Environment, world_from_map: DMat3) -> Option<f64> {
    let Environment::Procedural(sky) = env else {
        return None;
    };
    let lights = crate::illum::lights::extract_dominant(env_map, 1, 50.0).lights;
    let d = world_from_map * DVec3::from_array(lights.first()?.direction);
    let sun = DVec3::from_array(sky.sun_direction);
    Some(d.dot(sun).clamp(-1.0, 1.0).acos().to_degrees())
}
