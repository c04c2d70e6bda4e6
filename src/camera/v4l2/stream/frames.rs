//! The pure parts of [`super::V4l2Video`]: buffer timestamps to
//! mid-exposure, decoding a buffer into an [`EyeImage`], the side-by-side
//! split, the drop-oldest queue between a device thread and the loop, and the
//! pairing of two eyes' frames by timestamp. No device I/O.
//!
//! Sources: the V4L2 UAPI, "struct v4l2_buffer" (`timestamp`, `sequence`,
//! `V4L2_BUF_FLAG_TIMESTAMP_MASK` 0xe000 and `…_TIMESTAMP_MONOTONIC` 0x2000,
//! `V4L2_BUF_FLAG_TSTAMP_SRC_*`). The decoders are [`convert`]'s (YUYV:
//! BT.601 limited range per ITU-R BT.601-7, the V4L2 default quantisation for
//! YUV; MJPEG: the `image` crate's JPEG decoder, Huffman tables added when a
//! webcam leaves them out).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Weak};
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender, TrySendError};

use super::super::PixelFormat;
use crate::camera::convert;
use crate::camera::video::{mid_exposure, EyeImage, StampOrigin};
use crate::error::CameraError;

/// `V4L2_BUF_FLAG_TIMESTAMP_MASK`: which clock the timestamp is on.
pub const V4L2_TIMESTAMP_MASK: u32 = 0xe000;
/// `V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC`: `CLOCK_MONOTONIC`.
pub const V4L2_TIMESTAMP_MONOTONIC: u32 = 0x2000;

/// One dequeued buffer's metadata, as the driver gave it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BufferStamp {
    /// The driver's sequence number, extended to 64 bits (a gap is a frame
    /// the driver dropped).
    pub sequence: u64,
    /// The buffer's timestamp (`v4l2_buffer.timestamp`), zero if it had none.
    pub timestamp: Duration,
    /// The buffer's flags (`v4l2_buffer.flags`).
    pub flags: u32,
    /// `CLOCK_MONOTONIC` when the buffer was dequeued.
    pub dequeued: Duration,
    /// Whether the frame's capture time came from [`Self::timestamp`]
    /// (monotonic and non-zero) rather than from [`Self::dequeued`].
    pub from_buffer: bool,
}

/// A `timeval` as a [`Duration`], if it is set (non-zero) and valid.
pub fn timeval(sec: i64, usec: i64) -> Option<Duration> {
    let valid = sec >= 0 && (0..1_000_000).contains(&usec) && (sec, usec) != (0, 0);
    valid.then(|| Duration::new(sec as u64, usec as u32 * 1000))
}

/// The buffer's timestamp, if it is on `CLOCK_MONOTONIC` (flags) and set.
pub fn monotonic_stamp(sec: i64, usec: i64, flags: u32) -> Option<Duration> {
    let monotonic = flags & V4L2_TIMESTAMP_MASK == V4L2_TIMESTAMP_MONOTONIC;
    timeval(sec, usec).filter(|_| monotonic)
}

/// The middle of the frame's exposure: from the buffer's timestamp where it
/// is monotonic and set ([`mid_exposure`] with the origin the flags name),
/// else from `dequeued` taken as the end of the frame. Returns it and
/// whether the buffer's stamp was used.
pub fn capture_time(sec: i64, usec: i64, flags: u32, exposure: Duration, dequeued: Duration) -> (Duration, bool) {
    match monotonic_stamp(sec, usec, flags) {
        Some(t) => (mid_exposure(t, StampOrigin::from_v4l2_flags(flags), exposure), true),
        None => (mid_exposure(dequeued, StampOrigin::EndOfFrame, exposure), false),
    }
}

/// Decodes one buffer (its `bytesused` part) into an 8-bit [`EyeImage`].
/// `stride` is the driver's `bytesperline` (YUYV; 0 = packed).
pub fn decode(
    camera: &str,
    format: PixelFormat,
    data: &[u8],
    width: u32,
    height: u32,
    stride: usize,
) -> Result<EyeImage, CameraError> {
    let codes = match format {
        PixelFormat::Yuyv => convert::yuyv_to_rgb(camera, data, width, height, stride)?,
        PixelFormat::Mjpeg => convert::mjpeg_to_rgb(camera, data, width, height)?,
    };
    Ok(EyeImage {
        width,
        height,
        bit_depth: 8,
        codes,
    })
}

