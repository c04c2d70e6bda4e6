//! The open V4L2 device: [`Dev`] wraps a `v4l::Device` with its id, node and
//! control list, and maps every failure to a typed [`CameraError`].
//!
//! In: a device node or udev symlink, and `v4l` calls to make on it. Out: the
//! calls' results, with `io::Error`s classified ([`classify`]: a vanished
//! device is [`CameraError::Disconnected`], anything else
//! [`CameraError::Device`] with a hint where one helps) and `v4l`'s panics
//! turned into [`CameraError::BadData`]; the negotiated format, the frame
//! interval, and control reads and writes (each write read back).
//!
//! Sources: the V4L2 UAPI (`VIDIOC_S_FMT`, `VIDIOC_G_PARM`,
//! `VIDIOC_QUERY_EXT_CTRL`, `VIDIOC_S_EXT_CTRLS`), Linux `errno-base.h`, and
//! the uvcvideo driver's error codes.

use std::io;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::Duration;

use tracing::{debug, warn};
use v4l::capability::Flags as CapFlags;
use v4l::control::{Control, Value};
use v4l::video::Capture;
use v4l::{Device, Format, FourCC};

use super::controls::{ControlDesc, ControlWrite};
use super::{PixelFormat, V4l2Options};
use crate::error::CameraError;

// Linux errno values and poll flag (the crate has no direct libc dependency).
pub(super) const ENOENT: i32 = 2;
pub(super) const EIO: i32 = 5;
pub(super) const ENXIO: i32 = 6;
pub(super) const EACCES: i32 = 13;
pub(super) const EBUSY: i32 = 16;
pub(super) const ENODEV: i32 = 19;
pub(super) const ENOSPC: i32 = 28;
pub(super) const POLLIN: i16 = 0x0001;

/// ENODEV/ENXIO/ENOENT, or EIO once the node has gone, mean the device
/// vanished; anything else is a device error, with a hint where one helps.
pub(super) fn classify(camera: &str, node: &Path, context: String, e: io::Error) -> CameraError {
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
pub(super) struct Dev {
    device: Device,
    /// The path as given (the camera id).
    pub(super) id: String,
    /// The node it resolved to.
    pub(super) node: PathBuf,
    /// The controls, with their values as last read.
    pub(super) controls: Vec<ControlDesc>,
}

impl Dev {
    /// Resolves `path` (a udev symlink) and opens the node; the control list
    /// starts empty. The path as given becomes the id.
    pub(super) fn open(path: &Path) -> Result<Dev, CameraError> {
        let id = path.display().to_string();
        let path = &crate::camera::usb::resolve_v4l2_device(path)?;
        let node = crate::io::links::resolve(path).map_err(|e| match e.kind() {
            io::ErrorKind::NotFound => CameraError::Disconnected {
                camera: id.clone(),
                detail: format!("no device at {id} (is it plugged in? `ls /dev/video*`)"),
            },
            _ => classify(&id, path, format!("resolve {id}"), e),
        })?;
        let device = Device::with_path(&node).map_err(|e| classify(&id, &node, "open".into(), e))?;
        Ok(Dev {
            device,
            id,
            node,
            controls: Vec::new(),
        })
    }

    /// [`classify`] for this device.
    pub(super) fn err(&self, context: &str, e: io::Error) -> CameraError {
        classify(&self.id, &self.node, context.into(), e)
    }

    /// Runs a `v4l` call, turning its errors into typed camera errors and its
    /// panics into `BadData`.
    pub(super) fn call<T>(&self, context: &str, f: impl FnOnce(&Device) -> io::Result<T>) -> Result<T, CameraError> {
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

    /// Checks that the node captures video and streams (a UVC camera's
    /// second node carries metadata only); returns the card name.
    pub(super) fn check_capture(&self) -> Result<String, CameraError> {
        let caps = self.call("query capabilities", |d| d.query_caps())?;
        if !caps
            .capabilities
            .contains(CapFlags::VIDEO_CAPTURE | CapFlags::STREAMING)
        {
            return Err(CameraError::Unsupported {
                camera: self.id.clone(),
                what: format!(
                    "capture from {}: not a streaming video-capture node (driver {}, {}); \
                     a UVC camera's second node carries metadata only",
                    self.node.display(),
                    caps.driver,
                    caps.card
                ),
            });
        }
        Ok(caps.card)
    }

    /// Tries the preferred formats in order; the first the driver applies wins.
    pub(super) fn negotiate(&self, opts: &V4l2Options) -> Result<(PixelFormat, Format), CameraError> {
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
            let applied = self.call(&format!("set format {w}x{h} {}", pf.fourcc()), |d| d.set_format(&want))?;
            if applied.fourcc == pf.fourcc() {
                if (applied.width, applied.height) != (w, h) {
                    let (aw, ah) = (applied.width, applied.height);
                    warn!(camera = %self.id, "asked for {w}x{h}, the driver gave {aw}x{ah}");
                }
                return Ok((pf, applied));
            }
        }
        let names = |v: &mut dyn Iterator<Item = FourCC>| v.map(|f| f.to_string()).collect::<Vec<_>>().join(", ");
        let want = names(&mut opts.formats.iter().map(|f| f.fourcc()));
        let what = format!("capture in {want} (it offers {})", names(&mut offered.into_iter()));
        Err(CameraError::Unsupported {
            camera: self.id.clone(),
            what,
        })
    }

    /// The nominal frame interval (`VIDIOC_G_PARM`); 1/30 s if the driver has none.
    pub(super) fn frame_interval(&self) -> Duration {
        match self.call("get stream parameters", |d| d.params()) {
            Ok(p) if p.interval.numerator > 0 && p.interval.denominator > 0 => {
                let (n, d) = (u64::from(p.interval.numerator), u64::from(p.interval.denominator));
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
    pub(super) fn query_controls(&self) -> Result<Vec<ControlDesc>, CameraError> {
        let descs = match self.call("list controls", |d| d.query_controls()) {
            // v4l reports EINVAL on the very first query when there are no controls.
            Err(CameraError::Device { source, .. }) if source.kind() == io::ErrorKind::InvalidInput => Vec::new(),
            r => r?,
        };
        let mut out: Vec<ControlDesc> = descs.iter().map(|d| ControlDesc::from_v4l(d, None)).collect();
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
    pub(super) fn write(&mut self, id: u32, name: &str, value: i64) -> Result<i64, CameraError> {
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
    pub(super) fn apply(&mut self, writes: &[ControlWrite]) -> Result<Vec<i64>, CameraError> {
        writes
            .iter()
            .map(|w| self.write(w.control.id, w.control.name, w.value))
            .collect()
    }
}
