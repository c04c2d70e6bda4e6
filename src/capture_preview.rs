//! `preview.png` for a capture: a virtual grey sphere, the size of the ball,
//! placed beside it and lit by the capture's own `diffuse.exr`, composited
//! into the camera's merged frame, and shown as the camera would have shot
//! it — the recovered response and the best-exposed frame's exposure
//! applied forward to both the video and the object, so they match and
//! nothing is gamma-encoded twice.
//!
//! Radiance units: `radiance.exr` is in camera DN per second at gain 1, and
//! the environment (and so `diffuse.exr`) in the same units divided by the
//! ball's reflectance: a white object in the scene reflects E/π in exactly
//! the units of the video. A code z holds x(z) = z_mid·exp(g(z)) DN, so a
//! frame of effective exposure Δt shows radiance L as the code whose x is
//! nearest L·Δt.

use std::path::Path;

use glam::{DMat3, DVec3};

use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::geom::{CameraModel, Rigid};
use crate::hdr::{RadianceMap, Response};
use crate::manifest::Manifest;
use crate::render::gpu::Gpu;
use crate::render::mesh::Mesh;
use crate::render::shade::{render_diffuse, Object};

/// Albedo of the preview's sphere (a grey card's 18% reads too dark beside
/// chrome; 0.8 shows the light's direction clearly).
const ALBEDO: f32 = 0.8;

/// Writes `preview.png` into `dir`; `ball_cam` is the ball's centre in the
/// camera frame, `radius` its radius (metres).
#[allow(clippy::too_many_arguments)]
pub fn write_preview(
    dir: &Path,
    map: &RadianceMap,
    manifest: &Manifest,
    camera: &CameraModel,
    world_from_cam: &Rigid,
    ball_cam: DVec3,
    radius: f64,
    diffuse: &LatLongMap,
) -> Result<(), Error> {
    let gpu = Gpu::headless()?;
    let response = Response::read_csv(&dir.join("response.csv"))?;
    // Beside the ball, on the side of the frame with more room.
    let centre_px = camera.project(ball_cam).map_or(camera.cx, |q| q.x);
    let side = if centre_px > camera.width as f64 / 2.0 {
        -1.0
    } else {
        1.0
    };
    let at = ball_cam + DVec3::X * side * 2.6 * radius;
    let sphere = Mesh::sphere(radius as f32, 48, 96);
    let obj = Object {
        mesh: &sphere,
        cam_from_object: Rigid {
            rotation: DMat3::IDENTITY,
            translation: at,
        },
        world_from_object: world_from_cam.rotation,
        albedo: [ALBEDO; 3],
    };
    let img = render_diffuse(&gpu, camera, &map.rgb, &[obj], diffuse)?;
    let frame = manifest
        .frames
        .iter()
        .min_by(|a, b| (a.clipped_fraction + a.dark_fraction).total_cmp(&(b.clipped_fraction + b.dark_fraction)))
        .ok_or_else(|| Error::bad_input(dir, "no frames for the preview's exposure"))?;
    let dt = frame.exposure_s * frame.gain * frame.nd_transmission;
    let encode = encoder(&response);
    let rgb: Vec<u8> = img
        .iter()
        .flat_map(|p| std::array::from_fn::<u8, 3, _>(|c| encode[c](p[c] as f64 * dt)))
        .collect();
    let png = crate::io::png::encode_8bit(camera.width, camera.height, 3, &rgb)?;
    crate::io::atomic::write_atomic(&dir.join("preview.png"), &png)?;
    tracing::info!(gpu = %gpu.name, exposure_s = dt, "preview written");
    Ok(())
}

type Encode = Box<dyn Fn(f64) -> u8>;

/// Per channel: DN value → 8-bit code through the response (nearest code by
/// the midpoints between codes' values; deeper responses scaled to 8 bits).
fn encoder(r: &Response) -> [Encode; 3] {
    let n = r.codes();
    let mid = (n / 2) as f64;
    std::array::from_fn(|c| {
        let x: Vec<f64> = (0..n).map(|z| mid * r.exposure(c, z as u16)).collect();
        let bounds: Vec<f64> = x.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
        let scale = 255.0 / (n - 1) as f64;
        Box::new(move |v: f64| {
            let z = bounds.partition_point(|b| *b < v);
            (z as f64 * scale).round().clamp(0.0, 255.0) as u8
        }) as Encode
    })
}
