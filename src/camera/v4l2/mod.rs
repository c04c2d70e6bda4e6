//! A UVC/V4L2 camera through crate `v4l` 0.14: [`V4l2Camera`].
//!
//! In: a device node or udev symlink (`/dev/video0`,
//! `/dev/lightprobe/cam-<serial>`) and [`V4l2Options`]. Out: [`Frame`]s in
//! RGB8 (YUYV or MJPEG converted by [`super::convert`]) with the driver's
//! sequence number and timestamp, and setters that return what the device
//! applied (each control is read back after it is written).
//!
//! Sources: the V4L2 UAPI (`VIDIOC_S_FMT`, `VIDIOC_QUERY_EXT_CTRL`,
//! `VIDIOC_S_EXT_CTRLS`, mmap streaming), the uvcvideo driver, and what
//! `v4l2-ctl` shows on a Logitech C920 and on vivid. The mapping between our
//! units and control values lives in [`controls`].
//!
//! Device quirks handled here:
//! - UVC reads control ranges once at probe and caches them, so the limits are
//!   read once at open ([`CameraInfo::limits`]).
//! - UVC refuses `exposure_time_absolute` (EACCES) unless `auto_exposure` is
//!   manual: the write plans put the mode first.
//! - `v4l`'s `set_controls` refuses to mix control classes (user vs camera
//!   class), so every control is written on its own.
//! - With `exposure_dynamic_framerate` off the exposure is clipped to the
//!   frame interval (a C920 at 30 fps holds 33.3 ms, not its 2047 units).
//! - vivid has no exposure control, only `gain`/`gain_automatic` and
//!   `brightness`; it ignores gain while `gain_automatic` is on.
//! - A UVC camera creates two nodes; the second carries metadata only and is
//!   refused here as not a video-capture node.
//! - `v4l` 0.14 panics (rather than erring) on control types, colorspaces or
//!   menu names it does not know; those calls are wrapped and turned into
//!   [`CameraError::BadData`].
//!
//! Files: this one holds [`V4l2Camera`] and its [`Camera`] impl;
//! `options.rs` the [`V4l2Options`] and [`PixelFormat`]; `device.rs` the open
//! device (resolve, open, `v4l` calls, errno mapping); `seq.rs` the sequence
//! number tracker; `controls.rs` and `controls/plan.rs` the pure control
//! mapping ([`controls`]); `stream.rs` (and `stream/`) [`V4l2Video`], the
//! live video source for the see-through loop, on the same device setup.

use std::io;
use std::path::Path;
use std::time::Duration;

use tracing::{debug, warn};
use v4l::buffer::{Flags as BufFlags, Type as BufType};
use v4l::io::mmap::Stream as MmapStream;
use v4l::io::traits::{CaptureStream, Stream as _};

pub mod controls;
mod device;
mod options;
mod seq;
mod stream;

pub use self::options::{PixelFormat, V4l2Options};
pub use self::stream::{BufferStamp, V4l2Video, V4l2VideoConfig, VideoStats};

use self::controls::{self as vc, ControlDesc};
use self::device::{Dev, POLLIN};
use self::seq::SeqTracker;
use super::convert;
use super::{Camera, CameraInfo, NdChanger};
use crate::error::CameraError;
use crate::image::Frame;

/// A V4L2 capture device streaming through mmap buffers.
pub struct V4l2Camera {
    // Declared before `dev`: the stream unmaps its buffers first.
    stream: MmapStream<'static>,
    dev: Dev,
    info: CameraInfo,
    format: PixelFormat,
    stride: usize,
    gain_raw_per_unity: f64,
    timeout: Duration,
    max_drain: usize,
    filter: Option<NdChanger>,
    streaming: bool,
    seq: SeqTracker,
    t0_us: Option<i128>,
}

