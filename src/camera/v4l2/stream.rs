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
//! Files: this one holds [`V4l2Video`] and its [`VideoSource`] impl;
//! `stream/config.rs` the config and its checks; `stream/setup.rs` a
//! device's setup; `stream/thread.rs` the device threads; `stream/frames.rs`
//! the pure parts (stamps, decode, split, queue, pairing).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::RecvTimeoutError;
use tracing::{debug, warn};

mod config;
mod frames;
mod setup;
#[cfg(test)]
mod tests;
mod thread;

pub use self::config::V4l2VideoConfig;
pub use self::frames::BufferStamp;

use self::frames::{DropOldest, Pairer, Reader};
use self::setup::{describe, open_device};
use self::thread::{run, Capture, Counters, Job, Msg};
use super::seq::SeqTracker;
use crate::camera::video::{VideoFrame, VideoSource};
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

/// Live video from one or two V4L2 devices (see the module docs).
pub struct V4l2Video {
    devices: Vec<DeviceStream>,
    stop: Arc<AtomicBool>,
    pairer: Pairer<Capture>,
    size: (u32, u32),
    eyes: usize,
    exposure: Duration,
    interval: Duration,
    gain: f64,
    describe: String,
    frames: u64,
    last: Vec<BufferStamp>,
    /// What it was opened with, to open it again after a disconnect.
    config: V4l2VideoConfig,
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
            interval,
            gain,
            describe,
            frames: 0,
            last: Vec::new(),
            config: cfg.clone(),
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

    /// The frame interval the driver applied (the longer of two devices'):
    /// the nearest it has to `1 / fps` (vivid at 640×480: 1/25 s).
    pub fn frame_interval(&self) -> Duration {
        self.interval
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

    /// Opens the devices again (a replugged camera comes back under the same
    /// path, or the same `/dev/v4l/by-id` link); the old streams stop first.
    fn reconnect(&mut self) -> Result<bool, CameraError> {
        let cfg = self.config.clone();
        self.stop.store(true, Ordering::Relaxed);
        match V4l2Video::open(&cfg) {
            Ok(v) => {
                *self = v;
                Ok(true)
            }
            Err(e) => {
                tracing::debug!("reconnect: {e}");
                Ok(false)
            }
        }
    }

    fn eyes(&self) -> usize {
        self.eyes
    }

    fn size(&self) -> (u32, u32) {
        self.size
    }

    /// The next frame. Two devices: the next pair within half a frame
    /// interval, `captured` the mean of the two eyes' stamps. `seq` is the
    /// (first) device's sequence number.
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
