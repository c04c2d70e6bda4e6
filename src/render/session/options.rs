//! What a render session is built from: [`SessionOptions`], a plain struct
//! with one field per `render`/`view` option, and the enums of its choices.
//!
//! In: the caller's choices (the command line maps its flags onto these;
//! no parsing library is involved). Out: the same choices, checked:
//! [`SessionOptions::validate`] returns [`Error::Invalid`] naming the flag
//! (`--samples`, `--albedo`, …) and the fix. The choices reused from other
//! modules are [`ProbeMode`], [`ShadowMode`] and [`Blend`].

use std::convert::Infallible;
use std::path::PathBuf;
use std::str::FromStr;

use glam::DVec3;

use crate::error::Error;
use crate::manifest::ProbeFrame;
use crate::render::capture_scene::ShadowMode;
use crate::render::probes::ProbeMode;
use crate::render::shade::Blend;

/// The glossy map's layout on disk (`--glossy-format`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum GlossyFormat {
    /// `glossy_s<EXP>.exr`, lat-long.
    #[default]
    LatLong,
    /// `glossy_s<EXP>_paraboloid.exr`, the dual paraboloid (front | back).
    Paraboloid,
}

/// The probe frame's up axis for [`SessionOptions::at`] (`--up`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UpAxis {
    /// +x.
    X,
    /// +y.
    Y,
    /// +z.
    Z,
}

impl UpAxis {
    /// The axis as a unit vector.
    pub fn vector(self) -> DVec3 {
        match self {
            UpAxis::X => DVec3::X,
            UpAxis::Y => DVec3::Y,
            UpAxis::Z => DVec3::Z,
        }
    }

    /// The axis `up` names, or, with none, the frame's own: z in a marker's
    /// frame (the marker lies flat, z out of it), else y.
    pub fn or_default_for(up: Option<UpAxis>, frame: ProbeFrame) -> DVec3 {
        match (up, frame) {
            (Some(a), _) => a.vector(),
            (None, ProbeFrame::Marker) => DVec3::Z,
            (None, _) => DVec3::Y,
        }
    }
}

/// Mono, or stereo through which HMD (`--hmd PROFILE|sim`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum HmdChoice {
    /// An HMD profile (TOML, as `configs/hmd.toml`).
    Profile(PathBuf),
    /// The built-in lens and IPD, both eyes the capture camera cropped to
    /// the profile's eye size.
    Sim,
}

impl HmdChoice {
    /// `sim`, or else a profile's path: the one place `--hmd` is read.
    pub fn parse(s: &str) -> HmdChoice {
        match s {
            "sim" => HmdChoice::Sim,
            path => HmdChoice::Profile(PathBuf::from(path)),
        }
    }
}

impl FromStr for HmdChoice {
    type Err = Infallible;

    fn from_str(s: &str) -> Result<HmdChoice, Infallible> {
        Ok(HmdChoice::parse(s))
    }
}

/// Where new captures come from while the session runs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LiveFeed {
    /// A captures folder, watched (`--watch`).
    Watch(PathBuf),
    /// A running daemon's socket (`--subscribe`).
    Subscribe(PathBuf),
}

/// Everything a session is built from; [`SessionOptions::new`] gives the
/// command line's defaults.
#[derive(Clone, Debug)]
pub struct SessionOptions {
    /// The capture folder (with `camera.yml`).
    pub capture: PathBuf,
    /// More probes: capture folders taken elsewhere (probe frame).
    pub probes: Vec<PathBuf>,
    /// With several probes: the nearest, or the two nearest blended.
    pub probe_mode: ProbeMode,
    /// Move the object by these three numbers DX,DY,DZ, metres in the probe
    /// frame, over the frames (`--move`).
    pub motion: Option<Vec<f64>>,
    /// Stand the object at these three numbers X,Y,Z, metres in the probe
    /// frame, instead of beside the ball (`--at`).
    pub at: Option<Vec<f64>>,
    /// The up axis for `at`; none: z in a marker's frame, else y.
    pub up: Option<UpAxis>,
    /// The mesh (.obj, .gltf, .glb); none: a sphere.
    pub mesh: Option<PathBuf>,
    /// Bounding-box diagonal of the object, metres; none: the ball's.
    pub size: Option<f64>,
    /// Diffuse albedo, in [0, 1].
    pub albedo: f32,
    /// Glossy weight k_s, in [0, 1] (0: diffuse only).
    pub specular: f32,
    /// Phong exponent of the glossy map (one the capture wrote).
    pub glossy_exponent: f64,
    /// The glossy map's layout.
    pub glossy_format: GlossyFormat,
    /// Which lights cast shadows.
    pub shadows: ShadowMode,
    /// How the passes combine.
    pub blend: Blend,
    /// Jittered samples averaged per frame, 1 to 1024.
    pub samples: u32,
    /// None: mono; else stereo through this HMD.
    pub hmd: Option<HmdChoice>,
    /// The probe → HMD camera radiance transfer (`lightprobe colour`).
    pub colour: Option<PathBuf>,
    /// New captures swapped in between frames.
    pub feed: Option<LiveFeed>,
}