impl V4l2Camera {
    /// Opens the device, negotiates the format, puts exposure, white balance
    /// and gain in manual mode, reads the control ranges and allocates the
    /// buffers. Streaming starts with the first [`Camera::next_frame`].
    pub fn open(opts: V4l2Options) -> Result<Self, CameraError> {
        let mut dev = Dev::open(&opts.path)?;
        let card = dev.check_capture()?;
        let (format, applied) = dev.negotiate(&opts)?;
        let frame_interval = dev.frame_interval();
        dev.controls = dev.query_controls()?;
        let plan = vc::plan_setup(&dev.id, &dev.controls, opts.power_line_hz, opts.dynamic_framerate)?;
        plan.notes.iter().for_each(|n| warn!(camera = %dev.id, "{n}"));
        dev.apply(&plan.writes)?;
        let gain_default = vc::find(&dev.controls, vc::GAIN).map(|g| g.default);
        let k = vc::unity_raw(opts.gain_raw_per_unity, gain_default).ok_or_else(|| CameraError::ControlOutOfRange {
            control: "gain_raw_per_unity".into(),
            value: format!("{:?}", opts.gain_raw_per_unity),
            min: "> 0".into(),
            max: "finite".into(),
        })?;
        let (limits, clip_warning) = vc::limits(&dev.controls, frame_interval, k, false);
        if let Some(w) = clip_warning {
            warn!(camera = %dev.id, "{w}");
        }
        let timeout = (opts.timeout.max(limits.exposure_max * 3 + frame_interval)).min(Duration::from_secs(3600));
        let buffers = opts.buffer_count.max(2);
        let mut stream = dev.call("allocate mmap buffers", |d| {
            MmapStream::with_buffers(d, BufType::VideoCapture, buffers)
        })?;
        stream.set_timeout(timeout);
        let info = CameraInfo {
            id: dev.id.clone(),
            backend: "v4l2".into(),
            model: card,
            width: applied.width,
            height: applied.height,
            bit_depth: 8,
            limits,
            on_demand: false,
        };
        debug!(camera = %dev.id, node = %dev.node.display(), ?format, ?timeout, "opened");
        Ok(V4l2Camera {
            stream,
            dev,
            info,
            format,
            stride: applied.stride as usize,
            gain_raw_per_unity: k,
            timeout,
            max_drain: buffers as usize * 2 + 2,
            filter: None,
            streaming: false,
            seq: SeqTracker::default(),
            t0_us: None,
        })
    }

    /// The controls as read at open (values updated after each write).
    pub fn controls(&self) -> &[ControlDesc] {
        &self.dev.controls
    }

    /// A control by its `v4l2-ctl` name (`brightness`, `gain`, ...).
    pub fn control(&self, name: &str) -> Option<&ControlDesc> {
        self.dev.controls.iter().find(|c| c.ctl_name == name && !c.disabled)
    }

    /// Re-reads every control's current value.
    pub fn refresh_controls(&mut self) -> Result<&[ControlDesc], CameraError> {
        self.dev.controls = self.dev.query_controls()?;
        Ok(&self.dev.controls)
    }

    /// Writes any control by its `v4l2-ctl` name, checked against the
    /// device's range; returns the value read back (e.g. `brightness` on vivid).
    pub fn set_raw_control(&mut self, name: &str, value: i64) -> Result<i64, CameraError> {
        let dev = &mut self.dev;
        let Some(c) = dev.controls.iter().find(|c| c.ctl_name == name && !c.disabled) else {
            return Err(vc::missing(&dev.id, &dev.controls, name));
        };
        vc::check_value(&dev.id, c, value, &value.to_string())?;
        let id = c.id;
        dev.write(id, name, value)
    }

    /// The negotiated pixel format.
    pub fn pixel_format(&self) -> PixelFormat {
        self.format
    }

    /// The device node the path resolved to (`/dev/video2`).
    pub fn device_node(&self) -> &Path {
        &self.dev.node
    }

    /// Frames the driver numbered but never delivered, since open.
    pub fn dropped_frames(&self) -> u64 {
        self.seq.dropped
    }

    /// Installs the ND filter changer; `info().limits.nd_available` becomes
    /// true, and [`Camera::set_nd`] returns the transmission it reports.
    pub fn set_filter_changer(&mut self, changer: NdChanger) {
        self.filter = Some(changer);
        self.info.limits.nd_available = true;
    }

    /// Maps a stream error. The stream is stopped (STREAMOFF hands every
    /// buffer back) so the next call queues them all and starts again: a
    /// failed dequeue, or a failed STREAMON, leaves buffers queued in the
    /// driver that `v4l`'s stream cannot track.
    fn stream_error(&mut self, e: io::Error) -> CameraError {
        if let Err(stop) = self.stream.stop() {
            debug!(camera = %self.info.id, "stream stop after error: {stop}");
        }
        if self.streaming {
            self.seq.restarted();
        }
        self.streaming = false;
        if e.kind() == io::ErrorKind::TimedOut {
            let (camera, waited) = (self.info.id.clone(), self.timeout);
            return CameraError::Timeout { camera, waited };
        }
        self.dev.err("capture", e)
    }
}

impl Camera for V4l2Camera {
    fn info(&self) -> &CameraInfo {
        &self.info
    }

