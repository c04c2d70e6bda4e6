//! The head-mounted display: a profile (per-eye camera intrinsics, the
//! interpupillary distance, the display lens) and the lens pre-distortion.
//!
//! Lens model (radial, as Oculus/Cardboard SDKs use): the lens shows a
//! display point at normalised radius r (pixels from the eye's principal
//! point, divided by fx) where the undistorted image has radius
//! r (1 + k1 r² + k2 r⁴) — pincushion for k > 0. So display pixel d must
//! show the rendered eye image at s = c + (d − c)(1 + k1 r² + k2 r⁴): a
//! barrel pre-distortion, drawn as a mesh whose vertices carry s
//! (`warp.rs`).

use std::path::Path;

use glam::{DVec2, DVec3};
use serde::Deserialize;

use crate::error::Error;
use crate::geom::{CameraModel, Distortion, Rigid};

/// One eye camera's pinhole intrinsics, pixels.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

/// Each eye's image size, pixels.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EyeSize {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
}

/// The display lens's radial coefficients.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Lens {
    /// r² coefficient.
    pub k1: f64,
    /// r⁴ coefficient.
    pub k2: f64,
}

/// An HMD profile (`configs/hmd.toml` is the built-in one).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HmdProfile {
    /// What it is.
    pub name: String,
    /// Interpupillary distance, metres: the eyes sit at ∓ipd/2 along the
    /// head's x axis.
    pub ipd_m: f64,
    /// Each eye's image size.
    pub eye: EyeSize,
    /// The left eye camera.
    pub left: Intrinsics,
    /// The right eye camera.
    pub right: Intrinsics,
    /// The display lens (both eyes).
    pub lens: Lens,
}

/// Left or right.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Eye {
    /// The left eye.
    Left,
    /// The right eye.
    Right,
}

impl HmdProfile {
    /// The built-in profile.
    pub fn builtin() -> HmdProfile {
        Self::parse(include_str!("../../configs/hmd.toml"), Path::new("configs/hmd.toml"))
            .expect("the built-in HMD profile is valid")
    }

    /// Reads and checks a profile.
    pub fn load(path: &Path) -> Result<HmdProfile, Error> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io("reading the HMD profile", path, e))?;
        Self::parse(&text, path)
    }

    /// Parses and checks a profile's TOML; errors name the key.
    pub fn parse(text: &str, path: &Path) -> Result<HmdProfile, Error> {
        let p: HmdProfile =
            toml::from_str(text).map_err(|e| Error::bad_input(path, format!("not an HMD profile: {}", e.message())))?;
        let bad = |key: &str, why: &str| Err(Error::bad_input(path, format!("{key}: {why}")));
        if !(1..=8192).contains(&p.eye.width) || !(1..=8192).contains(&p.eye.height) {
            return bad("eye.width/height", "each must be 1 to 8192 pixels");
        }
        if !(p.ipd_m.is_finite() && p.ipd_m > 0.0 && p.ipd_m < 0.2) {
            return bad("ipd_m", "must be between 0 and 0.2 m (people: 0.054–0.074)");
        }
        for (key, i) in [("left", p.left), ("right", p.right)] {
            if ![i.fx, i.fy, i.cx, i.cy].iter().all(|v| v.is_finite()) || i.fx <= 0.0 || i.fy <= 0.0 {
                return bad(key, "fx and fy must be positive, and cx, cy finite");
            }
        }
        if !(p.lens.k1.is_finite() && p.lens.k2.is_finite() && p.lens.k1.abs() < 10.0 && p.lens.k2.abs() < 10.0) {
            return bad("lens.k1/k2", "must be finite, |k| < 10");
        }
        Ok(p)
    }

    /// The eye's camera: its intrinsics at the eye size, no distortion.
    pub fn camera(&self, eye: Eye) -> CameraModel {
        let i = match eye {
            Eye::Left => self.left,
            Eye::Right => self.right,
        };
        CameraModel {
            fx: i.fx,
            fy: i.fy,
            cx: i.cx,
            cy: i.cy,
            distortion: Distortion::none(),
            width: self.eye.width,
            height: self.eye.height,
        }
    }

    /// eye ← head: the left eye sits at −ipd/2 along the head's x, so a
    /// head-frame point has x + ipd/2 in the left eye's frame.
    pub fn eye_from_head(&self, eye: Eye) -> Rigid {
        let half = self.ipd_m / 2.0;
        Rigid {
            rotation: glam::DMat3::IDENTITY,
            translation: DVec3::X * if eye == Eye::Left { half } else { -half },
        }
    }

    /// Where display pixel `d` (pixel-centre coordinates in the eye's
    /// viewport) samples the rendered eye image (see the module).
    pub fn predistort(&self, eye: Eye, d: DVec2) -> DVec2 {
        let c = self.camera(eye);
        let centre = DVec2::new(c.cx, c.cy);
        let r2 = ((d - centre) / c.fx).length_squared();
        centre + (d - centre) * (1.0 + self.lens.k1 * r2 + self.lens.k2 * r2 * r2)
    }
}
