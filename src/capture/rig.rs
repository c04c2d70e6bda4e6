//! Opening real hardware from a config: a V4L2 webcam, or a DSLR fired
//! through a serial shutter (real, or the simulator's port and body).
//!
//! Start-up order matters for a DSLR: the serial port is opened first and
//! held (opening raises DTR/RTS, which can fire a directly wired shutter),
//! and only then is the camera armed — its snapshot of the watched folder is
//! taken after the open, so a glitch shot is never taken as a bracket frame.

use std::io::BufRead;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::camera::dslr::sim::{BodyFormat, SimBodyConfig, SimBodyMode, SimDslrBody};
use crate::camera::dslr::{DslrCamera, DslrConfig, DslrMode, NdChanger};
use crate::camera::sim::{FrameTruth, SimProfile};
use crate::camera::v4l2::{V4l2Camera, V4l2Options};
use crate::capture::OpenedCamera;
use crate::config::{Backend, Config, FilterKind, ShutterWiring};
use crate::error::{CameraError, ConfigError, Error};
use crate::shutter::serial::SerialLinePort;
use crate::shutter::sim::{sim_shutter, SimDevice, SimPortConfig};
use crate::shutter::{BootWait, SerialShutter, ShutterTiming, Wiring};
use crate::units::nd_transmission;

/// Opens the V4L2 or DSLR backend the config names.
pub fn open_hardware(cfg: &Config) -> Result<OpenedCamera, Error> {
    match cfg.camera.backend {
        Backend::V4l2 => open_v4l2(cfg),
        Backend::Dslr => open_dslr(cfg),
        Backend::Sim if cfg.sim.profile == SimProfile::Dslr => open_sim_dslr(cfg, shutter_timing(cfg)),
        Backend::Sim => Err(ConfigError::invalid("camera.backend", "\"sim\" is not hardware").into()),
    }
}

fn open_v4l2(cfg: &Config) -> Result<OpenedCamera, Error> {
    let v = &cfg.v4l2;
    let mut opts = V4l2Options::new(cfg.resolve(&v.device));
    opts.width = v.width;
    opts.height = v.height;
    opts.buffer_count = v.buffers;
    opts.power_line_hz = v.power_line_hz;
    opts.dynamic_framerate = v.dynamic_framerate;
    opts.gain_raw_per_unity = Some(v.gain_raw_per_unity);
    // No frame for this long: hung (the daemon resets its USB port).
    opts.timeout = Duration::from_secs_f64(cfg.service.hung_camera_s);
    let mut cam = V4l2Camera::open(opts)?;
    if let Some(changer) = nd_changer(cfg)? {
        cam.set_filter_changer(changer);
    }
    Ok(OpenedCamera {
        camera: Box::new(cam),
        truth: None,
    })
}

/// The ND changer `[filter]` names: the operator at the terminal, or none.
fn nd_changer(cfg: &Config) -> Result<Option<NdChanger>, Error> {
    Ok(match cfg.filter.kind {
        FilterKind::Prompt => Some(Box::new(|od: f64| {
            if od > 0.0 {
                eprintln!(
                    "lightprobe: fit the ND {od} filter (transmission {:.0e}), then press Enter",
                    nd_transmission(od)
                );
            } else {
                eprintln!("lightprobe: remove the ND filter, then press Enter");
            }
            let mut line = String::new();
            std::io::stdin()
                .lock()
                .read_line(&mut line)
                .map_err(|e| CameraError::Device {
                    camera: "operator".into(),
                    context: "waiting for the filter to be fitted".into(),
                    source: e,
                })?;
            Ok(nd_transmission(od))
        })),
        FilterKind::None | FilterKind::Sim => None,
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

fn dslr_config(cfg: &Config, watch_dir: std::path::PathBuf) -> DslrConfig {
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

fn open_dslr(cfg: &Config) -> Result<OpenedCamera, Error> {
    let timing = shutter_timing(cfg);
    if cfg.shutter.port != "sim" {
        // Open once, first, and hold it: see the module docs.
        let port = SerialLinePort::open(&cfg.shutter.port, cfg.shutter.baud)?;
        let shutter = SerialShutter::new(Box::new(port), wiring(cfg), timing)?;
        let mut cam = DslrCamera::new(Box::new(shutter), dslr_config(cfg, cfg.resolve(&cfg.dslr.watch_dir)))?;
        if let Some(changer) = nd_changer(cfg)? {
            cam = cam.with_nd_changer(changer);
        }
        return Ok(OpenedCamera {
            camera: Box::new(cam),
            truth: None,
        });
    }
    open_sim_dslr(cfg, timing)
}

/// The simulated DSLR: the simulator's scene and sensor behind a simulated
/// body that writes EXIF-tagged PNGs into a private watched folder, fired
/// through the real `SerialShutter` over the simulated port.
pub fn open_sim_dslr(cfg: &Config, timing: ShutterTiming) -> Result<OpenedCamera, Error> {
    let params = &cfg.sim;
    let sim = crate::capture::sim_camera(cfg)?;
    let truth = sim.truth();
    let imager = sim.imager();
    // One folder per opening: a daemon opens the camera for every job.
    static OPENED: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = OPENED.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let watch = std::env::temp_dir().join(format!(
        "lightprobe-sim-dslr-{}-{}-{n}",
        std::process::id(),
        params.seed
    ));
    // Removed when the simulated body (which owns the render closure) goes.
    let folder = crate::io::atomic::ScratchDir::create(watch.clone())?;
    let mode = if cfg.dslr.mode == DslrMode::Body {
        let speeds = crate::capture::requested_stops(cfg)?
            .into_iter()
            .map(|s| s.exposure)
            .collect();
        SimBodyMode::Body { speeds }
    } else {
        SimBodyMode::Bulb {
            jitter: Duration::from_secs_f64(cfg.dslr.bulb_jitter_ms / 1000.0),
        }
    };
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
    let mut seq = 0u64;
    let log = truth.frames.clone();
    let render = Box::new(move |exposure: Duration, iso: u32| {
        let _folder = &folder;
        let t = t_render.lock().map(|v| *v).unwrap_or(1.0);
        let gain = iso as f64 / 100.0;
        let pixels = imager.expose(seq, exposure, gain, t, 1.0);
        if let Ok(mut l) = log.lock() {
            l.push(FrameTruth {
                seq,
                exposure,
                gain,
                transmission: t,
                flicker: 1.0,
                dropped: false,
            });
        }
        seq += 1;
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
    let (shutter, _probe) = sim_shutter(wiring, timing, port, body.into_sink())?;
    let mut dcfg = dslr_config(cfg, watch);
    dcfg.arm_quiet = Duration::from_millis(50);
    dcfg.poll_interval = Duration::from_millis(5);
    let changer: NdChanger = Box::new(move |od| {
        let t = nd_transmission(od);
        if let Ok(mut v) = transmission.lock() {
            *v = t;
        }
        Ok(t)
    });
    let cam = DslrCamera::new(Box::new(shutter), dcfg)?.with_nd_changer(changer);
    Ok(OpenedCamera {
        camera: Box::new(cam),
        truth: Some(truth),
    })
}
