//! The TOML configuration (`configs/*.toml`): camera backend, simulator,
//! camera profile, bracket plan and probe placement.
//!
//! Unknown keys are errors (`deny_unknown_fields`), so a typo names its key.
//! Relative paths are relative to the config file's folder, except
//! `output.dir`: `lightprobe capture` takes it from the working folder, and
//! the daemon from `$STATE_DIRECTORY` when systemd sets it
//! ([`Config::daemon_output_dir`]).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use crate::bracket::auto::AutoLimits;
use crate::camera::sim::SimParams;
use crate::error::ConfigError;
pub use crate::manifest::ProbeFrame;
use crate::units::parse_exposure;

mod hardware;
pub use hardware::{DslrMode, DslrSection, FilterKind, FilterSection, ShutterSection, ShutterWiring, V4l2Section};
mod service;
pub use service::{CameraUsb, ServiceSection};

/// The whole configuration file.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Which camera and how to reach it.
    pub camera: CameraSection,
    /// The simulated camera (used when `camera.backend = "sim"`).
    pub sim: SimParams,
    /// Camera profile defaults (overridden by `camera.profile_file` if it exists).
    pub profile: CameraProfile,
    /// The bracket plan.
    pub bracket: BracketSection,
    /// Where the probe is.
    pub probe: ProbeSection,
    /// V4L2 backend options.
    pub v4l2: V4l2Section,
    /// DSLR backend options.
    pub dslr: DslrSection,
    /// Serial shutter.
    pub shutter: ShutterSection,
    /// ND filter changer.
    pub filter: FilterSection,
    /// Output.
    pub output: OutputSection,
    /// `lightprobe serve`: the API socket and the job queue.
    pub service: ServiceSection,
    /// Folder of the config file (not a key; set by [`Config::load`]).
    #[serde(skip)]
    pub base_dir: PathBuf,
}

/// Camera backend selection.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraSection {
    /// `sim`, `v4l2` or `dslr`.
    pub backend: Backend,
    /// Optional profile file (TOML) written by `lightprobe measure-latency`.
    pub profile_file: Option<PathBuf>,
}

impl Default for CameraSection {
    fn default() -> Self {
        CameraSection {
            backend: Backend::Sim,
            profile_file: None,
        }
    }
}

/// Camera backends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The simulator.
    Sim,
    /// A V4L2/UVC camera.
    V4l2,
    /// A DSLR through a serial shutter and a watched folder.
    Dslr,
}

/// Per-camera facts measured once and stored: settle frames, response.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraProfile {
    /// Frames to skip after an exposure change (after draining the queue).
    pub settle_frames: u32,
    /// Whether `settle_frames` was measured (`measure-latency`) or assumed.
    pub settle_measured: bool,
    /// Response for the settle ratio check: `srgb` (the curve webcams
    /// follow), `linear` (RAW), or a CSV path (`code,r,g,b`, g = ln
    /// exposure, e.g. a capture's `response.csv`). None: no ratio check.
    pub response: Option<String>,
    /// The sensor's electrons at full scale (gain 1), for the merge's
    /// noise model: a capture's `manifest.json` `hdr.full_well_e` measures
    /// it. None: measured from each capture's repeated stops, where it has
    /// them, else the simulator's default sensor.
    pub full_well_e: Option<f64>,
    /// Read noise, electrons RMS (with `full_well_e`).
    pub read_noise_e: Option<f64>,
}

impl Default for CameraProfile {
    fn default() -> Self {
        CameraProfile {
            settle_frames: 3,
            settle_measured: false,
            response: None,
            full_well_e: None,
            read_noise_e: None,
        }
    }
}

/// The bracket plan.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BracketSection {
    /// Exposure times: `"1/200"`, `"0.5"`, `"2"`.
    pub stops: Vec<String>,
    /// Extra stops shot through an ND filter.
    pub nd_stops: Vec<NdStop>,
    /// Linear gain for every stop.
    pub gain: f64,
    /// Lens f-number (recorded for absolute radiance).
    pub f_number: f64,
    /// Frames saved per stop (more averages noise).
    pub frames_per_stop: u32,
    /// Frames in the settle check window.
    pub settle_window: u32,
    /// Derive the plan from a metering frame instead of `stops`.
    pub auto: bool,
    /// `--auto` limits.
    pub auto_limits: AutoLimits,
    /// Mains frequency for the flicker-tolerant settle check (0 = unknown/none).
    pub mains_hz: f64,
}

impl Default for BracketSection {
    fn default() -> Self {
        BracketSection {
            stops: ["1/200", "1/100", "1/30", "1/2", "1", "2"].map(String::from).to_vec(),
            nd_stops: Vec::new(),
            gain: 1.0,
            f_number: crate::units::PAPER_F_NUMBER,
            frames_per_stop: 1,
            settle_window: 3,
            auto: false,
            auto_limits: AutoLimits::default(),
            mains_hz: 0.0,
        }
    }
}

