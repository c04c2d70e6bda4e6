//! Live V4L2 video for the see-through loop: [`V4l2Video`], a
//! [`VideoSource`] on one device per eye or one side-by-side device.
//!
//! In: a [`V4l2VideoConfig`]. Out: [`VideoFrame`]s, each eye's image
//! decoded to 8-bit RGB and stamped at mid-exposure on `CLOCK_MONOTONIC`
//! (the loop's [`crate::camera::video::Clock::Monotonic`]).
//!
//! How it runs:
//! - [`V4l2Video::open`] opens each device, sets the format and size (an
//!   error names what the device offers), the frame interval
//!   (`VIDIOC_S_PARM`), and locks the exposure: `auto_exposure` manual and
//!   `exposure_time_absolute` (100 µs units, converted in
//!   [`crate::units`]) where the device has them, with white balance and
//!   gain off auto. A device without an exposure control (vivid) is logged
//!   and [`VideoSource::describe`] says "exposure not lockable"; its frames
//!   are stamped with the configured exposure as a nominal one.
//! - One thread per device dequeues mmap buffers, **decodes them off the
//!   render thread** (and splits a side-by-side frame), and sends them down
//!   a bounded queue of 2 that drops the oldest when full and counts it.
//! - [`VideoSource::next_frame`] takes the newest frame (two devices: pairs
//!   them by nearest timestamp within half a frame interval; a frame left
//!   without a partner is dropped and counted).
//! - Timestamps: the buffer's own (when its flags say `CLOCK_MONOTONIC`,
//!   and it is set), else the dequeue time taken as the end of the frame;
//!   either converted to mid-exposure ([`frames::capture_time`]).
//! - A vanished device (ENODEV, …) ends its thread and `next_frame` returns
//!   [`CameraError::Disconnected`], then keeps returning it: reopen.
//!
//! Files: this one holds the device setup, the threads and the
//! [`VideoSource`] impl; `stream/config.rs` the config and its checks;
//! `stream/frames.rs` the pure parts (stamps, decode, split, queue, pairing).

use std::io;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::RecvTimeoutError;
use tracing::{debug, warn};
use v4l::buffer::{Flags as BufFlags, Type as BufType};
use v4l::io::mmap::Stream as MmapStream;
use v4l::io::traits::{CaptureStream, Stream as _};
use v4l::video::capture::Parameters;
use v4l::video::Capture as _;

mod config;
mod frames;
#[cfg(test)]
mod tests;

pub use self::config::V4l2VideoConfig;
pub use self::frames::BufferStamp;

use self::frames::{capture_time, decode, split_side_by_side, DropOldest, Pairer, Reader, Stamped};
use super::controls as vc;
use super::device::{Dev, POLLIN};
use super::seq::SeqTracker;
use super::{PixelFormat, V4l2Options};
use crate::camera::video::{monotonic_now, EyeImage, VideoFrame, VideoSource};
use crate::error::CameraError;

/// Buffers per device: one being filled, one or two waiting, one decoding.
const BUFFERS: u32 = 4;
/// Frames queued per device between its thread and the loop.
const QUEUE: usize = 2;
/// How often a streaming thread wakes to check for stop.
const POLL_MS: i32 = 100;
/// How long the first frame may take (the thread restarts the stream after).
const FIRST_FRAME: Duration = Duration::from_secs(1);

/// Frame counters since open.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct VideoStats {
    /// Frames [`VideoSource::next_frame`] returned.
    pub frames: u64,
    /// All frames lost: the sum of the four below.
    pub dropped: u64,
    /// Sequence-number gaps: frames the driver numbered but never delivered.
    pub seq_gaps: u64,
    /// Frames the queue dropped (oldest first) because the loop read slower
    /// than the camera.
    pub queue_drops: u64,
    /// Frames with no partner from the other eye within half a frame.
    pub unpaired: u64,
    /// Buffers the driver flagged corrupt, or that did not decode.
    pub corrupt: u64,
}

/// One device's decoded frame, from its thread.
#[derive(Debug)]
struct Capture {
    /// One eye, or two for a side-by-side device.
    eyes: Vec<EyeImage>,
    /// Mid-exposure, `CLOCK_MONOTONIC`.
    captured: Duration,
    buffer: BufferStamp,
}

impl Stamped for Capture {
    fn stamp(&self) -> Duration {
        self.captured
    }
}

