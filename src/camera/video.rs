//! Live video for the see-through AR loop: the streaming interface
//! ([`VideoSource`]) that the renderer's live loop reads, the frames it
//! gives ([`VideoFrame`]) and the clock their timestamps are on ([`Clock`]).
//!
//! In: a camera that streams (the simulated stereo HMD on the GPU, in
//! `render`; V4L2 devices, one per eye or one side by side). Out: frames,
//! each with every eye's codes and its **capture timestamp**: the middle of
//! its exposure, on the same clock as the loop's present, so that latency is
//! measured and not estimated.
//!
//! Timestamps:
//! - the simulator stamps each frame with its mid-exposure time on the
//!   loop's clock (real or [`VirtualClock`]);
//! - V4L2 stamps a buffer (`CLOCK_MONOTONIC`) at the start of exposure
//!   (`V4L2_BUF_FLAG_TSTAMP_SRC_SOE`) or at the end of the frame
//!   (`…_SRC_EOF`, what uvcvideo reports); [`mid_exposure`] converts either
//!   to mid-exposure with the frame's exposure time. [`Clock::Monotonic`]
//!   reads the same `CLOCK_MONOTONIC`.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crate::error::CameraError;

/// One eye's image: RGB codes, pixel-major, channel-minor, at the camera's
/// bit depth (8-bit cameras give codes 0–255).
#[derive(Clone, Debug, PartialEq)]
pub struct EyeImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Bits per code (8 to 16).
    pub bit_depth: u8,
    /// `3 · width · height` codes.
    pub codes: Vec<u16>,
}

impl EyeImage {
    /// Pixel (x, y)'s RGB codes.
    pub fn rgb(&self, x: u32, y: u32) -> [u16; 3] {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.codes[i], self.codes[i + 1], self.codes[i + 2]]
    }

    /// The image as 8-bit grey ([`crate::image::grey_of`]): what the
    /// marker tracker reads.
    pub fn grey8(&self) -> crate::image::Gray8 {
        crate::image::grey_of(self.width, self.height, self.bit_depth, &self.codes)
    }
}

/// One video frame: every eye's image, exposed together.
#[derive(Clone, Debug, PartialEq)]
pub struct VideoFrame {
    /// The source's frame counter; a gap is a dropped frame.
    pub seq: u64,
    /// The middle of the exposure, on the loop's [`Clock`].
    pub captured: Duration,
    /// The exposure time (the same for every eye).
    pub exposure: Duration,
    /// The analogue gain (linear, 1 = unity).
    pub gain: f64,
    /// One image per eye: left, then right (a mono source has one).
    pub eyes: Vec<EyeImage>,
}

/// A camera that streams frames to the live loop. Implementations lock the
/// exposure (manual) while streaming, so the response's linearisation holds.
pub trait VideoSource: Send {
    /// What it is, for logs and the report (e.g. "simulated stereo HMD on
    /// llvmpipe", "/dev/video2 + /dev/video4 YUYV 640×480").
    fn describe(&self) -> String;

    /// Eyes per frame (1 or 2).
    fn eyes(&self) -> usize;

    /// Each eye's image size, pixels.
    fn size(&self) -> (u32, u32);

    /// The next frame, waiting up to `timeout`; `Ok(None)` when none came in
    /// that time (the loop shows the last frame, marked stale), an error when
    /// the device is gone ([`CameraError::Disconnected`]; the loop keeps
    /// presenting and asks again).
    fn next_frame(&mut self, timeout: Duration) -> Result<Option<VideoFrame>, CameraError>;

    /// After [`CameraError::Disconnected`]: tries to open the device again,
    /// `Ok(true)` once it is back. A source that recovers by itself (the
    /// simulator) keeps the default, `Ok(false)`, and is simply asked for
    /// frames again.
    fn reconnect(&mut self) -> Result<bool, CameraError> {
        Ok(false)
    }
}

/// Where a V4L2 buffer's timestamp was taken (`V4L2_BUF_FLAG_TSTAMP_SRC_*`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StampOrigin {
    /// At the end of the frame (`TSTAMP_SRC_EOF`, value 0: uvcvideo's).
    EndOfFrame,
    /// At the start of the exposure (`TSTAMP_SRC_SOE`).
    StartOfExposure,
}

/// `V4L2_BUF_FLAG_TSTAMP_SRC_MASK`.
pub const V4L2_TSTAMP_SRC_MASK: u32 = 0x0007_0000;
/// `V4L2_BUF_FLAG_TSTAMP_SRC_SOE`.
pub const V4L2_TSTAMP_SRC_SOE: u32 = 0x0001_0000;

impl StampOrigin {
    /// The origin a V4L2 buffer's `flags` name.
    pub fn from_v4l2_flags(flags: u32) -> StampOrigin {
        if flags & V4L2_TSTAMP_SRC_MASK == V4L2_TSTAMP_SRC_SOE {
            StampOrigin::StartOfExposure
        } else {
            StampOrigin::EndOfFrame
        }
    }
}