/// A stop through a neutral-density filter.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NdStop {
    /// Exposure time.
    pub exposure: String,
    /// Optical density (3.0 = 1000×).
    pub od: f64,
}

/// Probe placement, recorded in the manifest (later from the marker pose).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProbeSection {
    /// Frame the pose is given in: `world` or `marker`.
    pub frame: ProbeFrame,
    /// Ball centre position, metres.
    pub position_m: [f64; 3],
    /// Orientation of the rig: yaw, pitch, roll in degrees.
    pub orientation_deg: [f64; 3],
    /// Ball diameter, metres.
    pub ball_diameter_m: f64,
    /// Ball circle in the image (cx, cy, r pixels): the settle check's
    /// region, and the unwrap's circle. Absent: the settle check reads the
    /// whole frame and the circle is detected in the merged radiance.
    pub ball_circle: Option<[f64; 3]>,
    /// Half-angle (degrees, seen from the ball) of the camera's own
    /// reflection at the ball's centre to mask and fill: the camera body's
    /// radius over its distance, atan(r/d), plus a margin. None: no mask.
    pub camera_mask_deg: Option<f64>,
    /// Mirror reflectance per channel (chrome ≈ 0.6–0.7); the map is divided by it.
    pub reflectance: [f64; 3],
    /// Measure the reflectance from the background seen both directly and
    /// in the ball (needs the perspective unwrap) instead of `reflectance`.
    pub measure_reflectance: bool,
    /// The probe camera's calibration (camera.yml from `lightprobe
    /// calibrate`): perspective-correct unwrap, the ball's position, markers.
    pub camera: Option<PathBuf>,
    /// The probe camera's intrinsics given in the config instead of a
    /// `camera.yml` (`fx`, `fy`, `cx`, `cy`, `width`, `height`,
    /// `distortion = { model = "pinhole5", k = [...] }`); not with `camera`.
    pub intrinsics: Option<crate::geom::CameraModel>,
    /// The marker that defines the frame when `frame = "marker"`.
    pub marker: MarkerSection,
}

/// An ArUco marker.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MarkerSection {
    /// Dictionary, e.g. `DICT_4X4_50`.
    pub dictionary: String,
    /// Marker id.
    pub id: i32,
    /// Printed side of the black square, metres.
    pub side_m: f64,
}

impl Default for MarkerSection {
    fn default() -> Self {
        MarkerSection {
            dictionary: "DICT_4X4_50".into(),
            id: 0,
            side_m: 0.1,
        }
    }
}

impl Default for ProbeSection {
    fn default() -> Self {
        ProbeSection {
            frame: ProbeFrame::World,
            position_m: [0.0; 3],
            orientation_deg: [0.0; 3],
            ball_diameter_m: 0.1,
            ball_circle: None,
            camera_mask_deg: None,
            reflectance: [0.65; 3],
            measure_reflectance: false,
            camera: None,
            intrinsics: None,
            marker: MarkerSection::default(),
        }
    }
}

/// Output.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputSection {
    /// Folder that receives capture folders.
    pub dir: PathBuf,
    /// Lossless compression of the capture's `radiance.exr`: `piz`
    /// (smallest), `zip`, `rle` or `none` (fastest to write).
    pub exr_compression: crate::io::exr::ExrCompression,
    /// Beside a simulated capture, write the simulator's truth
    /// (`truth.exr`, `truth.json`) for scoring. Nothing else reads it.
    pub write_truth: bool,
}

impl Default for OutputSection {
    fn default() -> Self {
        OutputSection {
            dir: "captures".into(),
            exr_compression: Default::default(),
            write_truth: true,
        }
    }
}

