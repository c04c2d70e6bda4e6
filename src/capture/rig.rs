//! Opening real hardware from a config: a V4L2 webcam, or a DSLR fired
//! through a serial shutter (real, or the simulator's port and body).
//!
//! In: a [`Config`], a [`Rig`] (what stays open between captures) and an
//! [`Operator`] (who fits an ND filter by hand). Out: an [`OpenedCamera`].
//!
//! Start-up order matters for a DSLR: the serial port is opened first and
//! held (opening raises DTR/RTS, which can fire a directly wired shutter or
//! reset a microcontroller), and only then is the camera armed — its
//! snapshot of the watched folder is taken after the open, so a glitch shot
//! is never taken as a bracket frame. The [`Rig`] keeps the open shutter
//! between captures ([`crate::shutter::held`]): a daemon opens the port once,
//! at start-up ([`Rig::open_shutter`]), and each job's camera borrows it; the
//! port is opened again only after it was lost. For the simulated DSLR the
//! body (the port's device side, with its watched folder) stays with it.
//!
//! `[filter] kind = "prompt"`: the [`Operator`] is told which ND filter to
//! fit (optical density, 0 = take it off) and returns once it is fitted —
//! [`terminal_operator`] asks on stdin (`lightprobe capture`), the daemon
//! makes it a job state that `confirm` ends. The rig remembers what was
//! fitted last, so the operator is asked only for a change (and always
//! first, while what is fitted is unknown).

use std::io::BufRead;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use crate::camera::dslr::sim::{BodyFormat, ModeDial, SimBodyConfig, SimBodyMode, SimDslrBody};
use crate::camera::dslr::{DslrCamera, DslrConfig, DslrMode, NdChanger};
use crate::camera::sim::{FrameTruth, SimProfile, SimTruth};
use crate::camera::v4l2::{V4l2Camera, V4l2Options};
use crate::capture::OpenedCamera;
use crate::config::{Backend, Config, FilterKind, ShutterWiring};
use crate::error::{CameraError, ConfigError, Error};
use crate::shutter::held::{HeldShutter, ShutterMonitor};
use crate::shutter::serial::SerialLinePort;
use crate::shutter::sim::{sim_shutter, SimDevice, SimPortConfig};
use crate::shutter::{BootWait, SerialShutter, Shutter, ShutterTiming, Wiring};
use crate::units::nd_transmission;

/// Who fits an ND filter by hand (`[filter] kind = "prompt"`): told the
/// optical density to fit (0: take the filter off), returns once it is
/// fitted, or an error (cancelled, no answer).
pub type Operator = Box<dyn FnMut(f64) -> Result<(), CameraError> + Send>;

/// What an operator is asked to do for `od`: `fit ND 3.0 (transmission
/// 1e-3)` or `remove the ND filter`.
pub fn nd_request(od: f64) -> String {
    if od > 0.0 {
        format!("fit ND {od:.1} (transmission {:.0e})", nd_transmission(od))
    } else {
        "remove the ND filter".into()
    }
}

/// The operator at the terminal: asked on stderr, answers with Enter.
pub fn terminal_operator() -> Operator {
    Box::new(|od: f64| {
        eprintln!("lightprobe: {}, then press Enter", nd_request(od));
        let mut line = String::new();
        std::io::stdin()
            .lock()
            .read_line(&mut line)
            .map_err(|e| CameraError::Device {
                camera: "operator".into(),
                context: "waiting for the filter to be fitted".into(),
                source: e,
            })?;
        Ok(())
    })
}

/// Whether the config's camera is fired through a serial shutter.
pub fn has_shutter(cfg: &Config) -> bool {
    match cfg.camera.backend {
        Backend::Dslr => true,
        Backend::Sim => cfg.sim.profile == SimProfile::Dslr,
        Backend::V4l2 => false,
    }
}

/// What stays open between captures: the shutter's port (lent to each
/// capture's camera), the simulated body behind a simulated port, and the
/// ND filter last fitted.
pub struct Rig {
    shutter: HeldShutter,
    monitor: ShutterMonitor,
    body: Option<SimBody>,
    /// The optical density fitted by the operator; none: unknown.
    fitted: Arc<Mutex<Option<f64>>>,
}