/// The middle of a frame's exposure from its buffer timestamp: start of
/// exposure + T/2, or end of frame − T/2 (the end of the frame is taken as
/// the end of the exposure: the readout of a global-shutter frame, or of a
/// rolling shutter's last row, follows it at once). Saturates at zero.
pub fn mid_exposure(stamp: Duration, origin: StampOrigin, exposure: Duration) -> Duration {
    match origin {
        StampOrigin::StartOfExposure => stamp + exposure / 2,
        StampOrigin::EndOfFrame => stamp.saturating_sub(exposure / 2),
    }
}

/// The loop's clock: frame timestamps and presents are read on it.
#[derive(Clone, Debug)]
pub enum Clock {
    /// `CLOCK_MONOTONIC`, V4L2's buffer clock.
    Monotonic,
    /// A clock that moves only when told: tests are deterministic and
    /// never timed.
    Virtual(Arc<VirtualClock>),
}

impl Clock {
    /// A new virtual clock at zero.
    pub fn new_virtual() -> Clock {
        Clock::Virtual(Arc::new(VirtualClock::default()))
    }

    /// The time now.
    pub fn now(&self) -> Duration {
        match self {
            Clock::Monotonic => monotonic_now(),
            Clock::Virtual(v) => v.now(),
        }
    }

    /// Whether it is virtual.
    pub fn is_virtual(&self) -> bool {
        matches!(self, Clock::Virtual(_))
    }
}

/// The time on `CLOCK_MONOTONIC`, as V4L2 stamps buffers.
pub fn monotonic_now() -> Duration {
    match nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC) {
        Ok(t) => Duration::new(t.tv_sec().max(0) as u64, t.tv_nsec().clamp(0, 999_999_999) as u32),
        // CLOCK_MONOTONIC exists on every Linux; keep time moving anyway.
        Err(_) => {
            static START: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
            START.get_or_init(std::time::Instant::now).elapsed()
        }
    }
}

/// A clock that moves only when told (nanoseconds, shared between the
/// source and the loop).
#[derive(Debug, Default)]
pub struct VirtualClock {
    ns: AtomicU64,
}

impl VirtualClock {
    /// The time now.
    pub fn now(&self) -> Duration {
        Duration::from_nanos(self.ns.load(Ordering::SeqCst))
    }

    /// Moves the clock to `t` (never backwards).
    pub fn set(&self, t: Duration) {
        self.ns.fetch_max(t.as_nanos() as u64, Ordering::SeqCst);
    }

    /// Moves the clock on by `d`.
    pub fn advance(&self, d: Duration) {
        self.ns.fetch_add(d.as_nanos() as u64, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mid_exposure_from_either_origin() {
        let t = Duration::from_millis(1000);
        let e = Duration::from_millis(10);
        assert_eq!(
            mid_exposure(t, StampOrigin::StartOfExposure, e),
            Duration::from_millis(1005)
        );
        assert_eq!(mid_exposure(t, StampOrigin::EndOfFrame, e), Duration::from_millis(995));
        assert_eq!(mid_exposure(Duration::ZERO, StampOrigin::EndOfFrame, e), Duration::ZERO);
        // uvcvideo's flags: TIMESTAMP_MONOTONIC | TSTAMP_SRC_EOF (0).
        assert_eq!(StampOrigin::from_v4l2_flags(0x2000), StampOrigin::EndOfFrame);
        assert_eq!(
            StampOrigin::from_v4l2_flags(0x2000 | V4L2_TSTAMP_SRC_SOE),
            StampOrigin::StartOfExposure
        );
    }

    #[test]
    fn the_virtual_clock_moves_only_when_told_and_never_back() {
        let c = Clock::new_virtual();
        assert_eq!(c.now(), Duration::ZERO);
        let Clock::Virtual(v) = &c else { unreachable!() };
        v.advance(Duration::from_millis(11));
        v.set(Duration::from_millis(5));
        assert_eq!(c.now(), Duration::from_millis(11));
        v.set(Duration::from_millis(20));
        assert_eq!(c.now(), Duration::from_millis(20));
    }

    #[test]
    fn the_monotonic_clock_moves_forward() {
        let a = Clock::Monotonic.now();
        std::thread::sleep(Duration::from_millis(2));
        let b = Clock::Monotonic.now();
        assert!(b > a && b - a >= Duration::from_millis(2), "{a:?} → {b:?}");
    }

    #[test]
    fn grey_of_an_eye_image_is_its_luma_at_8_bits() {
        let img = EyeImage {
            width: 2,
            height: 1,
            bit_depth: 10,
            codes: vec![1020, 1020, 1020, 0, 400, 0],
        };
        let g = img.grey8();
        assert_eq!(g.pixels[0], 255);
        assert_eq!(g.pixels[1], crate::image::luma601(0, 100, 0) as u8);
        assert_eq!(img.rgb(1, 0), [0, 400, 0]);
    }
}
