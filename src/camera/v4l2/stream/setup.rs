//! Setting up one device for [`super::V4l2Video`]: the capture node, the
//! format and size (an error names what the device offers), the frame
//! interval (`VIDIOC_S_PARM`), the locked exposure and gain, the mmap
//! buffers; and the [`super::VideoSource::describe`] line.
//!
//! Sources: the V4L2 UAPI (`VIDIOC_S_FMT`, `VIDIOC_ENUM_FRAMESIZES`,
//! `VIDIOC_S_PARM`) and the control plans of [`vc`] (`auto_exposure` manual
//! before `exposure_time_absolute`, in 100 µs units converted in
//! [`crate::units`]).

use std::path::Path;
use std::time::Duration;

use tracing::{debug, warn};
use v4l::buffer::Type as BufType;
use v4l::io::mmap::Stream as MmapStream;
use v4l::video::capture::Parameters;
use v4l::video::Capture as _;

use super::super::controls as vc;
use super::super::device::Dev;
use super::super::V4l2Options;
use super::{V4l2VideoConfig, BUFFERS, FIRST_FRAME};
use crate::error::CameraError;

/// A device set up for streaming, before its thread starts.
pub(super) struct Opened {
    pub(super) dev: Dev,
    pub(super) stream: MmapStream<'static>,
    pub(super) stride: usize,
    pub(super) interval: Duration,
    pub(super) exposure: Duration,
    pub(super) locked: bool,
    pub(super) gain: f64,
}

/// Opens one device: capture node, format and size, frame interval, locked
/// exposure and gain, mmap buffers.
pub(super) fn open_device(cfg: &V4l2VideoConfig, path: &Path) -> Result<Opened, CameraError> {
    let mut dev = Dev::open(path)?;
    let card = dev.check_capture()?;
    let (w, h) = (cfg.width, cfg.height);
    let opts = V4l2Options {
        width: w,
        height: h,
        formats: vec![cfg.format],
        ..V4l2Options::new(path)
    };
    let (format, applied) = dev.negotiate(&opts)?;
    if (applied.width, applied.height) != (w, h) {
        let sizes = match dev.call("enumerate frame sizes", |d| d.enum_framesizes(format.fourcc())) {
            Ok(s) if !s.is_empty() => s.iter().map(|s| s.size.to_string()).collect::<Vec<_>>().join(", "),
            _ => "no list".into(),
        };
        return Err(CameraError::Unsupported {
            camera: dev.id.clone(),
            what: format!(
                "capture {} at {w}x{h} (it gave {}x{}; it offers {sizes}): set video.width and video.height to one of those",
                format.fourcc(),
                applied.width,
                applied.height
            ),
        });
    }
    let interval = set_frame_rate(&dev, cfg.fps);
    dev.controls = dev.query_controls()?;
    let plan = vc::plan_setup(&dev.id, &dev.controls, None, Some(false))?;
    plan.notes.iter().for_each(|n| debug!(camera = %dev.id, "{n}"));
    dev.apply(&plan.writes)?;
    let (exposure, locked) = match vc::find(&dev.controls, vc::EXPOSURE_ABSOLUTE) {
        Some(abs) => {
            let (max, _) = vc::exposure_max(vc::exposure_from_units(abs.max), interval, false);
            let writes = vc::plan_exposure(&dev.id, &dev.controls, cfg.exposure(), max)?;
            let read = dev.apply(&writes)?;
            let units = read.last().copied().unwrap_or_default();
            (vc::exposure_from_units(units), true)
        }
        None => {
            warn!(
                camera = %dev.id,
                "no exposure_time_absolute control: exposure not lockable; frames are stamped with the configured {} ms",
                cfg.exposure_ms
            );
            (cfg.exposure(), false)
        }
    };
    let gain_desc = vc::find(&dev.controls, vc::GAIN).cloned();
    let k = vc::unity_raw(None, gain_desc.as_ref().map(|g| g.default)).unwrap_or(1.0);
    let gain = match (cfg.gain, gain_desc) {
        (Some(g), _) => {
            let writes = vc::plan_gain(&dev.id, &dev.controls, g, k)?;
            let read = dev.apply(&writes)?;
            vc::raw_to_gain(read.last().copied().unwrap_or_default(), k)
        }
        (None, Some(desc)) => desc.value.map_or(1.0, |v| vc::raw_to_gain(v, k)),
        (None, None) => 1.0,
    };
    let stream = dev.call("allocate mmap buffers", |d| {
        MmapStream::with_buffers(d, BufType::VideoCapture, BUFFERS)
    })?;
    let mut stream = stream;
    stream.set_timeout(FIRST_FRAME);
    debug!(camera = %dev.id, %card, ?format, ?interval, ?exposure, locked, gain, "opened for video");
    Ok(Opened {
        dev,
        stream,
        stride: applied.stride as usize,
        interval,
        exposure,
        locked,
        gain,
    })
}

/// Sets `fps` (`VIDIOC_S_PARM`) and returns the interval the driver applied
/// (what `VIDIOC_G_PARM` reads where the set fails or returns none).
fn set_frame_rate(dev: &Dev, fps: u32) -> Duration {
    let want = Duration::from_secs(1) / fps.max(1);
    let interval = match dev.call("set frame rate", |d| d.set_params(&Parameters::with_fps(fps))) {
        Ok(p) if p.interval.numerator > 0 && p.interval.denominator > 0 => {
            let (n, d) = (u64::from(p.interval.numerator), u64::from(p.interval.denominator));
            Duration::from_nanos(n * 1_000_000_000 / d)
        }
        Ok(_) => dev.frame_interval(),
        Err(e) => {
            warn!(camera = %dev.id, "{e}");
            dev.frame_interval()
        }
    };
    if interval.abs_diff(want) > want / 100 {
        warn!(camera = %dev.id, "asked for {fps} fps, the driver runs at {:.2} fps", 1.0 / interval.as_secs_f64());
    }
    interval
}

/// The [`super::VideoSource::describe`] line.
pub(super) fn describe(cfg: &V4l2VideoConfig, opened: &[Opened], interval: Duration) -> String {
    let names: Vec<String> = opened.iter().map(|o| o.dev.id.clone()).collect();
    let layout = if cfg.side_by_side {
        format!(" side by side (2 × {}×{})", cfg.width / 2, cfg.height)
    } else {
        String::new()
    };
    let fourcc = cfg.format.fourcc();
    let fps = 1.0 / interval.as_secs_f64().max(1e-9);
    let asked = if interval.abs_diff(cfg.frame_interval()) > cfg.frame_interval() / 100 {
        format!(" (asked for {})", cfg.fps)
    } else {
        String::new()
    };
    let exposure = if opened.iter().all(|o| o.locked) {
        format!("exposure {} locked", crate::units::fmt_exposure(opened[0].exposure))
    } else {
        format!(
            "exposure not lockable ({} assumed)",
            crate::units::fmt_exposure(cfg.exposure())
        )
    };
    format!(
        "{}{layout} {fourcc} {}×{} @ {fps:.1} fps{asked}, {exposure}",
        names.join(" + "),
        cfg.width,
        cfg.height
    )
}