impl Config {
    /// Parses TOML text. `path` is used in messages and for relative paths.
    pub fn parse(text: &str, path: &Path) -> Result<Config, ConfigError> {
        // serde_path_to_error names the dotted key of a bad value
        // (`shutter.wiring: unknown variant …`), which toml's own message
        // gives only as a line.
        let de = toml::Deserializer::parse(text).map_err(|e| ConfigError::Syntax {
            path: path.to_path_buf(),
            message: e.to_string().trim().replace('\n', " "),
        })?;
        let mut cfg: Config = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            let message = e.into_inner().to_string().trim().replace('\n', " ");
            ConfigError::Syntax {
                path: path.to_path_buf(),
                message: if key == "." {
                    message
                } else {
                    format!("key `{key}`: {message}")
                },
            }
        })?;
        cfg.base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
        Config::parse(&text, path)
    }

    /// `[v4l2] device`: a node or udev link resolved against the config's
    /// folder, or a `usb:VID:PID[:SERIAL]` name as it is (looked up in
    /// sysfs when the camera opens: `camera::usb::resolve_v4l2_device`).
    pub fn v4l2_device(&self) -> PathBuf {
        if self.v4l2.device.to_str().is_some_and(|d| d.starts_with("usb:")) {
            self.v4l2.device.clone()
        } else {
            self.resolve(&self.v4l2.device)
        }
    }

    /// Resolves a path from the config relative to the config's folder.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }

    /// The daemon's captures folder: `output.dir` as is when absolute;
    /// else under `$STATE_DIRECTORY`, which systemd sets from the unit's
    /// `StateDirectory=` (`/var/lib/lightprobe`: the captures land in
    /// `/var/lib/lightprobe/captures`, not beside the config in `/etc`);
    /// else (run by hand) under the config file's folder.
    pub fn daemon_output_dir(&self) -> PathBuf {
        self.output_dir_under(std::env::var_os("STATE_DIRECTORY").as_deref())
    }

    /// [`Config::daemon_output_dir`] with `$STATE_DIRECTORY` given: its
    /// first entry (systemd joins several `StateDirectory=` with `:`), when
    /// that is an absolute path.
    pub fn output_dir_under(&self, state_directory: Option<&std::ffi::OsStr>) -> PathBuf {
        let dir = &self.output.dir;
        let state = state_directory
            .and_then(|s| s.to_str())
            .and_then(|s| s.split(':').next())
            .map(Path::new)
            .filter(|p| p.is_absolute());
        match state {
            Some(state) if dir.is_relative() => state.join(dir),
            _ => self.resolve(dir),
        }
    }

    /// Checks values that parse but make no sense.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.service.validate()?;
        let b = &self.bracket;
        if b.stops.is_empty() && b.nd_stops.is_empty() && !b.auto {
            return Err(ConfigError::invalid(
                "bracket.stops",
                "no stops: list at least one exposure, or set auto = true",
            ));
        }
        for (i, s) in b.stops.iter().enumerate() {
            parse_exposure(s).map_err(|m| ConfigError::invalid(format!("bracket.stops[{i}]"), m))?;
        }
        for (i, s) in b.nd_stops.iter().enumerate() {
            parse_exposure(&s.exposure)
                .map_err(|m| ConfigError::invalid(format!("bracket.nd_stops[{i}].exposure"), m))?;
            if !(s.od > 0.0 && s.od <= 6.0) {
                return Err(ConfigError::invalid(
                    format!("bracket.nd_stops[{i}].od"),
                    format!("{} must be in (0, 6]", s.od),
                ));
            }
        }
        if !(b.gain >= 1.0 && b.gain.is_finite()) {
            return Err(ConfigError::invalid("bracket.gain", format!("{} must be ≥ 1", b.gain)));
        }
        if !(b.f_number >= 0.5 && b.f_number <= 64.0) {
            return Err(ConfigError::invalid(
                "bracket.f_number",
                format!("{} must be in [0.5, 64]", b.f_number),
            ));
        }
        if !(1..=64).contains(&b.frames_per_stop) {
            return Err(ConfigError::invalid("bracket.frames_per_stop", "must be 1..=64"));
        }
        if !(2..=16).contains(&b.settle_window) {
            return Err(ConfigError::invalid("bracket.settle_window", "must be 2..=16 frames"));
        }
        if ![0.0, 50.0, 60.0].contains(&b.mains_hz) {
            return Err(ConfigError::invalid("bracket.mains_hz", "must be 0, 50 or 60"));
        }
        let a = &b.auto_limits;
        if !(1..=32).contains(&a.max_stops) {
            return Err(ConfigError::invalid("bracket.auto_limits.max_stops", "must be 1..=32"));
        }
        if !(a.time_budget_s > 0.0) {
            return Err(ConfigError::invalid(
                "bracket.auto_limits.time_budget_s",
                "must be positive",
            ));
        }
        if !(a.step_ev >= 0.5 && a.step_ev <= 4.0) {
            return Err(ConfigError::invalid(
                "bracket.auto_limits.step_ev",
                "must be in [0.5, 4] EV",
            ));
        }
        if self.profile.settle_frames > 60 {
            return Err(ConfigError::invalid(
                "profile.settle_frames",
                "more than 60 frames is not a latency",
            ));
        }
        if self.probe.reflectance.iter().any(|r| !(*r > 0.0 && *r <= 1.0)) {
            return Err(ConfigError::invalid(
                "probe.reflectance",
                "each channel must be in (0, 1] (chrome ≈ 0.6–0.7)",
            ));
        }
        if !(self.probe.marker.side_m > 0.0 && self.probe.marker.side_m < 10.0) {
            return Err(ConfigError::invalid("probe.marker.side_m", "must be in (0, 10) metres"));
        }
        if self.probe.camera.is_some() && self.probe.intrinsics.is_some() {
            return Err(ConfigError::invalid(
                "probe.intrinsics",
                "give the intrinsics either as probe.camera (a camera.yml) or as probe.intrinsics, not both",
            ));
        }
        if let Some(m) = &self.probe.intrinsics {
            let ok = [m.fx, m.fy, m.cx, m.cy].iter().all(|v| v.is_finite()) && m.fx > 0.0 && m.fy > 0.0;
            if !ok || m.width == 0 || m.height == 0 {
                return Err(ConfigError::invalid(
                    "probe.intrinsics",
                    "fx and fy must be positive, cx and cy finite, width and height non-zero",
                ));
            }
        }
        if let Some(d) = self.probe.camera_mask_deg {
            if !(0.0..90.0).contains(&d) {
                return Err(ConfigError::invalid(
                    "probe.camera_mask_deg",
                    format!("{d} must be in [0, 90)"),
                ));
            }
        }
        if self.camera.backend == Backend::Sim {
            self.sim.validate()?;
        }
        Ok(())
    }

    /// The camera profile: from `camera.profile_file` when it exists, else `[profile]`.
    pub fn camera_profile(&self) -> Result<CameraProfile, ConfigError> {
        match &self.camera.profile_file {
            Some(p) if self.resolve(p).exists() => {
                let path = self.resolve(p);
                let text = std::fs::read_to_string(&path).map_err(|e| ConfigError::Io {
                    path: path.clone(),
                    source: e,
                })?;
                toml::from_str(&text).map_err(|e| ConfigError::Syntax {
                    path,
                    message: e.to_string().trim().replace('\n', " "),
                })
            }
            _ => Ok(self.profile.clone()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(t: &str) -> Result<Config, ConfigError> {
        Config::parse(t, Path::new("test.toml"))
    }

    #[test]
    fn empty_config_is_the_paper_plan_on_the_simulator() {
        let c = parse("").unwrap();
        assert_eq!(c.camera.backend, Backend::Sim);
        assert_eq!(c.bracket.stops.len(), 6);
    }

    #[test]
    fn unknown_key_is_named() {
        let e = parse("[bracket]\nstopz = [\"1/30\"]\n").unwrap_err().to_string();
        assert!(e.contains("stopz") && e.contains("test.toml"), "{e}");
        let e = parse("[sim.sensor]\nfull_wel_e = 3\n").unwrap_err().to_string();
        assert!(e.contains("full_wel_e"), "{e}");
    }

    #[test]
    fn the_daemons_relative_output_dir_is_under_the_state_directory() {
        let mut c = Config::parse("", Path::new("/etc/lightprobe/lightprobe.toml")).unwrap();
        let under = |c: &Config, s: Option<&str>| c.output_dir_under(s.map(std::ffi::OsStr::new));
        let state = Some("/var/lib/lightprobe");
        assert_eq!(under(&c, state), Path::new("/var/lib/lightprobe/captures"));
        assert_eq!(
            under(&c, Some("/var/lib/a:/var/lib/b")),
            Path::new("/var/lib/a/captures")
        );
        // Not under systemd (or a value that is no folder): beside the config.
        for s in [None, Some(""), Some("relative/dir")] {
            assert_eq!(under(&c, s), Path::new("/etc/lightprobe/captures"), "{s:?}");
        }
        c.output.dir = "/srv/captures".into();
        assert_eq!(under(&c, state), Path::new("/srv/captures"));
    }

    #[test]
    fn bad_values_name_their_key() {
        for (t, key) in [
            ("[bracket]\nstops = [\"1/0\"]", "bracket.stops[0]"),
            ("[bracket]\nstops = [\"1/30\", \"fast\"]", "bracket.stops[1]"),
            ("[bracket]\ngain = 0.5", "bracket.gain"),
            (
                "[[bracket.nd_stops]]\nexposure = \"1/200\"\nod = -1",
                "bracket.nd_stops[0].od",
            ),
            ("[sim.sensor]\noutput_bits = 9", "sim.sensor.output_bits"),
            ("[sim.ball]\nreflectance = [0.6, 0.6, 1.5]", "sim.ball.reflectance"),
            ("[sim.flicker]\nmains_hz = 55", "sim.flicker.mains_hz"),
            ("[shutter]\nwiring = \"usb\"", "shutter.wiring"),
        ] {
            let e = parse(t).unwrap_err().to_string();
            assert!(e.contains(key), "{t:?}: {e}");
        }
        let e = parse("[bracket]\ngain = \"loud\"").unwrap_err().to_string();
        assert!(e.contains("gain"), "{e}");
    }
}
