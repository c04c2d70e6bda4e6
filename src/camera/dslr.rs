//! A DSLR that shoots the whole bracket: fired through a [`Shutter`], its
//! frames arriving as files in a watched folder, with EXIF.
//!
//! In: an **already open** [`Shutter`] (see [`crate::shutter`]: opening the
//! port can fire a directly wired shutter) and a [`DslrConfig`] — the folder
//! the tether/upload software or card reader writes into, and the
//! [`DslrMode`]. Out: one [`Frame`] per [`Camera::next_frame`]: the camera is
//! fired, the next *new* JPEG or PNG in the folder is decoded by the `image`
//! crate (8-bit → `bit_depth` 8, 16-bit → 16; RGB interleaved), and its EXIF
//! goes into [`Frame::reported`]. **The applied exposure is the EXIF
//! `ExposureTime`, never the plan**: a body-timed shot uses whatever the
//! operator set on the body, and a bulb exposure is the hold plus the body's
//! shutter lag and the host's timing jitter.
//!
//! Arming: [`DslrCamera::new`] snapshots the folder's existing files *after*
//! the port was opened (it takes the open shutter), then waits until the
//! folder has been quiet for [`DslrConfig::arm_quiet`], so a spurious frame
//! fired by the open glitch is ignored even when the upload lags. Files that
//! appear between frames without being asked for are ignored too (warned).
//!
//! A file is taken once it is complete: dot files and `.tmp`/`.part`/
//! `.crdownload` names (temp files of atomic writers) are skipped, and the
//! size must be non-zero and equal on two consecutive polls. RAW files
//! (RAW+JPEG shooting) and other non-JPEG/PNG files are skipped.
//!
//! Modes: [`DslrMode::Bulb`] — the daemon holds the shutter for the exposure,
//! quantised to 1 ms; short bulb exposures are inaccurate, so below
//! [`DslrConfig::bulb_min`] they are refused and below 10× the configured
//! jitter they are warned about. [`DslrMode::Body`] — the operator sets the
//! shutter speed (or AEB) on the body; the daemon presses for
//! [`DslrConfig::press`].
//!
//! [`Camera::info`] reports width and height 0 until the first frame arrives
//! (the body decides the format), then the first frame's format.
//!
//! The simulated body (device side for tests and the simulator) is
//! [`sim::SimDslrBody`], in `src/camera/dslr/sim.rs`.

use std::collections::HashSet;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

use tracing::{debug, info, warn};

use super::{Camera, CameraInfo, CameraLimits};
use crate::error::CameraError;
use crate::image::Frame;
use crate::shutter::Shutter;
use crate::units::fmt_exposure;

pub mod sim;

/// Who times the exposure.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DslrMode {
    /// The body is in bulb mode; the daemon holds the shutter for the exposure.
    Bulb,
    /// The body times the exposure (operator-set speed or AEB); the daemon
    /// presses briefly.
    Body,
}

/// The filter changer type, shared by every backend (see [`super::NdChanger`]).
pub use super::NdChanger;

/// Configuration of a [`DslrCamera`].
#[derive(Clone, Debug, PartialEq)]
pub struct DslrConfig {
    /// Camera id (in errors, manifests).
    pub id: String,
    /// Model name.
    pub model: String,
    /// Folder the frames arrive in.
    pub watch_dir: PathBuf,
    /// Who times the exposure.
    pub mode: DslrMode,
    /// Press length for a body-timed shot (default 200 ms).
    pub press: Duration,
    /// Shortest body shutter speed (default 1/8000 s).
    pub body_min: Duration,
    /// Longest body shutter speed (default 30 s).
    pub body_max: Duration,
    /// Shortest bulb exposure accepted (default 1/30 s).
    pub bulb_min: Duration,
    /// Longest bulb exposure accepted (default 15 min).
    pub bulb_max: Duration,
    /// Expected bulb timing jitter, 1σ (default 5 ms).
    pub bulb_jitter: Duration,
    /// Wait for the file after the shot (plus the requested exposure in body
    /// mode) before [`CameraError::Timeout`] (default 30 s).
    pub frame_timeout: Duration,
    /// Folder poll interval (default 100 ms).
    pub poll_interval: Duration,
    /// Quiet time required while arming (default 1 s).
    pub arm_quiet: Duration,
}

