//! The simulated DSLR body: the device side of a simulated DSLR rig.
//!
//! In: [`ShotEvent`]s from the simulated shutter port
//! ([`crate::shutter::sim`]), a render callback ([`RenderFn`]: actual
//! exposure and ISO → a [`Frame`]; the sensor simulator in the daemon, a
//! flat test image in tests), and a [`SimBodyConfig`]: watch folder, body
//! mode, f-number, ISO, output format and seed. Out: one image file per shot,
//! written atomically into the watch folder (`.name.tmp…`, fsync, rename,
//! through [`crate::io::atomic::write_atomic`]) with EXIF recording the
//! **actual** exposure, and a [`TruthLog`] of those exposures for tests.
//!
//! Actual exposure per mode:
//! - [`SimBodyMode::Bulb`]: the hold plus seeded Gaussian jitter
//!   ([`crate::rng::Rng`]), at least 100 µs;
//! - [`SimBodyMode::Body`]: the next value of a shutter-speed sequence
//!   (cycled, like AEB), whatever the hold.
//!
//! Exposures are quantised to what EXIF records (a rational exact to 1 µs,
//! [`crate::io::exif::exposure_rational`]) and the truth log holds exactly the
//! value the file's EXIF reads back as.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime};

use tracing::debug;

use crate::camera::Frame;
use crate::error::{CameraError, Error};
use crate::io::exif::{self, ExifRecord};
use crate::rng::Rng;
use crate::shutter::sim::{ShotEvent, ShotSink};

/// Renders a frame for (actual exposure, ISO).
pub type RenderFn = Box<dyn FnMut(Duration, u32) -> Result<Frame, CameraError> + Send>;

/// The actual exposure of every shot, in order (a test probe).
pub type TruthLog = Arc<Mutex<Vec<Duration>>>;

/// How the simulated body times exposures.
#[derive(Clone, Debug, PartialEq)]
pub enum SimBodyMode {
    /// Bulb: actual = hold + N(0, jitter²).
    Bulb {
        /// 1σ of the timing jitter.
        jitter: Duration,
    },
    /// Body-timed: the shutter speeds, cycled per shot.
    Body {
        /// The sequence (AEB-like).
        speeds: Vec<Duration>,
    },
}

/// File format the body writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BodyFormat {
    /// 8-bit PNG.
    Png8,
    /// 16-bit PNG (samples left-aligned from the frame's bit depth).
    Png16,
    /// Baseline JPEG, 8-bit.
    Jpeg {
        /// 1..=100.
        quality: u8,
    },
}

/// Configuration of a [`SimDslrBody`].
#[derive(Clone, Debug, PartialEq)]
pub struct SimBodyConfig {
    /// Where files are written.
    pub watch_dir: PathBuf,
    /// Exposure timing.
    pub mode: SimBodyMode,
    /// `FNumber` recorded.
    pub f_number: f64,
    /// ISO passed to the renderer and recorded.
    pub iso: u32,
    /// Output format.
    pub format: BodyFormat,
    /// Seed of the jitter.
    pub seed: u64,
    /// `Make` / `Model`.
    pub make: String,
    /// `Model`.
    pub model: String,
    /// Number of the first file (`IMG_0001`).
    pub first_number: u32,
}

impl SimBodyConfig {
    /// Defaults: f/8, ISO 100, seed 1, files `IMG_0001…`.
    pub fn new(watch_dir: impl Into<PathBuf>, mode: SimBodyMode, format: BodyFormat) -> Self {
        SimBodyConfig {
            watch_dir: watch_dir.into(),
            mode,
            f_number: 8.0,
            iso: 100,
            format,
            seed: 1,
            make: "lightprobe".into(),
            model: "SimDSLR".into(),
            first_number: 1,
        }
    }
}

/// The simulated body: renders and writes one file per shot.
pub struct SimDslrBody {
    cfg: SimBodyConfig,
    render: RenderFn,
    rng: Rng,
    shots: u64,
    truth: TruthLog,
}

const BODY: &str = "sim-dslr-body";

