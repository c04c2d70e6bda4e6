//! The probe and illumination outputs of a capture, after `radiance.exr`:
//! `env.exr` (the unwrapped world-frame environment, lat-long, plus
//! `env_cube.exr`, `env_paraboloid.exr`, `env_sphere.exr`),
//! `env_reliability.exr` (per-texel reliability, 0 where masked and filled),
//! and [`crate::illum::outputs::write_illumination`]'s `sh.json`,
//! `lights.json`, diffuse and glossy maps, and `env.png` (the environment
//! tone-mapped, its lights ringed: [`super::thumbnail`]).
//!
//! The ball's circle is the config's `probe.ball_circle`, the simulator's,
//! or detected. The camera's own reflection is masked (on the simulator,
//! from its camera body's size). The simulator's camera gets the perspective-correct unwrap
//! through its lens and pose; a real camera, until a calibrated model is
//! configured, the paper's orthographic one, with the rig orientation of
//! `probe.orientation_deg` (yaw, pitch).

use std::path::Path;

use crate::config::Config;
use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::geom::Circle;
use crate::illum::outputs::{write_all_formats, write_illumination, IllumOptions};
use crate::image::RadianceMap;
use crate::manifest::Manifest;
use crate::probe::ball::detect_ball;
use crate::probe::reflectance::measure as measure_reflectance;
use crate::probe::unwrap::{unwrap, Projection, UnwrapOptions};

/// Lat-long width of `env.exr`.
pub const ENV_WIDTH: u32 = 512;

/// Writes the probe and illumination outputs into the capture folder `dir`.
pub fn write_probe(dir: &Path, map: &RadianceMap, manifest: &mut Manifest, cfg: &Config) -> Result<(), Error> {
    let circle = match manifest.probe.ball_circle {
        Some([cx, cy, radius]) => Circle {
            cx,
            cy,
            radius,
            max_deviation: 0.0,
        },
        None => {
            let c = detect_ball(&map.pixels, map.width, map.height, None)?;
            manifest.probe.ball_circle = Some([c.cx, c.cy, c.radius]);
            manifest.probe.source = "detected".into();
            c
        }
    };
    if let Some(w) = clipped_ball_warning(map, &circle) {
        tracing::warn!("{w}");
        manifest.warnings.push(w);
    }
    let place = super::placement::resolve(dir, manifest, cfg, &circle)?;
    manifest.probe.intrinsics_source = Some(match (&cfg.probe.camera, &cfg.probe.intrinsics) {
        (Some(p), _) => p.display().to_string(),
        (None, Some(_)) => "config (probe.intrinsics)".into(),
        (None, None) => "none (orthographic unwrap)".into(),
    });
    if manifest.probe.position_source.as_deref() == Some("operator") {
        let [x, y, z] = place.position_m;
        manifest.warnings.push(format!(
            "the probe's position is the operator's, {:?} m; the placement ({}) puts it at [{x:.3}, {y:.3}, {z:.3}] m",
            manifest.probe.position_m, place.source
        ));
    } else {
        manifest.probe.position_m = place.position_m;
    }
    manifest.probe.frame = cfg.probe.frame;
    manifest.probe.pose_source = Some(place.source.clone());
    manifest.probe.ball_cam_m = place.ball_cam_m;
    let world_from_cam = place.world_from_cam;
    manifest.probe.world_from_cam_rvec = Some(crate::geom::rvec_from_rotation(&world_from_cam.rotation).to_array());
    if let Some(cam) = &place.camera {
        // For `lightprobe render --capture` and the renderer.
        crate::io::atomic::write_atomic(
            &dir.join("camera.yml"),
            crate::calib::output::camera_yml(cam, 0.0, &[]).as_bytes(),
        )?;
    }
    let projection = match place.camera {
        Some(camera) => Projection::Perspective {
            camera,
            ball_radius_m: cfg.probe.ball_diameter_m / 2.0,
        },
        None => Projection::Orthographic,
    };
    let (reflectance, source) = if cfg.probe.measure_reflectance {
        let r = measure_reflectance(
            &map.pixels,
            map.width,
            map.height,
            &circle,
            &projection,
            Some(&map.flags),
        )?;
        tracing::info!(rho = ?r.rho, median = ?r.median, pairs = r.pairs, "ball reflectance measured");
        (r.rho, "measured")
    } else {
        (cfg.probe.reflectance, "config")
    };
    manifest.probe.reflectance = Some(reflectance);
    manifest.probe.reflectance_source = Some(source.into());
    let mut opts = UnwrapOptions::new(ENV_WIDTH, projection, world_from_cam);
    opts.reflectance = reflectance;
    if let Some(deg) = cfg.probe.camera_mask_deg {
        opts.camera_mask_deg = deg;
    }
    let u = unwrap(&map.pixels, map.width, map.height, &circle, &opts)?;
    write_all_formats(dir, "env", &u.map, ENV_WIDTH / 4, "environment radiance, world frame")?;
    let rel = LatLongMap::new(
        u.map.width,
        u.map.height,
        u.reliability.iter().map(|r| [*r; 3]).collect(),
    );
    crate::io::exr_map::write_map_exr(
        &dir.join("env_reliability.exr"),
        &rel,
        "per-texel reliability in [0, 1]; 0 = masked and filled",
    )?;
    let r = write_illumination(dir, &u.map, &IllumOptions::default())?;
    super::thumbnail::write_env_png(dir, &u.map, &crate::illum::lights::read_lights_in(dir)?)?;
    if let Err(e) = preview(dir, map, manifest, &opts, &circle, cfg) {
        manifest.warnings.push(format!("preview.png not written: {e}"));
    }
    // The figures of the diffuse.exr written (sh.json's `error`).
    let (rms, worst) = (r.written.rms_over_mean, r.written.worst);
    if !r.choice.within_budget {
        manifest.warnings.push(format!(
            "irradiance budget not met: {} gives {:.2}% RMS of the mean irradiance and {:.1}% in the worst direction",
            r.choice.describe(),
            rms * 100.0,
            worst * 100.0
        ));
    }
    tracing::info!(
        model = %r.choice.describe(),
        rms_over_mean = rms,
        worst_direction = worst,
        "illumination written"
    );
    Ok(())
}