/// The simulated body behind a held simulated port: what each capture's
/// camera needs of it.
struct SimBody {
    /// Its private watched folder (removed with the body).
    watch: PathBuf,
    /// The transmission of the filter in its light path.
    transmission: Arc<Mutex<f64>>,
    /// Its mode dial: each capture sets its own speeds (body mode).
    dial: ModeDial,
    /// The scene's truth; its `frames` are each capture's own.
    truth: SimTruth,
    /// Where the body logs each frame's truth: the current capture's log.
    log: Arc<Mutex<FrameLog>>,
}

type FrameLog = Arc<Mutex<Vec<FrameTruth>>>;

impl Default for Rig {
    fn default() -> Self {
        Rig::new(ShutterMonitor::default())
    }
}

impl Rig {
    /// A rig with nothing open, reporting its shutter to `monitor`.
    pub fn new(monitor: ShutterMonitor) -> Rig {
        Rig {
            shutter: HeldShutter::new(monitor.clone()),
            monitor,
            body: None,
            fitted: Arc::new(Mutex::new(None)),
        }
    }

    /// Its shutter's openings, shots and losses.
    pub fn monitor(&self) -> &ShutterMonitor {
        &self.monitor
    }

    /// Opens the shutter's port unless it is open (or the camera has no
    /// shutter): a daemon calls it at start-up, so that the port's open
    /// glitch comes before any camera is armed and only once.
    pub fn open_shutter(&mut self, cfg: &Config) -> Result<(), Error> {
        if !has_shutter(cfg) || self.shutter.is_open() {
            return Ok(());
        }
        let port = if cfg.camera.backend == Backend::Dslr && cfg.shutter.port != "sim" {
            cfg.shutter.port.clone()
        } else {
            "sim-shutter".into()
        };
        let r = if port == "sim-shutter" {
            self.open_sim_body(cfg)
        } else {
            self.open_serial(cfg)
        };
        if let Err(e) = &r {
            self.shutter.open_failed(&port, &e.to_string());
        }
        r
    }

    fn open_serial(&mut self, cfg: &Config) -> Result<(), Error> {
        // Open once, first, and hold it: see the module docs.
        let port = SerialLinePort::open(&cfg.shutter.port, cfg.shutter.baud)?;
        let shutter = SerialShutter::new(Box::new(port), wiring(cfg), shutter_timing(cfg))?;
        self.shutter.hold(Box::new(shutter), None);
        Ok(())
    }

    /// Opens the camera the config names: the simulated webcam, a V4L2
    /// camera, or a DSLR on the held shutter (opened now if it is not).
    pub fn open_camera(&mut self, cfg: &Config, operator: Operator) -> Result<OpenedCamera, Error> {
        match cfg.camera.backend {
            Backend::V4l2 => self.open_v4l2(cfg, operator),
            Backend::Sim if cfg.sim.profile != SimProfile::Dslr => {
                let cam = crate::capture::sim_camera(cfg)?;
                let truth = cam.truth();
                Ok(OpenedCamera {
                    camera: Box::new(cam),
                    truth: Some(truth),
                })
            }
            Backend::Dslr | Backend::Sim => self.open_dslr(cfg, operator),
        }
    }

    fn open_v4l2(&mut self, cfg: &Config, operator: Operator) -> Result<OpenedCamera, Error> {
        let v = &cfg.v4l2;
        let mut opts = V4l2Options::new(cfg.v4l2_device());
        opts.width = v.width;
        opts.height = v.height;
        opts.buffer_count = v.buffers;
        opts.power_line_hz = v.power_line_hz;
        opts.dynamic_framerate = v.dynamic_framerate;
        opts.gain_raw_per_unity = Some(v.gain_raw_per_unity);
        // No frame for this long: hung (the daemon resets its USB port).
        opts.timeout = Duration::from_secs_f64(cfg.service.hung_camera_s);
        let mut cam = V4l2Camera::open(opts)?;
        if cfg.filter.kind == FilterKind::Prompt {
            cam.set_filter_changer(self.operated(operator, None));
        }
        Ok(OpenedCamera {
            camera: Box::new(cam),
            truth: None,
        })
    }

