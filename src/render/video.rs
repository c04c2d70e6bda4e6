//! The camera video as the renderer's background, in the renderer's
//! radiance space and geometry:
//!
//! - **Linearised** with the camera's recovered response: code z of
//!   channel c holds x = z_mid·exp(g_c(z)) DN (`hdr::Response`), so at
//!   effective exposure Δt the radiance is x/Δt, in the units of
//!   `radiance.exr` (DN per second at gain 1). The inverse of
//!   `CaptureScene::encode`, up to the code's quantisation.
//! - **Undistorted**: the renderer projects through the pinhole (fx, fy,
//!   cx, cy), so the frame is resampled to match — output pixel q shows the
//!   frame at `camera.project((q − c)/f, 1)`, the calibrated distortion
//!   applied, bilinearly; black where that falls outside the frame.

use glam::{DVec2, DVec3};

use crate::error::Error;
use crate::geom::{CameraModel, Distortion};
use crate::hdr::Response;

/// 8-bit (or deeper, left-aligned into u16) RGB codes → linear radiance at
/// effective exposure `exposure_s`.
pub fn linearise(codes: &[[u16; 3]], response: &Response, exposure_s: f64) -> Result<Vec<[f32; 3]>, Error> {
    if !(exposure_s.is_finite() && exposure_s > 0.0) {
        return Err(Error::invalid(
            "the video frame",
            format!("exposure {exposure_s} s must be positive"),
        ));
    }
    let n = response.codes();
    let mid = (n / 2) as f64;
    let table: Vec<[f32; 3]> = (0..n)
        .map(|z| std::array::from_fn(|c| (mid * response.exposure(c, z as u16) / exposure_s) as f32))
        .collect();
    codes
        .iter()
        .map(|p| {
            let look = |c: usize| {
                let z = p[c] as usize;
                table.get(z).map(|row| row[c]).ok_or_else(|| {
                    Error::invalid(
                        "the video frame",
                        format!("code {z} is beyond the response's {n} codes"),
                    )
                })
            };
            Ok([look(0)?, look(1)?, look(2)?])
        })
        .collect()
}

/// Whether `camera` has any lens distortion.
pub fn is_distorted(camera: &CameraModel) -> bool {
    camera.distortion != Distortion::none()
}

/// `frame` (the camera's size) resampled into the camera's pinhole
/// geometry (see the module); a copy when there is no distortion.
pub fn undistort(camera: &CameraModel, frame: &[[f32; 3]]) -> Result<Vec<[f32; 3]>, Error> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    if frame.len() != w * h {
        return Err(Error::invalid(
            "the video frame",
            format!("the frame has {} pixels, the camera {w}×{h}", frame.len()),
        ));
    }
    if !is_distorted(camera) {
        return Ok(frame.to_vec());
    }
    let at = |x: i64, y: i64| -> [f32; 3] {
        if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
            [0.0; 3]
        } else {
            frame[y as usize * w + x as usize]
        }
    };
    Ok((0..w * h)
        .map(|k| {
            let q = DVec2::new((k % w) as f64, (k / w) as f64);
            let ray = DVec3::new((q.x - camera.cx) / camera.fx, (q.y - camera.cy) / camera.fy, 1.0);
            let Some(s) = camera.project(ray) else {
                return [0.0; 3];
            };
            let (x0, y0) = (s.x.floor(), s.y.floor());
            let (fx, fy) = ((s.x - x0) as f32, (s.y - y0) as f32);
            let (x, y) = (x0 as i64, y0 as i64);
            let (a, b, c, d) = (at(x, y), at(x + 1, y), at(x, y + 1), at(x + 1, y + 1));
            std::array::from_fn(|ch| {
                let top = a[ch] + (b[ch] - a[ch]) * fx;
                let bottom = c[ch] + (d[ch] - c[ch]) * fx;
                top + (bottom - top) * fy
            })
        })
        .collect())
}