fn camera_error(e: Error) -> CameraError {
    match e {
        Error::Camera(c) => c,
        Error::Io {
            context,
            path,
            source,
        } => CameraError::Device {
            camera: BODY.into(),
            context: format!("{context} {}", path.display()),
            source,
        },
        other => CameraError::BadData {
            camera: BODY.into(),
            detail: other.to_string(),
        },
    }
}

impl SimDslrBody {
    /// A body and the handle on its truth log.
    pub fn new(cfg: SimBodyConfig, render: RenderFn) -> (Self, TruthLog) {
        let truth = TruthLog::default();
        let rng = Rng::new(cfg.seed);
        let body = SimDslrBody {
            cfg,
            render,
            rng,
            shots: 0,
            truth: truth.clone(),
        };
        (body, truth)
    }

    /// Handles one shot: renders, encodes with EXIF, writes the file.
    /// Returns its path.
    pub fn on_shot(&mut self, ev: ShotEvent) -> Result<PathBuf, CameraError> {
        let wanted = match &self.cfg.mode {
            SimBodyMode::Bulb { jitter } => {
                let j = self.rng.normal() * jitter.as_secs_f64();
                Duration::from_secs_f64((ev.held.as_secs_f64() + j).max(1e-4))
            }
            SimBodyMode::Body { speeds } => match speeds.len() {
                0 => {
                    return Err(CameraError::BadData {
                        camera: BODY.into(),
                        detail: "simulated body has no shutter speeds configured".into(),
                    })
                }
                n => speeds[(self.shots % n as u64) as usize],
            },
        };
        let (num, den) = exif::exposure_rational(wanted);
        let actual = exif::rational_duration(num, den).unwrap_or(wanted);
        let number = self.cfg.first_number as u64 + self.shots;
        self.shots += 1;
        let frame = (self.render)(actual, self.cfg.iso)?;
        let (dt, ss) = exif::exif_datetime(SystemTime::now());
        let tiff = exif::build_exif(&ExifRecord {
            make: self.cfg.make.clone(),
            model: self.cfg.model.clone(),
            exposure: actual,
            f_number: Some(self.cfg.f_number),
            iso: Some(self.cfg.iso),
            date_time_original: Some(dt),
            sub_sec: Some(ss),
        });
        let bd = u32::from(frame.bit_depth.clamp(1, 16));
        let to8 = |v: u16| if bd > 8 { v >> (bd - 8) } else { v };
        let (ext, bytes) = match self.cfg.format {
            BodyFormat::Png8 => {
                let px: Vec<u16> = frame.pixels.iter().map(|&v| to8(v)).collect();
                (
                    "png",
                    exif::encode_png_with_exif(frame.width, frame.height, 8, &px, &tiff),
                )
            }
            BodyFormat::Png16 => {
                let px: Vec<u16> = frame.pixels.iter().map(|&v| v << (16 - bd)).collect();
                (
                    "png",
                    exif::encode_png_with_exif(frame.width, frame.height, 16, &px, &tiff),
                )
            }
            BodyFormat::Jpeg { quality } => {
                let px: Vec<u8> = frame
                    .pixels
                    .iter()
                    .map(|&v| to8(v).min(255) as u8)
                    .collect();
                let mut jpeg = Vec::new();
                let enc = image::codecs::jpeg::JpegEncoder::new_with_quality(
                    &mut jpeg,
                    quality.clamp(1, 100),
                )
                .encode(
                    &px,
                    frame.width,
                    frame.height,
                    image::ExtendedColorType::Rgb8,
                );
                let bytes = enc
                    .map_err(|e| Error::bad_input("<sim jpeg>", format!("JPEG encoder: {e}")))
                    .and_then(|()| exif::embed_in_jpeg(&jpeg, &tiff));
                ("jpg", bytes)
            }
        };
        let bytes = bytes.map_err(camera_error)?;
        let path = self.cfg.watch_dir.join(format!("IMG_{number:04}.{ext}"));
        crate::io::atomic::write_atomic(&path, &bytes).map_err(camera_error)?;
        debug!(file = %path.display(), held = ?ev.held, ?actual, "simulated DSLR wrote a frame");
        self.truth
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(actual);
        Ok(path)
    }