    fn open_dslr(&mut self, cfg: &Config, operator: Operator) -> Result<OpenedCamera, Error> {
        self.open_shutter(cfg)?;
        let lent = self.shutter.lend().ok_or_else(|| CameraError::Unsupported {
            camera: "dslr".into(),
            what: "use the shutter: it is lent to another camera (internal: please report this)".into(),
        })?;
        let prompt = cfg.filter.kind == FilterKind::Prompt;
        let Some(body) = self.body.as_ref().filter(|_| lent.id() == "sim-shutter") else {
            let mut cam = DslrCamera::new(Box::new(lent), dslr_config(cfg, cfg.resolve(&cfg.dslr.watch_dir)))?;
            if prompt {
                cam = cam.with_nd_changer(self.operated(operator, None));
            }
            return Ok(OpenedCamera {
                camera: Box::new(cam),
                truth: None,
            });
        };
        // The simulated body: this capture's speeds, truth log and filter.
        if cfg.dslr.mode == DslrMode::Body {
            body.dial.set(sim_body_mode(cfg)?);
        }
        let frames = FrameLog::default();
        *lock(&body.log) = frames.clone();
        let truth = SimTruth {
            frames,
            ..body.truth.clone()
        };
        let mut dcfg = dslr_config(cfg, body.watch.clone());
        dcfg.arm_quiet = Duration::from_millis(50);
        dcfg.poll_interval = Duration::from_millis(5);
        let transmission = body.transmission.clone();
        let simulated: NdChanger = Box::new(move |od| {
            let t = nd_transmission(od);
            *lock(&transmission) = t;
            Ok(t)
        });
        let changer = if prompt {
            self.operated(operator, Some(simulated))
        } else {
            simulated
        };
        let cam = DslrCamera::new(Box::new(lent), dcfg)?.with_nd_changer(changer);
        Ok(OpenedCamera {
            camera: Box::new(cam),
            truth: Some(truth),
        })
    }

    /// The ND changer of a filter the operator fits: asked only when the
    /// filter must change (or what is fitted is unknown), then `then` (the
    /// simulator's filter) if any.
    fn operated(&self, mut operator: Operator, mut then: Option<NdChanger>) -> NdChanger {
        let fitted = self.fitted.clone();
        Box::new(move |od| {
            let known = *lock(&fitted);
            if known != Some(od) {
                // Unknown until the operator says it is done.
                *lock(&fitted) = None;
                operator(od)?;
                *lock(&fitted) = Some(od);
            }
            match then.as_mut() {
                Some(f) => f(od),
                None => Ok(nd_transmission(od)),
            }
        })
    }