/// What a device thread sends.
#[derive(Debug)]
enum Msg {
    Frame(Capture),
    /// The stream failed (the thread has ended).
    Failed(CameraError),
}

/// One device's stream, owned by its thread.
struct DeviceStream {
    id: String,
    rx: Reader<Msg>,
    queue_drops: Arc<AtomicU64>,
    counters: Arc<Counters>,
    thread: Option<JoinHandle<()>>,
    /// Why it ended, once `next_frame` saw it.
    failed: Option<String>,
}

/// Counters a device thread updates.
#[derive(Debug, Default)]
struct Counters {
    seq_gaps: AtomicU64,
    corrupt: AtomicU64,
}

/// Live video from one or two V4L2 devices (see the module docs).
pub struct V4l2Video {
    devices: Vec<DeviceStream>,
    stop: Arc<AtomicBool>,
    pairer: Pairer<Capture>,
    size: (u32, u32),
    eyes: usize,
    exposure: Duration,
    gain: f64,
    describe: String,
    frames: u64,
    last: Vec<BufferStamp>,
}

/// A device set up for streaming, before its thread starts.
struct Opened {
    dev: Dev,
    stream: MmapStream<'static>,
    stride: usize,
    interval: Duration,
    exposure: Duration,
    locked: bool,
    gain: f64,
}

impl V4l2Video {
    /// Opens and sets up every device, then starts one capture thread each;
    /// streaming begins at once. The config is validated first.
    pub fn open(cfg: &V4l2VideoConfig) -> Result<V4l2Video, CameraError> {
        let first = cfg
            .devices
            .first()
            .map_or_else(String::new, |p| p.display().to_string());
        cfg.validate().map_err(|e| CameraError::Unsupported {
            camera: first,
            what: format!("stream with this config: {e}"),
        })?;
        let opened = cfg
            .devices
            .iter()
            .map(|p| open_device(cfg, p))
            .collect::<Result<Vec<_>, _>>()?;
        let interval = opened
            .iter()
            .map(|o| o.interval)
            .max()
            .unwrap_or_else(|| cfg.frame_interval());
        let (exposure, gain) = (opened[0].exposure, opened[0].gain);
        let describe = describe(cfg, &opened, interval);
        let stop = Arc::new(AtomicBool::new(false));
        let mut devices = Vec::with_capacity(opened.len());
        for (i, o) in opened.into_iter().enumerate() {
            let (tx, rx, queue_drops) = DropOldest::new(QUEUE);
            let counters = Arc::new(Counters::default());
            let id = o.dev.id.clone();
            let job = Job {
                format: cfg.format,
                width: cfg.width,
                height: cfg.height,
                stride: o.stride,
                side_by_side: cfg.side_by_side,
                exposure: o.exposure,
                counters: counters.clone(),
                seq: SeqTracker::default(),
            };
            let stop = stop.clone();
            let thread = std::thread::Builder::new()
                .name(format!("v4l2-video-{i}"))
                .spawn(move || run(o.dev, o.stream, job, tx, stop))
                .map_err(|e| CameraError::Device {
                    camera: id.clone(),
                    context: "start the capture thread".into(),
                    source: e,
                })?;
            devices.push(DeviceStream {
                id,
                rx,
                queue_drops,
                counters,
                thread: Some(thread),
                failed: None,
            });
        }
        debug!("{describe}: streaming");
        Ok(V4l2Video {
            devices,
            stop,
            pairer: Pairer::new(interval / 2),
            size: cfg.eye_size(),
            eyes: cfg.eyes(),
            exposure,
            gain,
            describe,
            frames: 0,
            last: Vec::new(),
        })
    }

    /// Frame counters since open.
    pub fn stats(&self) -> VideoStats {
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let mut s = VideoStats {
            frames: self.frames,
            unpaired: self.pairer.unpaired,
            ..VideoStats::default()
        };
        for d in &self.devices {
            s.seq_gaps += load(&d.counters.seq_gaps);
            s.corrupt += load(&d.counters.corrupt);
            s.queue_drops += load(&d.queue_drops);
        }
        s.dropped = s.seq_gaps + s.queue_drops + s.unpaired + s.corrupt;
        s
    }

    /// The buffers behind the frame [`VideoSource::next_frame`] returned
    /// last, one per device (raw timestamps, flags, sequence numbers).
    pub fn last_buffers(&self) -> &[BufferStamp] {
        &self.last
    }

