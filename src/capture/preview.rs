//! `preview.png` for a capture: a virtual grey sphere, the size of the ball,
//! placed beside it and lit by the capture's own `diffuse.exr`, composited
//! into the camera's merged frame and encoded through the recovered response
//! at the best frame's exposure ([`crate::render::capture_scene`] has the
//! units), with the shadows of the dominant lights (if the capture has
//! any) on the ground under it. The same as `lightprobe render --capture
//! DIR` with its defaults.

use std::path::Path;

use glam::{DMat3, DVec3};

use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::geom::CameraModel;
use crate::hdr::Response;
use crate::image::RadianceMap;
use crate::manifest::Manifest;
use crate::render::capture_scene::CaptureScene;
use crate::render::gpu::Gpu;
use crate::render::mesh::Mesh;
use crate::render::shade::Renderer;

/// Albedo of the preview's sphere (0.8 shows the light's direction clearly
/// beside chrome).
pub const ALBEDO: f32 = 0.8;

/// Writes `preview.png` into `dir`; `ball_cam` is the ball's centre in the
/// camera frame, `radius` its radius (metres).
#[allow(clippy::too_many_arguments)]
pub fn write_preview(
    dir: &Path,
    map: &RadianceMap,
    manifest: &Manifest,
    camera: &CameraModel,
    world_from_cam: DMat3,
    ball_cam: DVec3,
    radius: f64,
    diffuse: LatLongMap,
) -> Result<(), Error> {
    let best = manifest
        .best_exposed_frame()
        .ok_or_else(|| Error::bad_input(dir, "no frames for the preview's exposure"))?;
    let scene = CaptureScene {
        camera: camera.clone(),
        world_from_cam,
        background: map.pixels.clone(),
        diffuse,
        response: Response::read_csv(&dir.join("response.csv"))?,
        exposure_s: best.effective_exposure_s(),
        ball_cam,
        ball_radius_m: radius,
        ball_px: manifest.probe.ball_circle,
        ball_world: DVec3::from_array(manifest.probe.position_m),
        frame: manifest.probe.frame,
        // Written before the preview; the dominant lights cast its shadows.
        lights: crate::illum::lights::read_lights_in(dir)?,
        dir: dir.to_path_buf(),
    };
    let gpu = Gpu::headless()?;
    let sphere = Mesh::sphere(1.0, 48, 96);
    let (obj, _) = scene.beside_ball(&sphere, 2.0 * 3f64.sqrt() * radius, [ALBEDO; 3]);
    // Four accumulation samples: an antialiased outline.
    let mut r = Renderer::new(&gpu, camera, &scene.diffuse)?;
    r.set_background(&scene.background)?;
    r.set_shadows(&scene.lights, world_from_cam, Some(scene.ground_under(&obj, DVec3::Y)))?;
    let img = r.render_accumulated(&[obj], 4)?;
    let png = crate::io::png::encode_8bit(camera.width, camera.height, 3, &scene.encode(&img))?;
    crate::io::atomic::write_atomic(&dir.join("preview.png"), &png)?;
    tracing::info!(gpu = %gpu.name, exposure_s = scene.exposure_s, "preview written");
    Ok(())
}