impl DslrConfig {
    /// Defaults for `watch_dir` in `mode`.
    pub fn new(watch_dir: impl Into<PathBuf>, mode: DslrMode) -> Self {
        DslrConfig {
            id: "dslr".into(),
            model: "DSLR".into(),
            watch_dir: watch_dir.into(),
            mode,
            press: Duration::from_millis(200),
            body_min: Duration::from_micros(125),
            body_max: Duration::from_secs(30),
            bulb_min: Duration::from_secs_f64(1.0 / 30.0),
            bulb_max: Duration::from_secs(900),
            bulb_jitter: Duration::from_millis(5),
            frame_timeout: Duration::from_secs(30),
            poll_interval: Duration::from_millis(100),
            arm_quiet: Duration::from_secs(1),
        }
    }
}

/// A DSLR fired through a shutter cable, frames from a watched folder.
pub struct DslrCamera {
    shutter: Box<dyn Shutter>,
    cfg: DslrConfig,
    info: CameraInfo,
    seen: HashSet<OsString>,
    requested: Duration,
    seq: u64,
    armed_at: Instant,
    nd: Option<NdChanger>,
}

/// A new file in the watch folder: name, size, modification time.
type Candidate = (OsString, u64, SystemTime);

fn is_temp_name(name: &str) -> bool {
    let lower = name.to_ascii_lowercase();
    name.starts_with('.')
        || [".tmp", ".part", ".partial", ".crdownload", "~"]
            .iter()
            .any(|s| lower.ends_with(s))
}

fn is_image_name(name: &str) -> bool {
    let lower = name.to_ascii_lowercase();
    [".jpg", ".jpeg", ".png"].iter().any(|s| lower.ends_with(s))
}

impl DslrCamera {
    /// Arms the camera: `shutter` must already be open (and stays owned here);
    /// the folder's current files, and any that appear until it has been
    /// quiet for `arm_quiet`, are never returned as frames.
    pub fn new(shutter: Box<dyn Shutter>, cfg: DslrConfig) -> Result<Self, CameraError> {
        let (exposure_min, exposure_max, exposure_step) = match cfg.mode {
            DslrMode::Bulb => (cfg.bulb_min, cfg.bulb_max, Duration::from_millis(1)),
            DslrMode::Body => (cfg.body_min, cfg.body_max, Duration::from_micros(1)),
        };
        let info = CameraInfo {
            id: cfg.id.clone(),
            backend: "dslr".into(),
            model: cfg.model.clone(),
            width: 0,
            height: 0,
            bit_depth: 8,
            limits: CameraLimits {
                exposure_min,
                exposure_max,
                exposure_step,
                gain_min: 1.0,
                gain_max: 1.0,
                frame_interval: Duration::from_secs(1),
                nd_available: false,
            },
            on_demand: true,
        };
        let mut cam = DslrCamera {
            shutter,
            requested: exposure_min,
            cfg,
            info,
            seen: HashSet::new(),
            seq: 0,
            armed_at: Instant::now(),
            nd: None,
        };
        cam.seen = cam.list()?.into_iter().collect();
        let start = Instant::now();
        let mut quiet_since = Instant::now();
        while quiet_since.elapsed() < cam.cfg.arm_quiet && start.elapsed() < cam.cfg.arm_quiet * 10 {
            std::thread::sleep(cam.cfg.poll_interval.min(cam.cfg.arm_quiet));
            if cam.absorb_strays("while arming (a shot fired by the port's open glitch?)")? > 0 {
                quiet_since = Instant::now();
            }
        }
        info!(
            camera = %cam.cfg.id, shutter = cam.shutter.id(), dir = %cam.cfg.watch_dir.display(),
            existing = cam.seen.len(), mode = ?cam.cfg.mode, "DSLR armed"
        );
        cam.armed_at = Instant::now();
        Ok(cam)
    }

    /// Adds a filter changer, making [`Camera::set_nd`] usable.
    pub fn with_nd_changer(mut self, changer: NdChanger) -> Self {
        self.nd = Some(changer);
        self.info.limits.nd_available = true;
        self
    }

    fn dir_error(&self, context: String, source: std::io::Error) -> CameraError {
        CameraError::Device {
            camera: self.cfg.id.clone(),
            context,
            source,
        }
    }