    /// The exposure frames are stamped with: the applied one where it is
    /// locked, the configured one otherwise.
    pub fn exposure(&self) -> Duration {
        self.exposure
    }

    /// Device `i`'s message, or the error it ended with.
    fn take(&mut self, i: usize, m: Result<Msg, ()>) -> Result<Capture, CameraError> {
        let d = &mut self.devices[i];
        match m {
            Ok(Msg::Frame(c)) => Ok(c),
            Ok(Msg::Failed(e)) => {
                d.failed = Some(e.to_string());
                Err(e)
            }
            Err(()) => Err(CameraError::Disconnected {
                camera: d.id.clone(),
                detail: match &d.failed {
                    Some(why) => format!("its capture stopped ({why})"),
                    None => "its capture thread ended".into(),
                },
            }),
        }
    }

    /// The frame from `captures` (one per device, left first).
    fn frame(&mut self, captures: Vec<Capture>) -> VideoFrame {
        let n = captures.len() as u32;
        let captured = captures.iter().map(|c| c.captured).sum::<Duration>() / n.max(1);
        self.last = captures.iter().map(|c| c.buffer).collect();
        self.frames += 1;
        VideoFrame {
            seq: captures[0].buffer.sequence,
            captured,
            exposure: self.exposure,
            gain: self.gain,
            eyes: captures.into_iter().flat_map(|c| c.eyes).collect(),
        }
    }
}

impl VideoSource for V4l2Video {
    fn describe(&self) -> String {
        self.describe.clone()
    }

    fn eyes(&self) -> usize {
        self.eyes
    }

    fn size(&self) -> (u32, u32) {
        self.size
    }

    /// The next frame. Two devices: the next pair within half a frame
    /// interval. `seq` is the (first) device's sequence number.
    fn next_frame(&mut self, timeout: Duration) -> Result<Option<VideoFrame>, CameraError> {
        let deadline = Instant::now() + timeout;
        if self.devices.len() == 1 {
            let m = match self.devices[0].rx.rx.recv_deadline(deadline) {
                Err(RecvTimeoutError::Timeout) => return Ok(None),
                m => m.map_err(|_| ()),
            };
            let c = self.take(0, m)?;
            return Ok(Some(self.frame(vec![c])));
        }
        loop {
            if let Some((l, r)) = self.pairer.pop() {
                return Ok(Some(self.frame(vec![l, r])));
            }
            let (i, m) = {
                let (a, b) = (&self.devices[0].rx.rx, &self.devices[1].rx.rx);
                crossbeam_channel::select! {
                    recv(a) -> m => (0, m.map_err(|_| ())),
                    recv(b) -> m => (1, m.map_err(|_| ())),
                    default(deadline.saturating_duration_since(Instant::now())) => return Ok(None),
                }
            };
            let c = self.take(i, m)?;
            self.pairer.push(i, c);
        }
    }
}

impl Drop for V4l2Video {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for d in &mut self.devices {
            if let Some(t) = d.thread.take() {
                if t.join().is_err() {
                    warn!(camera = %d.id, "capture thread panicked");
                }
            }
        }
    }
}