/// `preview.png` (feature `gpu`; needs a calibrated or simulated camera).
#[cfg(feature = "gpu")]
fn preview(
    dir: &Path,
    map: &RadianceMap,
    manifest: &Manifest,
    opts: &UnwrapOptions,
    circle: &Circle,
    cfg: &Config,
) -> Result<(), Error> {
    let Projection::Perspective { camera, .. } = &opts.projection else {
        return Err(Error::bad_input(
            "probe.camera",
            "the preview needs a calibrated camera: set probe.camera to a camera.yml",
        ));
    };
    let radius = cfg.probe.ball_diameter_m / 2.0;
    let ball = crate::probe::placement::ball_centre_cam(circle, camera, radius)?;
    let diffuse = crate::io::exr::read_latlong(&dir.join("diffuse.exr"))?;
    super::preview::write_preview(
        dir,
        map,
        manifest,
        camera,
        opts.world_from_cam.rotation,
        ball,
        radius,
        diffuse,
    )
}

#[cfg(not(feature = "gpu"))]
fn preview(_: &Path, _: &RadianceMap, _: &Manifest, _: &UnwrapOptions, _: &Circle, _: &Config) -> Result<(), Error> {
    Err(Error::NotSupported {
        what: "the preview render".into(),
        fix: "build lightprobe with the gpu feature (the default)".into(),
    })
}

/// A warning when ball pixels clipped in every frame (the sun at the
/// shortest stop): their radiance is only a lower bound, so the lights and
/// the diffuse map miss most of what they carry.
fn clipped_ball_warning(map: &RadianceMap, circle: &Circle) -> Option<String> {
    let (w, h) = (map.width as usize, map.height as usize);
    let r2 = circle.radius * circle.radius;
    let (mut ball, mut clipped) = (0usize, 0usize);
    for y in 0..h {
        let dy = y as f64 - circle.cy;
        for x in 0..w {
            let dx = x as f64 - circle.cx;
            if dx * dx + dy * dy <= r2 {
                ball += 1;
                clipped += (map.flags[y * w + x] & crate::image::FLAG_CLIPPED != 0) as usize;
            }
        }
    }
    (clipped > 0).then(|| {
        format!(
            "{clipped} ball pixels ({:.3}%) clip even at the shortest stop: their radiance is a lower bound, \
             so the lights and the diffuse map are too dim; add an ND stop \
             (bracket.nd_stops = [{{ exposure = \"1/200\", od = 3.0 }}])",
            100.0 * clipped as f64 / ball.max(1) as f64
        )
    })
}
