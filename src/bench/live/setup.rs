//! What `bench live` runs the loop on: the simulated HMD's profile at the
//! bench's eye size, a probe with four lights, and the simulated HMD itself
//! (with its marker, or without where the build cannot draw it).
//!
//! ## The eye size
//! `configs/hmd-sim.toml`'s cameras are calibrated at 320×240 and its
//! loader insists that a calibration match the eye size. The bench builds
//! the [`HmdProfile`] in memory instead of writing a temporary one (which
//! would need rewritten `camera.yml` files as well): the profile is read as
//! it is, then every pixel quantity — the eye size, the eyes' pinholes, the
//! measured lenses (`[cameras]`) and the simulator's true lenses (`[sim]`)
//! — is mapped to the new size by [`scale_profile`]. Distortion
//! coefficients act on normalised coordinates and stay as they are, as do
//! the measured stereo extrinsics (metres) and responses (codes). So the
//! calibration's errors are the ones measured at 320×240, in proportion:
//! an error of 0.1 px there is 0.4 px at 4×.
//!
//! The simulator's samples per pixel per axis shrink with the pixel,
//! aa' = ⌈aa / s⌉ (4 at 320×240, 1 at 1280×720): the same rays per solid
//! angle as the calibrated profile, so its cost per frame stays about the
//! same, and the ray maps fit a 128 MiB storage binding (lavapipe's
//! limit; 2×1280×720 at 4×4 would need 225 MiB an eye).

use std::path::Path;

use glam::DVec3;

use crate::camera::sim::hmd::{SimHmd, SimHmdParams};
use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::geom::{CameraModel, Rigid};
use crate::illum::lights::Light;
use crate::image::Image;
use crate::render::hmd::{HmdProfile, Intrinsics};
use crate::render::live::Illumination;

/// How a pixel coordinate maps from the calibrated size to the bench's: a
/// uniform scale s = max(W/w₀, H/h₀) (square pixels stay square), then a
/// centred crop to W×H where the aspect differs (2×1280×720 from 320×240:
/// ×4 to 1280×960, 120 rows off the top and the bottom, as a 16:9 window
/// of a 4:3 sensor). With pixel centres at integers (OpenCV's) the edges
/// scale: u' = (u + ½)·s − ½ − crop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rescale {
    /// s.
    pub scale: f64,
    /// Columns and rows cropped off each side, at the new scale.
    pub crop: (f64, f64),
    /// The new size.
    pub size: (u32, u32),
}

impl Rescale {
    /// From `from` to `to` (each eye's width × height).
    pub fn new(from: (u32, u32), to: (u32, u32)) -> Rescale {
        let scale = (to.0 as f64 / from.0 as f64).max(to.1 as f64 / from.1 as f64);
        Rescale {
            scale,
            crop: (
                (from.0 as f64 * scale - to.0 as f64) / 2.0,
                (from.1 as f64 * scale - to.1 as f64) / 2.0,
            ),
            size: to,
        }
    }

    /// fx, fy, cx, cy at the new size.
    pub fn pinhole(&self, fx: f64, fy: f64, cx: f64, cy: f64) -> [f64; 4] {
        let s = self.scale;
        [
            fx * s,
            fy * s,
            (cx + 0.5) * s - 0.5 - self.crop.0,
            (cy + 0.5) * s - 0.5 - self.crop.1,
        ]
    }

    /// A lens at the new size (distortion unchanged).
    pub fn camera(&self, c: &CameraModel) -> CameraModel {
        let [fx, fy, cx, cy] = self.pinhole(c.fx, c.fy, c.cx, c.cy);
        CameraModel {
            fx,
            fy,
            cx,
            cy,
            distortion: c.distortion.clone(),
            width: self.size.0,
            height: self.size.1,
        }
    }

    fn intrinsics(&self, i: &Intrinsics) -> Intrinsics {
        let [fx, fy, cx, cy] = self.pinhole(i.fx, i.fy, i.cx, i.cy);
        Intrinsics { fx, fy, cx, cy }
    }

    fn sim(&self, p: &SimHmdParams) -> SimHmdParams {
        let mut out = p.clone();
        for eye in [0, 1] {
            let c = self.camera(&p.camera_model(eye));
            let l = if eye == 0 { &mut out.left } else { &mut out.right };
            (l.fx, l.fy, l.cx, l.cy) = (c.fx, c.fy, Some(c.cx), Some(c.cy));
        }
        (out.width, out.height) = self.size;
        out.antialias = ((p.antialias as f64 / self.scale).ceil() as u32).clamp(1, p.antialias.max(1));
        out
    }
}

