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
//!   (cycled, like AEB), whatever the hold; [`ModeDial`] sets a new one
//!   between brackets, which starts again from its first speed.
//!
//! Exposures are quantised to what EXIF records (a rational exact to 1 µs,
//! [`crate::io::exif::exposure_rational`]) and the truth log holds exactly the
//! value the file's EXIF reads back as.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime};

use tracing::debug;

use crate::error::{CameraError, Error};
use crate::image::Frame;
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
    dial: ModeDial,
    /// Shots since the mode was last set (where a speed sequence is).
    cycle: u64,
}

/// The body's mode dial, for whoever sets the body up between brackets (an
/// operator dialling in the next bracket's speeds or AEB): a new mode takes
/// effect at the next shot, and a speed sequence starts again from its
/// first speed.
#[derive(Clone, Debug, Default)]
pub struct ModeDial(Arc<Mutex<Option<SimBodyMode>>>);

impl ModeDial {
    /// Sets the mode for the shots from now on.
    pub fn set(&self, mode: SimBodyMode) {
        *self.0.lock().unwrap_or_else(|p| p.into_inner()) = Some(mode);
    }
}

const BODY: &str = "sim-dslr-body";

fn camera_error(e: Error) -> CameraError {
    match e {
        Error::Camera(c) => c,
        Error::Io { context, path, source } => CameraError::Device {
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
            dial: ModeDial::default(),
            cycle: 0,
        };
        (body, truth)
    }

    /// The body's mode dial (its mode starts as [`SimBodyConfig::mode`]).
    pub fn dial(&self) -> ModeDial {
        self.dial.clone()
    }

    /// Handles one shot: renders, encodes with EXIF, writes the file.
    /// Returns its path.
    pub fn on_shot(&mut self, ev: ShotEvent) -> Result<PathBuf, CameraError> {
        if let Some(mode) = self.dial.0.lock().unwrap_or_else(|p| p.into_inner()).take() {
            self.cfg.mode = mode;
            self.cycle = 0;
        }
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
                n => speeds[(self.cycle % n as u64) as usize],
            },
        };
        let (num, den) = exif::exposure_rational(wanted);
        let actual = exif::rational_duration(num, den).unwrap_or(wanted);
        let number = self.cfg.first_number as u64 + self.shots;
        self.shots += 1;
        self.cycle += 1;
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
        let (ext, bytes) =
            match self.cfg.format {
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
                    let px: Vec<u8> = frame.pixels.iter().map(|&v| to8(v).min(255) as u8).collect();
                    let mut jpeg = Vec::new();
                    let enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, quality.clamp(1, 100))
                        .encode(&px, frame.width, frame.height, image::ExtendedColorType::Rgb8);
                    let bytes = enc
                        .map_err(|e| Error::encode("JPEG", e))
                        .and_then(|()| exif::embed_in_jpeg(&jpeg, &tiff));
                    ("jpg", bytes)
                }
            };
        let bytes = bytes.map_err(camera_error)?;
        let path = self.cfg.watch_dir.join(format!("IMG_{number:04}.{ext}"));
        crate::io::atomic::write_atomic(&path, &bytes).map_err(camera_error)?;
        debug!(file = %path.display(), held = ?ev.held, ?actual, "simulated DSLR wrote a frame");
        self.truth.lock().unwrap_or_else(|p| p.into_inner()).push(actual);
        Ok(path)
    }

    /// The body as the shutter port's [`ShotSink`].
    pub fn into_sink(mut self) -> ShotSink {
        Box::new(move |ev| self.on_shot(ev).map(|_| ()))
    }
}

#[cfg(test)]
mod tests;
