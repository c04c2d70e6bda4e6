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
//!
//! A profile for the live see-through loop also says what was measured of
//! its cameras (`[cameras]`: each eye's `camera.yml` and `response.csv`,
//! the `stereo.yml` of `lightprobe stereo`, paths relative to the profile),
//! the simulated HMD when there is no hardware (`[sim]`, the simulator's
//! truth: [`SimHmdParams`]; `scene` names the capture config whose ball,
//! marker and environment it stands in), and the loop's choices (`[live]`:
//! [`LiveParams`]). With `[cameras]`, each eye's projection is its
//! calibrated pinhole (the video is undistorted into it), the head frame is
//! the left eye's camera frame and the right eye sits at the measured
//! right ← left; without, the eyes sit at ∓ipd/2 with the given pinholes.

use std::path::{Path, PathBuf};

use glam::{DVec2, DVec3};
use serde::Deserialize;

pub use crate::camera::sim::hmd::SimHmdParams;
pub use crate::camera::v4l2::V4l2VideoConfig;
use crate::error::Error;
use crate::geom::{CameraModel, Distortion, Rigid};
use crate::hdr::Response;
pub use crate::render::seethrough::options::LiveParams;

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

/// The measured cameras' files (`[cameras]`), relative to the profile.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraFiles {
    /// The left eye's `camera.yml` (`lightprobe stereo`'s `left/camera.yml`).
    pub left: PathBuf,
    /// The right eye's `camera.yml`.
    pub right: PathBuf,
    /// `stereo.yml`: right ← left.
    pub stereo: PathBuf,
    /// The left eye's response (`lightprobe response` CSV).
    pub left_response: PathBuf,
    /// The right eye's response.
    pub right_response: PathBuf,
}

/// What was measured of the HMD's cameras, read from [`CameraFiles`].
#[derive(Clone, Debug, PartialEq)]
pub struct Measured {
    /// Each eye's calibrated lens, left and right.
    pub cameras: [CameraModel; 2],
    /// right ← left.
    pub right_from_left: Rigid,
    /// Each eye's response.
    pub responses: [Response; 2],
}

/// The profile as written (the eyes' pinholes optional where `[cameras]`
/// gives them).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProfile {
    name: String,
    ipd_m: f64,
    eye: EyeSize,
    left: Option<Intrinsics>,
    right: Option<Intrinsics>,
    lens: Lens,
    cameras: Option<CameraFiles>,
    scene: Option<PathBuf>,
    sim: Option<SimHmdParams>,
    video: Option<V4l2VideoConfig>,
    #[serde(default)]
    live: LiveParams,
}

/// An HMD profile (`configs/hmd.toml` is the built-in one).
#[derive(Clone, Debug, PartialEq)]
pub struct HmdProfile {
    /// What it is.
    pub name: String,
    /// Interpupillary distance, metres: without `[cameras]` the eyes sit
    /// at ∓ipd/2 along the head's x axis.
    pub ipd_m: f64,
    /// Each eye's image size.
    pub eye: EyeSize,
    /// The left eye camera.
    pub left: Intrinsics,
    /// The right eye camera.
    pub right: Intrinsics,
    /// The display lens (both eyes).
    pub lens: Lens,
    /// What was measured of the cameras (`[cameras]`).
    pub measured: Option<Measured>,
    /// The capture config whose scene the simulated HMD stands in (resolved
    /// against the profile's folder; none: the built-in `configs/sim.toml`).
    pub scene: Option<PathBuf>,
    /// The simulated HMD (`[sim]`).
    pub sim: Option<SimHmdParams>,
    /// Real HMD cameras (`[video]`, V4L2): one device per eye or one side by
    /// side. When given, the live loop streams them instead of `[sim]`.
    pub video: Option<V4l2VideoConfig>,
    /// The live loop's choices (`[live]`).
    pub live: LiveParams,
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