    /// All names in the watch folder.
    fn list(&self) -> Result<Vec<OsString>, CameraError> {
        let dir = &self.cfg.watch_dir;
        let rd =
            std::fs::read_dir(dir).map_err(|e| self.dir_error(format!("read watch folder {}", dir.display()), e))?;
        Ok(rd.filter_map(|e| e.ok()).map(|e| e.file_name()).collect())
    }

    /// New, complete-looking JPEG/PNG files; other new files are marked seen.
    fn scan(&mut self) -> Result<Vec<Candidate>, CameraError> {
        let mut out = Vec::new();
        for name in self.list()? {
            if self.seen.contains(&name) {
                continue;
            }
            let text = name.to_string_lossy().into_owned();
            if is_temp_name(&text) {
                continue;
            }
            let path = self.cfg.watch_dir.join(&name);
            let Ok(meta) = std::fs::metadata(&path) else {
                continue;
            };
            if !meta.is_file() {
                continue;
            }
            if !is_image_name(&text) {
                debug!(file = %path.display(), "not a JPEG or PNG (RAW?); ignored");
                self.seen.insert(name);
                continue;
            }
            let mtime = meta.modified().unwrap_or(SystemTime::UNIX_EPOCH);
            out.push((name, meta.len(), mtime));
        }
        Ok(out)
    }

    /// Marks every new file as not ours. Returns how many.
    fn absorb_strays(&mut self, why: &str) -> Result<usize, CameraError> {
        let strays = self.scan()?;
        for (name, ..) in &strays {
            warn!(camera = %self.cfg.id, file = ?name, "file appeared {why}; not a bracket frame, ignored");
        }
        let n = strays.len();
        self.seen.extend(strays.into_iter().map(|(n, ..)| n));
        Ok(n)
    }

    /// Waits for one new file whose size is stable over two polls.
    fn wait_for_file(&mut self, limit: Duration) -> Result<PathBuf, CameraError> {
        let start = Instant::now();
        let mut sizes = std::collections::HashMap::<OsString, u64>::new();
        loop {
            let mut stable = Vec::new();
            for (name, size, mtime) in self.scan()? {
                if size > 0 && sizes.get(&name) == Some(&size) {
                    stable.push((mtime, name.clone()));
                }
                sizes.insert(name, size);
            }
            stable.sort();
            if let Some((_, first)) = stable.first().cloned() {
                for (_, extra) in &stable[1..] {
                    warn!(camera = %self.cfg.id, file = ?extra, "more than one file for one shot; extra ignored");
                    self.seen.insert(extra.clone());
                }
                self.seen.insert(first.clone());
                return Ok(self.cfg.watch_dir.join(first));
            }
            if start.elapsed() >= limit {
                return Err(CameraError::Timeout {
                    camera: format!("{} (no new file in {})", self.cfg.id, self.cfg.watch_dir.display()),
                    waited: limit,
                });
            }
            std::thread::sleep(self.cfg.poll_interval);
        }
    }

    /// Decodes a frame file and its EXIF.
    fn load(&mut self, path: &Path, timestamp: Duration) -> Result<Frame, CameraError> {
        let bad = |detail: String| CameraError::BadData {
            camera: self.cfg.id.clone(),
            detail,
        };
        let bytes = std::fs::read(path).map_err(|e| self.dir_error(format!("read frame {}", path.display()), e))?;
        let img = image::load_from_memory(&bytes).map_err(|e| {
            bad(format!(
                "{}: cannot decode as JPEG/PNG ({e}); the file is corrupt or was not written atomically",
                path.display()
            ))
        })?;
        let reported = crate::io::exif::read_exposure_from_bytes(&bytes, path).map_err(|e| bad(e.to_string()))?;
        let color = img.color();
        let bits = u32::from(color.bytes_per_pixel()) * 8 / u32::from(color.channel_count().max(1));
        let (width, height) = (img.width(), img.height());
        let (bit_depth, pixels) = if bits > 8 {
            (16u8, img.into_rgb16().into_raw())
        } else {
            (8u8, img.into_rgb8().into_raw().into_iter().map(u16::from).collect())
        };
        let first = self.info.width == 0;
        if !first && (self.info.width, self.info.height, self.info.bit_depth) != (width, height, bit_depth) {
            warn!(camera = %self.cfg.id, file = %path.display(), width, height, bit_depth, "frame format changed");
        }
        (self.info.width, self.info.height, self.info.bit_depth) = (width, height, bit_depth);
        let exif = reported.exposure;
        let bulb = self.cfg.mode == DslrMode::Bulb;
        if bulb && exif.abs_diff(self.requested) > self.cfg.bulb_jitter * 10 {
            warn!(camera = %self.cfg.id, held = %fmt_exposure(self.requested), exif = %fmt_exposure(exif),
                "EXIF exposure far from the bulb hold; using EXIF");
        }
        info!(camera = %self.cfg.id, file = %path.display(), seq = self.seq, exposure = %fmt_exposure(exif), "frame");
        let seq = self.seq;
        self.seq += 1;
        Ok(Frame {
            seq,
            timestamp,
            width,
            height,
            bit_depth,
            pixels,
            reported: Some(reported),
        })
    }
}