/// Opens one device: capture node, format and size, frame interval, locked
/// exposure and gain, mmap buffers.
fn open_device(cfg: &V4l2VideoConfig, path: &std::path::Path) -> Result<Opened, CameraError> {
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

/// The [`VideoSource::describe`] line.
fn describe(cfg: &V4l2VideoConfig, opened: &[Opened], interval: Duration) -> String {
    let names: Vec<String> = opened.iter().map(|o| o.dev.id.clone()).collect();
    let layout = if cfg.side_by_side {
        format!(" side by side (2 × {}×{})", cfg.width / 2, cfg.height)
    } else {
        String::new()
    };
    let fourcc = cfg.format.fourcc();
    let fps = 1.0 / interval.as_secs_f64().max(1e-9);
    let exposure = if opened.iter().all(|o| o.locked) {
        format!("exposure {} locked", crate::units::fmt_exposure(opened[0].exposure))
    } else {
        format!(
            "exposure not lockable ({} assumed)",
            crate::units::fmt_exposure(cfg.exposure())
        )
    };
    format!(
        "{}{layout} {fourcc} {}×{} @ {fps:.1} fps, {exposure}",
        names.join(" + "),
        cfg.width,
        cfg.height
    )
}

/// What a device thread needs to turn a buffer into a [`Capture`].
struct Job {
    format: PixelFormat,
    width: u32,
    height: u32,
    stride: usize,
    side_by_side: bool,
    exposure: Duration,
    counters: Arc<Counters>,
    seq: SeqTracker,
}

impl Job {
    /// Decodes and stamps one dequeued buffer; `None` (counted) if the driver
    /// flagged it corrupt or it does not decode.
    fn frame(&mut self, id: &str, buf: &[u8], meta: &v4l::buffer::Metadata, dequeued: Duration) -> Option<Capture> {
        let (sequence, gap) = self.seq.observe(meta.sequence);
        if gap > 0 {
            let total = self.counters.seq_gaps.fetch_add(gap, Ordering::Relaxed) + gap;
            debug!(camera = id, sequence, dropped = gap, total, "the driver dropped frames");
        }
        let flags = meta.flags.bits();
        // `time_t` is i32 on some targets.
        #[allow(clippy::useless_conversion)]
        let (sec, usec) = (i64::from(meta.timestamp.sec), i64::from(meta.timestamp.usec));
        let (captured, from_buffer) = capture_time(sec, usec, flags, self.exposure, dequeued);
        let data = &buf[..(meta.bytesused as usize).min(buf.len())];
        let decoded = if meta.flags.contains(BufFlags::ERROR) || data.is_empty() {
            Err(CameraError::BadData {
                camera: id.into(),
                detail: "the driver flagged the buffer corrupt or empty".into(),
            })
        } else {
            decode(id, self.format, data, self.width, self.height, self.stride)
        };
        let eyes = decoded.and_then(|img| match self.side_by_side {
            true => split_side_by_side(id, &img).map(Vec::from),
            false => Ok(vec![img]),
        });
        let eyes = match eyes {
            Ok(e) => e,
            Err(e) => {
                let n = self.counters.corrupt.fetch_add(1, Ordering::Relaxed) + 1;
                if n.is_power_of_two() {
                    warn!(camera = id, sequence, corrupt = n, "skipping a frame: {e}");
                }
                return None;
            }
        };
        let timestamp = frames::timeval(sec, usec).unwrap_or_default();
        let buffer = BufferStamp {
            sequence,
            timestamp,
            flags,
            dequeued,
            from_buffer,
        };
        Some(Capture { eyes, captured, buffer })
    }
}

/// A device thread: dequeue, decode, queue, until stopped or the device fails.
fn run(dev: Dev, mut stream: MmapStream<'static>, mut job: Job, tx: DropOldest<Msg>, stop: Arc<AtomicBool>) {
    let handle = stream.handle();
    let mut streaming = false;
    while !stop.load(Ordering::Relaxed) {
        // Once streaming, wait here (waking to check `stop`): a dequeue only
        // follows a ready buffer, so the stream's own wait never times out
        // with a buffer requeued (which `v4l` could not undo).
        if streaming {
            match handle.poll(POLLIN, POLL_MS) {
                Ok(0) => continue,
                Ok(_) => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => {
                    tx.push(Msg::Failed(dev.err("wait for a frame", e)));
                    break;
                }
            }
        }
        let frame = match CaptureStream::next(&mut stream) {
            Ok((buf, meta)) => Ok(job.frame(&dev.id, buf, meta, monotonic_now())),
            Err(e) => Err(e),
        };
        match frame {
            Ok(Some(c)) => {
                streaming = true;
                if !tx.push(Msg::Frame(c)) {
                    break;
                }
            }
            Ok(None) => streaming = true,
            // The first frame was late, or a signal came: STREAMOFF takes
            // every buffer back, and the next call queues them and starts
            // again.
            Err(e) if matches!(e.kind(), io::ErrorKind::TimedOut | io::ErrorKind::Interrupted) => {
                debug!(camera = %dev.id, "no frame yet ({e}); restarting the stream");
                if let Err(e) = stream.stop() {
                    tx.push(Msg::Failed(dev.err("stop the stream", e)));
                    break;
                }
                if streaming {
                    job.seq.restarted();
                }
                streaming = false;
            }
            Err(e) => {
                tx.push(Msg::Failed(dev.err("capture", e)));
                break;
            }
        }
    }
    // `v4l`'s stream panics in its drop if STREAMOFF fails other than with
    // ENODEV: keep that inside this thread, logged.
    let id = dev.id.clone();
    if std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || drop(stream))).is_err() {
        warn!(camera = %id, "stopping the stream failed");
    }
    drop(dev);
}
