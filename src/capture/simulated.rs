//! The simulated camera a config describes: its `[sim]` scene, with the
//! marker `[sim.marker]` asks for drawn by OpenCV (`track`), which the
//! camera stage cannot call.

use std::path::Path;
use std::sync::Arc;

use crate::camera::sim::{load_environment, SimCamera};
use crate::config::Config;
use crate::envmap::Environment;
use crate::error::Error;

/// The simulated camera of `[sim]`, its environment path resolved against
/// the config's folder (this traces the scene: the expensive part).
pub fn sim_camera(cfg: &Config) -> Result<SimCamera, Error> {
    Ok(sim_camera_and_environment(cfg)?.0)
}

/// [`sim_camera`] and the environment it sees (what lights a card a
/// simulated operator holds up).
pub fn sim_camera_and_environment(cfg: &Config) -> Result<(SimCamera, Environment), Error> {
    let params = resolved_sim(cfg);
    let env = load_environment(&params)?;
    crate::camera::sim::usb::SimUsb::global().check_open(&format!("sim-{}", params.seed))?;
    let texture = marker_target(&params)?;
    Ok((SimCamera::with_marker(params, &env, texture)?, env))
}

/// `[sim]` with its environment path resolved against the config's folder.
fn resolved_sim(cfg: &Config) -> crate::camera::sim::SimParams {
    let mut params = cfg.sim.clone();
    if params.environment != "builtin" {
        params.environment = cfg
            .resolve(Path::new(&params.environment))
            .to_string_lossy()
            .into_owned();
    }
    params
}

/// The texture of `[sim.marker]`, when the scene has one.
fn marker_target(params: &crate::camera::sim::SimParams) -> Result<Option<Arc<dyn crate::image::Target>>, Error> {
    match &params.marker {
        Some(m) => Ok(Some(sim_marker_texture(m)? as Arc<dyn crate::image::Target>)),
        None => Ok(None),
    }
}

/// The simulated UVC camera (`lightprobe sim-uvc`) of `[sim]`: its scene
/// and sensor, the environment path resolved against the config's folder,
/// the marker drawn by OpenCV. `marked = false` leaves `[sim.marker]` out
/// (a build without OpenCV can still serve the ball and the sky).
pub fn sim_uvc_options(cfg: &Config, marked: bool) -> Result<crate::camera::sim::uvc::SimUvcOptions, Error> {
    let mut params = resolved_sim(cfg);
    if !marked {
        params.marker = None;
    }
    let env = load_environment(&params)?;
    let marker_texture = marker_target(&params)?;
    Ok(crate::camera::sim::uvc::SimUvcOptions {
        serial: format!("sim-{}", params.seed),
        sim: params,
        env,
        marker_texture,
        record: None,
        hang_after_frames: None,
        detach_after_frames: None,
    })
}

/// The capture config whose scene a simulated HMD stands in: `scene`, or
/// the built-in `configs/sim.toml`.
pub fn hmd_scene(scene: Option<&Path>) -> Result<Config, Error> {
    Ok(match scene {
        Some(p) => Config::load(p)?,
        None => Config::parse(BUILTIN_SCENE, Path::new("configs/sim.toml"))?,
    })
}

/// The built-in capture config (the default scene).
pub const BUILTIN_SCENE: &str = include_str!("../../configs/sim.toml");

/// The simulated stereo HMD `params` (an HMD profile's `[sim]`) in the
/// scene of the capture config `scene` ([`hmd_scene`]): the same ball,
/// marker and environment as the probe capture.
pub fn sim_hmd(
    params: &crate::camera::sim::hmd::SimHmdParams,
    scene: Option<&Path>,
) -> Result<crate::camera::sim::hmd::SimHmd, Error> {
    Ok(sim_hmd_in(params, scene, true)?.0)
}

/// [`sim_hmd`] with the scene's `[sim.marker]` left out (it needs OpenCV to
/// draw; a build without it can still stream the ball and the sky), and
/// world ← marker of the marker left out (none when the scene has none).
pub fn sim_hmd_unmarked(
    params: &crate::camera::sim::hmd::SimHmdParams,
    scene: Option<&Path>,
) -> Result<(crate::camera::sim::hmd::SimHmd, Option<crate::geom::Rigid>), Error> {
    sim_hmd_in(params, scene, false)
}

fn sim_hmd_in(
    params: &crate::camera::sim::hmd::SimHmdParams,
    scene: Option<&Path>,
    marked: bool,
) -> Result<(crate::camera::sim::hmd::SimHmd, Option<crate::geom::Rigid>), Error> {
    let cfg = hmd_scene(scene)?;
    let mut scene = resolved_sim(&cfg);
    let mut left_out = None;
    if !marked {
        left_out = scene.marker.take().map(|m| m.world_from_marker());
    }
    let env = Arc::new(load_environment(&scene)?);
    let texture = match &scene.marker {
        Some(m) => Some(sim_marker_texture(m)?),
        None => None,
    };
    let hmd = crate::camera::sim::hmd::SimHmd::new(params.clone(), &scene, env, texture)?;
    Ok((hmd, left_out))
}

/// The texture of `[sim.marker]`, drawn by OpenCV (100 texels per marker
/// cell of a 4 × 4 or 5 × 5 dictionary: far finer than the camera's pixels).
#[cfg(feature = "opencv")]
fn sim_marker_texture(m: &crate::camera::sim::SimMarker) -> Result<Arc<crate::image::ImageTarget>, Error> {
    Ok(Arc::new(crate::track::marker_texture(
        &m.dictionary,
        m.id,
        m.side_m,
        600,
    )?))
}

#[cfg(not(feature = "opencv"))]
fn sim_marker_texture(_: &crate::camera::sim::SimMarker) -> Result<Arc<crate::image::ImageTarget>, Error> {
    Err(Error::NotSupported {
        what: "[sim.marker] in this build".into(),
        fix: "build lightprobe with the opencv feature (it draws the marker), or remove [sim.marker]".into(),
    })
}