impl Camera for DslrCamera {
    fn info(&self) -> &CameraInfo {
        &self.info
    }

    /// Bulb: returns the hold, quantised to 1 ms. Body: returns the request;
    /// the body's own setting, recorded in EXIF, is what counts.
    fn set_exposure(&mut self, exposure: Duration) -> Result<Duration, CameraError> {
        let (min, max) = (self.info.limits.exposure_min, self.info.limits.exposure_max);
        let slack = Duration::from_micros(1);
        if exposure + slack < min || exposure > max + slack {
            return Err(CameraError::ControlOutOfRange {
                control: format!("{} {:?}-mode exposure", self.cfg.id, self.cfg.mode),
                value: fmt_exposure(exposure),
                min: fmt_exposure(min),
                max: fmt_exposure(max),
            });
        }
        self.requested = match self.cfg.mode {
            DslrMode::Bulb => {
                let hold = Duration::from_millis(((exposure.as_micros() + 500) / 1000) as u64);
                if hold < self.cfg.bulb_jitter * 10 {
                    warn!(camera = %self.cfg.id, hold = %fmt_exposure(hold), jitter = ?self.cfg.bulb_jitter,
                        "bulb exposure shorter than 10× the timing jitter: expect inaccurate exposures");
                }
                hold
            }
            DslrMode::Body => {
                info!(camera = %self.cfg.id, requested = %fmt_exposure(exposure),
                    "body mode: set the shutter speed on the body (or AEB); each frame's EXIF ExposureTime is authoritative");
                exposure
            }
        };
        Ok(self.requested)
    }

    fn set_gain(&mut self, gain: f64) -> Result<f64, CameraError> {
        if (gain - 1.0).abs() < 1e-9 {
            return Ok(1.0);
        }
        Err(CameraError::Unsupported {
            camera: self.cfg.id.clone(),
            what: format!("set gain {gain} (set ISO on the body; each frame's EXIF records it)"),
        })
    }

    fn set_nd(&mut self, od: f64) -> Result<f64, CameraError> {
        match &mut self.nd {
            Some(changer) => changer(od),
            None if od == 0.0 => Ok(1.0),
            None => Err(CameraError::Unsupported {
                camera: self.cfg.id.clone(),
                what: format!("fit an ND filter of OD {od} (no filter changer configured)"),
            }),
        }
    }

    /// Nothing is queued: each frame is fired on demand.
    fn drain(&mut self) -> Result<usize, CameraError> {
        Ok(0)
    }

    /// Fires, then waits for the new file and decodes it.
    fn next_frame(&mut self) -> Result<Frame, CameraError> {
        self.absorb_strays("between frames without a shot")?;
        let (hold, extra) = match self.cfg.mode {
            DslrMode::Bulb => (self.requested, Duration::ZERO),
            DslrMode::Body => (self.cfg.press, self.requested),
        };
        let timestamp = self.armed_at.elapsed();
        self.shutter.shoot(hold)?;
        let path = self.wait_for_file(self.cfg.frame_timeout + extra)?;
        self.load(&path, timestamp)
    }

    /// On demand: no settle frames exist, so none are fired.
    fn skip_frames(&mut self, n: usize) -> Result<(), CameraError> {
        debug!(camera = %self.cfg.id, n, "on-demand camera: no settle frames to skip");
        Ok(())
    }
}

#[cfg(test)]
mod tests;