    /// The body as the shutter port's [`ShotSink`].
    pub fn into_sink(mut self) -> ShotSink {
        Box::new(move |ev| self.on_shot(ev).map(|_| ()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::dslr::{DslrCamera, DslrConfig, DslrMode};
    use crate::camera::Camera;
    use crate::shutter::sim::{sim_shutter, SimDevice, SimPortConfig, SimProbe};
    use crate::shutter::{Line, ShutterTiming, Wiring};
    use std::path::Path;

    /// A flat 8×6 image whose value is proportional to the exposure.
    fn flat(bits: u8) -> RenderFn {
        Box::new(move |t, _iso| {
            let max = ((1u32 << bits) - 1) as f64;
            let v = (t.as_secs_f64() * 400.0 * max / 255.0).min(max) as u16;
            Ok(Frame {
                seq: 0,
                timestamp: Duration::ZERO,
                width: 8,
                height: 6,
                bit_depth: bits,
                pixels: vec![v; 144],
                reported: None,
            })
        })
    }

    fn truth(t: &TruthLog) -> Vec<Duration> {
        t.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    fn dslr_config(dir: &Path, mode: DslrMode) -> DslrConfig {
        let mut c = DslrConfig::new(dir, mode);
        c.poll_interval = Duration::from_millis(5);
        c.frame_timeout = Duration::from_millis(300);
        c.arm_quiet = Duration::from_millis(10);
        c
    }

    fn open(
        wiring: Wiring,
        faults: Option<usize>,
        sink: ShotSink,
    ) -> (Box<dyn crate::shutter::Shutter>, SimProbe) {
        let mut port = SimPortConfig::new(SimDevice::for_wiring(&wiring));
        port.disconnect_after_writes = faults;
        let (s, probe) =
            sim_shutter(wiring, ShutterTiming::default(), port, sink).expect("shutter");
        (Box::new(s), probe)
    }

    fn speeds() -> SimBodyMode {
        SimBodyMode::Body {
            speeds: [200u32, 30, 2]
                .iter()
                .map(|&n| Duration::from_secs_f64(1.0 / n as f64))
                .collect(),
        }
    }

    #[test]
    fn three_shot_bracket_reports_body_truth_not_plan() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (body, log) = SimDslrBody::new(
            SimBodyConfig::new(dir.path(), speeds(), BodyFormat::Jpeg { quality: 95 }),
            flat(8),
        );
        let (shutter, probe) = open(Wiring::default(), None, body.into_sink());
        let mut cam =
            DslrCamera::new(shutter, dslr_config(dir.path(), DslrMode::Body)).expect("arm");
        let plan = [
            Duration::from_millis(10),
            Duration::from_millis(100),
            Duration::from_secs(1),
        ];
        let mut got = Vec::new();
        for p in plan {
            assert_eq!(cam.set_exposure(p).expect("set"), p);
            let f = cam.next_frame().expect("frame");
            assert_eq!((f.width, f.height, f.bit_depth), (8, 6, 8));
            got.push((f.reported.as_ref().expect("exif").exposure, f.at(0, 0, 1)));
        }
        let t = truth(&log);
        assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), t);
        assert_ne!(t, plan);
        assert!(
            got[0].1 < got[1].1 && got[1].1 < got[2].1,
            "brightness follows exposure {got:?}"
        );
        assert_eq!(probe.log().shots.len(), 3);
        assert_eq!(cam.info().width, 8);
    }

    #[test]
    fn bulb_jitter_is_reflected_in_exif() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mode = SimBodyMode::Bulb {
            jitter: Duration::from_millis(3),
        };
        let (body, log) = SimDslrBody::new(
            SimBodyConfig::new(dir.path(), mode, BodyFormat::Png16),
            flat(12),
        );
        let wiring = Wiring::Direct {
            focus: Some(Line::Dtr),
            shutter: Line::Rts,
        };
        let (shutter, _) = open(wiring, None, body.into_sink());
        let mut cam =
            DslrCamera::new(shutter, dslr_config(dir.path(), DslrMode::Bulb)).expect("arm");
        let hold = cam
            .set_exposure(Duration::from_micros(500_400))
            .expect("bulb");
        assert_eq!(hold, Duration::from_millis(500));
        let frames: Vec<Frame> = (0..3).map(|_| cam.next_frame().expect("frame")).collect();
        let t = truth(&log);
        assert_eq!(t.len(), 4, "the glitch shot plus three");
        for (f, actual) in frames.iter().zip(&t[1..]) {
            assert_eq!(f.bit_depth, 16);
            assert_eq!(f.reported.as_ref().map(|r| r.exposure), Some(*actual));
            assert!(
                actual.abs_diff(hold) < Duration::from_millis(20),
                "{actual:?}"
            );
        }
        assert!(t[1..].iter().any(|a| *a != hold), "jitter shows: {t:?}");
    }