impl SessionOptions {
    /// The command line's defaults on `capture`: a sphere beside the ball,
    /// albedo 0.8, diffuse only, blended probes, shadows `auto`, the
    /// physical blend, one sample, mono.
    pub fn new(capture: impl Into<PathBuf>) -> SessionOptions {
        SessionOptions {
            capture: capture.into(),
            probes: Vec::new(),
            probe_mode: ProbeMode::Blend,
            motion: None,
            at: None,
            up: None,
            mesh: None,
            size: None,
            albedo: 0.8,
            specular: 0.0,
            glossy_exponent: 100.0,
            glossy_format: GlossyFormat::LatLong,
            shadows: ShadowMode::Auto,
            blend: Blend::Physical,
            samples: 1,
            hmd: None,
            colour: None,
            feed: None,
        }
    }

    /// The checks that need nothing loaded: samples, albedo, specular and
    /// the motion; an error names the flag.
    pub fn validate(&self) -> Result<(), Error> {
        if !(1..=1024).contains(&self.samples) {
            return Err(Error::invalid("--samples", "must be 1 to 1024"));
        }
        if !(self.albedo.is_finite() && (0.0..=1.0).contains(&self.albedo)) {
            return Err(Error::invalid("--albedo", "must be in [0, 1]"));
        }
        if !(self.specular.is_finite() && (0.0..=1.0).contains(&self.specular)) {
            return Err(Error::invalid("--specular", "must be in [0, 1]"));
        }
        triple(self.motion.as_deref(), "--move")?;
        Ok(())
    }

    /// The motion over the frames (zero without one).
    pub(super) fn motion(&self) -> Result<DVec3, Error> {
        Ok(triple(self.motion.as_deref(), "--move")?.unwrap_or(DVec3::ZERO))
    }

    /// The glossy exponent to load, if the object is glossy at all.
    pub(super) fn glossy_exponent(&self) -> Option<f64> {
        (self.specular > 0.0).then_some(self.glossy_exponent)
    }
}

/// Three finite numbers X,Y,Z as a vector; `flag` names them in the error.
pub(super) fn triple(v: Option<&[f64]>, flag: &str) -> Result<Option<DVec3>, Error> {
    match v {
        Some(v) if v.len() == 3 && v.iter().all(|x| x.is_finite()) => Ok(Some(DVec3::new(v[0], v[1], v[2]))),
        Some(_) => Err(Error::invalid(flag, "must be three finite numbers, X,Y,Z")),
        None => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flag_of(e: Error) -> String {
        match e {
            Error::Invalid { what, .. } => what,
            other => panic!("not a bad option: {other}"),
        }
    }

    #[test]
    fn bad_values_name_their_flag() {
        let ok = SessionOptions::new("c");
        assert!(ok.validate().is_ok());
        type Spoil = fn(&mut SessionOptions);
        let cases: [(&str, Spoil); 5] = [
            ("--samples", |o| o.samples = 0),
            ("--samples", |o| o.samples = 1025),
            ("--albedo", |o| o.albedo = f32::NAN),
            ("--specular", |o| o.specular = -0.1),
            ("--move", |o| o.motion = Some(vec![1.0, 2.0])),
        ];
        for (flag, f) in cases {
            let mut o = ok.clone();
            f(&mut o);
            assert_eq!(flag_of(o.validate().unwrap_err()), flag);
        }
    }

    #[test]
    fn hmd_and_up_choices() {
        assert_eq!(HmdChoice::parse("sim"), HmdChoice::Sim);
        assert_eq!(
            "configs/hmd.toml".parse::<HmdChoice>().unwrap(),
            HmdChoice::Profile(PathBuf::from("configs/hmd.toml"))
        );
        assert_eq!(UpAxis::or_default_for(None, ProbeFrame::Marker), DVec3::Z);
        assert_eq!(UpAxis::or_default_for(None, ProbeFrame::World), DVec3::Y);
        assert_eq!(UpAxis::or_default_for(Some(UpAxis::X), ProbeFrame::Marker), DVec3::X);
    }
}
