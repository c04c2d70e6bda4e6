//! A device thread of [`super::V4l2Video`]: dequeues mmap buffers, decodes
//! and stamps them ([`Job`]), and queues them ([`DropOldest`]) until stopped
//! or until the device fails.
//!
//! Sources: the V4L2 UAPI (`VIDIOC_DQBUF`/`VIDIOC_QBUF`, `poll`, STREAMOFF
//! returning every buffer) and `v4l` 0.14's mmap stream (`next()` requeues
//! the previous buffer before it waits for the next one).

use std::io;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tracing::{debug, warn};
use v4l::buffer::Flags as BufFlags;
use v4l::io::mmap::Stream as MmapStream;
use v4l::io::traits::{CaptureStream, Stream as _};

use super::super::device::{Dev, POLLIN};
use super::super::seq::SeqTracker;
use super::super::PixelFormat;
use super::frames::{self, capture_time, decode, split_side_by_side, BufferStamp, DropOldest, Stamped};
use super::POLL_MS;
use crate::camera::video::{monotonic_now, EyeImage};
use crate::error::CameraError;

/// One device's decoded frame, from its thread.
#[derive(Debug)]
pub(super) struct Capture {
    /// One eye, or two for a side-by-side device.
    pub(super) eyes: Vec<EyeImage>,
    /// Mid-exposure, `CLOCK_MONOTONIC`.
    pub(super) captured: Duration,
    pub(super) buffer: BufferStamp,
}

impl Stamped for Capture {
    fn stamp(&self) -> Duration {
        self.captured
    }
}

/// What a device thread sends.
#[derive(Debug)]
pub(super) enum Msg {
    Frame(Capture),
    /// The stream failed (the thread has ended).
    Failed(CameraError),
}

/// Counters a device thread updates.
#[derive(Debug, Default)]
pub(super) struct Counters {
    pub(super) seq_gaps: AtomicU64,
    pub(super) corrupt: AtomicU64,
}

/// What a device thread needs to turn a buffer into a [`Capture`].
pub(super) struct Job {
    pub(super) format: PixelFormat,
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) stride: usize,
    pub(super) side_by_side: bool,
    pub(super) exposure: Duration,
    pub(super) counters: Arc<Counters>,
    pub(super) seq: SeqTracker,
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
pub(super) fn run(dev: Dev, mut stream: MmapStream<'static>, mut job: Job, tx: DropOldest<Msg>, stop: Arc<AtomicBool>) {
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