    /// The simulated DSLR: the simulator's scene and sensor behind a
    /// simulated body that writes EXIF-tagged PNGs into a private watched
    /// folder, fired through the real `SerialShutter` over the simulated
    /// port, which is held like a real one.
    fn open_sim_body(&mut self, cfg: &Config) -> Result<(), Error> {
        let params = &cfg.sim;
        let sim = crate::capture::sim_camera(cfg)?;
        let truth = sim.truth();
        let imager = sim.imager();
        // One folder per opening of the simulated port.
        static OPENED: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = OPENED.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let watch = std::env::temp_dir().join(format!(
            "lightprobe-sim-dslr-{}-{}-{n}",
            std::process::id(),
            params.seed
        ));
        // Removed when the simulated body (which owns the render closure) goes.
        let folder = crate::io::atomic::ScratchDir::create(watch.clone())?;
        let mode = sim_body_mode(cfg)?;
        let format = if params.sensor.output_bits > 8 {
            BodyFormat::Png16
        } else {
            BodyFormat::Png8
        };
        let mut body_cfg = SimBodyConfig::new(&watch, mode, format);
        body_cfg.seed = params.seed;
        body_cfg.f_number = cfg.bracket.f_number;
        let transmission = Arc::new(Mutex::new(1.0f64));
        let t_render = transmission.clone();
        let (w, h) = imager.size();
        let bits = imager.bit_depth();
        // Every frame the body renders has its own noise (`shot`); its truth
        // goes to the current capture's log, numbered as that capture's
        // camera numbers its frames.
        let mut shot = 0u64;
        let log: Arc<Mutex<FrameLog>> = Arc::default();
        let to_log = log.clone();
        let render = Box::new(move |exposure: Duration, iso: u32| {
            let _folder = &folder;
            let t = *lock(&t_render);
            let gain = iso as f64 / 100.0;
            let pixels = imager.expose(shot, exposure, gain, t, 1.0);
            shot += 1;
            let frames = lock(&to_log).clone();
            let mut frames = lock(&frames);
            let seq = frames.len() as u64;
            frames.push(FrameTruth {
                seq,
                exposure,
                gain,
                transmission: t,
                flicker: 1.0,
                dropped: false,
                start: Duration::ZERO,
            });
            Ok(crate::image::Frame {
                seq,
                timestamp: Duration::ZERO,
                width: w,
                height: h,
                bit_depth: bits,
                pixels,
                reported: None,
            })
        });
        let (body, _log) = SimDslrBody::new(body_cfg, render);
        let dial = body.dial();
        let wiring = wiring(cfg);
        let mut port = SimPortConfig::new(SimDevice::for_wiring(&wiring));
        port.name = "sim-shutter".into();
        // The port lost once per process (`sim.faults.shutter_port_lost_after_writes`).
        static PORT_LOST: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
        if let Some(n) = params.faults.shutter_port_lost_after_writes {
            if !PORT_LOST.swap(true, std::sync::atomic::Ordering::SeqCst) {
                port.disconnect_after_writes = Some(n);
            }
        }
        let (shutter, probe) = sim_shutter(wiring, shutter_timing(cfg), port, body.into_sink())?;
        self.body = Some(SimBody {
            watch,
            transmission,
            dial,
            truth,
            log,
        });
        self.shutter.hold(Box::new(shutter), Some(probe));
        Ok(())
    }
}

/// Opens the V4L2 or DSLR backend the config names, on a rig of its own
/// (closed with the camera), the operator at the terminal.
pub fn open_hardware(cfg: &Config) -> Result<OpenedCamera, Error> {
    if cfg.camera.backend == Backend::Sim && cfg.sim.profile != SimProfile::Dslr {
        return Err(ConfigError::invalid("camera.backend", "\"sim\" is not hardware").into());
    }
    Rig::default().open_camera(cfg, terminal_operator())
}

/// The simulated body's mode: bulb, or the configured stops as its speeds.
fn sim_body_mode(cfg: &Config) -> Result<SimBodyMode, Error> {
    Ok(if cfg.dslr.mode == DslrMode::Body {
        let speeds = crate::capture::requested_stops(cfg)?
            .into_iter()
            .map(|s| s.exposure)
            .collect();
        SimBodyMode::Body { speeds }
    } else {
        SimBodyMode::Bulb {
            jitter: Duration::from_secs_f64(cfg.dslr.bulb_jitter_ms / 1000.0),
        }
    })
}

fn wiring(cfg: &Config) -> Wiring {
    let s = &cfg.shutter;
    if s.wiring == ShutterWiring::RtsDtr {
        return Wiring::Direct {
            focus: s.focus_line,
            shutter: s.shutter_line,
        };
    }
    let boot = if s.boot_banner.is_empty() {
        BootWait::Delay(Duration::from_millis(s.boot_ms))
    } else {
        BootWait::Banner {
            text: s.boot_banner.clone(),
            timeout: Duration::from_millis(s.boot_ms),
        }
    };
    Wiring::Protocol {
        boot,
        reply_timeout: Duration::from_secs(2),
    }
}

fn dslr_config(cfg: &Config, watch_dir: PathBuf) -> DslrConfig {
    let mode = cfg.dslr.mode;
    let mut d = DslrConfig::new(watch_dir, mode);
    d.press = Duration::from_millis(cfg.shutter.press_ms);
    d.bulb_jitter = Duration::from_secs_f64(cfg.dslr.bulb_jitter_ms / 1000.0);
    d.frame_timeout = Duration::from_secs_f64(cfg.dslr.timeout_s);
    d
}

fn shutter_timing(cfg: &Config) -> ShutterTiming {
    ShutterTiming {
        focus_lead: Duration::from_millis(cfg.shutter.focus_lead_ms),
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