    fn set_exposure(&mut self, exposure: Duration) -> Result<Duration, CameraError> {
        let max = self.info.limits.exposure_max;
        let writes = vc::plan_exposure(&self.dev.id, &self.dev.controls, exposure, max)?;
        let read = self.dev.apply(&writes)?;
        if writes[0].control == vc::AUTO_EXPOSURE && read[0] != vc::EXPOSURE_MANUAL {
            warn!(camera = %self.info.id, "auto_exposure reads {} after writing manual", read[0]);
        }
        Ok(vc::exposure_from_units(read[read.len() - 1]))
    }

    fn set_gain(&mut self, gain: f64) -> Result<f64, CameraError> {
        let k = self.gain_raw_per_unity;
        let writes = vc::plan_gain(&self.dev.id, &self.dev.controls, gain, k)?;
        let read = self.dev.apply(&writes)?;
        if writes[0].control == vc::GAIN_AUTOMATIC && read[0] != 0 {
            warn!(camera = %self.info.id, "gain_automatic is still on: gain writes are ignored");
        }
        Ok(vc::raw_to_gain(read[read.len() - 1], k))
    }

    fn set_nd(&mut self, od: f64) -> Result<f64, CameraError> {
        fit_nd(&self.info.id, self.filter.as_mut(), od)
    }

    /// Dequeues, without blocking, every buffer the driver has already
    /// filled (`poll` with a zero timeout before each dequeue), at most
    /// 2 × buffers + 2 so a fast camera cannot keep it spinning. The stream
    /// keeps running: no STREAMOFF/STREAMON, which costs UVC hundreds of ms.
    fn drain(&mut self) -> Result<usize, CameraError> {
        let handle = self.stream.handle();
        let mut n = 0;
        while self.streaming && n < self.max_drain {
            match handle.poll(POLLIN, 0) {
                Ok(0) => break,
                Ok(_) => {}
                Err(e) => return Err(self.stream_error(e)),
            }
            let raw = match CaptureStream::next(&mut self.stream) {
                Ok((_, meta)) => meta.sequence,
                Err(e) => return Err(self.stream_error(e)),
            };
            self.seq.observe_and_log(&self.info.id, raw);
            n += 1;
        }
        Ok(n)
    }

    fn next_frame(&mut self) -> Result<Frame, CameraError> {
        let (id, w, h) = (&self.info.id, self.info.width, self.info.height);
        for _ in 0..self.max_drain {
            let (raw, ts, pixels) = match CaptureStream::next(&mut self.stream) {
                Ok((buf, meta)) => {
                    self.streaming = true;
                    let data = &buf[..(meta.bytesused as usize).min(buf.len())];
                    let ok = !meta.flags.contains(BufFlags::ERROR) && !data.is_empty();
                    let pixels = ok.then(|| match self.format {
                        PixelFormat::Yuyv => convert::yuyv_to_rgb(id, data, w, h, self.stride),
                        PixelFormat::Mjpeg => convert::mjpeg_to_rgb(id, data, w, h),
                    });
                    (meta.sequence, meta.timestamp, pixels)
                }
                Err(e) => return Err(self.stream_error(e)),
            };
            let seq = self.seq.observe_and_log(id, raw);
            let Some(pixels) = pixels else {
                warn!(camera = %id, seq, "driver flagged the frame corrupt or empty; skipping");
                continue;
            };
            let us = i128::from(ts.sec) * 1_000_000 + i128::from(ts.usec);
            let t0 = *self.t0_us.get_or_insert(us);
            return Ok(Frame {
                seq,
                timestamp: Duration::from_micros(u64::try_from(us - t0).unwrap_or(0)),
                width: w,
                height: h,
                bit_depth: 8,
                pixels: pixels?,
                reported: None,
            });
        }
        let detail = format!("{} buffers in a row were corrupt or empty", self.max_drain);
        Err(CameraError::BadData {
            camera: id.clone(),
            detail,
        })
    }
}

/// ND without a control: the changer fits it (and reports the transmission),
/// or only OD 0 is possible.
fn fit_nd(camera: &str, changer: Option<&mut NdChanger>, od: f64) -> Result<f64, CameraError> {
    if !od.is_finite() || od < 0.0 {
        return Err(CameraError::ControlOutOfRange {
            control: "nd optical density".into(),
            value: od.to_string(),
            min: "0".into(),
            max: "finite".into(),
        });
    }
    match changer {
        Some(fit) => fit(od),
        None if od == 0.0 => Ok(1.0),
        None => Err(CameraError::Unsupported {
            camera: camera.into(),
            what: format!(
                "fit an ND {od} filter: V4L2 cameras have no ND control; \
                 configure a filter changer in the `[filter]` section of the config"
            ),
        }),
    }
}

#[cfg(test)]
mod tests;
