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

use std::io;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::Duration;

use tracing::{debug, warn};
use v4l::buffer::{Flags as BufFlags, Type as BufType};
use v4l::capability::Flags as CapFlags;
use v4l::control::{Control, Value};
use v4l::io::mmap::Stream as MmapStream;
use v4l::io::traits::{CaptureStream, Stream as _};
use v4l::video::Capture;
use v4l::{Device, Format, FourCC};

#[path = "v4l2_controls.rs"]
pub mod controls;

use self::controls::{self as vc, ControlDesc, ControlWrite};
use super::convert;
use super::{Camera, CameraInfo, Frame};
use crate::error::CameraError;
use crate::units::{duration_from_v4l2_units, nd_transmission};

// Linux errno values and poll flag (the crate has no direct libc dependency).
const ENOENT: i32 = 2;
const EIO: i32 = 5;
const ENXIO: i32 = 6;
const EACCES: i32 = 13;
const EBUSY: i32 = 16;
const ENODEV: i32 = 19;
const ENOSPC: i32 = 28;
const POLLIN: i16 = 0x0001;

/// A pixel format lightprobe can convert.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelFormat {
    /// `YUYV`: packed YUV 4:2:2, BT.601 limited range.
    Yuyv,
    /// `MJPG`: a JPEG per frame.
    Mjpeg,
}

impl PixelFormat {
    /// The V4L2 four-character code.
    pub fn fourcc(self) -> FourCC {
        FourCC::new(match self {
            PixelFormat::Yuyv => b"YUYV",
            PixelFormat::Mjpeg => b"MJPG",
        })
    }
}

impl std::str::FromStr for PixelFormat {
    type Err = String;
    /// Parses `yuyv` or `mjpg`/`mjpeg` (any case).
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "yuyv" => Ok(PixelFormat::Yuyv),
            "mjpg" | "mjpeg" => Ok(PixelFormat::Mjpeg),
            _ => Err(format!("pixel format {s:?}: use yuyv or mjpg")),
        }
    }
}

/// How to open and set up a V4L2 camera.
#[derive(Clone, Debug, PartialEq)]
pub struct V4l2Options {
    /// Device node or udev symlink. The symlink is resolved to open the node;
    /// the path as given becomes [`CameraInfo::id`].
    pub path: PathBuf,
    /// Requested width; 0 keeps the device's current size.
    pub width: u32,
    /// Requested height; 0 keeps the device's current size.
    pub height: u32,
    /// Formats to try, in order of preference.
    pub formats: Vec<PixelFormat>,
    /// Number of mmap buffers (at least 2).
    pub buffer_count: u32,
    /// Mains frequency for `power_line_frequency`: 50, 60 or 0 (off). `None`
    /// leaves the control alone.
    pub power_line_hz: Option<u32>,
    /// `exposure_dynamic_framerate`: `Some(true)` lets long exposures lower the
    /// frame rate; `Some(false)` clips them to the frame interval. `None`
    /// leaves it as it is (and the limits follow its current value).
    pub dynamic_framerate: Option<bool>,
    /// Raw `gain` units at linear gain 1 (raw = gain × this). `None`: the
    /// control's default value, or 1 if that is 0. See [`vc::gain_to_raw`].
    pub gain_raw_per_unity: Option<f64>,
    /// How long [`Camera::next_frame`] waits for a frame. It is raised to at
    /// least 3 × the longest exposure plus one frame interval.
    pub timeout: Duration,
}

impl V4l2Options {
    /// Defaults: 640×480, YUYV then MJPEG, 4 buffers, controls left alone,
    /// 2 s timeout.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        V4l2Options {
            path: path.into(),
            width: 640,
            height: 480,
            formats: vec![PixelFormat::Yuyv, PixelFormat::Mjpeg],
            buffer_count: 4,
            power_line_hz: None,
            dynamic_framerate: None,
            gain_raw_per_unity: None,
            timeout: Duration::from_secs(2),
        }
    }
}

/// Fits an ND filter of the given optical density (a filter wheel, or a
/// prompt to the operator); configured from the `[filter]` config section.
pub type FilterChanger = Box<dyn FnMut(f64) -> Result<(), CameraError> + Send>;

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
    filter: Option<FilterChanger>,
    streaming: bool,
    seq: SeqTracker,
    t0_us: Option<i128>,
}

