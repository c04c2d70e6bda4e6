//! Frame sequence numbers: [`SeqTracker`] extends the driver's 32-bit
//! `v4l2_buffer.sequence` to 64 bits and counts dropped frames.
//!
//! In: the raw sequence number of each dequeued buffer, and a note when the
//! stream was restarted (STREAMOFF/STREAMON numbers from 0 again). Out: a
//! monotonic [`crate::image::Frame::seq`], the gap before it (logged as
//! dropped frames) and the running total. No I/O.
//!
//! Sources: the V4L2 UAPI (`struct v4l2_buffer`: `sequence` is a 32-bit
//! frame counter set by the driver).

use tracing::warn;

/// Extends the driver's 32-bit sequence numbers and counts the gaps.
#[derive(Debug, Default)]
pub(super) struct SeqTracker {
    last: Option<u64>,
    last_raw: u32,
    /// Added to the raw number: whole wraps, and the offset after a restart.
    base: i128,
    rebase: bool,
    pub(super) dropped: u64,
}

impl SeqTracker {
    /// The stream was restarted: the driver numbers from 0 again.
    pub(super) fn restarted(&mut self) {
        self.rebase = true;
    }

    /// Returns (extended sequence number, frames missing before it).
    pub(super) fn observe(&mut self, raw: u32) -> (u64, u64) {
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

    /// [`Self::observe`], logging any gap as dropped frames.
    pub(super) fn observe_and_log(&mut self, camera: &str, raw: u32) -> u64 {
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