    /// The simulated HMD of the profile at `path` and the scene it stands
    /// in, read without its `[cameras]` (which the simulated HMD's own
    /// frames are for: `lightprobe sim-hmd`).
    pub fn read_sim(path: &Path) -> Result<(SimHmdParams, Option<PathBuf>), Error> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io("reading the HMD profile", path, e))?;
        let raw: RawProfile = toml::from_str(&text)
            .map_err(|e| Error::bad_input(path, format!("not an HMD profile: {}", e.message())))?;
        let sim = raw
            .sim
            .ok_or_else(|| Error::bad_input(path, "no [sim] section: this profile describes no simulated HMD"))?;
        sim.validate().map_err(|e| Error::bad_input(path, e.to_string()))?;
        let base = path.parent().unwrap_or(Path::new("."));
        Ok((sim, raw.scene.map(|s| base.join(s))))
    }

    /// Parses and checks a profile's TOML; errors name the key. Files it
    /// names (`[cameras]`, `scene`) are relative to `path`'s folder.
    pub fn parse(text: &str, path: &Path) -> Result<HmdProfile, Error> {
        let raw: RawProfile = toml::from_str(text).map_err(|e| {
            let at = e.span().map(|s| format!(" (at byte {})", s.start)).unwrap_or_default();
            Error::bad_input(path, format!("not an HMD profile: {}{at}", e.message()))
        })?;
        let bad = |key: &str, why: &str| Err(Error::bad_input(path, format!("{key}: {why}")));
        if !(1..=8192).contains(&raw.eye.width) || !(1..=8192).contains(&raw.eye.height) {
            return bad("eye.width/height", "each must be 1 to 8192 pixels");
        }
        if !(raw.ipd_m.is_finite() && raw.ipd_m > 0.0 && raw.ipd_m < 0.2) {
            return bad("ipd_m", "must be between 0 and 0.2 m (people: 0.054–0.074)");
        }
        if !(raw.lens.k1.is_finite() && raw.lens.k2.is_finite() && raw.lens.k1.abs() < 10.0 && raw.lens.k2.abs() < 10.0)
        {
            return bad("lens.k1/k2", "must be finite, |k| < 10");
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let measured = match &raw.cameras {
            Some(files) => Some(read_measured(files, base, raw.eye)?),
            None => None,
        };
        let pinhole = |key: &str, given: Option<Intrinsics>, eye: usize| -> Result<Intrinsics, Error> {
            match (given, &measured) {
                (Some(_), Some(_)) => Err(Error::bad_input(
                    path,
                    format!("{key}: give either [{key}] or [cameras], not both (the calibration sets the pinhole)"),
                )),
                (Some(i), None) => Ok(i),
                (None, Some(m)) => {
                    let c = &m.cameras[eye];
                    Ok(Intrinsics {
                        fx: c.fx,
                        fy: c.fy,
                        cx: c.cx,
                        cy: c.cy,
                    })
                }
                (None, None) => Err(Error::bad_input(
                    path,
                    format!("{key}: missing; give the eye's pinhole as [{key}] fx, fy, cx, cy, or its calibration as [cameras]"),
                )),
            }
        };
        let (left, right) = (pinhole("left", raw.left, 0)?, pinhole("right", raw.right, 1)?);
        for (key, i) in [("left", left), ("right", right)] {
            if ![i.fx, i.fy, i.cx, i.cy].iter().all(|v| v.is_finite()) || i.fx <= 0.0 || i.fy <= 0.0 {
                return bad(key, "fx and fy must be positive, and cx, cy finite");
            }
        }
        if let Some(sim) = &raw.sim {
            sim.validate().map_err(|e| Error::bad_input(path, e.to_string()))?;
            if (sim.width, sim.height) != (raw.eye.width, raw.eye.height) {
                return bad(
                    "sim.width/height",
                    "the simulated eyes must have the profile's eye size",
                );
            }
        }
        raw.live.validate().map_err(|e| Error::bad_input(path, e.to_string()))?;
        if let Some(v) = &raw.video {
            v.validate().map_err(|e| Error::bad_input(path, e.to_string()))?;
            if v.eyes() != 2 || v.eye_size() != (raw.eye.width, raw.eye.height) {
                return bad(
                    "video",
                    "the cameras must give two eyes of the profile's eye size (two devices, or one side by side)",
                );
            }
        }
        Ok(HmdProfile {
            name: raw.name,
            ipd_m: raw.ipd_m,
            eye: raw.eye,
            left,
            right,
            lens: raw.lens,
            measured,
            scene: raw.scene.map(|s| base.join(s)),
            sim: raw.sim,
            video: raw.video,
            live: raw.live,
        })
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

    /// eye ← head. Measured: the head is the left eye's frame, the right
    /// eye at right ← left. Otherwise the left eye sits at −ipd/2 along the
    /// head's x, so a head-frame point has x + ipd/2 in the left eye's
    /// frame.
    pub fn eye_from_head(&self, eye: Eye) -> Rigid {
        if let Some(m) = &self.measured {
            return match eye {
                Eye::Left => Rigid::IDENTITY,
                Eye::Right => m.right_from_left,
            };
        }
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

/// Reads the measured cameras and checks them against the eye size.
fn read_measured(files: &CameraFiles, base: &Path, eye: EyeSize) -> Result<Measured, Error> {
    use crate::calib::output::{read_camera_yml, read_stereo_yml};
    let cameras = [
        read_camera_yml(&base.join(&files.left))?,
        read_camera_yml(&base.join(&files.right))?,
    ];
    for (c, f) in cameras.iter().zip([&files.left, &files.right]) {
        if (c.width, c.height) != (eye.width, eye.height) {
            return Err(Error::bad_input(
                base.join(f),
                format!(
                    "calibrated at {}×{}, but the profile's eyes are {}×{}: calibrate at the eye size",
                    c.width, c.height, eye.width, eye.height
                ),
            ));
        }
    }
    let responses = [
        Response::read_csv(&base.join(&files.left_response))?,
        Response::read_csv(&base.join(&files.right_response))?,
    ];
    Ok(Measured {
        cameras,
        right_from_left: read_stereo_yml(&base.join(&files.stereo))?,
        responses,
    })
}