    #[test]
    fn direct_wiring_open_glitch_file_is_not_a_frame() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (body, log) = SimDslrBody::new(
            SimBodyConfig::new(dir.path(), speeds(), BodyFormat::Png8),
            flat(8),
        );
        let wiring = Wiring::Direct {
            focus: None,
            shutter: Line::Dtr,
        };
        let (shutter, probe) = open(wiring, None, body.into_sink());
        // The open glitch fired the camera before it was armed.
        assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 1);
        assert_eq!(probe.log().shots.len(), 1);
        let mut cam =
            DslrCamera::new(shutter, dslr_config(dir.path(), DslrMode::Body)).expect("arm");
        let a = cam
            .next_frame()
            .expect("frame 1")
            .reported
            .expect("exif")
            .exposure;
        let b = cam
            .next_frame()
            .expect("frame 2")
            .reported
            .expect("exif")
            .exposure;
        assert_eq!(truth(&log), [Duration::from_millis(5), a, b]);
        assert_eq!((a, b), (truth(&log)[1], truth(&log)[2]));
        assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 3);
    }

    #[test]
    fn port_disconnect_mid_bracket() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (body, _) = SimDslrBody::new(
            SimBodyConfig::new(dir.path(), speeds(), BodyFormat::Png8),
            flat(8),
        );
        let (shutter, _) = open(Wiring::default(), Some(4), body.into_sink());
        let mut cam =
            DslrCamera::new(shutter, dslr_config(dir.path(), DslrMode::Body)).expect("arm");
        cam.next_frame().expect("frame 1");
        let e = cam.next_frame().expect_err("gone");
        assert!(matches!(e, CameraError::Disconnected { .. }), "{e}");
        assert!(e.to_string().contains("sim-shutter"), "{e}");
    }

    #[test]
    fn timeout_when_no_file_arrives() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (shutter, _) = open(Wiring::default(), None, Box::new(|_| Ok(())));
        let mut cam =
            DslrCamera::new(shutter, dslr_config(dir.path(), DslrMode::Bulb)).expect("arm");
        cam.set_exposure(Duration::from_millis(50)).expect("bulb");
        let e = cam.next_frame().expect_err("no file");
        assert!(
            matches!(e, CameraError::Timeout { waited, .. } if waited == Duration::from_millis(300)),
            "{e}"
        );
    }

    #[test]
    fn corrupt_or_exif_less_files_are_clear_errors() {
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(dir.path().join("OLD_0001.jpg"), b"junk from before arming").expect("write");
        let d = dir.path().to_path_buf();
        let mut n = 0;
        let sink: ShotSink = Box::new(move |_| {
            n += 1;
            let (name, bytes) = if n == 1 {
                (
                    "IMG_0001.jpg",
                    b"\xFF\xD8\xFF\xE1 not really a jpeg".to_vec(),
                )
            } else {
                let mut png = Vec::new();
                image::RgbImage::new(2, 2)
                    .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
                    .map_err(|e| CameraError::BadData {
                        camera: "t".into(),
                        detail: e.to_string(),
                    })?;
                ("IMG_0002.png", png)
            };
            crate::io::atomic::write_atomic(&d.join(name), &bytes).map_err(camera_error)
        });
        let (shutter, _) = open(Wiring::default(), None, sink);
        let mut cam =
            DslrCamera::new(shutter, dslr_config(dir.path(), DslrMode::Body)).expect("arm");
        let e = cam.next_frame().expect_err("corrupt").to_string();
        assert!(
            e.contains("IMG_0001.jpg") && e.contains("cannot decode"),
            "{e}"
        );
        let e = cam.next_frame().expect_err("no exif").to_string();
        assert!(e.contains("IMG_0002.png") && e.contains("no EXIF"), "{e}");
    }
}