/// `profile` (with `[cameras]` and `[sim]`) at `size` per eye (see the
/// module). The same profile when the size is its own.
pub fn scale_profile(profile: &HmdProfile, size: (u32, u32)) -> Result<HmdProfile, Error> {
    let from = (profile.eye.width, profile.eye.height);
    if !(16..=8192).contains(&size.0) || !(16..=8192).contains(&size.1) {
        return Err(Error::invalid(
            "the eye size",
            format!("{}×{}: each side must be 16 to 8192", size.0, size.1),
        ));
    }
    let (Some(measured), Some(sim)) = (&profile.measured, &profile.sim) else {
        return Err(Error::invalid(
            "the HMD profile",
            "bench live needs a simulated HMD ([sim]) with its measured cameras ([cameras])",
        ));
    };
    if from == size {
        return Ok(profile.clone());
    }
    let r = Rescale::new(from, size);
    let mut p = profile.clone();
    (p.eye.width, p.eye.height) = size;
    p.left = r.intrinsics(&profile.left);
    p.right = r.intrinsics(&profile.right);
    let mut m = measured.clone();
    m.cameras = [r.camera(&measured.cameras[0]), r.camera(&measured.cameras[1])];
    p.measured = Some(m);
    p.sim = Some(r.sim(sim));
    Ok(p)
}

/// The probe the bench lights the object with: uniform E/π of 2000 (the
/// video's units, as `tests/integration/live.rs`'s) and four lights of
/// 3000 from the marker's front, above, left and right — enough for every
/// shadow-light count measured.
pub fn bench_illumination() -> Illumination {
    let dirs = [[-0.3, 0.8, 0.52], [0.5, 0.7, 0.3], [-0.6, 0.5, -0.4], [0.2, 0.9, -0.3]];
    Illumination {
        name: "bench: uniform 2000, four lights".into(),
        position: DVec3::ZERO,
        diffuse: LatLongMap(Image {
            width: 32,
            height: 16,
            pixels: vec![[2000.0; 3]; 32 * 16],
        }),
        glossy: None,
        lights: dirs
            .iter()
            .map(|d| {
                let d = DVec3::from_array(*d).normalize();
                Light {
                    direction: d.to_array(),
                    irradiance: [3000.0; 3],
                    solid_angle: 0.01,
                }
            })
            .collect(),
    }
}

/// The simulated HMD of `profile` and, when it is built without its marker
/// (`marked` false), the fixed pose to draw at: left eye ← marker with the
/// head at rest (the simulator's, not a measurement).
pub fn sim_hmd(profile: &HmdProfile, marked: bool) -> Result<(SimHmd, Option<Rigid>), Error> {
    let params = profile
        .sim
        .as_ref()
        .ok_or_else(|| Error::invalid("the HMD profile", "no [sim]: bench live runs on the simulated HMD"))?;
    let scene: Option<&Path> = profile.scene.as_deref();
    if marked {
        return Ok((crate::capture::sim_hmd(params, scene)?, None));
    }
    let (hmd, world_from_marker) = crate::capture::sim_hmd_unmarked(params, scene)?;
    let world_from_marker = world_from_marker.ok_or_else(|| {
        Error::invalid(
            "the simulated HMD's scene",
            "no [sim.marker]: without tracking the object is drawn at the marker's rest pose, and there is none",
        )
    })?;
    let mut rest = params.clone();
    rest.head.motion = crate::camera::sim::hmd::Motion::Still;
    let pose = rest.world_from_eye(0, 0.0).inverse().compose(&world_from_marker);
    Ok((hmd, Some(pose)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pixel_edge_and_the_crop_map_as_the_formula_says() {
        let r = Rescale::new((320, 240), (1280, 720));
        assert_eq!((r.scale, r.crop), (4.0, (0.0, 120.0)));
        let [fx, fy, cx, cy] = r.pinhole(262.0, 262.0, 159.5, 119.5);
        assert_eq!((fx, fy), (1048.0, 1048.0));
        // The centre of a 320×240 image is the centre of the 1280×720 one.
        assert_eq!((cx, cy), (639.5, 359.5));
        // The left edge of pixel 0 stays the left edge.
        let [_, _, cx0, _] = r.pinhole(1.0, 1.0, -0.5, 0.0);
        assert_eq!(cx0, -0.5);
        assert_eq!(
            Rescale::new((320, 240), (320, 240)).pinhole(1.0, 1.0, 3.0, 4.0)[2..],
            [3.0, 4.0]
        );
        let aa = |to| {
            let p = SimHmdParams {
                antialias: 4,
                ..SimHmdParams::default()
            };
            Rescale::new((320, 240), to).sim(&p).antialias
        };
        assert_eq!((aa((320, 240)), aa((640, 480)), aa((1280, 720))), (4, 2, 1));
    }

    #[test]
    fn the_bench_probe_has_four_unit_lights() {
        let ill = bench_illumination();
        assert_eq!(ill.lights.len(), 4);
        for l in &ill.lights {
            let n = DVec3::from_array(l.direction).length();
            assert!((n - 1.0).abs() < 1e-12);
        }
    }
}