/// Splits a side-by-side frame into its left and right halves (the left
/// half is the left eye). The width must be even.
pub fn split_side_by_side(camera: &str, frame: &EyeImage) -> Result<[EyeImage; 2], CameraError> {
    let (w, h) = (frame.width as usize, frame.height as usize);
    if !w.is_multiple_of(2) || frame.codes.len() != 3 * w * h {
        return Err(CameraError::BadData {
            camera: camera.into(),
            detail: format!(
                "side-by-side frame {w}x{h} with {} codes cannot be split into equal halves",
                frame.codes.len()
            ),
        });
    }
    let half = 3 * w / 2;
    let mut eyes = [Vec::with_capacity(half * h), Vec::with_capacity(half * h)];
    for row in frame.codes.chunks_exact(3 * w) {
        eyes[0].extend_from_slice(&row[..half]);
        eyes[1].extend_from_slice(&row[half..]);
    }
    Ok(eyes.map(|codes| EyeImage {
        width: frame.width / 2,
        height: frame.height,
        bit_depth: frame.bit_depth,
        codes,
    }))
}

/// The sending end of a bounded queue that, when full, drops the **oldest**
/// item to make room and counts it: the reader always gets the newest
/// frames, and the writer (a device thread) never blocks.
pub struct DropOldest<T> {
    tx: Sender<T>,
    // A receiver of the same channel, to take the oldest item out.
    oldest: Receiver<T>,
    reader: Weak<()>,
    dropped: Arc<AtomicU64>,
}

/// The reading end of a [`DropOldest`] queue; dropping it tells the sender.
pub struct Reader<T> {
    /// The channel.
    pub rx: Receiver<T>,
    _alive: Arc<()>,
}

impl<T> DropOldest<T> {
    /// A queue of `capacity` items: the sender, the reader's end, and the
    /// drop counter.
    pub fn new(capacity: usize) -> (DropOldest<T>, Reader<T>, Arc<AtomicU64>) {
        let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
        let dropped = Arc::new(AtomicU64::new(0));
        let alive = Arc::new(());
        let q = DropOldest {
            tx,
            oldest: rx.clone(),
            reader: Arc::downgrade(&alive),
            dropped: dropped.clone(),
        };
        (q, Reader { rx, _alive: alive }, dropped)
    }

    /// Queues `item`, dropping the oldest queued item if full. Returns false
    /// when the reader has gone.
    pub fn push(&self, mut item: T) -> bool {
        // The channel stays connected through `oldest`: ask the reader's token.
        if self.reader.strong_count() == 0 {
            return false;
        }
        loop {
            match self.tx.try_send(item) {
                Ok(()) => return true,
                Err(TrySendError::Disconnected(_)) => return false,
                Err(TrySendError::Full(back)) => {
                    item = back;
                    // The reader may have emptied it meanwhile: then retry.
                    if self.oldest.try_recv().is_ok() {
                        self.dropped.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }
    }
}

/// Something with a capture time, for [`Pairer`].
pub trait Stamped {
    /// The capture time.
    fn stamp(&self) -> Duration;
}

/// Pairs two eyes' frames by nearest capture time, within `window` (half a
/// frame interval): a frame with no partner that close is dropped and
/// counted. Holds at most [`Pairer::DEPTH`] frames per eye.
#[derive(Debug)]
pub struct Pairer<T> {
    pending: [VecDeque<T>; 2],
    window: Duration,
    /// Frames dropped for want of a partner.
    pub unpaired: u64,
}

impl<T: Stamped> Pairer<T> {
    /// Frames held per eye while the other eye's partner is awaited.
    pub const DEPTH: usize = 3;

    /// A pairer that matches frames at most `window` apart.
    pub fn new(window: Duration) -> Self {
        Pairer {
            pending: [VecDeque::new(), VecDeque::new()],
            window,
            unpaired: 0,
        }
    }

    /// Adds eye `eye`'s (0 = left) next frame (frames of one eye arrive in
    /// time order).
    pub fn push(&mut self, eye: usize, frame: T) {
        let q = &mut self.pending[eye.min(1)];
        if q.len() >= Self::DEPTH {
            q.pop_front();
            self.unpaired += 1;
        }
        q.push_back(frame);
    }

    /// The next pair (left, right), if one is complete. Frames that can no
    /// longer find a partner (the other eye has moved past them) are dropped
    /// and counted.
    pub fn pop(&mut self) -> Option<(T, T)> {
        loop {
            let [l, r] = &mut self.pending;
            let (tl, tr) = (l.front()?.stamp(), r.front()?.stamp());
            // A later frame of the same eye nearer to the other's front frame
            // makes this one's match the later one.
            let nearer = |q: &VecDeque<T>, t: Duration, now: Duration| {
                q.get(1).is_some_and(|n| n.stamp().abs_diff(t) < now.abs_diff(t))
            };
            if tl.abs_diff(tr) <= self.window && !nearer(l, tr, tl) && !nearer(r, tl, tr) {
                return Some((l.pop_front()?, r.pop_front()?));
            }
            // The older of the two has no partner: every later frame of the
            // other eye is later still (or nearer to the other one).
            if tl <= tr && (tr - tl > self.window || nearer(l, tr, tl)) {
                l.pop_front();
            } else {
                r.pop_front();
            }
            self.unpaired += 1;
        }
    }
}