impl V4l2Camera {
    /// Opens the device, negotiates the format, puts exposure, white balance
    /// and gain in manual mode, reads the control ranges and allocates the
    /// buffers. Streaming starts with the first [`Camera::next_frame`].
    pub fn open(opts: V4l2Options) -> Result<Self, CameraError> {
        let id = opts.path.display().to_string();
        let node = std::fs::canonicalize(&opts.path).map_err(|e| match e.kind() {
            io::ErrorKind::NotFound => CameraError::Disconnected {
                camera: id.clone(),
                detail: format!("no device at {id} (is it plugged in? `ls /dev/video*`)"),
            },
            _ => classify(&id, &opts.path, format!("resolve {id}"), e),
        })?;
        let device =
            Device::with_path(&node).map_err(|e| classify(&id, &node, "open".into(), e))?;
        let mut dev = Dev {
            device,
            id,
            node,
            controls: Vec::new(),
        };
        let caps = dev.call("query capabilities", |d| d.query_caps())?;
        if !caps
            .capabilities
            .contains(CapFlags::VIDEO_CAPTURE | CapFlags::STREAMING)
        {
            return Err(CameraError::Unsupported {
                camera: dev.id,
                what: format!(
                    "capture from {}: not a streaming video-capture node (driver {}, {}); \
                     a UVC camera's second node carries metadata only",
                    dev.node.display(),
                    caps.driver,
                    caps.card
                ),
            });
        }
        let (format, applied) = dev.negotiate(&opts)?;
        let frame_interval = dev.frame_interval();
        dev.controls = dev.query_controls()?;
        let plan = vc::plan_setup(
            &dev.id,
            &dev.controls,
            opts.power_line_hz,
            opts.dynamic_framerate,
        )?;
        plan.notes
            .iter()
            .for_each(|n| warn!(camera = %dev.id, "{n}"));
        dev.apply(&plan.writes)?;
        let gain_default = vc::find(&dev.controls, vc::GAIN).map(|g| g.default);
        let k = vc::unity_raw(opts.gain_raw_per_unity, gain_default).ok_or_else(|| {
            CameraError::ControlOutOfRange {
                control: "gain_raw_per_unity".into(),
                value: format!("{:?}", opts.gain_raw_per_unity),
                min: "> 0".into(),
                max: "finite".into(),
            }
        })?;
        let (limits, clip_warning) = vc::limits(&dev.controls, frame_interval, k, false);
        if let Some(w) = clip_warning {
            warn!(camera = %dev.id, "{w}");
        }
        let timeout = (opts.timeout.max(limits.exposure_max * 3 + frame_interval))
            .min(Duration::from_secs(3600));
        let buffers = opts.buffer_count.max(2);
        let mut stream = dev.call("allocate mmap buffers", |d| {
            MmapStream::with_buffers(d, BufType::VideoCapture, buffers)
        })?;
        stream.set_timeout(timeout);
        let info = CameraInfo {
            id: dev.id.clone(),
            backend: "v4l2".into(),
            model: caps.card,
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
        self.dev
            .controls
            .iter()
            .find(|c| c.ctl_name == name && !c.disabled)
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
        let Some(c) = dev
            .controls
            .iter()
            .find(|c| c.ctl_name == name && !c.disabled)
        else {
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

    /// Installs the ND filter changer; `info().limits.nd_available` becomes true.
    pub fn set_filter_changer(&mut self, changer: FilterChanger) {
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
        Ok(duration_from_v4l2_units(read[read.len() - 1]))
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

/// ND without a control: the changer fits it, or only OD 0 is possible.
fn fit_nd(camera: &str, changer: Option<&mut FilterChanger>, od: f64) -> Result<f64, CameraError> {
    if !od.is_finite() || od < 0.0 {
        return Err(CameraError::ControlOutOfRange {
            control: "nd optical density".into(),
            value: od.to_string(),
            min: "0".into(),
            max: "finite".into(),
        });
    }
    match changer {
        Some(fit) => fit(od).map(|()| nd_transmission(od)),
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

/// ENODEV/ENXIO/ENOENT, or EIO once the node has gone, mean the device
/// vanished; anything else is a device error, with a hint where one helps.
fn classify(camera: &str, node: &Path, context: String, e: io::Error) -> CameraError {
    let code = e.raw_os_error();
    if matches!(code, Some(ENODEV | ENXIO | ENOENT)) || (code == Some(EIO) && !node.exists()) {
        let detail = format!("{context}: {e}");
        return CameraError::Disconnected {
            camera: camera.into(),
            detail,
        };
    }
    let hint = match code {
        Some(EACCES) if context.starts_with("open") => {
            " (permission denied: add the user to the `video` group or install the udev rules)"
        }
        Some(EACCES) => " (refused: UVC does so for exposure while not in manual mode)",
        Some(EBUSY) => " (device busy: is another program streaming from it?)",
        Some(ENOSPC) => " (USB bandwidth: use MJPEG, a smaller size, or another USB port)",
        _ => "",
    };
    let context = format!("{context}{hint}");
    CameraError::Device {
        camera: camera.into(),
        context,
        source: e,
    }
}

/// The open device with its id, node and control list.
struct Dev {
    device: Device,
    id: String,
    node: PathBuf,
    controls: Vec<ControlDesc>,
}

impl Dev {
    fn err(&self, context: &str, e: io::Error) -> CameraError {
        classify(&self.id, &self.node, context.into(), e)
    }

    /// Runs a `v4l` call, turning its errors into typed camera errors and its
    /// panics into `BadData`.
    fn call<T>(
        &self,
        context: &str,
        f: impl FnOnce(&Device) -> io::Result<T>,
    ) -> Result<T, CameraError> {
        match catch_unwind(AssertUnwindSafe(|| f(&self.device))) {
            Ok(r) => r.map_err(|e| self.err(context, e)),
            Err(_) => Err(CameraError::BadData {
                camera: self.id.clone(),
                detail: format!(
                    "{context}: crate v4l panicked on a value the driver returned \
                     (a control type, colorspace or name it does not know)"
                ),
            }),
        }
    }

    /// Tries the preferred formats in order; the first the driver applies wins.
    fn negotiate(&self, opts: &V4l2Options) -> Result<(PixelFormat, Format), CameraError> {
        let current = self.call("get format", |d| d.format())?;
        let (w, h) = match (opts.width, opts.height) {
            (0, _) | (_, 0) => (current.width, current.height),
            wh => wh,
        };
        let offered = self.call("enumerate formats", |d| d.enum_formats())?;
        let offered: Vec<FourCC> = offered.into_iter().map(|d| d.fourcc).collect();
        for &pf in &opts.formats {
            if !offered.is_empty() && !offered.contains(&pf.fourcc()) {
                continue;
            }
            let want = Format::new(w, h, pf.fourcc());
            let applied = self.call(&format!("set format {w}x{h} {}", pf.fourcc()), |d| {
                d.set_format(&want)
            })?;
            if applied.fourcc == pf.fourcc() {
                if (applied.width, applied.height) != (w, h) {
                    let (aw, ah) = (applied.width, applied.height);
                    warn!(camera = %self.id, "asked for {w}x{h}, the driver gave {aw}x{ah}");
                }
                return Ok((pf, applied));
            }
        }
        let names = |v: &mut dyn Iterator<Item = FourCC>| {
            v.map(|f| f.to_string()).collect::<Vec<_>>().join(", ")
        };
        let want = names(&mut opts.formats.iter().map(|f| f.fourcc()));
        let what = format!(
            "capture in {want} (it offers {})",
            names(&mut offered.into_iter())
        );
        Err(CameraError::Unsupported {
            camera: self.id.clone(),
            what,
        })
    }

    /// The nominal frame interval (`VIDIOC_G_PARM`); 1/30 s if the driver has none.
    fn frame_interval(&self) -> Duration {
        match self.call("get stream parameters", |d| d.params()) {
            Ok(p) if p.interval.numerator > 0 && p.interval.denominator > 0 => {
                let (n, d) = (
                    u64::from(p.interval.numerator),
                    u64::from(p.interval.denominator),
                );
                Duration::from_nanos(n * 1_000_000_000 / d)
            }
            other => {
                let e = other.err();
                warn!(camera = %self.id, "no frame interval from the driver ({e:?}); assuming 1/30 s");
                Duration::from_nanos(33_333_333)
            }
        }
    }

    /// Lists the controls and reads each value control's current value.
    fn query_controls(&self) -> Result<Vec<ControlDesc>, CameraError> {
        let descs = match self.call("list controls", |d| d.query_controls()) {
            // v4l reports EINVAL on the very first query when there are no controls.
            Err(CameraError::Device { source, .. })
                if source.kind() == io::ErrorKind::InvalidInput =>
            {
                Vec::new()
            }
            r => r?,
        };
        let mut out: Vec<ControlDesc> = descs
            .iter()
            .map(|d| ControlDesc::from_v4l(d, None))
            .collect();
        for c in out.iter_mut().filter(|c| c.is_value() && !c.disabled) {
            // Some UVC controls fail GET_CUR (EIO); the value stays unknown.
            c.value = self.read(c.id, &c.ctl_name).map_err(|e| debug!("{e}")).ok();
        }
        Ok(out)
    }

    fn read(&self, id: u32, name: &str) -> Result<i64, CameraError> {
        match self.call(&format!("read {name}"), |d| d.control(id))?.value {
            Value::Integer(v) => Ok(v),
            Value::Boolean(b) => Ok(i64::from(b)),
            v => {
                let detail = format!("{name} reads {v:?}, not a number");
                Err(CameraError::BadData {
                    camera: self.id.clone(),
                    detail,
                })
            }
        }
    }

    /// Writes one control (alone: `set_controls` will not mix classes), reads
    /// it back and records the value read.
    fn write(&mut self, id: u32, name: &str, value: i64) -> Result<i64, CameraError> {
        let ctrl = Control {
            id,
            value: Value::Integer(value),
        };
        self.call(&format!("set {name} = {value}"), |d| d.set_control(ctrl))?;
        let read = self.read(id, name)?;
        if read != value {
            warn!(camera = %self.id, "{name}: wrote {value}, reads back {read}");
        }
        if let Some(c) = self.controls.iter_mut().find(|c| c.id == id) {
            c.value = Some(read);
        }
        Ok(read)
    }

    /// Performs a write plan in order; returns the value read back after each.
    fn apply(&mut self, writes: &[ControlWrite]) -> Result<Vec<i64>, CameraError> {
        writes
            .iter()
            .map(|w| self.write(w.control.id, w.control.name, w.value))
            .collect()
    }
}

/// Extends the driver's 32-bit sequence numbers and counts the gaps.
#[derive(Debug, Default)]
struct SeqTracker {
    last: Option<u64>,
    last_raw: u32,
    /// Added to the raw number: whole wraps, and the offset after a restart.
    base: i128,
    rebase: bool,
    dropped: u64,
}

impl SeqTracker {
    /// The stream was restarted: the driver numbers from 0 again.
    fn restarted(&mut self) {
        self.rebase = true;
    }

    /// Returns (extended sequence number, frames missing before it).
    fn observe(&mut self, raw: u32) -> (u64, u64) {
        let Some(last) = self.last else {
            self.last = Some(u64::from(raw));
            self.last_raw = raw;
            return (u64::from(raw), 0);
        };
        let back = self.last_raw.checked_sub(raw).filter(|&b| b > 0);
        if !self.rebase && back.is_some_and(|b| b > u32::MAX / 2) {
            self.base += 1 << 32; // 32-bit wrap
        } else if self.rebase || back.is_some() {
            // A restart (ours, or the driver's): carry on after the last frame.
            self.base = i128::from(last) + 1 - i128::from(raw);
        }
        self.rebase = false;
        let seq = u64::try_from(self.base + i128::from(raw)).unwrap_or(last + 1);
        let gap = seq.saturating_sub(last + 1);
        self.last = Some(seq);
        self.last_raw = raw;
        self.dropped += gap;
        (seq, gap)
    }

    fn observe_and_log(&mut self, camera: &str, raw: u32) -> u64 {
        let (seq, gap) = self.observe(raw);
        if gap > 0 {
            warn!(
                camera,
                seq,
                dropped = gap,
                total = self.dropped,
                "frames dropped (USB bandwidth, or a slow reader)"
            );
        }
        seq
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_missing_device_is_a_clear_error() {
        let e = V4l2Camera::open(V4l2Options::new("/dev/lightprobe/cam-NOSUCH"))
            .err()
            .unwrap();
        match &e {
            CameraError::Disconnected { camera, detail } => {
                assert_eq!(camera, "/dev/lightprobe/cam-NOSUCH");
                assert!(detail.contains("plugged in"), "{detail}");
            }
            e => panic!("wrong error: {e}"),
        }
    }

    #[test]
    fn open_through_a_symlink_keeps_the_link_as_id() {
        // /dev/null opens but is no V4L2 device: the capability query fails
        // with a device error (ENOTTY), not a panic, and names the link.
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("cam-TEST123");
        std::os::unix::fs::symlink("/dev/null", &link).unwrap();
        let e = V4l2Camera::open(V4l2Options::new(&link)).err().unwrap();
        match &e {
            CameraError::Device {
                camera, context, ..
            } => {
                assert_eq!(camera, &link.display().to_string());
                assert_eq!(context, "query capabilities");
            }
            e => panic!("wrong error: {e}"),
        }
    }

    #[test]
    fn errors_are_classified() {
        let gone = Path::new("/nonexistent/video9");
        let here = Path::new("/");
        let err = |c: i32, node: &Path, ctx: &str| {
            classify("cam", node, ctx.into(), io::Error::from_raw_os_error(c))
        };
        assert!(matches!(
            err(ENODEV, here, "capture"),
            CameraError::Disconnected { .. }
        ));
        assert!(matches!(
            err(EIO, gone, "capture"),
            CameraError::Disconnected { .. }
        ));
        assert!(matches!(
            err(EIO, here, "capture"),
            CameraError::Device { .. }
        ));
        let e = err(EACCES, here, "open");
        assert!(e.to_string().contains("`video` group"), "{e}");
        let e = err(EACCES, here, "set exposure_time_absolute = 50");
        assert!(e.to_string().contains("manual mode"), "{e}");
        let busy = err(EBUSY, here, "set format").to_string();
        assert!(busy.contains("another program"), "{busy}");
        let bw = err(ENOSPC, here, "capture").to_string();
        assert!(bw.contains("USB bandwidth"), "{bw}");
    }

    #[test]
    fn sequence_gaps_wraps_and_restarts() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe(7), (7, 0));
        assert_eq!(t.observe(8), (8, 0));
        assert_eq!(t.observe(11), (11, 2)); // 9 and 10 dropped
        t.restarted(); // STREAMOFF/STREAMON: the driver counts from 0 again
        assert_eq!(t.observe(0), (12, 0));
        assert_eq!(t.observe(1), (13, 0));
        assert_eq!(t.observe(0), (14, 0)); // the driver restarted on its own
        assert_eq!(t.dropped, 2);
        let mut t = SeqTracker::default();
        t.observe(u32::MAX - 1);
        assert_eq!(t.observe(u32::MAX), (u64::from(u32::MAX), 0));
        assert_eq!(t.observe(1), ((1 << 32) + 1, 1)); // wrapped, 2^32 dropped
    }

    #[test]
    fn nd_needs_a_filter_changer() {
        assert_eq!(fit_nd("c", None, 0.0).unwrap(), 1.0);
        let e = fit_nd("c", None, 1.0).unwrap_err();
        assert!(matches!(&e, CameraError::Unsupported { what, .. } if what.contains("[filter]")));
        assert!(fit_nd("c", None, f64::NAN).is_err());
        let fitted = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let log = fitted.clone();
        let mut changer: FilterChanger = Box::new(move |od| {
            log.lock().unwrap().push(od);
            Ok(())
        });
        assert!((fit_nd("c", Some(&mut changer), 2.0).unwrap() - 0.01).abs() < 1e-12);
        assert_eq!(*fitted.lock().unwrap(), [2.0]);
        let mut failing: FilterChanger = Box::new(|_| {
            Err(CameraError::Unsupported {
                camera: "wheel".into(),
                what: "turn".into(),
            })
        });
        assert!(fit_nd("c", Some(&mut failing), 1.0).is_err());
    }

    #[test]
    fn pixel_formats() {
        assert_eq!("YUYV".parse::<PixelFormat>(), Ok(PixelFormat::Yuyv));
        assert_eq!("mjpeg".parse::<PixelFormat>(), Ok(PixelFormat::Mjpeg));
        assert!("rgb3".parse::<PixelFormat>().is_err());
        assert_eq!(u32::from(PixelFormat::Yuyv.fourcc()), 0x5659_5559); // v4l2_fourcc('Y','U','Y','V')
        assert_eq!(PixelFormat::Mjpeg.fourcc().to_string(), "MJPG");
        let o = V4l2Options::new("/dev/video0");
        assert_eq!(o.formats, [PixelFormat::Yuyv, PixelFormat::Mjpeg]);
    }

    #[test]
    fn camera_is_send() {
        fn send<T: Send>() {}
        send::<V4l2Camera>();
    }
}
